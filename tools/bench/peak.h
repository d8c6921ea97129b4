// The machine's integer multiply-add peak per backend: a tight loop of the widest dot-product
// instruction the backend's kernels use, with enough independent accumulators to hide its
// latency. Each backend's loop lives in its own file compiled for that instruction set only.
#pragma once
#include <cstdint>
#include <vector>

namespace vedet {
namespace bench {

struct PeakLoop {
  const char* backend;      // int8 backend name (kernels::Int8Kernels::name)
  const char* instruction;  // e.g. "vpdpbusd zmm (int8)"
  uint64_t (*run)(uint64_t iterations);  // returns the multiply-adds done
};

// The loops of this build whose backend the CPU runs.
std::vector<PeakLoop> peak_loops();

}  // namespace bench
}  // namespace vedet
