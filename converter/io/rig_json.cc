#include <cmath>

#include "json_util.h"
#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

namespace vedet {

using namespace json_util;

namespace {

std::pair<int, int> size_pair(const std::string& path, const json& j, const char* key) {
  const json& a = member(path, j, key);
  if (!a.is_array() || a.size() != 2)
    throw Error(path, std::string("'") + key + "' must be [height, width]");
  return {integer(path, a[0], key), integer(path, a[1], key)};
}

}  // namespace

// An extrinsic given either as {"matrix": 4x4} or {"rotation_wxyz": [4], "translation": [3]}.
Mat4 parse_extrinsic(const std::string& path, const json& e, const std::string& what) {
  if (!e.is_object()) throw Error(path, "'" + what + "' must be an object");
  Mat4 m{};
  if (e.contains("matrix")) {
    m = matrix<4, 4>(path, e["matrix"], what + ".matrix");
    if (m[3][0] != 0 || m[3][1] != 0 || m[3][2] != 0 || m[3][3] != 1)
      throw Error(path, "'" + what + ".matrix' last row must be [0, 0, 0, 1]");
  } else {
    const std::vector<double> q =
        numbers(path, member(path, e, "rotation_wxyz"), what + ".rotation_wxyz", 4);
    const std::vector<double> t =
        numbers(path, member(path, e, "translation"), what + ".translation", 3);
    const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!(n > 1e-9)) throw Error(path, "'" + what + ".rotation_wxyz' is not a rotation");
    const Mat3 r = matrix_from_quat({q[0], q[1], q[2], q[3]});
    for (int i = 0; i < 3; ++i) {
      for (int k = 0; k < 3; ++k) m[i][k] = r[i][k];
      m[i][3] = t[i];
    }
    m[3][3] = 1;
  }
  // A rotation must be orthonormal: catch swapped or scaled matrices early.
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) {
      double dot = 0;
      for (int r = 0; r < 3; ++r) dot += m[r][i] * m[r][k];
      if (std::abs(dot - (i == k ? 1.0 : 0.0)) > 1e-3)
        throw Error(path, "'" + what + "' rotation is not orthonormal");
    }
  return m;
}

Rig load_rig(const std::string& path) {
  const json j = parse_file(path);
  Rig r;
  if (j.contains("name") && j["name"].is_string()) r.name = j["name"].get<std::string>();
  std::tie(r.original_h, r.original_w) = size_pair(path, j, "original_size");
  std::tie(r.input_h, r.input_w) = size_pair(path, j, "input_size");
  r.pad_divisor = j.contains("pad_divisor") ? integer(path, j["pad_divisor"], "pad_divisor") : 32;
  const json& cams = member(path, j, "cameras");
  if (!cams.is_array() || cams.empty()) throw Error(path, "'cameras' must be a non-empty array");
  for (size_t i = 0; i < cams.size(); ++i) {
    const std::string what = "cameras[" + std::to_string(i) + "]";
    const json& c = cams[i];
    if (!c.is_object()) throw Error(path, "'" + what + "' must be an object");
    RigCamera cam;
    cam.name = c.contains("name") && c["name"].is_string() ? c["name"].get<std::string>() : what;
    cam.intrinsic = matrix<3, 3>(path, member(path, c, "intrinsic"), what + ".intrinsic");
    cam.cam2lidar = parse_extrinsic(path, member(path, c, "cam2lidar"), what + ".cam2lidar");
    r.cameras.push_back(cam);
  }
  return r;
}

std::string rig_json(const Rig& r, const std::string& source) {
  nlohmann::ordered_json j;
  j["name"] = r.name;
  if (!source.empty()) j["source"] = source;
  j["original_size"] = {r.original_h, r.original_w};
  j["input_size"] = {r.input_h, r.input_w};
  j["pad_divisor"] = r.pad_divisor;
  j["cameras"] = nlohmann::ordered_json::array();
  for (const RigCamera& c : r.cameras) {
    nlohmann::ordered_json o;
    o["name"] = c.name;
    o["intrinsic"] = nlohmann::ordered_json::array();
    for (const auto& row : c.intrinsic) o["intrinsic"].push_back({row[0], row[1], row[2]});
    nlohmann::ordered_json m = nlohmann::ordered_json::array();
    for (const auto& row : c.cam2lidar) m.push_back({row[0], row[1], row[2], row[3]});
    o["cam2lidar"] = {{"matrix", m}};
    j["cameras"].push_back(o);
  }
  return json_util::dump(j, 1) + "\n";
}

}  // namespace vedet
