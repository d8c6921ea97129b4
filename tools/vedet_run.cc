// vedet-run: decode one frame. Float path from a checkpoint (--checkpoint --config --rig).
#include <chrono>
#include <cstdio>
#include <cstdlib>

#include "cli.h"
#ifdef VEDET_HAVE_OPENCV
#include "bev_picture.h"
#endif
#include "vedet/host/float_job.h"

namespace {

const char kUsage[] =
    "usage: vedet-run --checkpoint FILE --config FILE --rig FILE --features FILE\n"
    "                 [--prev-features FILE --motion FILE] --out DETS.json [--dump DIR]\n"
    "                 [--threads N] [--float-kernels auto|generic|avx2|avx512]\n"
    "                 [--bev PICTURE.png [--min-score S]]\n";

int run(int argc, char** argv) {
  using vedet::cli::Args;
  const Args a(argc, argv,
               {"checkpoint", "config", "rig", "features", "prev-features", "motion", "out",
                "dump", "threads", "float-kernels", "model", "backend", "bev", "min-score"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  if (a.has("model"))
    throw vedet::cli::UsageError{"--model (int8) is not available in this build yet"};
  vedet::FloatJobFiles files{a.need("checkpoint"), a.need("config"),       a.need("rig"),
                             a.need("features"),   a.get("prev-features"), a.get("motion")};
  const std::string out_path = a.need("out");
  vedet::fp::FloatOptions opt;
  opt.threads = a.get_int("threads", 0);
  opt.kernels = a.get("float-kernels", "auto");
  vedet::FloatJob job = vedet::load_float_job(files, opt);
  vedet::fp::FrameOutput out;
  const auto t0 = std::chrono::steady_clock::now();
  job.decoder->run(job.input(), out);
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  vedet::write_detections_json(out_path, "float", job.cfg, out.detections);
  if (a.has("dump")) vedet::write_dumps(a.get("dump"), job.cfg, job.decoder->tokens(), out);
  if (a.has("bev")) {
#ifdef VEDET_HAVE_OPENCV
    const std::string score_arg = a.get("min-score", "0.3");
    char* end = nullptr;
    const float min_score = std::strtof(score_arg.c_str(), &end);
    if (score_arg.empty() || *end != '\0') throw vedet::cli::UsageError{"--min-score must be a number"};
    vedet::write_bev_png(a.get("bev"), job.cfg, {{&out.detections, "float path", 2, false}},
                         min_score);
#else
    throw vedet::cli::UsageError{"--bev needs a build with OpenCV"};
#endif
  }
  std::fprintf(stderr, "vedet-run: float path (%s kernels, %d threads): %zu detections in %.1f ms\n",
               job.decoder->kernels_name(), job.decoder->threads(), out.detections.size(), ms);
  const size_t show = out.detections.size() < 10 ? out.detections.size() : 10;
  for (size_t i = 0; i < show; ++i) {
    const vedet::Detection& d = out.detections[i];
    std::printf("%-22s score %.3f  centre (%7.2f, %7.2f, %5.2f)  size (%5.2f, %5.2f, %5.2f)  yaw %6.3f\n",
                job.cfg.classes[d.label].c_str(), d.score, d.center[0], d.center[1], d.center[2],
                d.size[0], d.size[1], d.size[2], d.yaw);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-run", kUsage, [&] { return run(argc, argv); });
}
