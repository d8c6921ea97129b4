// Bird's-eye-view pictures of detections (OpenCV): ego at the centre, x forward (up), y left.
#pragma once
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
};

// Draws the boxes of every layer with score >= min_score over a metric grid covering
// post_center_range, and writes a PNG. Throws vedet::Error naming the file on failure.
void write_bev_png(const std::string& path, const ModelConfig& cfg,
                   const std::vector<BevLayer>& layers, float min_score);

}  // namespace vedet
