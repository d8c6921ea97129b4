// vedet-drift: the int8 model and the float path on the same inputs, compared per tensor, per
// layer, per intermediate stage and per detection.
#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "cli.h"
#include "vedet/error.h"
#include "vedet/host/drift.h"
#include "vedet/host/output_file.h"
#include "vedet/host/inputs.h"
#ifdef VEDET_HAVE_OPENCV
#include "bev_picture.h"
#include "camera_flags.h"
#include "camera_picture.h"
#include "drift_plot.h"
#endif

namespace {

const char kUsage[] =
    "usage: vedet-drift --model MODEL.vdet --checkpoint FILE --config FILE --rig FILE\n"
    "                   (--features FILE [--prev-features FILE] |\n"
    "                    --images IMG... | --images-dir DIR [--prev-images IMG... | --prev-images-dir DIR])\n"
    "                   [--motion FILE] [--threads N]\n"
    "                   [--report DIR] [--json OUT.json] [--fail-below-sqnr DB]\n"
    "                   [--min-matched FRACTION]\n"
    "Prints, per dumped tensor and decoder layer, cosine similarity, SQNR and the largest error\n"
    "(in quantisation steps where the tensor has one), the same per intermediate stage, and the\n"
    "detection agreement (score >= 0.3, same class, centre within 0.5 m). --report writes\n"
    "report.md, sqnr.png and bev.png into DIR; --json the same figures as JSON. Exit status 1\n"
    "when a per-layer output tensor is below --fail-below-sqnr dB or the matched fraction is\n"
    "below --min-matched. From camera images (a model with an image network; at the\n"
    "rig's original or the network input size; --images-dir: DIR/<camera name>.png): also\n"
    "every tensor of the image network, pooled over the cameras.\n"
    "--help: this text. --version: the version and git commit. --flag=value works as\n"
    "--flag value.\n";

double parse_number(const vedet::cli::Args& a, const std::string& flag, double fallback) {
  if (!a.has(flag)) return fallback;
  const std::string v = a.get(flag);
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(x))
    throw vedet::cli::UsageError{"--" + flag + " must be a number, got '" + v + "'"};
  return x;
}

int run(int argc, char** argv) {
  using vedet::cli::Args;
  const Args a(argc, argv,
               {"model", "checkpoint", "config", "rig", "features", "prev-features", "motion",
                "threads", "report", "json", "fail-below-sqnr", "min-matched", "images-dir",
                "prev-images-dir"},
               {"images", "prev-images"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  vedet::cli::check_outputs(a,
                            {"model", "checkpoint", "config", "rig", "features", "prev-features",
                             "motion"},
                            {"json"}, {{"report", {"report.md", "sqnr.png", "bev.png"}}});
  vedet::cli::check_input_dirs(a, {"images-dir", "prev-images-dir"}, {"json"});
  const bool images = a.has("images") || a.has("images-dir");
  const bool prev_images = a.has("prev-images") || a.has("prev-images-dir");
  if (images && (a.has("features") || a.has("prev-features")))
    throw vedet::cli::UsageError{"--images and --features are two sources of one frame; give one"};
  if (prev_images && !images) throw vedet::cli::UsageError{"--prev-images belongs to --images"};
  vedet::DriftFiles f;
  f.model = a.need("model");
  f.checkpoint = a.need("checkpoint");
  f.config = a.need("config");
  f.rig = a.need("rig");
  f.motion = a.get("motion");
  if (!images) {
    f.features = a.need("features");
    f.prev_features = a.get("prev-features");
  } else {
#ifdef VEDET_HAVE_OPENCV
    const vedet::Rig rig = vedet::load_rig(f.rig);
    const vedet::ModelConfig cfg = vedet::load_config(f.config);
    if (std::string e = vedet::validate_rig(rig, cfg.feature_stride); !e.empty()) throw vedet::Error(f.rig, e);
    const vedet::PictureCameras cams = vedet::rig_cameras(rig, cfg.feature_stride);
    const std::vector<std::string> names = vedet::camera_names(cams);
    auto read = [&](const char* flag, std::string* name) {
      *name = vedet::cli::camera_flag_name(a, flag);
      return vedet::packed_pixels(
          vedet::load_camera_images(cams, vedet::cli::camera_flag_files(a, flag, names), flag));
    };
    f.images = read("images", &f.images_name);
    if (prev_images) f.prev_images = read("prev-images", &f.prev_images_name);
#else
    throw vedet::cli::UsageError{"--images needs a build with OpenCV"};
#endif
  }
  const double fail_db = parse_number(a, "fail-below-sqnr", 0);
  const double min_matched = parse_number(a, "min-matched", 0);
  const vedet::DriftResult r = vedet::compute_drift(f, a.get_int("threads", 0));
  std::fputs(vedet::format_drift(r, false).c_str(), stdout);
  if (a.has("json")) {
    vedet::write_file_atomic(a.get("json"), vedet::drift_json(r));
  }
  if (a.has("report")) {
    const std::string dir = a.get("report");
    if (mkdir(dir.c_str(), 0755) != 0 && errno != EEXIST)
      throw vedet::Error(dir, "cannot create directory");
    vedet::write_file_atomic(dir + "/report.md",
                             "# int8 drift: " + r.cfg.name + "\n\nModel `" + f.model +
                                 "`, " + (images ? "images `" + f.images_name : "features `" + f.features) + "`.\n\n" +
                                 vedet::format_drift(r, true) +
                                 "\n![SQNR per layer](sqnr.png)\n\n"
                                 "![float and int8 detections](bev.png)\n");
#ifdef VEDET_HAVE_OPENCV
    vedet::write_sqnr_png(dir + "/sqnr.png", r, fail_db);
    vedet::write_bev_png(dir + "/bev.png", r.cfg,
                         {{&r.float_detections, "float path", 3, false},
                          {&r.int8_detections, "int8 path", 1, true}},
                         static_cast<float>(r.detections.score_threshold));
#else
    std::fprintf(stderr, "vedet-drift: built without OpenCV: no PNGs in %s\n", dir.c_str());
#endif
  }
  int status = 0;
  if (fail_db > 0)
    for (const vedet::TensorDrift& t : r.outputs)
      if (t.stats.sqnr_db() < fail_db) {
        std::fprintf(stderr, "vedet-drift: %s%s at %.1f dB is below %.1f dB\n", t.name.c_str(),
                     t.layer >= 0 ? (" layer " + std::to_string(t.layer)).c_str() : "",
                     t.stats.sqnr_db(), fail_db);
        status = 1;
      }
  if (min_matched > 0 && r.detections.matched_fraction() < min_matched) {
    std::fprintf(stderr, "vedet-drift: %.1f%% of the float detections matched, below %.1f%%\n",
                 100 * r.detections.matched_fraction(), 100 * min_matched);
    status = 1;
  }
  return status;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-drift", [&] { return run(argc, argv); });
}
