// Random float weights of a given configuration: for tests and benchmarks that need a whole
// decoder but not a trained one.
#pragma once
#include <cmath>
#include <random>

#include "vedet/config.h"
#include "vedet/float/image_net.h"
#include "vedet/float/weights.h"
#include "vedet/image_graph.h"

namespace vedet {
namespace random_model {

inline fp::LinearW random_linear(std::mt19937& g, int out, int in) {
  std::normal_distribution<float> d(0.f, 1.f / std::sqrt(static_cast<float>(in)));
  fp::LinearW l;
  l.out = out;
  l.in = in;
  l.w.resize(static_cast<size_t>(out) * in);
  l.b.resize(out);
  for (float& v : l.w) v = d(g);
  for (float& v : l.b) v = 0.1f * d(g);
  return l;
}

inline std::vector<fp::LinearW> random_mlp(std::mt19937& g, int in, const std::vector<int>& hidden,
                                           int out) {
  std::vector<fp::LinearW> m;
  int d = in;
  for (size_t i = 0; i <= hidden.size(); ++i) {
    const int o = i < hidden.size() ? hidden[i] : out;
    m.push_back(random_linear(g, o, d));
    d = o;
  }
  return m;
}

inline fp::LayerNormW random_norm(std::mt19937& g, int c) {
  std::uniform_real_distribution<float> d(0.5f, 1.5f);
  fp::LayerNormW n;
  for (int i = 0; i < c; ++i) {
    n.gamma.push_back(d(g));
    n.beta.push_back(d(g) - 1.f);
  }
  return n;
}

inline fp::FloatWeights random_weights(const ModelConfig& c, unsigned seed) {
  std::mt19937 g(seed);
  const int C = c.embed_dims;
  fp::FloatWeights w;
  w.input_pe = random_mlp(g, c.fourier_dims(), c.pe_hidden_dims, C);
  w.output_pe = random_mlp(g, c.fourier_dims(), c.pe_hidden_dims, C);
  std::uniform_real_distribution<float> u(0.05f, 0.95f);
  for (int i = 0; i < c.num_query * 3; ++i) w.query_points.push_back(u(g));
  for (int l = 0; l < c.num_layers; ++l) {
    fp::DecoderLayerW d;
    d.self_attn = {random_linear(g, 3 * C, C), random_linear(g, C, C)};
    d.cross_attn = {random_linear(g, 3 * C, C), random_linear(g, C, C)};
    d.ffn1 = random_linear(g, c.ffn_dims, C);
    d.ffn2 = random_linear(g, C, c.ffn_dims);
    d.norm_self = random_norm(g, C);
    d.norm_cross = random_norm(g, C);
    d.norm_ffn = random_norm(g, C);
    d.cls = random_linear(g, c.num_classes(), C);
    d.reg = random_mlp(g, C, c.reg_hidden_dims, ModelConfig::kCodeSize);
    w.layers.push_back(d);
  }
  w.post_norm = random_norm(g, C);
  return w;
}

inline ModelConfig tiny_config(int frames) {
  ModelConfig c;
  c.name = "unit";
  c.embed_dims = 16;
  c.num_layers = 2;
  c.num_heads = 2;
  c.ffn_dims = 24;
  c.num_query = 12;
  c.classes = {"car", "truck", "pedestrian"};
  c.fourier_bands = 4;
  c.max_frequency = 8;
  c.pe_hidden_dims = {20};
  c.reg_hidden_dims = {16, 16};
  c.pc_range = {-51.2, -51.2, -5.0, 51.2, 51.2, 3.0};
  c.post_center_range = {-61.2, -61.2, -10.0, 61.2, 61.2, 10.0};
  c.max_num = 10;
  c.frames = frames;
  c.time_range = 3;
  c.feature_stride = 16;
  return c;
}

// An image graph's operators: He-scaled convolution and eSE fc weights, biases
// N(0, bias_scale^2), BatchNorm taken as already folded.
inline fp::ImageNetWeights random_image_weights(const ImageGraph& g, uint32_t seed, float bias_scale) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> n01(0.f, 1.f);
  fp::ImageNetWeights w;
  for (const ImageOp& op : g.ops) {
    const int cin = g.tensors[op.inputs[0]].c, cout = g.tensors[op.output].c;
    std::vector<float> weight, bias;
    if (op.kind == ImageOpKind::kConv || op.kind == ImageOpKind::kGate) {
      const int fan = cin * op.kernel * op.kernel;
      weight.resize(static_cast<size_t>(cout) * fan);
      for (float& v : weight) v = n01(rng) * std::sqrt(2.0f / fan);
      bias.resize(cout);
      for (float& v : bias) v = bias_scale * n01(rng);
    }
    w.weight.push_back(std::move(weight));
    w.bias.push_back(std::move(bias));
  }
  return w;
}

}  // namespace random_model
}  // namespace vedet
