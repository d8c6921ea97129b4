// vedet-eval: nuScenes detection metrics (mAP, TP errors, NDS) of predictions against ground
// truth. The metric is the library's (vedet/host/eval.h); docs/evaluation.md.
#include <cstdio>
#include <exception>

#include "cli.h"
#include "vedet/host/eval.h"

namespace {

const char kUsage[] =
    "usage: vedet-eval --pred PRED.json --gt GT.json [--frame ID] [--json OUT.json]\n"
    "Both files hold {\"frames\": [{\"id\", \"detections\"}]}. --frame ID evaluates that\n"
    "ground-truth frame only; PRED.json may then be one frame's detections as vedet-run\n"
    "--out writes them.\n";

int run(int argc, char** argv) {
  const vedet::cli::Args a(argc, argv, {"pred", "gt", "json", "frame"});
  if (a.help()) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  vedet::cli::check_outputs(a, {"pred", "gt"}, {"json"});
  const std::string pred = a.need("pred"), gt = a.need("gt");
  if (a.has("frame") && a.get("frame").empty()) throw vedet::cli::UsageError{"--frame needs an id"};
  const vedet::eval::EvalResult r = vedet::eval::evaluate_files(gt, pred, a.get("frame"));
  if (a.has("json")) vedet::eval::write_result_json(a.get("json"), r);
  std::fputs(vedet::eval::result_table(r).c_str(), stdout);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return vedet::cli::run_tool("vedet-eval", [&] { return run(argc, argv); });
}
