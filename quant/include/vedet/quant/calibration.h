// Calibration observers (host side: floating point and std::vector allowed).
//
// Every observer consumes any number of batches of floats (frames of calibration data) and
// returns a symmetric clipping threshold T >= 0 (the int8 scale is then T / 127); MinMax and
// Percentile also give an asymmetric [lo, hi] range. Non-finite values are ignored.
//
// The histogram observers share one histogram of |x| (plus the sign, for asymmetric ranges):
// `bins` bins over [0, R), R the smallest power of two strictly above max |x| seen so far.
// When a larger value arrives R doubles (as often as needed) and bins merge pairwise, which is
// exact because the bin edges nest. The bin of a value is floor(|x| * bins / R), exact in double.
// Consequence: the histogram, hence every threshold, depends only on the multiset of values
// seen, not on how they were split into batches or in which order they came (deterministic,
// and identical on every platform). The price: between bins/2 and bins bins are in use.
// Resolution is R / bins: a single huge outlier coarsens it (documented limitation; with
// 2048 bins and an outlier 1000x the bulk, the bulk spans a handful of bins).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

namespace vedet::quant::calib {

class Observer {
 public:
  virtual ~Observer() = default;
  virtual void observe(const float* values, int64_t n) = 0;
  // Symmetric clipping threshold (0 before any nonzero value).
  virtual double threshold() const = 0;
};

// Exact minimum and maximum; threshold = max(|min|, |max|).
class MinMaxObserver : public Observer {
 public:
  void observe(const float* values, int64_t n) override;
  double threshold() const override;
  double min() const { return count_ ? min_ : 0.0; }
  double max() const { return count_ ? max_ : 0.0; }
  int64_t count() const { return count_; }

 private:
  double min_ = 0.0;
  double max_ = 0.0;
  int64_t count_ = 0;
};

// Histogram of |x| with a power-of-two range (see above). Separate counts for negative values
// so that signed quantiles can be answered.
class Histogram {
 public:
  explicit Histogram(int bins = 2048);  // bins: a power of two >= 2
  void add(const float* values, int64_t n);

  int bins() const { return bins_; }
  double range() const { return range_; }          // R (0 while every value was 0)
  double bin_width() const { return range_ / bins_; }
  int64_t total() const { return total_; }
  // Counts of |x| (positive + negative) per bin.
  std::vector<double> magnitude_counts() const;
  // Index of the last nonempty bin + 1 (0 when empty).
  int used_bins() const;
  // Value v such that a fraction q in [0, 1] of |x| is <= v (linear inside a bin).
  double magnitude_quantile(double q) const;
  // Signed quantile: value v with a fraction q of the values <= v (linear inside a bin).
  double signed_quantile(double q) const;

 private:
  void grow_to(double max_abs);

  int bins_;
  double range_ = 0.0;
  int64_t total_ = 0;
  int64_t pending_zeros_ = 0;  // zeros seen while range_ == 0
  std::vector<int64_t> pos_;   // x >= 0
  std::vector<int64_t> neg_;   // x < 0, by |x|
};

// Percentile of |x| (e.g. 99.99): T with percent% of the magnitudes <= T.
class PercentileObserver : public Observer {
 public:
  explicit PercentileObserver(double percent = 99.99, int bins = 2048)
      : percent_(percent), hist_(bins) {}
  void observe(const float* values, int64_t n) override { hist_.add(values, n); }
  double threshold() const override { return threshold_of(hist_, percent_); }
  static double threshold_of(const Histogram& h, double percent);
  // Asymmetric: the (100 - percent)% and percent% signed quantiles.
  void range(double* lo, double* hi) const;
  const Histogram& histogram() const { return hist_; }

 private:
  double percent_;
  Histogram hist_;
};

// T minimising the expected squared error of symmetric quantisation with `levels` positive
// levels (127 for int8): over candidate thresholds at every bin edge,
//   sum over bins of count * (c - T)^2            for bin centres c > T (clipping)
//                  + count * (T / levels)^2 / 12  for c <= T            (rounding noise)
class MseObserver : public Observer {
 public:
  explicit MseObserver(int bins = 2048, int levels = 127) : levels_(levels), hist_(bins) {}
  void observe(const float* values, int64_t n) override { hist_.add(values, n); }
  double threshold() const override { return threshold_of(hist_, levels_); }
  static double threshold_of(const Histogram& h, int levels = 127);
  const Histogram& histogram() const { return hist_; }

 private:
  int levels_;
  Histogram hist_;
};

// TensorRT-style entropy calibration: for every i in [target_bins, used bins], the reference
// distribution P = first i bins with the tail folded into bin i-1, the candidate Q = those i
// bins merged into target_bins groups and spread back over the nonempty bins; T = i * width
// for the i minimising KL(P || Q) (smoothed so that empty Q bins do not give infinity).
// Fewer than target_bins used bins: T = the histogram's upper edge of the used bins.
class EntropyObserver : public Observer {
 public:
  explicit EntropyObserver(int bins = 2048, int target_bins = 128)
      : target_bins_(target_bins), hist_(bins) {}
  void observe(const float* values, int64_t n) override { hist_.add(values, n); }
  double threshold() const override { return threshold_of(hist_, target_bins_); }
  static double threshold_of(const Histogram& h, int target_bins = 128);
  const Histogram& histogram() const { return hist_; }

 private:
  int target_bins_;
  Histogram hist_;
};

enum class Method { kMinMax, kPercentile, kMse, kEntropy };

// Factory for the converter: percent is used by kPercentile only.
std::unique_ptr<Observer> make_observer(Method method, double percent = 99.99, int bins = 2048);

// The threshold make_observer(method, percent)'s observer gives after seeing the values that
// minmax and hist (2048 bins) saw, computed from them: one histogram per tensor serves every
// method and the saturation summary.
double method_threshold(Method method, double percent, const MinMaxObserver& minmax,
                        const Histogram& hist);

}  // namespace vedet::quant::calib
