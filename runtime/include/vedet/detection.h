// Detections and the shared decode of the final layer's head outputs.
#pragma once
#include <vector>

#include "vedet/config.h"

namespace vedet {

struct Detection {
  int label = 0;     // class index
  float score = 0;
  int query = 0;
  float center[3] = {0, 0, 0};  // x, y, z of the box bottom (lidar frame, metres)
  float size[3] = {0, 0, 0};    // w, l, h
  float yaw = 0;
  float velocity[2] = {0, 0};
};

inline float inverse_sigmoid(float x) {
  // Matches the released implementation: clamp to [0, 1], then eps 1e-5 on both sides.
  x = x < 0.f ? 0.f : (x > 1.f ? 1.f : x);
  const float a = x > 1e-5f ? x : 1e-5f;
  const float b = (1.f - x) > 1e-5f ? (1.f - x) : 1e-5f;
  return __builtin_logf(a / b);
}

// Reference correction of one raw box code (10 values) in place: centre channels through
// sigmoid(b + inverse_sigmoid(q)) scaled to pc_range, velocity divided by mean_dt (pass 1 for
// single-frame models).
void correct_box_code(const ModelConfig& cfg, const float query_point[3], float velocity_divisor,
                      float code[10]);

// Top-k decode of the last layer: cls [M x classes] logits, box [M x 10] corrected codes.
// `order` is scratch of M*classes ints (no allocation inside). Returns the number written
// to out (at most max_num).
int decode_detections(const ModelConfig& cfg, const float* cls, const float* box, int* order,
                      Detection* out);

}  // namespace vedet
