#include <cmath>

#include "vedet/host/inputs.h"

namespace vedet {

namespace {

const char kPrefix[] = "pts_bbox_head.";

struct Reader {
  const TensorMap& t;
  const std::string& path;

  const HostTensor& get(const std::string& key, const std::vector<int64_t>& shape) const {
    const std::string full = kPrefix + key;
    auto it = t.find(full);
    if (it == t.end()) throw Error(path, "missing key '" + full + "'");
    if (it->second.shape != shape)
      throw Error(path, "key '" + full + "' has shape " + shape_str(it->second.shape) +
                            ", the configuration expects " + shape_str(shape));
    return it->second;
  }
  fp::LinearW linear(const std::string& key, int out, int in) const {
    fp::LinearW l;
    l.out = out;
    l.in = in;
    l.w = get(key + ".weight", {out, in}).data;
    l.b = get(key + ".bias", {out}).data;
    return l;
  }
  fp::LayerNormW norm(const std::string& key, int c) const {
    return {get(key + ".weight", {c}).data, get(key + ".bias", {c}).data};
  }
  // Sequential MLP: Linear at indices 0, 2, 4, ... with an activation between.
  std::vector<fp::LinearW> mlp(const std::string& key, int in, const std::vector<int>& hidden,
                               int out) const {
    std::vector<fp::LinearW> m;
    int d = in;
    for (size_t i = 0; i <= hidden.size(); ++i) {
      const int o = i < hidden.size() ? hidden[i] : out;
      m.push_back(linear(key + "." + std::to_string(2 * i), o, d));
      d = o;
    }
    return m;
  }
};

}  // namespace

fp::FloatWeights decoder_weights(const TensorMap& t, const ModelConfig& cfg,
                                 const std::string& path) {
  const Reader r{t, path};
  const int C = cfg.embed_dims;
  fp::FloatWeights w;
  w.input_pe = r.mlp("input_ray_encoding.mlp", cfg.fourier_dims(), cfg.pe_hidden_dims, C);
  w.output_pe = r.mlp("output_det_encoding.mlp", cfg.fourier_dims(), cfg.pe_hidden_dims, C);
  w.query_points = r.get("query_points", {cfg.num_query, 3}).data;
  const std::string dec = "det_transformer.det_decoders.";
  for (int l = 0; l < cfg.num_layers; ++l) {
    const std::string p = dec + "layers." + std::to_string(l) + ".";
    fp::DecoderLayerW d;
    for (int a = 0; a < 2; ++a) {
      const std::string ap = p + "attentions." + std::to_string(a) + ".attn.";
      fp::AttentionW& aw = a == 0 ? d.self_attn : d.cross_attn;
      aw.in_proj.out = 3 * C;
      aw.in_proj.in = C;
      aw.in_proj.w = r.get(ap + "in_proj_weight", {3 * C, C}).data;
      aw.in_proj.b = r.get(ap + "in_proj_bias", {3 * C}).data;
      aw.out_proj = r.linear(ap + "out_proj", C, C);
    }
    d.ffn1 = r.linear(p + "ffns.0.layers.0.0", cfg.ffn_dims, C);
    d.ffn2 = r.linear(p + "ffns.0.layers.1", C, cfg.ffn_dims);
    d.norm_self = r.norm(p + "norms.0", C);
    d.norm_cross = r.norm(p + "norms.1", C);
    d.norm_ffn = r.norm(p + "norms.2", C);
    d.cls = r.linear("cls_branch." + std::to_string(l) + ".0", cfg.num_classes(), C);
    d.reg = r.mlp("reg_branch." + std::to_string(l), C, cfg.reg_hidden_dims,
                  ModelConfig::kCodeSize);
    w.layers.push_back(std::move(d));
  }
  w.post_norm = r.norm(dec + "post_norm", C);
  // Non-finite weights would silently poison every output.
  for (const auto& kv : t)
    if (kv.first.rfind(kPrefix, 0) == 0 && kv.first != std::string(kPrefix) + "code_weights")
      for (float v : kv.second.data)
        if (!std::isfinite(v)) throw Error(path, "key '" + kv.first + "' holds a non-finite value");
  return w;
}

}  // namespace vedet
