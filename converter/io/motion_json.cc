#include <numeric>

#include "json_util.h"
#include "vedet/geometry.h"
#include "vedet/host/inputs.h"

namespace vedet {

using namespace json_util;

Mat4 parse_extrinsic(const std::string& path, const json& e, const std::string& what);

double Motion::mean_dt() const {
  return dt.empty() ? 0.0 : std::accumulate(dt.begin(), dt.end(), 0.0) / dt.size();
}

Motion load_motion(const std::string& path, const Rig& rig) {
  const json j = parse_file(path);
  const size_t n = rig.cameras.size();
  Motion m;
  if (j.contains("cur_from_past")) {
    const Mat4 t = matrix<4, 4>(path, j["cur_from_past"], "cur_from_past");
    for (const RigCamera& c : rig.cameras) m.past_cam2lidar.push_back(mat4_mul(t, c.cam2lidar));
  } else if (j.contains("past_cam2lidar")) {
    const json& a = j["past_cam2lidar"];
    if (!a.is_array() || a.size() != n)
      throw Error(path, "'past_cam2lidar' must list " + std::to_string(n) +
                            " extrinsics, one per camera of the rig");
    for (size_t i = 0; i < n; ++i)
      m.past_cam2lidar.push_back(
          parse_extrinsic(path, a[i], "past_cam2lidar[" + std::to_string(i) + "]"));
  } else {
    throw Error(path, "needs 'cur_from_past' or 'past_cam2lidar'");
  }
  const json& dt = member(path, j, "dt");
  if (dt.is_number()) {
    m.dt.assign(n, number(path, dt, "dt"));
  } else {
    if (!dt.is_array() || dt.size() != n)
      throw Error(path, "'dt' must be a number or " + std::to_string(n) + " numbers");
    m.dt = numbers(path, dt, "dt", n);
  }
  if (!(m.mean_dt() > 0)) throw Error(path, "'dt' must be positive (t_current - t_past)");
  return m;
}

}  // namespace vedet
