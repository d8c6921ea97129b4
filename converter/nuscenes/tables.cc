// nuScenes tables in: the rig, each sample's past frame and motion, the frame manifest.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "../io/json_util.h"
#include "vedet/host/nuscenes.h"

namespace vedet {
namespace nuscenes {

namespace ju = json_util;
using nlohmann::json;

const std::vector<std::string> kCameraOrder = {"CAM_FRONT",     "CAM_FRONT_RIGHT",
                                               "CAM_FRONT_LEFT", "CAM_BACK",
                                               "CAM_BACK_LEFT",  "CAM_BACK_RIGHT"};

namespace {

// The camera order of the script that built the released model's sweep lists (it matters only
// where a camera runs out of earlier frames).
const std::vector<std::string> kSweepWalkOrder = {"CAM_FRONT",     "CAM_FRONT_RIGHT",
                                                  "CAM_BACK_RIGHT", "CAM_BACK",
                                                  "CAM_BACK_LEFT",  "CAM_FRONT_LEFT"};

constexpr int kSweepsNum = 1, kSweepRangeLo = 3, kSweepRangeHi = 27;
constexpr int kPrevKeyFrames = 5, kSweepsBetweenKeyFrames = 5;

json table(const std::string& dir, const char* name) {
  const std::string path = dir + "/" + name + ".json";
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(path, "cannot open file (is this a nuScenes dataroot and version?)");
  std::stringstream ss;
  ss << f.rdbuf();
  json j;
  if (!ju::parse_text(ss.str(), &j, nullptr)) throw Error(path, "not valid JSON");
  if (!j.is_array()) throw Error(path, "expected a JSON array of records");
  return j;
}

std::string str(const std::string& path, const json& r, const char* key, size_t i) {
  if (!r.is_object()) throw Error(path, "record " + std::to_string(i) + " is not an object");
  auto it = r.find(key);
  if (it == r.end() || !it->is_string())
    throw Error(path, "record " + std::to_string(i) + ": '" + key + "' missing or not a string");
  return it->get<std::string>();
}

int64_t i64(const std::string& path, const json& r, const char* key, size_t i) {
  auto it = r.find(key);
  if (it == r.end() || !it->is_number_integer())
    throw Error(path, "record " + std::to_string(i) + ": '" + key + "' missing or not an integer");
  return it->get<int64_t>();
}

Pose pose_of(const std::string& path, const json& r, size_t i) {
  const std::string where = "record " + std::to_string(i);
  const std::vector<double> q = ju::numbers(path, ju::member(path, r, "rotation"), where + ".rotation", 4);
  const std::vector<double> t = ju::numbers(path, ju::member(path, r, "translation"), where + ".translation", 3);
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (std::abs(n - 1) > 1e-6) throw Error(path, where + ": rotation is not a unit quaternion");
  Pose p;
  for (int k = 0; k < 4; ++k) p.rotation[k] = q[k];
  for (int k = 0; k < 3; ++k) p.translation[k] = t[k];
  return p;
}

// Rigid inverse.
Mat4 inverse(const Mat4& m) {
  Mat4 r{};
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) r[i][k] = m[k][i];
  for (int i = 0; i < 3; ++i) r[i][3] = -(r[i][0] * m[0][3] + r[i][1] * m[1][3] + r[i][2] * m[2][3]);
  r[3][3] = 1;
  return r;
}

template <class T>
const T& find(const std::map<std::string, T>& m, const std::string& token, const std::string& table_path,
              const std::string& referrer) {
  auto it = m.find(token);
  if (it == m.end())
    throw Error(table_path, "has no token '" + printable(token) + "' (referenced by " + referrer + ")");
  return it->second;
}

// Angle of the rotation between two extrinsics (degrees) and distance of their origins (m).
std::pair<double, double> deviation(const Mat4& a, const Mat4& b) {
  double tr = 0;
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) tr += a[k][i] * b[k][i];
  const double c = std::max(-1.0, std::min(1.0, (tr - 1) / 2));
  double d2 = 0;
  for (int i = 0; i < 3; ++i) d2 += (a[i][3] - b[i][3]) * (a[i][3] - b[i][3]);
  return {std::acos(c) * 180.0 / 3.14159265358979323846, std::sqrt(d2)};
}

}  // namespace

Mat4 sensor_to_lidar(const Pose& sensor2ego, const Pose& ego2global_sensor, const Pose& lidar2ego,
                     const Pose& ego2global_lidar) {
  return mat4_mul(mat4_mul(inverse(pose_matrix(lidar2ego)), inverse(pose_matrix(ego2global_lidar))),
                  mat4_mul(pose_matrix(ego2global_sensor), pose_matrix(sensor2ego)));
}

int official_sweep_index(int sweeps) {
  if (sweeps == 0) return -1;
  if (sweeps <= kSweepsNum) return 0;
  const int max_range = std::min(kSweepRangeHi, sweeps);
  if (max_range - kSweepRangeLo < kSweepsNum) return -2;  // the official loader fails here
  const int interval = (max_range - kSweepRangeLo) / (kSweepsNum + 1);
  return std::min(kSweepRangeLo + interval, sweeps - 1);
}

Tables load_tables(const std::string& dataroot, const std::string& version) {
  Tables t;
  t.dataroot = dataroot;
  t.version = version;
  const std::string dir = dataroot + "/" + version;
  const std::string p_sensor = dir + "/sensor.json", p_cs = dir + "/calibrated_sensor.json";
  std::map<std::string, std::string> channel_of_sensor;
  {
    const json j = table(dir, "sensor");
    for (size_t i = 0; i < j.size(); ++i)
      channel_of_sensor[str(p_sensor, j[i], "token", i)] = str(p_sensor, j[i], "channel", i);
  }
  {
    const json j = table(dir, "calibrated_sensor");
    for (size_t i = 0; i < j.size(); ++i) {
      CalibratedSensor c;
      c.token = str(p_cs, j[i], "token", i);
      c.sensor_token = str(p_cs, j[i], "sensor_token", i);
      c.pose = pose_of(p_cs, j[i], i);
      auto k = j[i].find("camera_intrinsic");
      if (k != j[i].end() && k->is_array() && !k->empty()) {
        c.intrinsic = ju::matrix<3, 3>(p_cs, *k, "record " + std::to_string(i) + ".camera_intrinsic");
        c.has_intrinsic = true;
      }
      t.calibrated_sensors[c.token] = c;
    }
  }
  {
    const std::string p = dir + "/ego_pose.json";
    const json j = table(dir, "ego_pose");
    for (size_t i = 0; i < j.size(); ++i) t.ego_poses[str(p, j[i], "token", i)] = pose_of(p, j[i], i);
  }
  {
    const std::string p = dir + "/scene.json";
    const json j = table(dir, "scene");
    for (size_t i = 0; i < j.size(); ++i)
      t.scenes.push_back({str(p, j[i], "token", i), str(p, j[i], "name", i),
                          str(p, j[i], "first_sample_token", i)});
  }
  {
    const std::string p = dir + "/sample.json";
    const json j = table(dir, "sample");
    for (size_t i = 0; i < j.size(); ++i) {
      Sample s;
      s.token = str(p, j[i], "token", i);
      s.scene_token = str(p, j[i], "scene_token", i);
      s.prev = str(p, j[i], "prev", i);
      s.next = str(p, j[i], "next", i);
      s.timestamp = i64(p, j[i], "timestamp", i);
      t.samples[s.token] = s;
    }
  }
  {
    const std::string p = dir + "/sample_data.json";
    const json j = table(dir, "sample_data");
    for (size_t i = 0; i < j.size(); ++i) {
      SampleData d;
      d.token = str(p, j[i], "token", i);
      d.sample_token = str(p, j[i], "sample_token", i);
      d.ego_pose_token = str(p, j[i], "ego_pose_token", i);
      d.calibrated_sensor_token = str(p, j[i], "calibrated_sensor_token", i);
      d.filename = str(p, j[i], "filename", i);
      d.prev = str(p, j[i], "prev", i);
      d.next = str(p, j[i], "next", i);
      d.timestamp = i64(p, j[i], "timestamp", i);
      auto kf = j[i].find("is_key_frame");
      if (kf == j[i].end() || !kf->is_boolean())
        throw Error(p, "record " + std::to_string(i) + ": 'is_key_frame' missing or not true/false");
      d.is_key_frame = kf->get<bool>();
      auto w = j[i].find("width"), h = j[i].find("height");
      if (w != j[i].end() && w->is_number_integer()) d.width = w->get<int>();
      if (h != j[i].end() && h->is_number_integer()) d.height = h->get<int>();
      const CalibratedSensor& cs = find(t.calibrated_sensors, d.calibrated_sensor_token, p_cs,
                                        "sample_data " + printable(d.token));
      d.channel = find(channel_of_sensor, cs.sensor_token, p_sensor,
                       "calibrated_sensor " + printable(cs.token));
      if (d.is_key_frame) {
        auto s = t.samples.find(d.sample_token);
        if (s == t.samples.end())
          throw Error(dir + "/sample.json", "has no token '" + printable(d.sample_token) +
                                                "' (referenced by sample_data " + printable(d.token) + ")");
        s->second.data[d.channel] = d.token;
      }
      t.sample_data[d.token] = std::move(d);
    }
  }
  return t;
}

Prepared prepare(const Tables& t, const PrepareOptions& o) {
  const std::string dir = t.dataroot + "/" + t.version;
  const std::string p_sample = dir + "/sample.json", p_sd = dir + "/sample_data.json",
                    p_cs = dir + "/calibrated_sensor.json", p_pose = dir + "/ego_pose.json";
  if (o.input_h <= 0 || o.input_w <= 0) throw Error("--input-size", "must be positive");
  // The samples, scene by scene in the order of scene.json.
  std::vector<std::pair<const Scene*, std::string>> order;
  {
    std::set<std::string> wanted_scenes(o.scenes.begin(), o.scenes.end());
    std::set<std::string> wanted_samples(o.samples.begin(), o.samples.end());
    std::set<std::string> seen_scenes, seen_samples;
    for (const Scene& sc : t.scenes) {
      const bool whole = (o.scenes.empty() && o.samples.empty()) || wanted_scenes.count(sc.name);
      if (whole) seen_scenes.insert(sc.name);
      std::string tok = sc.first_sample_token;
      std::set<std::string> guard;
      while (!tok.empty()) {
        if (!guard.insert(tok).second) throw Error(p_sample, "the samples of scene " + printable(sc.name) + " form a loop");
        const Sample& s = find(t.samples, tok, p_sample, "scene " + printable(sc.name));
        if (whole || wanted_samples.count(tok)) {
          order.push_back({&sc, tok});
          seen_samples.insert(tok);
        }
        tok = s.next;
      }
    }
    for (const std::string& n : o.scenes)
      if (!seen_scenes.count(n)) throw Error(dir + "/scene.json", "has no scene named '" + printable(n) + "'");
    for (const std::string& s : o.samples)
      if (!seen_samples.count(s)) throw Error(p_sample, "has no sample '" + printable(s) + "' in any scene");
  }
  if (order.empty()) throw Error(dir + "/scene.json", "no samples selected");

  auto key_data = [&](const Sample& s, const std::string& channel) -> const SampleData& {
    auto it = s.data.find(channel);
    if (it == s.data.end())
      throw Error(p_sd, "sample " + printable(s.token) + " has no key frame of " + printable(channel));
    return find(t.sample_data, it->second, p_sd, "sample " + printable(s.token));
  };
  auto cs_of = [&](const SampleData& d) -> const CalibratedSensor& {
    return find(t.calibrated_sensors, d.calibrated_sensor_token, p_cs, "sample_data " + printable(d.token));
  };
  auto pose_of_sd = [&](const SampleData& d) -> const Pose& {
    return find(t.ego_poses, d.ego_pose_token, p_pose, "sample_data " + printable(d.token));
  };

  Prepared out;
  // The rig: one calibration for every selected sample.
  const Sample& first = find(t.samples, order.front().second, p_sample, "the selection");
  const SampleData& first_lidar = key_data(first, "LIDAR_TOP");
  const std::string lidar_cs = first_lidar.calibrated_sensor_token;
  std::vector<std::string> cam_cs;
  for (const std::string& cam : o.cameras) cam_cs.push_back(key_data(first, cam).calibrated_sensor_token);
  const Sample* rig_sample = &first;
  if (!o.rig_sample.empty()) {
    rig_sample = &find(t.samples, o.rig_sample, p_sample, "--rig-sample");
  }
  {
    const SampleData& lid = key_data(*rig_sample, "LIDAR_TOP");
    const Pose& l2e = cs_of(lid).pose;
    out.rig.name = order.front().first->name;
    for (size_t c = 0; c < o.cameras.size(); ++c) {
      const SampleData& sd = key_data(*rig_sample, o.cameras[c]);
      const CalibratedSensor& cs = cs_of(sd);
      if (!cs.has_intrinsic)
        throw Error(p_cs, "calibrated_sensor " + printable(cs.token) + " of " + o.cameras[c] + " has no camera_intrinsic");
      RigCamera rc;
      rc.name = o.cameras[c];
      rc.intrinsic = cs.intrinsic;
      rc.cam2lidar = o.rig_sample.empty()
                         ? mat4_mul(inverse(pose_matrix(l2e)), pose_matrix(cs.pose))
                         : sensor_to_lidar(cs.pose, pose_of_sd(sd), l2e, pose_of_sd(lid));
      if (c == 0) {
        out.rig.original_h = sd.height;
        out.rig.original_w = sd.width;
      } else if (sd.height != out.rig.original_h || sd.width != out.rig.original_w) {
        throw Error(p_sd, "cameras of one rig must share an image size (" + o.cameras[c] + " differs)");
      }
      out.rig.cameras.push_back(rc);
    }
    if (out.rig.original_h <= 0 || out.rig.original_w <= 0)
      throw Error(p_sd, "key frame of " + o.cameras[0] + " has no width/height");
  }
  out.rig.input_h = o.input_h;
  out.rig.input_w = o.input_w;
  out.rig.pad_divisor = o.pad_divisor;

  Manifest& m = out.manifest;
  m.cameras = o.cameras;
  std::set<std::string> scene_names;
  for (const auto& [scene, token] : order) {
    scene_names.insert(scene->name);
    const Sample& s = find(t.samples, token, p_sample, "scene " + printable(scene->name));
    const SampleData& lidar = key_data(s, "LIDAR_TOP");
    if (lidar.calibrated_sensor_token != lidar_cs)
      throw Error(p_cs, "scene " + printable(scene->name) + " has another LIDAR_TOP calibration than scene " +
                            printable(order.front().first->name) + ": prepare one rig (and model) per calibration");
    const Pose& l2e = cs_of(lidar).pose;
    const Pose& e2g = pose_of_sd(lidar);
    ManifestFrame f;
    f.id = s.token;
    f.scene = scene->name;
    f.timestamp = s.timestamp;
    f.has_poses = true;
    f.lidar2ego = l2e;
    f.ego2global = e2g;
    std::map<std::string, const SampleData*> cur;
    for (size_t c = 0; c < o.cameras.size(); ++c) {
      const SampleData& sd = key_data(s, o.cameras[c]);
      if (sd.calibrated_sensor_token != cam_cs[c])
        throw Error(p_cs, "scene " + printable(scene->name) + " has another " + o.cameras[c] +
                              " calibration than scene " + printable(order.front().first->name) +
                              ": prepare one rig (and model) per calibration");
      cur[o.cameras[c]] = &sd;
      f.images.push_back(sd.filename);
      const Mat4 own = sensor_to_lidar(cs_of(sd).pose, pose_of_sd(sd), l2e, e2g);
      const auto [rot, tr] = deviation(own, out.rig.cameras[c].cam2lidar);
      out.max_rotation_deviation_deg = std::max(out.max_rotation_deviation_deg, rot);
      out.max_translation_deviation_m = std::max(out.max_translation_deviation_m, tr);
    }
    const std::string capture = cur[o.cameras[0]]->token;
    if (o.write_features) f.features = capture + ".npy";

    if (o.frames == 2) {
      // The camera sweeps as the released model's info files list them: for each of up to five
      // earlier key frames, five steps back along each camera's sample_data, then that key frame.
      std::vector<std::map<std::string, const SampleData*>> sweeps;
      std::map<std::string, const SampleData*> walk;
      for (const std::string& cam : kSweepWalkOrder) walk[cam] = &key_data(s, cam);
      const Sample* ks = &s;
      for (int i = 0; i < kPrevKeyFrames && !ks->prev.empty(); ++i) {
        for (int j = 0; j < kSweepsBetweenKeyFrames; ++j) {
          std::map<std::string, const SampleData*> sw;
          bool repeat_last = false;
          for (const std::string& cam : kSweepWalkOrder) {
            if (walk[cam]->prev.empty()) {
              if (sweeps.empty())
                throw Error(p_sd, "sample " + printable(s.token) + ": " + cam +
                                      " has no earlier frame though the sample has an earlier sample");
              repeat_last = true;
              break;
            }
            const SampleData* p = &find(t.sample_data, walk[cam]->prev, p_sd, "sample_data " + printable(walk[cam]->token));
            walk[cam] = p;
            sw[cam] = p;
          }
          sweeps.push_back(repeat_last ? sweeps.back() : sw);
        }
        ks = &find(t.samples, ks->prev, p_sample, "sample " + printable(ks->token));
        std::map<std::string, const SampleData*> kf;
        for (const std::string& cam : kSweepWalkOrder) {
          kf[cam] = &key_data(*ks, cam);
          walk[cam] = kf[cam];
        }
        sweeps.push_back(kf);
      }
      ManifestPast past;
      const int idx = official_sweep_index(static_cast<int>(sweeps.size()));
      if (idx == -2)
        throw Error(p_sd, "sample " + printable(s.token) + " has " + std::to_string(sweeps.size()) +
                              " camera sweeps, which the official loader cannot pick from");
      past.sweep = idx;
      if (idx < 0) {
        past.repeats_current = true;
        past.images = f.images;
        past.features = f.features;
        for (size_t c = 0; c < o.cameras.size(); ++c) {
          past.motion.past_cam2lidar.push_back(out.rig.cameras[c].cam2lidar);
          past.motion.dt.push_back(kRepeatedFrameDt);
        }
      } else {
        const auto& sw = sweeps[static_cast<size_t>(idx)];
        for (size_t c = 0; c < o.cameras.size(); ++c) {
          auto it = sw.find(o.cameras[c]);
          if (it == sw.end())
            throw Error(p_sd, "sample " + printable(s.token) + ": no sweep of " + o.cameras[c]);
          const SampleData& sd = *it->second;
          past.images.push_back(sd.filename);
          past.motion.past_cam2lidar.push_back(sensor_to_lidar(cs_of(sd).pose, pose_of_sd(sd), l2e, e2g));
          past.motion.dt.push_back(static_cast<double>(cur[o.cameras[c]]->timestamp - sd.timestamp) / 1e6);
        }
        if (o.write_features) past.features = sw.at(o.cameras[0])->token + ".npy";
        for (size_t c = 0; c < o.cameras.size(); ++c)
          if (!(past.motion.dt[c] > 0))
            throw Error(p_sd, "sample " + printable(s.token) + ": the past " + o.cameras[c] +
                                  " frame is not earlier than the current one");
      }
      f.past = std::move(past);
    }
    m.frames.push_back(std::move(f));
  }
  if (scene_names.size() > 1) out.rig.name = std::to_string(scene_names.size()) + " scenes";
  out.rig.name = "nuscenes-" + out.rig.name;
  return out;
}

}  // namespace nuscenes
}  // namespace vedet
