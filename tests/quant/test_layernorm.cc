// Integer LayerNorm against a double-precision LayerNorm of the dequantised input.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "test_util.h"
#include "vedet/quant/layernorm.h"

namespace vedet::quant {
namespace {

constexpr double kEps = 1e-5;

struct Case {
  int32_t channels;
  int input_bits;
  double in_scale;
  int32_t in_zp;
  double spread;      // standard deviation of the input in integer steps
  double out_scale;
  int32_t out_zp;
};

struct Stats {
  int64_t values = 0;
  int64_t off_by_one = 0;   // differs from the correctly rounded double result by one step
  int64_t near_ties = 0;    // double result within the tolerance of a rounding tie
  double max_real_error = 0.0;  // |out - double result| in output steps (incl. the final rounding)
};

// Double-precision LayerNorm (population variance, as torch) in output steps, before rounding.
std::vector<double> ref_layernorm(const std::vector<double>& x, const std::vector<float>& g,
                                  const std::vector<float>& b, double out_scale, int32_t out_zp) {
  const size_t c = x.size();
  double mean = 0.0;
  for (double v : x) mean += v;
  mean /= double(c);
  double var = 0.0;
  for (double v : x) var += (v - mean) * (v - mean);
  var /= double(c);
  const double inv = 1.0 / std::sqrt(var + kEps);
  std::vector<double> y(c);
  for (size_t i = 0; i < c; ++i) {
    y[i] = ((x[i] - mean) * inv * double(g[i]) + double(b[i])) / out_scale + out_zp;
  }
  return y;
}

template <typename In, typename Out>
void run_case(const Case& k, int rows, uint64_t seed, Stats* st) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::uniform_real_distribution<double> ud(0.5, 1.5);
  const int32_t c = k.channels;
  std::vector<float> gamma(static_cast<size_t>(c)), beta(static_cast<size_t>(c));
  for (int32_t i = 0; i < c; ++i) {
    gamma[size_t(i)] = float((i % 5 == 0 ? -1.0 : 1.0) * ud(rng));
    beta[size_t(i)] = float(0.3 * nd(rng));
  }
  LayerNormQuantized q;
  ASSERT_TRUE(prepare_layernorm(gamma.data(), beta.data(), c, k.in_scale, k.out_scale, k.out_zp,
                                k.input_bits, kEps, &q));
  const LayerNormParams p = q.params();
  const int64_t in_lo = sizeof(In) == 1 ? -128 : -32768, in_hi = sizeof(In) == 1 ? 127 : 32767;
  const int64_t out_lo = sizeof(Out) == 1 ? -128 : -32768, out_hi = sizeof(Out) == 1 ? 127 : 32767;
  std::vector<In> in(static_cast<size_t>(c));
  std::vector<Out> out(static_cast<size_t>(c));
  std::vector<double> x(static_cast<size_t>(c));
  for (int r = 0; r < rows; ++r) {
    const double centre = k.in_zp + 3.0 * nd(rng);
    for (int32_t i = 0; i < c; ++i) {
      double v = std::round(centre + k.spread * nd(rng));
      if (i == 3 && r % 4 == 0) v = centre + 12 * k.spread;  // an outlier channel
      in[size_t(i)] = In(qtest::ref_clamp(int64_t(v), in_lo, in_hi));
      x[size_t(i)] = k.in_scale * double(int64_t(in[size_t(i)]) - k.in_zp);
    }
    layernorm(in.data(), out.data(), p);
    const std::vector<double> y = ref_layernorm(x, gamma, beta, k.out_scale, k.out_zp);
    for (int32_t i = 0; i < c; ++i) {
      const double yi = y[size_t(i)];
      const int64_t expect = qtest::ref_clamp(int64_t(std::floor(yi + 0.5)), out_lo, out_hi);
      const int64_t got = out[size_t(i)];
      ++st->values;
      const double frac = yi - std::floor(yi);
      // int8 output: our deviations are ~1e-5 step; int16 output (65536 x finer): ~1e-3 step.
      const double tie_tol = sizeof(Out) == 1 ? 1e-4 : 2e-3;
      const bool near_tie = std::fabs(frac - 0.5) < tie_tol;
      st->near_ties += near_tie;
      if (got != expect) {
        ++st->off_by_one;
        ASSERT_LE(std::llabs(got - expect), 1) << "row " << r << " ch " << i << " y " << yi;
        ASSERT_TRUE(near_tie) << "row " << r << " ch " << i << " y " << yi << " got " << got;
      }
      if (expect > out_lo && expect < out_hi) {
        st->max_real_error = std::fmax(st->max_real_error, std::fabs(double(got) - yi));
      }
    }
  }
}

TEST(LayerNorm, Int8RandomSeveralScales) {
  const Case cases[] = {
      {256, 8, 0.002, 0, 20.0, 4.0 / 127, 0},     // small activations
      {256, 8, 0.05, -7, 30.0, 5.0 / 127, 3},     // typical, asymmetric input and output
      {256, 8, 0.8, 10, 25.0, 3.0 / 127, -10},    // large input scale (eps term E ~ 1)
      {256, 8, 0.05, 0, 1.0, 4.0 / 127, 0},       // nearly constant rows (eps matters)
      {256, 8, 0.05, 0, 60.0, 1.5 / 127, 0},      // many saturated outputs
      {7, 8, 0.1, 2, 15.0, 3.0 / 127, 0},
      {2048, 8, 0.03, 0, 30.0, 4.0 / 127, 0},
  };
  Stats st;
  uint64_t seed = 1;
  for (const Case& k : cases) run_case<int8_t, int8_t>(k, 200, seed++, &st);
  qtest::report("layernorm int8 values checked", double(st.values));
  qtest::report("layernorm int8 off-by-one (all at near-ties)", double(st.off_by_one));
  qtest::report("layernorm int8 max |out - real| in steps (unsaturated)", st.max_real_error);
  EXPECT_LE(st.max_real_error, 0.5 + 1e-4);
}

TEST(LayerNorm, Int16InputAndOutput) {
  Stats st;
  run_case<int16_t, int8_t>({256, 16, 0.0005, 0, 3000.0, 4.0 / 127, 0}, 200, 11, &st);
  run_case<int16_t, int16_t>({256, 16, 0.0005, 100, 3000.0, 4.0 / 32767, 5}, 200, 12, &st);
  run_case<int8_t, int16_t>({256, 8, 0.05, 0, 30.0, 4.0 / 32767, 0}, 200, 13, &st);
  run_case<int16_t, int8_t>({2048, 16, 0.001, 0, 9000.0, 4.0 / 127, 0}, 20, 14, &st);
  qtest::report("layernorm int16 paths off-by-one (near-ties)", double(st.off_by_one));
  qtest::report("layernorm int16 paths max |out - real| (steps)", st.max_real_error);
  EXPECT_LE(st.max_real_error, 0.5 + 2e-3);
}

// Exact arithmetic: a constant row normalises to 0, so out_i = round(beta_i / s_out) + zp.
TEST(LayerNorm, ConstantRowGivesBeta) {
  const int32_t c = 64;
  std::vector<float> gamma(c, 1.0f), beta(c);
  for (int32_t i = 0; i < c; ++i) beta[size_t(i)] = 0.01f * float(i - 32) + 0.0013f;
  const double s_out = 0.01;
  LayerNormQuantized q;
  ASSERT_TRUE(prepare_layernorm(gamma.data(), beta.data(), c, 0.05, s_out, 4, 8, kEps, &q));
  for (int v : {-128, -3, 0, 77, 127}) {
    std::vector<int8_t> in(c, int8_t(v)), out(c);
    layernorm(in.data(), out.data(), q.params());
    for (int32_t i = 0; i < c; ++i) {
      const int64_t expect =
          qtest::ref_clamp(int64_t(std::floor(double(beta[size_t(i)]) / s_out + 0.5)) + 4, -128, 127);
      EXPECT_EQ(out[size_t(i)], expect) << v << " " << i;
    }
  }
  // A single channel is a constant row too.
  const float g1 = 2.0f, b1 = -0.25f;
  ASSERT_TRUE(prepare_layernorm(&g1, &b1, 1, 1.0, 0.1, 0, 8, kEps, &q));
  const int8_t one_in = 100;
  int8_t one_out = 0;
  layernorm(&one_in, &one_out, q.params());
  EXPECT_EQ(one_out, -2);  // -0.25 / 0.1 = -2.5 -> -2 (half up)
}

// Two symmetric levels: mean 0, variance a^2, normalised values +-a / sqrt(a^2 + eps).
TEST(LayerNorm, TwoLevelsExact) {
  const int32_t c = 256;
  std::vector<float> gamma(c, 1.0f), beta(c, 0.0f);
  const double s_in = 0.1, s_out = 1.0 / 64;  // normalised +-1 -> +-64 steps
  LayerNormQuantized q;
  ASSERT_TRUE(prepare_layernorm(gamma.data(), beta.data(), c, s_in, s_out, 0, 8, kEps, &q));
  std::vector<int8_t> in(c), out(c);
  for (int32_t i = 0; i < c; ++i) in[size_t(i)] = int8_t(i % 2 ? 50 : -50);
  layernorm(in.data(), out.data(), q.params());
  const double a = 5.0;
  const double n = a / std::sqrt(a * a + kEps);  // 0.9999998
  for (int32_t i = 0; i < c; ++i) {
    EXPECT_EQ(out[size_t(i)], int8_t(std::floor((i % 2 ? n : -n) * 64 + 0.5))) << i;
  }
}

TEST(LayerNorm, PrepareRejectsBadParameters) {
  std::vector<float> g(4, 1.0f), b(4, 0.0f);
  LayerNormQuantized q;
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 0, 0.1, 0.1, 0, 8, kEps, &q));
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 0.0, 0.1, 0, 8, kEps, &q));
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 0.1, -1.0, 0, 8, kEps, &q));
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 0.1, 0.1, 0, 12, kEps, &q));
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 1e-12, 0.1, 0, 8, kEps, &q));  // E huge
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 0.1, 1e-12, 0, 8, kEps, &q));  // G huge
  std::vector<float> big(4096, 1.0f);
  EXPECT_FALSE(prepare_layernorm(big.data(), big.data(), 4096, 0.1, 0.1, 0, 16, kEps, &q));
  EXPECT_TRUE(prepare_layernorm(big.data(), big.data(), 4096, 0.1, 0.1, 0, 8, kEps, &q));
  g[2] = std::nanf("");
  EXPECT_FALSE(prepare_layernorm(g.data(), b.data(), 4, 0.1, 0.1, 0, 8, kEps, &q));
}

}  // namespace
}  // namespace vedet::quant
