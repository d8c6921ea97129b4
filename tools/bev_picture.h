// Bird's-eye-view pictures of detections (OpenCV): ego at the centre, x forward (up), y left.
#pragma once
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/detection.h"

namespace vedet {

struct BevLayer {
  const std::vector<Detection>* detections;
  std::string name;   // legend text
  int thickness = 2;  // line width in pixels
  bool dashed = false;
  // Ground truth: one colour (white) instead of the class colours, and drawn whatever its
  // score (ground-truth boxes have none).
  bool ground_truth = false;
};

// One colour per class index (BGR), cycling if there are more classes.
cv::Scalar class_colour(int label);

// The colour a box of this layer is drawn in, and whether the layer's box passes min_score.
cv::Scalar layer_colour(const BevLayer& layer, int label);
bool layer_shows(const BevLayer& layer, const Detection& d, float min_score);

// The bird's-eye view of every layer's boxes (score >= min_score) over a metric grid covering
// post_center_range, as a pixels x pixels BGR image.
cv::Mat draw_bev(const ModelConfig& cfg, const std::vector<BevLayer>& layers, float min_score,
                 int pixels = 900);

// Writes img as a PNG. Throws vedet::Error naming the file on failure.
void write_png(const std::string& path, const cv::Mat& img);

// draw_bev at 900 x 900, written as a PNG. Throws vedet::Error naming the file on failure.
void write_bev_png(const std::string& path, const ModelConfig& cfg,
                   const std::vector<BevLayer>& layers, float min_score);

}  // namespace vedet
