// Residual add into int16 on Advanced SIMD, bit-exact with elementwise_scalar.cc:
//   out = clamp(((a - za) Ma + (b - zb) Mb + 2^(n-1)) >> n + zo, -32768, 32767)
// 8 elements per step: sxtl and sub to int32, smull + smlal into exact 64-bit lanes
// (|a - za|, |b - zb| < 2^30: below 2^62), srshl by -n (the rule's rounding, exact), + zo, sqxtn
// to int32 and sqxtn to int16 (saturating twice equals the one clamp to [-32768, 32767]).
// The tail (n mod 8) goes through the scalar formula.
#include <arm_neon.h>

#include "kernels_arm.h"

namespace vedet {
namespace kernels {

namespace {

inline int32x4_t add4(int32x4_t a, int32x4_t b, int32x4_t ma, int32x4_t mb, int64x2_t neg_n,
                      int64x2_t zo) {
  int64x2_t p0 = vmull_s32(vget_low_s32(a), vget_low_s32(ma));
  int64x2_t p1 = vmull_high_s32(a, ma);
  p0 = vmlal_s32(p0, vget_low_s32(b), vget_low_s32(mb));
  p1 = vmlal_high_s32(p1, b, mb);
  p0 = vaddq_s64(vrshlq_s64(p0, neg_n), zo);
  p1 = vaddq_s64(vrshlq_s64(p1, neg_n), zo);
  return vqmovn_high_s64(vqmovn_s64(p0), p1);
}

}  // namespace

void add_s16s16_s16_neon(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                         int16_t* out) {
  const int32x4_t za = vdupq_n_s32(p.a_zero_point), zb = vdupq_n_s32(p.b_zero_point);
  const int32x4_t ma = vdupq_n_s32(p.multiplier.ma), mb = vdupq_n_s32(p.multiplier.mb);
  const int64x2_t neg_n = vdupq_n_s64(-int64_t(p.multiplier.n));
  const int64x2_t zo = vdupq_n_s64(p.out_zero_point);
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    const int16x8_t av = vld1q_s16(a + i), bv = vld1q_s16(b + i);
    const int32x4_t a0 = vsubq_s32(vmovl_s16(vget_low_s16(av)), za);
    const int32x4_t a1 = vsubq_s32(vmovl_high_s16(av), za);
    const int32x4_t b0 = vsubq_s32(vmovl_s16(vget_low_s16(bv)), zb);
    const int32x4_t b1 = vsubq_s32(vmovl_high_s16(bv), zb);
    const int32x4_t y0 = add4(a0, b0, ma, mb, neg_n, zo);
    const int32x4_t y1 = add4(a1, b1, ma, mb, neg_n, zo);
    vst1q_s16(out + i, vqmovn_high_s32(vqmovn_s32(y0), y1));
  }
  for (; i < n; ++i)
    out[i] = static_cast<int16_t>(quant::requantize_dual_clamped(
        int32_t(a[i]) - p.a_zero_point, int32_t(b[i]) - p.b_zero_point, p.multiplier,
        p.out_zero_point, -32768, 32767));
}

}  // namespace kernels
}  // namespace vedet
