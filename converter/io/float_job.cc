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

ImageNetParts image_net_parts(const TensorMap& tensors, const ModelConfig& cfg, const Rig& rig,
                              const std::string& config_path, const std::string& rig_path,
                              const std::string& checkpoint_path) {
  const BackboneConfig& bb = cfg.backbone;
  if (bb.kind == BackboneKind::kNone)
    throw Error(config_path, "has no \"backbone\" section: camera images need one (docs/formats.md); "
                             "without it the model runs from --features");
  const ImageLayout layout = image_layout(rig, cfg.feature_stride);
  ImageNetParts parts;
  if (std::string e = build_image_graph(bb, cfg.embed_dims, layout.pad_h, layout.pad_w, &parts.graph);
      !e.empty())
    throw Error(config_path, e);
  const ImageTensor& o = parts.graph.tensors[parts.graph.output];
  if (o.h != layout.feat_h || o.w != layout.feat_w)
    throw Error(rig_path, "its padded input " + std::to_string(layout.pad_h) + "x" +
                              std::to_string(layout.pad_w) + " gives the backbone a " +
                              std::to_string(o.h) + "x" + std::to_string(o.w) +
                              " feature map; the decoder expects " + std::to_string(layout.feat_h) +
                              "x" + std::to_string(layout.feat_w));
  const std::string what = bb.kind == BackboneKind::kVoVNetCP ? bb.spec + " backbone and CPFPN neck"
                           : bb.kind == BackboneKind::kResNet ? "ResNet-" + std::to_string(bb.depth) + " backbone and CPFPN neck"
                                                              : "synthetic backbone and neck";
  parts.weights = image_net_weights(tensors, parts.graph, what, checkpoint_path);
  return parts;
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
  if (f.images) {
    ImageNetParts parts = image_net_parts(tensors, job.cfg, job.rig, f.config, f.rig, f.checkpoint);
    const ImageLayout layout = image_layout(job.rig, job.cfg.feature_stride);
    job.image_net.reset(new fp::FloatImageNet(job.cfg.backbone, std::move(parts.graph),
                                              std::move(parts.weights), layout.input_h,
                                              layout.input_w, options));
  }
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

NpyArray float_features_from_images(FloatJob& job, const std::vector<fp::CameraImage>& images) {
  if (!job.image_net) throw Error("float job: loaded without images");
  const int cams = static_cast<int>(job.rig.cameras.size());
  if (static_cast<int>(images.size()) != cams)
    throw Error(std::to_string(images.size()) + " image(s) given; the rig has " +
                std::to_string(cams) + " cameras (one image per camera, in rig order)");
  const ImageTensor& o = job.image_net->graph().tensors[job.image_net->graph().output];
  NpyArray a;
  a.shape = {cams, o.c, o.h, o.w};
  a.data.assign(static_cast<size_t>(cams) * o.numel(), 0.f);
  job.image_net->run(images, a.data.data());
  return a;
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
