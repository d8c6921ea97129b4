
#include "json_util.h"

#include "vedet/host/inputs.h"
#include "vedet/host/output_file.h"

namespace vedet {

namespace {

nlohmann::ordered_json detections_array(const ModelConfig& cfg, const std::vector<Detection>& dets) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (const Detection& d : dets) {
    nlohmann::ordered_json o;
    o["label"] = cfg.classes.at(d.label);
    o["label_index"] = d.label;
    o["score"] = d.score;
    o["query"] = d.query;
    o["center"] = {d.center[0], d.center[1], d.center[2]};
    o["size"] = {d.size[0], d.size[1], d.size[2]};
    o["yaw"] = d.yaw;
    o["velocity"] = {d.velocity[0], d.velocity[1]};
    a.push_back(o);
  }
  return a;
}

}  // namespace

std::string detections_json_array(const ModelConfig& cfg, const std::vector<Detection>& dets) {
  return json_util::dump(detections_array(cfg, dets), 1);
}

void write_detections_json(const std::string& path, const std::string& precision,
                           const ModelConfig& cfg, const std::vector<Detection>& dets) {
  nlohmann::ordered_json j;
  j["precision"] = precision;
  j["detections"] = detections_array(cfg, dets);
  write_file_atomic(path, json_util::dump(j, 1) + "\n");
}

void write_frames_detections_json(const std::string& path, const std::string& precision,
                                  const ModelConfig& cfg, const std::vector<FrameDetections>& frames) {
  nlohmann::ordered_json j;
  j["precision"] = precision;
  j["frames"] = nlohmann::ordered_json::array();
  for (const FrameDetections& f : frames) {
    nlohmann::ordered_json o;
    o["id"] = f.id;
    o["detections"] = detections_array(cfg, f.detections);
    j["frames"].push_back(o);
  }
  write_file_atomic(path, json_util::dump(j, 1) + "\n");
}

}  // namespace vedet
