// GPTQ weight rounding (converter/convert/gptq.h): with uncorrelated inputs of equal variance it
// is plain rounding to nearest (exactly); with correlated inputs its output error on those
// inputs is below plain rounding's; it keeps the per-row scales and the int8 weight range.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "gptq.h"
#include "vedet/quant/requant.h"
#include "vedet/thread_pool.h"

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

// Inputs with a few strong shared factors (correlated channels), like layer activations.
std::vector<float> correlated_rows(int rows, int k, std::mt19937& g) {
  std::normal_distribution<float> nd;
  std::vector<float> mix(4 * k), x(static_cast<size_t>(rows) * k);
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
  return x;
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
    std::vector<float> w(n * k);
    for (float& v : w) v = nd(g);
    const std::vector<float> x = correlated_rows(rows, k, g);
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

// GPTQ as the paper writes it (Algorithm 1, one column at a time), in plain double loops
// independent of the converter's: H from the input rows, damped; H^-1 by Gauss-Jordan
// elimination; its upper Cholesky factor U (H^-1 = U^T U); each column rounded and its error,
// divided by U's diagonal, pushed onto the later columns along U's row.
std::vector<int16_t> textbook_gptq(const std::vector<float>& w, int n, int k,
                                   const std::vector<double>& s, const std::vector<float>& x,
                                   double damp, int32_t qmax) {
  const size_t rows = x.size() / k;
  std::vector<double> h(size_t(k) * k, 0.0);
  for (size_t r = 0; r < rows; ++r)
    for (int i = 0; i < k; ++i)
      for (int j = 0; j < k; ++j) h[i * k + j] += double(x[r * k + i]) * double(x[r * k + j]);
  double mean_diag = 0;
  for (int i = 0; i < k; ++i) mean_diag += h[i * k + i];
  mean_diag /= k;
  for (int i = 0; i < k; ++i) {
    if (h[i * k + i] == 0) h[i * k + i] = 1;
    h[i * k + i] += damp * mean_diag;
  }
  std::vector<double> a = h, inv(size_t(k) * k, 0.0);
  for (int i = 0; i < k; ++i) inv[i * k + i] = 1;
  for (int c = 0; c < k; ++c) {  // H is positive definite: no pivoting needed
    const double p = a[c * k + c];
    for (int j = 0; j < k; ++j) {
      a[c * k + j] /= p;
      inv[c * k + j] /= p;
    }
    for (int r = 0; r < k; ++r) {
      if (r == c) continue;
      const double f = a[r * k + c];
      for (int j = 0; j < k; ++j) {
        a[r * k + j] -= f * a[c * k + j];
        inv[r * k + j] -= f * inv[c * k + j];
      }
    }
  }
  std::vector<double> u(size_t(k) * k, 0.0);
  for (int i = 0; i < k; ++i) {
    double d = inv[i * k + i];
    for (int p = 0; p < i; ++p) d -= u[p * k + i] * u[p * k + i];
    u[i * k + i] = std::sqrt(d);
    for (int j = i + 1; j < k; ++j) {
      double v = inv[i * k + j];
      for (int p = 0; p < i; ++p) v -= u[p * k + i] * u[p * k + j];
      u[i * k + j] = v / u[i * k + i];
    }
  }
  std::vector<double> wd(w.begin(), w.end());
  std::vector<int16_t> q(w.size());
  for (int i = 0; i < k; ++i)
    for (int o = 0; o < n; ++o) {
      const int32_t qv = quant::quantize_value(wd[o * k + i], s[o], 0, -qmax, qmax);
      q[o * k + i] = int16_t(qv);
      const double err = (wd[o * k + i] - qv * s[o]) / u[i * k + i];
      for (int j = i + 1; j < k; ++j) wd[o * k + j] -= err * u[i * k + j];
    }
  return q;
}


// The converter's GPTQ (reversed Cholesky factor, row blocks, shared factor) gives the
// textbook algorithm's integers exactly, for int8 and 12-bit weights, a constant input channel
// included; with 1, 2 and 3 threads the same.
TEST(Gptq, EqualsTheTextbookAlgorithmOnAnyThreadCount) {
  std::mt19937 g(3);
  std::normal_distribution<float> nd;
  ThreadPool pool2(2), pool3(3);
  for (int trial = 0; trial < 3; ++trial) {
    const int n = 37 + 20 * trial, k = 48, rows = 700;
    std::vector<float> x = correlated_rows(rows, k, g);
    for (int r = 0; r < rows; ++r) x[static_cast<size_t>(r) * k + 5] = 0;  // never varies
    std::vector<float> w(static_cast<size_t>(n) * k);
    for (float& v : w) v = nd(g);
    InputGram gram(k);
    gram.add(x.data(), 300 * static_cast<size_t>(k));  // two batches
    gram.add(x.data() + 300 * static_cast<size_t>(k), 400 * static_cast<size_t>(k));
    for (int32_t qmax : {127, 2047}) {
      const std::vector<double> s = row_scales(w, n, k);
      std::vector<double> sq(s);
      for (double& v : sq) v *= 127.0 / qmax;
      const std::vector<int16_t> want = textbook_gptq(w, n, k, sq, x, 0.01, qmax);
      std::vector<int16_t> q1, q2, q3;
      ASSERT_TRUE(gptq_round(w.data(), n, k, sq, gram, 0.01, qmax, &q1));
      ASSERT_TRUE(gptq_round(w.data(), n, k, sq, gram, 0.01, qmax, &q2, &pool2));
      ASSERT_TRUE(gptq_round(w.data(), n, k, sq, gram, 0.01, qmax, &q3, &pool3));
      EXPECT_EQ(q1, want) << "trial " << trial << " qmax " << qmax;
      EXPECT_EQ(q2, q1);
      EXPECT_EQ(q3, q1);
    }
  }
}

// The factor is recomputed after more rows arrive (it is cached per gram).
TEST(Gptq, FactorFollowsTheGram) {
  std::mt19937 g(4);
  std::normal_distribution<float> nd;
  const int n = 16, k = 24;
  std::vector<float> x = correlated_rows(400, k, g);
  std::vector<float> w(static_cast<size_t>(n) * k);
  for (float& v : w) v = nd(g);
  const std::vector<double> s = row_scales(w, n, k);
  InputGram gram(k);
  gram.add(x.data(), 200 * static_cast<size_t>(k));
  std::vector<int16_t> q;
  ASSERT_TRUE(gptq_round(w.data(), n, k, s, gram, 0.01, 127, &q));
  EXPECT_EQ(q, textbook_gptq(w, n, k, s, std::vector<float>(x.begin(), x.begin() + 200 * k), 0.01, 127));
  gram.add(x.data() + 200 * static_cast<size_t>(k), 200 * static_cast<size_t>(k));
  ASSERT_TRUE(gptq_round(w.data(), n, k, s, gram, 0.01, 127, &q));
  EXPECT_EQ(q, textbook_gptq(w, n, k, s, x, 0.01, 127));
}

}  // namespace
}  // namespace vedet
