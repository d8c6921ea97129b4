// Rounding and requantisation: every edge of the one rounding rule, against exact references.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>

#include "test_util.h"
#include "vedet/quant/requant.h"

namespace vedet::quant {
namespace {

using qtest::ref_clamp;
using qtest::ref_round_mul;

QuantMultiplier parts(int32_t m, int32_t shift) {
  QuantMultiplier q;
  EXPECT_TRUE(QuantMultiplier::from_parts(m, shift, &q)) << m << " " << shift;
  return q;
}

// n = 31 - shift; with M = 2^30 and n = 31 the value is acc / 2.
TEST(Requant, HalfCasesRoundTowardPlusInfinity) {
  const QuantMultiplier half = parts(1 << 30, 0);
  ASSERT_EQ(half.right_shift(), 31);
  EXPECT_EQ(requantize(1, half), 1);     // 0.5 -> 1
  EXPECT_EQ(requantize(-1, half), 0);    // -0.5 -> 0
  EXPECT_EQ(requantize(3, half), 2);     // 1.5 -> 2
  EXPECT_EQ(requantize(-3, half), -1);   // -1.5 -> -1
  EXPECT_EQ(requantize(5, half), 3);     // 2.5 -> 3
  EXPECT_EQ(requantize(-5, half), -2);   // -2.5 -> -2
  EXPECT_EQ(requantize(2, half), 1);
  EXPECT_EQ(requantize(-2, half), -1);
  EXPECT_EQ(requantize(0, half), 0);
  EXPECT_EQ(requantize(INT32_MAX, half), 1073741824);   // 1073741823.5 -> up
  EXPECT_EQ(requantize(INT32_MIN, half), -1073741824);  // exact
  // Just below / above a tie: M = 2^30 + 1, n = 31: acc * (1/2 + 2^-31).
  const QuantMultiplier above = parts((1 << 30) + 1, 0);
  EXPECT_EQ(requantize(-1, above), -1);  // -0.5 - 2^-31 -> -1
  EXPECT_EQ(requantize(1, above), 1);
  const QuantMultiplier below = parts(0x7fffffff, -1);  // (2^31 - 1) * 2^-32 = 1/2 - 2^-32
  EXPECT_EQ(requantize(1, below), 0);    // 0.5 - 2^-32 -> 0
  EXPECT_EQ(requantize(-1, below), 0);   // -0.5 + 2^-32 -> 0
  EXPECT_EQ(requantize(3, below), 1);    // 1.5 - 3*2^-32 -> 1
  EXPECT_EQ(requantize(-3, below), -1);
}

TEST(Requant, ExtremeShifts) {
  // n = 1 (shift 30): scale M / 2.
  const QuantMultiplier n1 = parts(1 << 30, 30);
  ASSERT_EQ(n1.right_shift(), 1);
  EXPECT_EQ(requantize_wide(1, n1), int64_t(1) << 29);
  EXPECT_EQ(requantize_wide(INT32_MIN, n1), -(int64_t(1) << 60));
  EXPECT_EQ(requantize(INT32_MAX, n1), INT32_MAX);  // saturates
  EXPECT_EQ(requantize(INT32_MIN, n1), INT32_MIN);
  const QuantMultiplier n1max = parts(0x7fffffff, 30);
  EXPECT_EQ(requantize_wide(INT32_MAX, n1max), ref_round_mul(INT32_MAX, 0x7fffffff, 1));
  EXPECT_EQ(requantize_wide(INT32_MIN, n1max), ref_round_mul(INT32_MIN, 0x7fffffff, 1));
  EXPECT_EQ(requantize_wide(-1, n1max), -1073741823);  // -(2^31-1)/2 = -1073741823.5 -> up

  // n = 62 (shift -31): scale in [2^-32, 2^-31).
  const QuantMultiplier n62 = parts(0x7fffffff, -31);
  ASSERT_EQ(n62.right_shift(), 62);
  EXPECT_EQ(requantize(INT32_MIN, n62), -1);  // -(2^62 - 2^31) / 2^62 = -1 + 2^-31 -> -1
  EXPECT_EQ(requantize(INT32_MAX, n62), 1);   // (2^31-1)^2 / 2^62 ~ 1 - 2^-30 -> 1
  EXPECT_EQ(requantize(1 << 30, n62), 0);     // 0.5 - 2^-32 -> 0
  const QuantMultiplier n62min = parts(1 << 30, -31);
  EXPECT_EQ(requantize(INT32_MIN, n62min), 0);   // exactly -0.5 -> 0
  EXPECT_EQ(requantize(INT32_MAX, n62min), 0);   // 0.5 - 2^-32 -> 0
  EXPECT_EQ(requantize(-INT32_MAX, n62min), 0);
}

TEST(Requant, MatchesExactReferenceRandom) {
  std::mt19937_64 rng(1234);
  std::uniform_int_distribution<int32_t> acc_d(INT32_MIN, INT32_MAX);
  std::uniform_int_distribution<int32_t> m_d(1 << 30, 0x7fffffff);
  std::uniform_int_distribution<int> n_d(1, 62);
  std::uniform_int_distribution<int32_t> small_d(-70000, 70000);
  for (int i = 0; i < 2000000; ++i) {
    const int32_t acc = (i & 1) ? acc_d(rng) : small_d(rng);
    const int32_t m = (i % 7 == 0) ? ((i & 2) ? (1 << 30) : 0x7fffffff) : m_d(rng);
    const int n = n_d(rng);
    const QuantMultiplier q = QuantMultiplier::make_unchecked(m, 31 - n);
    const int64_t ref = ref_round_mul(acc, m, n);
    ASSERT_EQ(requantize_wide(acc, q), ref) << acc << " " << m << " " << n;
    ASSERT_EQ(requantize(acc, q), ref_clamp(ref, INT32_MIN, INT32_MAX));
    const int32_t zp = int32_t(i % 37) - 18;
    ASSERT_EQ(requantize_to_int8(acc, q, zp), ref_clamp(ref + zp, -128, 127));
    ASSERT_EQ(requantize_to_int16(acc, q, zp), ref_clamp(ref + zp, -32768, 32767));
    ASSERT_EQ(requantize_clamped(acc, q, zp, zp, 127), ref_clamp(ref + zp, zp, 127));
  }
}

// int64 accumulators: exact against the 128-bit reference over |acc| < 2^62.
TEST(Requant, Int64AccumulatorMatchesExactReference) {
  std::mt19937_64 rng(4321);
  std::uniform_int_distribution<int32_t> m_d(1 << 30, 0x7fffffff);
  std::uniform_int_distribution<int> n_d(1, 62);
  for (int i = 0; i < 1000000; ++i) {
    const int bits = int(rng() % 62);  // |acc| < 2^bits
    int64_t acc = int64_t(rng() & ((uint64_t(1) << bits) - 1));
    if (rng() & 1) acc = -acc;
    if (i % 11 == 0) acc = (i & 1) ? (int64_t(1) << 62) - 1 : -(int64_t(1) << 62) + 1;
    if (i % 13 == 0) acc = (i & 1) ? int64_t(INT32_MAX) + 1 : int64_t(INT32_MIN) - 1;
    const int32_t m = (i % 7 == 0) ? ((i & 2) ? (1 << 30) : 0x7fffffff) : m_d(rng);
    const int n = (i % 5 == 0) ? 31 + int(rng() % 32) : n_d(rng);
    const QuantMultiplier q = QuantMultiplier::make_unchecked(m, 31 - n);
    const int64_t ref = ref_clamp(ref_round_mul(acc, m, n), INT32_MIN, INT32_MAX);
    ASSERT_EQ(requantize_i64(acc, q), ref) << acc << " " << m << " " << n;
    ASSERT_EQ(requantize_i64_to_int8(acc, q, 5), ref_clamp(ref + 5, -128, 127));
  }
  // Ties with a 64-bit accumulator: acc * 2^30 / 2^62 = acc / 2^32.
  const QuantMultiplier q = parts(1 << 30, -31);
  EXPECT_EQ(requantize_i64(int64_t(3) << 31, q), 2);     // 1.5 -> 2
  EXPECT_EQ(requantize_i64(-(int64_t(3) << 31), q), -1);  // -1.5 -> -1
  EXPECT_EQ(requantize_i64(-(int64_t(5) << 31), q), -2);  // -2.5 -> -2
  EXPECT_EQ(requantize_i64(int64_t(1) << 61, QuantMultiplier()), 0);
}

TEST(Requant, SaturationInt8Int16) {
  const QuantMultiplier one = parts(1 << 30, 1);  // scale 1
  EXPECT_EQ(requantize_to_int8(127, one, 0), 127);
  EXPECT_EQ(requantize_to_int8(128, one, 0), 127);
  EXPECT_EQ(requantize_to_int8(-128, one, 0), -128);
  EXPECT_EQ(requantize_to_int8(-129, one, 0), -128);
  EXPECT_EQ(requantize_to_int8(100, one, 27), 127);
  EXPECT_EQ(requantize_to_int8(100, one, 28), 127);
  EXPECT_EQ(requantize_to_int8(-100, one, -28), -128);
  EXPECT_EQ(requantize_to_int8(INT32_MAX, one, -128), 127);
  EXPECT_EQ(requantize_to_int8(INT32_MIN, one, 127), -128);
  EXPECT_EQ(requantize_to_int16(32767, one, 0), 32767);
  EXPECT_EQ(requantize_to_int16(32768, one, 0), 32767);
  EXPECT_EQ(requantize_to_int16(-32769, one, 0), -32768);
  EXPECT_EQ(requantize_to_int16(INT32_MIN, one, 5), -32768);
  // Large scale: the 64-bit result is far outside int32, the clamp still holds.
  const QuantMultiplier big = parts(0x7fffffff, 30);
  EXPECT_EQ(requantize_to_int8(-1, big, 100), -128);
  EXPECT_EQ(requantize_to_int8(1, big, -100), 127);
}

TEST(Requant, RoundingShiftRight) {
  EXPECT_EQ(rounding_shift_right(5, 0), 5);
  EXPECT_EQ(rounding_shift_right(1, 1), 1);
  EXPECT_EQ(rounding_shift_right(-1, 1), 0);
  EXPECT_EQ(rounding_shift_right(-3, 1), -1);
  EXPECT_EQ(rounding_shift_right(-5, 1), -2);
  EXPECT_EQ(rounding_shift_right(-6, 2), -1);  // -1.5 -> -1
  EXPECT_EQ(rounding_shift_right(-7, 2), -2);  // -1.75 -> -2
  EXPECT_EQ(rounding_shift_right(int64_t(1) << 62, 62), 1);
  EXPECT_EQ(rounding_shift_right(-(int64_t(1) << 62), 62), -1);
  EXPECT_EQ(rounding_shift_right(int64_t(1) << 61, 62), 1);     // 0.5 -> 1
  EXPECT_EQ(rounding_shift_right(-(int64_t(1) << 61), 62), 0);  // -0.5 -> 0
  std::mt19937_64 rng(99);
  for (int i = 0; i < 200000; ++i) {
    const int n = int(rng() % 63);
    const int64_t x = int64_t(rng() >> 1) - (int64_t(1) << 62);
    ASSERT_EQ(rounding_shift_right(x, n), ref_round_mul(x, 1, n)) << x << " " << n;
  }
  EXPECT_EQ(rounding_shift_right_u64(uint64_t(1) << 63, 63), 1u);
  EXPECT_EQ(rounding_shift_right_u64((uint64_t(1) << 62) - 1, 63), 0u);
  EXPECT_EQ(rounding_shift_right_u64(uint64_t(1) << 62, 63), 1u);  // 0.5 -> 1
}

TEST(Requant, HighestBit) {
  for (int b = 0; b < 64; ++b) {
    EXPECT_EQ(highest_bit(uint64_t(1) << b), b);
    EXPECT_EQ(highest_bit((uint64_t(1) << b) | 1), b);
    if (b > 0) {
      EXPECT_EQ(highest_bit((uint64_t(1) << b) - 1), b - 1);
    }
  }
}

TEST(QuantMultiplier, InvariantEnforced) {
  QuantMultiplier q;
  EXPECT_TRUE(q.is_zero());
  EXPECT_EQ(requantize(INT32_MIN, q), 0);
  EXPECT_EQ(requantize(INT32_MAX, q), 0);
  EXPECT_FALSE(QuantMultiplier::from_parts((1 << 30) - 1, 0, &q));  // below range
  EXPECT_FALSE(QuantMultiplier::from_parts(-5, 0, &q));
  EXPECT_FALSE(QuantMultiplier::from_parts(1 << 30, 31, &q));   // n = 0
  EXPECT_FALSE(QuantMultiplier::from_parts(1 << 30, -32, &q));  // n = 63
  // Shifts at the ends of int32 (a corrupted model file): refused, no overflow computing n (found
  // by the model loader's sweep over a model with an image network, under UBSan).
  EXPECT_FALSE(QuantMultiplier::from_parts(1 << 30, INT32_MIN, &q));
  EXPECT_FALSE(QuantMultiplier::from_parts(1 << 30, INT32_MIN + 1, &q));
  EXPECT_FALSE(QuantMultiplier::from_parts(1 << 30, INT32_MAX, &q));
  EXPECT_TRUE(QuantMultiplier::from_parts(1 << 30, 30, &q));    // n = 1
  EXPECT_TRUE(QuantMultiplier::from_parts(0x7fffffff, -31, &q));  // n = 62
  EXPECT_TRUE(QuantMultiplier::from_parts(0, 12345, &q));       // zero multiplier
  EXPECT_TRUE(q.is_zero());
}

TEST(QuantMultiplier, QuantizeKnownValues) {
  QuantMultiplier q = quantize_multiplier(1.0);
  EXPECT_EQ(q.multiplier(), 1 << 30);
  EXPECT_EQ(q.shift(), 1);
  EXPECT_EQ(q.right_shift(), 30);
  q = quantize_multiplier(0.5);
  EXPECT_EQ(q.multiplier(), 1 << 30);
  EXPECT_EQ(q.shift(), 0);
  q = quantize_multiplier(0.75);
  EXPECT_EQ(q.multiplier(), 1610612736);
  EXPECT_EQ(q.shift(), 0);
  // Carry: 1 - 2^-40 rounds to 2^31 * 2^-31 -> renormalised to 2^30 with shift 1.
  q = quantize_multiplier(1.0 - std::ldexp(1.0, -40));
  EXPECT_EQ(q.multiplier(), 1 << 30);
  EXPECT_EQ(q.shift(), 1);
  // Exact tie (2^30 + 1/2) * 2^-31 -> half up.
  q = quantize_multiplier(std::ldexp((1 << 30) + 0.5, -31));
  EXPECT_EQ(q.multiplier(), (1 << 30) + 1);
  EXPECT_EQ(q.shift(), 0);
  q = quantize_multiplier(std::ldexp((1 << 30) + 0.4999, -31));
  EXPECT_EQ(q.multiplier(), 1 << 30);
  // Range ends.
  q = quantize_multiplier(std::ldexp(1.0, -32));
  EXPECT_EQ(q.multiplier(), 1 << 30);
  EXPECT_EQ(q.right_shift(), 62);
  q = quantize_multiplier(std::ldexp(1.0, -32) * (1 - 1e-15));
  EXPECT_TRUE(q.is_zero());
  q = quantize_multiplier(0.0);
  EXPECT_TRUE(q.is_zero());
  q = quantize_multiplier(std::ldexp(1.0, 30) - 0.5);  // (2^31 - 1) * 2^-1
  EXPECT_EQ(q.multiplier(), 0x7fffffff);
  EXPECT_EQ(q.right_shift(), 1);
  EXPECT_FALSE(try_quantize_multiplier(std::ldexp(1.0, 30) - 0.25, &q));  // carries to n = 0
  EXPECT_FALSE(try_quantize_multiplier(std::ldexp(1.0, 30), &q));
  EXPECT_FALSE(try_quantize_multiplier(-1e-3, &q));
  EXPECT_FALSE(try_quantize_multiplier(std::nan(""), &q));
  EXPECT_FALSE(try_quantize_multiplier(std::numeric_limits<double>::infinity(), &q));
}

// |M 2^-n - s| <= 2^-(n+1), M in range, over random scales spanning the whole valid range.
TEST(QuantMultiplier, QuantizeErrorBound) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> log2s(-32.0, 30.0);
  double worst_rel = 0.0;
  for (int i = 0; i < 200000; ++i) {
    const double s = std::exp2(log2s(rng));
    QuantMultiplier q;
    if (!try_quantize_multiplier(s, &q)) {
      ASSERT_GE(s, std::ldexp(1.0, 30) - 0.25);
      continue;
    }
    if (s < std::ldexp(1.0, -32)) {
      ASSERT_TRUE(q.is_zero());
      continue;
    }
    ASSERT_GE(q.multiplier(), 1 << 30);
    ASSERT_GE(q.right_shift(), 1);
    ASSERT_LE(q.right_shift(), 62);
    const long double approx = std::ldexp((long double)q.multiplier(), -q.right_shift());
    const long double err = std::fabs(approx - (long double)s);
    ASSERT_LE(err, std::ldexp((long double)1, -(q.right_shift() + 1))) << s;
    worst_rel = std::fmax(worst_rel, double(err / s));
  }
  qtest::report("quantize_multiplier max relative error", worst_rel);
  EXPECT_LE(worst_rel, std::ldexp(1.0, -31));
}

// requantize(acc, quantize_multiplier(s)) is round_half_up(acc * s) up to the multiplier's
// 2^-31 relative error: it may differ by one only when acc * s is within |acc * s| 2^-31 of a tie.
TEST(QuantMultiplier, RequantizeMatchesRealScale) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> log2s(-20.0, 4.0);
  std::uniform_int_distribution<int32_t> acc_d(-(1 << 24), 1 << 24);
  for (int i = 0; i < 300000; ++i) {
    const double s = std::exp2(log2s(rng));
    const int32_t acc = acc_d(rng);
    const QuantMultiplier q = quantize_multiplier(s);
    const long double v = (long double)acc * s;
    const long double r = std::floor(v + 0.5L);
    const int64_t got = requantize_wide(acc, q);
    const long double tie_distance = std::fabs(v - std::floor(v) - 0.5L);
    if (tie_distance > std::fabs(v) * std::ldexp(1.0L, -30) + 1e-12L) {
      ASSERT_EQ(got, int64_t(r)) << acc << " " << s;
    } else {
      ASSERT_LE(std::fabs((long double)got - r), 1.0L);
    }
  }
}

TEST(HostRounding, RoundHalfUp) {
  EXPECT_EQ(round_half_up(0.5), 1);
  EXPECT_EQ(round_half_up(-0.5), 0);
  EXPECT_EQ(round_half_up(1.5), 2);
  EXPECT_EQ(round_half_up(-1.5), -1);
  EXPECT_EQ(round_half_up(2.5), 3);
  EXPECT_EQ(round_half_up(-2.5), -2);
  EXPECT_EQ(round_half_up(0.49999999999999994), 0);  // x + 0.5 would round to 1.0
  EXPECT_EQ(round_half_up(-0.49999999999999994), 0);
  EXPECT_EQ(round_half_up(-0.50000000000000011), -1);
  EXPECT_EQ(round_half_up(4503599627370497.0), 4503599627370497);  // 2^52 + 1
  EXPECT_EQ(round_half_up(1e300), INT64_MAX);
  EXPECT_EQ(round_half_up(-1e300), INT64_MIN);
  EXPECT_EQ(round_half_up(std::nan("")), 0);
  EXPECT_EQ(quantize_value(0.25, 0.5, 3, -128, 127), 4);    // 0.5 -> 1, + 3
  EXPECT_EQ(quantize_value(-0.25, 0.5, 3, -128, 127), 3);   // -0.5 -> 0, + 3
  EXPECT_EQ(quantize_value(1e9, 0.5, 0, kWeightMin, kWeightMax), 127);
  EXPECT_EQ(quantize_value(-1e9, 0.5, 0, kWeightMin, kWeightMax), -127);
}

// The runtime's inline int8 quantiser equals quantize_value on every finite input: random
// values over many magnitudes, exact half-way points and their neighbours, the clamp edges,
// infinities of the quotient's range, and zero points across the int8 range.
TEST(Quantize, Int8InlineEqualsQuantizeValue) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const double scales[] = {1.0, 0.5, 0.0308501, 1e-3, 3.7, 1e-30, 1e30, 0.1};
  size_t checked = 0;
  for (double s : scales)
    for (int zp : {-128, -127, -5, 0, 3, 126, 127}) {
      auto check = [&](double x) {
        ASSERT_EQ(int(quantize_to_int8(x, s, zp)), quantize_value(x, s, zp, -128, 127))
            << "x " << x << " scale " << s << " zp " << zp;
        ++checked;
      };
      for (int i = 0; i < 4000; ++i) check(unit(rng) * std::ldexp(1.0, int(rng() % 24) - 8) * 200 * s);
      for (int k = -300; k <= 300; ++k) {
        const double h = (k + 0.5) * s;  // a half-way point (up to the product's rounding)
        for (double x : {h, std::nextafter(h, 1e300), std::nextafter(h, -1e300), double(k) * s})
          check(x);
      }
      for (double x : {0.0, -0.0, 1e300, -1e300, 1023.5 * s, -1024.5 * s, 1024.5 * s,
                       std::numeric_limits<double>::max(), -std::numeric_limits<double>::max(),
                       std::numeric_limits<double>::denorm_min()})
        check(x);
    }
  EXPECT_GT(checked, 200000u);
  // Non-finite: any value in range, no undefined behaviour (the caller rejects the frame).
  (void)quantize_to_int8(std::nan(""), 0.5, 0);
  (void)quantize_to_int8(HUGE_VAL, 0.5, 0);
}

}  // namespace
}  // namespace vedet::quant
