// A fixed camera rig and the test-time image preparation applied to it.
#pragma once
#include <array>
#include <string>
#include <vector>

namespace vedet {

using Mat3 = std::array<std::array<double, 3>, 3>;
using Mat4 = std::array<std::array<double, 4>, 4>;

struct RigCamera {
  std::string name;
  Mat3 intrinsic{};  // of the original camera image
  Mat4 cam2lidar{};  // camera coordinates -> lidar frame
};

struct Rig {
  std::string name;
  int original_h = 0, original_w = 0;
  int input_h = 0, input_w = 0;
  int pad_divisor = 32;
  std::vector<RigCamera> cameras;  // order of the features' first axis
};

// The resize / crop / pad of the network input, and the resulting feature map.
struct ImageLayout {
  double scale = 1;          // resize factor s
  int resized_h = 0, resized_w = 0;  // (int(H_o s), int(W_o s))
  // What the intrinsics scale by: resized / original per axis (the released test pipeline's
  // factor_x, factor_y); they differ from s when int() truncates.
  double scale_x = 1, scale_y = 1;
  int crop_top = 0, crop_left = 0;
  int input_h = 0, input_w = 0;
  int pad_h = 0, pad_w = 0;  // input padded to a multiple of pad_divisor
  int feat_h = 0, feat_w = 0;
  int tokens_per_camera() const { return feat_h * feat_w; }
};

// Empty when the rig is usable with this feature stride; otherwise what is wrong.
std::string validate_rig(const Rig& rig, int feature_stride);

ImageLayout image_layout(const Rig& rig, int feature_stride);

// The intrinsic matrix of the network input image (after resize and crop).
Mat3 intrinsics_as_used(const Mat3& original, const ImageLayout& layout);

// Key padding mask of one camera's feature map (row-major, feat_h x feat_w): 1 = padding.
std::vector<unsigned char> padding_mask(const ImageLayout& layout);

}  // namespace vedet
