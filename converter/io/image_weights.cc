#include <cmath>

#include "vedet/host/inputs.h"

namespace vedet {

namespace {

const HostTensor& get(const TensorMap& t, const std::string& path, const std::string& key,
                      const std::vector<int64_t>& shape, const std::string& what) {
  auto it = t.find(key);
  if (it == t.end())
    throw Error(path, "missing key '" + printable(key) + "' (" + what + ")");
  if (it->second.shape != shape)
    throw Error(path, "key '" + printable(key) + "' has shape " + shape_str(it->second.shape) +
                          ", the " + what + " needs " + shape_str(shape));
  return it->second;
}

}  // namespace

fp::ImageNetWeights image_net_weights(const TensorMap& t, const ImageGraph& g,
                                      const std::string& what, const std::string& path) {
  // Deformable convolutions (mmcv's DCN: a conv_offset beside the conv) are not run: refuse
  // the checkpoint by the key rather than silently running the plain convolution.
  for (const auto& kv : t)
    if (kv.first.rfind("img_backbone.", 0) == 0 &&
        (kv.first.find(".conv_offset.") != std::string::npos ||
         kv.first.find(".conv_offset_mask.") != std::string::npos))
      throw Error(path, "key '" + printable(kv.first) + "' is a deformable convolution's offset "
                        "(mmcv DCN), which vedet-rt does not run");
  fp::ImageNetWeights w;
  w.weight.resize(g.ops.size());
  w.bias.resize(g.ops.size());
  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    const int64_t cin = g.tensors[op.inputs[0]].c, cout = g.tensors[op.output].c;
    if (op.kind == ImageOpKind::kConv) {
      const HostTensor& wt = get(t, path, op.weight, {cout, cin, op.kernel, op.kernel}, what);
      std::vector<float> weight = wt.data;
      std::vector<float> bias(static_cast<size_t>(cout), 0.f);
      if (!op.bias.empty()) bias = get(t, path, op.bias, {cout}, what).data;
      if (!op.norm.empty()) {
        // Eval-mode BatchNorm2d folded into the convolution (in double, rounded once):
        // y = gamma (conv - mean) / sqrt(var + eps) + beta.
        const auto& gamma = get(t, path, op.norm + ".weight", {cout}, what).data;
        const auto& beta = get(t, path, op.norm + ".bias", {cout}, what).data;
        const auto& mean = get(t, path, op.norm + ".running_mean", {cout}, what).data;
        const auto& var = get(t, path, op.norm + ".running_var", {cout}, what).data;
        const size_t per_out = static_cast<size_t>(cin) * op.kernel * op.kernel;
        for (int64_t o = 0; o < cout; ++o) {
          if (!(var[o] >= 0) || !std::isfinite(var[o]))
            throw Error(path, "key '" + printable(op.norm) + ".running_var' has a negative or "
                              "non-finite variance at channel " + std::to_string(o));
          const double s = gamma[o] / std::sqrt(static_cast<double>(var[o]) + 1e-5);
          for (size_t j = 0; j < per_out; ++j)
            weight[o * per_out + j] = static_cast<float>(wt.data[o * per_out + j] * s);
          bias[o] = static_cast<float>((bias[o] - mean[o]) * s + beta[o]);
        }
      }
      for (float v : weight)
        if (!std::isfinite(v))
          throw Error(path, "key '" + printable(op.weight) + "' (with its norm) is not finite");
      w.weight[i] = std::move(weight);
      w.bias[i] = std::move(bias);
    } else if (op.kind == ImageOpKind::kGate) {
      w.weight[i] = get(t, path, op.weight, {cin, cin, 1, 1}, what).data;
      w.bias[i] = get(t, path, op.bias, {cin}, what).data;
    }
  }
  return w;
}

}  // namespace vedet
