// The motion reader, shared by the motion file and the manifest's past frames.
#pragma once
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "vedet/host/inputs.h"

namespace vedet {

// {"past_cam2lidar": [extrinsic per camera], "dt": ...} or {"cur_from_past": 4x4, "dt": ...}
// for a rig with these extrinsics (none: past_cam2lidar only, with any number of cameras);
// `where` names the object in messages ("" at the top level).
Motion parse_motion(const std::string& path, const nlohmann::json& j,
                    const std::vector<Mat4>& cam2lidar, const std::string& where);
// The object parse_motion reads back exactly (the motion file, a manifest's past frame).
nlohmann::ordered_json motion_object(const Motion& m);

}  // namespace vedet
