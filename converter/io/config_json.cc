#include <cmath>

#include "json_util.h"
#include "vedet/host/inputs.h"

namespace vedet {

using namespace json_util;

namespace {

// "backbone": {"kind", "spec" | "widths", "mean", "std", "channel_order"} (docs/formats.md).
BackboneConfig backbone_section(const std::string& path, const json& j) {
  if (!j.is_object()) throw Error(path, "'backbone' must be an object");
  BackboneConfig b;
  const json& kind = member(path, j, "kind");
  const std::string k = kind.is_string() ? kind.get<std::string>() : std::string();
  if (k == "vovnet_cp") {
    b.kind = BackboneKind::kVoVNetCP;
    const json& spec = member(path, j, "spec");
    if (!spec.is_string()) throw Error(path, "'backbone.spec' must be a string such as \"V-99-eSE\"");
    b.spec = spec.get<std::string>();
  } else if (k == "synthetic") {
    b.kind = BackboneKind::kSynthetic;
    const json& a = member(path, j, "widths");
    if (!a.is_array()) throw Error(path, "'backbone.widths' must be an array of integers");
    for (size_t i = 0; i < a.size() && i < 16; ++i)
      b.widths.push_back(integer(path, a[i], "backbone.widths[" + std::to_string(i) + "]"));
    if (a.size() >= 16) b.widths.push_back(0);  // refused by validate_config: not 5 entries
  } else if (k == "resnet") {
    b.kind = BackboneKind::kResNet;
    b.depth = integer(path, member(path, j, "depth"), "backbone.depth");
    if (j.contains("style")) {
      const json& st = j.at("style");
      const std::string s = st.is_string() ? st.get<std::string>() : std::string();
      if (s == "caffe") b.caffe_style = true;
      else if (s != "pytorch")
        throw Error(path, "'backbone.style' must be \"pytorch\" or \"caffe\"");
    }
  } else {
    throw Error(path, "'backbone.kind' is " + (kind.is_string() ? "\"" + printable(k) + "\"" : "not a string") +
                          "; it must be \"vovnet_cp\", \"resnet\" or \"synthetic\"");
  }
  const std::vector<double> mean = numbers(path, member(path, j, "mean"), "backbone.mean", 3);
  const std::vector<double> sd = numbers(path, member(path, j, "std"), "backbone.std", 3);
  for (int i = 0; i < 3; ++i) {
    b.mean[i] = mean[i];
    b.std[i] = sd[i];
  }
  const json& order = member(path, j, "channel_order");
  const std::string o = order.is_string() ? order.get<std::string>() : std::string();
  if (o == "bgr") b.rgb = false;
  else if (o == "rgb") b.rgb = true;
  else
    throw Error(path, "'backbone.channel_order' is " +
                          (order.is_string() ? "\"" + printable(o) + "\"" : "not a string") +
                          "; it must be \"bgr\" or \"rgb\"");
  return b;
}

}  // namespace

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
  if (j.contains("backbone")) c.backbone = backbone_section(path, j["backbone"]);
  if (j.contains("past_sweep_range")) {
    const std::vector<int> r = int_list("past_sweep_range");
    if (r.size() != 2) throw Error(path, "'past_sweep_range' must be 2 integers [lo, hi]");
    c.past_sweep_range = {r[0], r[1]};
  }
  if (std::string e = validate_config(c); !e.empty()) throw Error(path, e);
  return c;
}

}  // namespace vedet
