// vedet-eval's metric on hand-computed cases (nuScenes devkit rules, docs/evaluation.md).
#include <cmath>
#include <cstdio>
#include <fstream>

#include <gtest/gtest.h>

#include "vedet/error.h"
#include "vedet/host/eval.h"

namespace {

using vedet::eval::Box;
using vedet::eval::ClassResult;
using vedet::eval::EvalResult;
using vedet::eval::Frame;

Box box(const char* cls, double x, double y, double score = 0) {
  Box b;
  b.cls = vedet::eval::class_index(cls);
  EXPECT_GE(b.cls, 0) << cls;
  b.score = score;
  b.center[0] = x;
  b.center[1] = y;
  b.center[2] = -1;
  b.size[0] = 2;
  b.size[1] = 4;
  b.size[2] = 1.5;
  b.yaw = 0.3;
  b.has_velocity = true;
  b.velocity[0] = 1;
  b.velocity[1] = -2;
  return b;
}

const ClassResult& cls(const EvalResult& r, const char* name) {
  return r.per_class.at(static_cast<size_t>(vedet::eval::class_index(name)));
}

// Two frames, three GT of every class each, 6 m apart, within every class range (<= 27.7 m).
std::vector<Frame> all_class_gt() {
  std::vector<Frame> gt(2);
  for (int f = 0; f < 2; ++f) {
    gt[static_cast<size_t>(f)].id = "frame" + std::to_string(f);
    for (int c = 0; c < vedet::eval::kNumClasses; ++c)
      for (int k = 0; k < 3; ++k)
        gt[static_cast<size_t>(f)].boxes.push_back(
            box(vedet::eval::kClassNames[c], -6 + 6 * k, -27 + 6 * c));
  }
  return gt;
}

// Predictions = GT moved by dx, with distinct scores.
std::vector<Frame> as_pred(std::vector<Frame> frames, double dx) {
  double s = 0.99;
  for (Frame& f : frames)
    for (Box& b : f.boxes) {
      b.center[0] += dx;
      b.score = s;
      s -= 0.001;
    }
  return frames;
}

TEST(Eval, PerfectDetections) {
  // Every prediction on its GT: precision 1 at every recall (left of the first point np.interp
  // holds prec[0] = 1), so AP = mean(1 - 0.1)/(1 - 0.1) = 1; errors 0; NDS = (5 + 4)/9 = 1.
  const std::vector<Frame> gt = all_class_gt();
  const EvalResult r = vedet::eval::evaluate(gt, as_pred(gt, 0.0));
  for (const ClassResult& c : r.per_class) {
    EXPECT_EQ(c.num_gt, 6) << c.name;
    EXPECT_DOUBLE_EQ(c.ap, 1.0) << c.name;
    for (double ap : c.ap_at) EXPECT_DOUBLE_EQ(ap, 1.0) << c.name;
    EXPECT_NEAR(*c.ate, 0, 1e-12);
    EXPECT_NEAR(*c.ase, 0, 1e-12);
  }
  EXPECT_FALSE(cls(r, "traffic_cone").aoe.has_value());
  EXPECT_FALSE(cls(r, "traffic_cone").ave.has_value());
  EXPECT_TRUE(cls(r, "barrier").aoe.has_value());
  EXPECT_FALSE(cls(r, "barrier").ave.has_value());
  EXPECT_DOUBLE_EQ(r.mAP, 1.0);
  EXPECT_NEAR(*r.mATE, 0, 1e-12);
  EXPECT_NEAR(*r.mASE, 0, 1e-12);
  EXPECT_NEAR(*r.mAOE, 0, 1e-12);
  EXPECT_NEAR(*r.mAVE, 0, 1e-12);
  EXPECT_NEAR(r.NDS, 1.0, 1e-12);
}

TEST(Eval, ShiftOf0p3) {
  // 0.3 m < every threshold: all matched, AP 1 everywhere; every match's error is 0.3, so the
  // cumulative-mean curve is 0.3 and ATE = 0.3.
  const std::vector<Frame> gt = all_class_gt();
  const EvalResult r = vedet::eval::evaluate(gt, as_pred(gt, 0.3));
  for (const ClassResult& c : r.per_class) {
    for (double ap : c.ap_at) EXPECT_DOUBLE_EQ(ap, 1.0) << c.name;
    EXPECT_NEAR(*c.ate, 0.3, 1e-9) << c.name;
  }
  EXPECT_NEAR(*r.mATE, 0.3, 1e-9);
  // NDS = (5 * 1 + (1 - 0.3) + 1 + 1 + 1) / 9.
  EXPECT_NEAR(r.NDS, (5 + 0.7 + 3) / 9, 1e-9);
}

TEST(Eval, ShiftOf0p7) {
  // 0.7 m: no match at 0.5 m (AP 0), all matched at 1, 2, 4 m; AP = 3/4.
  const std::vector<Frame> gt = all_class_gt();
  const EvalResult r = vedet::eval::evaluate(gt, as_pred(gt, 0.7));
  for (const ClassResult& c : r.per_class) {
    EXPECT_DOUBLE_EQ(c.ap_at[0], 0.0) << c.name;
    EXPECT_DOUBLE_EQ(c.ap_at[1], 1.0) << c.name;
    EXPECT_DOUBLE_EQ(c.ap_at[2], 1.0) << c.name;
    EXPECT_DOUBLE_EQ(c.ap_at[3], 1.0) << c.name;
    EXPECT_DOUBLE_EQ(c.ap, 0.75) << c.name;
    EXPECT_NEAR(*c.ate, 0.7, 1e-9) << c.name;
  }
}

TEST(Eval, ScoreOrderingKnownAp) {
  // 10 car GT; the two highest-scored predictions are false positives, then 10 exact hits.
  // Sequence FP FP TP*10: rec = [0, 0, .1, .2, ..., 1], prec = [0, 0, 1/3, 2/4, ..., 10/12].
  // np.interp at r = i/100 takes the last of the duplicate recall-0 points (prec 0), so for
  // 0.1k <= r <= 0.1(k+1) (k = 1..9) prec is linear from a = k/(k+2) to b = (k+1)/(k+3).
  // calc_ap uses i = 11..100: per segment the ten points t = 0.1..1.0 sum to
  // 10a + 5.5(b - a) = 4.5a + 5.5b, all above 0.1, so
  //   S = sum_k (4.5 k/(k+2) + 5.5 (k+1)/(k+3)) = 62.352453102453104
  //   AP = (S/90 - 0.1) / 0.9 = 0.6586722605241124  (the same at every threshold).
  // (The devkit does not make precision monotone; doing so would give (10/12-0.1)/0.9.)
  std::vector<Frame> gt(1), pred(1);
  gt[0].id = pred[0].id = "a";
  pred[0].boxes.push_back(box("car", 0, 30, 0.99));
  pred[0].boxes.push_back(box("car", 0, -30, 0.98));
  for (int i = 1; i <= 10; ++i) {
    gt[0].boxes.push_back(box("car", 4.0 * i, 0));
    pred[0].boxes.push_back(box("car", 4.0 * i, 0, 0.9 - 0.01 * i));
  }
  double s = 0;
  for (int k = 1; k <= 9; ++k) s += 4.5 * k / (k + 2) + 5.5 * (k + 1) / (k + 3);
  const double expected = (s / 90 - 0.1) / 0.9;
  EXPECT_NEAR(expected, 0.6586722605241124, 1e-12);
  const EvalResult r = vedet::eval::evaluate(gt, pred);
  const ClassResult& car = cls(r, "car");
  for (double ap : car.ap_at) EXPECT_NEAR(ap, expected, 1e-9);
  EXPECT_NEAR(car.ap, expected, 1e-9);
  // Other classes: no GT -> AP 0, TP errors null; they count in mAP (nuScenes averages all ten).
  EXPECT_NEAR(r.mAP, expected / 10, 1e-9);
  EXPECT_FALSE(cls(r, "truck").ate.has_value());
  EXPECT_NEAR(*r.mATE, 0, 1e-12);  // only car defines ATE
}

// One GT and one prediction of class `name` with the given edits.
EvalResult one_pair(const char* name, double dyaw, double size_factor, int size_dim,
                    double pvx, double pvy, bool pred_vel = true) {
  std::vector<Frame> gt(1), pred(1);
  gt[0].id = pred[0].id = "a";
  gt[0].boxes.push_back(box(name, 10, 5));
  Box p = box(name, 10, 5, 0.8);
  p.yaw += dyaw;
  p.size[size_dim] *= size_factor;
  p.velocity[0] = pvx;
  p.velocity[1] = pvy;
  p.has_velocity = pred_vel;
  pred[0].boxes.push_back(p);
  return vedet::eval::evaluate(gt, pred);
}

TEST(Eval, ScaleError) {
  // Length doubled: intersection V, union V + 2V - V = 2V, IoU 1/2, ASE = 1 - 1/2.
  // One match: rec = [1], the confidence is 0.8 at every recall point, so the error curve is
  // the single error from index 11 to 100.
  const EvalResult r = one_pair("car", 0, 2.0, 1, 1, -2);  // (kept: c refers into it)
  const ClassResult& c = cls(r, "car");
  EXPECT_NEAR(*c.ase, 0.5, 1e-12);
  EXPECT_NEAR(*c.ate, 0, 1e-12);
  EXPECT_NEAR(*c.aoe, 0, 1e-12);
  EXPECT_NEAR(*c.ave, 0, 1e-12);
  EXPECT_DOUBLE_EQ(c.ap, 1.0);
}

TEST(Eval, OrientationError) {
  EXPECT_NEAR(*cls(one_pair("car", M_PI / 2, 1, 0, 1, -2), "car").aoe, M_PI / 2, 1e-12);
  EXPECT_NEAR(*cls(one_pair("car", -M_PI / 2, 1, 0, 1, -2), "car").aoe, M_PI / 2, 1e-12);
  // Period 2 pi: off by pi is the worst case, pi; off by 2 pi - 0.1 is 0.1.
  EXPECT_NEAR(*cls(one_pair("car", M_PI, 1, 0, 1, -2), "car").aoe, M_PI, 1e-12);
  EXPECT_NEAR(*cls(one_pair("car", 2 * M_PI - 0.1, 1, 0, 1, -2), "car").aoe, 0.1, 1e-9);
  // Barrier: period pi, off by pi is 0, off by pi/2 is pi/2.
  const EvalResult rb = one_pair("barrier", M_PI, 1, 0, 1, -2);  // (kept: b refers into it)
  const ClassResult& b = cls(rb, "barrier");
  EXPECT_NEAR(*b.aoe, 0, 1e-12);
  EXPECT_FALSE(b.ave.has_value());
  EXPECT_NEAR(*cls(one_pair("barrier", M_PI / 2, 1, 0, 1, -2), "barrier").aoe, M_PI / 2, 1e-12);
  // Traffic cone: no orientation error.
  EXPECT_FALSE(cls(one_pair("traffic_cone", 1.0, 1, 0, 1, -2), "traffic_cone").aoe.has_value());
}

TEST(Eval, VelocityError) {
  // GT (1, -2), prediction (4, 2): |(3, 4)| = 5.
  const EvalResult r = one_pair("pedestrian", 0, 1, 0, 4, 2);
  EXPECT_NEAR(*cls(r, "pedestrian").ave, 5.0, 1e-12);
  EXPECT_NEAR(*r.mAVE, 5.0, 1e-12);
  // NDS = (5 * 0.1 + 1 + 1 + 1 + (1 - min(1, 5))) / 9 with only pedestrian present (mAP 0.1).
  EXPECT_NEAR(r.NDS, (0.5 + 3) / 9, 1e-12);
  // Prediction without velocity: not evaluated -> null, left out of mAVE (null too here).
  const EvalResult n = one_pair("pedestrian", 0, 1, 0, 0, 0, false);
  EXPECT_FALSE(cls(n, "pedestrian").ave.has_value());
  EXPECT_FALSE(n.mAVE.has_value());
}

TEST(Eval, PartlyMissingVelocity) {
  // Two matches, scores 0.9 (no velocity) and 0.8 (error 5). Devkit cummean: [0, 5] (0 before
  // the first value). rec = [.5, 1], conf = [.9, .8]; conf at recall r: 0.9 for r <= .5, then
  // linear to 0.8 at r = 1; the error curve interpolated on conf: 0 for r <= .5, then linear
  // from 0 to 5: err(r) = 10 (r - .5). Mean over i = 11..100: 40 zeros (11..50), then
  // sum_{i=51..100} 10 (i/100 - .5) = 0.1 * sum_{m=1..50} m = 127.5; AVE = 127.5 / 90.
  std::vector<Frame> gt(1), pred(1);
  gt[0].id = pred[0].id = "a";
  gt[0].boxes = {box("car", 10, 0), box("car", 20, 0)};
  Box p1 = box("car", 10, 0, 0.9), p2 = box("car", 20, 0, 0.8);
  p1.has_velocity = false;
  p2.velocity[0] = 4;
  p2.velocity[1] = 2;
  pred[0].boxes = {p1, p2};
  EXPECT_NEAR(*cls(vedet::eval::evaluate(gt, pred), "car").ave, 127.5 / 90, 1e-9);
}

TEST(Eval, ClassRangeFilter) {
  // Pedestrian range 40 m: the GT at 45 m is dropped, so the one prediction recalls all: AP 1.
  std::vector<Frame> gt(1), pred(1);
  gt[0].id = pred[0].id = "a";
  gt[0].boxes = {box("pedestrian", 10, 0), box("pedestrian", 45, 0)};
  pred[0].boxes = {box("pedestrian", 10, 0, 0.9)};
  EvalResult r = vedet::eval::evaluate(gt, pred);
  EXPECT_EQ(cls(r, "pedestrian").num_gt, 1);
  EXPECT_DOUBLE_EQ(cls(r, "pedestrian").ap, 1.0);
  // A prediction beyond range is dropped too (not a false positive): still AP 1.
  pred[0].boxes.push_back(box("pedestrian", 30, 30, 0.95));  // 42.4 m
  r = vedet::eval::evaluate(gt, pred);
  EXPECT_EQ(cls(r, "pedestrian").num_pred, 1);
  EXPECT_DOUBLE_EQ(cls(r, "pedestrian").ap, 1.0);
  // For a car (50 m) the same 45 m GT counts: recall 0.5 at precision 1.
  // prec = 1 up to r = .5, 0 beyond: points i = 11..50 give 0.9 each -> AP = 40*0.9/90/0.9 = 4/9.
  gt[0].boxes = {box("car", 10, 0), box("car", 45, 0)};
  pred[0].boxes = {box("car", 10, 0, 0.9)};
  EXPECT_NEAR(cls(vedet::eval::evaluate(gt, pred), "car").ap, 4.0 / 9, 1e-12);
}

TEST(Eval, AtMost500PredictionsPerFrame) {
  // One car GT; 600 predictions, the true one ranked `rank`, 599 false ones 36 m from it.
  for (int rank : {500, 501}) {
    std::vector<Frame> gt(1), pred(1);
    gt[0].id = pred[0].id = "a";
    gt[0].boxes = {box("car", 10, 0)};
    for (int i = 1; i <= 600; ++i) {
      const double score = 1.0 - 0.001 * i;
      pred[0].boxes.push_back(i == rank ? box("car", 10, 0, score) : box("car", -20, -20, score));
    }
    const EvalResult r = vedet::eval::evaluate(gt, pred);
    EXPECT_EQ(cls(r, "car").num_pred, 500);
    EXPECT_EQ(cls(r, "car").ate.has_value(), rank == 500) << rank;
  }
}

TEST(Eval, FrameNotInGroundTruth) {
  std::vector<Frame> gt(1), pred(1);
  gt[0].id = "a";
  pred[0].id = "b";
  EXPECT_THROW(vedet::eval::evaluate(gt, pred), vedet::Error);
}

TEST(Eval, GtFrameWithoutPredictions) {
  // A GT frame absent from the predictions counts as a frame with no predictions.
  std::vector<Frame> gt(2), pred(1);
  gt[0].id = pred[0].id = "a";
  gt[1].id = "b";
  gt[0].boxes = {box("car", 10, 0)};
  gt[1].boxes = {box("car", 10, 0)};
  pred[0].boxes = {box("car", 10, 0, 0.5)};
  EXPECT_NEAR(cls(vedet::eval::evaluate(gt, pred), "car").ap, 4.0 / 9, 1e-12);
}

std::string write_tmp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "vedet_eval_" + name;
  std::ofstream(path) << text;
  return path;
}

std::string load_error(const std::string& path, bool with_score) {
  try {
    vedet::eval::load_frames(path, with_score);
  } catch (const vedet::Error& e) {
    return e.what();
  }
  return "";
}

TEST(EvalIo, ReaderErrorsNameTheFile) {
  const std::string ok = R"({"label": "car", "center": [1, 2, 0], "size": [2, 4, 1.5], "yaw": 0)";
  struct Case {
    const char* name;
    std::string text;
    bool score;
    const char* needle;
  } cases[] = {
      {"bad.json", "{\"frames\": [", false, "not valid JSON"},
      {"noframes.json", "{}", false, "missing key 'frames'"},
      {"label.json", R"({"frames": [{"id": "a", "detections": [{"label": "cat", "center": [1, 2, 0], "size": [2, 4, 1.5], "yaw": 0}]}]})", false, "unknown label 'cat'"},
      {"score.json", "{\"frames\": [{\"id\": \"a\", \"detections\": [" + ok + "}]}]}", true, "missing key 'score'"},
      {"size.json", R"({"frames": [{"id": "a", "detections": [{"label": "car", "center": [1, 2, 0], "size": [2, 4], "yaw": 0}]}]})", false, "size"},
      {"noid.json", R"({"frames": [{"detections": []}]})", false, "missing key 'id'"},
      // Text from the file is shown escaped: a label with a newline stays one line (found by
      // the eval_json fuzzer).
      {"newline.json", R"({"frames": [{"id": "a", "detections": [{"label": "pedestri\n", "center": [1, 2, 0], "size": [2, 4, 1.5], "yaw": 0}]}]})", false, "unknown label 'pedestri\\x0a'"},
  };
  for (const Case& c : cases) {
    const std::string path = write_tmp(c.name, c.text);
    const std::string err = load_error(path, c.score);
    EXPECT_EQ(err.rfind(path + ": ", 0), 0u) << err;
    EXPECT_NE(err.find(c.needle), std::string::npos) << err;
    EXPECT_EQ(err.find('\n'), std::string::npos) << err;
  }
  EXPECT_NE(load_error("/nonexistent/x.json", false).find("/nonexistent/x.json: cannot open"),
            std::string::npos);
  // Ground truth needs no score; a null velocity is allowed.
  const std::string gt = write_tmp("gt.json", "{\"frames\": [{\"id\": \"a\", \"detections\": [" +
                                                  ok + ", \"velocity\": null}]}]}");
  EXPECT_EQ(load_error(gt, false), "");
  // The frame-id check names the prediction file.
  const std::string pred = write_tmp("pred.json", R"({"frames": [{"id": "zz", "detections": []}]})");
  try {
    vedet::eval::evaluate_files(gt, pred);
    ADD_FAILURE() << "no error";
  } catch (const vedet::Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(pred + ": frame id 'zz'", 0), 0u) << e.what();
  }
}

}  // namespace
