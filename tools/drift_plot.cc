#include "drift_plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "bev_picture.h"
#include "vedet/error.h"

namespace vedet {

void write_sqnr_png(const std::string& path, const DriftResult& r, double threshold_db) {
  const int W = 900, H = 520, left = 80, right = 180, top = 40, bottom = 70;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const int L = r.cfg.num_layers;
  const char* names[] = {"layer_out", "head_cls", "head_box"};
  const cv::Scalar colors[] = {cv::Scalar(200, 80, 30), cv::Scalar(40, 160, 40), cv::Scalar(30, 30, 200)};
  double lo = threshold_db > 0 ? threshold_db : 1e9, hi = threshold_db > 0 ? threshold_db : -1e9;
  for (const TensorDrift& t : r.outputs) {
    const double v = t.stats.sqnr_db();
    if (t.layer >= 0 && std::isfinite(v)) {
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  if (lo > hi) lo = 0, hi = 60;
  lo = std::floor(lo / 5 - 1) * 5;
  hi = std::ceil(hi / 5 + 1) * 5;
  const int pw = W - left - right, ph = H - top - bottom;
  auto px = [&](double layer) {
    return left + static_cast<int>(L > 1 ? layer * pw / (L - 1) : pw / 2);
  };
  auto py = [&](double db) { return top + static_cast<int>((hi - db) / (hi - lo) * ph); };
  cv::rectangle(img, {left, top}, {left + pw, top + ph}, cv::Scalar(0, 0, 0), 1);
  char buf[64];
  for (double db = lo; db <= hi + 1e-9; db += 5) {
    cv::line(img, {left, py(db)}, {left + pw, py(db)}, cv::Scalar(225, 225, 225), 1);
    std::snprintf(buf, sizeof buf, "%.0f", db);
    cv::putText(img, buf, {left - 40, py(db) + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  }
  for (int l = 0; l < L; ++l) {
    std::snprintf(buf, sizeof buf, "%d", l);
    cv::putText(img, buf, {px(l) - 4, top + ph + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  }
  cv::putText(img, "decoder layer", {left + pw / 2 - 50, H - 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "SQNR (dB), int8 vs float", {left, top - 14}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1);
  if (threshold_db > 0)
    for (int x = left; x < left + pw; x += 12)
      cv::line(img, {x, py(threshold_db)}, {std::min(x + 6, left + pw), py(threshold_db)}, cv::Scalar(0, 0, 0), 1);
  for (int k = 0; k < 3; ++k) {
    cv::Point prev(-1, -1);
    for (const TensorDrift& t : r.outputs) {
      if (t.name != names[k] || t.layer < 0) continue;
      const double v = t.stats.sqnr_db();
      const cv::Point p(px(t.layer), py(std::isfinite(v) ? v : hi));
      if (prev.x >= 0) cv::line(img, prev, p, colors[k], 2, cv::LINE_AA);
      cv::circle(img, p, 4, colors[k], cv::FILLED, cv::LINE_AA);
      prev = p;
    }
    cv::line(img, {left + pw + 20, top + 20 + 24 * k}, {left + pw + 50, top + 20 + 24 * k}, colors[k], 2);
    cv::putText(img, names[k], {left + pw + 58, top + 25 + 24 * k}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  }
  if (threshold_db > 0) {
    std::snprintf(buf, sizeof buf, "threshold %.0f dB", threshold_db);
    cv::putText(img, buf, {left + pw + 20, top + 25 + 24 * 3}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  }
  write_png(path, img);
}

}  // namespace vedet
