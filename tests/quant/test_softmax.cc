// Integer softmax: per-element accuracy, streamed == full bit for bit, attention output vs float.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "test_util.h"
#include "vedet/quant/softmax.h"

namespace vedet::quant {
namespace {

SoftmaxParams make_params(double score_scale, int32_t prob_one = 127) {
  SoftmaxParams p;
  EXPECT_TRUE(prepare_softmax(score_scale, prob_one, &p));
  return p;
}

// |e - P exp(s d)| <= exp_bound(P) = 1/2 + 2^-b + 4e-6 P (softmax.h): the final rounding, the
// table's and p16's roundings (half a unit each, 2^-(b+1) in e units), the truncated
// polynomial and the Q5.26 exponent (relative < 3.2e-6), and the score multiplier.
double exp_bound(int32_t prob_one) {
  return 0.5 + std::ldexp(1.0, -softmax_table_shift(prob_one)) + 4e-6 * prob_one;
}

TEST(Softmax, PerElementAgainstDoubleExp) {
  for (double s : {1.0 / 64, 0.001, 0.37, 5.0}) {
    for (int32_t one : {127, 255, 32767}) {
      const SoftmaxParams p = make_params(s, one);
      double worst = 0.0;
      // Differences from 0 down to where P exp(s d) is far below 1/2, dense then strided.
      const int64_t span = int64_t(std::ceil(24.0 / s));
      const int64_t step = span > 2000000 ? span / 2000000 : 1;
      for (int64_t d = 0; d >= -span; d -= step) {
        const int32_t e = softmax_exp(int32_t(d), 0, p);
        const double ref = one * std::exp(s * double(d));
        const double err = std::fabs(e - ref);
        worst = std::fmax(worst, err);
        ASSERT_LE(err, exp_bound(one)) << "s " << s << " P " << one << " d " << d;
        ASSERT_GE(e, 0);
        ASSERT_LE(e, one);
      }
      EXPECT_EQ(softmax_exp(12345, 12345, p), one);  // the maximum gets exactly P
      EXPECT_EQ(softmax_exp(INT32_MIN, INT32_MAX, p), 0);
      EXPECT_EQ(softmax_exp(INT32_MAX, INT32_MAX, p), one);
      EXPECT_LE(worst, exp_bound(one));
      qtest::report(("softmax_exp P=" + std::to_string(one) + " s=" + std::to_string(s) +
                     ": max |e - P exp(s d)|").c_str(), worst);
    }
  }
}

// The exponential itself on every table entry and rounding edge: u = c 2^21 + r for every cell
// c of the first 17 octaves and r at the cell's edges plus a dense random sample.
TEST(Softmax, Exp2AgainstDoubleOnEveryCell) {
  std::mt19937_64 g(2026);
  for (int32_t one : {1, 2, 3, 127, 255, 4096, 20000, 32767}) {
    double worst = 0.0;
    for (uint32_t c = 0; c < 17 * 32; ++c) {
      std::vector<uint32_t> rs = {0, 1, 31, 32, (1u << 21) - 1, (1u << 21) - 32, 1u << 20};
      for (int i = 0; i < 300; ++i) rs.push_back(uint32_t(g() % (1u << 21)));
      for (uint32_t r : rs) {
        const uint32_t u = (c << 21) + r;
        const double ref = one * std::exp2(-std::ldexp(double(u), -26));
        const int32_t e = softmax_exp2(u, one);
        worst = std::fmax(worst, std::fabs(e - ref));
        ASSERT_LE(std::fabs(e - ref), exp_bound(one)) << "P " << one << " u " << u;
      }
    }
    EXPECT_EQ(softmax_exp2(0, one), one);
    EXPECT_EQ(softmax_exp2(1u << 31, one), 0);
    qtest::report(("softmax_exp2 P=" + std::to_string(one) + ": max |e - P 2^-x|").c_str(), worst);
  }
}

std::vector<int32_t> random_scores(std::mt19937_64& rng, int64_t n, double spread, int32_t base) {
  std::normal_distribution<double> nd(0.0, spread);
  std::vector<int32_t> x(static_cast<size_t>(n));
  for (auto& v : x) {
    v = int32_t(qtest::ref_clamp(int64_t(std::llround(base + nd(rng))), INT32_MIN, INT32_MAX));
  }
  return x;
}

// Attention of one row with int8 values v (zero point 0): acc = sum e_j v_j, one rounding.
template <typename T>
int8_t attention_out(const std::vector<T>& e, const std::vector<int8_t>& v, int64_t sum,
                     QuantMultiplier base, int32_t zp) {
  int32_t acc = 0;
  for (size_t j = 0; j < e.size(); ++j) acc += int32_t(e[j]) * v[j];
  return requantize_to_int8(acc, softmax_output_multiplier(sum, base), zp);
}

TEST(Softmax, StreamedEqualsFullForAnyTiling) {
  std::mt19937_64 rng(5);
  const SoftmaxParams p = make_params(0.02);
  QuantMultiplier base;
  ASSERT_TRUE(prepare_softmax_output(0.04, 0.03, &base));
  const int64_t tiles[] = {1, 7, 64, 256, 257};
  for (int64_t n : {1, 2, 63, 300, 1000, 4097, 48000}) {
    for (double spread : {5.0, 200.0, 3000.0}) {
      const std::vector<int32_t> x = random_scores(rng, n, spread, -1000);
      std::vector<int8_t> v(static_cast<size_t>(n));
      for (auto& vi : v) vi = int8_t(int(rng() % 255) - 127);
      std::vector<uint8_t> full(static_cast<size_t>(n));
      const SoftmaxRowResult ref = softmax_row_full(x.data(), n, p, full.data());
      const int8_t ref_out = attention_out(full, v, ref.sum, base, 3);
      for (int64_t t1 : tiles) {
        for (int64_t t2 : tiles) {
          StreamingSoftmax s(p);
          for (int64_t j = 0; j < n; j += t1) s.observe(x.data() + j, std::min(t1, n - j));
          std::vector<uint8_t> e(size_t(n), 0xAA);
          for (int64_t j = 0; j < n; j += t2) s.exp_tile(x.data() + j, std::min(t2, n - j), e.data() + j);
          ASSERT_EQ(s.max(), ref.max);
          ASSERT_EQ(s.sum(), ref.sum) << n << " " << t1 << " " << t2;
          ASSERT_EQ(e, full) << n << " " << t1 << " " << t2;
          const QuantMultiplier a = softmax_output_multiplier(s.sum(), base);
          const QuantMultiplier b = softmax_output_multiplier(ref.sum, base);
          ASSERT_EQ(a.multiplier(), b.multiplier());
          ASSERT_EQ(a.right_shift(), b.right_shift());
          ASSERT_EQ(attention_out(e, v, s.sum(), base, 3), ref_out);
        }
      }
      // The other output types give the same values.
      std::vector<int8_t> e8(static_cast<size_t>(n));
      std::vector<int16_t> e16(static_cast<size_t>(n));
      EXPECT_EQ(softmax_row_full(x.data(), n, p, e8.data()).sum, ref.sum);
      EXPECT_EQ(softmax_row_full(x.data(), n, p, e16.data()).sum, ref.sum);
      for (int64_t j = 0; j < n; ++j) {
        ASSERT_EQ(int(e8[size_t(j)]), int(full[size_t(j)]));
        ASSERT_EQ(int(e16[size_t(j)]), int(full[size_t(j)]));
      }
    }
  }
}

TEST(Softmax, RowsFullMatchesRowFull) {
  std::mt19937_64 rng(6);
  const SoftmaxParams p = make_params(0.01, 32767);
  const int64_t rows = 9, cols = 301;
  const std::vector<int32_t> x = random_scores(rng, rows * cols, 400.0, 50);
  std::vector<int16_t> e(static_cast<size_t>(rows * cols)), one(static_cast<size_t>(cols));
  std::vector<SoftmaxRowResult> res(static_cast<size_t>(rows));
  softmax_rows_full(x.data(), rows, cols, p, e.data(), res.data());
  for (int64_t r = 0; r < rows; ++r) {
    const SoftmaxRowResult rr = softmax_row_full(x.data() + r * cols, cols, p, one.data());
    EXPECT_EQ(rr.max, res[size_t(r)].max);
    EXPECT_EQ(rr.sum, res[size_t(r)].sum);
    for (int64_t j = 0; j < cols; ++j) ASSERT_EQ(one[size_t(j)], e[size_t(r * cols + j)]);
  }
}

// Probabilities e_j / l and the attention output against a double softmax. The measured
// errors per P (printed) are the numbers quoted in quant/README.md.
TEST(Softmax, AgainstFloatSoftmax) {
  std::mt19937_64 rng(17);
  const double s = 1.0 / 256;  // score units: 256 per logit
  QuantMultiplier base;
  const double s_v = 0.05, s_out = 0.02;
  ASSERT_TRUE(prepare_softmax_output(s_v, s_out, &base));
  for (int32_t one : {127, 255, 32767}) {
    const SoftmaxParams p = make_params(s, one);
    double worst_p = 0.0, worst_out = 0.0, worst_out_given_e = 0.0, worst_lost = 0.0;
    for (int64_t n : {4, 30, 900, 6000, 48000}) {
      for (double logit_spread : {0.5, 2.0, 6.0}) {
        for (int rep = 0; rep < 3; ++rep) {
          const std::vector<int32_t> x = random_scores(rng, n, logit_spread / s, 777);
          std::vector<int8_t> v(static_cast<size_t>(n));
          for (auto& vi : v) vi = int8_t(int(rng() % 255) - 127);
          std::vector<int16_t> e(static_cast<size_t>(n));
          const SoftmaxRowResult r = softmax_row_full(x.data(), n, p, e.data());
          // Double softmax and the bound |e_j/l - p_j| <= (h (L + u_j n)) / (l L), h = exp_bound(P).
          std::vector<double> u(static_cast<size_t>(n));
          double L = 0.0;
          for (int64_t j = 0; j < n; ++j) {
            u[size_t(j)] = one * std::exp(s * (double(x[size_t(j)]) - r.max));
            L += u[size_t(j)];
          }
          const double h = exp_bound(one);
          double o_float = 0.0, o_e = 0.0, dev = 0.0, lost = 0.0;
          int64_t acc = 0;  // int64: with P = 32767 an int32 holds only 512 products
          for (int64_t j = 0; j < n; ++j) {
            const double pj = u[size_t(j)] / L;
            const double qj = double(e[size_t(j)]) / double(r.sum);
            const double bound = h * (L + u[size_t(j)] * n) / (double(r.sum) * L);
            ASSERT_LE(std::fabs(qj - pj), bound + 1e-12) << n << " " << j;
            worst_p = std::fmax(worst_p, std::fabs(qj - pj));
            o_float += pj * v[size_t(j)];
            o_e += qj * v[size_t(j)];
            dev += std::fabs(qj - pj) * std::abs(v[size_t(j)]);
            if (e[size_t(j)] == 0) lost += pj;
            acc += int64_t(e[size_t(j)]) * v[size_t(j)];
          }
          worst_lost = std::fmax(worst_lost, lost);
          const double ref = o_float * s_v / s_out, ref_e = o_e * s_v / s_out;
          if (std::fabs(ref_e) >= 127) continue;  // saturated
          const int out = requantize_i64_to_int8(acc, softmax_output_multiplier(r.sum, base), 0);
          // Given the e_j the output is the correctly rounded sum (multiplier error 2^-29).
          const double err_e = std::fabs(out - ref_e);
          worst_out_given_e = std::fmax(worst_out_given_e, err_e);
          ASSERT_LE(err_e, 0.5 + 128 * std::ldexp(1.0, -28));
          const double err = std::fabs(out - ref);
          worst_out = std::fmax(worst_out, err);
          ASSERT_LE(err, 0.5 + 1e-6 + dev * s_v / s_out);
          if (one == 32767) {
            ASSERT_LE(err, 1.0) << n << " " << logit_spread;  // within one step
          }
        }
      }
    }
    const std::string tag = "P=" + std::to_string(one) + ": ";
    qtest::report((tag + "max |e_j/l - p_j|").c_str(), worst_p);
    qtest::report((tag + "max probability mass with e_j = 0").c_str(), worst_lost);
    qtest::report((tag + "attention out max |out - float| (steps)").c_str(), worst_out);
    qtest::report((tag + "attention out max |out - exact given e| (steps)").c_str(),
                  worst_out_given_e);
  }
}

TEST(Softmax, OutputMultiplier) {
  QuantMultiplier base;
  ASSERT_TRUE(prepare_softmax_output(0.05, 0.02, &base));  // 2.5
  std::mt19937_64 rng(3);
  std::vector<int64_t> sums;
  for (int b = 0; b <= 61; ++b) {
    for (int64_t d = -1; d <= 1; ++d) sums.push_back((int64_t(1) << b) + d);
  }
  for (int i = 0; i < 100000; ++i) sums.push_back(int64_t(rng() >> (1 + rng() % 62)));
  double worst = 0.0;
  for (int64_t l : sums) {
    if (l < 1) continue;
    const QuantMultiplier m = softmax_output_multiplier(l, base);
    const long double want = 2.5L / (long double)l;
    if (std::fabs(want * std::ldexp(1.0L, 32) - 1.0L) < std::ldexp(1.0L, -28)) continue;
    if (want < std::ldexp(1.0L, -32)) {
      ASSERT_TRUE(m.is_zero()) << l;
      continue;
    }
    ASSERT_FALSE(m.is_zero()) << l;
    ASSERT_GE(m.multiplier(), 1 << 30);
    const long double got = std::ldexp((long double)m.multiplier(), -m.right_shift());
    const double rel = double(std::fabs(got / want - 1.0L));
    worst = std::fmax(worst, rel);
    ASSERT_LE(rel, std::ldexp(1.0, -29)) << l;
  }
  qtest::report("softmax_output_multiplier max relative error", worst);
  EXPECT_TRUE(softmax_output_multiplier(0, base).is_zero());
  EXPECT_TRUE(softmax_output_multiplier(-5, base).is_zero());
}

TEST(Softmax, MaskedAndExtremeScores) {
  const SoftmaxParams p = make_params(0.001);
  const int32_t x[] = {INT32_MIN, 5, INT32_MIN, 5, INT32_MAX, INT32_MIN};
  uint8_t e[6];
  const SoftmaxRowResult r = softmax_row_full(x, 6, p, e);
  EXPECT_EQ(r.max, INT32_MAX);
  EXPECT_EQ(e[4], 127);
  for (int j : {0, 1, 2, 3, 5}) EXPECT_EQ(e[j], 0) << j;
  EXPECT_EQ(r.sum, 127);
  // Empty row.
  StreamingSoftmax s(p);
  EXPECT_EQ(s.sum(), 0);
  EXPECT_TRUE(softmax_output_multiplier(s.sum(), quantize_multiplier(0.5)).is_zero());
}

TEST(Softmax, PrepareRanges) {
  SoftmaxParams p;
  EXPECT_FALSE(prepare_softmax(0.0, 127, &p));
  EXPECT_FALSE(prepare_softmax(-1.0, 127, &p));
  EXPECT_FALSE(prepare_softmax(1e-9, 127, &p));  // a 2^31 difference would not reach e = 0
  EXPECT_FALSE(prepare_softmax(12.0, 127, &p));  // s log2(e) >= 16
  EXPECT_FALSE(prepare_softmax(0.1, 0, &p));
  EXPECT_FALSE(prepare_softmax(0.1, 32768, &p));
  EXPECT_TRUE(prepare_softmax(1.1e-8, 127, &p));
  EXPECT_TRUE(prepare_softmax(11.0, 32767, &p));
  QuantMultiplier b;
  EXPECT_FALSE(prepare_softmax_output(1e9, 1.0, &b));  // >= 2^29
  EXPECT_TRUE(prepare_softmax_output(1e8, 1.0, &b));
}

}  // namespace
}  // namespace vedet::quant
