
#include <nlohmann/json.hpp>

#include "vedet/host/inputs.h"
#include "vedet/host/output_file.h"

namespace vedet {

void write_detections_json(const std::string& path, const std::string& precision,
                           const ModelConfig& cfg, const std::vector<Detection>& dets) {
  nlohmann::ordered_json j;
  j["precision"] = precision;
  j["detections"] = nlohmann::ordered_json::array();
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
    j["detections"].push_back(o);
  }
  write_file_atomic(path, j.dump(1) + "\n");
}

}  // namespace vedet
