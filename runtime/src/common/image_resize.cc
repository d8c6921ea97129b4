#include "vedet/image_resize.h"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace vedet {

namespace {

constexpr int kPrecisionBits = 32 - 8 - 2;  // PIL's 8-bit resampling precision
constexpr double kSupport = 2.0;            // the bicubic filter's support at scale 1

double bicubic(double x) {
  constexpr double a = -0.5;
  if (x < 0.0) x = -x;
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
  if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
  return 0.0;
}

uint8_t clip8(int32_t v) {
  const int32_t s = v >> kPrecisionBits;  // arithmetic shift: floor
  return static_cast<uint8_t>(s < 0 ? 0 : s > 255 ? 255 : s);
}

}  // namespace

// The coefficients of output pixels [first_out, first_out + n_out) of a resize from in_size to
// `resized`, as PIL's precompute_coeffs and normalize_coeffs_8bpc compute them (whole-image box).
void CameraImageResizer::precompute(int in_size, int resized, int first_out, int n_out, Axis* a) {
  const double scale = static_cast<double>(in_size) / resized;
  const double filterscale = std::max(1.0, scale);
  const double support = kSupport * filterscale;
  a->ksize = static_cast<int>(std::ceil(support)) * 2 + 1;
  a->first.assign(n_out, 0);
  a->count.assign(n_out, 0);
  a->coeff.assign(static_cast<size_t>(n_out) * a->ksize, 0);
  std::vector<double> k(a->ksize);
  for (int i = 0; i < n_out; ++i) {
    const int xx = first_out + i;
    const double center = (xx + 0.5) * scale;
    const double ss = 1.0 / filterscale;
    int xmin = static_cast<int>(center - support + 0.5);
    if (xmin < 0) xmin = 0;
    int xmax = static_cast<int>(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    double ww = 0.0;
    for (int x = 0; x < xmax; ++x) {
      k[x] = bicubic((x + xmin - center + 0.5) * ss);
      ww += k[x];
    }
    for (int x = 0; x < xmax; ++x) {
      if (ww != 0.0) k[x] /= ww;
      const double f = k[x] * (1 << kPrecisionBits);
      a->coeff[static_cast<size_t>(i) * a->ksize + x] =
          static_cast<int32_t>(k[x] < 0 ? -0.5 + f : 0.5 + f);
    }
    a->first[i] = xmin;
    a->count[i] = xmax;
  }
}

std::string CameraImageResizer::prepare(int src_h, int src_w, const ImageLayout& l) {
  if (src_h <= 0 || src_w <= 0 || src_h > 65536 || src_w > 65536) return "image size out of range";
  if (l.resized_h <= 0 || l.resized_w <= 0 || l.crop_top < 0 || l.crop_left < 0 ||
      l.input_h <= 0 || l.input_w <= 0 || l.crop_top + l.input_h > l.resized_h ||
      l.crop_left + l.input_w > l.resized_w)
    return "the rig's resize and crop do not fit inside the resized image";
  src_h_ = src_h;
  src_w_ = src_w;
  out_h_ = l.input_h;
  out_w_ = l.input_w;
  crop_top_ = l.crop_top;
  crop_left_ = l.crop_left;
  identity_ = l.resized_h == src_h && l.resized_w == src_w;
  scratch_bytes_ = 0;
  if (identity_) return {};
  precompute(src_w, l.resized_w, crop_left_, out_w_, &h_);
  precompute(src_h, l.resized_h, crop_top_, out_h_, &v_);
  row_first_ = v_.first.front();
  int last = 0;
  for (int i = 0; i < out_h_; ++i) last = std::max(last, v_.first[i] + v_.count[i]);
  rows_ = last - row_first_;
  scratch_bytes_ = static_cast<size_t>(rows_) * out_w_ * 3;
  return {};
}

void CameraImageResizer::run(const uint8_t* src, int64_t src_stride, uint8_t* dst,
                             int64_t dst_stride, uint8_t* scratch) const {
  if (identity_) {
    for (int y = 0; y < out_h_; ++y)
      std::memcpy(dst + y * dst_stride, src + (y + crop_top_) * src_stride + crop_left_ * 3,
                  static_cast<size_t>(out_w_) * 3);
    return;
  }
  // Horizontal pass over the source rows the vertical pass reads, 8-bit result (as PIL).
  const int64_t tmp_stride = static_cast<int64_t>(out_w_) * 3;
  const int32_t half = 1 << (kPrecisionBits - 1);
  for (int r = 0; r < rows_; ++r) {
    const uint8_t* in = src + (row_first_ + r) * src_stride;
    uint8_t* out = scratch + r * tmp_stride;
    for (int x = 0; x < out_w_; ++x) {
      const int32_t* k = &h_.coeff[static_cast<size_t>(x) * h_.ksize];
      const uint8_t* p = in + h_.first[x] * 3;
      int32_t s0 = half, s1 = half, s2 = half;
      for (int t = 0; t < h_.count[x]; ++t) {
        s0 += p[3 * t + 0] * k[t];
        s1 += p[3 * t + 1] * k[t];
        s2 += p[3 * t + 2] * k[t];
      }
      out[3 * x + 0] = clip8(s0);
      out[3 * x + 1] = clip8(s1);
      out[3 * x + 2] = clip8(s2);
    }
  }
  // Vertical pass.
  for (int y = 0; y < out_h_; ++y) {
    const int32_t* k = &v_.coeff[static_cast<size_t>(y) * v_.ksize];
    const uint8_t* base = scratch + (v_.first[y] - row_first_) * tmp_stride;
    uint8_t* out = dst + y * dst_stride;
    for (int64_t c = 0; c < tmp_stride; ++c) {
      int32_t s = half;
      for (int t = 0; t < v_.count[y]; ++t) s += base[t * tmp_stride + c] * k[t];
      out[c] = clip8(s);
    }
  }
}

}  // namespace vedet
