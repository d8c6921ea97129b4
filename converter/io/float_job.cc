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

}  // namespace

FloatJob load_float_job(const FloatJobFiles& f, const fp::FloatOptions& options) {
  FloatJob job;
  job.cfg = load_config(f.config);
  job.rig = load_rig(f.rig);
  if (std::string e = validate_rig(job.rig, job.cfg.feature_stride); !e.empty())
    throw Error(f.rig, e);
  const ImageLayout layout = image_layout(job.rig, job.cfg.feature_stride);
  const int cams = static_cast<int>(job.rig.cameras.size());
  job.features = load_npy(f.features);
  check_features(f.features, job.features, cams, job.cfg.embed_dims, layout.feat_h, layout.feat_w);
  check_finite(f.features, job.features);
  if (job.cfg.frames == 2) {
    if (f.prev_features.empty() || f.motion.empty())
      throw Error(f.config, "a 2-frame model needs --prev-features and --motion");
    job.prev_features = load_npy(f.prev_features);
    check_features(f.prev_features, job.prev_features, cams, job.cfg.embed_dims, layout.feat_h,
                   layout.feat_w);
    check_finite(f.prev_features, job.prev_features);
    job.motion = load_motion(f.motion, job.rig);
  } else if (!f.prev_features.empty() || !f.motion.empty()) {
    throw Error(f.config, "a single-frame model takes no --prev-features or --motion");
  }
  const TensorMap tensors = read_checkpoint(f.checkpoint);
  fp::FloatWeights w = decoder_weights(tensors, job.cfg, f.checkpoint);
  job.decoder.reset(new fp::FloatDecoder(job.cfg, job.rig, std::move(w), options));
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
