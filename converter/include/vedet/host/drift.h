// Drift of the int8 path against the float path on the same inputs (vedet-drift): per dumped
// tensor and per decoder layer, per intermediate stage, and per detection.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/detection.h"

namespace vedet {

struct DriftFiles {
  std::string model, checkpoint, config, rig, features, prev_features, motion;
  // Or the frame as camera images (a model with an image network), read by the caller: per
  // camera BGR at the network input size, rows of 3 x input width bytes; the names for messages.
  std::vector<std::vector<uint8_t>> images, prev_images;
  std::string images_name, prev_images_name;
};

// Accumulates the agreement of a float reference x and its int8 counterpart y.
struct DriftStats {
  double sum_xx = 0, sum_yy = 0, sum_xy = 0, sum_ee = 0, max_abs = 0, max_steps = 0;
  size_t count = 0;
  void add(double x, double y, double step);  // step <= 0: not counted in max_steps
  double cosine() const;
  double sqnr_db() const;  // 10 log10(|x|^2 / |x - y|^2); +inf when equal
};

struct TensorDrift {
  std::string name;  // "layer_out", "self.q", ...
  int layer = -1;    // -1: not per layer
  bool has_steps = false;  // max_steps meaningful (the tensor has one int8/int16 step)
  DriftStats stats;
};

struct DetectionDrift {
  double score_threshold = 0.3, match_distance = 0.5;
  int float_count = 0, int8_count = 0, matched = 0;  // above the threshold
  double mean_center_distance = 0, max_center_distance = 0, mean_score_difference = 0;
  double matched_fraction() const {
    return float_count ? static_cast<double>(matched) / float_count : 1.0;
  }
};

struct DriftResult {
  ModelConfig cfg;
  std::vector<TensorDrift> outputs;  // the dump tensors (docs/formats.md), per layer
  std::vector<TensorDrift> stages;   // every quantised activation, per layer
  // From images: every tensor of the image network (its graph's names), pooled over the
  // cameras (and frames); then "features" in `stages` is the decoder's entry from images.
  std::vector<TensorDrift> image_stages;
  DetectionDrift detections;
  std::vector<Detection> float_detections, int8_detections;
  double float_ms = 0, int8_ms = 0;
};

// Runs both paths (each failure names its file; a model converted for another rig than --rig
// is refused).
DriftResult compute_drift(const DriftFiles& files, int threads, double score_threshold = 0.3,
                          double match_distance = 0.5);

// Greedy matching by descending float score: same class, BEV centre distance <= max_distance,
// among detections with score >= threshold.
DetectionDrift match_detections(const std::vector<Detection>& ref, const std::vector<Detection>& q,
                                double threshold, double max_distance);

// The text report printed by vedet-drift (also the body of report.md).
std::string format_drift(const DriftResult& r, bool markdown);

// The same as JSON (vedet-drift --json): per tensor SQNR (null when exact), cosine, largest
// error, and the sums sum_xx / sum_ee that pool several frames; the detection agreement.
std::string drift_json(const DriftResult& r);

}  // namespace vedet
