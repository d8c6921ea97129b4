#include <algorithm>
#include <cmath>

#include "vedet/detection.h"

namespace vedet {

namespace {
float sigmoid(float x) { return 1.f / (1.f + std::exp(-x)); }
}  // namespace

void correct_box_code(const ModelConfig& cfg, const float q[3], float velocity_divisor,
                      float b[10]) {
  const auto& pc = cfg.pc_range;
  b[0] = sigmoid(b[0] + inverse_sigmoid(q[0]));
  b[1] = sigmoid(b[1] + inverse_sigmoid(q[1]));
  b[4] = sigmoid(b[4] + inverse_sigmoid(q[2]));
  b[0] = static_cast<float>(b[0] * (pc[3] - pc[0]) + pc[0]);
  b[1] = static_cast<float>(b[1] * (pc[4] - pc[1]) + pc[1]);
  b[4] = static_cast<float>(b[4] * (pc[5] - pc[2]) + pc[2]);
  b[8] /= velocity_divisor;
  b[9] /= velocity_divisor;
}

int decode_detections(const ModelConfig& cfg, const float* cls, const float* box, int* order,
                      Detection* out) {
  const int classes = cfg.num_classes();
  const int n = cfg.num_query * classes;
  for (int i = 0; i < n; ++i) order[i] = i;
  // Descending score, ties to the lower flat index: a total order, so no stable sort (and no
  // allocation) is needed. Scores are compared after the sigmoid, as the reference does.
  auto better = [cls](int a, int b) {
    const float sa = sigmoid(cls[a]), sb = sigmoid(cls[b]);
    return sa > sb || (sa == sb && a < b);
  };
  const int k = std::min(cfg.max_num, n);
  std::partial_sort(order, order + k, order + n, better);
  const auto& pr = cfg.post_center_range;
  int kept = 0;
  for (int i = 0; i < k; ++i) {
    const int idx = order[i];
    const int q = idx / classes;
    const float* b = box + static_cast<size_t>(q) * ModelConfig::kCodeSize;
    const float cx = b[0], cy = b[1], cz = b[4];
    if (!(cx >= pr[0] && cy >= pr[1] && cz >= pr[2] && cx <= pr[3] && cy <= pr[4] &&
          cz <= pr[5]))
      continue;
    Detection& d = out[kept++];
    d.label = idx % classes;
    d.query = q;
    d.score = sigmoid(cls[idx]);
    d.size[0] = std::exp(b[2]);
    d.size[1] = std::exp(b[3]);
    d.size[2] = std::exp(b[5]);
    d.center[0] = cx;
    d.center[1] = cy;
    d.center[2] = cz - 0.5f * d.size[2];
    d.yaw = std::atan2(b[6], b[7]);
    d.velocity[0] = b[8];
    d.velocity[1] = b[9];
  }
  return kept;
}

}  // namespace vedet
