#include "image_quant.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "kernels/gemm.h"
#include "vedet/error.h"
#include "vedet/quant/requant.h"

namespace vedet {

ImageRangeObserver::ImageRangeObserver(size_t tensors, bool histograms)
    : lo_(tensors, 0.0), hi_(tensors, 0.0), seen_(tensors, false), minmax_(tensors) {
  if (histograms) hist_.assign(tensors, quant::calib::Histogram(2048));
}

void ImageRangeObserver::observe(int t, const float* data, int64_t pixels, int c, int ld) {
  double lo = seen_[t] ? lo_[t] : INFINITY, hi = seen_[t] ? hi_[t] : -INFINITY;
  for (int64_t p = 0; p < pixels; ++p)
    for (int ch = 0; ch < c; ++ch) {
      const double v = data[p * ld + ch];
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  lo_[t] = lo;
  hi_[t] = hi;
  seen_[t] = true;
  if (hist_.empty()) return;
  for (int64_t p = 0; p < pixels; ++p) {
    minmax_[t].observe(data + p * ld, c);
    hist_[t].add(data + p * ld, c);
  }
}

double ImageRangeObserver::threshold(int t, quant::calib::Method method, double percent) const {
  if (hist_.empty() || method == quant::calib::Method::kMinMax)
    return std::max(std::abs(lo_[t]), std::abs(hi_[t]));
  return quant::calib::method_threshold(method, percent, minmax_[t], hist_[t]);
}

namespace {

int find(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

quant::QuantMultiplier multiplier(double s, const std::string& what) {
  quant::QuantMultiplier m;
  if (!quant::try_quantize_multiplier(s, &m)) throw Error("int8 image network: " + what + ": scale " + std::to_string(s) + " not representable");
  return m;
}

// w: rows of k values; per-row symmetric scale; returns the int8 values and the scales.
void quantize_rows(const std::vector<float>& w, int rows, int k, std::vector<int8_t>* q,
                   std::vector<double>* scale) {
  q->assign(w.size(), 0);
  scale->assign(rows, 1.0);
  for (int r = 0; r < rows; ++r) {
    double m = 0;
    for (int i = 0; i < k; ++i) m = std::max(m, std::abs(static_cast<double>(w[static_cast<size_t>(r) * k + i])));
    const double s = m > 0 ? m / quant::kWeightMax : 1.0;
    (*scale)[r] = s;
    for (int i = 0; i < k; ++i)
      (*q)[static_cast<size_t>(r) * k + i] = static_cast<int8_t>(
          quant::quantize_value(w[static_cast<size_t>(r) * k + i], s, 0, quant::kWeightMin, quant::kWeightMax));
  }
}

int32_t bias_value(double b, double s, int64_t fold, const std::string& what) {
  const int64_t v = quant::round_half_up(b / s) + fold;
  if (v < INT32_MIN / 2 || v > INT32_MAX / 2) throw Error("int8 image network: " + what + ": bias out of the int32 range");
  return static_cast<int32_t>(v);
}

}  // namespace

int8::ImageNetQuant quantize_image_net(const ImageGraph& g, const BackboneConfig& bb,
                                       const fp::ImageNetWeights& w,
                                       const ImageRangeObserver& ranges,
                                       quant::calib::Method method, double percent) {
  const int nt = static_cast<int>(g.tensors.size());
  int8::ImageNetQuant q;
  q.tensors.resize(nt);
  q.ops.resize(g.ops.size());
  q.rgb = bb.rgb;

  // The input: its range is known exactly from the normalisation.
  double in_max = 0;
  for (int c = 0; c < 3; ++c)
    in_max = std::max({in_max, std::abs((0 - bb.mean[c]) / bb.std[c]), std::abs((255 - bb.mean[c]) / bb.std[c])});
  const double s_in = in_max / 127.0;
  for (int c = 0; c < 3; ++c)
    for (int p = 0; p < 256; ++p)
      q.input_table[c][p] = static_cast<int8_t>(quant::quantize_value((p - bb.mean[c]) / bb.std[c], s_in, 0, -127, 127));

  // Tensors that must share a scale and zero point: a concatenation and its parts, a max pool's
  // input and output. Each group takes the union of its members' ranges.
  std::vector<int> parent(nt);
  std::iota(parent.begin(), parent.end(), 0);
  auto unite = [&](int a, int b) { parent[find(parent, a)] = find(parent, b); };
  for (const ImageOp& op : g.ops) {
    if (op.kind == ImageOpKind::kConcat)
      for (int t : op.inputs) unite(t, op.output);
    if (op.kind == ImageOpKind::kMaxPool) unite(op.inputs[0], op.output);
  }
  std::vector<double> lo(nt, INFINITY), hi(nt, -INFINITY), th(nt, 0.0);
  for (int t = 0; t < nt; ++t) {
    const int r = find(parent, t);
    lo[r] = std::min(lo[r], ranges.lo()[t]);
    hi[r] = std::max(hi[r], ranges.hi()[t]);
    th[r] = std::max(th[r], ranges.threshold(t, method, percent));
  }
  for (int t = 0; t < nt; ++t) {
    const int r = find(parent, t);
    if (!(lo[r] <= hi[r])) throw Error("int8 image network: " + g.tensors[t].name + " was never observed in calibration");
    int8::ImageTensorQuant& x = q.tensors[t];
    if (t == 0 || r == find(parent, 0)) {
      x.scale = s_in;
      x.zero_point = 0;
    } else if (lo[r] >= 0) {
      x.scale = std::max(th[r], 1e-8) / 255.0;
      x.zero_point = -128;
    } else {
      x.scale = std::max(th[r], 1e-8) / 127.0;
      x.zero_point = 0;
    }
  }

  for (size_t i = 0; i < g.ops.size(); ++i) {
    const ImageOp& op = g.ops[i];
    int8::ImageOpQuant& p = q.ops[i];
    const ImageTensor& xt = g.tensors[op.inputs[0]];
    const ImageTensor& yt = g.tensors[op.output];
    const int8::ImageTensorQuant& qx = q.tensors[op.inputs[0]];
    const int8::ImageTensorQuant& qy = q.tensors[op.output];
    const std::string& name = yt.name;
    if (op.kind == ImageOpKind::kConv) {
      const int kk = op.kernel * op.kernel, cin = xt.c, cout = yt.c, kd = kk * cin;
      // [cout][cin][ky][kx] -> [cout][ky][kx][cin], the im2col order.
      std::vector<float> wr(static_cast<size_t>(cout) * kd);
      for (int o = 0; o < cout; ++o)
        for (int c = 0; c < cin; ++c)
          for (int t = 0; t < kk; ++t)
            wr[(static_cast<size_t>(o) * kk + t) * cin + c] = w.weight[i][(static_cast<size_t>(o) * cin + c) * kk + t];
      std::vector<int8_t> wq;
      std::vector<double> sw;
      quantize_rows(wr, cout, kd, &wq, &sw);
      p.packed.assign(kernels::packed_weight_bytes(cout, kd), 0);
      kernels::pack_weights_s8(wq.data(), cout, kd, p.packed.data());
      p.bias.resize(cout);
      p.multiplier.resize(cout);
      for (int o = 0; o < cout; ++o) {
        int64_t sum = 0;
        for (int k = 0; k < kd; ++k) sum += wq[static_cast<size_t>(o) * kd + k];
        p.bias[o] = bias_value(w.bias[i][o], qx.scale * sw[o], -int64_t{qx.zero_point} * sum, name);
        p.multiplier[o] = multiplier(qx.scale * sw[o] / qy.scale, name);
      }
    } else if (op.kind == ImageOpKind::kGate) {
      // The mean keeps the input's scale and zero point (it lies in the input's range).
      const int c = xt.c;
      const double s_m = qx.scale;
      p.mean_zero_point = qx.zero_point;
      p.mean_multiplier = multiplier(1.0 / (static_cast<double>(xt.h) * xt.w), name + " mean");
      std::vector<int8_t> wq;
      std::vector<double> sw;
      quantize_rows(w.weight[i], c, c, &wq, &sw);
      p.packed.assign(kernels::packed_weight_bytes(c, c), 0);
      kernels::pack_weights_s8(wq.data(), c, c, p.packed.data());
      p.bias.resize(c);
      p.multiplier.resize(c);
      for (int o = 0; o < c; ++o) {
        int64_t sum = 0;
        for (int k = 0; k < c; ++k) sum += wq[static_cast<size_t>(o) * c + k];
        // g = relu6(u + 3) / 6 in 2^-14 steps: requant(acc + bias) with the +3 in the bias.
        p.bias[o] = bias_value(w.bias[i][o] + 3.0, s_m * sw[o], -int64_t{p.mean_zero_point} * sum, name);
        p.multiplier[o] = multiplier(s_m * sw[o] * (1 << int8::kGateBits) / 6.0, name + " gate");
      }
      p.out_multiplier = multiplier(qx.scale / ((1 << int8::kGateBits) * qy.scale), name);
    } else if (op.kind == ImageOpKind::kAdd || op.kind == ImageOpKind::kUpsampleAdd) {
      const double sa = q.tensors[op.inputs[0]].scale, sb = q.tensors[op.inputs[1]].scale;
      if (!quant::try_quantize_dual_multiplier(sa / qy.scale, sb / qy.scale, &p.dual))
        throw Error("int8 image network: " + name + ": scales not representable");
    }
  }
  return q;
}

}  // namespace vedet
