// Calibration observers (host side; see calibration.h).
#include "vedet/quant/calibration.h"

#include <algorithm>
#include <cassert>
#include <cstdint>
#include <cmath>
#include <limits>

namespace vedet::quant::calib {

// ---- MinMax ----

namespace {

// Calibration sees every activation of every frame (hundreds of millions of values for a
// full-size frame), so the scans below keep kLanes independent accumulators that the compiler
// turns into vector registers; min and max are exact, so the grouping changes no result.
constexpr int kLanes = 16;

bool finite(float v) { return std::fabs(v) <= std::numeric_limits<float>::max(); }

// Minimum, maximum and count of the finite values (min > max when there are none).
void finite_range(const float* values, int64_t n, float* min, float* max, int64_t* count) {
  const float inf = std::numeric_limits<float>::infinity();
  float mn[kLanes], mx[kLanes];
  int32_t cnt[kLanes];
  for (int l = 0; l < kLanes; ++l) {
    mn[l] = inf;
    mx[l] = -inf;
    cnt[l] = 0;
  }
  int64_t total = 0, i = 0;
  // Counts in int32 lanes, flushed to 64 bits every 2^30 values.
  while (i + kLanes <= n) {
    const int64_t stop = std::min(n - kLanes + 1, i + (int64_t(1) << 30));
    for (; i < stop; i += kLanes)
      for (int l = 0; l < kLanes; ++l) {
        const float v = values[i + l];
        const bool ok = finite(v);
        mn[l] = ok && v < mn[l] ? v : mn[l];
        mx[l] = ok && v > mx[l] ? v : mx[l];
        cnt[l] += ok;
      }
    for (int l = 0; l < kLanes; ++l) {
      total += cnt[l];
      cnt[l] = 0;
    }
  }
  for (; i < n; ++i) {
    const float v = values[i];
    if (!finite(v)) continue;
    mn[0] = std::min(mn[0], v);
    mx[0] = std::max(mx[0], v);
    ++total;
  }
  for (int l = 1; l < kLanes; ++l) {
    mn[0] = std::min(mn[0], mn[l]);
    mx[0] = std::max(mx[0], mx[l]);
  }
  *min = mn[0];
  *max = mx[0];
  *count = total;
}

}  // namespace

void MinMaxObserver::observe(const float* values, int64_t n) {
  float mn, mx;
  int64_t count;
  finite_range(values, n, &mn, &mx, &count);
  if (count == 0) return;
  if (count_ == 0) {
    min_ = mn;
    max_ = mx;
  } else {
    min_ = std::fmin(min_, double(mn));
    max_ = std::fmax(max_, double(mx));
  }
  count_ += count;
}

double MinMaxObserver::threshold() const {
  return count_ ? std::fmax(std::fabs(min_), std::fabs(max_)) : 0.0;
}

// ---- Histogram ----

Histogram::Histogram(int bins) : bins_(bins) {
  assert(bins >= 2 && (bins & (bins - 1)) == 0);
  pos_.assign(size_t(bins_), 0);
  neg_.assign(size_t(bins_), 0);
}

void Histogram::grow_to(double max_abs) {
  if (range_ == 0.0) {
    int e = 0;
    std::frexp(max_abs, &e);  // max_abs in [2^(e-1), 2^e)
    range_ = std::ldexp(1.0, e);
    pos_[0] += pending_zeros_;
    pending_zeros_ = 0;
    return;
  }
  while (range_ <= max_abs) {  // double the range: bins 2i and 2i+1 become bin i
    for (std::vector<int64_t>* h : {&pos_, &neg_}) {
      std::vector<int64_t>& v = *h;
      for (int i = 0; i < bins_ / 2; ++i) v[size_t(i)] = v[size_t(2 * i)] + v[size_t(2 * i + 1)];
      for (int i = bins_ / 2; i < bins_; ++i) v[size_t(i)] = 0;
    }
    range_ *= 2.0;
  }
}

void Histogram::add(const float* values, int64_t n) {
  float mn, mx;
  int64_t count;
  finite_range(values, n, &mn, &mx, &count);
  if (count == 0) return;
  const double batch_max = std::fmax(std::fabs(double(mn)), std::fabs(double(mx)));
  if (batch_max > 0.0 && batch_max >= range_) grow_to(batch_max);
  total_ += count;
  if (range_ == 0.0) {  // only zeros so far
    pending_zeros_ += count;
    return;
  }
  const double to_bin = double(bins_) / range_;  // a power of two; every |v| < range_
  if (to_bin <= double(std::numeric_limits<float>::max())) {
    // |v| * 2^e is exact in float as in double (no overflow: the product is below bins_; a
    // product below float's normal range is below 1 and lands in bin 0 either way).
    const float to_bin_f = float(to_bin);
    for (int64_t i = 0; i < n; ++i) {
      const float v = values[i];
      if (!finite(v)) continue;
      const int b = int(std::fabs(v) * to_bin_f);  // truncation = floor: non-negative
      (v < 0.0f ? neg_ : pos_)[size_t(b)] += 1;
    }
    return;
  }
  for (int64_t i = 0; i < n; ++i) {
    const double v = values[i];
    if (!std::isfinite(v)) continue;
    const int b = int(std::floor(std::fabs(v) * to_bin));  // exact, < bins_
    (v < 0.0 ? neg_ : pos_)[size_t(b)] += 1;
  }
}

std::vector<double> Histogram::magnitude_counts() const {
  std::vector<double> h(size_t(bins_), 0.0);
  for (int i = 0; i < bins_; ++i) h[size_t(i)] = double(pos_[size_t(i)] + neg_[size_t(i)]);
  h[0] += double(pending_zeros_);
  return h;
}

int Histogram::used_bins() const {
  for (int i = bins_ - 1; i >= 0; --i) {
    if (pos_[size_t(i)] + neg_[size_t(i)] != 0) return i + 1;
  }
  return pending_zeros_ ? 1 : 0;
}

double Histogram::magnitude_quantile(double q) const {
  if (total_ == 0 || range_ == 0.0) return 0.0;
  const std::vector<double> h = magnitude_counts();
  const double target = std::fmin(std::fmax(q, 0.0), 1.0) * double(total_);
  const double w = bin_width();
  double cum = 0.0;
  for (int b = 0; b < bins_; ++b) {
    const double c = h[size_t(b)];
    if (c > 0.0 && cum + c >= target) return (b + (target - cum) / c) * w;
    cum += c;
  }
  return used_bins() * w;
}

double Histogram::signed_quantile(double q) const {
  if (total_ == 0 || range_ == 0.0) return 0.0;
  const double target = std::fmin(std::fmax(q, 0.0), 1.0) * double(total_);
  const double w = bin_width();
  double cum = 0.0;
  for (int b = bins_ - 1; b >= 0; --b) {  // negative values, most negative first
    const double c = double(neg_[size_t(b)]);
    if (c > 0.0 && cum + c >= target) return -(b + 1) * w + (target - cum) / c * w;
    cum += c;
  }
  for (int b = 0; b < bins_; ++b) {
    const double c = double(pos_[size_t(b)]) + (b == 0 ? double(pending_zeros_) : 0.0);
    if (c > 0.0 && cum + c >= target) return (b + (target - cum) / c) * w;
    cum += c;
  }
  return used_bins() * w;
}

// ---- Percentile ----

double PercentileObserver::threshold_of(const Histogram& h, double percent) {
  return h.magnitude_quantile(percent / 100.0);
}

void PercentileObserver::range(double* lo, double* hi) const {
  *lo = hist_.signed_quantile(1.0 - percent_ / 100.0);
  *hi = hist_.signed_quantile(percent_ / 100.0);
}

// ---- MSE ----

double MseObserver::threshold_of(const Histogram& hist, int levels) {
  const int used = hist.used_bins();
  if (used == 0 || hist.range() == 0.0) return 0.0;
  const std::vector<double> h = hist.magnitude_counts();
  const double w = hist.bin_width();
  double best_err = std::numeric_limits<double>::infinity();
  int best_k = used;
  for (int k = 1; k <= used; ++k) {  // candidate T = k * w
    const double t = k * w;
    const double step = t / levels;
    const double noise = step * step / 12.0;
    double err = 0.0;
    for (int b = 0; b < used; ++b) {
      const double c = (b + 0.5) * w;
      err += h[size_t(b)] * (c > t ? (c - t) * (c - t) : noise);
    }
    if (err < best_err) {
      best_err = err;
      best_k = k;
    }
  }
  return best_k * w;
}

// ---- Entropy (KL) ----

namespace {

// MXNet's _smooth_distribution: move eps of mass onto every empty bin. False if all empty.
bool smooth(std::vector<double>* p, double eps = 1e-4) {
  int64_t zeros = 0;
  for (double v : *p) zeros += v == 0.0;
  const int64_t nonzeros = int64_t(p->size()) - zeros;
  if (nonzeros == 0) return false;
  const double eps1 = eps * double(zeros) / double(nonzeros);
  for (double& v : *p) v += v == 0.0 ? eps : -eps1;
  return true;
}

double kl_divergence(const std::vector<double>& p, const std::vector<double>& q) {
  double sp = 0.0, sq = 0.0;
  for (size_t i = 0; i < p.size(); ++i) {
    sp += p[i];
    sq += q[i];
  }
  double kl = 0.0;
  for (size_t i = 0; i < p.size(); ++i) {
    const double pi = p[i] / sp;
    const double qi = q[i] / sq;
    if (pi > 0.0) kl += pi * std::log(pi / qi);
  }
  return kl;
}

}  // namespace

double EntropyObserver::threshold_of(const Histogram& hist, int target_bins) {
  const int used = hist.used_bins();
  if (used == 0 || hist.range() == 0.0) return 0.0;
  const double w = hist.bin_width();
  if (used <= target_bins) return used * w;
  const std::vector<double> h = hist.magnitude_counts();
  const int nq = target_bins;

  double best_kl = std::numeric_limits<double>::infinity();
  int best_i = used;
  std::vector<double> p, q;
  for (int i = nq; i <= used; ++i) {
    p.assign(h.begin(), h.begin() + i);
    double outliers = 0.0;
    for (int k = i; k < used; ++k) outliers += h[size_t(k)];
    p[size_t(i - 1)] += outliers;

    // Merge the i bins (without the folded tail) into nq groups; the last takes the remainder.
    const int merged = i / nq;
    q.assign(size_t(i), 0.0);
    for (int j = 0; j < nq; ++j) {
      const int start = j * merged;
      const int stop = j == nq - 1 ? i : start + merged;
      double sum = 0.0;
      int nonzero = 0;
      for (int k = start; k < stop; ++k) {
        sum += h[size_t(k)];
        nonzero += p[size_t(k)] != 0.0;
      }
      if (nonzero == 0) continue;
      for (int k = start; k < stop; ++k) {
        if (p[size_t(k)] != 0.0) q[size_t(k)] = sum / nonzero;
      }
    }
    if (!smooth(&p) || !smooth(&q)) continue;
    const double kl = kl_divergence(p, q);
    if (kl < best_kl) {
      best_kl = kl;
      best_i = i;
    }
  }
  return best_i * w;
}

// ---- factory ----

std::unique_ptr<Observer> make_observer(Method method, double percent, int bins) {
  switch (method) {
    case Method::kMinMax:
      return std::make_unique<MinMaxObserver>();
    case Method::kPercentile:
      return std::make_unique<PercentileObserver>(percent, bins);
    case Method::kMse:
      return std::make_unique<MseObserver>(bins);
    case Method::kEntropy:
      return std::make_unique<EntropyObserver>(bins);
  }
  return nullptr;
}

double method_threshold(Method method, double percent, const MinMaxObserver& minmax,
                        const Histogram& hist) {
  switch (method) {
    case Method::kMinMax:
      return minmax.threshold();
    case Method::kPercentile:
      return PercentileObserver::threshold_of(hist, percent);
    case Method::kMse:
      return MseObserver::threshold_of(hist);
    case Method::kEntropy:
      return EntropyObserver::threshold_of(hist);
  }
  return 0.0;
}

}  // namespace vedet::quant::calib
