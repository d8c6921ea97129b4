// nuScenes in and out (docs/nuscenes.md).
//
// In: a dataroot's tables (scene, sample, sample_data, calibrated_sensor, ego_pose, sensor)
// to the rig of a scene, each sample's past frame and motion as the official pipeline picks
// them, and a frame manifest. Out: detections in the lidar frame to a submission file as the
// nuScenes devkit reads it, and submissions back to boxes. Every failure throws
// vedet::Error("<file>: <problem>").
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/detection.h"
#include "vedet/host/manifest.h"
#include "vedet/rig.h"

namespace vedet {
namespace nuscenes {

// The six cameras in the order of the released model (and of mmdet3d's info files).
extern const std::vector<std::string> kCameraOrder;

struct SampleData {
  std::string token, sample_token, ego_pose_token, calibrated_sensor_token, filename, prev, next;
  std::string channel;  // from the sensor table, through calibrated_sensor
  int64_t timestamp = 0;
  bool is_key_frame = false;
  int width = 0, height = 0;
};

struct CalibratedSensor {
  std::string token, sensor_token;
  Pose pose;  // sensor -> ego
  bool has_intrinsic = false;
  Mat3 intrinsic{};
};

struct Sample {
  std::string token, scene_token, prev, next;
  int64_t timestamp = 0;
  std::map<std::string, std::string> data;  // channel -> key-frame sample_data token
};

struct Scene {
  std::string token, name, first_sample_token;
};

struct Tables {
  std::string dataroot, version;
  std::vector<Scene> scenes;  // file order
  std::map<std::string, Sample> samples;
  std::map<std::string, SampleData> sample_data;
  std::map<std::string, CalibratedSensor> calibrated_sensors;
  std::map<std::string, Pose> ego_poses;
};

// Reads DATAROOT/VERSION/{scene,sample,sample_data,calibrated_sensor,ego_pose,sensor}.json.
// References are checked when they are used, each failure naming the table and the token.
Tables load_tables(const std::string& dataroot, const std::string& version);

struct PrepareOptions {
  std::vector<std::string> scenes;   // scene names; with samples empty too: every scene
  std::vector<std::string> samples;  // sample tokens (their scenes' order is kept)
  std::vector<std::string> cameras = kCameraOrder;
  int input_h = 0, input_w = 0, pad_divisor = 32;
  int frames = 2;           // 2: each sample gets its past frame and motion
  std::string rig_sample;   // empty: the static calibration; else that sample's composition
  bool write_features = false;  // name features files after the captures
};

struct Prepared {
  Rig rig;
  Manifest manifest;  // image paths relative to the dataroot, features to the features dir
  // Largest difference over the frames and cameras between a sample's own camera-to-lidar
  // composition (ego poses at the camera's and the lidar's timestamps) and the rig's.
  double max_rotation_deviation_deg = 0, max_translation_deviation_m = 0;
  std::vector<std::string> notes;  // one line each: what the user should know
};

Prepared prepare(const Tables& t, const PrepareOptions& o);

// The camera-to-lidar transform of one camera sample_data as mmdet3d's info files compose it
// (obtain_sensor2top): camera -> ego at the camera's timestamp -> global -> ego at the lidar's
// timestamp -> lidar.
Mat4 sensor_to_lidar(const Pose& sensor2ego, const Pose& ego2global_sensor, const Pose& lidar2ego,
                     const Pose& ego2global_lidar);

// The index of the past frame in a sample's camera sweeps, as the official test-time loader
// picks it (LoadMultiViewImageFromMultiSweepsFiles, sweeps_num 1, sweep_range [3, 27]); -1 for
// no sweeps (the current images are repeated).
int official_sweep_index(int sweeps);
// dt of the repeated current frame when a sample has no sweeps: (3 + 27) / 2 * 0.083 s.
constexpr double kRepeatedFrameDt = 15 * 0.083;

// ---- Out: the submission file ----

struct SubmissionBox {
  std::string sample_token;
  double translation[3] = {0, 0, 0};  // global frame, box centre
  double size[3] = {0, 0, 0};         // w, l, h
  double rotation[4] = {1, 0, 0, 0};  // w, x, y, z, global frame
  double velocity[2] = {0, 0};        // global frame
  std::string detection_name;
  double detection_score = 0;
  std::string attribute_name;
};

// The attribute mmdet3d's nuScenes export assigns from the class and the speed.
std::string attribute_name(const std::string& detection_name, double vx, double vy);

// A box of the lidar frame in double precision: the conversions' own form (a Detection holds
// float32, whose step at 50 m is 3.8e-6 m).
struct LidarBox {
  int label = -1;  // the model's class index
  double score = 0;
  double center[3] = {0, 0, 0};  // box bottom
  double size[3] = {0, 0, 0};    // w, l, h
  double yaw = 0;                // in the model's convention (ModelConfig::box_yaw)
  double velocity[2] = {0, 0};
};
LidarBox lidar_box(const Detection& d);

// A box of the lidar frame in the global frame, as mmdet3d exports it (output_to_nusc_box,
// lidar_nusc_box_to_global). Returns false when the box is beyond its class's evaluation range
// in the ego frame (mmdet3d leaves such boxes out).
bool to_submission(const ModelConfig& cfg, const LidarBox& d, const Pose& lidar2ego,
                   const Pose& ego2global, const std::string& sample_token, SubmissionBox* out);
inline bool to_submission(const ModelConfig& cfg, const Detection& d, const Pose& lidar2ego,
                          const Pose& ego2global, const std::string& sample_token, SubmissionBox* out) {
  return to_submission(cfg, lidar_box(d), lidar2ego, ego2global, sample_token, out);
}

// The inverse: a submission box back in the lidar frame of its sample (label = the model's
// class index of detection_name, or -1; yaw in (-pi, pi]).
LidarBox from_submission(const ModelConfig& cfg, const SubmissionBox& b, const Pose& lidar2ego,
                         const Pose& ego2global);

// Every class of the model must be a nuScenes detection class; "" or the problem.
std::string submission_classes_problem(const ModelConfig& cfg);

// {"meta": {...}, "results": {token: [boxes]}} in the given sample order.
std::string submission_json(const std::vector<std::pair<std::string, std::vector<SubmissionBox>>>& results);

}  // namespace nuscenes
}  // namespace vedet
