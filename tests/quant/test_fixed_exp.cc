// Fixed-point exp: error against double exp over the whole int32 input range.
#include <gtest/gtest.h>

#include <cmath>

#include "test_util.h"
#include "vedet/quant/fixed_exp.h"

namespace vedet::quant {
namespace {

// The documented bound: strictly less than one unit of Q1.30 (2^-30 ~ 9.3e-10) everywhere.
constexpr double kMaxErrorLsb = 1.0;

double ref_exp_q26(int64_t x) { return std::ldexp(std::exp(std::ldexp(double(x), -26)), 30); }
double ref_exp2_q26(int64_t t) { return std::ldexp(std::exp2(std::ldexp(double(t), -26)), 30); }

struct Sweep {
  double max_err = 0.0;
  int64_t worst = 0;
  int64_t count = 0;
  int64_t non_monotone = 0;
};

// Visits x = hi, hi - step, ... >= lo (descending) and lo itself.
template <typename F, typename R>
void sweep(int64_t hi, int64_t lo, int64_t step, F f, R ref, Sweep* s) {
  int32_t prev = INT32_MAX;
  auto visit = [&](int64_t x) {
    const int32_t y = f(int32_t(x));
    const double err = std::fabs(double(y) - ref(x));
    if (err > s->max_err) {
      s->max_err = err;
      s->worst = x;
    }
    if (y > prev) ++s->non_monotone;  // x decreases, so y must not increase
    prev = y;
    ++s->count;
  };
  for (int64_t x = hi; x >= lo; x -= step) visit(x);
  visit(lo);
}

TEST(FixedExp, ExactPoints) {
  EXPECT_EQ(fixed_exp_q26(0), kExpOne);
  EXPECT_EQ(exp2_neg_q26(0), kExpOne);
  EXPECT_EQ(fixed_exp_q26(1), kExpOne);          // positive inputs clamp to exp(0)
  EXPECT_EQ(fixed_exp_q26(INT32_MAX), kExpOne);
  EXPECT_EQ(exp2_neg_q26(INT32_MAX), kExpOne);
  EXPECT_EQ(fixed_exp_q26(INT32_MIN), 0);        // exp(-32) * 2^30 ~ 1.4e-5
  EXPECT_EQ(exp2_neg_q26(INT32_MIN), 0);         // 2^-32 * 2^30 = 0.25
  // Integer powers of two are exact in base 2: 2^-k * 2^30.
  for (int k = 0; k <= 30; ++k) {
    EXPECT_EQ(exp2_neg_q26(-(k << 26)), int32_t(1) << (30 - k)) << k;
  }
  EXPECT_EQ(exp2_neg_q26(-(30 << 26)), 1);
  EXPECT_EQ(exp2_neg_q26(-(31 << 26)), 0);  // exactly 1/2 lsb: defined as 0 (k >= 31)
  EXPECT_EQ(exp2_neg_q26(-(31 << 26) + 1), 1);
}

TEST(FixedExp, NearZeroDense) {
  Sweep s;
  sweep(0, -(int64_t(1) << 20), 1, fixed_exp_q26, ref_exp_q26, &s);
  qtest::report("fixed_exp_q26 max error near 0 (lsb Q1.30)", s.max_err);
  EXPECT_LT(s.max_err, kMaxErrorLsb) << "at x = " << s.worst;
  EXPECT_EQ(s.non_monotone, 0);
  EXPECT_EQ(fixed_exp_q26(-1), kExpOne - 16);  // 2^30 exp(-2^-26) = 2^30 - 16 + 1.2e-7
}

TEST(FixedExp, FullRangeStrided) {
  Sweep s;
  sweep(0, INT32_MIN, 2039, fixed_exp_q26, ref_exp_q26, &s);
  qtest::report("fixed_exp_q26 max error, strided full range (lsb Q1.30)", s.max_err);
  EXPECT_GT(s.count, 1000000);
  EXPECT_LT(s.max_err, kMaxErrorLsb) << "at x = " << s.worst;
  EXPECT_EQ(s.non_monotone, 0);
}

// The clip point: the largest input whose output is 0 (outputs are monotone).
TEST(FixedExp, ClipPoint) {
  int64_t lo = INT32_MIN, hi = 0;  // f(lo) == 0, f(hi) > 0
  while (hi - lo > 1) {
    const int64_t mid = lo + (hi - lo) / 2;
    (fixed_exp_q26(int32_t(mid)) == 0 ? lo : hi) = mid;
  }
  const double clip = std::ldexp(double(lo), -26);
  qtest::report("fixed_exp_q26 clip point (natural units)", clip);
  // Where 2^30 e^x crosses 1/2: x = ln(0.5 / 2^30) = -21.487.
  EXPECT_NEAR(clip, std::log(0.5 / std::ldexp(1.0, 30)), 1e-6);
  EXPECT_EQ(fixed_exp_q26(int32_t(lo + 1)), 1);
  for (int64_t x = lo; x >= INT32_MIN; x -= 65521) ASSERT_EQ(fixed_exp_q26(int32_t(x)), 0) << x;
  // -20 (the clip reported lossless for softmax) is still well represented.
  EXPECT_NEAR(fixed_exp_q26(-(20 << 26)), ref_exp_q26(-(int64_t(20) << 26)), kMaxErrorLsb);
}

TEST(FixedExp, Base2FullRangeAndTableEdges) {
  Sweep s;
  sweep(0, INT32_MIN, 2039, exp2_neg_q26, ref_exp2_q26, &s);
  EXPECT_EQ(s.non_monotone, 0);
  // Every table boundary (the 6-bit index changes every 2^20) and integer boundary, +-3.
  for (int64_t j = 0; j <= (int64_t(1) << 11); ++j) {
    for (int64_t d = -3; d <= 3; ++d) {
      const int64_t t = -(j << 20) + d;
      if (t > 0 || t < INT32_MIN) continue;
      const double err = std::fabs(exp2_neg_q26(int32_t(t)) - ref_exp2_q26(t));
      if (err > s.max_err) {
        s.max_err = err;
        s.worst = t;
      }
    }
  }
  qtest::report("exp2_neg_q26 max error (lsb Q1.30)", s.max_err);
  EXPECT_LT(s.max_err, kMaxErrorLsb) << "at t = " << s.worst;
}

TEST(FixedExp, PartsExtremeFractions) {
  for (int k = 0; k <= 40; ++k) {
    for (uint32_t f : {0u, 1u, 0x3ffffffu, 0x4000000u, 0x80000000u, 0xffffffffu}) {
      const double ref = std::ldexp(std::exp2(-(k + std::ldexp(double(f), -32))), 30);
      const int32_t y = exp2_neg_parts(k, f);
      if (k >= 31) {
        EXPECT_EQ(y, 0);
      } else {
        EXPECT_LT(std::fabs(y - ref), kMaxErrorLsb) << k << " " << f;
      }
    }
  }
}

}  // namespace
}  // namespace vedet::quant
