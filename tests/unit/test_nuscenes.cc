// nuScenes in and out: the submission conversion both ways, the attribute rule, the official
// past-frame choice, and the manifest reader's refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>

#include "vedet/host/manifest.h"
#include "vedet/host/nuscenes.h"

namespace vedet {
namespace {

using nuscenes::SubmissionBox;

ModelConfig config(BoxYaw yaw) {
  ModelConfig c;
  c.classes = {"car", "truck", "construction_vehicle", "bus", "trailer", "barrier",
               "motorcycle", "bicycle", "pedestrian", "traffic_cone"};
  c.box_yaw = yaw;
  return c;
}

Quat random_rotation(std::mt19937& g, double tilt) {
  std::normal_distribution<double> n(0, tilt);
  std::uniform_real_distribution<double> u(-M_PI, M_PI);
  const double yaw = u(g), pitch = n(g), roll = n(g);
  // q = qz(yaw) qy(pitch) qx(roll)
  const Quat qz = {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)};
  const Quat qy = {std::cos(pitch / 2), 0, std::sin(pitch / 2), 0};
  const Quat qx = {std::cos(roll / 2), std::sin(roll / 2), 0, 0};
  auto mul = [](const Quat& a, const Quat& b) {
    return Quat{a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
  };
  return mul(mul(qz, qy), qx);
}

double angle_diff(double a, double b) {
  double d = std::fmod(a - b, 2 * M_PI);
  if (d > M_PI) d -= 2 * M_PI;
  if (d < -M_PI) d += 2 * M_PI;
  return std::abs(d);
}

// A box goes to the submission and back to within 1e-6 (in double precision, the conversions'
// own), for either yaw convention, with realistic mountings and poses (tilted lidar, pitch and
// roll of the vehicle, far from the global origin); a float32 Detection comes back as the
// nearest float32 of that.
TEST(NuscenesSubmission, BoxRoundTripsThroughTheSubmission) {
  std::mt19937 g(11);
  std::uniform_real_distribution<double> pos(-35, 35), sz(0.3, 12), vel(-15, 15), far(-2000, 2000);
  int kept = 0, dropped = 0;
  double worst = 0, worst_float_steps = 0;
  for (BoxYaw yaw_kind : {BoxYaw::kHeading, BoxYaw::kMmdet3dV0}) {
    const ModelConfig cfg = config(yaw_kind);
    for (int i = 0; i < 2000; ++i) {
      Pose l2e, e2g;
      l2e.rotation = random_rotation(g, 0.01);
      l2e.translation = {pos(g) / 30, pos(g) / 30, 1.8};
      e2g.rotation = random_rotation(g, 0.03);
      e2g.translation = {far(g), far(g), pos(g) / 10};
      Detection d;
      d.label = static_cast<int>(g() % 10);
      d.score = 0.5f;
      d.center[0] = static_cast<float>(pos(g) * 1.5);
      d.center[1] = static_cast<float>(pos(g) * 1.5);
      d.center[2] = static_cast<float>(pos(g) / 20);
      for (float& s : d.size) s = static_cast<float>(sz(g));
      d.yaw = static_cast<float>(std::uniform_real_distribution<double>(-M_PI, M_PI)(g));
      d.velocity[0] = static_cast<float>(vel(g));
      d.velocity[1] = static_cast<float>(vel(g));
      SubmissionBox b;
      if (!nuscenes::to_submission(cfg, d, l2e, e2g, "tok", &b)) {
        ++dropped;
        continue;
      }
      ++kept;
      const double qn = std::sqrt(b.rotation[0] * b.rotation[0] + b.rotation[1] * b.rotation[1] +
                                  b.rotation[2] * b.rotation[2] + b.rotation[3] * b.rotation[3]);
      EXPECT_NEAR(qn, 1.0, 1e-12);
      const nuscenes::LidarBox r = nuscenes::from_submission(cfg, b, l2e, e2g);
      const nuscenes::LidarBox want = nuscenes::lidar_box(d);
      EXPECT_EQ(r.label, d.label);
      EXPECT_EQ(r.score, want.score);
      double err = angle_diff(r.yaw, want.yaw);
      for (int k = 0; k < 3; ++k) {
        err = std::max(err, std::abs(r.center[k] - want.center[k]));
        err = std::max(err, std::abs(r.size[k] - want.size[k]));
      }
      for (int k = 0; k < 2; ++k) err = std::max(err, std::abs(r.velocity[k] - want.velocity[k]));
      EXPECT_LT(err, 1e-6);
      worst = std::max(worst, err);
      // Back in float32: the same values as the detection, to its own precision.
      for (int k = 0; k < 3; ++k) {
        const double step = std::nextafter(std::abs(d.center[k]), INFINITY) - std::abs(d.center[k]);
        worst_float_steps = std::max(worst_float_steps,
                                     std::abs(static_cast<float>(r.center[k]) - d.center[k]) / step);
      }
    }
  }
  // The double result is within 1e-13 of the float32 value it came from: it rounds back to it.
  EXPECT_EQ(worst_float_steps, 0.0);
  EXPECT_GT(kept, 1000);
  EXPECT_GT(dropped, 100);  // beyond the class range in the ego frame
  std::printf("round trip: %d boxes, largest error %.2e (double), %.0f float32 steps; %d beyond range\n",
              kept, worst, worst_float_steps, dropped);
}

// The two conventions differ by the export's -yaw - pi/2 and nothing else.
TEST(NuscenesSubmission, YawConventionsDifferByTheExportsRotation) {
  Pose id;
  Detection d;
  d.label = 0;
  d.yaw = 0.3f;
  d.size[0] = d.size[1] = d.size[2] = 1;
  SubmissionBox a, b;
  ASSERT_TRUE(nuscenes::to_submission(config(BoxYaw::kHeading), d, id, id, "t", &a));
  ASSERT_TRUE(nuscenes::to_submission(config(BoxYaw::kMmdet3dV0), d, id, id, "t", &b));
  EXPECT_NEAR(2 * std::atan2(a.rotation[3], a.rotation[0]), 0.3, 1e-7);
  EXPECT_NEAR(2 * std::atan2(b.rotation[3], b.rotation[0]), -0.3 - M_PI / 2, 1e-7);
}

// mmdet3d's NuScenesDataset._format_bbox, class by class, moving (> 0.2 m/s) and not.
TEST(NuscenesSubmission, AttributesFollowMmdet3dsExport) {
  const struct {
    const char* name;
    const char* moving;
    const char* still;
  } table[] = {{"car", "vehicle.moving", "vehicle.parked"},
               {"truck", "vehicle.moving", "vehicle.parked"},
               {"construction_vehicle", "vehicle.moving", "vehicle.parked"},
               {"bus", "vehicle.moving", "vehicle.stopped"},
               {"trailer", "vehicle.moving", "vehicle.parked"},
               {"barrier", "", ""},
               {"motorcycle", "cycle.with_rider", "cycle.without_rider"},
               {"bicycle", "cycle.with_rider", "cycle.without_rider"},
               {"pedestrian", "pedestrian.moving", "pedestrian.standing"},
               {"traffic_cone", "", ""}};
  for (const auto& t : table) {
    EXPECT_EQ(nuscenes::attribute_name(t.name, 0.15, 0.15), t.moving) << t.name;  // 0.212 m/s
    EXPECT_EQ(nuscenes::attribute_name(t.name, 0.2, 0.0), t.still) << t.name;     // not > 0.2
  }
}

// The official test-time choice (sweeps_num 1, sweep_range [3, 27]), worked out by hand from
// LoadMultiViewImageFromMultiSweepsFiles: index 3 + int((min(27, n) - 3) / 2).
TEST(NuscenesPast, OfficialSweepChoice) {
  EXPECT_EQ(nuscenes::official_sweep_index(0), -1);  // repeat the current frame
  EXPECT_EQ(nuscenes::official_sweep_index(1), 0);
  EXPECT_EQ(nuscenes::official_sweep_index(2), -2);  // the official code divides by zero
  EXPECT_EQ(nuscenes::official_sweep_index(3), -2);
  EXPECT_EQ(nuscenes::official_sweep_index(4), 3);
  EXPECT_EQ(nuscenes::official_sweep_index(6), 4);
  EXPECT_EQ(nuscenes::official_sweep_index(12), 7);
  EXPECT_EQ(nuscenes::official_sweep_index(18), 10);
  EXPECT_EQ(nuscenes::official_sweep_index(24), 13);
  EXPECT_EQ(nuscenes::official_sweep_index(27), 15);
  EXPECT_EQ(nuscenes::official_sweep_index(30), 15);
}

std::string temp_file(const std::string& name, const std::string& content) {
  const std::string path = ::testing::TempDir() + "vedet_nusc_" + name;
  std::ofstream(path, std::ios::binary) << content;
  return path;
}

std::string error_of(const std::string& path) {
  try {
    load_manifest(path);
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

const char kManifest[] = R"({"format": "vedet-manifest", "version": 1, "cameras": ["A", "B"],
 "frames": [{"id": "s1", "timestamp": 5, "features": "f1.npy",
   "lidar2ego": {"rotation_wxyz": [1, 0, 0, 0], "translation": [1, 0, 2]},
   "ego2global": {"rotation_wxyz": [0, 0, 0, 1], "translation": [100, 200, 0]},
   "images": ["a.jpg", "/abs/b.jpg"],
   "past": {"features": "p1.npy", "sweep": 4, "repeats_current": false,
            "motion": {"past_cam2lidar": [{"matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]},
                                          {"rotation_wxyz": [1,0,0,0], "translation": [0,0,1]}],
                       "dt": [0.5, 0.5]}}}]})";

TEST(Manifest, ReadsAndResolvesPaths) {
  const std::string p = temp_file("ok.json", kManifest);
  const Manifest m = load_manifest(p);
  ASSERT_EQ(m.frames.size(), 1u);
  const ManifestFrame& f = m.frames[0];
  EXPECT_EQ(f.id, "s1");
  EXPECT_EQ(f.features, ::testing::TempDir() + "f1.npy");
  EXPECT_EQ(f.images[1], "/abs/b.jpg");
  EXPECT_TRUE(f.has_poses);
  EXPECT_EQ(f.ego2global.translation[1], 200);
  ASSERT_TRUE(f.past.has_value());
  EXPECT_EQ(f.past->sweep, 4);
  EXPECT_EQ(f.past->motion.past_cam2lidar[1][2][3], 1);
  EXPECT_DOUBLE_EQ(f.past->motion.mean_dt(), 0.5);
}

TEST(Manifest, RefusesBadFilesInOneLine) {
  const std::string good = kManifest;
  const struct {
    const char* from;
    const char* to;
    const char* needle;
  } cases[] = {
      {"\"version\": 1", "\"version\": 2", "manifest version 2"},
      {"vedet-manifest", "something", "not a vedet-manifest"},
      {"\"a.jpg\", ", "", "must list 2 image paths"},
      {"\"translation\": [1, 0, 2]", "\"translation\": [1, 0]", "lidar2ego.translation"},
      {"[0, 0, 0, 1], \"translation\": [100", "[0, 0, 0, 2], \"translation\": [100", "not a unit quaternion"},
      {"\"dt\": [0.5, 0.5]", "\"dt\": [0.5]", "past.motion.dt"},
      {"\"timestamp\": 5", "\"timestamp\": 5.5", "microseconds"},
      {"\"lidar2ego\"", "\"lidar2egoo\"", "needs both lidar2ego and ego2global"},
      {"\"past_cam2lidar\"", "\"cur_from_past\"", "cur_from_past needs the rig"},
  };
  for (const auto& c : cases) {
    std::string s = good;
    const size_t at = s.find(c.from);
    ASSERT_NE(at, std::string::npos) << c.from;
    s.replace(at, std::string(c.from).size(), c.to);
    const std::string p = temp_file("bad.json", s);
    const std::string msg = error_of(p);
    EXPECT_EQ(msg.rfind(p + ": ", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.needle), std::string::npos) << c.needle << " / " << msg;
  }
  // Two frames with one id.
  std::string s = good;
  const size_t a = s.find("{\"id\"");
  const size_t b = s.rfind("]}");
  const std::string frame = s.substr(a, b - a);
  s.insert(b, ", " + frame);
  const std::string p = temp_file("dup.json", s);
  EXPECT_NE(error_of(p).find("appears twice"), std::string::npos) << error_of(p);
}

}  // namespace
}  // namespace vedet
