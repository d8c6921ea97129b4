#include "bev_picture.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "vedet/error.h"
#include "vedet/host/output_file.h"

namespace vedet {

cv::Scalar class_colour(int label) {
  static const cv::Scalar colours[] = {
      {60, 180, 75},  {75, 25, 230},  {200, 130, 0},  {48, 130, 245}, {180, 30, 145},
      {240, 240, 70}, {230, 50, 240}, {60, 245, 210}, {0, 0, 128},    {128, 128, 0}};
  return colours[(label % 10 + 10) % 10];
}

cv::Scalar layer_colour(const BevLayer& layer, int label) {
  return layer.ground_truth ? cv::Scalar(255, 255, 255) : class_colour(label);
}

bool layer_shows(const BevLayer& layer, const Detection& d, float min_score) {
  return layer.ground_truth || d.score >= min_score;
}

cv::Mat draw_bev(const ModelConfig& cfg, const std::vector<BevLayer>& layers, float min_score,
                 int pixels) {
  const auto& r = cfg.post_center_range;
  const double half = std::max({std::abs(r[0]), std::abs(r[1]), std::abs(r[3]), std::abs(r[4])});
  const double px_per_m = pixels / (2.0 * half);
  cv::Mat img(pixels, pixels, CV_8UC3, cv::Scalar(30, 30, 30));
  // Lidar x (forward) points up, y (left) points left.
  auto to_px = [&](double x, double y) {
    return cv::Point2d(pixels / 2.0 - y * px_per_m, pixels / 2.0 - x * px_per_m);
  };
  for (int ring = 10; ring <= half; ring += 10)
    cv::circle(img, to_px(0, 0), static_cast<int>(ring * px_per_m), cv::Scalar(70, 70, 70), 1,
               cv::LINE_AA);
  const double pr[6] = {cfg.pc_range[0], cfg.pc_range[1], 0, cfg.pc_range[3], cfg.pc_range[4], 0};
  cv::rectangle(img, to_px(pr[3], pr[4]), to_px(pr[0], pr[1]), cv::Scalar(90, 90, 90), 1);
  cv::drawMarker(img, to_px(0, 0), cv::Scalar(255, 255, 255), cv::MARKER_TRIANGLE_UP, 14, 2);

  for (size_t li = 0; li < layers.size(); ++li) {
    const BevLayer& layer = layers[li];
    for (const Detection& d : *layer.detections) {
      if (!layer_shows(layer, d, min_score)) continue;
      // Footprint: length l along the heading (cos yaw, sin yaw), width w across it.
      const double c = std::cos(d.yaw), s = std::sin(d.yaw);
      const double hl = 0.5 * d.size[1], hw = 0.5 * d.size[0];
      const double corners[4][2] = {{hl, hw}, {hl, -hw}, {-hl, -hw}, {-hl, hw}};
      std::vector<cv::Point> poly;
      for (const auto& k : corners) {
        const double x = d.center[0] + c * k[0] - s * k[1];
        const double y = d.center[1] + s * k[0] + c * k[1];
        poly.push_back(to_px(x, y));
      }
      const cv::Scalar col = layer_colour(layer, d.label);
      if (layer.dashed) {
        for (int e = 0; e < 4; ++e) {
          const cv::Point2d a = poly[e], b = poly[(e + 1) % 4];
          for (int t = 0; t < 6; t += 2)
            cv::line(img, a + (b - a) * (t / 6.0), a + (b - a) * ((t + 1) / 6.0), col,
                     layer.thickness, cv::LINE_AA);
        }
      } else {
        cv::polylines(img, poly, true, col, layer.thickness, cv::LINE_AA);
      }
      cv::line(img, to_px(d.center[0], d.center[1]),
               to_px(d.center[0] + c * hl, d.center[1] + s * hl), col, layer.thickness,
               cv::LINE_AA);
    }
    cv::putText(img, layer.name + (layer.dashed ? " (dashed)" : " (solid)"),
                cv::Point(12, 24 + 22 * static_cast<int>(li)), cv::FONT_HERSHEY_SIMPLEX, 0.6,
                cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
  }
  cv::putText(img, "rings every 10 m, x forward (up), score >= " + cv::format("%.2f", min_score),
              cv::Point(12, pixels - 14), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(200, 200, 200), 1, cv::LINE_AA);
  return img;
}

void write_png(const std::string& path, const cv::Mat& img) {
  std::vector<unsigned char> png;
  bool ok = false;
  try {
    ok = cv::imencode(".png", img, png);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) throw Error(path, "cannot encode the PNG picture");
  write_file_atomic(path, png.data(), png.size());
}

void write_bev_png(const std::string& path, const ModelConfig& cfg,
                   const std::vector<BevLayer>& layers, float min_score) {
  write_png(path, draw_bev(cfg, layers, min_score, 900));
}

}  // namespace vedet
