#include "image_ops.h"

#include <algorithm>
#include <cstring>

namespace vedet {
namespace int8 {

size_t conv2d_scratch_bytes(const Conv2dShape& s, int tile_pixels) {
  return s.direct() ? 0 : static_cast<size_t>(tile_pixels) * static_cast<size_t>(s.k_dim());
}

void conv2d_s8_requant(const kernels::Int8Kernels& k, const Conv2dShape& s, const int8_t* in,
                       int in_ld, int8_t in_zero_point, const int8_t* packed_w,
                       const kernels::RequantParams& p, int8_t* out, int out_ld, int p0, int p1,
                       int8_t* scratch, int tile_pixels) {
  if (p1 <= p0) return;
  if (s.direct()) {
    k.gemm_s8s8_requant(in + static_cast<size_t>(p0) * in_ld, p1 - p0, s.cin, in_ld, packed_w,
                        s.cout, p, out + static_cast<size_t>(p0) * out_ld, out_ld);
    return;
  }
  const int ow = s.out_w(), kd = s.k_dim();
  const size_t row_bytes = static_cast<size_t>(s.cin);
  for (int t0 = p0; t0 < p1; t0 += tile_pixels) {
    const int t1 = std::min(p1, t0 + tile_pixels);
    for (int px = t0; px < t1; ++px) {
      const int oy = px / ow, ox = px % ow;
      int8_t* row = scratch + static_cast<size_t>(px - t0) * kd;
      for (int ky = 0; ky < s.kernel; ++ky) {
        const int iy = oy * s.stride - s.pad + ky;
        for (int kx = 0; kx < s.kernel; ++kx) {
          const int ix = ox * s.stride - s.pad + kx;
          int8_t* dst = row + (static_cast<size_t>(ky) * s.kernel + kx) * row_bytes;
          if (iy < 0 || ix < 0 || iy >= s.in_h || ix >= s.in_w)
            std::memset(dst, static_cast<unsigned char>(in_zero_point), row_bytes);
          else
            std::memcpy(dst, in + (static_cast<size_t>(iy) * s.in_w + ix) * in_ld, row_bytes);
        }
      }
    }
    k.gemm_s8s8_requant(scratch, t1 - t0, kd, kd, packed_w, s.cout, p,
                        out + static_cast<size_t>(t0) * out_ld, out_ld);
  }
}

int max_pool_out(int in, int kernel, int stride) {
  return in < kernel ? 1 : (in - kernel + stride - 1) / stride + 1;
}

void max_pool_s8(const int8_t* in, int in_h, int in_w, int c, int in_ld, int kernel, int stride,
                 int pad, int out_w, int8_t* out, int out_ld, int p0, int p1) {
  const int ow = out_w;
  for (int px = p0; px < p1; ++px) {
    const int oy = px / ow, ox = px % ow;
    const int y0 = std::max(0, oy * stride - pad), y1 = std::min(in_h, oy * stride - pad + kernel);
    const int x0 = std::max(0, ox * stride - pad), x1 = std::min(in_w, ox * stride - pad + kernel);
    int8_t* o = out + static_cast<size_t>(px) * out_ld;
    std::memcpy(o, in + (static_cast<size_t>(y0) * in_w + x0) * in_ld, static_cast<size_t>(c));
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) {
        const int8_t* v = in + (static_cast<size_t>(y) * in_w + x) * in_ld;
        for (int ch = 0; ch < c; ++ch) o[ch] = std::max(o[ch], v[ch]);
      }
  }
}

}  // namespace int8
}  // namespace vedet
