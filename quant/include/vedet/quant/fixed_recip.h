// Fixed-point reciprocal (softmax normaliser) and reciprocal square root (LayerNorm),
// integer only: table seed + Newton iterations in int64.
//
// Both return a normalised fixed-point number
//     value = mantissa * 2^-exponent,   mantissa in [2^30, 2^31)
// (the same shape as a QuantMultiplier, whose right shift would be `exponent`).
//
// Inputs are int64 integers x in [1, 2^62] (values outside are clamped to that range). An input
// in a Q format with F fractional bits is handled by the caller: 1/(x 2^-F) = mantissa *
// 2^-(exponent - F), and 1/sqrt(x 2^-F) = mantissa * 2^-(exponent - F/2) for even F.
//
// fixed_reciprocal (normative definition, independent of how it is computed):
//   x is first rounded to 31 significant bits: a = round_half_up(x / 2^(b-30)) for x >= 2^31
//   (b = index of x's top bit; exact for x < 2^31, relative error <= 2^-31 above), then
//   mantissa = round_half_up(2^61 / a) exactly (a table seed, two Newton steps and one integer
//   correction step; the correction makes it correctly rounded, so the result equals integer
//   division). Relative error of the result vs 1/x: <= 2^-31 for x < 2^31, <= 2^-30 above.
//
// fixed_rsqrt (normative recipe, see src/runtime/fixed_recip.cc): x = A * 4^h with A in
//   [1, 4) rounded half up to Q2.30 (exact for x < 2^32), seed from kRsqrtTable, three Newton
//   steps y += y (1 - A y^2) / 2 with y in Q0.31, clamp to [2^30, 2^31 - 1].
//   Error bound (tests/quant/test_fixed_recip.cc): |mantissa - 2^exponent / sqrt(x)| <= 1 for
//   x < 2^32 (measured 0.75), <= 1.5 above (measured 1.06): relative error <= 2^-30, resp.
//   1.5 * 2^-30.
#pragma once

#include <cstdint>

namespace vedet::quant {

struct FixedPoint {
  int32_t mantissa;  // [2^30, 2^31)
  int32_t exponent;  // value = mantissa * 2^-exponent
};

constexpr int64_t kRecipMaxInput = int64_t(1) << 62;

// 1/x, x in [1, 2^62]: exponent in [30, 92].
FixedPoint fixed_reciprocal(int64_t x);

// 1/sqrt(x), x in [1, 2^62]: exponent in [30, 62].
FixedPoint fixed_rsqrt(int64_t x);

}  // namespace vedet::quant
