// Requantisation epilogues of the int8 x int8 GEMMs, shared by the neon, dotprod and i8mm
// backends (baseline armv8.0 code). Bit-exact with gemm_scalar.cc:
//   requantize_clamped(acc + bias, M, zp, lo, hi) = clamp(((acc + bias) M + 2^(n-1)) >> n + zp)
// computed as smull (exact 64-bit product, |.| < 2^62) and srshl by -n, which rounds exactly as
// (x + 2^(n-1)) >> n (the rounding constant is added at infinite precision, so there is no
// overflow edge), then + zp in int64, sqxtn to int32 (the int32 clamp bounds make the
// saturation invisible) and the [lo, hi] clamp; the final narrowing truncates like the scalar
// static_cast.
#include <arm_neon.h>

#include <cstring>

#include "kernels_arm.h"

namespace vedet {
namespace kernels {
namespace arm_detail {

void prepare_requant_block(const RequantParams& p, int o0, int nn, RequantBlock* b) {
  for (int i = 0; i < 16; ++i) {
    if (i < nn) {
      b->bias[i] = p.bias[o0 + i];
      b->mult[i] = p.multiplier[o0 + i].multiplier();
      b->neg_shift[i] = -int64_t(p.multiplier[o0 + i].right_shift());
    } else {
      b->bias[i] = 0;
      b->mult[i] = 0;
      b->neg_shift[i] = -1;
    }
  }
  b->zp = p.out_zero_point;
  b->lo = p.out_min;
  b->hi = p.out_max;
}

void prepare_dual_block(const DualRequantParams& p, int o0, int nn, DualBlock* b) {
  for (int i = 0; i < 16; ++i) {
    if (i < nn) {
      b->bias[i] = p.bias[o0 + i];
      b->ma[i] = p.multiplier[o0 + i].ma;
      b->mb[i] = p.multiplier[o0 + i].mb;
      b->neg_shift[i] = -int64_t(p.multiplier[o0 + i].n);
    } else {
      b->bias[i] = 0;
      b->ma[i] = 0;
      b->mb[i] = 0;
      b->neg_shift[i] = -1;
    }
  }
  b->zp = p.out_zero_point;
  b->lo = p.out_min;
  b->hi = p.out_max;
}

namespace {

// 64-bit rounded values r0 (channels 0, 1), r1 (2, 3) -> clamp(r + zp, lo, hi) as int32x4.
inline int32x4_t finish4(int64x2_t r0, int64x2_t r1, int64x2_t zp, int32x4_t lo, int32x4_t hi) {
  r0 = vaddq_s64(r0, zp);
  r1 = vaddq_s64(r1, zp);
  const int32x4_t y = vqmovn_high_s64(vqmovn_s64(r0), r1);
  return vminq_s32(vmaxq_s32(y, lo), hi);
}

inline int32x4_t requant4(const RequantBlock& b, const int32_t* acc, int v, int64x2_t zp,
                          int32x4_t lo, int32x4_t hi) {
  // acc + bias cannot overflow int32 (the scalar kernel's precondition: |bias| < 2^30).
  const int32x4_t x = vaddq_s32(vld1q_s32(acc + 4 * v), vld1q_s32(b.bias + 4 * v));
  const int32x4_t m = vld1q_s32(b.mult + 4 * v);
  const int64x2_t p0 = vmull_s32(vget_low_s32(x), vget_low_s32(m));
  const int64x2_t p1 = vmull_high_s32(x, m);
  const int64x2_t r0 = vrshlq_s64(p0, vld1q_s64(b.neg_shift + 4 * v));
  const int64x2_t r1 = vrshlq_s64(p1, vld1q_s64(b.neg_shift + 4 * v + 2));
  return finish4(r0, r1, zp, lo, hi);
}

inline int32x4_t dual4(const DualBlock& b, const int32_t* acc_a, const int32_t* acc_b, int v,
                       int64x2_t zp, int32x4_t lo, int32x4_t hi) {
  const int32x4_t xa = vaddq_s32(vld1q_s32(acc_a + 4 * v), vld1q_s32(b.bias + 4 * v));
  const int32x4_t xb = vld1q_s32(acc_b + 4 * v);
  const int32x4_t ma = vld1q_s32(b.ma + 4 * v), mb = vld1q_s32(b.mb + 4 * v);
  // |xa|, |xb| < 2^30 (DualMultiplier's precondition): |xa ma + xb mb| < 2^62, exact.
  int64x2_t p0 = vmull_s32(vget_low_s32(xa), vget_low_s32(ma));
  int64x2_t p1 = vmull_high_s32(xa, ma);
  p0 = vmlal_s32(p0, vget_low_s32(xb), vget_low_s32(mb));
  p1 = vmlal_high_s32(p1, xb, mb);
  const int64x2_t r0 = vrshlq_s64(p0, vld1q_s64(b.neg_shift + 4 * v));
  const int64x2_t r1 = vrshlq_s64(p1, vld1q_s64(b.neg_shift + 4 * v + 2));
  return finish4(r0, r1, zp, lo, hi);
}

// Truncating narrowings (the scalar static_cast keeps the low bits).
inline void store16_s8(const int32x4_t y[4], int8_t* c, int nn) {
  const int16x8_t h0 = vmovn_high_s32(vmovn_s32(y[0]), y[1]);
  const int16x8_t h1 = vmovn_high_s32(vmovn_s32(y[2]), y[3]);
  const int8x16_t o = vmovn_high_s16(vmovn_s16(h0), h1);
  if (nn == 16) {
    vst1q_s8(c, o);
  } else {
    int8_t tmp[16];
    vst1q_s8(tmp, o);
    std::memcpy(c, tmp, static_cast<size_t>(nn));
  }
}

inline void store16_s16(const int32x4_t y[4], int16_t* c, int nn) {
  const int16x8_t h0 = vmovn_high_s32(vmovn_s32(y[0]), y[1]);
  const int16x8_t h1 = vmovn_high_s32(vmovn_s32(y[2]), y[3]);
  if (nn == 16) {
    vst1q_s16(c, h0);
    vst1q_s16(c + 8, h1);
  } else {
    int16_t tmp[16];
    vst1q_s16(tmp, h0);
    vst1q_s16(tmp + 8, h1);
    std::memcpy(c, tmp, sizeof(int16_t) * static_cast<size_t>(nn));
  }
}

}  // namespace

void store_requant_s8(const RequantBlock& b, const int32_t* acc, int8_t* c, int nn) {
  const int64x2_t zp = vdupq_n_s64(b.zp);
  const int32x4_t lo = vdupq_n_s32(b.lo), hi = vdupq_n_s32(b.hi);
  int32x4_t y[4];
  for (int v = 0; v < 4; ++v) y[v] = requant4(b, acc, v, zp, lo, hi);
  store16_s8(y, c, nn);
}

void store_requant_s16(const RequantBlock& b, const int32_t* acc, int16_t* c, int nn) {
  const int64x2_t zp = vdupq_n_s64(b.zp);
  const int32x4_t lo = vdupq_n_s32(b.lo), hi = vdupq_n_s32(b.hi);
  int32x4_t y[4];
  for (int v = 0; v < 4; ++v) y[v] = requant4(b, acc, v, zp, lo, hi);
  store16_s16(y, c, nn);
}

void store_dual_s8(const DualBlock& b, const int32_t* acc_a, const int32_t* acc_b, int8_t* c,
                   int nn) {
  const int64x2_t zp = vdupq_n_s64(b.zp);
  const int32x4_t lo = vdupq_n_s32(b.lo), hi = vdupq_n_s32(b.hi);
  int32x4_t y[4];
  for (int v = 0; v < 4; ++v) y[v] = dual4(b, acc_a, acc_b, v, zp, lo, hi);
  store16_s8(y, c, nn);
}

void store_dual_s16(const DualBlock& b, const int32_t* acc_a, const int32_t* acc_b, int16_t* c,
                    int nn) {
  const int64x2_t zp = vdupq_n_s64(b.zp);
  const int32x4_t lo = vdupq_n_s32(b.lo), hi = vdupq_n_s32(b.hi);
  int32x4_t y[4];
  for (int v = 0; v < 4; ++v) y[v] = dual4(b, acc_a, acc_b, v, zp, lo, hi);
  store16_s16(y, c, nn);
}

}  // namespace arm_detail
}  // namespace kernels
}  // namespace vedet
