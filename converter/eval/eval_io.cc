// vedet-eval's files: frames of detections in, OUT.json and the text table out.
#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "../io/json_util.h"
#include "vedet/error.h"
#include "vedet/geometry.h"
#include "vedet/host/eval.h"
#include "vedet/host/manifest.h"
#include "vedet/host/output_file.h"

namespace vedet {
namespace eval {

namespace ju = json_util;
using nlohmann::json;

namespace {

// The optional velocity [vx, vy] (absent or null: none).
void read_velocity(const std::string& path, const json& d, const std::string& where, Box* b) {
  auto v = d.find("velocity");
  if (v == d.end() || v->is_null()) return;
  const std::vector<double> vel = ju::numbers(path, *v, where + ".velocity", 2);
  b->has_velocity = true;
  b->velocity[0] = vel[0];
  b->velocity[1] = vel[1];
}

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
  read_velocity(path, d, where, &b);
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

// ---- The nuScenes devkit's forms (global frame) ----

// A box as the devkit's DetectionBox.serialize() writes it. Returns false for a box the devkit
// drops before evaluating (num_pts == 0).
bool parse_devkit_box(const std::string& path, const json& d, const std::string& where, bool with_score,
                      const std::string& token, Box* out) {
  if (!d.is_object()) throw Error(path, where + " must be an object");
  Box& b = *out;
  const json& name = ju::member(path, d, "detection_name");
  if (!name.is_string()) throw Error(path, where + ".detection_name must be a string");
  b.cls = class_index(name.get<std::string>());
  if (b.cls < 0)
    throw Error(path, where + ": unknown detection_name '" + printable(name.get<std::string>()) +
                          "' (not one of the ten nuScenes classes)");
  if (d.contains("sample_token") && d["sample_token"] != token)
    throw Error(path, where + ".sample_token is not the key it is listed under");
  if (with_score) b.score = ju::number(path, ju::member(path, d, "detection_score"), where + ".detection_score");
  const std::vector<double> t = ju::numbers(path, ju::member(path, d, "translation"), where + ".translation", 3);
  const std::vector<double> s = ju::numbers(path, ju::member(path, d, "size"), where + ".size", 3);
  const std::vector<double> q = ju::numbers(path, ju::member(path, d, "rotation"), where + ".rotation", 4);
  for (int k = 0; k < 3; ++k) {
    b.size[k] = s[static_cast<size_t>(k)];
    if (!(b.size[k] > 0)) throw Error(path, where + ".size must be positive");
  }
  b.center[0] = t[0];
  b.center[1] = t[1];
  b.center[2] = t[2] - 0.5 * b.size[2];  // the box bottom, as everywhere in this library
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(n > 1e-9)) throw Error(path, where + ".rotation is not a rotation");
  // The devkit's quaternion_yaw: the heading of the rotated x axis in the xy plane.
  const Mat3 r = matrix_from_quat({q[0], q[1], q[2], q[3]});
  b.yaw = std::atan2(r[1][0], r[0][0]);
  read_velocity(path, d, where, &b);
  auto e = d.find("ego_translation");
  if (e != d.end()) {
    const std::vector<double> et = ju::numbers(path, *e, where + ".ego_translation", 3);
    b.ego_dist = std::sqrt(et[0] * et[0] + et[1] * et[1]);
  }
  auto np = d.find("num_pts");
  if (np != d.end() && ju::integer(path, *np, where + ".num_pts") == 0) return false;
  return true;
}

bool is_devkit_form(const json& j) {
  if (j.contains("results") && j["results"].is_object()) return true;
  if (j.contains("frames") || j.contains("detections") || j.empty()) return false;
  for (const auto& [k, v] : j.items()) {
    (void)k;
    if (!v.is_array()) return false;
    if (!v.empty() && !(v[0].is_object() && v[0].contains("translation"))) return false;
  }
  return true;
}

std::vector<Frame> devkit_frames(const std::string& path, const json& j, bool with_score) {
  const json& results = j.contains("results") ? j["results"] : j;
  std::vector<Frame> out;
  for (const auto& [token, boxes] : results.items()) {
    if (!boxes.is_array()) throw Error(path, "results['" + printable(token) + "'] must be an array of boxes");
    Frame f;
    f.id = token;
    f.global_frame = true;
    for (size_t k = 0; k < boxes.size(); ++k) {
      Box b;
      if (parse_devkit_box(path, boxes[k], "results['" + printable(token) + "'][" + std::to_string(k) + "]",
                           with_score, token, &b))
        f.boxes.push_back(b);
    }
    out.push_back(std::move(f));
  }
  return out;
}

// Boxes without ego_translation: their distance from the frame's ego position (manifest).
void add_ego_distances(const std::string& path, std::vector<Frame>& frames, const std::string& manifest_path) {
  bool needed = false;
  for (const Frame& f : frames)
    for (const Box& b : f.boxes) needed = needed || b.ego_dist < 0;
  if (!needed) return;
  if (manifest_path.empty())
    throw Error(path, "boxes in the global frame without ego_translation: pass --manifest (the "
                      "samples' ego poses) to place them");
  const Manifest m = load_manifest(manifest_path);
  std::map<std::string, const ManifestFrame*> by_id;
  for (const ManifestFrame& f : m.frames) by_id[f.id] = &f;
  for (Frame& f : frames) {
    auto it = by_id.find(f.id);
    if (it == by_id.end() || !it->second->has_poses)
      throw Error(manifest_path, "has no ego pose for sample '" + printable(f.id) + "' of " + path);
    const Vec3& e = it->second->ego2global.translation;
    for (Box& b : f.boxes)
      if (b.ego_dist < 0)
        b.ego_dist = std::sqrt((b.center[0] - e[0]) * (b.center[0] - e[0]) + (b.center[1] - e[1]) * (b.center[1] - e[1]));
  }
}

std::vector<Frame> load_frames(const std::string& path, bool with_score) {
  const json j = ju::parse_file(path);
  if (is_devkit_form(j)) return devkit_frames(path, j, with_score);
  return frames_of(path, j, with_score);
}

EvalResult evaluate_files(const std::string& gt_path, const std::string& pred_path,
                          const std::string& frame_id, const std::string& manifest_path) {
  const json gj = ju::parse_file(gt_path);
  const bool gt_global = is_devkit_form(gj);
  std::vector<Frame> gt = gt_global ? devkit_frames(gt_path, gj, false) : frames_of(gt_path, gj, false);
  std::vector<Frame> pred;
  const json pj = ju::parse_file(pred_path);
  const bool pred_global = is_devkit_form(pj);
  if (gt_global != pred_global)
    throw Error(pred_path, std::string(pred_global ? "is in the nuScenes global frame and "
                                                   : "is in the lidar frame and ") +
                               gt_path + (gt_global ? " in the global frame" : " in the lidar frame") +
                               ": give both in one frame");
  if (gt_global) {
    pred = devkit_frames(pred_path, pj, true);
    add_ego_distances(gt_path, gt, manifest_path);
    add_ego_distances(pred_path, pred, manifest_path);
    if (!frame_id.empty()) {
      gt = only_frame(gt_path, std::move(gt), frame_id);
      pred = only_frame(pred_path, std::move(pred), frame_id);
    }
  } else if (frame_id.empty()) {
    const json& j = pj;
    if (!j.contains("frames") && j.contains("detections"))
      throw Error(pred_path, "holds one frame's detections (vedet-run --out): pass --frame ID "
                             "to name its frame in the ground truth");
    pred = frames_of(pred_path, j, true);
  } else {
    gt = only_frame(gt_path, std::move(gt), frame_id);
    const json& j = pj;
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
  return json_util::dump(j, 1) + "\n";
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
