// The nuScenes detection metric, following nuscenes-devkit eval/detection/algo.py (accumulate,
// calc_ap, calc_tp) and data_classes.py (DetectionMetrics) step by step; docs/evaluation.md.
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

#include "vedet/error.h"
#include "vedet/host/eval.h"

namespace vedet {
namespace eval {

const char* const kClassNames[kNumClasses] = {
    "car",        "truck",      "bus",     "trailer",      "construction_vehicle",
    "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier"};
const double kClassRange[kNumClasses] = {50, 50, 50, 50, 50, 40, 40, 40, 30, 30};
const double kDistThresholds[kNumThresholds] = {0.5, 1.0, 2.0, 4.0};

int class_index(const std::string& name) {
  for (int i = 0; i < kNumClasses; ++i)
    if (name == kClassNames[i]) return i;
  return -1;
}

namespace {

constexpr int kNelem = 101;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

// numpy.interp: xp non-decreasing; j = last index with xp[j] <= x.
std::vector<double> np_interp(const std::vector<double>& x, const std::vector<double>& xp,
                              const std::vector<double>& fp, double left, double right) {
  const size_t n = xp.size();
  std::vector<double> out(x.size());
  for (size_t i = 0; i < x.size(); ++i) {
    const double v = x[i];
    if (std::isnan(v)) {
      out[i] = v;
    } else if (v < xp[0]) {
      out[i] = left;
    } else if (v > xp[n - 1]) {
      out[i] = right;
    } else {
      const size_t j = static_cast<size_t>(std::upper_bound(xp.begin(), xp.end(), v) - xp.begin()) - 1;
      if (j == n - 1 || xp[j] == v) {
        out[i] = fp[j];
      } else {
        const double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
        double r = slope * (v - xp[j]) + fp[j];
        if (std::isnan(r)) {
          r = slope * (v - xp[j + 1]) + fp[j + 1];
          if (std::isnan(r) && fp[j] == fp[j + 1]) r = fp[j];
        }
        out[i] = r;
      }
    }
  }
  return out;
}

std::vector<double> np_interp(const std::vector<double>& x, const std::vector<double>& xp,
                              const std::vector<double>& fp) {
  return np_interp(x, xp, fp, fp.front(), fp.back());
}

// devkit cummean: NaN-aware cumulative mean, 0 before the first value (all-NaN handled by caller).
std::vector<double> cummean(const std::vector<double>& x) {
  std::vector<double> out(x.size());
  double sum = 0;
  long count = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isnan(x[i])) {
      sum += x[i];
      ++count;
    }
    out[i] = count ? sum / static_cast<double>(count) : 0.0;
  }
  return out;
}

// Python's (a % p) for floats: result in [0, p).
double py_mod(double a, double p) {
  double r = std::fmod(a, p);
  if (r != 0 && ((r < 0) != (p < 0))) r += p;
  return r;
}

double yaw_diff(double yaw_gt, double yaw_pred, double period) {
  double diff = py_mod(yaw_gt - yaw_pred + period / 2, period) - period / 2;
  if (diff > M_PI) diff -= 2 * M_PI;
  return std::fabs(diff);
}

double center_distance(const Box& g, const Box& p) {
  const double dx = p.center[0] - g.center[0], dy = p.center[1] - g.center[1];
  return std::sqrt(dx * dx + dy * dy);
}

double scale_iou(const Box& g, const Box& p) {
  double vg = 1, vp = 1, inter = 1;
  for (int k = 0; k < 3; ++k) {
    vg *= g.size[k];
    vp *= p.size[k];
    inter *= std::min(g.size[k], p.size[k]);
  }
  return inter / (vg + vp - inter);
}

double velocity_l2(const Box& g, const Box& p) {
  if (!g.has_velocity || !p.has_velocity) return kNaN;
  const double dx = p.velocity[0] - g.velocity[0], dy = p.velocity[1] - g.velocity[1];
  return std::sqrt(dx * dx + dy * dy);
}

enum TpMetric { kTrans = 0, kScale, kOrient, kVel, kNumTp };

// DetectionMetricData of one (class, threshold); empty == no_predictions().
struct MetricData {
  bool empty = true;
  std::vector<double> precision, confidence;
  std::vector<double> err[kNumTp];
  bool vel_all_nan = false;
};

struct Sample {
  std::vector<const Box*> gt[kNumClasses];
};

MetricData accumulate(const std::vector<Sample>& gt, const std::vector<std::pair<int, const Box*>>& preds,
                      int cls, double dist_th) {
  MetricData md;
  size_t npos = 0;
  for (const Sample& s : gt) npos += s.gt[cls].size();
  if (npos == 0) return md;

  // sorted((score, i))[::-1]: descending score, ties by descending index.
  std::vector<size_t> order(preds.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    const double sa = preds[a].second->score, sb = preds[b].second->score;
    if (sa != sb) return sa > sb;
    return a > b;
  });

  std::vector<std::vector<char>> taken(gt.size());
  for (size_t f = 0; f < gt.size(); ++f) taken[f].assign(gt[f].gt[cls].size(), 0);

  std::vector<double> tp, fp, conf, match_conf, match_err[kNumTp];
  const double period = std::string(kClassNames[cls]) == "barrier" ? M_PI : 2 * M_PI;
  for (size_t oi : order) {
    const int f = preds[oi].first;
    const Box& p = *preds[oi].second;
    double min_dist = std::numeric_limits<double>::infinity();
    long match = -1;
    const std::vector<const Box*>& g = gt[static_cast<size_t>(f)].gt[cls];
    for (size_t k = 0; k < g.size(); ++k) {
      if (taken[static_cast<size_t>(f)][k]) continue;
      const double d = center_distance(*g[k], p);
      if (d < min_dist) {
        min_dist = d;
        match = static_cast<long>(k);
      }
    }
    if (min_dist < dist_th) {
      taken[static_cast<size_t>(f)][static_cast<size_t>(match)] = 1;
      tp.push_back(1);
      fp.push_back(0);
      conf.push_back(p.score);
      const Box& m = *g[static_cast<size_t>(match)];
      match_err[kTrans].push_back(center_distance(m, p));
      match_err[kVel].push_back(velocity_l2(m, p));
      match_err[kScale].push_back(1 - scale_iou(m, p));
      match_err[kOrient].push_back(yaw_diff(m.yaw, p.yaw, period));
      match_conf.push_back(p.score);
    } else {
      tp.push_back(0);
      fp.push_back(1);
      conf.push_back(p.score);
    }
  }
  if (match_conf.empty()) return md;
  md.empty = false;

  const size_t n = tp.size();
  std::vector<double> prec(n), rec(n);
  double ctp = 0, cfp = 0;
  for (size_t i = 0; i < n; ++i) {
    ctp += tp[i];
    cfp += fp[i];
    prec[i] = ctp / (cfp + ctp);
    rec[i] = ctp / static_cast<double>(npos);
  }
  // np.linspace(0, 1, 101): i * step, last exactly 1.
  std::vector<double> rec_interp(kNelem);
  for (int i = 0; i < kNelem; ++i) rec_interp[static_cast<size_t>(i)] = i * (1.0 / 100.0);
  rec_interp.back() = 1.0;
  md.precision = np_interp(rec_interp, rec, prec, prec.front(), 0.0);
  md.confidence = np_interp(rec_interp, rec, conf, conf.front(), 0.0);

  std::vector<double> conf_rev(md.confidence.rbegin(), md.confidence.rend());
  std::vector<double> mconf_rev(match_conf.rbegin(), match_conf.rend());
  for (int t = 0; t < kNumTp; ++t) {
    const std::vector<double>& e = match_err[t];
    if (std::all_of(e.begin(), e.end(), [](double v) { return std::isnan(v); })) {
      if (t == kVel) md.vel_all_nan = true;
      md.err[t].assign(kNelem, 1.0);  // devkit: all-NaN cummean is ones
      continue;
    }
    const std::vector<double> cm = cummean(e);
    std::vector<double> r = np_interp(conf_rev, mconf_rev, std::vector<double>(cm.rbegin(), cm.rend()));
    md.err[t].assign(r.rbegin(), r.rend());
  }
  return md;
}

double calc_ap(const MetricData& md) {
  if (md.empty) return 0.0;  // no_predictions(): precision all zeros
  const size_t first = static_cast<size_t>(std::lround(100 * kMinRecall)) + 1;
  double sum = 0;
  for (size_t i = first; i < md.precision.size(); ++i)
    sum += std::max(md.precision[i] - kMinPrecision, 0.0);
  return sum / static_cast<double>(md.precision.size() - first) / (1.0 - kMinPrecision);
}

double calc_tp(const MetricData& md, int metric) {
  const long first = std::lround(100 * kMinRecall) + 1;
  long last = 0;  // max_recall_ind: last non-zero confidence
  for (size_t i = 0; i < md.confidence.size(); ++i)
    if (md.confidence[i] != 0) last = static_cast<long>(i);
  if (last < first) return 1.0;
  double sum = 0;
  for (long i = first; i <= last; ++i) sum += md.err[metric][static_cast<size_t>(i)];
  return sum / static_cast<double>(last - first + 1);
}

bool in_range(const Box& b) {
  const double d = b.ego_dist >= 0 ? b.ego_dist
                                   : std::sqrt(b.center[0] * b.center[0] + b.center[1] * b.center[1]);
  return d < kClassRange[b.cls];
}

std::optional<double> mean_defined(const std::vector<ClassResult>& pc,
                                   std::optional<double> ClassResult::*m) {
  double sum = 0;
  int n = 0;
  for (const ClassResult& c : pc)
    if ((c.*m).has_value()) {
      sum += *(c.*m);
      ++n;
    }
  if (!n) return std::nullopt;
  return sum / n;
}

}  // namespace

EvalResult evaluate(const std::vector<Frame>& gt, const std::vector<Frame>& pred) {
  std::map<std::string, int> gt_index;
  for (size_t f = 0; f < gt.size(); ++f)
    if (!gt_index.emplace(gt[f].id, static_cast<int>(f)).second)
      throw Error("ground truth has frame id '" + printable(gt[f].id) + "' twice");

  // Ground truth per frame and class, range-filtered.
  std::vector<Sample> samples(gt.size());
  int num_gt[kNumClasses] = {};
  for (size_t f = 0; f < gt.size(); ++f)
    for (const Box& b : gt[f].boxes) {
      if (b.cls < 0 || b.cls >= kNumClasses) throw Error("ground truth box with a bad class index");
      if (!in_range(b)) continue;
      samples[f].gt[b.cls].push_back(&b);
      ++num_gt[b.cls];
    }

  // Predictions: 500 highest-scored per frame, then the range filter; file order kept.
  std::vector<std::pair<int, const Box*>> preds[kNumClasses];
  std::map<std::string, int> seen;
  for (const Frame& fr : pred) {
    auto it = gt_index.find(fr.id);
    if (it == gt_index.end()) throw Error("frame id '" + printable(fr.id) + "' is not in the ground truth");
    if (!seen.emplace(fr.id, 0).second) throw Error("frame id '" + printable(fr.id) + "' appears twice");
    std::vector<size_t> keep(fr.boxes.size());
    std::iota(keep.begin(), keep.end(), 0);
    if (keep.size() > static_cast<size_t>(kMaxBoxesPerFrame)) {
      std::stable_sort(keep.begin(), keep.end(), [&](size_t a, size_t b) {
        return fr.boxes[a].score > fr.boxes[b].score;
      });
      keep.resize(kMaxBoxesPerFrame);
      std::sort(keep.begin(), keep.end());
    }
    for (size_t k : keep) {
      const Box& b = fr.boxes[k];
      if (b.cls < 0 || b.cls >= kNumClasses) throw Error("predicted box with a bad class index");
      if (in_range(b)) preds[b.cls].emplace_back(it->second, &b);
    }
  }

  EvalResult r;
  double ap_sum = 0;
  for (int c = 0; c < kNumClasses; ++c) {
    ClassResult cr;
    cr.name = kClassNames[c];
    cr.num_gt = num_gt[c];
    cr.num_pred = static_cast<int>(preds[c].size());
    MetricData md_tp;
    for (int t = 0; t < kNumThresholds; ++t) {
      MetricData md = accumulate(samples, preds[c], c, kDistThresholds[t]);
      cr.ap_at[t] = calc_ap(md);
      cr.ap += cr.ap_at[t];
      if (kDistThresholds[t] == kDistThresholdTp) md_tp = std::move(md);
    }
    cr.ap /= kNumThresholds;
    ap_sum += cr.ap;
    if (!md_tp.empty) {
      const std::string name = cr.name;
      cr.ate = calc_tp(md_tp, kTrans);
      cr.ase = calc_tp(md_tp, kScale);
      if (name != "traffic_cone") cr.aoe = calc_tp(md_tp, kOrient);
      if (name != "traffic_cone" && name != "barrier" && !md_tp.vel_all_nan)
        cr.ave = calc_tp(md_tp, kVel);
    }
    r.per_class.push_back(cr);
  }
  r.mAP = ap_sum / kNumClasses;
  r.mATE = mean_defined(r.per_class, &ClassResult::ate);
  r.mASE = mean_defined(r.per_class, &ClassResult::ase);
  r.mAOE = mean_defined(r.per_class, &ClassResult::aoe);
  r.mAVE = mean_defined(r.per_class, &ClassResult::ave);
  double nds = 5 * r.mAP;
  for (const std::optional<double>& e : {r.mATE, r.mASE, r.mAOE, r.mAVE})
    nds += e ? 1 - std::min(1.0, *e) : 0.0;  // an undefined mean scores as error 1
  r.NDS = nds / 9;
  return r;
}

}  // namespace eval
}  // namespace vedet
