// vedet-bench: Google Benchmark timings at the size of a given configuration and rig (default:
// the released 2-frame model on the nuScenes rig): the float path (the yardstick), and per int8
// backend the CPU runs the GEMMs, the fused attention, the integer peak and, given a converted
// model, the whole int8 decoder per frame (bench/int8_bench.cc).
//   vedet-bench [--config FILE] [--rig FILE] [--model MODEL.vdet] [google benchmark flags...]
// Weights and features are random: apart from the attention's dropped keys, speed does not
// depend on their values.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstring>
#include <string>
#include <utility>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "../runtime/float/src/float_kernels.h"
#include "bench/int8_bench.h"
#include "vedet/int8/layout.h"
#include "vedet/cpu_features.h"
#include "vedet/version.h"
#include "vedet/float/decoder.h"
#include "vedet/host/inputs.h"
#include "vedet/host/output_file.h"
#include "vedet/host/random_weights.h"

namespace {

std::string g_config = VEDET_MODELS_DIR "/vedet_v299_1600x640_2frame.json";
std::string g_rig = VEDET_MODELS_DIR "/rigs/nuscenes-scene0061.json";
std::string g_model;

struct Fixture {
  vedet::ModelConfig cfg;
  vedet::Rig rig;
  std::vector<float> feats, prev;
  vedet::fp::FrameInput input;
  std::map<int, std::unique_ptr<vedet::fp::FloatDecoder>> decoders;  // by thread count

  Fixture() {
    cfg = vedet::load_config(g_config);
    rig = vedet::load_rig(g_rig);
    const vedet::ImageLayout l = vedet::image_layout(rig, cfg.feature_stride);
    const size_t n = rig.cameras.size() * static_cast<size_t>(cfg.embed_dims) * l.feat_h * l.feat_w;
    std::mt19937 g(1);
    std::normal_distribution<float> d;
    feats.resize(n);
    for (float& v : feats) v = d(g);
    input.features = feats.data();
    if (cfg.frames == 2) {
      prev.resize(n);
      for (float& v : prev) v = d(g);
      input.prev_features = prev.data();
      for (const auto& c : rig.cameras) {
        vedet::Mat4 e = c.cam2lidar;
        e[0][3] -= 3.0;
        input.past_cam2lidar.push_back(e);
      }
      input.mean_dt = 0.5;
    }
  }
  vedet::fp::FloatDecoder& decoder(int threads) {
    auto& d = decoders[threads];
    if (!d)
      d.reset(new vedet::fp::FloatDecoder(cfg, rig, vedet::random_model::random_weights(cfg, 1),
                                          {threads, "auto"}));
    return *d;
  }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

// The whole float decoder on one frame, with the time per stage as counters (ms per frame).
void BM_FloatDecoderFrame(benchmark::State& st) {
  Fixture& f = fixture();
  vedet::fp::FloatDecoder& dec = f.decoder(static_cast<int>(st.range(0)));
  vedet::fp::FrameOutput out;
  dec.run(f.input, out);  // warm-up: first touch of every buffer
  vedet::fp::StageTimes sum;
  for (auto _ : st) {
    dec.run(f.input, out);
    const auto& t = dec.last_times();
    sum.positional_encoding += t.positional_encoding;
    sum.projections += t.projections;
    sum.attention += t.attention;
    sum.ffn += t.ffn;
    sum.norms += t.norms;
    sum.heads += t.heads;
    sum.other += t.other;
  }
  const double n = static_cast<double>(st.iterations());
  st.counters["pe_ms"] = 1e3 * sum.positional_encoding / n;
  st.counters["proj_ms"] = 1e3 * sum.projections / n;
  st.counters["attn_ms"] = 1e3 * sum.attention / n;
  st.counters["ffn_ms"] = 1e3 * sum.ffn / n;
  st.counters["norms_ms"] = 1e3 * sum.norms / n;
  st.counters["heads_ms"] = 1e3 * sum.heads / n;
  st.counters["other_ms"] = 1e3 * sum.other / n;
  st.counters["tokens"] = dec.tokens();
  st.SetLabel(std::string(dec.kernels_name()) + " kernels");
}
BENCHMARK(BM_FloatDecoderFrame)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()
    ->MinTime(2.0);

// Positional encoding of one frame's tokens (what a past frame costs at run time).
void BM_FloatTokenEncoding(benchmark::State& st) {
  Fixture& f = fixture();
  vedet::fp::FloatDecoder& dec = f.decoder(static_cast<int>(st.range(0)));
  const vedet::ImageLayout l = vedet::image_layout(f.rig, f.cfg.feature_stride);
  std::vector<float> out(f.rig.cameras.size() * l.feat_h * l.feat_w * f.cfg.embed_dims);
  std::vector<vedet::Mat4> e;
  for (const auto& c : f.rig.cameras) e.push_back(c.cam2lidar);
  dec.encode_frame_tokens(e, out.data());
  for (auto _ : st) dec.encode_frame_tokens(e, out.data());
  st.counters["tokens"] = static_cast<double>(f.rig.cameras.size()) * l.feat_h * l.feat_w;
}
BENCHMARK(BM_FloatTokenEncoding)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// Single-thread fp32 GEMM throughput of the selected kernels on the decoder's shapes:
// rows x in -> out.
void BM_FloatLinear(benchmark::State& st) {
  const int rows = static_cast<int>(st.range(0)), in = static_cast<int>(st.range(1)),
            out = static_cast<int>(st.range(2));
  const vedet::fp::FloatKernels* k = vedet::fp::select_float_kernels("auto");
  std::vector<float> x(static_cast<size_t>(rows) * in, 0.5f), w(static_cast<size_t>(out) * in, 0.25f),
      b(out, 0.f), y(static_cast<size_t>(rows) * out);
  k->linear(x.data(), rows, in, in, w.data(), b.data(), out, y.data(), out, vedet::fp::Act::kNone);
  for (auto _ : st)
    k->linear(x.data(), rows, in, in, w.data(), b.data(), out, y.data(), out, vedet::fp::Act::kNone);
  st.counters["GFLOPS"] = benchmark::Counter(2.0 * rows * in * out * st.iterations(),
                                             benchmark::Counter::kIsRate, benchmark::Counter::kIs1000);
  st.SetLabel(k->name);
}
BENCHMARK(BM_FloatLinear)
    ->Args({2048, 256, 256})
    ->Args({900, 256, 2048})
    ->Args({900, 2048, 256})
    ->Args({1024, 384, 1920})
    ->Args({1024, 1920, 256})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// One head of streaming cross-attention of the selected float kernels (one thread):
// rows queries x tokens keys, head dim hd; GFLOPS counts both products (4 * rows * tokens * hd).
void BM_FloatAttentionHead(benchmark::State& st) {
  const int rows = static_cast<int>(st.range(0)), tokens = static_cast<int>(st.range(1)),
            hd = static_cast<int>(st.range(2));
  const vedet::fp::FloatKernels* k = vedet::fp::select_float_kernels("auto");
  std::mt19937 g(3);
  std::normal_distribution<float> d;
  std::vector<float> q(static_cast<size_t>(rows) * hd), kv(static_cast<size_t>(tokens) * hd),
      out(static_cast<size_t>(rows) * hd),
      scratch(static_cast<size_t>(rows) * (vedet::fp::kAttentionBlock + hd + 2));
  for (float& v : q) v = 0.2f * d(g);
  for (float& v : kv) v = d(g);
  auto once = [&] {
    k->attention(q.data(), hd, rows, kv.data(), kv.data(), hd, tokens, hd, out.data(), hd,
                 scratch.data());
  };
  once();
  for (auto _ : st) once();
  st.counters["GFLOPS"] = benchmark::Counter(4.0 * rows * tokens * hd * st.iterations(),
                                             benchmark::Counter::kIsRate, benchmark::Counter::kIs1000);
  st.SetLabel(k->name);
}
BENCHMARK(BM_FloatAttentionHead)->Args({128, 48000, 32})->Args({900, 900, 32})
    ->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

const char kUsage[] =
    "usage: vedet-bench [--config FILE] [--rig FILE] [--model MODEL.vdet] [--version]\n"
    "                   [Google Benchmark flags...]\n"
    "--config, --rig: the configuration and rig whose shapes the kernels are timed at (default:\n"
    "the released V2-99 2-frame model on the nuScenes rig); --model: also time whole frames of\n"
    "this int8 model. Google Benchmark's own flags follow.\n";

int main(int argc, char** argv) {
  // Our own flags first (--flag value or --flag=value); the rest goes to Google Benchmark.
  std::vector<char*> rest = {argv[0]};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--version") {
      std::printf("vedet-bench %s\n", vedet::version_line());
      return 0;
    }
    if (a == "--help" || a == "-h") std::fputs(kUsage, stdout);  // then Google Benchmark's
    bool ours = false;
    for (auto [flag, dst] : {std::pair<const char*, std::string*>{"--config", &g_config},
                             {"--rig", &g_rig}, {"--model", &g_model}}) {
      const std::string f = flag;
      if (a == f) {
        if (i + 1 >= argc) {
          std::fprintf(stderr, "vedet-bench: %s needs a value (see vedet-bench --help)\n", flag);
          return 2;
        }
        *dst = argv[++i];
        ours = true;
      } else if (a.rfind(f + "=", 0) == 0) {
        *dst = a.substr(f.size() + 1);
        ours = true;
      }
    }
    if (!ours) rest.push_back(argv[i]);
  }
  // Google Benchmark writes --benchmark_out=FILE itself (not atomically): it must not be an input.
  std::vector<vedet::NamedPath> outputs;
  for (size_t i = 1; i < rest.size(); ++i) {
    const std::string s = rest[i];
    if (s.rfind("--benchmark_out=", 0) == 0) outputs.push_back({"benchmark_out", s.substr(16)});
    else if (s == "--benchmark_out" && i + 1 < rest.size()) outputs.push_back({"benchmark_out", rest[i + 1]});
  }
  const std::string problem = vedet::same_file_problem(
      {{"config", g_config}, {"rig", g_rig}, {"model", g_model}}, outputs);
  if (!problem.empty()) {
    std::fprintf(stderr, "vedet-bench: error: %s\n", problem.c_str());
    return 2;
  }
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  benchmark::AddCustomContext("cpu_features", vedet::cpu_features().describe());
  benchmark::AddCustomContext("config", g_config);
  benchmark::AddCustomContext("rig", g_rig);
  try {
    Fixture& f = fixture();
    const vedet::ImageLayout l = vedet::image_layout(f.rig, f.cfg.feature_stride);
    vedet::bench::Int8BenchShapes sh;
    sh.C = f.cfg.embed_dims;
    sh.hd = f.cfg.embed_dims / f.cfg.num_heads;
    sh.ffn = f.cfg.ffn_dims;
    sh.queries = f.cfg.num_query;
    sh.tokens_per_frame = static_cast<int>(f.rig.cameras.size()) * l.feat_h * l.feat_w;
    sh.tokens = f.cfg.frames * sh.tokens_per_frame;
    if (f.cfg.frames == 2 && !f.cfg.pe_hidden_dims.empty()) {
      sh.pe_in = 2 * (vedet::ModelConfig::kGeomDims - vedet::ModelConfig::kCameraGeomDims) *
                 f.cfg.fourier_bands;
      sh.pe_hidden = f.cfg.pe_hidden_dims[0];
    }
    vedet::bench::register_int8_benchmarks(sh, g_model);
    if (!g_model.empty()) benchmark::AddCustomContext("model", g_model);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vedet-bench: error: %s\n", e.what());
    return 1;
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
