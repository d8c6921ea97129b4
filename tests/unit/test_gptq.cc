// GPTQ weight rounding (converter/convert/gptq.h): with uncorrelated inputs of equal variance it
// is plain rounding to nearest (exactly); with correlated inputs its output error on those
// inputs is below plain rounding's; it keeps the per-row scales and the int8 weight range.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "gptq.h"
#include "vedet/quant/requant.h"

namespace vedet {
namespace {

std::vector<double> row_scales(const std::vector<float>& w, int n, int k) {
  std::vector<double> s(n);
  for (int o = 0; o < n; ++o) {
    double mx = 0;
    for (int i = 0; i < k; ++i) mx = std::max(mx, std::fabs(double(w[o * k + i])));
    s[o] = mx / 127.0;
  }
  return s;
}

std::vector<int8_t> nearest(const std::vector<float>& w, int n, int k, const std::vector<double>& s) {
  std::vector<int8_t> q(w.size());
  for (int o = 0; o < n; ++o)
    for (int i = 0; i < k; ++i)
      q[o * k + i] = int8_t(quant::quantize_value(w[o * k + i], s[o], 0, -127, 127));
  return q;
}

// sum over rows x of |(W - s Q) x|^2.
double output_error(const std::vector<float>& w, const std::vector<int8_t>& q,
                    const std::vector<double>& s, const std::vector<float>& x, int n, int k) {
  const size_t rows = x.size() / k;
  double err = 0;
  for (size_t r = 0; r < rows; ++r)
    for (int o = 0; o < n; ++o) {
      double e = 0;
      for (int i = 0; i < k; ++i) e += (w[o * k + i] - s[o] * q[o * k + i]) * x[r * k + i];
      err += e * e;
    }
  return err;
}

TEST(Gptq, UncorrelatedInputsGivePlainRounding) {
  const int n = 24, k = 40;
  std::mt19937 g(1);
  std::normal_distribution<float> nd;
  std::vector<float> w(n * k);
  for (float& v : w) v = nd(g);
  InputGram gram(k);
  // Rows of a scaled identity: H = 5 I exactly.
  std::vector<float> x(static_cast<size_t>(k) * k, 0.f);
  for (int i = 0; i < k; ++i) x[i * k + i] = std::sqrt(5.f);
  gram.add(x.data(), x.size());
  const std::vector<double> s = row_scales(w, n, k);
  std::vector<int8_t> q;
  ASSERT_TRUE(gptq_round(w.data(), n, k, s, gram, 0.01, &q));
  EXPECT_EQ(q, nearest(w, n, k, s));
}

TEST(Gptq, CorrelatedInputsLowerTheOutputError) {
  std::mt19937 g(2);
  std::normal_distribution<float> nd;
  for (int trial = 0; trial < 4; ++trial) {
    const int n = 32, k = 64, rows = 2000;
    std::vector<float> w(n * k), x(static_cast<size_t>(rows) * k);
    for (float& v : w) v = nd(g);
    // Inputs with a few strong shared factors (correlated channels), like layer activations.
    std::vector<float> mix(4 * k);
    for (float& v : mix) v = nd(g);
    for (int r = 0; r < rows; ++r) {
      float f[4];
      for (float& v : f) v = nd(g);
      for (int i = 0; i < k; ++i) {
        float v = 0.3f * nd(g);
        for (int j = 0; j < 4; ++j) v += f[j] * mix[j * k + i];
        x[static_cast<size_t>(r) * k + i] = v;
      }
    }
    InputGram gram(k);
    gram.add(x.data(), x.size());
    EXPECT_EQ(gram.rows(), rows);
    const std::vector<double> s = row_scales(w, n, k);
    std::vector<int8_t> q;
    ASSERT_TRUE(gptq_round(w.data(), n, k, s, gram, 0.01, &q));
    for (int8_t v : q) EXPECT_TRUE(v >= -127 && v <= 127);
    const double e_gptq = output_error(w, q, s, x, n, k);
    const double e_near = output_error(w, nearest(w, n, k, s), s, x, n, k);
    std::printf("measured: trial %d output error GPTQ / nearest = %.3f\n", trial, e_gptq / e_near);
    EXPECT_LT(e_gptq, 0.8 * e_near);
  }
}

TEST(Gptq, RefusesAnEmptyGram) {
  InputGram gram(8);
  std::vector<float> w(16, 1.f);
  std::vector<int8_t> q{1, 2, 3};
  EXPECT_FALSE(gptq_round(w.data(), 2, 8, {1.0 / 127, 1.0 / 127}, gram, 0.01, &q));
  EXPECT_EQ(q.size(), 3u);
}

}  // namespace
}  // namespace vedet
