// Integer softmax: per-element accuracy, the one-pass definition bit for bit, attention output
// vs float.
#include <gtest/gtest.h>

#include <algorithm>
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

// softmax_rescale against a 128-bit product, on random values and every edge.
TEST(Softmax, RescaleIsTheRoundedProduct) {
  std::mt19937_64 rng(41);
  auto ref = [](int64_t a, int32_t f) {
    const __int128 x = __int128(a) * f + (__int128(1) << 29);
    return int64_t(x >> 30);  // floor((a f + 2^29) / 2^30)
  };
  const int64_t lim = int64_t(1) << 62;
  std::vector<int64_t> as = {0, 1, -1, 2, -2, lim - 1, -lim + 1, int64_t(1) << 32,
                             -(int64_t(1) << 32), (int64_t(1) << 32) - 1, -(int64_t(1) << 32) + 1,
                             int64_t(0xffffffffu), 123456789012345LL, -98765432109876LL};
  for (int i = 0; i < 20000; ++i) {
    const int64_t a = int64_t(rng() % (2 * uint64_t(lim) - 1)) - (lim - 1);
    as.push_back(i % 2 ? a : a >> (rng() % 62));
  }
  std::vector<int32_t> fs = {0, 1, 2, (1 << 29) - 1, 1 << 29, (1 << 29) + 1, (1 << 30) - 1, 1 << 30};
  for (int i = 0; i < 64; ++i) fs.push_back(int32_t(rng() % ((1u << 30) + 1)));
  for (int64_t a : as)
    for (int32_t f : fs) ASSERT_EQ(softmax_rescale(a, f), ref(a, f)) << a << " " << f;
  for (int64_t a : as) ASSERT_EQ(softmax_rescale(a, kExpOne), a);  // f = 2^30: identity
}

TEST(Softmax, RescaleFactorIsTwoToTheGrowth) {
  for (double s : {1.0 / 256, 0.02, 1.0}) {
    const SoftmaxParams p = make_params(s, 32767);
    EXPECT_EQ(softmax_rescale_factor(5, 5, p), kExpOne);
    EXPECT_EQ(softmax_rescale_factor(7, -3, p), kExpOne);  // the max never shrinks
    EXPECT_EQ(softmax_rescale_factor(INT32_MIN, INT32_MAX, p), 0);
    double worst = 0.0;
    for (int64_t d = 1; d < (int64_t(1) << 31); d = d * 3 / 2 + 1) {
      const int32_t old_max = int32_t(std::max<int64_t>(INT32_MIN, -1000 - d));
      const int32_t f = softmax_rescale_factor(old_max, -1000, p);
      const double ref = std::ldexp(std::exp(-s * double(-1000 - int64_t(old_max))), 30);
      // exp2_neg_q26's < 1 lsb, plus the Q5.26 exponent's rounding (2^-27 relative) and the
      // score multiplier's (2^-30 relative of the exponent).
      const double bound = 1.0 + ref * (std::ldexp(1.0, -26) + s * double(d) * 1e-8);
      worst = std::fmax(worst, std::fabs(f - ref) / (bound));
      ASSERT_LE(std::fabs(f - ref), bound) << s << " " << d;
    }
    EXPECT_LE(worst, 1.0);
  }
}

// The one-pass definition written out on its own (tiles of kSoftmaxKeyTile keys, the max of the
// tiles so far, 128-bit rescaling): e_j, l and sum e_j v_j per row.
struct OnePassRef {
  int32_t max = INT32_MIN;
  int64_t sum = 0;
  std::vector<int64_t> acc;
};
OnePassRef one_pass_reference(const std::vector<int32_t>& x, const std::vector<int8_t>& v, int hd,
                              const SoftmaxParams& p) {
  OnePassRef r;
  r.acc.assign(size_t(hd), 0);
  const int64_t n = int64_t(x.size());
  auto rescale = [](int64_t a, int32_t f) {
    return int64_t((__int128(a) * f + (__int128(1) << 29)) >> 30);
  };
  for (int64_t t0 = 0; t0 < n; t0 += kSoftmaxKeyTile) {
    const int64_t t1 = std::min<int64_t>(n, t0 + kSoftmaxKeyTile);
    const int32_t m = std::max(r.max, *std::max_element(x.begin() + t0, x.begin() + t1));
    const int64_t d = std::max<int64_t>(int64_t(r.max) - m, INT32_MIN);
    const int32_t f = exp2_neg_q26(requantize(int32_t(d), p.to_exp2));
    r.sum = rescale(r.sum, f);
    for (auto& a : r.acc) a = rescale(a, f);
    r.max = m;
    for (int64_t j = t0; j < t1; ++j) {
      const int32_t e = softmax_exp(x[size_t(j)], m, p);
      r.sum += e;
      for (int i = 0; i < hd; ++i) r.acc[size_t(i)] += int64_t(e) * v[size_t(j * hd + i)];
    }
  }
  return r;
}

// The class as a kernel uses it (int32 tile sums of e_j v_j) against the definition, on
// random, ascending (the max grows every tile), descending and masked rows.
TEST(Softmax, OnePassEqualsTheDefinition) {
  std::mt19937_64 rng(5);
  const int hd = 3;
  for (int32_t one : {127, 255, 32767}) {
    const SoftmaxParams p = make_params(0.02, one);
    for (int64_t n : {1, 2, 63, 255, 256, 257, 300, 1000, 4097, 48000}) {
      for (int kind = 0; kind < 5; ++kind) {
        std::vector<int32_t> x = random_scores(rng, n, kind == 0 ? 5.0 : 3000.0, -1000);
        if (kind == 2) std::sort(x.begin(), x.end());
        if (kind == 3) std::sort(x.rbegin(), x.rend());
        if (kind == 4)
          for (size_t j = 0; j < x.size(); j += 3) x[j] = INT32_MIN;  // masked keys
        std::vector<int8_t> v(size_t(n * hd));
        for (auto& vi : v) vi = int8_t(int(rng() % 255) - 127);
        const OnePassRef ref = one_pass_reference(x, v, hd, p);
        OnePassSoftmax s(p);
        std::vector<int64_t> acc(size_t(hd), 0);
        std::vector<int16_t> e(static_cast<size_t>(kSoftmaxKeyTile));
        for (int64_t t0 = 0; t0 < n; t0 += kSoftmaxKeyTile) {
          const int64_t w = std::min<int64_t>(kSoftmaxKeyTile, n - t0);
          const int32_t f = s.begin_tile(x.data() + t0, w);
          if (f != kExpOne)
            for (auto& a : acc) a = softmax_rescale(a, f);
          s.exp_tile(x.data() + t0, w, e.data());
          for (int i = 0; i < hd; ++i) {
            int32_t part = 0;
            for (int64_t j = 0; j < w; ++j) part += int32_t(e[size_t(j)]) * v[size_t((t0 + j) * hd + i)];
            acc[size_t(i)] += part;
          }
        }
        ASSERT_EQ(s.max(), ref.max) << n << " " << kind;
        ASSERT_EQ(s.sum(), ref.sum) << one << " " << n << " " << kind;
        ASSERT_EQ(acc, ref.acc) << one << " " << n << " " << kind;
        // A row of one tile is the plain softmax over its maximum.
        if (n <= kSoftmaxKeyTile) {
          std::vector<int16_t> full(static_cast<size_t>(n));
          const SoftmaxRowResult r = softmax_row_full(x.data(), n, p, full.data());
          ASSERT_EQ(r.sum, ref.sum);
          ASSERT_EQ(r.max, ref.max);
        }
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

// The one-pass attention output (hd = 1) against a double softmax, on random and adversarial
// key orders (ascending: the max grows in every tile, so every tile rescales), beside the same
// rows with every e_j taken at the row's final maximum (the single-tile form). The printed
// figures are the ones quoted in quant/README.md.
TEST(Softmax, OnePassAttentionAgainstFloat) {
  std::mt19937_64 rng(23);
  const double s = 1.0 / 256;
  QuantMultiplier base;
  const double s_v = 0.05, s_out = 0.002;  // 25 output steps per value step: rounding shows
  ASSERT_TRUE(prepare_softmax_output(s_v, s_out, &base));
  const SoftmaxParams p = make_params(s, 32767);
  double worst_one = 0.0, worst_final = 0.0, sq_one = 0.0, sq_final = 0.0, sq_ref = 0.0;
  for (int64_t n : {300, 900, 6000, 48000}) {
    for (double logit_spread : {0.5, 2.0, 6.0}) {
      for (int order = 0; order < 3; ++order) {
        std::vector<int32_t> x = random_scores(rng, n, logit_spread / s, 777);
        if (order == 1) std::sort(x.begin(), x.end());
        if (order == 2) std::sort(x.rbegin(), x.rend());
        std::vector<int8_t> v(static_cast<size_t>(n));
        for (auto& vi : v) vi = int8_t(int(rng() % 255) - 127);
        const OnePassRef r = one_pass_reference(x, v, 1, p);
        const int32_t m = *std::max_element(x.begin(), x.end());
        double L = 0.0, o = 0.0;
        int64_t acc_final = 0, sum_final = 0;
        for (int64_t j = 0; j < n; ++j) {
          const double u = std::exp(s * (double(x[size_t(j)]) - m));
          L += u;
          o += u * v[size_t(j)];
          const int32_t e = softmax_exp(x[size_t(j)], m, p);
          sum_final += e;
          acc_final += int64_t(e) * v[size_t(j)];
        }
        const double ref = o / L * s_v / s_out;
        if (std::fabs(ref) >= 32000) continue;
        const double out_one =
            requantize_i64(r.acc[0], softmax_output_multiplier(r.sum, base));
        const double out_final =
            requantize_i64(acc_final, softmax_output_multiplier(sum_final, base));
        worst_one = std::fmax(worst_one, std::fabs(out_one - ref));
        worst_final = std::fmax(worst_final, std::fabs(out_final - ref));
        sq_one += (out_one - ref) * (out_one - ref);
        sq_final += (out_final - ref) * (out_final - ref);
        sq_ref += ref * ref;
        // Within one value step (25 output steps) of the exact softmax, whatever the order.
        ASSERT_LE(std::fabs(out_one - ref), s_v / s_out) << n << " " << logit_spread << " " << order;
      }
    }
  }
  qtest::report("one-pass attention out max |out - float| (steps)", worst_one);
  qtest::report("final-max attention out max |out - float| (steps)", worst_final);
  qtest::report("one-pass attention out SQNR (dB)", 10 * std::log10(sq_ref / sq_one));
  qtest::report("final-max attention out SQNR (dB)", 10 * std::log10(sq_ref / sq_final));
  // The rescales cost less than 0.1 dB against quantising every e_j at the final max.
  EXPECT_GE(10 * std::log10(sq_ref / sq_one), 10 * std::log10(sq_ref / sq_final) - 0.1);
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
  OnePassSoftmax s(p);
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
