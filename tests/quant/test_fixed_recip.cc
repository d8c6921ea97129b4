// Fixed-point reciprocal and reciprocal square root over their whole input ranges.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "test_util.h"
#include "vedet/quant/fixed_recip.h"

namespace vedet::quant {
namespace {

// Documented bound of fixed_rsqrt: |mantissa - 2^exponent / sqrt(x)| in mantissa units.
constexpr double kRsqrtMaxErrorExact = 1.0;    // x < 2^32 (A exact)
constexpr double kRsqrtMaxErrorRounded = 1.5;  // x >= 2^32 (A rounded to 31/32 bits first)

int top_bit(uint64_t x) {
  int b = -1;
  while (x) {
    x >>= 1;
    ++b;
  }
  return b;
}

// The normative reciprocal, computed independently: a = x rounded to 31 significant bits
// (round half up, by division), then round_half_up(2^61 / a) by integer division.
FixedPoint ref_reciprocal(int64_t x) {
  int b = top_bit(uint64_t(x));
  uint64_t a;
  if (b <= 30) {
    a = uint64_t(x) * (uint64_t(1) << (30 - b));
  } else {
    const uint64_t d = uint64_t(1) << (b - 30);
    a = (uint64_t(x) + d / 2) / d;
    if (a == (uint64_t(1) << 31)) {
      a = uint64_t(1) << 30;
      ++b;
    }
  }
  if (a == (uint64_t(1) << 30)) return FixedPoint{1 << 30, 30 + b};
  const uint64_t m = ((uint64_t(1) << 62) + a) / (2 * a);  // floor(2^61 / a + 1/2)
  return FixedPoint{int32_t(m), 31 + b};
}

std::vector<int64_t> interesting_inputs() {
  std::vector<int64_t> xs;
  for (int b = 0; b <= 62; ++b) {
    const int64_t p = int64_t(1) << b;
    for (int64_t d = -3; d <= 3; ++d) {
      const int64_t x = p + d;
      if (x >= 1 && x <= (int64_t(1) << 62)) xs.push_back(x);
    }
    // Values that round up to the next power of two when normalised to 31 bits.
    if (b > 31) xs.push_back((int64_t(1) << b) - (int64_t(1) << (b - 32)));
  }
  std::mt19937_64 rng(42);
  for (int i = 0; i < 400000; ++i) {
    const int b = int(rng() % 62);  // [2^b, 2^(b+1)) inside [1, 2^62)
    const int64_t x = int64_t((uint64_t(1) << b) | (rng() & ((uint64_t(1) << b) - 1)));
    xs.push_back(x);
  }
  return xs;
}

void check_reciprocal(int64_t x) {
  const FixedPoint r = fixed_reciprocal(x);
  const FixedPoint ref = ref_reciprocal(x);
  ASSERT_EQ(r.mantissa, ref.mantissa) << x;
  ASSERT_EQ(r.exponent, ref.exponent) << x;
  ASSERT_GE(r.mantissa, 1 << 30);
  const long double value = std::ldexp((long double)r.mantissa, -r.exponent);
  const long double rel = std::fabs(value * (long double)x - 1.0L);
  ASSERT_LE(rel, x < (int64_t(1) << 31) ? std::ldexp(1.0L, -31) : std::ldexp(1.0L, -30)) << x;
}

TEST(FixedReciprocal, PowersOfTwoNeighboursAndRandom) {
  for (int64_t x : interesting_inputs()) check_reciprocal(x);
}

// Every mantissa a in [2^30, 2^31) with a stride (x = a: no input rounding), plus both ends.
TEST(FixedReciprocal, MantissaSweep) {
  for (int64_t a = int64_t(1) << 30; a < (int64_t(1) << 31); a += 997) check_reciprocal(a);
  check_reciprocal((int64_t(1) << 31) - 1);
  for (int64_t x = 1; x <= 70000; ++x) check_reciprocal(x);  // every small sum
}

TEST(FixedReciprocal, KnownValuesAndClamp) {
  FixedPoint r = fixed_reciprocal(1);
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 30);
  r = fixed_reciprocal(3);  // 2^61 / (3 * 2^29) = 2^32 / 3 = 1431655765.33
  EXPECT_EQ(r.mantissa, 1431655765);
  EXPECT_EQ(r.exponent, 32);
  r = fixed_reciprocal(0);  // clamped to 1
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 30);
  r = fixed_reciprocal(INT64_MAX);  // clamped to 2^62
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 92);
}

void check_rsqrt(int64_t x, double* worst_exact, double* worst_rounded) {
  const FixedPoint r = fixed_rsqrt(x);
  ASSERT_GE(r.mantissa, 1 << 30) << x;
  ASSERT_GE(r.exponent, 30);
  ASSERT_LE(r.exponent, 62);
  const double ref = std::ldexp(1.0, r.exponent) / std::sqrt(double(x));  // 2^-53 relative
  const double err = std::fabs(double(r.mantissa) - ref);
  if (x < (int64_t(1) << 32)) {
    *worst_exact = std::fmax(*worst_exact, err);
    ASSERT_LE(err, kRsqrtMaxErrorExact) << x;
  } else {
    *worst_rounded = std::fmax(*worst_rounded, err);
    ASSERT_LE(err, kRsqrtMaxErrorRounded) << x;
  }
}

TEST(FixedRsqrt, PowersOfTwoNeighboursAndRandom) {
  double we = 0.0, wr = 0.0;
  for (int64_t x : interesting_inputs()) check_rsqrt(x, &we, &wr);
  qtest::report("fixed_rsqrt max error x < 2^32 (mantissa units), sample", we);
  qtest::report("fixed_rsqrt max error x >= 2^32 (mantissa units)", wr);
}

// Every A in [1, 4) at Q2.30 with a stride (x in [2^30, 2^32): both parities of the exponent,
// no input rounding), every small x.
TEST(FixedRsqrt, MantissaSweep) {
  double we = 0.0, wr = 0.0;
  for (int64_t a = int64_t(1) << 30; a < (int64_t(1) << 32); a += 2039) check_rsqrt(a, &we, &wr);
  check_rsqrt((int64_t(1) << 32) - 1, &we, &wr);
  for (int64_t x = 1; x <= 200000; ++x) check_rsqrt(x, &we, &wr);
  qtest::report("fixed_rsqrt max error x < 2^32 (mantissa units)", we);
}

TEST(FixedRsqrt, KnownValues) {
  FixedPoint r = fixed_rsqrt(1);
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 30);
  r = fixed_rsqrt(4);
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 31);
  r = fixed_rsqrt(int64_t(1) << 62);
  EXPECT_EQ(r.mantissa, 1 << 30);
  EXPECT_EQ(r.exponent, 61);
  r = fixed_rsqrt(2);  // 2^31 / sqrt(2) = 1518500249.988
  EXPECT_EQ(r.exponent, 31);
  EXPECT_NEAR(r.mantissa, 1518500250, 1);
}

}  // namespace
}  // namespace vedet::quant
