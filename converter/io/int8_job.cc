#include "vedet/host/int8_job.h"

#include <cmath>

namespace vedet {

Int8Job load_int8_model(const std::string& model, int threads, const std::string& backend,
                        bool stream) {
  Int8Job job;
  job.files.model = model;
  std::string err;
  job.file.reset(new int8::MappedFile);
  if (!job.file->open(model, &err)) throw Error(model, err);
  job.model.reset(new int8::Model);
  if (!job.model->load(job.file->data(), job.file->size(), &err)) throw Error(model, err);
  const int8::Model& m = *job.model;
  job.rig.name = m.rig_name();
  for (int c = 0; c < m.cameras(); ++c) {
    RigCamera cam;
    cam.name = "camera " + std::to_string(c);
    cam.cam2lidar = m.cam2lidar()[c];
    job.rig.cameras.push_back(cam);
  }
  job.session.reset(new int8::Session);
  int8::SessionOptions so;
  so.threads = threads;
  so.backend = backend.c_str();
  so.stream = stream;
  if (!job.session->init(m, so, &err)) {
    if (err.rfind("backend ", 0) == 0) throw Error("--backend", err.substr(8));
    throw Error(model, err);
  }
  return job;
}

void load_int8_frame(Int8Job& job, const std::string& features, const std::string& prev_features,
                     const std::string& motion_name, const Motion* motion,
                     const NpyArray* features_array, const NpyArray* prev_features_array) {
  const int8::Model& m = *job.model;
  const ModelConfig& cfg = m.config();
  const ImageLayout& l = m.layout();
  job.files.features = features;
  job.files.prev_features = prev_features;
  job.files.motion = motion_name;
  job.features = features_array ? *features_array : load_npy(features);
  check_features(features, job.features, m.cameras(), cfg.embed_dims, l.feat_h, l.feat_w);
  if (cfg.frames == 2) {
    if (prev_features.empty() || motion_name.empty())
      throw Error(job.files.model, "a 2-frame model needs --prev-features and --motion");
    job.prev_features = prev_features_array ? *prev_features_array : load_npy(prev_features);
    check_features(prev_features, job.prev_features, m.cameras(), cfg.embed_dims, l.feat_h, l.feat_w);
    job.motion = motion ? *motion : load_motion(motion_name, job.rig);
    if (job.motion.past_cam2lidar.size() != static_cast<size_t>(m.cameras()))
      throw Error(motion_name, "has " + std::to_string(job.motion.past_cam2lidar.size()) +
                                   " past cameras; the model has " + std::to_string(m.cameras()));
  } else if (!prev_features.empty() || !motion_name.empty()) {
    throw Error(job.files.model, "a single-frame model takes no --prev-features or --motion");
  }
}

void set_int8_images(Int8Job& job, std::vector<std::vector<uint8_t>> images,
                     std::vector<std::vector<uint8_t>> prev_images, const std::string& images_name,
                     const std::string& prev_images_name, const std::string& motion_name) {
  const int8::Model& m = *job.model;
  if (!m.image_network())
    throw Error(job.files.model, "has no image network (it was converted from features): give "
                                 "--features, or convert with --calib-images");
  const ImageLayout& l = m.layout();
  auto check = [&](const std::vector<std::vector<uint8_t>>& v, const std::string& name) {
    if (v.size() != static_cast<size_t>(m.cameras()))
      throw Error(name, std::to_string(v.size()) + " camera images; the model has " +
                            std::to_string(m.cameras()) + " cameras");
    for (const auto& img : v)
      if (img.size() != static_cast<size_t>(l.input_h) * l.input_w * 3)
        throw Error(name, "a camera image is not the network input size");
  };
  check(images, images_name);
  job.files.features = images_name;
  job.files.prev_features = prev_images_name;
  job.files.motion = motion_name;
  if (m.config().frames == 2) {
    if (prev_images.empty() || motion_name.empty())
      throw Error(job.files.model, "a 2-frame model needs --prev-images and --motion");
    check(prev_images, prev_images_name);
    job.motion = load_motion(motion_name, job.rig);
    if (job.motion.past_cam2lidar.size() != static_cast<size_t>(m.cameras()))
      throw Error(motion_name, "has " + std::to_string(job.motion.past_cam2lidar.size()) +
                                   " past cameras; the model has " + std::to_string(m.cameras()));
  } else if (!prev_images.empty() || !motion_name.empty()) {
    throw Error(job.files.model, "a single-frame model takes no --prev-images or --motion");
  }
  job.images = std::move(images);
  job.prev_images = std::move(prev_images);
  job.features = NpyArray{};
  job.prev_features = NpyArray{};
}

Int8Job load_int8_job(const Int8JobFiles& f, int threads, const std::string& backend) {
  Int8Job job = load_int8_model(f.model, threads, backend);
  load_int8_frame(job, f.features, f.prev_features, f.motion);
  return job;
}

namespace {

struct Collector {
  const int8::Model* model;
  fp::FrameOutput* out;
  void (*on_stage)(void* ctx, const int8::StageTensor& t);
  void* stage_ctx;
};

void forward_stage(void* ctx, const int8::StageTensor& t) {
  Collector& c = *static_cast<Collector*>(ctx);
  c.on_stage(c.stage_ctx, t);
}

void collect_layer(void* ctx, const int8::LayerDump& d) {
  Collector& c = *static_cast<Collector*>(ctx);
  const ModelConfig& cfg = c.model->config();
  const size_t M = cfg.num_query, C = cfg.embed_dims, K = cfg.num_classes();
  const size_t code = ModelConfig::kCodeSize;
  for (size_t i = 0; i < M * C; ++i)
    c.out->layer_out[d.layer * M * C + i] = static_cast<float>(
        d.layer_out_quant.scale * (d.layer_out[i] - d.layer_out_quant.zero_point));
  std::copy(d.cls, d.cls + M * K, c.out->head_cls.begin() + d.layer * M * K);
  std::copy(d.box, d.box + M * code, c.out->head_box.begin() + d.layer * M * code);
}

// Dequantised token table [tokens_per_frame x C] into rows (camera, cell) of dst.
void scatter_tokens(const int8::Model& m, const int8_t* q, const int8::ActQuant& aq, float* dst) {
  const int8::DecoderDims& d = m.dims();
  for (int cam = 0; cam < d.cameras; ++cam)
    for (int i = 0; i < d.valid_cells; ++i) {
      const int8_t* src = q + (static_cast<size_t>(cam) * d.valid_cells + i) * d.C;
      float* row = dst + (static_cast<size_t>(cam) * d.cells + m.valid_cells()[i]) * d.C;
      for (int c = 0; c < d.C; ++c)
        row[c] = static_cast<float>(aq.scale * (src[c] - aq.zero_point) *
                                    m.stage_unsmooth("key_pos_cur", static_cast<size_t>(c)));
    }
}

}  // namespace

void run_int8_job(Int8Job& job, bool dumps, fp::FrameOutput& out,
                  void (*on_stage)(void* ctx, const int8::StageTensor& t), void* stage_ctx) {
  const int8::Model& m = *job.model;
  const ModelConfig& cfg = m.config();
  int8::FrameInput in;
  std::vector<const uint8_t*> cur_ptrs, prev_ptrs;
  if (!job.images.empty()) {
    for (const auto& img : job.images) cur_ptrs.push_back(img.data());
    for (const auto& img : job.prev_images) prev_ptrs.push_back(img.data());
    in.images = {cur_ptrs.data(), m.layout().input_h, m.layout().input_w, 0};
    if (!prev_ptrs.empty()) in.prev_images = {prev_ptrs.data(), m.layout().input_h, m.layout().input_w, 0};
  } else {
    in.features = job.features.data.data();
    if (cfg.frames == 2) in.prev_features = job.prev_features.data.data();
  }
  if (cfg.frames == 2) {
    in.past_cam2lidar = job.motion.past_cam2lidar.data();
    in.past_cameras = static_cast<int>(job.motion.past_cam2lidar.size());
    in.mean_dt = job.motion.mean_dt();
  }
  const size_t L = cfg.num_layers, M = cfg.num_query, C = cfg.embed_dims, K = cfg.num_classes();
  Collector col{&m, &out, on_stage, stage_ctx};
  int8::DumpSink sink{&col, dumps ? collect_layer : nullptr, on_stage ? forward_stage : nullptr};
  if (dumps) {
    out.layer_out.assign(L * M * C, 0.f);
    out.head_cls.assign(L * M * K, 0.f);
    out.head_box.assign(L * M * ModelConfig::kCodeSize, 0.f);
  }
  out.detections.resize(cfg.max_num);
  int n = 0;
  if (const char* e = job.session->run(in, out.detections.data(), cfg.max_num, &n,
                                       dumps || on_stage ? &sink : nullptr)) {
    // The session's messages start with the input they concern; name its file instead.
    const std::string msg = e;
    for (const auto& [prefix, file] :
         {std::pair<std::string, std::string>{"features: ", job.files.features},
          {"prev-features: ", job.files.prev_features}, {"images: ", job.files.features},
          {"prev-images: ", job.files.prev_features}, {"motion: ", job.files.motion}})
      if (msg.rfind(prefix, 0) == 0) throw Error(file, msg.substr(prefix.size()));
    throw Error(job.files.model, msg);
  }
  out.detections.resize(n);
  if (dumps) {
    const int8::DecoderDims& d = m.dims();
    const size_t frame_rows = static_cast<size_t>(d.cameras) * d.cells;
    out.key_pos.assign(d.frames * frame_rows * C, 0.f);
    scatter_tokens(m, m.key_pos_cur(), m.key_pos_cur_quant(), out.key_pos.data());
    if (d.frames == 2)
      scatter_tokens(m, job.session->key_pos_past(), m.key_pos_past_quant(),
                     out.key_pos.data() + frame_rows * C);
    out.query_pos.resize(M * C);
    for (size_t i = 0; i < M * C; ++i)
      out.query_pos[i] = static_cast<float>(m.query_pos_quant().scale *
                                            (m.query_pos()[i] - m.query_pos_quant().zero_point));
  }
}

}  // namespace vedet
