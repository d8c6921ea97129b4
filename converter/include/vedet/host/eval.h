// nuScenes detection metric (detection_cvpr_2019 configuration, attributes left out) of
// detections against ground truth: AP at 0.5/1/2/4 m centre distance, TP errors at 2 m, NDS.
// See docs/evaluation.md for where this follows the nuScenes devkit and where it differs.
#pragma once
#include <optional>
#include <string>
#include <vector>

namespace vedet {
namespace eval {

constexpr int kNumClasses = 10;
// The devkit's class order (detection_cvpr_2019 class_range).
extern const char* const kClassNames[kNumClasses];
// Evaluation range (BEV distance from the frame origin, metres) per class.
extern const double kClassRange[kNumClasses];
constexpr int kNumThresholds = 4;
extern const double kDistThresholds[kNumThresholds];  // 0.5, 1, 2, 4 m
constexpr double kDistThresholdTp = 2.0;
constexpr double kMinRecall = 0.1;
constexpr double kMinPrecision = 0.1;
constexpr int kMaxBoxesPerFrame = 500;

// Index in kClassNames, or -1.
int class_index(const std::string& name);

// One box, in doubles (the metric is compared with the devkit to 1e-9, float would not do).
struct Box {
  int cls = 0;
  double score = 0;             // predictions only
  double center[3] = {0, 0, 0};  // x, y, z of the box bottom (metres)
  double size[3] = {1, 1, 1};    // w, l, h (> 0)
  double yaw = 0;
  bool has_velocity = false;     // missing/null velocity: not evaluated
  double velocity[2] = {0, 0};
  // BEV distance from the ego vehicle for the range filter; < 0: from the frame's origin (the
  // lidar frame's boxes). Boxes of the nuScenes global frame carry it (the devkit's ego_dist).
  double ego_dist = -1;
};

struct Frame {
  std::string id;
  std::vector<Box> boxes;
  bool global_frame = false;  // read from one of the devkit's forms (nuScenes global frame)
};

struct ClassResult {
  std::string name;
  int num_gt = 0;    // after the range filter
  int num_pred = 0;  // after the 500 cap and the range filter
  double ap = 0;     // mean over the four thresholds
  double ap_at[kNumThresholds] = {0, 0, 0, 0};
  // null: no GT, no match at 2 m, not defined for the class, or (AVE) no velocity to compare.
  std::optional<double> ate, ase, aoe, ave;
};

struct EvalResult {
  std::vector<ClassResult> per_class;  // kNumClasses, in kClassNames order
  double mAP = 0;
  std::optional<double> mATE, mASE, mAOE, mAVE;  // null when no class defines it
  double NDS = 0;
};

// Every frame id of pred must be in gt (throws vedet::Error otherwise); a gt frame missing in
// pred has no predictions. Duplicate ids are refused.
EvalResult evaluate(const std::vector<Frame>& gt, const std::vector<Frame>& pred);

// {"frames": [{"id": "...", "detections": [...]}]}; with_score: predictions (score required).
// Throws vedet::Error("<path>: <problem>").
std::vector<Frame> load_frames(const std::string& path, bool with_score);

// Loads both files and evaluates; a problem is reported naming the file it is in.
// frame_id non-empty: only that ground-truth frame is evaluated, and pred_path may also hold
// one frame's detections as vedet-run writes them ({"detections": [...]}).
// Either file may instead be in the nuScenes devkit's forms (global frame): a submission
// ({"meta", "results": {token: [boxes]}}) or serialised EvalBoxes ({token: [boxes]}, the
// devkit's ground-truth form with ego_translation and num_pts). Boxes without
// ego_translation take their ego position from manifest_path's frames (docs/nuscenes.md).
// Both files must be in the same frame (lidar or global).
EvalResult evaluate_files(const std::string& gt_path, const std::string& pred_path,
                          const std::string& frame_id = "", const std::string& manifest_path = "");

// The OUT.json of docs/evaluation.md.
std::string result_json(const EvalResult& r);
void write_result_json(const std::string& path, const EvalResult& r);
// Human-readable per-class table and summary.
std::string result_table(const EvalResult& r);

}  // namespace eval
}  // namespace vedet
