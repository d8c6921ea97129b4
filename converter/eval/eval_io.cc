// vedet-eval's files: frames of detections in, OUT.json and the text table out.
#include <cstdio>
#include <set>

#include <nlohmann/json.hpp>

#include "../io/json_util.h"
#include "vedet/error.h"
#include "vedet/host/eval.h"
#include "vedet/host/output_file.h"

namespace vedet {
namespace eval {

namespace ju = json_util;
using nlohmann::json;

namespace {

Box parse_box(const std::string& path, const json& d, const std::string& where, bool with_score) {
  if (!d.is_object()) throw Error(path, where + " must be an object");
  Box b;
  const json& label = ju::member(path, d, "label");
  if (!label.is_string()) throw Error(path, where + ".label must be a string");
  b.cls = class_index(label.get<std::string>());
  if (b.cls < 0)
    throw Error(path, where + ": unknown label '" + printable(label.get<std::string>()) +
                          "' (not one of the ten nuScenes classes)");
  if (with_score) b.score = ju::number(path, ju::member(path, d, "score"), where + ".score");
  const std::vector<double> c = ju::numbers(path, ju::member(path, d, "center"), where + ".center", 3);
  const std::vector<double> s = ju::numbers(path, ju::member(path, d, "size"), where + ".size", 3);
  for (int k = 0; k < 3; ++k) {
    b.center[k] = c[static_cast<size_t>(k)];
    b.size[k] = s[static_cast<size_t>(k)];
    if (!(b.size[k] > 0)) throw Error(path, where + ".size must be positive");
  }
  b.yaw = ju::number(path, ju::member(path, d, "yaw"), where + ".yaw");
  auto v = d.find("velocity");
  if (v != d.end() && !v->is_null()) {
    const std::vector<double> vel = ju::numbers(path, *v, where + ".velocity", 2);
    b.has_velocity = true;
    b.velocity[0] = vel[0];
    b.velocity[1] = vel[1];
  }
  return b;
}

json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }

std::string fmt(const std::optional<double>& v) {
  if (!v) return "     -";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%6.3f", *v);
  return buf;
}

}  // namespace

namespace {

Frame parse_frame(const std::string& path, const json& fr, const std::string& where,
                  bool with_score) {
  if (!fr.is_object()) throw Error(path, where + " must be an object");
  const std::string pre = where.empty() ? "" : where + ".";
  Frame frame;
  const json& id = ju::member(path, fr, "id");
  if (!id.is_string()) throw Error(path, pre + "id must be a string");
  frame.id = id.get<std::string>();
  const json& dets = ju::member(path, fr, "detections");
  if (!dets.is_array()) throw Error(path, pre + "detections must be an array");
  for (size_t k = 0; k < dets.size(); ++k)
    frame.boxes.push_back(
        parse_box(path, dets[k], pre + "detections[" + std::to_string(k) + "]", with_score));
  return frame;
}

std::vector<Frame> frames_of(const std::string& path, const json& j, bool with_score) {
  const json& frames = ju::member(path, j, "frames");
  if (!frames.is_array()) throw Error(path, "'frames' must be an array");
  std::vector<Frame> out;
  for (size_t f = 0; f < frames.size(); ++f)
    out.push_back(parse_frame(path, frames[f], "frames[" + std::to_string(f) + "]", with_score));
  return out;
}

// The frames of `path` with id `frame_id` (exactly one; a missing or repeated id is an error).
std::vector<Frame> only_frame(const std::string& path, std::vector<Frame> frames,
                              const std::string& frame_id) {
  std::vector<Frame> out;
  for (Frame& f : frames)
    if (f.id == frame_id) out.push_back(std::move(f));
  if (out.empty()) throw Error(path, "has no frame with id '" + printable(frame_id) + "'");
  if (out.size() > 1) throw Error(path, "frame id '" + printable(frame_id) + "' appears twice");
  return out;
}

}  // namespace

std::vector<Frame> load_frames(const std::string& path, bool with_score) {
  return frames_of(path, ju::parse_file(path), with_score);
}

EvalResult evaluate_files(const std::string& gt_path, const std::string& pred_path,
                          const std::string& frame_id) {
  std::vector<Frame> gt = load_frames(gt_path, false);
  std::vector<Frame> pred;
  if (frame_id.empty()) {
    const json j = ju::parse_file(pred_path);
    if (!j.contains("frames") && j.contains("detections"))
      throw Error(pred_path, "holds one frame's detections (vedet-run --out): pass --frame ID "
                             "to name its frame in the ground truth");
    pred = frames_of(pred_path, j, true);
  } else {
    gt = only_frame(gt_path, std::move(gt), frame_id);
    const json j = ju::parse_file(pred_path);
    if (j.is_object() && !j.contains("frames")) {
      // One frame's detections as vedet-run writes them: {"detections": [...]}.
      json fr = json::object();
      fr["id"] = frame_id;
      fr["detections"] = ju::member(pred_path, j, "detections");
      pred.push_back(parse_frame(pred_path, fr, "", true));
    } else {
      pred = only_frame(pred_path, frames_of(pred_path, j, true), frame_id);
    }
  }
  std::set<std::string> gt_ids, pred_ids;
  for (const Frame& f : gt)
    if (!gt_ids.insert(f.id).second) throw Error(gt_path, "frame id '" + printable(f.id) + "' appears twice");
  for (const Frame& f : pred) {
    if (!pred_ids.insert(f.id).second)
      throw Error(pred_path, "frame id '" + printable(f.id) + "' appears twice");
    if (!gt_ids.count(f.id))
      throw Error(pred_path, "frame id '" + printable(f.id) + "' is not in the ground truth " + gt_path);
  }
  return evaluate(gt, pred);
}

std::string result_json(const EvalResult& r) {
  nlohmann::ordered_json j;
  j["mAP"] = r.mAP;
  j["NDS"] = r.NDS;
  j["mATE"] = opt(r.mATE);
  j["mASE"] = opt(r.mASE);
  j["mAOE"] = opt(r.mAOE);
  j["mAVE"] = opt(r.mAVE);
  nlohmann::ordered_json pc = nlohmann::ordered_json::object();
  for (const ClassResult& c : r.per_class) {
    nlohmann::ordered_json o;
    o["AP"] = c.ap;
    o["AP@0.5"] = c.ap_at[0];
    o["AP@1.0"] = c.ap_at[1];
    o["AP@2.0"] = c.ap_at[2];
    o["AP@4.0"] = c.ap_at[3];
    o["ATE"] = opt(c.ate);
    o["ASE"] = opt(c.ase);
    o["AOE"] = opt(c.aoe);
    o["AVE"] = opt(c.ave);
    pc[c.name] = o;
  }
  j["per_class"] = pc;
  return j.dump(1) + "\n";
}

void write_result_json(const std::string& path, const EvalResult& r) {
  write_file_atomic(path, result_json(r));
}

std::string result_table(const EvalResult& r) {
  std::string s;
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-21s %5s %5s %6s %6s %6s %6s %6s %6s %6s %6s %6s\n", "class", "gt",
                "pred", "AP", "AP@0.5", "AP@1", "AP@2", "AP@4", "ATE", "ASE", "AOE", "AVE");
  s += buf;
  for (const ClassResult& c : r.per_class) {
    std::snprintf(buf, sizeof buf, "%-21s %5d %5d %6.3f %6.3f %6.3f %6.3f %6.3f %s %s %s %s\n",
                  c.name.c_str(), c.num_gt, c.num_pred, c.ap, c.ap_at[0], c.ap_at[1], c.ap_at[2],
                  c.ap_at[3], fmt(c.ate).c_str(), fmt(c.ase).c_str(), fmt(c.aoe).c_str(),
                  fmt(c.ave).c_str());
    s += buf;
  }
  const auto line = [&](const char* name, const std::optional<double>& v) {
    if (v)
      std::snprintf(buf, sizeof buf, "%-5s %.4f\n", name, *v);
    else
      std::snprintf(buf, sizeof buf, "%-5s -\n", name);
    s += buf;
  };
  line("mAP", r.mAP);
  line("mATE", r.mATE);
  line("mASE", r.mASE);
  line("mAOE", r.mAOE);
  line("mAVE", r.mAVE);
  line("NDS", r.NDS);
  return s;
}

}  // namespace eval
}  // namespace vedet
