#include "vedet/host/float_job.h"

#include <sys/stat.h>

#include <cerrno>
#include <cmath>

#include "vedet/host/checkpoint.h"

namespace vedet {

fp::FrameInput FloatJob::input() const {
  fp::FrameInput in;
  in.features = features.data.data();
  if (cfg.frames == 2) {
    in.prev_features = prev_features.data.data();
    in.past_cam2lidar = motion.past_cam2lidar;
    in.mean_dt = motion.mean_dt();
  }
  return in;
}

namespace {

void check_finite(const std::string& path, const NpyArray& a) {
  for (size_t i = 0; i < a.data.size(); ++i)
    if (!std::isfinite(a.data[i]))
      throw Error(path, "non-finite value (NaN or Inf) at flat index " + std::to_string(i));
}

// The configuration and rig of a job (checked against each other).
FloatJob load_float_setup(const FloatJobFiles& f) {
  FloatJob job;
  job.cfg = load_config(f.config);
  job.rig = load_rig(f.rig);
  if (std::string e = validate_rig(job.rig, job.cfg.feature_stride); !e.empty())
    throw Error(f.rig, e);
  job.config_path = f.config;
  return job;
}

// The checkpoint's decoder weights, and the float decoder on them.
void load_float_weights(FloatJob& job, const FloatJobFiles& f, const fp::FloatOptions& options) {
  const TensorMap tensors = read_checkpoint(f.checkpoint);
  fp::FloatWeights w = decoder_weights(tensors, job.cfg, f.checkpoint);
  job.decoder.reset(new fp::FloatDecoder(job.cfg, job.rig, std::move(w), options));
}

}  // namespace

FloatJob load_float_model(const FloatJobFiles& f, const fp::FloatOptions& options) {
  FloatJob job = load_float_setup(f);
  load_float_weights(job, f, options);
  return job;
}

void load_float_frame(FloatJob& job, const std::string& features, const std::string& prev_features,
                      const std::string& motion_name, const Motion* motion,
                      const NpyArray* features_array, const NpyArray* prev_features_array) {
  const ImageLayout layout = image_layout(job.rig, job.cfg.feature_stride);
  const int cams = static_cast<int>(job.rig.cameras.size());
  job.features = features_array ? *features_array : load_npy(features);
  check_features(features, job.features, cams, job.cfg.embed_dims, layout.feat_h, layout.feat_w);
  check_finite(features, job.features);
  if (job.cfg.frames == 2) {
    if (prev_features.empty() || motion_name.empty())
      throw Error(job.config_path, "a 2-frame model needs --prev-features and --motion");
    job.prev_features = prev_features_array ? *prev_features_array : load_npy(prev_features);
    check_features(prev_features, job.prev_features, cams, job.cfg.embed_dims, layout.feat_h,
                   layout.feat_w);
    check_finite(prev_features, job.prev_features);
    job.motion = motion ? *motion : load_motion(motion_name, job.rig);
    if (job.motion.past_cam2lidar.size() != static_cast<size_t>(cams))
      throw Error(motion_name, "has " + std::to_string(job.motion.past_cam2lidar.size()) +
                                   " past cameras; the rig has " + std::to_string(cams));
  } else if (!prev_features.empty() || !motion_name.empty()) {
    throw Error(job.config_path, "a single-frame model takes no --prev-features or --motion");
  }
}

FloatJob load_float_job(const FloatJobFiles& f, const fp::FloatOptions& options) {
  // The frame's files are read before the checkpoint, so that a bad input fails fast.
  FloatJob job = load_float_setup(f);
  load_float_frame(job, f.features, f.prev_features, f.motion);
  load_float_weights(job, f, options);
  return job;
}

const std::vector<std::string>& dump_file_names() {
  static const std::vector<std::string> names = {"key_pos.npy", "query_pos.npy", "layer_out.npy",
                                                 "head_cls.npy", "head_box.npy"};
  return names;
}

void write_dumps(const std::string& dir, const ModelConfig& cfg, int tokens,
                 const fp::FrameOutput& out) {
  if (mkdir(dir.c_str(), 0755) != 0 && errno != EEXIST) throw Error(dir, "cannot create directory");
  const int64_t L = cfg.num_layers, M = cfg.num_query, C = cfg.embed_dims;
  const std::vector<std::string>& n = dump_file_names();
  save_npy(dir + "/" + n[0], out.key_pos.data(), {tokens, C});
  save_npy(dir + "/" + n[1], out.query_pos.data(), {M, C});
  save_npy(dir + "/" + n[2], out.layer_out.data(), {L, M, C});
  save_npy(dir + "/" + n[3], out.head_cls.data(), {L, M, cfg.num_classes()});
  save_npy(dir + "/" + n[4], out.head_box.data(), {L, M, ModelConfig::kCodeSize});
}

}  // namespace vedet
