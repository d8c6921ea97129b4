// Fixed-point reciprocal and reciprocal square root (integer only; see fixed_recip.h).
#include "vedet/quant/fixed_recip.h"

#include "vedet/quant/requant.h"
#include "vedet/quant/tables.h"

namespace vedet::quant {
namespace {

constexpr int64_t kOne30 = int64_t(1) << 30;
constexpr int64_t kOne31 = int64_t(1) << 31;

int64_t clamp_input(int64_t x) { return clamp_i64(x, 1, kRecipMaxInput); }

}  // namespace

FixedPoint fixed_reciprocal(int64_t x) {
  x = clamp_input(x);
  // Normalise: x ~= a * 2^(b - 30), a in [2^30, 2^31) (Q1.30 mantissa).
  int b = highest_bit(uint64_t(x));
  int64_t a;
  if (b <= 30) {
    a = x << (30 - b);
  } else {
    a = rounding_shift_right(x, b - 30);
    if (a == kOne31) {  // carry: x rounded up to the next power of two
      a = kOne30;
      b += 1;
    }
  }
  // 1/x = (2^61 / a) * 2^-(31 + b).
  if (a == kOne30) return FixedPoint{int32_t(kOne30), 30 + b};  // 2^61 / 2^30 = 2^31: renormalise

  // Seed: |1 - a y / 2^61| <= 2^-8 (table of the interval midpoints).
  int64_t y = detail::kRecipTable[(a >> 23) - 128];
  // Newton y += y (1 - a y / 2^61), residual e in Q.61; |e| <= 2^53 so e >> 24 < 2^29 and
  // y * (e >> 24) < 2^60. Two steps reach an error below one unit of y.
  for (int step = 0; step < 2; ++step) {
    const int64_t e = (int64_t(1) << 61) - a * y;
    y += rounding_shift_right(y * rounding_shift_right(e, 24), 37);
  }
  // Correction to the exactly rounded value M = floor(2^61 / a + 1/2), i.e. the M with
  // 0 <= 2^62 + a - 2 M a < 2a. Here 2 y a < 2^63 because y, a < 2^31.
  const int64_t r = ((int64_t(1) << 62) - 2 * y * a) + a;
  if (r < 0) {
    y -= 1;
  } else if (r >= 2 * a) {
    y += 1;
  }
  return FixedPoint{int32_t(y), 31 + b};
}

FixedPoint fixed_rsqrt(int64_t x) {
  x = clamp_input(x);
  // Normalise: x ~= A * 4^h with A = a / 2^30 in [1, 4) (Q2.30 mantissa, 31 or 32 significant
  // bits: exact for every x < 2^32).
  const int b = highest_bit(uint64_t(x));
  int h = b >> 1;
  const int s = 2 * h - 30;
  int64_t a;
  if (s <= 0) {
    a = x << -s;
  } else {
    a = rounding_shift_right(x, s);
    if (a == (int64_t(1) << 32)) {  // carry: A rounded up to 4
      a = kOne30;
      h += 1;
    }
  }
  // 1/sqrt(x) = (2^31 / sqrt(A)) * 2^-(31 + h).
  if (a == kOne30) return FixedPoint{int32_t(kOne30), 30 + h};  // A = 1: exactly 2^-h

  // Seed: relative error <= 2^-8 (table of the interval midpoints, 1/64 wide).
  int64_t y = detail::kRsqrtTable[(a >> 24) - 64];
  // Newton y += y (1 - A y^2) / 2 with y in Q0.31: y2 = y^2 in Q0.32; residual
  // e = (1 - A y^2) in Q.62 (a * y2 ~= 2^62: A y^2 <= 1.01 from the seed on, so < 2^63);
  // |e| <= 2^55, e >> 26 < 2^30 in Q.36, y * (e >> 26) < 2^61; y (Q.31) * e (Q.36) / 2 needs
  // a shift by 37 to give Q.31.
  for (int step = 0; step < 3; ++step) {
    const int64_t y2 = rounding_shift_right(y * y, 30);
    const int64_t e = (int64_t(1) << 62) - a * y2;
    y += rounding_shift_right(y * rounding_shift_right(e, 26), 37);
  }
  // 1/sqrt(A) is in (1/2, 1): keep the mantissa in [2^30, 2^31) (a clamp by at most one unit).
  y = clamp_i64(y, kOne30, kOne31 - 1);
  return FixedPoint{int32_t(y), 31 + h};
}

}  // namespace vedet::quant
