// vedet-bench's int8 benchmarks (registered at start-up, per backend the CPU runs).
#pragma once
#include <string>

namespace vedet {
namespace bench {

// The decoder's shapes, from the configuration and rig being benchmarked.
struct Int8BenchShapes {
  int C = 256, hd = 32, ffn = 2048, queries = 900;
  int tokens_per_frame = 24000, tokens = 48000;
  int pe_in = 0, pe_hidden = 0;  // run-time PE MLP (2-frame models): per-token inputs, hidden
};

// model_path: an int8 model (.vdet) for the whole-decoder benchmark; empty: kernels only.
void register_int8_benchmarks(const Int8BenchShapes& shapes, const std::string& model_path);

}  // namespace bench
}  // namespace vedet
