#include <cmath>

#include "json_util.h"
#include "vedet/host/inputs.h"

namespace vedet {

using namespace json_util;

ModelConfig load_config(const std::string& path) {
  const json j = parse_file(path);
  ModelConfig c;
  auto geti = [&](const char* k) { return integer(path, member(path, j, k), k); };
  auto getd = [&](const char* k) { return number(path, member(path, j, k), k); };
  if (j.contains("name") && j["name"].is_string()) c.name = j["name"].get<std::string>();
  c.embed_dims = geti("embed_dims");
  c.num_layers = geti("num_layers");
  c.num_heads = geti("num_heads");
  c.ffn_dims = geti("ffn_dims");
  c.num_query = geti("num_query");
  const json& cls = member(path, j, "classes");
  if (!cls.is_array()) throw Error(path, "'classes' must be an array of names");
  for (const json& n : cls) {
    if (!n.is_string()) throw Error(path, "'classes' must be an array of names");
    c.classes.push_back(n.get<std::string>());
  }
  c.fourier_bands = geti("fourier_bands");
  c.max_frequency = getd("max_frequency");
  auto int_list = [&](const char* k) {
    std::vector<int> out;
    const json& a = member(path, j, k);
    if (!a.is_array()) throw Error(path, std::string("'") + k + "' must be an array of integers");
    for (size_t i = 0; i < a.size(); ++i)
      out.push_back(integer(path, a[i], std::string(k) + "[" + std::to_string(i) + "]"));
    return out;
  };
  c.pe_hidden_dims = int_list("pe_hidden_dims");
  c.reg_hidden_dims = int_list("reg_hidden_dims");
  const std::vector<double> pc = numbers(path, member(path, j, "pc_range"), "pc_range", 6);
  const std::vector<double> pr =
      numbers(path, member(path, j, "post_center_range"), "post_center_range", 6);
  for (int i = 0; i < 6; ++i) {
    c.pc_range[i] = pc[i];
    c.post_center_range[i] = pr[i];
  }
  c.max_num = geti("max_num");
  c.frames = j.contains("frames") ? geti("frames") : 1;
  c.time_range = j.contains("time_range") ? getd("time_range") : 3.0;
  c.feature_stride = geti("feature_stride");
  if (j.contains("box_yaw")) {
    const json& b = j["box_yaw"];
    const std::string v = b.is_string() ? b.get<std::string>() : std::string();
    if (v == "heading") c.box_yaw = BoxYaw::kHeading;
    else if (v == "mmdet3d_v0") c.box_yaw = BoxYaw::kMmdet3dV0;
    else throw Error(path, "'box_yaw' must be \"heading\" or \"mmdet3d_v0\"");
  }
  if (std::string e = validate_config(c); !e.empty()) throw Error(path, e);
  return c;
}

}  // namespace vedet
