// The converter: calibrates on the float path, quantises every tensor of the int8 decoder,
// plans the arena and writes the model file (docs/model-format.md, docs/quantization.md).
#include "vedet/host/convert.h"
#include "vedet/stage_names.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

#include "gptq.h"
#include "image_quant.h"
#include "int8/image_net_int8.h"
#include "vedet/host/float_job.h"
#include "kernels/elementwise.h"
#include "kernels/gemm.h"
#include "model_writer.h"
#include "vedet/float/decoder.h"
#include "vedet/geometry.h"
#include "vedet/host/checkpoint.h"
#include "vedet/host/inputs.h"
#include "vedet/int8/layout.h"
#include "vedet/plan.h"
#include "vedet/quant/calibration.h"
#include "vedet/quant/gelu_lut.h"
#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"
#include "vedet/thread_pool.h"

namespace vedet {

namespace {

namespace calib = quant::calib;
using Clock = std::chrono::steady_clock;

// ---- calibration ------------------------------------------------------------------------

struct Method {
  calib::Method kind = calib::Method::kPercentile;
  double percent = 99.99;
  std::string text;
};

Method parse_method(const std::string& s) {
  Method m;
  m.text = s;
  if (s == "minmax") {
    m.kind = calib::Method::kMinMax;
  } else if (s == "mse") {
    m.kind = calib::Method::kMse;
  } else if (s == "entropy") {
    m.kind = calib::Method::kEntropy;
  } else if (s == "percentile" || s.rfind("percentile:", 0) == 0) {
    m.kind = calib::Method::kPercentile;
    if (s.size() > 11) {
      char* end = nullptr;
      m.percent = std::strtod(s.c_str() + 11, &end);
      if (!end || *end || !(m.percent > 50 && m.percent <= 100))
        throw Error("--calib-method: percentile must be in (50, 100], got '" + s.substr(11) + "'");
    }
    m.text = "percentile:" + std::to_string(m.percent).substr(0, 6);
  } else {
    throw Error("--calib-method: expected minmax, percentile[:P], mse or entropy, got '" + s + "'");
  }
  return m;
}

// One tensor's calibration statistics: its exact range and one histogram, from which every
// method's threshold and the saturation summary are computed.
struct TensorStats {
  calib::Method method = calib::Method::kMse;
  double percent = 99.99;
  calib::MinMaxObserver minmax;
  calib::Histogram hist{2048};
  void observe(const float* v, size_t n) {
    minmax.observe(v, static_cast<int64_t>(n));
    hist.add(v, static_cast<int64_t>(n));
  }
  double threshold() const { return calib::method_threshold(method, percent, minmax, hist); }
};

// Layer 0's frame-independent tensors, kept by the calibration observer to be folded into
// constants.
const std::string l0_x0 = int8::layer_tensor(0, stage::kX0);
const std::string l0_cross_q = int8::layer_tensor(0, stage::kCrossQ);

class CalibrationObserver : public fp::TensorObserver {
 public:
  explicit CalibrationObserver(const Method& m) : method_(m) {}
  // Also accumulate the input Gram matrix (rows of k values) of this tensor (GPTQ rounding).
  void keep_gram(const std::string& name, int k) { grams_.emplace(name, InputGram(k)); }
  const InputGram* gram(const std::string& name) const {
    auto it = grams_.find(name);
    return it == grams_.end() || it->second.rows() == 0 ? nullptr : &it->second;
  }
  // Observations of `name` (rows of div.size() channels) are divided channel by channel first:
  // the smoothed token-side tensors are calibrated as they will be stored.
  void divide_channels(const std::string& name, std::vector<float> div) {
    divisors_[name] = std::move(div);
  }
  void observe(const std::string& name, const float* data, size_t n) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (auto d = divisors_.find(name); d != divisors_.end()) {
      const std::vector<float>& s = d->second;
      scaled_.resize(n);
      for (size_t i = 0; i < n; ++i) scaled_[i] = data[i] / s[i % s.size()];
      data = scaled_.data();
    }
    auto it = stats_.find(name);
    if (it == stats_.end()) {
      auto s = std::make_unique<TensorStats>();
      s->method = method_.kind;
      s->percent = method_.percent;
      it = stats_.emplace(name, std::move(s)).first;
    }
    TensorStats& s = *it->second;
    if (auto g = grams_.find(name); g != grams_.end()) g->second.add(data, n);
    s.observe(data, n);
    // Layer 0's self-attention and cross-attention query do not depend on the frame (the
    // query content starts as zeros): kept to be folded into constants.
    if ((name == l0_x0 || name == l0_cross_q) && !constants_.count(name))
      constants_[name].assign(data, data + n);
  }
  const std::vector<float>& constant(const std::string& name) const {
    auto it = constants_.find(name);
    if (it == constants_.end()) throw Error("calibration: no values for constant " + name);
    return it->second;
  }
  const TensorStats& get(const std::string& name) const {
    auto it = stats_.find(name);
    if (it == stats_.end()) throw Error("calibration: no statistics for tensor " + name);
    return *it->second;
  }

 private:
  Method method_;
  std::mutex mu_;
  std::map<std::string, std::unique_ptr<TensorStats>> stats_;
  std::map<std::string, std::vector<float>> constants_;
  std::map<std::string, InputGram> grams_;
  std::map<std::string, std::vector<float>> divisors_;
  std::vector<float> scaled_;
};

// Fraction of the histogram's |x| above t (bin resolution).
double fraction_above(const calib::Histogram& h, double t) {
  if (h.total() == 0 || h.range() == 0) return 0;
  const std::vector<double> c = h.magnitude_counts();
  const double w = h.bin_width();
  double above = 0;
  for (size_t i = 0; i < c.size(); ++i)
    if ((i + 0.5) * w > t) above += c[i];
  return above / static_cast<double>(h.total());
}

// ---- activation quantisation ------------------------------------------------------------

struct ActQ {
  double scale = 1;
  int32_t zp = 0;
  int bits = 8;
};

enum class Kind { kSymmetric, kRelu, kGelu, kResidual16, kRelu16, kQk13 };

constexpr double kGeluMin = -0.16997120747;  // min of the erf GELU, slightly rounded down
constexpr double kResidualHeadroom = 2.0;    // int16 residual sums: twice the calibrated range
constexpr double kQk13Headroom = 1.1;        // 13-bit attention operands

ActQ choose(const TensorStats& s, Kind kind, ActivationSummary* sum) {
  ActQ q;
  const double t = s.threshold();
  const double mx = std::max(std::fabs(s.minmax.min()), std::fabs(s.minmax.max()));
  sum->min = s.minmax.min();
  sum->max = s.minmax.max();
  switch (kind) {
    case Kind::kSymmetric:
      q.scale = t > 0 ? t / 127.0 : 1.0;
      sum->saturation = t > 0 ? fraction_above(s.hist, 127.5 * q.scale) : 0;
      break;
    case Kind::kRelu:  // non-negative: [0, t] over all 256 levels
      q.scale = t > 0 ? t / 255.0 : 1.0;
      q.zp = -128;
      sum->saturation = t > 0 ? fraction_above(s.hist, 255.5 * q.scale) : 0;
      break;
    case Kind::kGelu: {  // [gelu min, t]
      const double hi = std::max(t, 1e-3);
      q.scale = (hi - kGeluMin) / 255.0;
      q.zp = static_cast<int32_t>(-128 - quant::round_half_up(kGeluMin / q.scale));
      sum->saturation = fraction_above(s.hist, (127 - q.zp + 0.5) * q.scale);
      break;
    }
    case Kind::kQk13:  // 13-bit attention queries and keys in int16: +-4095
      q.bits = 13;
      q.scale = mx > 0 ? kQk13Headroom * mx / 4095.0 : 1.0;
      sum->saturation = 0;
      break;
    case Kind::kRelu16:  // non-negative int16: [0, headroom * max], zero point 0
    case Kind::kResidual16:
      q.bits = 16;
      q.scale = mx > 0 ? kResidualHeadroom * mx / 32767.0 : 1.0;
      sum->saturation = 0;
      break;
  }
  sum->bits = q.bits;
  sum->scale = q.scale;
  sum->zero_point = q.zp;
  return q;
}

// Quantisation of a constant table from its own values (the calibration method applies).
ActQ choose_table(const std::vector<float>& v, const Method& m, ActivationSummary* sum) {
  TensorStats s;
  s.method = m.kind;
  s.percent = m.percent;
  s.observe(v.data(), v.size());
  return choose(s, Kind::kSymmetric, sum);
}

std::vector<int8_t> quantize_values(const std::vector<float>& v, const ActQ& q) {
  std::vector<int8_t> out(v.size());
  for (size_t i = 0; i < v.size(); ++i)
    out[i] = static_cast<int8_t>(quant::quantize_value(v[i], q.scale, q.zp, -128, 127));
  return out;
}

// ---- weights ------------------------------------------------------------------------------

struct QuantLinear {
  int n = 0, k = 0;
  int bits = 8;                 // 8: int8 in [-127, 127]; 16: int16 in [-2047, 2047]
  std::vector<int16_t> w;       // n x k row-major
  std::vector<double> w_scale;  // per output channel
  std::vector<float> bias;      // float bias (n)
};

int32_t weight_qmax(int bits) { return bits == 16 ? kernels::kWeight16Max : quant::kWeightMax; }

// Symmetric per output channel, [-qmax, qmax] (127, or 2047 for int16 weights); the row's scale
// is max|w| * range / qmax (range > 1 leaves headroom, see concat_key).
QuantLinear quantize_linear(const fp::LinearW& lw, int row0, int rows, int bits = 8,
                            double range = 1.0) {
  QuantLinear q;
  q.bits = bits;
  const int32_t qmax = weight_qmax(bits);
  q.n = rows;
  q.k = lw.in;
  q.w.resize(static_cast<size_t>(rows) * lw.in);
  q.w_scale.resize(rows);
  q.bias.assign(lw.b.begin() + row0, lw.b.begin() + row0 + rows);
  for (int o = 0; o < rows; ++o) {
    const float* wr = &lw.w[static_cast<size_t>(row0 + o) * lw.in];
    double mx = 0;
    for (int i = 0; i < lw.in; ++i) mx = std::max(mx, static_cast<double>(std::fabs(wr[i])));
    const double s = mx > 0 ? mx * range / qmax : 1.0;
    q.w_scale[o] = s;
    for (int i = 0; i < lw.in; ++i)
      q.w[static_cast<size_t>(o) * lw.in + i] =
          static_cast<int16_t>(quant::quantize_value(wr[i], s, 0, -qmax, qmax));
  }
  return q;
}

// GPTQ rounding of q (already holding the per-row scales) against the inputs' Gram matrix.
void apply_gptq(const fp::LinearW& lw, int row0, const InputGram* gram, ThreadPool* pool,
                QuantLinear* q) {
  if (!gram) return;
  std::vector<int16_t> r;
  if (gptq_round(&lw.w[static_cast<size_t>(row0) * lw.in], q->n, q->k, q->w_scale, *gram, 0.01,
                 weight_qmax(q->bits), &r, pool))
    q->w = std::move(r);
}

// The cross-attention key with int16 (12-bit) token weights, as one linear over the row
// [X | P] (K = 2C): acc = sum_i X_i A_oi + sum_i P_i B_oi must be in one unit s_acc[o] =
// s_x sa[o] = s_p sb[o], so A = W / sa and B = W / sb with sb = sa s_x / s_p; sa is the
// smallest per-channel scale that keeps both halves within +-2047 (the input with the larger
// scale gets the full 12 bits, the other loses log2 of the scale ratio). Returned with
// w_scale = sa, so that the plain linear writer (input scale s_x) gives bias and multipliers.
// GPTQ (when gram is given) rounds the feature half against the features' Gram matrix.
QuantLinear concat_key(const fp::LinearW& lw, int row0, int n, const ActQ& x, const ActQ& p,
                       const InputGram* gram, ThreadPool* pool) {
  const int k = lw.in;
  const double ratio = p.scale / x.scale;
  const int32_t qmax = kernels::kWeight16Max;
  QuantLinear a = quantize_linear(lw, row0, n, 16, std::max(1.0, ratio));  // the feature half
  apply_gptq(lw, row0, gram, pool, &a);
  QuantLinear c = a;
  c.k = 2 * k;
  c.w.assign(static_cast<size_t>(n) * 2 * k, 0);
  for (int o = 0; o < n; ++o) {
    const float* wr = &lw.w[static_cast<size_t>(row0 + o) * lw.in];
    const double sb = a.w_scale[o] / ratio;
    for (int i = 0; i < k; ++i) {
      c.w[static_cast<size_t>(o) * 2 * k + i] = a.w[static_cast<size_t>(o) * k + i];
      c.w[static_cast<size_t>(o) * 2 * k + k + i] =
          static_cast<int16_t>(quant::quantize_value(wr[i], sb, 0, -qmax, qmax));
    }
  }
  return c;
}

// Columns cols of a quantised linear (same per-channel scales).
QuantLinear select_columns(const QuantLinear& q, const std::vector<int>& cols) {
  QuantLinear r;
  r.n = q.n;
  r.bits = q.bits;
  r.k = static_cast<int>(cols.size());
  r.w_scale = q.w_scale;
  r.bias = q.bias;
  r.w.resize(static_cast<size_t>(r.n) * r.k);
  for (int o = 0; o < r.n; ++o)
    for (int i = 0; i < r.k; ++i)
      r.w[static_cast<size_t>(o) * r.k + i] = q.w[static_cast<size_t>(o) * q.k + cols[i]];
  return r;
}

int32_t checked_bias(double v, const std::string& name) {
  const int64_t b = quant::round_half_up(v);
  if (b <= -(int64_t(1) << 30) || b >= (int64_t(1) << 30))
    throw Error("quantisation: the bias of " + name + " does not fit the int32 accumulator (" +
                std::to_string(v) + " steps); the input scale is too small for this bias");
  return static_cast<int32_t>(b);
}

quant::QuantMultiplier checked_multiplier(double s, const std::string& name) {
  quant::QuantMultiplier m;
  if (!quant::try_quantize_multiplier(s, &m))
    throw Error("quantisation: requantisation scale " + std::to_string(s) + " of " + name +
                " is out of range");
  return m;
}

quant::DualMultiplier checked_dual(double sa, double sb, const std::string& name) {
  quant::DualMultiplier m;
  if (!quant::try_quantize_dual_multiplier(sa, sb, &m))
    throw Error("quantisation: requantisation scales of " + name + " are out of range");
  return m;
}

// ---- the writer's tensor list -------------------------------------------------------------

class Tensors {
 public:
  explicit Tensors(ModelWriter& w) : w_(w) {}

  void packed_weights(const std::string& name, const QuantLinear& q) {
    if (q.bits == 16) {
      int16_weights.push_back(name);
      std::vector<uint8_t> bytes(sizeof(int16_t) * kernels::packed_weight16_elems(q.n, q.k));
      kernels::pack_weights_s16(q.w.data(), q.n, q.k, reinterpret_cast<int16_t*>(bytes.data()));
      weight_bytes += bytes.size();
      w_.add_tensor(name, fb::DType::Int16, {q.n, q.k}, std::move(bytes));
      return;
    }
    const std::vector<int8_t> w8(q.w.begin(), q.w.end());
    std::vector<uint8_t> bytes(kernels::packed_weight_bytes(q.n, q.k));
    kernels::pack_weights_s8(w8.data(), q.n, q.k, reinterpret_cast<int8_t*>(bytes.data()));
    w_.add_tensor(name, fb::DType::Int8, {q.n, q.k}, std::move(bytes));
    weight_bytes += kernels::packed_weight_bytes(q.n, q.k);
  }
  template <class T>
  void values(const std::string& name, fb::DType dt, std::vector<int64_t> shape,
              const std::vector<T>& v, bool is_weight = false) {
    std::vector<uint8_t> bytes(v.size() * sizeof(T));
    if (!v.empty()) std::memcpy(bytes.data(), v.data(), bytes.size());
    (is_weight ? weight_bytes : table_bytes) += bytes.size();
    w_.add_tensor(name, dt, std::move(shape), std::move(bytes));
  }

  // Plain linear: int8 out = requant(W a + bias), input zero point folded into the bias.
  void linear(const std::string& name, const QuantLinear& q, const ActQ& in, const ActQ& out,
              bool relu) {
    packed_weights(name + constant::kWeights, q);
    std::vector<int32_t> bias(q.n), mult(2 * static_cast<size_t>(q.n));
    for (int o = 0; o < q.n; ++o) {
      int64_t wsum = 0;
      for (int i = 0; i < q.k; ++i) wsum += q.w[static_cast<size_t>(o) * q.k + i];
      const double acc_scale = in.scale * q.w_scale[o];
      bias[o] = checked_bias(q.bias[o] / acc_scale - static_cast<double>(in.zp) * wsum, name);
      const quant::QuantMultiplier m = checked_multiplier(acc_scale / out.scale, name);
      mult[2 * o] = m.multiplier();
      mult[2 * o + 1] = m.shift();
    }
    values(name + constant::kBias, fb::DType::Int32, {q.n}, bias, true);
    values(name + constant::kMultipliers, fb::DType::Int32, {q.n, 2}, mult, true);
    const int32_t omin = out.bits == 16 ? -32768 : (out.bits == 13 ? -4095 : -128);
    const int32_t omax = out.bits == 16 ? 32767 : (out.bits == 13 ? 4095 : 127);
    const int32_t lo = relu ? std::max(out.zp, omin) : omin;
    values(name + constant::kOutput, fb::DType::Int32, {3}, std::vector<int32_t>{out.zp, lo, omax}, true);
  }

  // Linear whose int32 accumulator leaves the integer domain (class logits, box code):
  // value = (acc + b) * scale[o].
  void linear_acc(const std::string& name, const QuantLinear& q, const ActQ& in) {
    packed_weights(name + constant::kWeights, q);
    std::vector<int32_t> bias(q.n);
    std::vector<float> scale(q.n);
    for (int o = 0; o < q.n; ++o) {
      int64_t wsum = 0;
      for (int i = 0; i < q.k; ++i) wsum += q.w[static_cast<size_t>(o) * q.k + i];
      const double acc_scale = in.scale * q.w_scale[o];
      bias[o] = checked_bias(q.bias[o] / acc_scale - static_cast<double>(in.zp) * wsum, name);
      scale[o] = static_cast<float>(acc_scale);
    }
    values(name + constant::kBias, fb::DType::Int32, {q.n}, bias, true);
    values(name + constant::kScale, fb::DType::Float32, {q.n}, scale, true);
  }

  // Dual linear W a + W b (symmetric inputs), bias in a's accumulator units. Multipliers are
  // written for each (name suffix, scale of b) given (the cross-attention key has one per frame).
  void dual_linear(const std::string& name, const QuantLinear& q, const ActQ& a,
                   const std::vector<std::pair<std::string, ActQ>>& bs, const ActQ& out) {
    packed_weights(name + constant::kWeights, q);
    std::vector<int32_t> bias(q.n);
    for (int o = 0; o < q.n; ++o)
      bias[o] = checked_bias(q.bias[o] / (a.scale * q.w_scale[o]), name);
    values(name + constant::kBias, fb::DType::Int32, {q.n}, bias, true);
    for (const auto& [suffix, b] : bs) {
      std::vector<int32_t> mult(3 * static_cast<size_t>(q.n));
      for (int o = 0; o < q.n; ++o) {
        const quant::DualMultiplier m = checked_dual(a.scale * q.w_scale[o] / out.scale,
                                                     b.scale * q.w_scale[o] / out.scale, name);
        mult[3 * o] = m.ma;
        mult[3 * o + 1] = m.mb;
        mult[3 * o + 2] = m.n;
      }
      values(name + suffix, fb::DType::Int32, {q.n, 3}, mult, true);
    }
    const int32_t lo = out.bits == 13 ? -4095 : -128, hi = out.bits == 13 ? 4095 : 127;
    values(name + constant::kOutput, fb::DType::Int32, {3}, std::vector<int32_t>{out.zp, lo, hi}, true);
  }

  void layernorm(const std::string& name, const fp::LayerNormW& ln, const ActQ& in,
                 const ActQ& out) {
    quant::LayerNormQuantized q;
    if (!quant::prepare_layernorm(ln.gamma.data(), ln.beta.data(),
                                  static_cast<int32_t>(ln.gamma.size()), in.scale, out.scale,
                                  out.zp, in.bits, 1e-5, &q))
      throw Error("quantisation: LayerNorm " + name + " parameters are out of range");
    values(name + constant::kGamma, fb::DType::Int32, {q.channels}, q.gamma, true);
    values(name + constant::kBeta, fb::DType::Int32, {q.channels}, q.beta, true);
    values(name + constant::kEpsilon, fb::DType::Int64, {1}, std::vector<int64_t>{q.eps_term}, true);
    values(name + constant::kLayerNormParams, fb::DType::Int32, {3},
           std::vector<int32_t>{q.input_bits, q.gamma_shift, q.out_zero_point}, true);
  }

  void add(const std::string& name, const ActQ& a, const ActQ& b, const ActQ& out) {
    const quant::DualMultiplier m = checked_dual(a.scale / out.scale, b.scale / out.scale, name);
    values(name, fb::DType::Int32, {6},
           std::vector<int32_t>{m.ma, m.mb, m.n, a.zp, b.zp, out.zp}, true);
  }

  void softmax(const std::string& name, const ActQ& q, const ActQ& k, const ActQ& v,
               const ActQ& out, int head_dim, int prob_one, int64_t keys) {
    quant::SoftmaxParams sp;
    const double score_scale = q.scale * k.scale / std::sqrt(static_cast<double>(head_dim));
    if (!quant::prepare_softmax(score_scale, prob_one, &sp)) {
      // The integer softmax takes 2^-26 <= s log2(e) < 16 (quant/include/vedet/quant/softmax.h).
      const double lo = 0x1p-26 / 1.4426950408889634, hi = 16.0 / 1.4426950408889634;
      char buf[160];
      std::snprintf(buf, sizeof buf, " (s_q s_k / sqrt(head_dim) = %.3g) is %s [%.3g, %.3g)%s",
                    score_scale, score_scale < lo ? "below" : "outside", lo, hi,
                    score_scale < lo ? ": its attention scores are all near zero (an untrained model?)"
                                     : "");
      throw Error("quantisation: the score scale of " + name + buf);
    }
    quant::QuantMultiplier base;
    if (!quant::prepare_softmax_output(v.scale, out.scale, &base))
      throw Error("quantisation: the output scale of " + name + " is out of range");
    if (std::ldexp(quant::multiplier_to_double(base), 32) < static_cast<double>(keys) * prob_one)
      throw Error("quantisation: the output scale of " + name + " is too coarse for " +
                  std::to_string(keys) + " keys");
    values(name, fb::DType::Int32, {6},
           std::vector<int32_t>{sp.to_exp2.multiplier(), sp.to_exp2.shift(), sp.prob_one,
                                base.multiplier(), base.shift(), out.zp},
           true);
  }

  void lut(const std::string& name, const ActQ& in, const ActQ& out) {
    quant::Int8Lut l;
    if (!quant::build_gelu_lut(in.scale, in.zp, out.scale, out.zp, &l))
      throw Error("quantisation: GELU table " + name + " is out of range");
    std::vector<int8_t> t(l.table, l.table + 256);
    values(name, fb::DType::Int8, {256}, t, true);
  }

  uint64_t weight_bytes = 0, table_bytes = 0;
  std::vector<std::string> int16_weights;  // names of the int16 (12-bit) weight tensors

 private:
  ModelWriter& w_;
};

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

ConvertSummary convert_model(const ConvertOptions& opt) {
  const auto t_start = Clock::now();
  auto progress = [&](const std::string& s) {
    if (opt.progress) opt.progress(s);
  };
  const Method method = parse_method(opt.method);
  const Method image_method = parse_method(opt.image_method);
  const bool from_images = !opt.calib_images.empty();
  if (from_images && (!opt.calib.empty() || !opt.calib_prev.empty()))
    throw Error("--calib-images and --calib: calibrate on images or on features, not both");
  if (opt.calib.empty() && !from_images)
    throw Error("--calib: at least one calibration frame is needed (features, or --calib-images)");
  const ModelConfig cfg = load_config(opt.config);
  const Rig rig = load_rig(opt.rig);
  if (std::string e = validate_rig(rig, cfg.feature_stride); !e.empty()) throw Error(opt.rig, e);
  const bool two = cfg.frames == 2;
  const size_t ncalib = from_images ? opt.calib_images.size() : opt.calib.size();
  const size_t nprev = from_images ? opt.calib_prev_images.size() : opt.calib_prev.size();
  const char* cur_flag = from_images ? "--calib-images" : "--calib";
  const char* prev_flag = from_images ? "--calib-prev-images" : "--calib-prev";
  if (two && (nprev != ncalib || opt.calib_motion.size() != ncalib))
    throw Error(opt.config, std::string("a 2-frame model needs one ") + prev_flag + " and one --calib-motion per " +
                            cur_flag + " frame (got " + std::to_string(ncalib) + ", " +
                            std::to_string(nprev) + ", " +
                            std::to_string(opt.calib_motion.size()) + ")");
  if (!two && (nprev != 0 || !opt.calib_motion.empty()))
    throw Error(opt.config, std::string("a single-frame model takes no ") + prev_flag + " or --calib-motion");

  const ImageLayout layout = image_layout(rig, cfg.feature_stride);
  const int cams = static_cast<int>(rig.cameras.size());
  const std::vector<unsigned char> mask = padding_mask(layout);
  std::vector<int32_t> valid;
  for (int i = 0; i < layout.tokens_per_camera(); ++i)
    if (!mask[i]) valid.push_back(i);
  const int32_t nvalid = static_cast<int32_t>(valid.size());
  for (const std::string& g : opt.int16)
    if (g != "query-weights" && g != "box-hidden" && g != "token-weights" && g != "head-weights")
      throw Error("--int16: unknown tensor group '" + g +
                  "' (known: box-hidden, query-weights, token-weights, head-weights, none)");
  auto int16_group = [&](const char* g) {
    return std::find(opt.int16.begin(), opt.int16.end(), g) != opt.int16.end();
  };
  if (opt.qk_bits != 8 && opt.qk_bits != 13)
    throw Error("--qk-bits: expected 8 or 13, got " + std::to_string(opt.qk_bits));
  const int reg_bits = int16_group("box-hidden") ? 16 : 8;
  const int token_bits = int16_group("token-weights") ? 16 : 8;
  const int8::DecoderDims d = [&] {
    int8::DecoderDims dd =
        int8::decoder_dims(cfg, cams, layout, nvalid, opt.qk_bits, reg_bits, token_bits);
    dd.smoothing = opt.smooth_alpha > 0;
    return dd;
  }();
  const Kind qk_kind = opt.qk_bits == 8 ? Kind::kSymmetric : Kind::kQk13;
  const int C = d.C, M = d.M, L = d.L;

  progress("reading " + opt.checkpoint);
  const TensorMap tensors = read_checkpoint(opt.checkpoint);
  const fp::FloatWeights w = decoder_weights(tensors, cfg, opt.checkpoint);

  // ---- the calibration frames' features: read, or made from images by the float backbone ----
  // (whose every tensor's range is observed on the way: the image network's calibration)
  std::vector<std::vector<float>> cur_features(ncalib), prev_features(two ? ncalib : 0);
  uint64_t data_hash = int8::kFnvOffset;
  std::unique_ptr<ImageNetParts> image_parts;
  std::unique_ptr<ImageRangeObserver> image_ranges;
  if (from_images) {
    image_parts.reset(new ImageNetParts(
        image_net_parts(tensors, cfg, rig, opt.config, opt.rig, opt.checkpoint)));
    image_ranges.reset(new ImageRangeObserver(image_parts->graph.tensors.size(),
                                              image_method.kind != calib::Method::kMinMax));
    fp::FloatOptions io;
    io.threads = opt.threads;
    fp::FloatImageNet net(cfg.backbone, image_parts->graph, image_parts->weights, layout.input_h,
                          layout.input_w, io);
    const size_t per_frame = static_cast<size_t>(cams) * C * layout.feat_h * layout.feat_w;
    auto features_of = [&](const CalibrationImages& f, std::vector<float>* out) {
      if (f.bgr.size() != static_cast<size_t>(cams))
        throw Error(f.name, std::to_string(f.bgr.size()) + " camera images, the rig has " +
                                std::to_string(cams));
      std::vector<fp::CameraImage> images;
      for (const std::vector<uint8_t>& img : f.bgr) {
        if (img.size() != static_cast<size_t>(layout.input_h) * layout.input_w * 3)
          throw Error(f.name, "a camera image is not the network input size");
        images.push_back({img.data(), layout.input_h, layout.input_w, 3LL * layout.input_w});
        data_hash = int8::fnv1a(data_hash, img.data(), img.size());
      }
      out->resize(per_frame);
      net.run(images, out->data(), image_ranges.get());
    };
    for (size_t f = 0; f < ncalib; ++f) {
      const auto t0 = Clock::now();
      features_of(opt.calib_images[f], &cur_features[f]);
      if (two) features_of(opt.calib_prev_images[f], &prev_features[f]);
      char line[160];
      std::snprintf(line, sizeof line, "backbone and neck: calibration frame %zu/%zu (%.1f s)", f + 1,
                    ncalib, seconds_since(t0));
      progress(line);
    }
  } else {
    for (size_t f = 0; f < ncalib; ++f) {
      NpyArray feat = load_npy(opt.calib[f]);
      check_features(opt.calib[f], feat, cams, C, layout.feat_h, layout.feat_w);
      data_hash = int8::fnv1a(data_hash, feat.data.data(), feat.data.size() * sizeof(float));
      cur_features[f] = std::move(feat.data);
      if (two) {
        NpyArray prev = load_npy(opt.calib_prev[f]);
        check_features(opt.calib_prev[f], prev, cams, C, layout.feat_h, layout.feat_w);
        data_hash = int8::fnv1a(data_hash, prev.data.data(), prev.data.size() * sizeof(float));
        prev_features[f] = std::move(prev.data);
      }
    }
  }
  auto frame_name = [&](size_t f) {
    return from_images ? opt.calib_images[f].name : opt.calib[f];
  };

  // ---- calibration on the float path ----
  CalibrationObserver observer(method);
  const bool gptq = opt.weight_rounding == "gptq";
  if (!gptq && opt.weight_rounding != "nearest")
    throw Error("--weight-rounding: expected nearest or gptq, got '" + opt.weight_rounding + "'");
  if (gptq) {
    observer.keep_gram(stage::kFeatures, C);
    observer.keep_gram(stage::kTokensXp, C);
    for (int l = 0; l < L; ++l) {
      auto n = [&](const std::string& what) { return int8::layer_tensor(l, what.c_str()); };
      for (const char* what : {stage::kSelfQin, stage::kSelfAtt, stage::kCrossQin, stage::kCrossAtt, stage::kX1, stage::kX2, stage::kLayerOut})
        observer.keep_gram(n(what), C);
      observer.keep_gram(n(stage::kFfnHidden), cfg.ffn_dims);
      for (size_t i = 0; i < cfg.reg_hidden_dims.size(); ++i)
        observer.keep_gram(n(stage::kRegHidden + std::to_string(i)), cfg.reg_hidden_dims[i]);
    }
  }
  // ---- token-side smoothing factors (before calibration: the smoothed tensors are calibrated) ----
  const bool smooth = opt.smooth_alpha > 0;
  if (smooth && !(opt.smooth_alpha < 1))
    throw Error("--smooth: alpha must be in (0, 1), got " + std::to_string(opt.smooth_alpha));
  std::vector<float> smooth_s;
  if (smooth) {
    progress("smoothing: per-channel ranges of the calibration features");
    std::vector<double> xmax(C, 0.0), wmax(C, 0.0);
    std::vector<const std::vector<float>*> frames;
    for (const auto& f : cur_features) frames.push_back(&f);
    for (const auto& f : prev_features) frames.push_back(&f);
    for (const std::vector<float>* feat : frames) {
      const size_t cells = static_cast<size_t>(layout.feat_h) * layout.feat_w;
      for (int cam = 0; cam < cams; ++cam)
        for (int c = 0; c < C; ++c) {
          const float* plane = feat->data() + (static_cast<size_t>(cam) * C + c) * cells;
          for (int32_t cell : valid)
            xmax[c] = std::max(xmax[c], static_cast<double>(std::fabs(plane[cell])));
        }
    }
    for (const fp::DecoderLayerW& dl : w.layers)
      for (int o = C; o < 3 * C; ++o)
        for (int c = 0; c < C; ++c)
          wmax[c] = std::max(wmax[c], static_cast<double>(std::fabs(
                                          dl.cross_attn.in_proj.w[static_cast<size_t>(o) * C + c])));
    smooth_s.resize(C);
    for (int c = 0; c < C; ++c) {
      const double s = xmax[c] > 0 && wmax[c] > 0
                           ? std::pow(xmax[c], opt.smooth_alpha) / std::pow(wmax[c], 1 - opt.smooth_alpha)
                           : 1.0;
      smooth_s[c] = static_cast<float>(std::min(1e4, std::max(1e-4, s)));
    }
    for (const char* name : {stage::kFeatures, stage::kTokensXp, stage::kKeyPosPast})
      observer.divide_channels(name, smooth_s);
  }

  fp::FloatOptions fo;
  fo.threads = opt.threads;
  fo.observer = &observer;
  fp::FloatDecoder dec(cfg, rig, w, fo);
  fp::FrameOutput first;
  const int nframes = static_cast<int>(ncalib);
  for (int f = 0; f < nframes; ++f) {
    const auto t0 = Clock::now();
    fp::FrameInput in;
    in.features = cur_features[f].data();
    Motion motion;
    if (two) {
      motion = load_motion(opt.calib_motion[f], rig);
      in.prev_features = prev_features[f].data();
      in.past_cam2lidar = motion.past_cam2lidar;
      in.mean_dt = motion.mean_dt();
    }
    fp::FrameOutput out;
    try {
      dec.run(in, out);
    } catch (const Error& e) {
      throw Error(frame_name(f), e.what());
    }
    if (f == 0) first = std::move(out);
    char line[160];
    std::snprintf(line, sizeof line, "calibrating: frame %d/%d (%.1f s)", f + 1, nframes,
                  seconds_since(t0));
    progress(line);
  }

  // ---- activation scales ----
  ConvertSummary summary;
  summary.frames = nframes;
  summary.method = method.text;
  std::map<std::string, ActQ> act;
  auto add_act = [&](const std::string& name, const ActQ& q, const ActivationSummary& s) {
    act[name] = q;
    ActivationSummary a = s;
    a.name = name;
    summary.activations.push_back(a);
    if (q.bits != 8) summary.int16_tensors.push_back(name);
  };
  auto from_stats_as = [&](const std::string& stats, const std::string& name, Kind kind) {
    ActivationSummary s;
    const ActQ q = choose(observer.get(stats), kind, &s);
    add_act(name, q, s);
    return q;
  };
  auto from_stats = [&](const std::string& name, Kind kind) {
    return from_stats_as(name, name, kind);
  };


  // Constant tables: the current frame's token encoding (unpadded tokens) and the queries'.
  std::vector<float> kp_cur(static_cast<size_t>(d.tokens_per_frame()) * C);
  for (int cam = 0; cam < cams; ++cam)
    for (int i = 0; i < nvalid; ++i)
      std::copy_n(&first.key_pos[(static_cast<size_t>(cam) * d.cells + valid[i]) * C], C,
                  &kp_cur[(static_cast<size_t>(cam) * nvalid + i) * C]);
  if (smooth)
    for (size_t i = 0; i < kp_cur.size(); ++i) kp_cur[i] /= smooth_s[i % C];
  ActivationSummary ts;
  const ActQ q_kpc = choose_table(kp_cur, method, &ts);
  add_act(stage::kKeyPosCur, q_kpc, ts);
  // The query side is int16: the table is quantised by its exact range.
  ActQ q_qp;
  {
    double mx = 0;
    for (float v : first.query_pos) mx = std::max(mx, static_cast<double>(std::fabs(v)));
    q_qp = ActQ{mx > 0 ? mx / 32767.0 : 1.0, 0, 16};
    ActivationSummary qs;
    qs.bits = 16;
    qs.scale = q_qp.scale;
    qs.min = *std::min_element(first.query_pos.begin(), first.query_pos.end());
    qs.max = *std::max_element(first.query_pos.begin(), first.query_pos.end());
    add_act(stage::kQueryPos, q_qp, qs);
  }

  const ActQ q_feat = from_stats(stage::kFeatures, Kind::kSymmetric);
  ActQ q_kpp;
  std::vector<ActQ> q_pe_pre, q_pe_h;
  if (two) {
    for (size_t i = 0; i < cfg.pe_hidden_dims.size(); ++i) {
      q_pe_pre.push_back(from_stats(stage::kPePre + std::to_string(i), Kind::kSymmetric));
      q_pe_h.push_back(from_stats(stage::kPeHidden + std::to_string(i), Kind::kGelu));
    }
    q_kpp = from_stats(stage::kKeyPosPast, Kind::kSymmetric);
  }

  ModelWriter writer;
  Tensors t(writer);

  // ---- rig tables and the run-time positional encoding of the past frame ----
  {
    std::vector<int8_t> sin_table(kernels::kSinTableSize);
    for (int i = 0; i < kernels::kSinTableSize; ++i)
      sin_table[i] = static_cast<int8_t>(quant::round_half_up(
          127.0 * std::sin(2.0 * M_PI * i / kernels::kSinTableSize)));
    t.values(constant::kValidCells, fb::DType::Int32, {nvalid}, valid);
    if (smooth) t.values(constant::kTokenSmooth, fb::DType::Float32, {C}, smooth_s);
    t.values(stage::kKeyPosCur, fb::DType::Int8, {d.tokens_per_frame(), C},
             quantize_values(kp_cur, q_kpc));
    {
      std::vector<int16_t> qp(first.query_pos.size());
      for (size_t i = 0; i < qp.size(); ++i)
        qp[i] = static_cast<int16_t>(
            quant::quantize_value(first.query_pos[i], q_qp.scale, 0, -32768, 32767));
      t.values(stage::kQueryPos, fb::DType::Int16, {M, C}, qp);
    }
    t.values(constant::kQueryPoints, fb::DType::Float32, {M, 3}, w.query_points);
    if (two) {
      const ActQ q_fourier{1.0 / 127.0, 0, 8};
      std::vector<int64_t> freq(d.bands);
      for (int b = 0; b < d.bands; ++b)
        freq[b] = quant::round_half_up(std::ldexp(
            fourier_frequency(b, d.bands, cfg.max_frequency), kernels::kFourierFreqFracBits));
      t.values(constant::kPeFreq, fb::DType::Int64, {d.bands}, freq);
      t.values(constant::kPeSin, fb::DType::Int8, {kernels::kSinTableSize}, sin_table);
      // Unit viewing directions of every unpadded cell in camera coordinates, Q.30.
      std::vector<int32_t> dirs(static_cast<size_t>(cams) * nvalid * 3);
      const Mat3 identity{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
      for (int cam = 0; cam < cams; ++cam) {
        const Mat3 kinv = mat3_inverse(intrinsics_as_used(rig.cameras[cam].intrinsic, layout));
        for (int i = 0; i < nvalid; ++i) {
          const Vec3 r = cell_ray(kinv, identity, layout, valid[i] / layout.feat_w,
                                  valid[i] % layout.feat_w);
          for (int j = 0; j < 3; ++j)
            dirs[(static_cast<size_t>(cam) * nvalid + i) * 3 + j] = static_cast<int32_t>(
                quant::round_half_up(std::ldexp(r[j], kernels::kGeomFracBits)));
        }
      }
      t.values(constant::kPeDirs, fb::DType::Int32, {cams, nvalid, 3}, dirs);

      // First layer, split into the per-camera columns (centre, quaternion) and the per-token
      // ray columns, with one per-channel scale over the whole row.
      const QuantLinear w1 = quantize_linear(w.input_pe[0], 0, w.input_pe[0].out);
      const int g = ModelConfig::kGeomDims, gc = ModelConfig::kCameraGeomDims;
      std::vector<int> cam_cols, ray_cols;
      for (int half = 0; half < 2; ++half) {
        for (int j = 0; j < gc; ++j)
          for (int b = 0; b < d.bands; ++b) cam_cols.push_back(half * g * d.bands + j * d.bands + b);
      }
      for (int half = 0; half < 2; ++half)
        for (int j = gc; j < g; ++j)
          for (int b = 0; b < d.bands; ++b) ray_cols.push_back(half * g * d.bands + j * d.bands + b);
      t.packed_weights(constant::kPeCameraWeights, select_columns(w1, cam_cols));
      const QuantLinear w1r = select_columns(w1, ray_cols);
      t.linear(constant::kPeLinear + std::string("0"), w1r, q_fourier, q_pe_pre[0], false);  // .w = the ray columns
      t.lut(constant::kPeGelu + std::string("0"), q_pe_pre[0], q_pe_h[0]);
      for (size_t i = 1; i < w.input_pe.size(); ++i) {
        const bool last = i + 1 == w.input_pe.size();
        fp::LinearW li = w.input_pe[i];
        if (last && smooth)  // the past frame's P, stored divided by s like the table
          for (int o = 0; o < li.out; ++o) {
            for (int j = 0; j < li.in; ++j) li.w[static_cast<size_t>(o) * li.in + j] /= smooth_s[o];
            li.b[o] /= smooth_s[o];
          }
        const QuantLinear qi = quantize_linear(li, 0, li.out);
        t.linear(constant::kPeLinear + std::to_string(i), qi, q_pe_h[i - 1], last ? q_kpp : q_pe_pre[i],
                 false);
        if (!last) t.lut(constant::kPeGelu + std::to_string(i), q_pe_pre[i], q_pe_h[i]);
      }
    }
  }

  // ---- decoder layers ----
  // The query side (the residual stream x, x + query_pos, o_l) is int16; layer 0's query
  // content is all zeros (any scale).
  ActQ q_x{1.0, 0, 16};
  const int prob_one = opt.softmax_prob_one;
  // Weights of a linear with input tensor `input` (its Gram matrix when GPTQ rounding is on).
  // Query-side projections (int16 inputs) with int16 (12-bit) weights when chosen (--int16).
  const int qw = int16_group("query-weights") ? 16 : 8;
  const int hw = int16_group("head-weights") ? 16 : 8;
  ThreadPool gptq_pool(gptq ? opt.threads : 1);  // GPTQ rounds output rows in parallel
  auto qlin = [&](const fp::LinearW& lw, int row0, int rows, const std::string& input,
                  int bits = 8) {
    QuantLinear q = quantize_linear(lw, row0, rows, bits);
    if (gptq) apply_gptq(lw, row0, observer.gram(input), &gptq_pool, &q);
    return q;
  };
  for (int l = 0; l < L; ++l) {
    const fp::DecoderLayerW& dl = w.layers[l];
    auto n = [&](const char* what) { return int8::layer_tensor(l, what); };
    const ActQ x0 = from_stats(n(stage::kX0), Kind::kResidual16);
    const ActQ cq = from_stats(n(stage::kCrossQ), qk_kind);
    if (l == 0) {
      // Folded: with x = 0 every value of the self-attention is b_v, so x0 = LN(W_o b_v + b_o)
      // is one row shared by all queries, and the cross-attention query W_q (x0 + query_pos)
      // + b_q is a constant [M x C] of the checkpoint.
      const std::vector<float>& x0v = observer.constant(l0_x0);
      std::vector<int16_t> row(C);
      for (int c = 0; c < C; ++c)
        row[c] = static_cast<int16_t>(quant::quantize_value(x0v[c], x0.scale, 0, -32768, 32767));
      t.values(n(constant::kX0Const), fb::DType::Int16, {C}, row, true);
      const std::vector<float>& q0 = observer.constant(l0_cross_q);
      if (cq.bits == 13) {
        std::vector<int16_t> v(q0.size());
        for (size_t i = 0; i < v.size(); ++i)
          v[i] = static_cast<int16_t>(quant::quantize_value(q0[i], cq.scale, 0, -4095, 4095));
        t.values(n(constant::kCrossQConst), fb::DType::Int16, {M, C}, v, true);
      } else {
        t.values(n(constant::kCrossQConst), fb::DType::Int8, {M, C}, quantize_values(q0, cq), true);
      }
    } else {
      // self-attention: query = key = x + query_pos, value = x
      const ActQ sqin = from_stats(n(stage::kSelfQin), Kind::kResidual16);
      const ActQ sq = from_stats(n(stage::kSelfQ), qk_kind);
      const ActQ sk = from_stats(n(stage::kSelfK), qk_kind);
      const ActQ sv = from_stats(n(stage::kSelfV), Kind::kSymmetric);
      const ActQ satt = from_stats(n(stage::kSelfAtt), Kind::kResidual16);
      const ActQ sout = from_stats(n(stage::kSelfOut), Kind::kResidual16);
      const ActQ r0 = from_stats(n(stage::kRes0), Kind::kResidual16);
      t.add(n(stage::kSelfQin), q_x, q_qp, sqin);
      t.linear(n(stage::kSelfQ), qlin(dl.self_attn.in_proj, 0, C, n(stage::kSelfQin), qw), sqin, sq, false);
      t.linear(n(stage::kSelfK), qlin(dl.self_attn.in_proj, C, C, n(stage::kSelfQin), qw), sqin, sk, false);
      t.linear(n(stage::kSelfV), qlin(dl.self_attn.in_proj, 2 * C, C, int8::layer_tensor(l - 1, stage::kX2), qw), q_x, sv, false);
      t.softmax(n(constant::kSelfSoftmax), sq, sk, sv, satt, d.hd, prob_one, M);
      t.linear(n(stage::kSelfOut), qlin(dl.self_attn.out_proj, 0, C, n(stage::kSelfAtt), qw), satt, sout, false);
      t.add(n(constant::kAdd0), q_x, sout, r0);
      t.layernorm(n(constant::kNorm0), dl.norm_self, r0, x0);
      const ActQ cqin = from_stats(n(stage::kCrossQin), Kind::kResidual16);
      t.add(n(stage::kCrossQin), x0, q_qp, cqin);
      t.linear(n(stage::kCrossQ), qlin(dl.cross_attn.in_proj, 0, C, n(stage::kCrossQin), qw), cqin, cq, false);
    }
    // cross-attention: key = X + key_pos, value = X (with smoothing: the columns of W_k and
    // W_v times s, their inputs divided by it)
    fp::LinearW cross_in = dl.cross_attn.in_proj;
    if (smooth)
      for (int o = C; o < 3 * C; ++o)
        for (int c = 0; c < C; ++c) cross_in.w[static_cast<size_t>(o) * C + c] *= smooth_s[c];
    const ActQ ck = from_stats(n(stage::kCrossK), qk_kind);
    const ActQ cv = from_stats(n(stage::kCrossV), Kind::kSymmetric);
    const ActQ catt = from_stats(n(stage::kCrossAtt), Kind::kResidual16);
    const ActQ cout = from_stats(n(stage::kCrossOut), Kind::kResidual16);
    const ActQ r1 = from_stats(n(stage::kRes1), Kind::kResidual16);
    const ActQ x1 = from_stats(n(stage::kX1), Kind::kResidual16);
    // Per frame: the key's positional encoding, and the names of its multipliers (dual
    // linear) or of its concatenated-key linear (12-bit token weights).
    struct FrameKey {
      const char* mult_suffix;
      const char* cat_stem;
      ActQ pos;
    };
    std::vector<FrameKey> kpos = {{constant::kMultipliers, constant::kCrossKCat, q_kpc}};
    if (two) kpos.push_back({constant::kMultipliersPast, constant::kCrossKCatPast, q_kpp});
    if (token_bits == 16) {
      // K = W_a X + W_b P as one s16s16 GEMM over [X | P] (widened to int16 at run time):
      // per frame, the two halves of the weights carry the inputs' scales (see concat_key).
      for (const FrameKey& f : kpos) {
        const QuantLinear qc = concat_key(cross_in, C, C, q_feat, f.pos,
                                          gptq ? observer.gram(stage::kFeatures) : nullptr, &gptq_pool);
        t.linear(n(f.cat_stem), qc, ActQ{q_feat.scale, 0, 16}, ck, false);
      }
      t.linear(n(stage::kCrossV), qlin(cross_in, 2 * C, C, stage::kFeatures, 16), q_feat, cv,
               false);
    } else {
      std::vector<std::pair<std::string, ActQ>> mults;
      for (const FrameKey& f : kpos) mults.push_back({f.mult_suffix, f.pos});
      t.dual_linear(n(stage::kCrossK), qlin(cross_in, C, C, stage::kTokensXp), q_feat, mults,
                    ck);
      t.linear(n(stage::kCrossV), qlin(cross_in, 2 * C, C, stage::kFeatures), q_feat, cv,
               false);
    }
    t.softmax(n(constant::kCrossSoftmax), cq, ck, cv, catt, d.hd, prob_one, d.tokens());
    t.linear(n(stage::kCrossOut), qlin(dl.cross_attn.out_proj, 0, C, n(stage::kCrossAtt), qw), catt, cout, false);
    t.add(n(constant::kAdd1), x0, cout, r1);
    t.layernorm(n(constant::kNorm1), dl.norm_cross, r1, x1);
    // FFN
    const ActQ fh = from_stats(n(stage::kFfnHidden), Kind::kRelu16);
    const ActQ fout = from_stats(n(stage::kFfnOut), Kind::kResidual16);
    const ActQ r2 = from_stats(n(stage::kRes2), Kind::kResidual16);
    const ActQ x2 = from_stats(n(stage::kX2), Kind::kResidual16);
    t.linear(n(constant::kFfn1), qlin(dl.ffn1, 0, dl.ffn1.out, n(stage::kX1), qw), x1, fh, true);
    t.linear(n(constant::kFfn2), qlin(dl.ffn2, 0, C, n(stage::kFfnHidden), qw), fh, fout, false);
    t.add(n(constant::kAdd2), x1, fout, r2);
    t.layernorm(n(constant::kNorm2), dl.norm_ffn, r2, x2);
    // post norm and heads
    const ActQ o = from_stats(n(stage::kLayerOut), Kind::kResidual16);
    t.layernorm(n(constant::kPostNorm), w.post_norm, x2, o);
    // Head weights in int16 (--int16 head-weights) where the input is int16: the class head and
    // the box branch's first layer always, the later ones with int16 hidden activations.
    t.linear_acc(n(constant::kCls), qlin(dl.cls, 0, dl.cls.out, n(stage::kLayerOut), hw), o);
    ActQ rin = o;
    for (size_t i = 0; i < dl.reg.size(); ++i) {
      const std::string rn = n(constant::kReg) + std::to_string(i);
      const QuantLinear qr = qlin(dl.reg[i], 0, dl.reg[i].out,
                                  i == 0 ? n(stage::kLayerOut) : n(stage::kRegHidden) + std::to_string(i - 1),
                                  i == 0 || reg_bits == 16 ? hw : 8);
      if (i + 1 == dl.reg.size()) {
        t.linear_acc(rn, qr, rin);
      } else {
        const ActQ h = from_stats(n(stage::kRegHidden) + std::to_string(i), reg_bits == 16 ? Kind::kRelu16 : Kind::kRelu);
        t.linear(rn, qr, rin, h, true);
        rin = h;
      }
    }
    q_x = x2;
    progress("quantised layer " + std::to_string(l + 1) + "/" + std::to_string(L));
  }

  // ---- the image network: quantised from the ranges observed on the calibration images ----
  ModelWriter::ImageNetwork image_meta;
  if (from_images) {
    const ImageGraph& g = image_parts->graph;
    const int8::ImageNetQuant iq =
        quantize_image_net(g, cfg.backbone, image_parts->weights, *image_ranges, image_method.kind,
                           image_method.percent);
    if (std::string e = int8::image_net_quant_error(g, iq); !e.empty())
      throw Error("int8 image network: " + e);
    const uint64_t before = t.weight_bytes;
    for (size_t i = 0; i < g.ops.size(); ++i) {
      const ImageOp& op = g.ops[i];
      const int8::ImageOpQuant& p = iq.ops[i];
      const ImageTensor& x = g.tensors[op.inputs[0]];
      const ImageTensor& y = g.tensors[op.output];
      const std::vector<std::string> names = int8::image_op_constants(g, i);
      auto mults = [&](const std::vector<quant::QuantMultiplier>& m) {
        std::vector<int32_t> v;
        for (const quant::QuantMultiplier& q : m) v.insert(v.end(), {q.multiplier(), q.shift()});
        return v;
      };
      if (op.kind == ImageOpKind::kConv || op.kind == ImageOpKind::kGate) {
        const int n = y.c, k = op.kind == ImageOpKind::kConv ? op.kernel * op.kernel * x.c : x.c;
        t.values(names[0], fb::DType::Int8, {n, k}, p.packed, true);
        t.values(names[1], fb::DType::Int32, {n}, p.bias, true);
        t.values(names[2], fb::DType::Int32, {n, 2}, mults(p.multiplier), true);
        if (op.kind == ImageOpKind::kGate)
          t.values(names[3], fb::DType::Int32, {5},
                   std::vector<int32_t>{p.mean_multiplier.multiplier(), p.mean_multiplier.shift(),
                                        p.mean_zero_point, p.out_multiplier.multiplier(),
                                        p.out_multiplier.shift()},
                   true);
      } else if (op.kind == ImageOpKind::kAdd || op.kind == ImageOpKind::kUpsampleAdd) {
        t.values(names[0], fb::DType::Int32, {3}, std::vector<int32_t>{p.dual.ma, p.dual.mb, p.dual.n}, true);
      }
      image_meta.operators.push_back({static_cast<int>(op.kind), y.name, names});
    }
    std::vector<int8_t> table(3 * 256);
    for (int c = 0; c < 3; ++c) std::copy(iq.input_table[c].begin(), iq.input_table[c].end(), table.begin() + 256 * c);
    t.values(int8::kImageInputTable, fb::DType::Int8, {3, 256}, table);
    // The neck's output into the decoder's feature tokens, channel by channel (smoothed: at the
    // channel's scale s_X s[c]).
    const int8::ImageTensorQuant& qo = iq.tensors[static_cast<size_t>(g.output)];
    std::vector<int32_t> to_feat;
    for (int c = 0; c < C; ++c) {
      const double sf = q_feat.scale * (smooth ? static_cast<double>(smooth_s[c]) : 1.0);
      const quant::QuantMultiplier m = checked_multiplier(qo.scale / sf, int8::kImageToFeatures);
      to_feat.insert(to_feat.end(), {m.multiplier(), m.shift()});
    }
    t.values(int8::kImageToFeatures, fb::DType::Int32, {C, 2}, to_feat, true);
    for (size_t k = 0; k < g.tensors.size(); ++k) {
      ActivationSummary a;
      a.name = g.tensors[k].name;
      a.scale = iq.tensors[k].scale;
      a.zero_point = iq.tensors[k].zero_point;
      a.min = image_ranges->lo()[k];
      a.max = image_ranges->hi()[k];
      image_meta.activations.push_back(a);
    }
    const int8::ImageNetRunner::Memory mem = int8::ImageNetRunner::memory(g);
    if (!mem.error.empty()) throw Error("int8 image network: " + mem.error);
    image_meta.present = true;
    image_meta.arena_size = mem.arena_bytes;
    image_meta.scratch_size = mem.scratch_per_worker;
    image_meta.calib_images = nframes;
    summary.images = true;
    summary.image.tensors = static_cast<int>(g.tensors.size());
    summary.image.method = image_method.text;
    image_meta.calib_method = image_method.text;
    summary.image.operators = static_cast<int>(g.ops.size());
    summary.image.weight_bytes = t.weight_bytes - before;
    summary.image.arena_bytes = mem.arena_bytes;
    summary.image.scratch_per_worker = mem.scratch_per_worker;
    summary.image.multiply_adds = g.multiply_adds();
    summary.image.activations = image_meta.activations;
    progress("quantised the image network (" + std::to_string(g.ops.size()) + " operators)");
  }

  // ---- memory plan ----
  const std::vector<int8::BufferSpec> specs = int8::decoder_buffers(d);
  std::vector<BufferRequest> req;
  for (const auto& s : specs) req.push_back({s.size, s.alignment, s.first_op, s.last_op});
  const ArenaPlan plan = plan_arena(req);
  summary.arena_bytes = plan.arena_size;
  summary.arena_lower_bound = plan.lower_bound;
  summary.scratch_per_worker = int8::worker_scratch_bytes(d);
  summary.weight_bytes = t.weight_bytes;
  summary.table_bytes = t.table_bytes;

  ModelWriter::Meta meta;
  meta.cfg = cfg;
  meta.rig = rig;
  meta.layout = layout;
  meta.buffers = specs;
  meta.operators = int8::decoder_schedule(d);
  meta.offsets = plan.offsets;
  meta.arena_size = plan.arena_size;
  meta.lower_bound = plan.lower_bound;
  meta.scratch_size = summary.scratch_per_worker;
  meta.calib_method = method.text;
  meta.calib_frames = nframes;
  meta.calib_hash = data_hash;
  summary.int16_tensors.insert(summary.int16_tensors.end(), t.int16_weights.begin(),
                               t.int16_weights.end());
  meta.int16_tensors = summary.int16_tensors;
  meta.qk_bits = opt.qk_bits;
  meta.reg_hidden_bits = reg_bits;
  meta.token_weight_bits = token_bits;
  meta.smoothing = smooth;
  if (smooth) {
    summary.smooth_alpha = opt.smooth_alpha;
    summary.smooth_min = *std::min_element(smooth_s.begin(), smooth_s.end());
    summary.smooth_max = *std::max_element(smooth_s.begin(), smooth_s.end());
  }
  meta.smoothing_alpha = opt.smooth_alpha;
  meta.activations = summary.activations;
  meta.image = image_meta;
  progress("writing " + opt.out);
  summary.file_bytes = writer.write(opt.out, meta);
  summary.seconds = seconds_since(t_start);
  return summary;
}

std::string format_summary(const ConvertSummary& s) {
  std::ostringstream o;
  char line[256];
  auto mb = [](uint64_t b) { return static_cast<double>(b) / (1024.0 * 1024.0); };
  std::snprintf(line, sizeof line,
                "model file %.2f MiB (weights %.2f MiB, tables %.2f MiB)\n"
                "arena %.2f MiB for activations, planner lower bound %.2f MiB (ratio %.4f), "
                "plus %.1f KiB scratch per worker thread\n"
                "calibration: %s on %d frame%s, %.1f s in all\n",
                mb(s.file_bytes), mb(s.weight_bytes), mb(s.table_bytes), mb(s.arena_bytes),
                mb(s.arena_lower_bound),
                s.arena_lower_bound ? static_cast<double>(s.arena_bytes) / s.arena_lower_bound : 1.0,
                static_cast<double>(s.scratch_per_worker) / 1024.0, s.method.c_str(), s.frames,
                s.frames == 1 ? "" : "s", s.seconds);
  o << line;
  o << "tensor                      bits  scale         zp    saturated  calib min .. max\n";
  for (const ActivationSummary& a : s.activations) {
    std::snprintf(line, sizeof line, "%-27s %4d  %-12.6g %5d  %8.4f%%  %.4g .. %.4g\n",
                  a.name.c_str(), a.bits, a.scale, a.zero_point, 100.0 * a.saturation, a.min,
                  a.max);
    o << line;
  }
  o << "int16 tensors: ";
  if (s.int16_tensors.empty()) o << "none";
  for (size_t i = 0; i < s.int16_tensors.size(); ++i) o << (i ? ", " : "") << s.int16_tensors[i];
  o << " (plus the int16 softmax probabilities of every attention)\n";
  if (s.smooth_alpha > 0) {
    std::snprintf(line, sizeof line,
                  "token-side smoothing: alpha %.2f, channel factors %.4g .. %.4g\n",
                  s.smooth_alpha, s.smooth_min, s.smooth_max);
    o << line;
  }
  if (s.images) {
    std::snprintf(line, sizeof line,
                  "image network: %d operators, %d tensors, %.2f MiB of weights, %.3f G "
                  "multiply-adds per camera; arena %.2f MiB per camera plus %.1f KiB scratch per "
                  "worker thread (calibrated by %s over every camera of the frames)\n",
                  s.image.operators, s.image.tensors, mb(s.image.weight_bytes),
                  static_cast<double>(s.image.multiply_adds) * 1e-9, mb(s.image.arena_bytes),
                  static_cast<double>(s.image.scratch_per_worker) / 1024.0, s.image.method.c_str());
    o << line;
  }
  return o.str();
}

}  // namespace vedet
