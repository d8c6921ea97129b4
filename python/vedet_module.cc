// The native part of the Python module: thin bindings over the host library. The typed,
// documented API is python/vedet/__init__.py.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "vedet/host/convert.h"
#include "vedet/host/drift.h"
#include "vedet/host/eval.h"
#include "vedet/host/float_job.h"
#include "vedet/host/int8_job.h"
#include "vedet/host/manifest.h"
#include "vedet/host/output_file.h"
#include "vedet/image_resize.h"
#include "vedet/version.h"

namespace py = pybind11;

namespace {

using Features = py::array_t<float, py::array::c_style | py::array::forcecast>;

vedet::NpyArray to_npy(const Features& a, const char* what, const std::vector<int64_t>& want) {
  std::vector<int64_t> shape(a.shape(), a.shape() + a.ndim());
  if (shape != want) {
    std::string w = "[", g = "[";
    for (size_t i = 0; i < want.size(); ++i) w += (i ? ", " : "") + std::to_string(want[i]);
    for (size_t i = 0; i < shape.size(); ++i) g += (i ? ", " : "") + std::to_string(shape[i]);
    throw py::value_error(std::string(what) + " has shape " + g + "], expected " + w +
                          "] [cameras, C, H, W] for this model");
  }
  vedet::NpyArray n;
  n.shape = shape;
  n.data.assign(a.data(), a.data() + a.size());
  return n;
}

using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// 4x4 matrices between an [n, 4, 4] array (row-major, shape checked by the caller) and Mat4s.
std::vector<vedet::Mat4> mats_from_array(const DoubleArray& a) {
  std::vector<vedet::Mat4> v(static_cast<size_t>(a.shape(0)));
  for (size_t c = 0; c < v.size(); ++c)
    for (int i = 0; i < 16; ++i) v[c][i / 4][i % 4] = a.data()[c * 16 + i];
  return v;
}
py::array_t<double> array_from_mats(const std::vector<vedet::Mat4>& v) {
  py::array_t<double> a({static_cast<py::ssize_t>(v.size()), py::ssize_t{4}, py::ssize_t{4}});
  for (size_t c = 0; c < v.size(); ++c)
    for (int i = 0; i < 16; ++i) a.mutable_data()[c * 16 + i] = v[c][i / 4][i % 4];
  return a;
}

vedet::Motion to_motion(const DoubleArray& past, const std::vector<double>& dt, int cameras) {
  if (past.ndim() != 3 || past.shape(0) != cameras || past.shape(1) != 4 || past.shape(2) != 4)
    throw py::value_error("past_cam2lidar must have shape [" + std::to_string(cameras) + ", 4, 4]");
  if (dt.size() != static_cast<size_t>(cameras))
    throw py::value_error("dt must have " + std::to_string(cameras) + " values (seconds)");
  vedet::Motion m;
  m.past_cam2lidar = mats_from_array(past);
  m.dt = dt;
  if (!(m.mean_dt() > 0)) throw py::value_error("dt must be positive (t_current - t_past)");
  return m;
}

// One frame's arrays from Python, checked against the model: features [cameras, C, H, W], and for
// a 2-frame model the past frame's and its motion (names as vedet-run's flags would give them).
struct PyFrame {
  vedet::NpyArray cur, past;
  vedet::Motion motion;
  std::string prev_name, motion_name;
  const vedet::Motion* motion_or_null() const { return motion_name.empty() ? nullptr : &motion; }
  const vedet::NpyArray* past_or_null() const { return prev_name.empty() ? nullptr : &past; }
};

PyFrame to_frame(const Features& features, const py::object& prev, const py::object& past_cam2lidar,
                 const std::vector<double>& dt, int frames, const std::vector<int64_t>& want) {
  PyFrame f;
  f.cur = to_npy(features, "features", want);
  if (frames == 2) {
    if (prev.is_none() || past_cam2lidar.is_none())
      throw py::value_error("a 2-frame model needs prev_features and motion");
    f.past = to_npy(prev.cast<Features>(), "prev_features", want);
    f.motion = to_motion(past_cam2lidar.cast<DoubleArray>(), dt,
                         static_cast<int>(want[0]));
    f.prev_name = "prev_features";
    f.motion_name = "motion";
  } else if (!prev.is_none() || !past_cam2lidar.is_none()) {
    throw py::value_error("a single-frame model takes no prev_features or motion");
  }
  return f;
}

py::list detections_list(const vedet::ModelConfig& cfg, const std::vector<vedet::Detection>& dets) {
  py::list out;
  for (const vedet::Detection& d : dets) {
    py::dict o;
    o["label"] = cfg.classes.at(static_cast<size_t>(d.label));
    o["label_index"] = d.label;
    o["score"] = d.score;
    o["query"] = d.query;
    o["center"] = py::make_tuple(d.center[0], d.center[1], d.center[2]);
    o["size"] = py::make_tuple(d.size[0], d.size[1], d.size[2]);
    o["yaw"] = d.yaw;
    o["velocity"] = py::make_tuple(d.velocity[0], d.velocity[1]);
    out.append(o);
  }
  return out;
}

py::dict config_dict(const vedet::ModelConfig& c) {
  py::dict d;
  d["name"] = c.name;
  d["embed_dims"] = c.embed_dims;
  d["num_layers"] = c.num_layers;
  d["num_query"] = c.num_query;
  d["classes"] = c.classes;
  d["frames"] = c.frames;
  d["max_num"] = c.max_num;
  d["box_yaw"] = vedet::box_yaw_name(c.box_yaw);
  return d;
}

// The int8 path: one model, one session; frames one after the other.
class Int8Model {
 public:
  Int8Model(const std::string& path, int threads, const std::string& backend)
      : job_(vedet::load_int8_model(path, threads, backend)) {}
  py::dict info() const {
    const vedet::int8::Model& m = *job_.model;
    py::dict d = config_dict(m.config());
    d["cameras"] = m.cameras();
    d["feat_h"] = m.layout().feat_h;
    d["feat_w"] = m.layout().feat_w;
    d["backend"] = std::string(job_.session->backend());
    d["threads"] = job_.session->threads();
    py::list cams;
    for (int c = 0; c < m.cameras(); ++c) {
      py::array_t<double> e({4, 4});
      for (int i = 0; i < 16; ++i) e.mutable_data()[i] = m.cam2lidar()[c][i / 4][i % 4];
      py::dict cam;
      cam["name"] = m.camera_names()[static_cast<size_t>(c)];
      cam["cam2lidar"] = e;
      cams.append(cam);
    }
    d["cameras_rig"] = cams;
    d["images"] = m.image_network() != nullptr;
    return d;
  }
  // Camera images (uint8 [H, W, 3] B, G, R, one per camera in rig order, at the rig's original
  // size or the network input size) through the model's image network.
  py::list run_images(const std::vector<py::array_t<uint8_t, py::array::c_style>>& images,
                      const py::object& prev, const py::object& past_cam2lidar,
                      const std::vector<double>& dt) {
    const vedet::int8::Model& m = *job_.model;
    if (!m.image_network())
      throw vedet::Error(job_.files.model, "has no image network (it was converted from features): "
                                           "convert with --calib-images");
    const int cams = m.cameras();
    auto frame = [&](const std::vector<py::array_t<uint8_t, py::array::c_style>>& v, const char* what,
                     std::vector<const uint8_t*>* ptrs, int* h, int* w) {
      if (static_cast<int>(v.size()) != cams)
        throw vedet::Error(std::string(what) + ": " + std::to_string(v.size()) + " given; the model has " +
                           std::to_string(cams) + " cameras");
      for (int c = 0; c < cams; ++c) {
        const auto& a = v[static_cast<size_t>(c)];
        if (a.ndim() != 3 || a.shape(2) != 3)
          throw vedet::Error(std::string(what) + "[" + std::to_string(c) + "]: must be uint8 [H, W, 3] (B, G, R)");
        if (c == 0) *h = static_cast<int>(a.shape(0)), *w = static_cast<int>(a.shape(1));
        if (a.shape(0) != *h || a.shape(1) != *w)
          throw vedet::Error(std::string(what) + "[" + std::to_string(c) + "]: another size than camera 0's");
        ptrs->push_back(a.data());
      }
    };
    std::vector<const uint8_t*> cur, past;
    std::vector<py::array_t<uint8_t, py::array::c_style>> prev_v;
    int h = 0, w = 0, ph = 0, pw = 0;
    frame(images, "images", &cur, &h, &w);
    vedet::int8::FrameInput in;
    in.images = {cur.data(), h, w, 0};
    std::vector<vedet::Mat4> pe;
    if (m.config().frames == 2) {
      if (prev.is_none() || past_cam2lidar.is_none())
        throw py::value_error("a 2-frame model needs prev_images and motion");
      prev_v = prev.cast<std::vector<py::array_t<uint8_t, py::array::c_style>>>();
      frame(prev_v, "prev_images", &past, &ph, &pw);
      if (ph != h || pw != w) throw vedet::Error("prev_images: another size than images'");
      in.prev_images = {past.data(), h, w, 0};
      const auto e = past_cam2lidar.cast<py::array_t<double, py::array::c_style | py::array::forcecast>>();
      if (e.ndim() != 3 || e.shape(0) != cams || e.shape(1) != 4 || e.shape(2) != 4)
        throw py::value_error("motion: past_cam2lidar must be [cameras, 4, 4]");
      pe.resize(static_cast<size_t>(cams));
      for (int c = 0; c < cams; ++c)
        for (int i = 0; i < 16; ++i) pe[static_cast<size_t>(c)][i / 4][i % 4] = e.data()[c * 16 + i];
      double sum = 0;
      for (double x : dt) sum += x;
      if (dt.empty()) throw py::value_error("motion: dt is missing");
      in.past_cam2lidar = pe.data();
      in.past_cameras = cams;
      in.mean_dt = sum / static_cast<double>(dt.size());
    } else if (!prev.is_none() || !past_cam2lidar.is_none()) {
      throw py::value_error("a single-frame model takes no prev_images or motion");
    }
    std::vector<vedet::Detection> out(static_cast<size_t>(m.config().max_num));
    int n = 0;
    const char* e = nullptr;
    {
      py::gil_scoped_release nogil;
      e = job_.session->run(in, out.data(), m.config().max_num, &n);
    }
    if (e) throw vedet::Error(job_.files.model, e);
    out.resize(static_cast<size_t>(n));
    return detections_list(m.config(), out);
  }
  py::list run(const Features& features, const py::object& prev, const py::object& past_cam2lidar,
               const std::vector<double>& dt) {
    const vedet::int8::Model& m = *job_.model;
    const std::vector<int64_t> want = {m.cameras(), m.config().embed_dims, m.layout().feat_h, m.layout().feat_w};
    const PyFrame f = to_frame(features, prev, past_cam2lidar, dt, m.config().frames, want);
    vedet::fp::FrameOutput out;
    {
      py::gil_scoped_release nogil;
      vedet::load_int8_frame(job_, "features", f.prev_name, f.motion_name, f.motion_or_null(), &f.cur,
                             f.past_or_null());
      vedet::run_int8_job(job_, false, out);
    }
    return detections_list(m.config(), out.detections);
  }

 private:
  vedet::Int8Job job_;
};

// The float path (the yardstick).
class FloatModel {
 public:
  FloatModel(const std::string& checkpoint, const std::string& config, const std::string& rig, int threads,
             const std::string& kernels, bool images) {
    vedet::fp::FloatOptions o;
    o.threads = threads;
    o.kernels = kernels;
    job_ = std::make_unique<vedet::FloatJob>(
        vedet::load_float_model({checkpoint, config, rig, "", "", "", images}, o));
  }
  // Camera images (uint8 [H, W, 3] B, G, R, one per camera in rig order, at the rig's original
  // or input size) -> the backbone and neck's features [cameras, C, H, W] float32.
  py::array_t<float> features_from_images(const std::vector<py::array_t<uint8_t, py::array::c_style>>& images) {
    if (!job_->image_net)
      throw vedet::Error("FloatModel: made without images=True (the checkpoint's backbone is not loaded)");
    const vedet::ImageLayout l = vedet::image_layout(job_->rig, job_->cfg.feature_stride);
    const int cams = static_cast<int>(job_->rig.cameras.size());
    if (static_cast<int>(images.size()) != cams)
      throw vedet::Error("images: " + std::to_string(images.size()) + " given; the rig has " +
                         std::to_string(cams) + " cameras (one per camera, in rig order)");
    std::vector<std::vector<uint8_t>> prepared(cams);
    std::vector<vedet::fp::CameraImage> in;
    for (int c = 0; c < cams; ++c) {
      const py::array_t<uint8_t, py::array::c_style>& a = images[c];
      if (a.ndim() != 3 || a.shape(2) != 3)
        throw vedet::Error("images[" + std::to_string(c) + "]: must be uint8 [H, W, 3] (B, G, R)");
      const int h = static_cast<int>(a.shape(0)), w = static_cast<int>(a.shape(1));
      if (h == l.input_h && w == l.input_w) {
        in.push_back({a.data(), h, w, static_cast<int64_t>(w) * 3});
        continue;
      }
      if (h != job_->rig.original_h || w != job_->rig.original_w)
        throw vedet::Error("images[" + std::to_string(c) + "]: " + std::to_string(h) + "x" +
                           std::to_string(w) + "; the rig's original size is " +
                           std::to_string(job_->rig.original_h) + "x" + std::to_string(job_->rig.original_w) +
                           " and its input size " + std::to_string(l.input_h) + "x" + std::to_string(l.input_w));
      vedet::CameraImageResizer r;  // the released test pipeline's resize and crop
      if (const std::string e = r.prepare(h, w, l); !e.empty()) throw vedet::Error("images: " + e);
      std::vector<uint8_t> scratch(r.scratch_bytes());
      prepared[c].resize(static_cast<size_t>(l.input_h) * l.input_w * 3);
      r.run(a.data(), static_cast<int64_t>(w) * 3, prepared[c].data(), static_cast<int64_t>(l.input_w) * 3,
            scratch.data());
      in.push_back({prepared[c].data(), l.input_h, l.input_w, static_cast<int64_t>(l.input_w) * 3});
    }
    vedet::NpyArray f;
    {
      py::gil_scoped_release nogil;
      f = vedet::float_features_from_images(*job_, in);
    }
    py::array_t<float> out({f.shape[0], f.shape[1], f.shape[2], f.shape[3]});
    std::copy(f.data.begin(), f.data.end(), out.mutable_data());
    return out;
  }
  py::dict info() const {
    py::dict d = config_dict(job_->cfg);
    const vedet::ImageLayout l = vedet::image_layout(job_->rig, job_->cfg.feature_stride);
    d["cameras"] = static_cast<int>(job_->rig.cameras.size());
    d["feat_h"] = l.feat_h;
    d["feat_w"] = l.feat_w;
    d["kernels"] = std::string(job_->decoder->kernels_name());
    d["threads"] = job_->decoder->threads();
    return d;
  }
  py::list run(const Features& features, const py::object& prev, const py::object& past_cam2lidar,
               const std::vector<double>& dt) {
    const vedet::ModelConfig& cfg = job_->cfg;
    const vedet::ImageLayout l = vedet::image_layout(job_->rig, cfg.feature_stride);
    const int cams = static_cast<int>(job_->rig.cameras.size());
    const std::vector<int64_t> want = {cams, cfg.embed_dims, l.feat_h, l.feat_w};
    const PyFrame f = to_frame(features, prev, past_cam2lidar, dt, cfg.frames, want);
    vedet::fp::FrameOutput out;
    {
      py::gil_scoped_release nogil;
      vedet::load_float_frame(*job_, "features", f.prev_name, f.motion_name, f.motion_or_null(), &f.cur,
                              f.past_or_null());
      job_->decoder->run(job_->input(), out);
    }
    return detections_list(cfg, out.detections);
  }

 private:
  std::unique_ptr<vedet::FloatJob> job_;
};

// Outputs never replace inputs (as the tools): checked before anything is read.
void guard(const std::vector<vedet::NamedPath>& in, const std::vector<vedet::NamedPath>& out) {
  const std::string p = vedet::same_file_problem(in, out);
  if (!p.empty()) throw vedet::SameFileError(p);
  std::vector<std::string> paths;
  for (const vedet::NamedPath& n : in) paths.push_back(n.path);
  vedet::protect_inputs(paths);
}

std::string convert(const vedet::ConvertOptions& o) {
  std::vector<vedet::NamedPath> in = {{"checkpoint", o.checkpoint}, {"config", o.config}, {"rig", o.rig}};
  for (const std::string& c : o.calib) in.push_back({"calib", c});
  for (const std::string& c : o.calib_prev) in.push_back({"calib_prev", c});
  for (const std::string& c : o.calib_motion) in.push_back({"calib_motion", c});
  guard(in, {{"out", o.out}});
  vedet::ConvertSummary s;
  {
    py::gil_scoped_release nogil;
    s = vedet::convert_model(o);
  }
  return vedet::format_summary(s);
}

py::dict load_manifest(const std::string& path) {
  const vedet::Manifest m = vedet::load_manifest(path);
  py::dict d;
  d["cameras"] = m.cameras;
  py::list frames;
  for (const vedet::ManifestFrame& f : m.frames) {
    py::dict o;
    o["id"] = f.id;
    o["scene"] = f.scene;
    o["timestamp"] = f.timestamp;
    o["images"] = f.images;
    o["features"] = f.features;
    if (f.has_poses) {
      o["lidar2ego"] = py::dict(py::arg("rotation_wxyz") = std::vector<double>(f.lidar2ego.rotation.begin(), f.lidar2ego.rotation.end()),
                                py::arg("translation") = std::vector<double>(f.lidar2ego.translation.begin(), f.lidar2ego.translation.end()));
      o["ego2global"] = py::dict(py::arg("rotation_wxyz") = std::vector<double>(f.ego2global.rotation.begin(), f.ego2global.rotation.end()),
                                 py::arg("translation") = std::vector<double>(f.ego2global.translation.begin(), f.ego2global.translation.end()));
    }
    if (f.past) {
      py::dict p;
      p["images"] = f.past->images;
      p["features"] = f.past->features;
      p["sweep"] = f.past->sweep;
      p["repeats_current"] = f.past->repeats_current;
      p["past_cam2lidar"] = array_from_mats(f.past->motion.past_cam2lidar);
      p["dt"] = f.past->motion.dt;
      o["past"] = p;
    }
    frames.append(o);
  }
  d["frames"] = frames;
  return d;
}

}  // namespace

PYBIND11_MODULE(_vedet, m) {
  m.doc() = "vedet-rt native bindings (use the vedet package)";
  static py::exception<vedet::Error> error(m, "Error", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const vedet::Error& e) {
      error(e.what());
    }
  });
  m.def("version", [] { return std::string(vedet::version_line()); });
  // The C++ motion reader (every form of docs/formats.md): (past_cam2lidar [n, 4, 4], dt [n]).
  m.def("load_motion", [](const std::string& path, const std::optional<DoubleArray>& cam2lidar) {
    std::vector<vedet::Mat4> cams;
    if (cam2lidar) {
      const auto& a = *cam2lidar;
      if (a.ndim() != 3 || a.shape(1) != 4 || a.shape(2) != 4)
        throw py::value_error("cam2lidar must have shape [cameras, 4, 4]");
      cams = mats_from_array(a);
    }
    const vedet::Motion mo = vedet::load_motion(path, cams);
    return py::make_tuple(array_from_mats(mo.past_cam2lidar), mo.dt);
  }, py::arg("path"), py::arg("cam2lidar") = py::none());
  py::class_<Int8Model>(m, "Int8Model")
      .def(py::init<const std::string&, int, const std::string&>())
      .def("info", &Int8Model::info)
      .def("run", &Int8Model::run)
      .def("run_images", &Int8Model::run_images);
  py::class_<FloatModel>(m, "FloatModel")
      .def(py::init<const std::string&, const std::string&, const std::string&, int, const std::string&, bool>())
      .def("info", &FloatModel::info)
      .def("features_from_images", &FloatModel::features_from_images)
      .def("run", &FloatModel::run);
  m.def("convert", [](const std::string& checkpoint, const std::string& config, const std::string& rig,
                      const std::string& out, const std::vector<std::string>& calib,
                      const std::vector<std::string>& calib_prev, const std::vector<std::string>& calib_motion,
                      const std::string& method, int threads, int qk_bits, const std::string& weight_rounding,
                      const std::vector<std::string>& int16, double smooth) {
    vedet::ConvertOptions o;
    o.checkpoint = checkpoint;
    o.config = config;
    o.rig = rig;
    o.out = out;
    o.calib = calib;
    o.calib_prev = calib_prev;
    o.calib_motion = calib_motion;
    o.method = method;
    o.threads = threads;
    o.qk_bits = qk_bits;
    o.weight_rounding = weight_rounding;
    o.int16 = int16;
    o.smooth_alpha = smooth;
    return convert(o);
  });
  m.def("drift_json", [](const std::string& model, const std::string& checkpoint, const std::string& config,
                         const std::string& rig, const std::string& features, const std::string& prev_features,
                         const std::string& motion, int threads) {
    vedet::DriftResult r;
    {
      py::gil_scoped_release nogil;
      vedet::DriftFiles files;
      files.model = model, files.checkpoint = checkpoint, files.config = config, files.rig = rig;
      files.features = features, files.prev_features = prev_features, files.motion = motion;
      r = vedet::compute_drift(files, threads);
    }
    return vedet::drift_json(r);
  });
  m.def("evaluate_json", [](const std::string& gt, const std::string& pred, const std::string& frame,
                            const std::string& manifest) {
    return vedet::eval::result_json(vedet::eval::evaluate_files(gt, pred, frame, manifest));
  });
  m.def("load_manifest", &load_manifest);
}
