// vedet-convert: checkpoint + configuration + rig + calibration frames -> int8 model file.
#include <cstdio>
#include <cstdlib>

#include "cli.h"
#include "vedet/host/convert.h"
#include "vedet/host/inputs.h"
#ifdef VEDET_HAVE_OPENCV
#include "camera_picture.h"
#endif

namespace {

const char kUsage[] =
    "usage: vedet-convert --checkpoint FILE --config FILE --rig FILE\n"
    "                     (--calib FEATURES.npy... [--calib-prev FEATURES.npy...] |\n"
    "                      --calib-images DIR... [--calib-prev-images DIR...])\n"
    "                     [--calib-motion MOTION.json...]\n"
    "                     [--calib-method minmax|percentile[:P]|mse|entropy]\n"
    "                     [--image-calib-method minmax|percentile[:P]|mse|entropy]\n"
    "                     [--qk-bits 8|13] [--weight-rounding nearest|gptq]\n"
    "                     [--int16 GROUP,...|none] [--smooth ALPHA]\n"
    "                     [--softmax-prob-bits 8|16] [--threads N] [--quiet]\n"
    "                     --out MODEL.vdet\n"
    "Calibrates on the float path (one frame per --calib file; 2-frame models take one past\n"
    "frame and one motion file per calibration frame), quantises, plans the arena and writes\n"
    "one model file. --calib-images: one directory per calibration frame holding\n"
    "<camera name>.png (.jpg, .jpeg) for every camera of the rig, at the rig's original size or\n"
    "the network input size; the model then holds the int8 backbone and neck too (the\n"
    "configuration's backbone section, the checkpoint's img_backbone.* and img_neck.* keys),\n"
    "calibrated on those images, and the decoder is calibrated on the features the float\n"
    "backbone makes of them; the model then runs from camera images (vedet-run).\n"
    "Default calibration: mse (the image network: minmax, --image-calib-method), weight\n"
    "rounding gptq. --qk-bits:\n"
    "attention queries and keys in int8, or 13-bit in int16 (the default; docs/quantization.md\n"
    "has the measurements). --int16: the tensor groups kept in int16 where int8 loses\n"
    "accuracy, replacing the default list: box-hidden (the box branch's hidden activations;\n"
    "the default), query-weights (the query-side projections' weights as 12-bit int16),\n"
    "token-weights (the cross-attention key and value weights as 12-bit int16; the token rows\n"
    "are widened to int16 for those GEMMs), head-weights (the class and box heads' weights\n"
    "where their input is int16); none keeps every group int8. --smooth ALPHA (0 < ALPHA < 1,\n"
    "off by default): SmoothQuant-style migration of the features' per-channel ranges into the\n"
    "cross-attention key and value weights.\n"
    "--help: this text. --version: the version and git commit. --flag=value works as\n"
    "--flag value.\n";

int run(int argc, char** argv) {
  using vedet::cli::Args;
  const Args a(argc, argv,
               {"checkpoint", "config", "rig", "out", "calib-method", "image-calib-method", "threads",
                "softmax-prob-bits", "qk-bits", "weight-rounding", "int16", "smooth"},
               {"calib", "calib-prev", "calib-motion", "calib-images", "calib-prev-images"}, {"quiet"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  vedet::cli::check_outputs(a, {"checkpoint", "config", "rig", "calib", "calib-prev", "calib-motion"},
                            {"out"});
  vedet::cli::check_input_dirs(a, {"calib-images", "calib-prev-images"}, {"out"});
  vedet::ConvertOptions o;
  o.checkpoint = a.need("checkpoint");
  o.config = a.need("config");
  o.rig = a.need("rig");
  o.out = a.need("out");
  if (!a.has("calib") && !a.has("calib-images"))
    throw vedet::cli::UsageError{"--calib (features) or --calib-images is required"};
  if (a.has("calib") && a.has("calib-images"))
    throw vedet::cli::UsageError{"--calib and --calib-images: calibrate on features or on images, not both"};
  if (a.has("calib-prev-images") && !a.has("calib-images"))
    throw vedet::cli::UsageError{"--calib-prev-images belongs to --calib-images"};
  if (a.has("calib-prev") && !a.has("calib"))
    throw vedet::cli::UsageError{"--calib-prev belongs to --calib"};
  o.calib = a.all("calib");
  if (a.has("calib-images")) {
#ifdef VEDET_HAVE_OPENCV
    const vedet::ModelConfig cfg = vedet::load_config(o.config);
    const vedet::Rig rig = vedet::load_rig(o.rig);
    if (std::string e = vedet::validate_rig(rig, cfg.feature_stride); !e.empty()) throw vedet::Error(o.rig, e);
    const vedet::PictureCameras cams = vedet::rig_cameras(rig, cfg.feature_stride);
    const std::vector<std::string> names = vedet::camera_names(cams);
    auto read_dirs = [&](const char* flag) {
      std::vector<vedet::CalibrationImages> out;
      for (const std::string& dir : a.all(flag)) {
        vedet::CalibrationImages f;
        f.name = dir;
        f.bgr = vedet::packed_pixels(
            vedet::load_camera_images(cams, vedet::camera_files_in(dir, names), flag));
        out.push_back(std::move(f));
      }
      return out;
    };
    o.calib_images = read_dirs("calib-images");
    o.calib_prev_images = read_dirs("calib-prev-images");
#else
    throw vedet::cli::UsageError{"--calib-images needs a build with OpenCV"};
#endif
  }
  o.calib_prev = a.all("calib-prev");
  o.calib_motion = a.all("calib-motion");
  o.method = a.get("calib-method", o.method);
  o.image_method = a.get("image-calib-method", o.image_method);
  if (a.has("image-calib-method") && !a.has("calib-images"))
    throw vedet::cli::UsageError{"--image-calib-method belongs to --calib-images"};
  o.threads = a.get_int("threads", 0);
  const int bits = a.get_int("softmax-prob-bits", 16);
  if (bits != 8 && bits != 16) throw vedet::cli::UsageError{"--softmax-prob-bits must be 8 or 16"};
  o.softmax_prob_one = bits == 16 ? 32767 : 127;
  o.qk_bits = a.get_int("qk-bits", 13);
  o.weight_rounding = a.get("weight-rounding", o.weight_rounding);
  if (o.weight_rounding != "nearest" && o.weight_rounding != "gptq")
    throw vedet::cli::UsageError{"--weight-rounding must be nearest or gptq"};
  if (o.qk_bits != 8 && o.qk_bits != 13) throw vedet::cli::UsageError{"--qk-bits must be 8 or 13"};
  if (a.has("int16")) {
    o.int16.clear();
    std::string list = a.get("int16");
    for (size_t p = 0; p <= list.size();) {
      const size_t e = std::min(list.find(',', p), list.size());
      const std::string g = list.substr(p, e - p);
      if (g == "query-weights" || g == "box-hidden" || g == "token-weights" || g == "head-weights")
        o.int16.push_back(g);
      else if (g != "none" || list != "none")
        throw vedet::cli::UsageError{"--int16: unknown tensor group '" + g +
                                     "' (a comma-separated list of: box-hidden, query-weights, "
                                     "token-weights, head-weights; "
                                     "or none)"};
      p = e + 1;
    }
  }
  if (a.has("smooth")) {
    const std::string v = a.get("smooth");
    char* end = nullptr;
    o.smooth_alpha = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !(o.smooth_alpha > 0 && o.smooth_alpha < 1))
      throw vedet::cli::UsageError{"--smooth: expected a number between 0 and 1, got '" + v + "'"};
  }
  if (!a.has("quiet"))
    o.progress = [](const std::string& line) { std::fprintf(stderr, "vedet-convert: %s\n", line.c_str()); };
  const vedet::ConvertSummary s = vedet::convert_model(o);
  std::printf("vedet-convert: wrote %s\n%s", o.out.c_str(), vedet::format_summary(s).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-convert", [&] { return run(argc, argv); });
}
