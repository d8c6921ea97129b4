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
  const size_t n = cam2lidar.size();
  const std::string pre = where.empty() ? "" : where + ".";
  if (!j.is_object()) throw Error(path, "'" + where + "' must be an object");
  Motion m;
  if (j.contains("cur_from_past")) {
    const Mat4 t = matrix<4, 4>(path, j["cur_from_past"], pre + "cur_from_past");
    for (const Mat4& c : cam2lidar) m.past_cam2lidar.push_back(mat4_mul(t, c));
  } else if (j.contains("past_cam2lidar")) {
    const json& a = j["past_cam2lidar"];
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

Motion load_motion(const std::string& path, const Rig& rig) {
  std::vector<Mat4> cams;
  for (const RigCamera& c : rig.cameras) cams.push_back(c.cam2lidar);
  return parse_motion(path, parse_file(path), cams, "");
}

}  // namespace vedet
