// vedet-eval: nuScenes detection metrics (mAP, TP errors, NDS) of predictions against ground
// truth. The metric is the library's (vedet/host/eval.h); docs/evaluation.md.
#include <cstdio>
#include <exception>

#include "cli.h"
#include "vedet/host/eval.h"

namespace {

const char kUsage[] =
    "usage: vedet-eval --pred PRED.json --gt GT.json [--frame ID] [--manifest FILE]\n"
    "                  [--json OUT.json]\n"
    "Both files hold {\"frames\": [{\"id\", \"detections\"}]} (lidar frame), or both are in\n"
    "the nuScenes devkit's forms (global frame): a submission {\"meta\", \"results\"} as\n"
    "vedet-run --nuscenes-out writes it, or serialised EvalBoxes {token: [boxes]} (the\n"
    "devkit's ground truth, with ego_translation and num_pts). --manifest gives the ego\n"
    "positions of boxes that lack ego_translation (submissions). --frame ID evaluates that\n"
    "ground-truth frame only; PRED.json may then hold one frame's detections (what\n"
    "vedet-run --out writes).\n"
    "--help: this text. --version: the version and git commit. --flag=value works as\n"
    "--flag value.\n";

int run(int argc, char** argv) {
  const vedet::cli::Args a(argc, argv, {"pred", "gt", "json", "frame", "manifest"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  vedet::cli::check_outputs(a, {"pred", "gt", "manifest"}, {"json"});
  const std::string pred = a.need("pred"), gt = a.need("gt");
  if (a.has("frame") && a.get("frame").empty()) throw vedet::cli::UsageError{"--frame needs an id"};
  const vedet::eval::EvalResult r = vedet::eval::evaluate_files(gt, pred, a.get("frame"), a.get("manifest"));
  if (a.has("json")) vedet::eval::write_result_json(a.get("json"), r);
  std::fputs(vedet::eval::result_table(r).c_str(), stdout);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-eval", [&] { return run(argc, argv); });
}
