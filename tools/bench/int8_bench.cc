// vedet-bench, int8 part: per backend the GEMMs and the fused attention on the decoder's shapes
// (GOPS and the fraction of the backend's measured peak), the residual add with LayerNorm, the
// peak loops themselves, and, given
// a converted model (--model), the whole int8 decoder per frame with the time of every stage.
#include "int8_bench.h"
#include "vedet/stage_names.h"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "../../converter/convert/image_quant.h"
#include "../../runtime/src/int8/image_net_int8.h"
#include "../../runtime/src/int8/image_ops.h"
#include "../../runtime/src/kernels/int8_kernels.h"
#include "vedet/float/image_net.h"
#include "vedet/host/random_weights.h"
#include "vedet/image_graph.h"
#include "peak.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"
#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"

namespace vedet {
namespace bench {

namespace {

using kernels::Int8Kernels;

std::vector<const Int8Kernels*> backends_here() {
  std::vector<const Int8Kernels*> v;
  for (int i = 0; i < kernels::int8_backend_count(); ++i) {
    const char* why = nullptr;
    if (const Int8Kernels* k = kernels::select_int8_kernels(kernels::int8_backend_name(i), &why))
      v.push_back(k);
  }
  return v;
}

template <class T>
std::vector<T> random_values(size_t n, int lo, int hi, uint32_t seed) {
  std::mt19937 g(seed);
  std::uniform_int_distribution<int> d(lo, hi);
  std::vector<T> v(n);
  for (T& x : v) x = static_cast<T>(d(g));
  return v;
}

// Operands and valid requantisation parameters of one GEMM shape (rows x k -> n).
struct GemmOperands {
  int rows, k, n;
  std::vector<int8_t> a8, b8, w;
  std::vector<int16_t> a16;
  std::vector<int32_t> bias;
  std::vector<quant::QuantMultiplier> mult;
  std::vector<quant::DualMultiplier> dual;
  std::vector<int8_t> c8;
  std::vector<int16_t> c16;
  std::vector<int64_t> c64;

  GemmOperands(int rows_, int k_, int n_) : rows(rows_), k(k_), n(n_) {
    const size_t rk = static_cast<size_t>(rows) * k;
    a8 = random_values<int8_t>(rk, -128, 127, 1);
    b8 = random_values<int8_t>(rk, -128, 127, 2);
    a16 = random_values<int16_t>(rk, -4096, 4095, 3);
    const std::vector<int8_t> wr = random_values<int8_t>(static_cast<size_t>(n) * k, -127, 127, 4);
    w.resize(kernels::packed_weight_bytes(n, k));
    kernels::pack_weights_s8(wr.data(), n, k, w.data());
    bias = random_values<int32_t>(n, -(1 << 20), 1 << 20, 5);
    const double s = 2.0 / (std::sqrt(static_cast<double>(k)) * 127 * 64);  // outputs in range
    mult.assign(n, quant::quantize_multiplier(s));
    quant::DualMultiplier dm;
    quant::try_quantize_dual_multiplier(s, 0.5 * s, &dm);
    dual.assign(n, dm);
    c8.resize(static_cast<size_t>(rows) * n);
    c16.resize(static_cast<size_t>(rows) * n);
    c64.resize(static_cast<size_t>(rows) * n);
  }
};

enum class GemmKind { kS8S8, kDualS16, kS16S8S16 };

const char* gemm_kind_name(GemmKind g) {
  switch (g) {
    case GemmKind::kS8S8: return "s8s8_s8";
    case GemmKind::kDualS16: return "dual_s8s8_s16";
    case GemmKind::kS16S8S16: return "s16s8_s16";
  }
  return "";
}

// The runtime's call pattern: 64-row blocks, one thread.
void run_gemm(const Int8Kernels& k, GemmKind kind, GemmOperands& o) {
  kernels::RequantParams p;
  p.bias = o.bias.data();
  p.multiplier = o.mult.data();
  kernels::DualRequantParams dp;
  dp.bias = o.bias.data();
  dp.multiplier = o.dual.data();
  dp.out_min = -4095;
  dp.out_max = 4095;
  for (int r0 = 0; r0 < o.rows; r0 += 64) {
    const int m = o.rows - r0 < 64 ? o.rows - r0 : 64;
    const size_t ao = static_cast<size_t>(r0) * o.k, co = static_cast<size_t>(r0) * o.n;
    switch (kind) {
      case GemmKind::kS8S8:
        k.gemm_s8s8_requant(o.a8.data() + ao, m, o.k, o.k, o.w.data(), o.n, p, o.c8.data() + co, o.n);
        break;
      case GemmKind::kDualS16:
        k.gemm_dual_s8s8_requant_s16(o.a8.data() + ao, o.k, o.b8.data() + ao, o.k, m, o.k,
                                     o.w.data(), o.n, dp, o.c16.data() + co, o.n);
        break;
      case GemmKind::kS16S8S16: {
        kernels::RequantParams p16 = p;
        p16.out_min = -32768;
        p16.out_max = 32767;
        k.gemm_s16s8_requant_s16(o.a16.data() + ao, m, o.k, o.k, o.w.data(), o.n, p16,
                                 o.c16.data() + co, o.n);
        break;
      }
    }
  }
}

// GOPS (2 per multiply-add); the report divides it by the backend's BM_Int8Peak.
void set_gops(benchmark::State& st, double ops) {
  st.counters["GOPS"] = benchmark::Counter(ops * st.iterations(), benchmark::Counter::kIsRate,
                                           benchmark::Counter::kIs1000);
}

void register_gemms(const Int8BenchShapes& s) {
  struct Shape {
    GemmKind kind;
    int rows, k, n;
    const char* what;
  };
  std::vector<Shape> shapes = {
      {GemmKind::kS8S8, s.tokens_per_frame, s.C, s.C, "cross V, one frame"},
      {GemmKind::kS8S8, s.tokens, s.C, s.C, "cross V, both frames"},
      {GemmKind::kDualS16, s.tokens_per_frame, s.C, s.C, "cross K = W X + W P"},
      {GemmKind::kS16S8S16, s.queries, s.C, s.C, "query projection"},
      {GemmKind::kS16S8S16, s.queries, s.C, s.ffn, "FFN 1"},
      {GemmKind::kS16S8S16, s.queries, s.ffn, s.C, "FFN 2"},
  };
  if (s.pe_in > 0) {
    shapes.push_back({GemmKind::kS8S8, s.tokens_per_frame, s.pe_in, s.pe_hidden, "PE MLP 1"});
    shapes.push_back({GemmKind::kS8S8, s.tokens_per_frame, s.pe_hidden, s.C, "PE MLP 2"});
  }
  for (const Int8Kernels* k : backends_here())
    for (const Shape& sh : shapes) {
      const std::string name = std::string("BM_Int8Gemm/") + k->name + "/" + gemm_kind_name(sh.kind) +
                               "/" + std::to_string(sh.rows) + "x" + std::to_string(sh.k) + "x" +
                               std::to_string(sh.n);
      benchmark::RegisterBenchmark(name.c_str(), [k, sh](benchmark::State& st) {
        GemmOperands o(sh.rows, sh.k, sh.n);
        run_gemm(*k, sh.kind, o);
        for (auto _ : st) {
          run_gemm(*k, sh.kind, o);
          benchmark::ClobberMemory();
        }
        // The dual GEMM multiplies two inputs by the same weights: twice the work.
        set_gops(st, (sh.kind == GemmKind::kDualS16 ? 4.0 : 2.0) * sh.rows * sh.k * sh.n);
        st.SetLabel(sh.what);
      })->Unit(benchmark::kMillisecond)->UseRealTime();
    }
}

// One head of attention over `tokens` keys for all query rows, in the runtime's 64-row blocks:
// int8 V, P = 32767, Q and K of type T drawn from [-qmax, qmax] with scale qscale (the same real
// values, about +-1.4, for both types). Logits spread about one unit (few keys drop out: the
// slow case).
template <class T>
void register_attention_case(const std::string& name, const Int8Kernels* k, int rows, int tokens,
                             int hd, int qmax, double qscale,
                             void (*Int8Kernels::*fn)(const T*, int, int, const T*, int,
                                                      const int8_t*, int, int, int,
                                                      const kernels::AttentionParams&, int16_t*,
                                                      int, void*)) {
  benchmark::RegisterBenchmark(name.c_str(), [=](benchmark::State& st) {
    const std::vector<T> q = random_values<T>(static_cast<size_t>(rows) * hd, -qmax, qmax, 7);
    const std::vector<T> kk = random_values<T>(static_cast<size_t>(tokens) * hd, -qmax, qmax, 8);
    const std::vector<int8_t> v = random_values<int8_t>(static_cast<size_t>(tokens) * hd, -127, 127, 9);
    kernels::AttentionParams p;
    quant::prepare_softmax(qscale * qscale / std::sqrt(static_cast<double>(hd)), 32767, &p.softmax);
    quant::prepare_softmax_output(1.0 / 16, 1.0 / 64, &p.out_base);
    std::vector<int16_t> out(static_cast<size_t>(rows) * hd);
    std::vector<unsigned char> scratch(kernels::attention_scratch_bytes(64, hd) + 64);
    void* sp = scratch.data() + (64 - reinterpret_cast<uintptr_t>(scratch.data()) % 64) % 64;
    auto once = [&] {
      for (int r0 = 0; r0 < rows; r0 += 64) {
        const int n = rows - r0 < 64 ? rows - r0 : 64;
        (k->*fn)(q.data() + static_cast<size_t>(r0) * hd, hd, n, kk.data(), hd, v.data(), hd,
                 tokens, hd, p, out.data() + static_cast<size_t>(r0) * hd, hd, sp);
      }
    };
    once();
    for (auto _ : st) {
      once();
      benchmark::ClobberMemory();
    }
    // Useful work: Q K^T and P V, each computed once.
    set_gops(st, 4.0 * rows * tokens * hd);
    st.counters["ns_per_token"] = benchmark::Counter(
        static_cast<double>(tokens) * st.iterations(),
        benchmark::Counter::kIsRate | benchmark::Counter::kInvert, benchmark::Counter::kIs1000);
  })->Unit(benchmark::kMillisecond)->UseRealTime();
}

// BM_Int8Attention: 13-bit Q and K (the default) on every row length; BM_Int8AttentionQk8: int8
// Q and K (`--qk-bits 8`) on the two long ones.
void register_attention(const Int8BenchShapes& s) {
  auto shape = [&](int tokens) {
    return std::to_string(s.queries) + "x" + std::to_string(tokens) + "x" + std::to_string(s.hd);
  };
  for (const Int8Kernels* k : backends_here())
    for (int tokens : {s.queries, 6000, 12000, s.tokens_per_frame, s.tokens})
      register_attention_case<int16_t>(std::string("BM_Int8Attention/") + k->name + "/" + shape(tokens),
                                       k, s.queries, tokens, s.hd, 1400, 4.0 / 4095,
                                       &Int8Kernels::attention_s16);
  for (const Int8Kernels* k : backends_here())
    for (int tokens : {s.tokens_per_frame, s.tokens})
      register_attention_case<int8_t>(std::string("BM_Int8AttentionQk8/") + k->name + "/" + shape(tokens),
                                      k, s.queries, tokens, s.hd, 44, 4.0 / 127,
                                      &Int8Kernels::attention_s8);
}

// x = LN(x + sub) on the query side, the runtime's add_norm: the residual add and the LayerNorm
// of 900 rows of C int16 channels in 64-row blocks (parameters from prepare_layernorm).
void register_add_norm(const Int8BenchShapes& s) {
  for (const Int8Kernels* k : backends_here()) {
    const std::string name = std::string("BM_Int8AddNorm/") + k->name + "/" +
                             std::to_string(s.queries) + "x" + std::to_string(s.C);
    const int rows = s.queries, c = s.C;
    benchmark::RegisterBenchmark(name.c_str(), [k, rows, c](benchmark::State& st) {
      const size_t n = static_cast<size_t>(rows) * c;
      const std::vector<int16_t> x = random_values<int16_t>(n, -6000, 6000, 11);
      const std::vector<int16_t> sub = random_values<int16_t>(n, -6000, 6000, 12);
      std::vector<int16_t> res(n), out(n);
      std::vector<float> gamma(static_cast<size_t>(c), 1.1f), beta(static_cast<size_t>(c), 0.05f);
      quant::LayerNormQuantized lq;
      kernels::AddParams ap;
      if (!quant::prepare_layernorm(gamma.data(), beta.data(), c, 1.0 / 2048, 4.0 / 32767, 0, 16,
                                    1e-5, &lq) ||
          !quant::try_quantize_dual_multiplier(0.5, 0.5, &ap.multiplier)) {
        st.SkipWithError("parameters");
        return;
      }
      const quant::LayerNormParams lp = lq.params();
      auto once = [&] {
        for (int r0 = 0; r0 < rows; r0 += 64) {
          const int m = rows - r0 < 64 ? rows - r0 : 64;
          const size_t off = static_cast<size_t>(r0) * c, len = static_cast<size_t>(m) * c;
          k->add_s16s16_s16(x.data() + off, sub.data() + off, len, ap, res.data() + off);
          k->layernorm_s16s16(res.data() + off, m, lp, out.data() + off);
        }
      };
      once();
      for (auto _ : st) {
        once();
        benchmark::ClobberMemory();
      }
      st.counters["ns_per_row"] = benchmark::Counter(
          static_cast<double>(rows) * st.iterations(),
          benchmark::Counter::kIsRate | benchmark::Counter::kInvert, benchmark::Counter::kIs1000);
    })->Unit(benchmark::kMicrosecond)->UseRealTime();
  }
}

// The image backbone's convolutions: every distinct convolution shape of V-99-eSE + CPFPN at
// one 640x1600 camera (from the image graph), as the int8 image network runs it (implicit GEMM
// in 64-pixel tiles, one thread); GOPS over the whole layer. The label counts how often the
// shape occurs; the sum over shapes of count x time is the backbone's convolution time.
void register_image_convs() {
  BackboneConfig bb;
  bb.kind = BackboneKind::kVoVNetCP;
  bb.spec = "V-99-eSE";
  bb.mean = {103.530, 116.280, 123.675};
  bb.std = {57.375, 57.120, 58.395};
  ImageGraph g;
  if (!build_image_graph(bb, 256, 640, 1600, &g).empty()) return;
  std::map<std::string, std::pair<int8::Conv2dShape, int>> shapes;
  for (const ImageOp& op : g.ops) {
    if (op.kind != ImageOpKind::kConv) continue;
    const ImageTensor& x = g.tensors[op.inputs[0]];
    int8::Conv2dShape s;
    s.in_h = x.h, s.in_w = x.w, s.cin = x.c, s.cout = g.tensors[op.output].c;
    s.kernel = op.kernel, s.stride = op.stride, s.pad = op.pad;
    const std::string key = std::to_string(s.in_h) + "x" + std::to_string(s.in_w) + "x" +
                            std::to_string(s.cin) + "/k" + std::to_string(s.kernel) + "s" +
                            std::to_string(s.stride) + "/" + std::to_string(s.cout);
    auto it = shapes.find(key);
    if (it == shapes.end()) shapes[key] = {s, 1};
    else ++it->second.second;
  }
  for (const Int8Kernels* k : backends_here())
    for (const auto& [key, entry] : shapes) {
      const int8::Conv2dShape s = entry.first;
      const int count = entry.second;
      const std::string name = std::string("BM_Int8Conv/") + k->name + "/" + key;
      benchmark::RegisterBenchmark(name.c_str(), [k, s, count](benchmark::State& st) {
        const int pixels = s.out_h() * s.out_w();
        const std::vector<int8_t> in = random_values<int8_t>(static_cast<size_t>(s.in_h) * s.in_w * s.cin, -128, 127, 3);
        const std::vector<int8_t> w = random_values<int8_t>(static_cast<size_t>(s.cout) * s.k_dim(), -127, 127, 4);
        std::vector<int8_t> packed(kernels::packed_weight_bytes(s.cout, s.k_dim()));
        kernels::pack_weights_s8(w.data(), s.cout, s.k_dim(), packed.data());
        std::vector<int32_t> bias(s.cout, 1000);
        std::vector<quant::QuantMultiplier> mult(s.cout, quant::quantize_multiplier(1e-4));
        kernels::RequantParams p;
        p.bias = bias.data();
        p.multiplier = mult.data();
        p.out_zero_point = -128;
        std::vector<int8_t> out(static_cast<size_t>(pixels) * s.cout);
        std::vector<int8_t> scratch(std::max<size_t>(1, int8::conv2d_scratch_bytes(s, 64)));
        auto once = [&] {
          for (int p0 = 0; p0 < pixels; p0 += 64)
            int8::conv2d_s8_requant(*k, s, in.data(), s.cin, -128, packed.data(), p, out.data(), s.cout,
                                    p0, std::min(pixels, p0 + 64), scratch.data(), 64);
        };
        once();
        for (auto _ : st) {
          once();
          benchmark::ClobberMemory();
        }
        set_gops(st, 2.0 * pixels * s.k_dim() * s.cout);
        st.counters["per_camera"] = count;
        st.SetLabel(std::to_string(count) + "x in V-99-eSE + CPFPN");
      })->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(0.2);
    }
}

// The whole V-99-eSE + CPFPN backbone on one 640x1600 camera: random He-scaled weights, a
// smooth random image; the float path (FloatImageNet) and the int8 image network of the best
// backend this CPU runs (quantised from the float path's ranges on the same image), at 1 and 2
// threads. Built on first use (one float run to calibrate). A frame is six cameras.
struct BackboneCase {
  BackboneConfig bb;
  ImageGraph g;
  fp::ImageNetWeights w;
  int8::ImageNetQuant q;
  std::vector<uint8_t> image;
  int h = 640, w_px = 1600;
};

const BackboneCase& backbone_case() {
  static const BackboneCase* c = [] {
    auto* k = new BackboneCase;
    k->bb.kind = BackboneKind::kVoVNetCP;
    k->bb.spec = "V-99-eSE";
    k->bb.mean = {103.530, 116.280, 123.675};
    k->bb.std = {57.375, 57.120, 58.395};
    if (!build_image_graph(k->bb, 256, k->h, k->w_px, &k->g).empty()) std::abort();
    k->w = random_model::random_image_weights(k->g, 7, 0.1f);
    std::mt19937 rng(5);
    std::uniform_int_distribution<int> u(0, 255);
    const int gh = k->h / 16 + 1, gw = k->w_px / 16 + 1;
    std::vector<int> grid(static_cast<size_t>(gh) * gw * 3);
    for (int& v : grid) v = u(rng);
    k->image.resize(static_cast<size_t>(k->h) * k->w_px * 3);
    for (int y = 0; y < k->h; ++y)
      for (int x = 0; x < k->w_px; ++x)
        for (int ch = 0; ch < 3; ++ch)
          k->image[(static_cast<size_t>(y) * k->w_px + x) * 3 + ch] = static_cast<uint8_t>(
              std::min(255, std::max(0, grid[(static_cast<size_t>(y / 16) * gw + x / 16) * 3 + ch] + u(rng) / 16 - 8)));
    fp::FloatOptions o;
    o.threads = 2;
    fp::FloatImageNet net(k->bb, k->g, k->w, k->h, k->w_px, o);
    ImageRangeObserver ranges(k->g.tensors.size());
    std::vector<float> out(static_cast<size_t>(k->g.tensors[k->g.output].numel()));
    net.run({{k->image.data(), k->h, k->w_px, 3LL * k->w_px}}, out.data(), &ranges);
    k->q = quantize_image_net(k->g, k->bb, k->w, ranges);
    return k;
  }();
  return *c;
}

void register_image_backbone() {
  for (int threads : {1, 2}) {
    const std::string fname = "BM_ImageBackbone/float/threads:" + std::to_string(threads);
    benchmark::RegisterBenchmark(fname.c_str(), [threads](benchmark::State& st) {
      const BackboneCase& c = backbone_case();
      fp::FloatOptions o;
      o.threads = threads;
      fp::FloatImageNet net(c.bb, c.g, c.w, c.h, c.w_px, o);
      std::vector<float> out(static_cast<size_t>(c.g.tensors[c.g.output].numel()));
      for (auto _ : st) net.run({{c.image.data(), c.h, c.w_px, 3LL * c.w_px}}, out.data());
      set_gops(st, 2.0 * static_cast<double>(c.g.multiply_adds()));
      st.SetLabel(std::string("V-99-eSE + CPFPN, 640x1600, ") + std::to_string(net.threads()) + " threads");
    })->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
    const Int8Kernels* k = backends_here().front();
    const std::string iname = std::string("BM_ImageBackbone/int8/") + k->name + "/threads:" + std::to_string(threads);
    benchmark::RegisterBenchmark(iname.c_str(), [threads, k](benchmark::State& st) {
      const BackboneCase& c = backbone_case();
      int8::Int8ImageNet net(c.g, c.q, c.h, c.w_px, *k, threads);
      for (auto _ : st) net.run_camera(c.image.data(), 3LL * c.w_px);
      set_gops(st, 2.0 * static_cast<double>(c.g.multiply_adds()));
      st.counters["arena_MB"] = static_cast<double>(net.arena_bytes()) / 1e6;
      st.SetLabel("V-99-eSE + CPFPN, 640x1600");
    })->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(4);
  }
}

void register_peaks() {
  for (const PeakLoop& l : peak_loops()) {
    const std::string name = std::string("BM_Int8Peak/") + l.backend;
    benchmark::RegisterBenchmark(name.c_str(), [l](benchmark::State& st) {
      uint64_t macs = 0;
      for (auto _ : st) macs += l.run(1 << 20);
      const auto c = benchmark::Counter(2.0 * static_cast<double>(macs), benchmark::Counter::kIsRate,
                                        benchmark::Counter::kIs1000);
      st.counters["GOPS"] = c;
      st.SetLabel(l.instruction);
    })->UseRealTime()->MinTime(0.3);
  }
}

// ---------------------------------------------------------------------------------------------
// The whole int8 decoder on a converted model.

struct StageClock {
  std::chrono::steady_clock::time_point last;
  std::map<std::string, double> seconds;  // per stage group
};

const char* stage_group(const std::string& s) {
  if (s == stage::kFeatures) return "quantize_ms";
  if (s == stage::kKeyPosPast) return "pe_ms";
  if (s == stage::kSelfAtt || s == stage::kCrossAtt) return "attn_ms";
  if (s == stage::kCrossK || s == stage::kCrossV) return "token_proj_ms";
  if (s == stage::kSelfQ || s == stage::kSelfK || s == stage::kSelfV || s == stage::kSelfOut || s == stage::kCrossQ ||
      s == stage::kCrossOut)
    return "query_proj_ms";
  if (s == stage::kFfnHidden || s == stage::kFfnOut) return "ffn_ms";
  if (s == stage::kLayerOut) return "heads_ms";
  return "norms_ms";  // x + query_pos, residual adds, LayerNorms, layer 0's constants
}

void on_stage(void* ctx, const int8::StageTensor& t) {
  StageClock& c = *static_cast<StageClock*>(ctx);
  const auto now = std::chrono::steady_clock::now();
  c.seconds[stage_group(t.stage)] += std::chrono::duration<double>(now - c.last).count();
  c.last = now;
}

struct DecoderFixture {
  std::unique_ptr<int8::MappedFile> file;
  std::unique_ptr<int8::Model> model;
  std::vector<float> feats, prev;
  std::vector<Mat4> past;
  int8::FrameInput input;
};

void register_decoder(const std::string& model_path) {
  auto fx = std::make_shared<DecoderFixture>();
  std::string err;
  fx->file.reset(new int8::MappedFile);
  fx->model.reset(new int8::Model);
  if (!fx->file->open(model_path, &err) || !fx->model->load(fx->file->data(), fx->file->size(), &err)) {
    std::fprintf(stderr, "vedet-bench: error: %s: %s\n", model_path.c_str(), err.c_str());
    std::exit(1);
  }
  const int8::Model& m = *fx->model;
  const ImageLayout& l = m.layout();
  const size_t n = static_cast<size_t>(m.cameras()) * m.config().embed_dims * l.feat_h * l.feat_w;
  std::mt19937 g(1);
  std::normal_distribution<float> d;
  fx->feats.resize(n);
  for (float& v : fx->feats) v = d(g);
  fx->input.features = fx->feats.data();
  if (m.config().frames == 2) {
    fx->prev.resize(n);
    for (float& v : fx->prev) v = d(g);
    fx->past = m.cam2lidar();
    for (Mat4& e : fx->past) e[0][3] -= 3.0;
    fx->input.prev_features = fx->prev.data();
    fx->input.past_cam2lidar = fx->past.data();
    fx->input.past_cameras = m.cameras();
    fx->input.mean_dt = 0.5;
  }
  for (const Int8Kernels* k : backends_here())
    for (int threads : {1, 2}) {
      const std::string name = std::string("BM_Int8DecoderFrame/") + k->name + "/threads:" +
                               std::to_string(threads);
      const std::string backend = k->name;
      benchmark::RegisterBenchmark(name.c_str(), [fx, backend, threads](benchmark::State& st) {
        int8::Session s;
        int8::SessionOptions o;
        o.threads = threads;
        o.backend = backend.c_str();
        std::string e;
        if (!s.init(*fx->model, o, &e)) {
          st.SkipWithError(e.c_str());
          return;
        }
        std::vector<Detection> dets(fx->model->config().max_num);
        int count = 0;
        StageClock clock;
        int8::DumpSink sink;
        sink.ctx = &clock;
        sink.on_stage = on_stage;
        s.run(fx->input, dets.data(), static_cast<int>(dets.size()), &count, &sink);  // warm-up
        clock.seconds.clear();
        for (auto _ : st) {
          clock.last = std::chrono::steady_clock::now();
          if (const char* why = s.run(fx->input, dets.data(), static_cast<int>(dets.size()), &count, &sink)) {
            st.SkipWithError(why);
            return;
          }
          const auto end = std::chrono::steady_clock::now();
          clock.seconds["heads_ms"] += std::chrono::duration<double>(end - clock.last).count();
        }
        for (const auto& kv : clock.seconds)
          st.counters[kv.first] = 1e3 * kv.second / static_cast<double>(st.iterations());
        st.counters["tokens"] = fx->model->dims().tokens();
        st.counters["arena_MiB"] =
            static_cast<double>(int8::Session::required_arena_bytes(*fx->model, threads)) / (1 << 20);
        st.SetLabel(backend + " kernels");
      })->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
    }
}

}  // namespace

void register_int8_benchmarks(const Int8BenchShapes& shapes, const std::string& model_path) {
  register_peaks();
  register_gemms(shapes);
  register_attention(shapes);
  register_add_norm(shapes);
  register_image_convs();
  register_image_backbone();
  if (!model_path.empty()) register_decoder(model_path);
}

}  // namespace bench
}  // namespace vedet
