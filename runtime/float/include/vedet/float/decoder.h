// The float (fp32) VEDet decoder: the yardstick every int8 result is measured against.
// Built once for a configuration, a rig and weights; run() then decodes one frame. Working
// buffers are allocated at construction and reused by every run.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "vedet/config.h"
#include "vedet/detection.h"
#include "vedet/float/weights.h"
#include "vedet/rig.h"

namespace vedet {
namespace fp {

struct FloatKernels;

struct FrameInput {
  const float* features = nullptr;       // [cameras, C, H, W]
  const float* prev_features = nullptr;  // 2-frame models: the past frame, same shape
  std::vector<Mat4> past_cam2lidar;      // 2-frame models: past extrinsics, current lidar frame
  double mean_dt = 0;                    // 2-frame models: mean over cameras of dt, seconds
};

// Every tensor the dumps name, float32 row-major.
struct FrameOutput {
  std::vector<float> key_pos;    // [tokens, C], all frames
  std::vector<float> query_pos;  // [M, C]
  std::vector<float> layer_out;  // [L, M, C]
  std::vector<float> head_cls;   // [L, M, classes]
  std::vector<float> head_box;   // [L, M, 10], corrected
  std::vector<Detection> detections;
};

// Time spent per stage in the last run (seconds), for vedet-bench.
struct StageTimes {
  // positional_encoding: the past frame's tokens (the current frame's and the queries' are
  // constants of the rig and checkpoint, computed at construction); norms: residual and
  // positional adds and LayerNorms; other: token gathering and the final decode.
  double positional_encoding = 0, projections = 0, attention = 0, ffn = 0, norms = 0, heads = 0,
         other = 0;
  double total() const {
    return positional_encoding + projections + attention + ffn + norms + heads + other;
  }
};

// Calibration hook: sees every tensor that the int8 path quantises, by the name the converter
// gives its activation (docs/model-format.md), e.g. "features", "pe.pre0", "l2.cross.k",
// "l2.res1" (a residual sum before its LayerNorm). May be called concurrently from worker
// threads (the past frame's positional-encoding MLP) with parts of one tensor.
class TensorObserver {
 public:
  virtual ~TensorObserver() = default;
  virtual void observe(const std::string& name, const float* data, size_t n) = 0;
};

struct FloatOptions {
  int threads = 0;              // 0: all cores
  std::string kernels = "auto"; // generic, avx2, avx512
  TensorObserver* observer = nullptr;  // calibration only: costs time and memory
};

class FloatDecoder {
 public:
  // Throws vedet::Error if the configuration, rig and weights disagree.
  FloatDecoder(const ModelConfig& cfg, const Rig& rig, FloatWeights weights,
               const FloatOptions& options = {});
  ~FloatDecoder();
  FloatDecoder(const FloatDecoder&) = delete;
  FloatDecoder& operator=(const FloatDecoder&) = delete;

  // Feature-map geometry this decoder expects.
  int cameras() const;
  int feature_h() const;
  int feature_w() const;
  int tokens() const;  // all frames
  const char* kernels_name() const;
  int threads() const;

  // Throws vedet::Error on inputs that do not fit (non-finite features, missing past frame).
  void run(const FrameInput& in, FrameOutput& out);
  const StageTimes& last_times() const;

  // Stages exposed for benchmarks: positional encoding of one frame's tokens for the given
  // extrinsics into out [tokens_per_frame x C].
  void encode_frame_tokens(const std::vector<Mat4>& cam2lidar, float* out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fp
}  // namespace vedet
