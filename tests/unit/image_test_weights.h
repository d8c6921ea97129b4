// Random weights for an image graph's operators (the unit tests of the float and int8 image
// networks): He-scaled convolution and eSE fc weights, biases N(0, bias_scale^2), BatchNorm
// taken as already folded.
#pragma once
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "vedet/float/image_net.h"
#include "vedet/image_graph.h"

namespace vedet {
namespace test {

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

}  // namespace test
}  // namespace vedet
