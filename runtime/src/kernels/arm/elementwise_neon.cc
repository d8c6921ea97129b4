// Residual add and LayerNorm into int16 on Advanced SIMD, bit-exact with elementwise_scalar.cc.
// Add:
//   out = clamp(((a - za) Ma + (b - zb) Mb + 2^(n-1)) >> n + zo, -32768, 32767)
// 8 elements per step: sxtl and sub to int32, smull + smlal into exact 64-bit lanes
// (|a - za|, |b - zb| < 2^30: below 2^62), srshl by -n (the rule's rounding, exact), + zo, sqxtn
// to int32 and sqxtn to int16 (saturating twice equals the one clamp to [-32768, 32767]).
// The tail (n mod 8) goes through the scalar formula.
// LayerNorm (quant::layernorm's recipe): S1 by sadalp into int32 lanes (|S1| < 2^27), S2 by
// smull (q^2 <= 2^30) and sadalp into int64 lanes; the row's rsqrt is the scalar
// quant::layernorm_row_multiplier; per element, 8 channels per step: C q - S1 in int32, smull by
// the row multiplier, srshl (the rule's rounding), sqxtn (requantize's saturation to int32),
// smull by G + smlal of B by 2^beta_shift (exact int64), srshl, + zp, sqxtn twice (the clamp).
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

void layernorm_s16s16_neon(const int16_t* in, int rows, const quant::LayerNormParams& p,
                           int16_t* out) {
  const int c = p.channels;
  const int out_shift = quant::kLayerNormZFracBits + p.gamma_shift;   // [23, 46]
  const int beta_shift = out_shift - quant::kLayerNormBetaFracBits;  // [7, 30]
  const int32x2_t beta_mul = vdup_n_s32(int32_t(1) << beta_shift);
  const int64x2_t neg_out = vdupq_n_s64(-int64_t(out_shift));
  const int64x2_t zo = vdupq_n_s64(p.out_zero_point);
  for (int r = 0; r < rows; ++r) {
    const int16_t* x = in + static_cast<size_t>(r) * c;
    int16_t* y = out + static_cast<size_t>(r) * c;
    int32x4_t s1v = vdupq_n_s32(0);
    int64x2_t s2v = vdupq_n_s64(0);
    int i = 0;
    for (; i + 8 <= c; i += 8) {
      const int16x8_t v = vld1q_s16(x + i);
      s1v = vpadalq_s16(s1v, v);
      s2v = vpadalq_s32(s2v, vmull_s16(vget_low_s16(v), vget_low_s16(v)));
      s2v = vpadalq_s32(s2v, vmull_high_s16(v, v));
    }
    int64_t s1 = vaddlvq_s32(s1v), s2 = vaddvq_s64(s2v);
    for (int j = i; j < c; ++j) {
      s1 += x[j];
      s2 += int64_t(x[j]) * x[j];
    }

    const quant::QuantMultiplier row = quant::layernorm_row_multiplier(s1, s2, p);
    const int32x2_t m = vdup_n_s32(row.multiplier());
    const int64x2_t neg_z = vdupq_n_s64(-int64_t(row.right_shift()));
    const int32x4_t s1vec = vdupq_n_s32(int32_t(s1));
    auto z4 = [&](int32x4_t cen) {
      const int64x2_t lo = vrshlq_s64(vmull_s32(vget_low_s32(cen), m), neg_z);
      const int64x2_t hi = vrshlq_s64(vmull_high_s32(cen, vcombine_s32(m, m)), neg_z);
      return vqmovn_high_s64(vqmovn_s64(lo), hi);
    };
    auto out4 = [&](int32x4_t z, const int32_t* pg, const int32_t* pb) {
      const int32x4_t g = vld1q_s32(pg), b = vld1q_s32(pb);
      int64x2_t lo = vmlal_s32(vmull_s32(vget_low_s32(z), vget_low_s32(g)), vget_low_s32(b),
                               beta_mul);
      int64x2_t hi = vmlal_high_s32(vmull_high_s32(z, g), b, vcombine_s32(beta_mul, beta_mul));
      lo = vaddq_s64(vrshlq_s64(lo, neg_out), zo);
      hi = vaddq_s64(vrshlq_s64(hi, neg_out), zo);
      return vqmovn_high_s64(vqmovn_s64(lo), hi);
    };
    for (i = 0; i + 8 <= c; i += 8) {
      const int16x8_t v = vld1q_s16(x + i);
      const int32x4_t c0 = vsubq_s32(vmulq_n_s32(vmovl_s16(vget_low_s16(v)), c), s1vec);
      const int32x4_t c1 = vsubq_s32(vmulq_n_s32(vmovl_high_s16(v), c), s1vec);
      const int32x4_t y0 = out4(z4(c0), p.gamma + i, p.beta + i);
      const int32x4_t y1 = out4(z4(c1), p.gamma + i + 4, p.beta + i + 4);
      vst1q_s16(y + i, vqmovn_high_s32(vqmovn_s32(y0), y1));
    }
    for (; i < c; ++i)
      y[i] = static_cast<int16_t>(quant::clamp_i64(
          quant::layernorm_value(x[i], s1, row, p.gamma[i], p.beta[i], p), -32768, 32767));
  }
}

}  // namespace kernels
}  // namespace vedet
