// Detection decode: top-k ties, inverse sigmoid clamp, range filter, box conventions.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "vedet/detection.h"

namespace vedet {
namespace {

ModelConfig small_config(int queries, int max_num) {
  ModelConfig c;
  c.num_query = queries;
  c.classes = {"a", "b", "c"};
  c.max_num = max_num;
  c.pc_range = {-50, -50, -5, 50, 50, 3};
  c.post_center_range = {-60, -60, -10, 60, 60, 10};
  return c;
}

TEST(InverseSigmoid, ClampsLikeTheReleasedCode) {
  EXPECT_FLOAT_EQ(inverse_sigmoid(0.5f), 0.f);
  EXPECT_FLOAT_EQ(inverse_sigmoid(0.f), std::log(1e-5f));
  EXPECT_FLOAT_EQ(inverse_sigmoid(-3.f), std::log(1e-5f));   // clamped to 0 first
  EXPECT_FLOAT_EQ(inverse_sigmoid(1.f), std::log(1.f / 1e-5f));
  EXPECT_FLOAT_EQ(inverse_sigmoid(7.f), std::log(1.f / 1e-5f));
  EXPECT_NEAR(inverse_sigmoid(0.8f), std::log(0.8f / 0.2f), 1e-6);
}

TEST(Decode, TiesGoToTheLowerFlatIndex) {
  const ModelConfig cfg = small_config(4, 5);
  // Every logit equal except one clear winner at query 2, class 1 (flat 7).
  std::vector<float> cls(12, 0.25f);
  cls[7] = 3.f;
  std::vector<float> box(4 * 10, 0.f);
  std::vector<int> order(12);
  std::vector<Detection> out(5);
  const int n = decode_detections(cfg, cls.data(), box.data(), order.data(), out.data());
  ASSERT_EQ(n, 5);
  EXPECT_EQ(out[0].query, 2);
  EXPECT_EQ(out[0].label, 1);
  const int expect_flat[4] = {0, 1, 2, 3};
  for (int i = 1; i < 5; ++i) EXPECT_EQ(out[i].query * 3 + out[i].label, expect_flat[i - 1]);
}

TEST(Decode, BoxConventionsAndRangeFilter) {
  ModelConfig cfg = small_config(2, 6);
  std::vector<float> cls = {5, -5, -5, 4, -5, -5};
  std::vector<float> box(20, 0.f);
  // query 0: centre (1, 2, 0.5), log sizes, yaw from sin/cos, velocity
  float* b = box.data();
  b[0] = 1;
  b[1] = 2;
  b[4] = 0.5f;
  b[2] = std::log(2.f);
  b[3] = std::log(4.f);
  b[5] = std::log(1.5f);
  b[6] = 1;
  b[7] = 0;
  b[8] = 3;
  b[9] = -1;
  // query 1: centre outside post_center_range in x (inclusive bound at 60 passes, 60.5 fails)
  box[10] = 60.5f;
  std::vector<int> order(6);
  std::vector<Detection> out(6);
  const int n = decode_detections(cfg, cls.data(), box.data(), order.data(), out.data());
  // Six kept by score, three of them on query 1 are filtered.
  ASSERT_EQ(n, 3);
  const Detection& d = out[0];
  EXPECT_EQ(d.query, 0);
  EXPECT_EQ(d.label, 0);
  EXPECT_NEAR(d.score, 1 / (1 + std::exp(-5.f)), 1e-7);
  EXPECT_FLOAT_EQ(d.center[2], 0.5f - 0.75f);  // bottom centre
  EXPECT_FLOAT_EQ(d.size[0], 2.f);
  EXPECT_FLOAT_EQ(d.size[1], 4.f);
  EXPECT_FLOAT_EQ(d.size[2], 1.5f);
  EXPECT_NEAR(d.yaw, M_PI / 2, 1e-6);
  EXPECT_FLOAT_EQ(d.velocity[0], 3.f);
  box[10] = 60.f;  // on the bound: kept
  EXPECT_EQ(decode_detections(cfg, cls.data(), box.data(), order.data(), out.data()), 6);
}

TEST(CorrectBoxCode, ReferencePointAndVelocityScale) {
  ModelConfig cfg = small_config(1, 1);
  float code[10] = {0, 0, 0, 0, 0, 0, 0, 1, 2, 4};
  const float q[3] = {0.75f, 0.5f, 0.25f};
  correct_box_code(cfg, q, 0.5f, code);
  EXPECT_NEAR(code[0], 0.75 * 100 - 50, 1e-4);  // sigmoid(inverse_sigmoid(q)) = q
  EXPECT_NEAR(code[1], 0.0, 1e-4);
  EXPECT_NEAR(code[4], 0.25 * 8 - 5, 1e-5);
  EXPECT_FLOAT_EQ(code[8], 4.f);
  EXPECT_FLOAT_EQ(code[9], 8.f);
}

}  // namespace
}  // namespace vedet
