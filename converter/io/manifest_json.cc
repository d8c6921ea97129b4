// The frame manifest (docs/nuscenes.md): reader and writer.
#include <cmath>
#include <set>

#include "json_util.h"
#include "motion_json.h"
#include "vedet/host/manifest.h"

namespace vedet {

using namespace json_util;
using ojson = nlohmann::ordered_json;

Mat4 pose_matrix(const Pose& p) {
  const Mat3 r = matrix_from_quat(p.rotation);
  Mat4 m{};
  for (int i = 0; i < 3; ++i) {
    for (int k = 0; k < 3; ++k) m[i][k] = r[i][k];
    m[i][3] = p.translation[i];
  }
  m[3][3] = 1;
  return m;
}

namespace {

constexpr int kManifestVersion = 1;

std::string dir_of(const std::string& path) {
  const size_t s = path.find_last_of('/');
  return s == std::string::npos ? "." : (s == 0 ? "/" : path.substr(0, s));
}

std::string join(const std::string& base, const std::string& p) {
  if (p.empty() || p[0] == '/' || base.empty() || base == ".") return p;
  return base.back() == '/' ? base + p : base + "/" + p;
}

std::string text(const std::string& path, const json& j, const char* key, const std::string& pre,
                 bool required) {
  auto it = j.find(key);
  if (it == j.end()) {
    if (required) throw Error(path, "missing key '" + pre + key + "'");
    return "";
  }
  if (!it->is_string()) throw Error(path, "'" + pre + key + "' must be a string");
  return it->get<std::string>();
}

Pose parse_pose(const std::string& path, const json& j, const std::string& what) {
  if (!j.is_object()) throw Error(path, "'" + what + "' must be an object");
  const std::vector<double> q = numbers(path, member(path, j, "rotation_wxyz"), what + ".rotation_wxyz", 4);
  const std::vector<double> t = numbers(path, member(path, j, "translation"), what + ".translation", 3);
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (std::abs(n - 1) > 1e-6) throw Error(path, "'" + what + ".rotation_wxyz' is not a unit quaternion");
  Pose p;
  for (int i = 0; i < 4; ++i) p.rotation[i] = q[i];
  for (int i = 0; i < 3; ++i) p.translation[i] = t[i];
  return p;
}

ojson pose_json(const Pose& p) {
  ojson o;
  o["rotation_wxyz"] = {p.rotation[0], p.rotation[1], p.rotation[2], p.rotation[3]};
  o["translation"] = {p.translation[0], p.translation[1], p.translation[2]};
  return o;
}

std::vector<std::string> images_of(const std::string& path, const json& j, const std::string& what,
                                   size_t cameras, const std::string& base) {
  if (!j.is_array() || j.size() != cameras)
    throw Error(path, "'" + what + "' must list " + std::to_string(cameras) +
                          " image paths, one per camera");
  std::vector<std::string> out;
  for (size_t i = 0; i < j.size(); ++i) {
    if (!j[i].is_string() || j[i].get<std::string>().empty())
      throw Error(path, "'" + what + "[" + std::to_string(i) + "]' must be a path");
    out.push_back(join(base, j[i].get<std::string>()));
  }
  return out;
}

}  // namespace

Manifest load_manifest(const std::string& path) {
  const json j = parse_file(path);
  const std::string fmt = text(path, j, "format", "", true);
  if (fmt != "vedet-manifest") throw Error(path, "'format' is '" + printable(fmt) + "', not a vedet-manifest");
  const int version = integer(path, member(path, j, "version"), "version");
  if (version != kManifestVersion)
    throw Error(path, "manifest version " + std::to_string(version) + "; this build reads version " +
                          std::to_string(kManifestVersion));
  Manifest m;
  m.source = text(path, j, "source", "", false);
  const json& cams = member(path, j, "cameras");
  if (!cams.is_array() || cams.empty()) throw Error(path, "'cameras' must be a non-empty array of names");
  for (const json& c : cams) {
    if (!c.is_string()) throw Error(path, "'cameras' must be a non-empty array of names");
    m.cameras.push_back(c.get<std::string>());
  }
  const std::string here = dir_of(path);
  m.dataroot = text(path, j, "dataroot", "", false);
  m.features_dir = text(path, j, "features_dir", "", false);
  const std::string image_base = m.dataroot.empty() ? here : join(here, m.dataroot);
  const std::string feature_base = m.features_dir.empty() ? here : join(here, m.features_dir);
  const json& frames = member(path, j, "frames");
  if (!frames.is_array()) throw Error(path, "'frames' must be an array");
  std::vector<Mat4> identity(m.cameras.size(), pose_matrix(Pose{}));
  std::set<std::string> ids;
  for (size_t f = 0; f < frames.size(); ++f) {
    const std::string where = "frames[" + std::to_string(f) + "]";
    const json& fr = frames[f];
    if (!fr.is_object()) throw Error(path, "'" + where + "' must be an object");
    ManifestFrame mf;
    mf.id = text(path, fr, "id", where + ".", true);
    if (mf.id.empty()) throw Error(path, "'" + where + ".id' must not be empty");
    if (!ids.insert(mf.id).second) throw Error(path, "frame id '" + printable(mf.id) + "' appears twice");
    mf.scene = text(path, fr, "scene", where + ".", false);
    if (fr.contains("timestamp")) {
      const json& t = fr["timestamp"];
      if (!t.is_number_integer()) throw Error(path, "'" + where + ".timestamp' must be an integer (microseconds)");
      mf.timestamp = t.get<int64_t>();
    }
    if (fr.contains("lidar2ego") != fr.contains("ego2global"))
      throw Error(path, "'" + where + "' needs both lidar2ego and ego2global, or neither");
    if (fr.contains("lidar2ego")) {
      mf.has_poses = true;
      mf.lidar2ego = parse_pose(path, fr["lidar2ego"], where + ".lidar2ego");
      mf.ego2global = parse_pose(path, fr["ego2global"], where + ".ego2global");
    }
    if (fr.contains("images")) mf.images = images_of(path, fr["images"], where + ".images", m.cameras.size(), image_base);
    const std::string feat = text(path, fr, "features", where + ".", false);
    if (!feat.empty()) mf.features = join(feature_base, feat);
    if (fr.contains("past")) {
      const json& p = fr["past"];
      const std::string pw = where + ".past";
      if (!p.is_object()) throw Error(path, "'" + pw + "' must be an object");
      ManifestPast past;
      if (p.contains("images")) past.images = images_of(path, p["images"], pw + ".images", m.cameras.size(), image_base);
      const std::string pf = text(path, p, "features", pw + ".", false);
      if (!pf.empty()) past.features = join(feature_base, pf);
      if (p.contains("sweep")) past.sweep = integer(path, p["sweep"], pw + ".sweep");
      if (p.contains("repeats_current")) {
        if (!p["repeats_current"].is_boolean()) throw Error(path, "'" + pw + ".repeats_current' must be true or false");
        past.repeats_current = p["repeats_current"].get<bool>();
      }
      const json& mo = member(path, p, "motion");
      if (mo.is_object() && mo.contains("cur_from_past"))
        throw Error(path, "'" + pw + ".motion' must give past_cam2lidar (cur_from_past needs the rig; "
                                     "use a motion file)");
      past.motion = parse_motion(path, mo, identity, pw + ".motion");
      mf.past = std::move(past);
    }
    m.frames.push_back(std::move(mf));
  }
  if (m.frames.empty()) throw Error(path, "'frames' is empty");
  return m;
}

std::string manifest_json(const Manifest& m) {
  ojson j;
  j["format"] = "vedet-manifest";
  j["version"] = kManifestVersion;
  if (!m.source.empty()) j["source"] = m.source;
  j["cameras"] = m.cameras;
  if (!m.dataroot.empty()) j["dataroot"] = m.dataroot;
  if (!m.features_dir.empty()) j["features_dir"] = m.features_dir;
  j["frames"] = ojson::array();
  for (const ManifestFrame& f : m.frames) {
    ojson o;
    o["id"] = f.id;
    if (!f.scene.empty()) o["scene"] = f.scene;
    o["timestamp"] = f.timestamp;
    if (f.has_poses) {
      o["lidar2ego"] = pose_json(f.lidar2ego);
      o["ego2global"] = pose_json(f.ego2global);
    }
    if (!f.images.empty()) o["images"] = f.images;
    if (!f.features.empty()) o["features"] = f.features;
    if (f.past) {
      ojson p;
      if (!f.past->images.empty()) p["images"] = f.past->images;
      if (!f.past->features.empty()) p["features"] = f.past->features;
      p["sweep"] = f.past->sweep;
      p["repeats_current"] = f.past->repeats_current;
      p["motion"] = motion_object(f.past->motion);
      o["past"] = p;
    }
    j["frames"].push_back(o);
  }
  return json_util::dump(j, 1) + "\n";
}

}  // namespace vedet
