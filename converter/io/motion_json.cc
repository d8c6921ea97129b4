#include <numeric>

#include "json_util.h"
#include "motion_json.h"
#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

namespace vedet {

using namespace json_util;

Mat4 parse_extrinsic(const std::string& path, const json& e, const std::string& what);

double Motion::mean_dt() const {
  return dt.empty() ? 0.0 : std::accumulate(dt.begin(), dt.end(), 0.0) / dt.size();
}

Motion parse_motion(const std::string& path, const json& j, const std::vector<Mat4>& cam2lidar,
                    const std::string& where) {
  size_t n = cam2lidar.size();
  const std::string pre = where.empty() ? "" : where + ".";
  if (!j.is_object()) throw Error(path, "'" + where + "' must be an object");
  Motion m;
  if (n == 0 && j.contains("past_cam2lidar") && j["past_cam2lidar"].is_array())
    n = j["past_cam2lidar"].size();
  if (j.contains("cur_from_past")) {
    if (cam2lidar.empty())
      throw Error(path, "'" + pre + "cur_from_past' needs the rig's camera extrinsics");
    const Mat4 t = matrix<4, 4>(path, j["cur_from_past"], pre + "cur_from_past");
    for (const Mat4& c : cam2lidar) m.past_cam2lidar.push_back(mat4_mul(t, c));
  } else if (j.contains("past_cam2lidar")) {
    const json& a = j["past_cam2lidar"];
    if (n == 0) throw Error(path, "'" + pre + "past_cam2lidar' must list the cameras' extrinsics");
    if (!a.is_array() || a.size() != n)
      throw Error(path, "'" + pre + "past_cam2lidar' must list " + std::to_string(n) +
                            " extrinsics, one per camera of the rig");
    for (size_t i = 0; i < n; ++i)
      m.past_cam2lidar.push_back(
          parse_extrinsic(path, a[i], pre + "past_cam2lidar[" + std::to_string(i) + "]"));
  } else {
    throw Error(path, (where.empty() ? std::string() : "'" + where + "' ") +
                          "needs 'cur_from_past' or 'past_cam2lidar'");
  }
  auto it = j.find("dt");
  if (it == j.end()) throw Error(path, "missing key '" + pre + "dt'");
  const json& dt = *it;
  if (dt.is_number()) {
    m.dt.assign(n, number(path, dt, pre + "dt"));
  } else {
    if (!dt.is_array() || dt.size() != n)
      throw Error(path, "'" + pre + "dt' must be a number or " + std::to_string(n) + " numbers");
    m.dt = numbers(path, dt, pre + "dt", n);
  }
  if (!(m.mean_dt() > 0)) throw Error(path, "'" + pre + "dt' must be positive (t_current - t_past)");
  return m;
}

nlohmann::ordered_json motion_object(const Motion& m) {
  nlohmann::ordered_json mo;
  mo["past_cam2lidar"] = nlohmann::ordered_json::array();
  for (const Mat4& e : m.past_cam2lidar) {
    nlohmann::ordered_json mat = nlohmann::ordered_json::array();
    for (const auto& row : e) mat.push_back({row[0], row[1], row[2], row[3]});
    mo["past_cam2lidar"].push_back({{"matrix", mat}});
  }
  mo["dt"] = m.dt;
  return mo;
}

std::string motion_json(const Motion& m) { return dump(motion_object(m), 1) + "\n"; }

Motion load_motion(const std::string& path, const std::vector<Mat4>& cam2lidar) {
  return parse_motion(path, parse_file(path), cam2lidar, "");
}

Motion load_motion(const std::string& path, const Rig& rig) {
  std::vector<Mat4> cams;
  for (const RigCamera& c : rig.cameras) cams.push_back(c.cam2lidar);
  return load_motion(path, cams);
}

}  // namespace vedet
