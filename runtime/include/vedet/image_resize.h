// The test-time image preparation of the released pipeline: an original camera image resized
// to (int(W_o s), int(H_o s)) with PIL's Image.resize default for 8-bit colour images (bicubic,
// a = -0.5, its support widened by the downscale factor, coefficients in 22-bit fixed point,
// the horizontal pass first with an 8-bit intermediate), then cropped to the network input.
// Byte-identical to Pillow (tests/e2e/images.py checks it against Pillow's resize + crop).
// Only the cropped window is computed. Prepare once (the rig is fixed), run many: run() takes
// the caller's buffers and allocates nothing.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/rig.h"

namespace vedet {

class CameraImageResizer {
 public:
  // src_h x src_w: the original image; layout: the rig's resize and crop (image_layout).
  // Empty string on success, otherwise why not.
  std::string prepare(int src_h, int src_w, const ImageLayout& layout);

  int out_h() const { return out_h_; }
  int out_w() const { return out_w_; }
  bool identity_scale() const { return identity_; }  // s = 1: a crop, no resampling
  size_t scratch_bytes() const { return scratch_bytes_; }

  // 3 interleaved 8-bit channels (any order: each is resampled alike). src: src_h rows of
  // src_stride bytes; dst: out_h rows of dst_stride bytes; scratch: scratch_bytes().
  void run(const uint8_t* src, int64_t src_stride, uint8_t* dst, int64_t dst_stride,
           uint8_t* scratch) const;

 private:
  struct Axis {
    int ksize = 0;
    std::vector<int> first, count;  // per output pixel: first source index and how many
    std::vector<int32_t> coeff;     // [out][ksize], 22-bit fixed point
  };
  static void precompute(int in_size, int resized, int first_out, int n_out, Axis* a);

  int src_h_ = 0, src_w_ = 0, out_h_ = 0, out_w_ = 0;
  int crop_top_ = 0, crop_left_ = 0;
  bool identity_ = false;
  Axis h_, v_;
  int row_first_ = 0, rows_ = 0;  // source rows the vertical pass reads
  size_t scratch_bytes_ = 0;
};

}  // namespace vedet
