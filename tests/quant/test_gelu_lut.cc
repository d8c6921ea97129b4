// GELU table: all 256 entries against an independent long-double erf GELU (exhaustive).
#include <gtest/gtest.h>

#include <cmath>

#include "test_util.h"
#include "vedet/quant/gelu_lut.h"

namespace vedet::quant {
namespace {

long double ref_gelu(long double x) {
  return 0.5L * x * (1.0L + std::erf(x / std::sqrt(2.0L)));
}

struct Quant {
  double in_scale;
  int32_t in_zp;
  double out_scale;
  int32_t out_zp;
};

TEST(GeluLut, EveryEntryExhaustive) {
  const Quant cases[] = {
      {0.05, 0, 0.05, 0},       {8.0 / 127, 0, 6.0 / 127, -100}, {0.02, -20, 0.01, -110},
      {0.1, 30, 0.05, 5},       {0.5, 0, 0.25, 0},               {0.003, 0, 0.002, 0},
      {0.07, 127, 0.01, -128},  {0.07, -128, 0.03, 127},
  };
  int ties = 0;
  for (const Quant& k : cases) {
    Int8Lut lut;
    ASSERT_TRUE(build_gelu_lut(k.in_scale, k.in_zp, k.out_scale, k.out_zp, &lut));
    for (int q = -128; q <= 127; ++q) {
      const long double x = (long double)k.in_scale * (q - k.in_zp);
      const long double v = ref_gelu(x) / k.out_scale;
      const long double r = std::floor(v + 0.5L);
      const int64_t expect = qtest::ref_clamp(int64_t(r) + k.out_zp, -128, 127);
      const int got = lut_lookup(lut, int8_t(q));
      if (std::fabs(v - std::floor(v) - 0.5L) < 1e-9L) {  // a tie within double's reach
        ++ties;
        EXPECT_LE(std::llabs(got - expect), 1) << q;
      } else {
        EXPECT_EQ(got, expect) << "q " << q << " scale " << k.in_scale << " v " << double(v);
      }
    }
    // lut_apply over every byte, in place.
    int8_t all[256];
    for (int i = 0; i < 256; ++i) all[i] = int8_t(i - 128);
    lut_apply(lut, all, all, 256);
    for (int i = 0; i < 256; ++i) ASSERT_EQ(all[i], lut.table[i]);
  }
  qtest::report("gelu table entries at exact ties", ties);
}

TEST(GeluLut, KnownGeluValues) {
  // Phi(1) = 0.841344746068543, so gelu(1) = 0.841344746068543, gelu(-1) = -0.158655253931457.
  EXPECT_NEAR(gelu_erf(1.0), 0.841344746068543, 1e-15);
  EXPECT_NEAR(gelu_erf(-1.0), -0.158655253931457, 1e-15);
  EXPECT_EQ(gelu_erf(0.0), 0.0);
  EXPECT_NEAR(gelu_erf(3.0), 3.0 * 0.998650101968370, 1e-14);
  // The tanh approximation differs from the erf form by ~1e-4 here: make sure it is not used.
  const double x = 1.5;
  const double tanh_form =
      0.5 * x * (1 + std::tanh(std::sqrt(2 / 3.14159265358979323846) * (x + 0.044715 * x * x * x)));
  EXPECT_GT(std::fabs(gelu_erf(x) - tanh_form), 1e-5);
}

TEST(GeluLut, RejectsBadQuantisation) {
  Int8Lut lut;
  EXPECT_FALSE(build_gelu_lut(0.0, 0, 0.1, 0, &lut));
  EXPECT_FALSE(build_gelu_lut(0.1, 0, -0.1, 0, &lut));
  EXPECT_FALSE(build_gelu_lut(0.1, 128, 0.1, 0, &lut));
  EXPECT_FALSE(build_gelu_lut(0.1, 0, 0.1, -129, &lut));
  EXPECT_FALSE(build_gelu_lut(std::nan(""), 0, 0.1, 0, &lut));
}

}  // namespace
}  // namespace vedet::quant
