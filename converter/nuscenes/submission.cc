// nuScenes out: detections of the lidar frame as a submission file, and back.
#include <cmath>

#include "../io/json_util.h"

#include "vedet/error.h"
#include "vedet/host/eval.h"
#include "vedet/host/nuscenes.h"

namespace vedet {
namespace nuscenes {

namespace {

Quat mul(const Quat& a, const Quat& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

Quat conj(const Quat& q) { return {q[0], -q[1], -q[2], -q[3]}; }

Vec3 rotate(const Mat3& r, const Vec3& v) {
  Vec3 o{};
  for (int i = 0; i < 3; ++i) o[i] = r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2];
  return o;
}

Vec3 rotate_back(const Mat3& r, const Vec3& v) {  // r^T v
  Vec3 o{};
  for (int i = 0; i < 3; ++i) o[i] = r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2];
  return o;
}

Mat3 mul3(const Mat3& a, const Mat3& b) {
  Mat3 o{};
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) o[i][k] = a[i][0] * b[0][k] + a[i][1] * b[1][k] + a[i][2] * b[2][k];
  return o;
}

// The quaternion of a rotation by `angle` about z (pyquaternion's Quaternion(axis=[0, 0, 1], radians=angle)).
Quat about_z(double angle) { return {std::cos(angle / 2), 0, 0, std::sin(angle / 2)}; }

double wrap(double a) {
  const double two_pi = 6.28318530717958647692;
  a = std::fmod(a, two_pi);
  if (a <= -two_pi / 2) a += two_pi;
  if (a > two_pi / 2) a -= two_pi;
  return a;
}

}  // namespace

std::string attribute_name(const std::string& name, double vx, double vy) {
  // mmdet3d's NuScenesDataset._format_bbox (and its DefaultAttribute table).
  if (std::sqrt(vx * vx + vy * vy) > 0.2) {
    if (name == "car" || name == "construction_vehicle" || name == "bus" || name == "truck" ||
        name == "trailer")
      return "vehicle.moving";
    if (name == "bicycle" || name == "motorcycle") return "cycle.with_rider";
  } else {
    if (name == "pedestrian") return "pedestrian.standing";
    if (name == "bus") return "vehicle.stopped";
  }
  if (name == "car" || name == "trailer" || name == "truck" || name == "construction_vehicle")
    return "vehicle.parked";
  if (name == "pedestrian") return "pedestrian.moving";
  if (name == "bus") return "vehicle.moving";
  if (name == "motorcycle" || name == "bicycle") return "cycle.without_rider";
  return "";
}

std::string submission_classes_problem(const ModelConfig& cfg) {
  for (const std::string& c : cfg.classes)
    if (eval::class_index(c) < 0)
      return "class '" + printable(c) + "' of the model is not a nuScenes detection class";
  return "";
}

LidarBox lidar_box(const Detection& d) {
  LidarBox b;
  b.label = d.label;
  b.score = d.score;
  for (int i = 0; i < 3; ++i) {
    b.center[i] = d.center[i];
    b.size[i] = d.size[i];
  }
  b.yaw = d.yaw;
  b.velocity[0] = d.velocity[0];
  b.velocity[1] = d.velocity[1];
  return b;
}

bool to_submission(const ModelConfig& cfg, const LidarBox& d, const Pose& lidar2ego,
                   const Pose& ego2global, const std::string& sample_token, SubmissionBox* out) {
  const std::string& name = cfg.classes.at(static_cast<size_t>(d.label));
  const Mat3 r_le = matrix_from_quat(lidar2ego.rotation), r_eg = matrix_from_quat(ego2global.rotation);
  // The box in the lidar frame: gravity centre, heading about z, velocity (vx, vy, 0).
  Vec3 c = {d.center[0], d.center[1], d.center[2] + 0.5 * d.size[2]};
  Quat q = about_z(heading_of_yaw(cfg, d.yaw));
  Vec3 v = {d.velocity[0], d.velocity[1], 0};
  // Lidar -> ego, then the range filter of the export (BEV radius in the ego frame).
  c = rotate(r_le, c);
  for (int i = 0; i < 3; ++i) c[i] += lidar2ego.translation[i];
  q = mul(lidar2ego.rotation, q);
  v = rotate(r_le, v);
  const int k = eval::class_index(name);
  if (k < 0) throw Error("--nuscenes-out", submission_classes_problem(cfg));
  if (std::sqrt(c[0] * c[0] + c[1] * c[1]) > eval::kClassRange[k]) return false;
  // Ego -> global.
  c = rotate(r_eg, c);
  for (int i = 0; i < 3; ++i) c[i] += ego2global.translation[i];
  q = mul(ego2global.rotation, q);
  v = rotate(r_eg, v);
  SubmissionBox& b = *out;
  b.sample_token = sample_token;
  for (int i = 0; i < 3; ++i) {
    b.translation[i] = c[i];
    b.size[i] = d.size[i];
  }
  for (int i = 0; i < 4; ++i) b.rotation[i] = q[i];
  b.velocity[0] = v[0];
  b.velocity[1] = v[1];
  b.detection_name = name;
  b.detection_score = d.score;
  b.attribute_name = attribute_name(name, v[0], v[1]);
  return true;
}

LidarBox from_submission(const ModelConfig& cfg, const SubmissionBox& b, const Pose& lidar2ego,
                         const Pose& ego2global) {
  const Mat3 r_le = matrix_from_quat(lidar2ego.rotation), r_eg = matrix_from_quat(ego2global.rotation);
  Vec3 c = {b.translation[0], b.translation[1], b.translation[2]};
  for (int i = 0; i < 3; ++i) c[i] -= ego2global.translation[i];
  c = rotate_back(r_eg, c);
  for (int i = 0; i < 3; ++i) c[i] -= lidar2ego.translation[i];
  c = rotate_back(r_le, c);
  const Quat q = mul(conj(lidar2ego.rotation), mul(conj(ego2global.rotation),
                                                   {b.rotation[0], b.rotation[1], b.rotation[2], b.rotation[3]}));
  const Vec3 x = rotate(matrix_from_quat(q), {1, 0, 0});
  // The export keeps the first two global components of R (vx, vy, 0): solve that 2x2 system.
  const Mat3 r = mul3(r_eg, r_le);
  const double det = r[0][0] * r[1][1] - r[0][1] * r[1][0];
  LidarBox d;
  for (int k = 0; k < cfg.num_classes(); ++k)
    if (cfg.classes[static_cast<size_t>(k)] == b.detection_name) d.label = k;
  d.score = b.detection_score;
  d.center[0] = c[0];
  d.center[1] = c[1];
  d.center[2] = c[2] - 0.5 * b.size[2];
  for (int i = 0; i < 3; ++i) d.size[i] = b.size[i];
  d.yaw = wrap(yaw_of_heading(cfg, std::atan2(x[1], x[0])));
  d.velocity[0] = (r[1][1] * b.velocity[0] - r[0][1] * b.velocity[1]) / det;
  d.velocity[1] = (-r[1][0] * b.velocity[0] + r[0][0] * b.velocity[1]) / det;
  return d;
}

std::string submission_json(
    const std::vector<std::pair<std::string, std::vector<SubmissionBox>>>& results) {
  nlohmann::ordered_json j;
  j["meta"] = {{"use_camera", true},
               {"use_lidar", false},
               {"use_radar", false},
               {"use_map", false},
               {"use_external", false}};
  j["results"] = nlohmann::ordered_json::object();
  for (const auto& [token, boxes] : results) {
    nlohmann::ordered_json arr = nlohmann::ordered_json::array();
    for (const SubmissionBox& b : boxes) {
      nlohmann::ordered_json o;
      o["sample_token"] = b.sample_token;
      o["translation"] = {b.translation[0], b.translation[1], b.translation[2]};
      o["size"] = {b.size[0], b.size[1], b.size[2]};
      o["rotation"] = {b.rotation[0], b.rotation[1], b.rotation[2], b.rotation[3]};
      o["velocity"] = {b.velocity[0], b.velocity[1]};
      o["detection_name"] = b.detection_name;
      o["detection_score"] = b.detection_score;
      o["attribute_name"] = b.attribute_name;
      arr.push_back(o);
    }
    j["results"][token] = arr;
  }
  return json_util::dump(j) + "\n";
}

}  // namespace nuscenes
}  // namespace vedet
