// The C API over vedet::int8::Model and Session.
#include "vedet/c/vedet_c.h"

#include <cstring>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include "vedet/geometry.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"
#include "vedet/version.h"

struct vedet_model {
  vedet::int8::MappedFile file;  // when loaded from a path
  vedet::int8::Model model;
};

struct vedet_session {
  vedet::int8::Session session;
  const vedet_model* model = nullptr;
  std::vector<vedet::Mat4> past;           // sized at creation: run() does not allocate
  std::vector<vedet::Detection> detections;
};

namespace {

int fail(char* err, size_t err_size, int code, const std::string& what) {
  if (err && err_size > 0) {
    const size_t n = what.size() < err_size - 1 ? what.size() : err_size - 1;
    std::memcpy(err, what.data(), n);
    err[n] = '\0';
  }
  return code;
}

}  // namespace

extern "C" {

const char* vedet_version(void) { return vedet::version_line(); }

int vedet_model_load(const void* data, size_t size, vedet_model** model, char* err,
                     size_t err_size) {
  if (!model) return fail(err, err_size, VEDET_ERROR_ARGUMENT, "model: NULL output pointer");
  *model = nullptr;
  std::unique_ptr<vedet_model> m(new (std::nothrow) vedet_model);
  if (!m) return fail(err, err_size, VEDET_ERROR_MODEL, "out of memory");
  std::string e;
  if (!m->model.load(data, size, &e)) return fail(err, err_size, VEDET_ERROR_MODEL, e);
  *model = m.release();
  return VEDET_OK;
}

int vedet_model_load_file(const char* path, vedet_model** model, char* err, size_t err_size) {
  if (!path || !model) return fail(err, err_size, VEDET_ERROR_ARGUMENT, "NULL argument");
  *model = nullptr;
  std::unique_ptr<vedet_model> m(new (std::nothrow) vedet_model);
  if (!m) return fail(err, err_size, VEDET_ERROR_MODEL, "out of memory");
  std::string e;
  if (!m->file.open(path, &e) || !m->model.load(m->file.data(), m->file.size(), &e))
    return fail(err, err_size, VEDET_ERROR_MODEL, std::string(path) + ": " + e);
  *model = m.release();
  return VEDET_OK;
}

void vedet_model_free(vedet_model* model) { delete model; }

int vedet_model_get_info(const vedet_model* model, vedet_model_info* info) {
  if (!model || !info) return VEDET_ERROR_ARGUMENT;
  const vedet::int8::Model& m = model->model;
  info->cameras = m.cameras();
  info->channels = m.config().embed_dims;
  info->feat_h = m.layout().feat_h;
  info->feat_w = m.layout().feat_w;
  info->frames = m.config().frames;
  info->num_classes = m.config().num_classes();
  info->max_detections = m.config().max_num;
  info->arena_bytes_1thread = vedet::int8::Session::required_arena_bytes(m, 1);
  info->images = m.image_network() != nullptr;
  info->input_h = m.layout().input_h;
  info->input_w = m.layout().input_w;
  info->original_h = m.original_h();
  info->original_w = m.original_w();
  return VEDET_OK;
}

const char* vedet_model_class_name(const vedet_model* model, int label) {
  if (!model || label < 0 || label >= model->model.config().num_classes()) return nullptr;
  return model->model.config().classes[label].c_str();
}

int vedet_model_camera(const vedet_model* model, int camera, const char** name, double* cam2lidar,
                       double* intrinsic) {
  if (!model || camera < 0 || camera >= model->model.cameras()) return VEDET_ERROR_ARGUMENT;
  const vedet::int8::Model& m = model->model;
  const size_t c = static_cast<size_t>(camera);
  if (name) *name = c < m.camera_names().size() ? m.camera_names()[c].c_str() : nullptr;
  if (cam2lidar)
    for (int i = 0; i < 16; ++i) cam2lidar[i] = m.cam2lidar()[c][i / 4][i % 4];
  if (intrinsic)
    for (int i = 0; i < 9; ++i) intrinsic[i] = m.intrinsics_used()[c][i / 3][i % 3];
  return VEDET_OK;
}

int vedet_past_cam2lidar_from_ego_motion(const vedet_model* model, const double* cur_from_past,
                                         double* past_cam2lidar) {
  if (!model || !cur_from_past || !past_cam2lidar) return VEDET_ERROR_ARGUMENT;
  const vedet::int8::Model& m = model->model;
  vedet::Mat4 t{};
  for (int i = 0; i < 16; ++i) t[i / 4][i % 4] = cur_from_past[i];
  for (int c = 0; c < m.cameras(); ++c) {
    const vedet::Mat4 e = vedet::mat4_mul(t, m.cam2lidar()[static_cast<size_t>(c)]);
    for (int i = 0; i < 16; ++i) past_cam2lidar[c * 16 + i] = e[i / 4][i % 4];
  }
  return VEDET_OK;
}

size_t vedet_session_arena_bytes(const vedet_model* model, int threads) {
  return model ? vedet::int8::Session::required_arena_bytes(model->model, threads) : 0;
}

int vedet_session_create(const vedet_model* model, int threads, void* arena, size_t arena_bytes,
                         vedet_session** session, char* err, size_t err_size) {
  return vedet_session_create_backend(model, threads, nullptr, arena, arena_bytes, session, err,
                                      err_size);
}

namespace {

int create_session(const vedet_model* model, int threads, const char* backend, bool stream,
                   void* arena, size_t arena_bytes, vedet_session** session, char* err,
                   size_t err_size);

}  // namespace

int vedet_session_create_backend(const vedet_model* model, int threads, const char* backend,
                                 void* arena, size_t arena_bytes, vedet_session** session,
                                 char* err, size_t err_size) {
  return create_session(model, threads, backend, false, arena, arena_bytes, session, err, err_size);
}

size_t vedet_session_arena_bytes_stream(const vedet_model* model, int threads) {
  return model ? vedet::int8::Session::required_arena_bytes(model->model, threads, true) : 0;
}

int vedet_session_create_stream(const vedet_model* model, int threads, void* arena,
                                size_t arena_bytes, vedet_session** session, char* err,
                                size_t err_size) {
  return create_session(model, threads, nullptr, true, arena, arena_bytes, session, err, err_size);
}

void vedet_session_start_scene(vedet_session* session) {
  if (session) session->session.start_scene();
}

namespace {

int create_session(const vedet_model* model, int threads, const char* backend, bool stream,
                   void* arena, size_t arena_bytes, vedet_session** session, char* err,
                   size_t err_size) {
  if (!model || !session) return fail(err, err_size, VEDET_ERROR_ARGUMENT, "NULL argument");
  *session = nullptr;
  std::unique_ptr<vedet_session> s(new (std::nothrow) vedet_session);
  if (!s) return fail(err, err_size, VEDET_ERROR_ARENA, "out of memory");
  vedet::int8::SessionOptions o;
  o.threads = threads;
  o.arena = arena;
  o.arena_bytes = arena_bytes;
  o.backend = backend;
  o.stream = stream;
  std::string e;
  if (!s->session.init(model->model, o, &e))
    return fail(err, err_size, e.rfind("backend ", 0) == 0 ? VEDET_ERROR_ARGUMENT : VEDET_ERROR_ARENA, e);
  s->model = model;
  s->past.resize(model->model.cameras());
  s->detections.resize(model->model.config().max_num);
  *session = s.release();
  return VEDET_OK;
}

}  // namespace

void vedet_session_free(vedet_session* session) { delete session; }

const char* vedet_session_backend(const vedet_session* session) {
  return session ? session->session.backend() : nullptr;
}

int vedet_backend_count(void) { return vedet::int8::int8_backend_count(); }

const char* vedet_backend_name(int i, int* available) {
  const vedet::int8::BackendInfo b = vedet::int8::int8_backend(i);
  if (available) *available = b.runs_here ? 1 : 0;
  return b.name;
}

namespace {

void copy_detections(const vedet_session* session, int n, vedet_detection* out, int capacity) {
  for (int i = 0; i < n && i < capacity; ++i) {
    const vedet::Detection& d = session->detections[static_cast<size_t>(i)];
    vedet_detection& o = out[i];
    o.label = d.label;
    o.score = d.score;
    o.query = d.query;
    for (int j = 0; j < 3; ++j) o.center[j] = d.center[j], o.size[j] = d.size[j];
    o.yaw = d.yaw;
    o.velocity[0] = d.velocity[0];
    o.velocity[1] = d.velocity[1];
  }
}

int run_frame(vedet_session* session, vedet::int8::FrameInput& in, const double* past_cam2lidar,
              double mean_dt, vedet_detection* out, int capacity, int* count, char* err,
              size_t err_size) {
  const vedet::int8::Model& m = session->model->model;
  if (m.config().frames == 2) {
    if (!past_cam2lidar)
      return fail(err, err_size, VEDET_ERROR_ARGUMENT, "a 2-frame model needs past_cam2lidar");
    for (int c = 0; c < m.cameras(); ++c)
      for (int i = 0; i < 16; ++i) session->past[c][i / 4][i % 4] = past_cam2lidar[c * 16 + i];
    in.past_cam2lidar = session->past.data();
    in.past_cameras = m.cameras();
    in.mean_dt = mean_dt;
  }
  int n = 0;
  if (const char* e = session->session.run(in, session->detections.data(), m.config().max_num, &n))
    return fail(err, err_size, VEDET_ERROR_INPUT, e);
  copy_detections(session, n, out, capacity);
  *count = n;
  return VEDET_OK;
}

}  // namespace

int vedet_session_run(vedet_session* session, const float* features, const float* prev_features,
                      const double* past_cam2lidar, double mean_dt, vedet_detection* out,
                      int capacity, int* count, char* err, size_t err_size) {
  if (!session || !features || !count || capacity < 0 || (!out && capacity > 0))
    return fail(err, err_size, VEDET_ERROR_ARGUMENT, "NULL argument or negative capacity");
  const vedet::int8::Model& m = session->model->model;
  vedet::int8::FrameInput in;
  in.features = features;
  if (m.config().frames == 2) {
    if (!prev_features)
      return fail(err, err_size, VEDET_ERROR_ARGUMENT,
                  "a 2-frame model needs prev_features and past_cam2lidar");
    in.prev_features = prev_features;
  }
  return run_frame(session, in, past_cam2lidar, mean_dt, out, capacity, count, err, err_size);
}

int vedet_session_run_stream(vedet_session* session, const unsigned char* const* images, int height,
                             int width, size_t row_stride, double timestamp,
                             const double* lidar2global, vedet_detection* out, int capacity,
                             int* count, char* err, size_t err_size) {
  if (!session || !images || !count || capacity < 0 || (!out && capacity > 0) || height <= 0 ||
      width <= 0 || row_stride > (size_t(1) << 40))
    return fail(err, err_size, VEDET_ERROR_ARGUMENT, "NULL argument, bad size or negative capacity");
  const vedet::int8::Model& m = session->model->model;
  vedet::int8::StreamFrame f;
  f.images = {images, height, width, static_cast<int64_t>(row_stride)};
  f.timestamp = timestamp;
  vedet::Mat4 pose{};
  if (lidar2global) {
    for (int i = 0; i < 16; ++i) pose[i / 4][i % 4] = lidar2global[i];
    f.lidar2global = &pose;
  }
  int n = 0;
  if (const char* e = session->session.run_stream(f, session->detections.data(), m.config().max_num, &n))
    return fail(err, err_size, VEDET_ERROR_INPUT, e);
  copy_detections(session, n, out, capacity);
  *count = n;
  return VEDET_OK;
}

int vedet_session_run_images(vedet_session* session, const unsigned char* const* images,
                             const unsigned char* const* prev_images, int height, int width,
                             size_t row_stride, const double* past_cam2lidar, double mean_dt,
                             vedet_detection* out, int capacity, int* count, char* err,
                             size_t err_size) {
  if (!session || !images || !count || capacity < 0 || (!out && capacity > 0) || height <= 0 ||
      width <= 0 || row_stride > (size_t(1) << 40))
    return fail(err, err_size, VEDET_ERROR_ARGUMENT, "NULL argument, bad size or negative capacity");
  const vedet::int8::Model& m = session->model->model;
  if (!m.image_network())
    return fail(err, err_size, VEDET_ERROR_ARGUMENT,
                "the model has no image network (convert it with --calib-images)");
  vedet::int8::FrameInput in;
  in.images = {images, height, width, static_cast<int64_t>(row_stride)};
  if (m.config().frames == 2) {
    if (!prev_images)
      return fail(err, err_size, VEDET_ERROR_ARGUMENT,
                  "a 2-frame model needs prev_images and past_cam2lidar");
    in.prev_images = {prev_images, height, width, static_cast<int64_t>(row_stride)};
  }
  return run_frame(session, in, past_cam2lidar, mean_dt, out, capacity, count, err, err_size);
}

}  // extern "C"
