// Readers and writers of the files users hand to the tools: model configuration, rig, motion,
// features (.npy), detections JSON. Every failure throws vedet::Error("<file>: <problem>").
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/detection.h"
#include "vedet/error.h"
#include "vedet/float/image_net.h"
#include "vedet/float/weights.h"
#include "vedet/host/tensor_map.h"
#include "vedet/rig.h"

namespace vedet {

ModelConfig load_config(const std::string& path);
Rig load_rig(const std::string& path);
// The rig file's text (docs/formats.md), extrinsics as 4x4 matrices; `source` is kept with it.
std::string rig_json(const Rig& rig, const std::string& source);

// Past frame of a 2-frame model: each past camera's extrinsic in the current lidar frame, and
// t_current - t_past per camera.
struct Motion {
  std::vector<Mat4> past_cam2lidar;
  std::vector<double> dt;
  double mean_dt() const;
};
Motion load_motion(const std::string& path, const Rig& rig);
// The same for cameras with these extrinsics; with none, the file must give past_cam2lidar and
// sets the number of cameras.
Motion load_motion(const std::string& path, const std::vector<Mat4>& cam2lidar);
// The motion file's text (past_cam2lidar form, per-camera dt), read back exactly by load_motion.
std::string motion_json(const Motion& m);

struct NpyArray {
  std::vector<int64_t> shape;
  std::vector<float> data;
};
// float32 little-endian, C order (the only layout accepted; anything else is refused by name).
NpyArray load_npy(const std::string& path);
void save_npy(const std::string& path, const float* data, const std::vector<int64_t>& shape);

// Checks a features array against [cameras, C, H, W].
void check_features(const std::string& path, const NpyArray& a, int cameras, int channels, int h,
                    int w);

// Maps a checkpoint's state dict (official key layout, prefix pts_bbox_head.) onto the float
// path's weights; a missing key or a shape that disagrees with the configuration is refused
// with the key, the expected and the found shape.
fp::FloatWeights decoder_weights(const TensorMap& tensors, const ModelConfig& cfg,
                                 const std::string& path);

// Maps a checkpoint's img_backbone.* and img_neck.* keys onto the ops of an image graph (the
// keys the graph names, mmcv / official layout), every BatchNorm folded into its convolution.
// A missing key or a shape other than the graph's is refused with the key, the expected and the
// found shape; `what` names the network in that line ("V-99-eSE backbone").
fp::ImageNetWeights image_net_weights(const TensorMap& tensors, const ImageGraph& graph,
                                      const std::string& what, const std::string& path);

// The detections of one frame as the array of the detections file.
std::string detections_json_array(const ModelConfig& cfg, const std::vector<Detection>& dets);
void write_detections_json(const std::string& path, const std::string& precision,
                           const ModelConfig& cfg, const std::vector<Detection>& dets);
// Many frames: {"precision", "frames": [{"id", "detections": [...]}]} (vedet-eval reads it).
struct FrameDetections {
  std::string id;
  std::vector<Detection> detections;
};
void write_frames_detections_json(const std::string& path, const std::string& precision,
                                  const ModelConfig& cfg, const std::vector<FrameDetections>& frames);

}  // namespace vedet
