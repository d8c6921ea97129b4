// vedet-run: decode one frame. Float path from a checkpoint (--checkpoint --config --rig), or
// the int8 path from a converted model (--model).
#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "cli.h"
#ifdef VEDET_HAVE_OPENCV
#include "bev_picture.h"
#include "camera_flags.h"
#include "camera_picture.h"
#endif
#include "vedet/host/eval.h"
#include "vedet/host/float_job.h"
#include "vedet/host/int8_job.h"
#include "vedet/host/manifest.h"
#include "vedet/host/nuscenes.h"

namespace {

const char kUsage[] =
    "usage: vedet-run --model MODEL.vdet\n"
    "                 (--features FILE [--prev-features FILE] | --images IMG... [--prev-images IMG...])\n"
    "                 [--motion FILE] --out DETS.json [--dump DIR]\n"
    "                 [--threads N] [--backend NAME] [--dump-stages DIR] [PICTURES]\n"
    "   or: vedet-run (--model MODEL.vdet [--stream] | --checkpoint FILE --config FILE --rig FILE)\n"
    "                 --manifest FILE [--samples ID...] [--out FRAMES.json]\n"
    "                 [--nuscenes-out SUBMISSION.json] [--threads N] [--backend NAME]\n"
    "   or: vedet-run --list-backends\n"
    "   or: vedet-run --checkpoint FILE --config FILE --rig FILE\n"
    "                 (--features FILE [--prev-features FILE] | --images IMG... [--prev-images IMG...])\n"
    "                 [--motion FILE] --out DETS.json [--dump DIR] [--features-out FEATURES.npy]\n"
    "                 [--threads N] [--float-kernels auto|generic|avx2|avx512]\n"
    "                 [PICTURES]\n"
    "PICTURES: [--bev BEV.png] [--picture OUT.png --camera-images IMG...]\n"
    "          [--gt GT.json [--frame ID]] [--min-score S]\n"
    "--images: one camera image per camera in rig order, at the rig's original size or at the\n"
    "network input size. Float path: the checkpoint's backbone and neck (the configuration's\n"
    "backbone section) make the features, which --features-out writes. int8 path: the model's\n"
    "image network (vedet-convert --calib-images) does. --prev-images: the past frame of a\n"
    "2-frame model. --images-dir DIR: DIR/<camera name>.png (.jpg, .jpeg) for every camera.\n"
    "--model runs the int8 path; --checkpoint the float path. --dump-stages (int8): every\n"
    "intermediate activation, dequantised, as DIR/<name>.npy (flat float32).\n"
    "--backend (int8): auto (the best this CPU runs) or one of the backends that\n"
    "vedet-run --list-backends prints; one this CPU lacks is refused.\n"
    "--bev: the detections with score >= S (default 0.3) seen from above. --picture: the\n"
    "same boxes projected into the camera images (one --camera-images file per camera, in\n"
    "rig order, at the rig's original size (resized and cropped as the network's input is)\n"
    "or at the input size), the cameras in a 2x3 mosaic beside the bird's-eye view. --gt:\n"
    "ground truth in vedet-eval's format drawn too (white, dashed); --frame picks its frame\n"
    "when the file holds several.\n"
    "--manifest: every frame of the manifest (vedet-nuscenes writes one; docs/nuscenes.md) in\n"
    "one process, or those of --samples; --out then holds {\"frames\": [{\"id\", \"detections\"}]}\n"
    "and --nuscenes-out the nuScenes submission (global frame, as mmdet3d exports it). A frame\n"
    "that fails is reported with its id and left out; the exit status is then 1. --stream (int8,\n"
    "a model with an image network): the manifest holds every camera frame of its scenes in\n"
    "order, each with its images, timestamp and poses; the backbone runs once per frame and a\n"
    "2-frame model's past frame is taken from the frames already run, as the released test\n"
    "pipeline picks its camera sweep (docs/inference.md); the frames' \"past\" entries are unused.\n"
    "--help: this text. --version: the version and git commit. --flag=value works as\n"
    "--flag value.\n";

// --dump-stages: each intermediate activation of the int8 run, dequantised.
struct StageDumper {
  const vedet::int8::Model* model;
  std::string dir;
};

void dump_stage(void* ctx, const vedet::int8::StageTensor& t) {
  const StageDumper& d = *static_cast<const StageDumper*>(ctx);
  const std::string name = t.layer < 0 ? std::string(t.stage)
                                       : "l" + std::to_string(t.layer) + "." + t.stage;
  const vedet::int8::ActQuant* q = d.model->activation(name);
  if (!q) return;
  std::vector<float> v(t.count);
  for (size_t i = 0; i < t.count; ++i) {
    const int x = t.bits == 16 ? static_cast<const int16_t*>(t.data)[i]
                               : static_cast<const int8_t*>(t.data)[i];
    v[i] = static_cast<float>(q->scale * (x - q->zero_point) * d.model->stage_unsmooth(name, i));
  }
  vedet::save_npy(d.dir + "/" + name + ".npy", v.data(), {static_cast<int64_t>(t.count)});
}

#ifdef VEDET_HAVE_OPENCV
// --gt: the boxes of one frame of a ground-truth file (vedet-eval's format), labels mapped to
// the model's class indices by name.
std::vector<vedet::Detection> ground_truth(const std::string& path, const std::string& frame,
                                           const vedet::ModelConfig& cfg) {
  const std::vector<vedet::eval::Frame> frames = vedet::eval::load_frames(path, false);
  const vedet::eval::Frame* f = nullptr;
  if (frame.empty()) {
    if (frames.size() != 1)
      throw vedet::Error(path, "has " + std::to_string(frames.size()) + " frames; pass --frame ID");
    f = &frames[0];
  } else {
    for (const vedet::eval::Frame& x : frames)
      if (x.id == frame) {
        f = &x;
        break;
      }
    if (!f) throw vedet::Error(path, "has no frame '" + frame + "'");
  }
  if (f->global_frame)
    throw vedet::Error(path, "is in the nuScenes global frame; --gt draws lidar-frame ground truth "
                             "({\"frames\": [...]}, docs/evaluation.md)");
  std::vector<vedet::Detection> out;
  for (const vedet::eval::Box& b : f->boxes) {
    const std::string name = vedet::eval::kClassNames[b.cls];
    vedet::Detection d;
    d.label = -1;
    for (int c = 0; c < cfg.num_classes(); ++c)
      if (cfg.classes[static_cast<size_t>(c)] == name) d.label = c;
    if (d.label < 0)
      throw vedet::Error(path, "frame '" + f->id + "': label '" + name +
                                   "' is not one of the model's classes");
    d.score = 1;
    for (int k = 0; k < 3; ++k) {
      d.center[k] = static_cast<float>(b.center[k]);
      d.size[k] = static_cast<float>(b.size[k]);
    }
    d.yaw = static_cast<float>(b.yaw);
    out.push_back(d);
  }
  return out;
}
#endif


// --manifest: many frames in one process.
struct FeatureCache {
  // The last few arrays read, by path: a past frame that is an earlier frame's current one (or
  // repeats the current frame) is not read again.
  static constexpr size_t kKeep = 4;
  std::vector<std::pair<std::string, std::shared_ptr<const vedet::NpyArray>>> items;
  std::shared_ptr<const vedet::NpyArray> get(const std::string& path) {
    for (auto& it : items)
      if (it.first == path) return it.second;
    auto a = std::make_shared<const vedet::NpyArray>(vedet::load_npy(path));
    if (items.size() == kKeep) items.erase(items.begin());
    items.push_back({path, a});
    return a;
  }
};

std::string clock_text(double seconds) {
  const long s = static_cast<long>(seconds + 0.5);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%ld:%02ld", s / 60, s % 60);
  return buf;
}

int run_manifest(const vedet::cli::Args& a, bool int8) {
  for (const char* f : {"features", "prev-features", "motion", "dump", "dump-stages", "bev",
                        "picture", "gt", "frame", "camera-images", "min-score"})
    if (a.has(f))
      throw vedet::cli::UsageError{std::string("--") + f + " is for one frame; the manifest names each frame's inputs"};
  if (!a.has("out") && !a.has("nuscenes-out"))
    throw vedet::cli::UsageError{"--manifest needs --out and/or --nuscenes-out"};
  const bool stream = a.has("stream");
  if (stream && !int8) throw vedet::cli::UsageError{"--stream runs the int8 path: it needs --model"};
#ifndef VEDET_HAVE_OPENCV
  if (stream) throw vedet::cli::UsageError{"--stream reads camera images: it needs a build with OpenCV"};
#endif
  const std::string manifest_path = a.get("manifest");
  const vedet::Manifest man = vedet::load_manifest(manifest_path);
  {
    // The files the manifest names are inputs too: no output may replace one.
    std::vector<vedet::NamedPath> in;
    std::vector<std::string> paths;
    for (const vedet::ManifestFrame& f : man.frames) {
      std::vector<std::string> files = {f.features, f.past ? f.past->features : std::string()};
      if (stream) files.insert(files.end(), f.images.begin(), f.images.end());
      for (const std::string& p : files)
        if (!p.empty()) {
          in.push_back({"manifest", p});
          paths.push_back(p);
        }
    }
    std::vector<vedet::NamedPath> outs;
    for (const char* o : {"out", "nuscenes-out"})
      if (a.has(o)) outs.push_back({o, a.get(o)});
    const std::string problem = vedet::same_file_problem(in, outs);
    if (!problem.empty()) throw vedet::SameFileError(problem);
    vedet::protect_inputs(paths);
  }
  std::vector<const vedet::ManifestFrame*> frames;
  if (a.has("samples")) {
    for (const std::string& id : a.all("samples")) {
      const vedet::ManifestFrame* hit = nullptr;
      for (const vedet::ManifestFrame& f : man.frames)
        if (f.id == id) hit = &f;
      if (!hit) throw vedet::Error(manifest_path, "has no frame '" + vedet::printable(id) + "'");
      frames.push_back(hit);
    }
  } else {
    for (const vedet::ManifestFrame& f : man.frames) frames.push_back(&f);
  }
  // The model once.
  std::unique_ptr<vedet::Int8Job> i8;
  std::unique_ptr<vedet::FloatJob> fl;
  vedet::ModelConfig cfg;
  int cameras = 0;
  std::string what;
  if (int8) {
    i8.reset(new vedet::Int8Job(vedet::load_int8_model(a.need("model"), a.get_int("threads", 0),
                                                       a.get("backend", "auto"), stream)));
    cfg = i8->model->config();
    if (stream && !i8->model->image_network())
      throw vedet::Error(a.get("model"), "has no image network (it was converted from features): "
                                         "--stream needs one (vedet-convert --calib-images)");
    cameras = i8->model->cameras();
    what = std::string("int8 path (") + i8->session->backend() + " kernels, " +
           std::to_string(i8->session->threads()) + " threads)";
  } else {
    vedet::FloatJobFiles files{a.need("checkpoint"), a.need("config"), a.need("rig"), "", "", ""};
    vedet::fp::FloatOptions opt;
    opt.threads = a.get_int("threads", 0);
    opt.kernels = a.get("float-kernels", "auto");
    fl.reset(new vedet::FloatJob(vedet::load_float_model(files, opt)));
    cfg = fl->cfg;
    cameras = static_cast<int>(fl->rig.cameras.size());
    what = std::string("float path (") + fl->decoder->kernels_name() + " kernels, " +
           std::to_string(fl->decoder->threads()) + " threads)";
  }
  if (static_cast<int>(man.cameras.size()) != cameras)
    throw vedet::Error(manifest_path, "lists " + std::to_string(man.cameras.size()) +
                                          " cameras; the model has " + std::to_string(cameras));
  const bool nusc = a.has("nuscenes-out");
  if (nusc)
    if (std::string e = vedet::nuscenes::submission_classes_problem(cfg); !e.empty())
      throw vedet::Error(a.has("model") ? a.get("model") : a.get("config"), e);

  std::vector<vedet::FrameDetections> done;
  std::vector<std::pair<std::string, std::vector<vedet::nuscenes::SubmissionBox>>> submission;
  std::vector<double> latency_ms;
  FeatureCache cache;
  int failed = 0;
  const bool tty = isatty(2) != 0;
  const auto start = std::chrono::steady_clock::now();
#ifdef VEDET_HAVE_OPENCV
  vedet::PictureCameras stream_cams;
  if (stream) {
    const vedet::int8::Model& m = *i8->model;
    stream_cams.cameras.resize(static_cast<size_t>(m.cameras()));
    stream_cams.original_h = m.original_h();
    stream_cams.original_w = m.original_w();
    stream_cams.layout = m.layout();
  }
#endif
  for (size_t i = 0; i < frames.size(); ++i) {
    const vedet::ManifestFrame& f = *frames[i];
    const std::string where = manifest_path + ": frame '" + vedet::printable(f.id) + "'";
    try {
#ifdef VEDET_HAVE_OPENCV
      if (stream) {
        // Every camera frame of a scene in order: the session keeps the past frames' tokens.
        if (i > 0 && f.scene != frames[i - 1]->scene) i8->session->start_scene();
        if (f.images.size() != static_cast<size_t>(cameras))
          throw vedet::Error(where, "has no camera images, which --stream reads");
        if (cfg.frames == 2 && !f.has_poses)
          throw vedet::Error(where, "has no lidar2ego / ego2global poses, which --stream needs");
        const std::vector<std::vector<uint8_t>> pixels =
            vedet::packed_pixels(vedet::load_camera_images(stream_cams, f.images, "manifest"));
        std::vector<const uint8_t*> ptrs;
        for (const auto& p : pixels) ptrs.push_back(p.data());
        const vedet::ImageLayout& l = i8->model->layout();
        vedet::int8::StreamFrame sf;
        sf.images = {ptrs.data(), l.input_h, l.input_w, 0};
        sf.timestamp = static_cast<double>(f.timestamp) * 1e-6;
        const vedet::Mat4 pose = vedet::mat4_mul(vedet::pose_matrix(f.ego2global), vedet::pose_matrix(f.lidar2ego));
        sf.lidar2global = &pose;
        std::vector<vedet::Detection> dets(static_cast<size_t>(cfg.max_num));
        int n = 0;
        const auto t0 = std::chrono::steady_clock::now();
        if (const char* e = i8->session->run_stream(sf, dets.data(), cfg.max_num, &n)) throw vedet::Error(where, e);
        latency_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        dets.resize(static_cast<size_t>(n));
        if (nusc) {
          std::vector<vedet::nuscenes::SubmissionBox> boxes;
          for (const vedet::Detection& d : dets) {
            vedet::nuscenes::SubmissionBox b;
            if (vedet::nuscenes::to_submission(cfg, d, f.lidar2ego, f.ego2global, f.id, &b)) boxes.push_back(b);
          }
          submission.push_back({f.id, std::move(boxes)});
        }
        done.push_back({f.id, std::move(dets)});
      } else  // from the features files
#endif
      {
      if (f.features.empty()) throw vedet::Error(where, "has no features (this build runs from features)");
      if (nusc && !f.has_poses)
        throw vedet::Error(where, "has no lidar2ego / ego2global poses, which --nuscenes-out needs");
      const std::shared_ptr<const vedet::NpyArray> cur = cache.get(f.features);
      std::shared_ptr<const vedet::NpyArray> past;
      const vedet::Motion* motion = nullptr;
      std::string past_path, motion_name;
      if (cfg.frames == 2) {
        if (!f.past || f.past->features.empty())
          throw vedet::Error(where, "has no past frame features, which a 2-frame model needs");
        past_path = f.past->features;
        past = cache.get(past_path);
        motion = &f.past->motion;
        motion_name = where + " past motion";
      }
      vedet::fp::FrameOutput out;
      if (int8) {
        vedet::load_int8_frame(*i8, f.features, past_path, motion_name, motion, cur.get(), past.get());
        const auto t0 = std::chrono::steady_clock::now();
        vedet::run_int8_job(*i8, false, out);
        latency_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      } else {
        vedet::load_float_frame(*fl, f.features, past_path, motion_name, motion, cur.get(), past.get());
        const auto t0 = std::chrono::steady_clock::now();
        fl->decoder->run(fl->input(), out);
        latency_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      }
      if (nusc) {
        std::vector<vedet::nuscenes::SubmissionBox> boxes;
        for (const vedet::Detection& d : out.detections) {
          vedet::nuscenes::SubmissionBox b;
          if (vedet::nuscenes::to_submission(cfg, d, f.lidar2ego, f.ego2global, f.id, &b)) boxes.push_back(b);
        }
        submission.push_back({f.id, std::move(boxes)});
      }
      done.push_back({f.id, std::move(out.detections)});
      }
    } catch (const vedet::Error& e) {
      ++failed;
      std::fprintf(stderr, "%svedet-run: error: frame '%s': %s\n", tty ? "\r\033[K" : "",
                   vedet::printable(f.id).c_str(), e.what());
    }
    if (tty) {
      const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      const double fps = (i + 1) / el;
      std::fprintf(stderr, "\r\033[Kvedet-run: %zu/%zu frames  %.2f fps  ETA %s", i + 1, frames.size(),
                   fps, clock_text((frames.size() - i - 1) / fps).c_str());
      std::fflush(stderr);
    }
  }
  if (tty) std::fputs("\r\033[K", stderr);
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!done.empty()) {
    if (a.has("out")) vedet::write_frames_detections_json(a.get("out"), int8 ? "int8" : "float", cfg, done);
    if (nusc) vedet::write_file_atomic(a.get("nuscenes-out"), vedet::nuscenes::submission_json(submission));
  }
  std::vector<double> sorted = latency_ms;
  std::sort(sorted.begin(), sorted.end());
  double mean = 0;
  for (double v : sorted) mean += v;
  mean = sorted.empty() ? 0 : mean / sorted.size();
  // p95 by the nearest-rank rule.
  const double p95 = sorted.empty() ? 0 : sorted[static_cast<size_t>(std::max(0.0, std::ceil(0.95 * sorted.size()) - 1))];
  std::fprintf(stderr, "vedet-run: %s: %zu frames in %.1f s (%d failed); per frame mean %.1f ms, p95 %.1f ms\n",
               what.c_str(), done.size(), total, failed, mean, p95);
  if (done.empty()) std::fprintf(stderr, "vedet-run: no frame ran; nothing written\n");
  else if (failed) std::fprintf(stderr, "vedet-run: the %d failed frames are left out of the outputs\n", failed);
  return failed ? 1 : 0;
}

int run(int argc, char** argv) {
  using vedet::cli::Args;
  const Args a(argc, argv,
               {"checkpoint", "config", "rig", "features", "prev-features", "motion", "out",
                "dump", "threads", "float-kernels", "model", "backend", "bev", "min-score",
                "dump-stages", "picture", "gt", "frame", "manifest", "nuscenes-out", "features-out",
                "images-dir", "prev-images-dir"},
               {"camera-images", "samples", "images", "prev-images"}, {"list-backends", "stream"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  vedet::cli::check_outputs(a,
                            {"checkpoint", "config", "rig", "features", "prev-features", "motion",
                             "model", "gt", "camera-images", "manifest", "images", "prev-images"},
                            {"out", "bev", "picture", "nuscenes-out", "features-out"},
                            {{"dump", vedet::dump_file_names()}});
  // --images-dir: every file of the directory counts as an input here (the rig, which names
  // the ones read, is not read before this check).
  vedet::cli::check_input_dirs(a, {"images-dir", "prev-images-dir"},
                               {"out", "bev", "picture", "nuscenes-out", "features-out"});
  if (a.has("images") && a.has("images-dir"))
    throw vedet::cli::UsageError{"--images and --images-dir name the same images; give one"};
  if (a.has("prev-images") && a.has("prev-images-dir"))
    throw vedet::cli::UsageError{"--prev-images and --prev-images-dir name the same images; give one"};
  const bool images_given = a.has("images") || a.has("images-dir");
  const bool prev_images_given = a.has("prev-images") || a.has("prev-images-dir");
  if (a.has("list-backends")) {
    for (int i = 0; i < vedet::int8::int8_backend_count(); ++i) {
      const vedet::int8::BackendInfo b = vedet::int8::int8_backend(i);
      std::printf("%-12s %s\n", b.name, b.runs_here ? "runs on this CPU" : "not on this CPU");
    }
    return 0;
  }
  const bool int8 = a.has("model");
  if (int8) {
    for (const char* f : {"checkpoint", "config", "rig", "float-kernels", "features-out"})
      if (a.has(f))
        throw vedet::cli::UsageError{std::string("--") + f + " belongs to the float path; the "
                                     "int8 model holds its configuration and rig"};
  } else if (a.has("backend")) {
    throw vedet::cli::UsageError{"--backend selects int8 kernels; it needs --model"};
  }
  if (images_given && a.has("features"))
    throw vedet::cli::UsageError{"--images and --features are two sources of one frame; give one"};
  if (prev_images_given && !images_given)
    throw vedet::cli::UsageError{"--prev-images belongs to --images"};
  if (images_given && a.has("prev-features"))
    throw vedet::cli::UsageError{"--images takes the past frame as --prev-images"};
  if (a.has("features-out") && !images_given)
    throw vedet::cli::UsageError{"--features-out writes the features made from --images"};
#ifndef VEDET_HAVE_OPENCV
  if (images_given) throw vedet::cli::UsageError{"--images needs a build with OpenCV"};
#endif
  if (a.has("manifest")) {
    if (images_given || a.has("features-out"))
      throw vedet::cli::UsageError{"--images is for one frame; the manifest names each frame's inputs"};
    return run_manifest(a, int8);
  }
  if (a.has("samples")) throw vedet::cli::UsageError{"--samples selects frames of --manifest"};
  if (a.has("nuscenes-out"))
    throw vedet::cli::UsageError{"--nuscenes-out needs the frames' poses: run with --manifest "
                                 "(and --samples ID for one frame)"};
  if (a.has("picture") != a.has("camera-images"))
    throw vedet::cli::UsageError{a.has("picture") ? "--picture needs --camera-images"
                                                  : "--camera-images belongs to --picture"};
  if (a.has("frame") && !a.has("gt")) throw vedet::cli::UsageError{"--frame selects a frame of --gt"};
  if (a.has("gt") && !a.has("bev") && !a.has("picture"))
    throw vedet::cli::UsageError{"--gt is drawn in the --bev or --picture picture; give one"};
#ifndef VEDET_HAVE_OPENCV
  if (a.has("picture")) throw vedet::cli::UsageError{"--picture needs a build with OpenCV"};
  if (a.has("bev")) throw vedet::cli::UsageError{"--bev needs a build with OpenCV"};
#endif
  const std::string out_path = a.need("out");
  vedet::fp::FrameOutput out;
  vedet::ModelConfig cfg;
  std::string what;
#ifdef VEDET_HAVE_OPENCV
  vedet::PictureCameras cams;
#endif
  int tokens = 0;
  double ms = 0;
#ifdef VEDET_HAVE_OPENCV
  // The frame's camera images (--images or --images-dir, and the past frame's), loaded and
  // brought to the network input size, in camera order.
  auto camera_images = [&](const char* flag, const std::vector<std::string>& names) {
    return vedet::load_camera_images(cams, vedet::cli::camera_flag_files(a, flag, names), flag);
  };
  auto flag_name = [&](const char* flag) { return vedet::cli::camera_flag_name(a, flag); };
#endif
  if (int8) {
    vedet::Int8Job job = images_given
        ? vedet::load_int8_model(a.need("model"), a.get_int("threads", 0), a.get("backend", "auto"))
        : vedet::load_int8_job({a.need("model"), a.need("features"), a.get("prev-features"), a.get("motion")},
                               a.get_int("threads", 0), a.get("backend", "auto"));
    cfg = job.model->config();
#ifdef VEDET_HAVE_OPENCV
    const vedet::int8::Model& m = *job.model;
    for (int c = 0; c < m.cameras(); ++c)
      cams.cameras.push_back({m.camera_names()[static_cast<size_t>(c)],
                              m.intrinsics_used()[static_cast<size_t>(c)],
                              m.cam2lidar()[static_cast<size_t>(c)]});
    cams.original_h = m.original_h();
    cams.original_w = m.original_w();
    cams.layout = m.layout();
    if (images_given) {
      if (!m.image_network())
        throw vedet::Error(a.get("model"), "has no image network (it was converted from features): "
                                           "give --features, or convert with --calib-images");
      auto pixels = [&](const char* flag) {
        return vedet::packed_pixels(camera_images(flag, m.camera_names()));
      };
      std::vector<std::vector<uint8_t>> prev;
      if (prev_images_given) prev = pixels("prev-images");
      vedet::set_int8_images(job, pixels("images"), std::move(prev), flag_name("images"),
                             prev_images_given ? flag_name("prev-images") : std::string(),
                             a.get("motion"));
    }
#endif
    const auto t0 = std::chrono::steady_clock::now();
    StageDumper dumper{job.model.get(), a.get("dump-stages")};
    if (a.has("dump-stages") && mkdir(dumper.dir.c_str(), 0755) != 0 && errno != EEXIST)
      throw vedet::Error(dumper.dir, "cannot create directory");
    vedet::run_int8_job(job, a.has("dump"), out, a.has("dump-stages") ? dump_stage : nullptr,
                        &dumper);
    ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    tokens = cfg.frames * job.model->cameras() * job.model->dims().cells;
    what = std::string("int8 path (") + job.session->backend() + " kernels, " + std::to_string(job.session->threads()) + " threads";
    if (images_given) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "; backbone and neck %.1f ms", job.session->last_image_network_ms());
      what += buf;
    }
    what += ")";
  } else {
    const bool from_images = images_given;
    vedet::FloatJobFiles files{a.need("checkpoint"), a.need("config"),       a.need("rig"),
                               from_images ? std::string() : a.need("features"),
                               a.get("prev-features"), a.get("motion"), from_images};
    vedet::fp::FloatOptions opt;
    opt.threads = a.get_int("threads", 0);
    opt.kernels = a.get("float-kernels", "auto");
    vedet::FloatJob job = from_images ? vedet::load_float_model(files, opt)
                                      : vedet::load_float_job(files, opt);
    cfg = job.cfg;
#ifdef VEDET_HAVE_OPENCV
    cams = vedet::rig_cameras(job.rig, cfg.feature_stride);
#endif
    const auto t0 = std::chrono::steady_clock::now();
    double backbone_ms = 0;
#ifdef VEDET_HAVE_OPENCV
    if (from_images) {
      if (cfg.frames == 2 && (!prev_images_given || !a.has("motion")))
        throw vedet::Error(files.config, "is a 2-frame model: give the past frame as --prev-images "
                                         "and its poses as --motion");
      if (cfg.frames == 1 && (prev_images_given || a.has("motion")))
        throw vedet::Error(files.config, "is a single-frame model: it takes no --prev-images or --motion");
      const std::vector<std::string> names = vedet::camera_names(cams);
      auto features_of = [&](const char* flag) {
        const std::vector<cv::Mat> mats = camera_images(flag, names);
        std::vector<vedet::fp::CameraImage> images;
        for (const cv::Mat& m : mats)
          images.push_back({m.data, m.rows, m.cols, static_cast<int64_t>(m.step[0])});
        return vedet::float_features_from_images(job, images);
      };
      const vedet::NpyArray cur = features_of("images");
      const vedet::NpyArray prev = cfg.frames == 2 ? features_of("prev-images") : vedet::NpyArray{};
      backbone_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      vedet::load_float_frame(job, "--images", cfg.frames == 2 ? "--prev-images" : "",
                              a.get("motion"), nullptr, &cur, cfg.frames == 2 ? &prev : nullptr);
      if (a.has("features-out"))
        vedet::save_npy(a.get("features-out"), cur.data.data(), cur.shape);
    }
#endif
    job.decoder->run(job.input(), out);
    ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    tokens = job.decoder->tokens();
    what = std::string("float path (") + job.decoder->kernels_name() + " kernels, " +
           std::to_string(job.decoder->threads()) + " threads";
    if (from_images) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "; backbone and neck %.1f ms", backbone_ms);
      what += buf;
    }
    what += ")";
  }
  vedet::write_detections_json(out_path, int8 ? "int8" : "float", cfg, out.detections);
  if (a.has("dump")) vedet::write_dumps(a.get("dump"), cfg, tokens, out);
#ifdef VEDET_HAVE_OPENCV
  if (a.has("bev") || a.has("picture")) {
    const std::string score_arg = a.get("min-score", "0.3");
    char* end = nullptr;
    const float min_score = std::strtof(score_arg.c_str(), &end);
    if (score_arg.empty() || *end != '\0') throw vedet::cli::UsageError{"--min-score must be a number"};
    const std::vector<vedet::Detection> gt =
        a.has("gt") ? ground_truth(a.get("gt"), a.get("frame"), cfg) : std::vector<vedet::Detection>{};
    std::vector<vedet::BevLayer> layers = {{&out.detections, int8 ? "int8 path" : "float path", 2, false}};
    if (a.has("gt")) layers.push_back({&gt, "ground truth", 1, true, true});
    if (a.has("picture")) {
      const std::vector<cv::Mat> images =
          vedet::load_camera_images(cams, a.all("camera-images"), "camera-images");
      vedet::write_camera_picture_png(a.get("picture"), cfg, cams, images, layers, min_score);
    }
    if (a.has("bev")) vedet::write_bev_png(a.get("bev"), cfg, layers, min_score);
  }
#endif
  std::fprintf(stderr, "vedet-run: %s: %zu detections in %.1f ms\n", what.c_str(),
               out.detections.size(), ms);
  const size_t show = out.detections.size() < 10 ? out.detections.size() : 10;
  for (size_t i = 0; i < show; ++i) {
    const vedet::Detection& d = out.detections[i];
    std::printf("%-22s score %.3f  centre (%7.2f, %7.2f, %5.2f)  size (%5.2f, %5.2f, %5.2f)  yaw %6.3f\n",
                cfg.classes[d.label].c_str(), d.score, d.center[0], d.center[1], d.center[2],
                d.size[0], d.size[1], d.size[2], d.yaw);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-run", [&] { return run(argc, argv); });
}
