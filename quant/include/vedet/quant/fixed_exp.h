// Fixed-point exponential of non-positive arguments (softmax), integer only.
//
// Formats
//   input  : int32, Q5.26 (real value x / 2^26, range [-32, 2^5)); only x <= 0 is meaningful,
//            positive inputs are clamped to 0 (exp(0) = 1). Every int32 is accepted.
//   output : int32, Q1.30 (real value y / 2^30): exp(0) = 2^30 exactly, outputs in [0, 2^30].
//
// Recipe (normative; every SIMD version must do exactly this):
//   2^-u with u = k + f / 2^32 (k >= 0 integer, f a 32-bit fraction):
//     hi = f >> 26 (6 bits), lo = f & (2^26 - 1)          r = lo / 2^32 in [0, 2^-6)
//     p  = 1 - r(c1 - r(c2 - r(c3 - r c4)))  in Q.36, Horner, each product rounded by
//          rounding_shift_right(a * lo, 32); c_k = round(ln2^k / k! * 2^36)  (kExp2Poly)
//     p32 = rounding_shift_right(p, 4)                              (Q.32, <= 2^32)
//     y   = round_half_up(kExp2Table[hi] * p32 / 2^(33 + k)) for k <= 30 (uint64), else 0
//   exp2_neg_q26 takes u = -t exactly (t in Q5.26 base-2 units): k = u >> 26, f = (u mod 2^26) << 6.
//   fixed_exp_q26 converts natural units first: u32 = rounding_shift_right(-x * kLog2eQ31, 25)
//     (Q.32 base-2 units, error <= 2^-33 + |x| 2^-32), k = u32 >> 32, f = u32 mod 2^32.
//
// Error against double exp (tests/quant/test_fixed_exp.cc: strided sweep of every int32 <= 0,
// dense near 0, every table edge; tests/quant/exhaustive_main.cc: every int32 <= 0):
//   |fixed_exp_q26(x) - 2^30 exp(x / 2^26)| < 1 lsb of Q1.30 (about 9.3e-10) for every x
//   (measured max 0.949; exp2_neg_q26 0.866). Outputs are monotone over the tested sweeps.
//   The output is 0 for every x below about -21.49 (where 2^30 e^x < 1/2): clipping the
//   softmax argument at -20 or lower changes nothing.
#pragma once

#include <cstdint>

#include "vedet/quant/requant.h"
#include "vedet/quant/tables.h"

namespace vedet::quant {

constexpr int kExpInputFracBits = 26;   // Q5.26 input
constexpr int kExpOutputFracBits = 30;  // Q1.30 output
constexpr int32_t kExpOne = int32_t(1) << kExpOutputFracBits;

// round(2^30 * 2^-(k + f / 2^32)) up to the polynomial's error; k >= 0, any 32-bit f.
inline int32_t exp2_neg_parts(int32_t k, uint32_t f) {
  if (k >= 31) return 0;  // 2^-31 * 2^30 = 1/2: every output below is 0 (t = -31 exactly: 0)
  const uint32_t hi = f >> 26;
  const int64_t lo = int64_t(f & 0x3ffffffu);  // r = lo / 2^32 < 2^-6
  // Horner in Q.36: every a * lo < 2^36 * 2^26 = 2^62.
  int64_t a = detail::kExp2Poly[3];
  a = detail::kExp2Poly[2] - rounding_shift_right(a * lo, 32);
  a = detail::kExp2Poly[1] - rounding_shift_right(a * lo, 32);
  a = detail::kExp2Poly[0] - rounding_shift_right(a * lo, 32);
  const int64_t p36 = (int64_t(1) << 36) - rounding_shift_right(a * lo, 32);  // 2^-r, Q.36
  const uint64_t p32 = uint64_t(rounding_shift_right(p36, 4));                 // <= 2^32
  const uint64_t prod = uint64_t(detail::kExp2Table[hi]) * p32;               // Q.63, <= 2^63
  return int32_t(rounding_shift_right_u64(prod, 33 + k));                     // shift <= 63
}

// 2^(t / 2^26) for t <= 0 in Q5.26 base-2 units, output Q1.30. t > 0 is clamped to 0.
// This is the form softmax uses (log2(e) is folded into the score multiplier).
inline int32_t exp2_neg_q26(int32_t t) {
  if (t > 0) t = 0;
  const int64_t u = -int64_t(t);  // [0, 2^31]
  const int32_t k = int32_t(u >> 26);
  const uint32_t f = uint32_t(u & 0x3ffffff) << 6;
  return exp2_neg_parts(k, f);
}

// exp(x / 2^26) for x <= 0 in Q5.26 natural units, output Q1.30. x > 0 is clamped to 0.
inline int32_t fixed_exp_q26(int32_t x) {
  if (x > 0) x = 0;
  const int64_t u = -int64_t(x);                                            // [0, 2^31]
  const int64_t u32 = rounding_shift_right(u * detail::kLog2eQ31, 25);      // < 2^63, Q.32
  const int64_t k = u32 >> 32;
  if (k >= 31) return 0;
  return exp2_neg_parts(int32_t(k), uint32_t(u32 & 0xffffffff));
}

}  // namespace vedet::quant
