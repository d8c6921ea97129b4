// The decoder's weights in float32, as the float path reads them (PyTorch layouts:
// Linear weight is [out, in] row-major).
#pragma once
#include <vector>

namespace vedet {
namespace fp {

struct LinearW {
  int out = 0, in = 0;
  std::vector<float> w;  // out x in
  std::vector<float> b;  // out
};

struct LayerNormW {
  std::vector<float> gamma, beta;
};

struct AttentionW {
  LinearW in_proj;   // 3C x C: rows [0, C) query, [C, 2C) key, [2C, 3C) value
  LinearW out_proj;  // C x C
};

struct DecoderLayerW {
  AttentionW self_attn, cross_attn;
  LinearW ffn1, ffn2;
  LayerNormW norm_self, norm_cross, norm_ffn;
  LinearW cls;                 // head of this layer's output (shared tensors in released models)
  std::vector<LinearW> reg;    // box-regression MLP, ReLU between
};

struct FloatWeights {
  std::vector<LinearW> input_pe;   // token positional-encoding MLP, GELU between
  std::vector<LinearW> output_pe;  // query positional-encoding MLP, GELU between
  std::vector<float> query_points; // M x 3
  std::vector<DecoderLayerW> layers;
  LayerNormW post_norm;
};

}  // namespace fp
}  // namespace vedet
