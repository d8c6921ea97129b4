// Calibration observers on known distributions.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "test_util.h"
#include "vedet/quant/calibration.h"

namespace vedet::quant::calib {
namespace {

std::vector<float> uniform(size_t n, float lo, float hi, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

std::vector<float> gaussian(size_t n, double sigma, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> d(0.0, sigma);
  std::vector<float> v(n);
  for (auto& x : v) x = float(d(rng));
  return v;
}

// Feeds v in batches of `batch` values (several "frames").
void feed(Observer& o, const std::vector<float>& v, size_t batch) {
  for (size_t i = 0; i < v.size(); i += batch) {
    o.observe(v.data() + i, int64_t(std::min(batch, v.size() - i)));
  }
}

double exact_quantile_abs(std::vector<float> v, double q) {
  for (auto& x : v) x = std::fabs(x);
  std::sort(v.begin(), v.end());
  return v[size_t(q * double(v.size() - 1))];
}

TEST(Calibration, UniformMinMaxAndPercentile) {
  const std::vector<float> v = uniform(200000, -1.0f, 1.0f, 1);
  MinMaxObserver mm;
  feed(mm, v, 4096);
  const float lo = *std::min_element(v.begin(), v.end());
  const float hi = *std::max_element(v.begin(), v.end());
  EXPECT_EQ(mm.min(), lo);
  EXPECT_EQ(mm.max(), hi);
  EXPECT_EQ(mm.threshold(), std::max(-double(lo), double(hi)));
  EXPECT_NEAR(mm.threshold(), 1.0, 1e-4);

  PercentileObserver pc(99.99);
  feed(pc, v, 4096);
  const double w = pc.histogram().bin_width();  // R = 1: 2^-11
  EXPECT_EQ(pc.histogram().range(), 1.0);
  EXPECT_NEAR(pc.threshold(), exact_quantile_abs(v, 0.9999), 2 * w);
  EXPECT_NEAR(pc.threshold(), 0.9999, 3 * w);
  double plo = 0, phi = 0;
  pc.range(&plo, &phi);
  EXPECT_NEAR(plo, -0.9998, 3 * w);
  EXPECT_NEAR(phi, 0.9998, 3 * w);
  // Uniform data has no tail: MSE and entropy keep (nearly) the whole range.
  MseObserver mse;
  feed(mse, v, 4096);
  EXPECT_GT(mse.threshold(), 0.9);
  EntropyObserver ent;
  feed(ent, v, 4096);
  EXPECT_GT(ent.threshold(), 0.9);
}

TEST(Calibration, AsymmetricPercentileRange) {
  const std::vector<float> v = uniform(100000, 0.5f, 2.5f, 2);
  PercentileObserver pc(99.0);
  feed(pc, v, 1000);
  double lo = 0, hi = 0;
  pc.range(&lo, &hi);
  const double w = pc.histogram().bin_width();
  EXPECT_NEAR(lo, 0.52, 0.01 + w);
  EXPECT_NEAR(hi, 2.48, 0.01 + w);
}

// A Gaussian bulk and one far outlier: minmax follows the outlier, the others clip near the bulk.
void gaussian_with_outlier(double outlier, double* pct, double* mse, double* ent, double* mm) {
  std::vector<float> v = gaussian(300000, 1.0, 3);
  v[123456] = float(outlier);
  MinMaxObserver m;
  PercentileObserver p(99.99);
  MseObserver s;
  EntropyObserver e;
  for (Observer* o : std::vector<Observer*>{&m, &p, &s, &e}) feed(*o, v, 30000);
  *mm = m.threshold();
  *pct = p.threshold();
  *mse = s.threshold();
  *ent = e.threshold();
}

TEST(Calibration, GaussianWithOutlier) {
  double pct, mse, ent, mm;
  gaussian_with_outlier(20.0, &pct, &mse, &ent, &mm);  // R = 32, bins of 1/64
  qtest::report("N(0,1) x 3e5 + outlier 20: percentile 99.99", pct);
  qtest::report("N(0,1) x 3e5 + outlier 20: mse", mse);
  qtest::report("N(0,1) x 3e5 + outlier 20: entropy", ent);
  EXPECT_FLOAT_EQ(mm, 20.0);
  EXPECT_NEAR(pct, 3.8906, 0.1);  // |x| quantile 0.9999 of N(0,1): 3.8906
  // MSE counts the outlier's own clipping error (20 - T)^2 against 3e5 rounding errors
  // (T/127)^2/12: its optimum is near 7.8 (a pure Gaussian gives ~4.3).
  EXPECT_GT(mse, 3.0);
  EXPECT_LT(mse, 10.0);
  EXPECT_GT(ent, 3.0);
  EXPECT_LT(ent, 8.0);

  gaussian_with_outlier(1000.0, &pct, &mse, &ent, &mm);  // R = 1024, bins of 1/2
  qtest::report("N(0,1) x 3e5 + outlier 1000: percentile 99.99", pct);
  qtest::report("N(0,1) x 3e5 + outlier 1000: mse", mse);
  qtest::report("N(0,1) x 3e5 + outlier 1000: entropy", ent);
  EXPECT_FLOAT_EQ(mm, 1000.0);
  EXPECT_NEAR(pct, 3.8906, 0.5);  // resolution: bins of 1/2
  // MSE: (1000 - T)^2 balances 3e5 (T/127)^2/12 near T ~ 390: below the outlier, but the
  // bulk would keep only a few levels -- use percentile or entropy for such tensors.
  EXPECT_LT(mse, 500.0);
  // Entropy: at least target_bins (128) bins of 1/2 = 64 by construction; the KL curve is flat
  // there and the reference algorithm (MXNet port) also picks 255 bins.
  EXPECT_LE(ent, 128.0);
  EXPECT_GE(ent, 64.0);
}

TEST(Calibration, GaussianWithoutOutlier) {
  const std::vector<float> v = gaussian(300000, 1.0, 3);
  MseObserver s;
  EntropyObserver e;
  feed(s, v, 50000);
  feed(e, v, 50000);
  qtest::report("N(0,1) x 3e5: mse", s.threshold());
  qtest::report("N(0,1) x 3e5: entropy", e.threshold());
  EXPECT_GT(s.threshold(), 3.0);
  EXPECT_LT(s.threshold(), 5.5);
  EXPECT_GT(e.threshold(), 2.5);
  EXPECT_LT(e.threshold(), 5.5);
}

// Cross-check of the MSE and entropy searches against an independent Python implementation
// (a direct port of MXNet's _get_optimal_threshold and of the MSE definition in
// calibration.h, run on the same integer histogram): bins of 1/64, counts
// 200000 / (1 + b^2 / 64) for b < 384 plus one value in bin 1280. Results: entropy 383 bins,
// MSE 373 bins.
TEST(Calibration, MatchesReferenceImplementation) {
  std::vector<float> v;
  const double w = 1.0 / 64;
  for (int b = 0; b < 384; ++b) {
    const int count = 200000 / (1 + b * b / 64);
    v.insert(v.end(), size_t(count), float((b + 0.5) * w));
  }
  v.push_back(float(1280.5 * w));
  EntropyObserver e;
  MseObserver s;
  feed(e, v, 100000);
  feed(s, v, 100000);
  ASSERT_EQ(e.histogram().bin_width(), w);
  EXPECT_EQ(e.threshold(), 383 * w);
  EXPECT_EQ(s.threshold(), 373 * w);
}

// The histogram (hence every threshold) depends only on the values, not on the batching or
// the order of the batches: exact pairwise bin merges on a power-of-two range.
TEST(Calibration, DeterministicAndBatchInvariant) {
  std::vector<float> v = gaussian(100000, 2.0, 4);
  v[99999] = 50.0f;  // the largest value comes last: the range doubles during the stream
  const auto run = [&](Method m, size_t batch, bool reversed) {
    std::unique_ptr<Observer> o = make_observer(m);
    if (!reversed) {
      feed(*o, v, batch);
    } else {
      for (size_t end = v.size(); end > 0;) {
        const size_t start = end > batch ? end - batch : 0;
        o->observe(v.data() + start, int64_t(end - start));
        end = start;
      }
    }
    return o->threshold();
  };
  for (Method m : {Method::kMinMax, Method::kPercentile, Method::kMse, Method::kEntropy}) {
    const double a = run(m, v.size(), false);
    EXPECT_EQ(a, run(m, 37, false));
    EXPECT_EQ(a, run(m, 1000, true));
    EXPECT_EQ(a, run(m, 1, false));
    EXPECT_EQ(a, run(m, 37, false));  // repeatable
  }
}

// Independent histogram of the final range equals the merged streaming one.
TEST(Calibration, HistogramMergesExactly) {
  std::vector<float> v = gaussian(50000, 0.01, 5);
  std::vector<float> big = gaussian(50000, 3.0, 6);
  Histogram h(2048);
  h.add(v.data(), int64_t(v.size()));      // R = small power of two
  h.add(big.data(), int64_t(big.size()));  // R grows by many doublings
  double max_abs = 0;
  for (float x : v) max_abs = std::max(max_abs, std::fabs(double(x)));
  for (float x : big) max_abs = std::max(max_abs, std::fabs(double(x)));
  const double r = h.range();
  EXPECT_GT(r, max_abs);
  EXPECT_LE(r / 2, max_abs);
  EXPECT_EQ(r, std::exp2(std::ceil(std::log2(max_abs)) + (std::exp2(std::ceil(std::log2(max_abs))) == max_abs)));
  std::vector<double> direct(2048, 0.0);
  for (const auto* d : {&v, &big}) {
    for (float x : *d) direct[size_t(std::floor(std::fabs(double(x)) / r * 2048))] += 1;
  }
  EXPECT_EQ(h.magnitude_counts(), direct);
  EXPECT_EQ(h.total(), 100000);
}

TEST(Calibration, EdgeCases) {
  MinMaxObserver mm;
  EXPECT_EQ(mm.threshold(), 0.0);
  PercentileObserver pc;
  EntropyObserver en;
  MseObserver ms;
  EXPECT_EQ(pc.threshold(), 0.0);
  const std::vector<float> zeros(100, 0.0f);
  feed(pc, zeros, 10);
  feed(en, zeros, 10);
  feed(ms, zeros, 10);
  EXPECT_EQ(pc.threshold(), 0.0);
  EXPECT_EQ(en.threshold(), 0.0);
  EXPECT_EQ(ms.threshold(), 0.0);
  const float odd[] = {std::nanf(""), INFINITY, -INFINITY, 0.75f, -0.25f};
  pc.observe(odd, 5);
  mm.observe(odd, 5);
  EXPECT_EQ(mm.count(), 2);
  EXPECT_EQ(mm.threshold(), 0.75);
  EXPECT_EQ(pc.histogram().total(), 102);  // 100 zeros + 2 finite values
  EXPECT_EQ(pc.histogram().range(), 1.0);
  EXPECT_LE(pc.threshold(), 0.75 + pc.histogram().bin_width());
}

// The vectorised scans against the definition: every length around the lane width, NaN and
// infinities anywhere, and ranges from subnormal (where the bin factor exceeds float's range
// and the double path runs) to 1e30.
TEST(Calibration, ScansEqualTheDefinitionOnEveryLengthAndRange) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> odd(0, 9);
  const float specials[] = {std::nanf(""), INFINITY, -INFINITY, 0.0f, -0.0f};
  for (double scale : {1e-44, 1e-39, 1e-30, 1e-3, 1.0, 7.5, 1e30}) {
    for (int n = 0; n <= 70; n += (n < 40 ? 1 : 7)) {
      std::vector<float> v(static_cast<size_t>(n));
      for (float& x : v) x = odd(rng) == 0 ? specials[odd(rng) % 5] : float(u(rng) * scale);
      MinMaxObserver mm;
      Histogram h(2048);
      mm.observe(v.data(), n);
      h.add(v.data(), n);
      double mn = INFINITY, mx = -INFINITY, max_abs = 0;
      int64_t finite = 0;
      for (float x : v)
        if (std::isfinite(x)) {
          mn = std::min(mn, double(x));
          mx = std::max(mx, double(x));
          max_abs = std::max(max_abs, std::fabs(double(x)));
          ++finite;
        }
      ASSERT_EQ(mm.count(), finite) << "scale " << scale << " n " << n;
      ASSERT_EQ(h.total(), finite);
      if (finite) {
        ASSERT_EQ(mm.min(), mn);
        ASSERT_EQ(mm.max(), mx);
      }
      if (max_abs == 0) continue;
      const double r = h.range();
      ASSERT_GT(r, max_abs);
      ASSERT_LE(r / 2, max_abs);
      std::vector<double> direct(2048, 0.0);
      for (float x : v)
        if (std::isfinite(x)) direct[size_t(std::floor(std::fabs(double(x)) / r * 2048))] += 1;
      ASSERT_EQ(h.magnitude_counts(), direct) << "scale " << scale << " n " << n;
    }
  }
}

// One histogram serves every method: method_threshold equals each method's own observer.
TEST(Calibration, MethodThresholdEqualsTheMethodsObserver) {
  for (uint64_t seed : {1, 2, 3}) {
    std::vector<float> v = gaussian(60000, 0.5 * double(seed), seed);
    v[seed * 100] = 40.0f * float(seed);  // an outlier
    for (Method m : {Method::kMinMax, Method::kPercentile, Method::kMse, Method::kEntropy})
      for (double percent : {99.0, 99.99}) {
        std::unique_ptr<Observer> o = make_observer(m, percent);
        MinMaxObserver mm;
        Histogram h(2048);
        for (size_t i = 0; i < v.size(); i += 7000) {
          const int64_t n = int64_t(std::min<size_t>(7000, v.size() - i));
          o->observe(v.data() + i, n);
          mm.observe(v.data() + i, n);
          h.add(v.data() + i, n);
        }
        EXPECT_EQ(method_threshold(m, percent, mm, h), o->threshold())
            << "method " << int(m) << " percent " << percent;
      }
  }
}

}  // namespace
}  // namespace vedet::quant::calib
