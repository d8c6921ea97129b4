// A frame manifest: the frames of a sequence run (vedet-run --manifest), each with its sample
// token, its inputs (features today, camera images), its past frame and motion for 2-frame
// models, and the poses that place its detections in the nuScenes global frame.
// Format: docs/nuscenes.md. Every failure throws vedet::Error("<file>: <problem>").
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

namespace vedet {

// A rigid transform as nuScenes stores it (calibrated_sensor, ego_pose): a unit quaternion
// (w, x, y, z) and a translation. x -> R x + t.
struct Pose {
  Quat rotation{1, 0, 0, 0};
  Vec3 translation{0, 0, 0};
};
Mat4 pose_matrix(const Pose& p);

struct ManifestPast {
  std::vector<std::string> images;  // resolved paths, camera order
  std::string features;             // resolved path; empty when not given
  Motion motion;                    // past_cam2lidar per camera, dt per camera (seconds)
  int sweep = -1;                   // index into the sample's camera sweeps, -1: none
  bool repeats_current = false;     // no earlier frame: the current images stand in
};

struct ManifestFrame {
  std::string id;     // the nuScenes sample token (any unique string outside nuScenes)
  std::string scene;  // frames of one scene are consecutive
  int64_t timestamp = 0;  // microseconds (the lidar key frame's)
  bool has_poses = false;
  Pose lidar2ego, ego2global;
  std::vector<std::string> images;  // resolved paths, camera order
  std::string features;             // resolved path; empty when not given
  std::optional<ManifestPast> past;
};

struct Manifest {
  std::string source;               // free text: where the frames come from
  std::vector<std::string> cameras;  // names, the order of images and of the features' first axis
  std::string dataroot;      // as written (images are relative to it)
  std::string features_dir;  // as written (features are relative to it)
  std::vector<ManifestFrame> frames;
};

// Reads and checks a manifest: unique ids, one image per camera, motion per camera, finite
// numbers, unit quaternions. Relative dataroot / features_dir resolve against the manifest's
// own directory, relative image and feature paths against them.
Manifest load_manifest(const std::string& path);

// The manifest as JSON text (paths written as stored in the structure: the writer gives them
// relative to dataroot / features_dir).
std::string manifest_json(const Manifest& m);

}  // namespace vedet
