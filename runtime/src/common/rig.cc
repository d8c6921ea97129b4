#include <algorithm>
#include <cmath>
#include <string>

#include "vedet/rig.h"

namespace vedet {

std::string validate_rig(const Rig& r, int stride) {
  if (r.cameras.empty()) return "rig has no cameras";
  if (r.original_h <= 0 || r.original_w <= 0) return "original_size must be positive";
  if (r.input_h <= 0 || r.input_w <= 0) return "input_size must be positive";
  if (r.pad_divisor <= 0) return "pad_divisor must be positive";
  const ImageLayout l = image_layout(r, stride);
  if (l.resized_h < l.input_h || l.resized_w < l.input_w)
    return "input_size is larger than the resized image";
  if (l.pad_h % stride != 0 || l.pad_w % stride != 0)
    return "padded input " + std::to_string(l.pad_h) + "x" + std::to_string(l.pad_w) +
           " is not a multiple of the feature stride " + std::to_string(stride);
  for (const RigCamera& c : r.cameras) {
    const Mat3& k = c.intrinsic;
    if (!(k[0][0] > 0) || !(k[1][1] > 0) || k[2][0] != 0 || k[2][1] != 0 || k[2][2] != 1)
      return "camera " + c.name + ": intrinsic is not a pinhole matrix";
    for (const auto& row : c.cam2lidar)
      for (double v : row)
        if (!std::isfinite(v)) return "camera " + c.name + ": cam2lidar is not finite";
  }
  return {};
}

ImageLayout image_layout(const Rig& r, int stride) {
  ImageLayout l;
  l.scale = std::max(static_cast<double>(r.input_h) / r.original_h,
                     static_cast<double>(r.input_w) / r.original_w);
  l.resized_w = static_cast<int>(r.original_w * l.scale);
  l.resized_h = static_cast<int>(r.original_h * l.scale);
  l.scale_x = r.original_w > 0 ? static_cast<double>(l.resized_w) / r.original_w : 1.0;
  l.scale_y = r.original_h > 0 ? static_cast<double>(l.resized_h) / r.original_h : 1.0;
  l.crop_top = l.resized_h - r.input_h;
  l.crop_left = static_cast<int>((l.resized_w - r.input_w) / 2.0);
  l.input_h = r.input_h;
  l.input_w = r.input_w;
  const int d = r.pad_divisor > 0 ? r.pad_divisor : 1;
  l.pad_h = (r.input_h + d - 1) / d * d;
  l.pad_w = (r.input_w + d - 1) / d * d;
  l.feat_h = stride > 0 ? l.pad_h / stride : 0;
  l.feat_w = stride > 0 ? l.pad_w / stride : 0;
  return l;
}

Mat3 intrinsics_as_used(const Mat3& k, const ImageLayout& l) {
  Mat3 out = k;
  // Row 0 by the width's factor, row 1 by the height's, as the released test-time
  // ResizeCropFlipImageFull3D does (intrinsics[0] *= resized_w / W_o, [1] *= resized_h / H_o).
  for (int c = 0; c < 3; ++c) {
    out[0][c] = k[0][c] * l.scale_x;
    out[1][c] = k[1][c] * l.scale_y;
  }
  out[0][2] -= l.crop_left;
  out[1][2] -= l.crop_top;
  return out;
}

std::vector<unsigned char> padding_mask(const ImageLayout& l) {
  // The released code builds the mask at padded-image resolution (1 outside the input) and
  // resizes it to the feature map with nearest interpolation: source index floor(i*in/out).
  std::vector<unsigned char> mask(static_cast<size_t>(l.feat_h) * l.feat_w);
  for (int r = 0; r < l.feat_h; ++r) {
    const bool row_pad = static_cast<long long>(r) * l.pad_h / l.feat_h >= l.input_h;
    for (int c = 0; c < l.feat_w; ++c) {
      const bool col_pad = static_cast<long long>(c) * l.pad_w / l.feat_w >= l.input_w;
      mask[static_cast<size_t>(r) * l.feat_w + c] = (row_pad || col_pad) ? 1 : 0;
    }
  }
  return mask;
}

}  // namespace vedet
