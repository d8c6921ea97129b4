// The backend tables and their run-time selection. Compiled with the baseline flags only: it
// reads the CPU's features and hands out function pointers, and never executes a SIMD kernel.
#include <cstring>

#include "int8_kernels.h"
#include "vedet/cpu_features.h"

namespace vedet {
namespace kernels {

const Int8Kernels& int8_kernels_scalar() {
  static const Int8Kernels t = {
      "scalar",
      gemm_s8s8_s32_scalar,
      gemm_s8s8_requant_scalar,
      gemm_s8s8_requant_s16_scalar,
      gemm_dual_s8s8_requant_scalar,
      gemm_dual_s8s8_requant_s16_scalar,
      gemm_s16s8_requant_scalar,
      gemm_s16s8_requant_s16_scalar,
      gemm_s16s8_s64_scalar,
      attention_s8_scalar,
      attention_s16_scalar,
      add_s16s16_s16_scalar,
  };
  return t;
}

namespace {

struct Backend {
  const char* name;
  const Int8Kernels* (*table)();      // nullptr: not in this build
  bool (*runs)(const CpuFeatures&);  // the CPU has every instruction the table uses
};

const Int8Kernels* scalar_table() { return &int8_kernels_scalar(); }
bool always(const CpuFeatures&) { return true; }

// Best first.
const Backend kBackends[] = {
    {"scalar", scalar_table, always},
};
constexpr int kNumBackends = sizeof(kBackends) / sizeof(kBackends[0]);

}  // namespace

int int8_backend_count() { return kNumBackends; }
const char* int8_backend_name(int i) {
  return i >= 0 && i < kNumBackends ? kBackends[i].name : nullptr;
}

const Int8Kernels* select_int8_kernels(const char* name, const char** why) {
  const CpuFeatures& f = cpu_features();
  if (name == nullptr || name[0] == '\0' || std::strcmp(name, "auto") == 0) {
    for (const Backend& b : kBackends)
      if (b.runs(f)) return b.table();
    return &int8_kernels_scalar();
  }
  for (const Backend& b : kBackends) {
    if (std::strcmp(name, b.name) != 0) continue;
    if (!b.runs(f)) {
      if (why) *why = "this CPU lacks the instructions of that backend";
      return nullptr;
    }
    return b.table();
  }
  if (why) *why = "no int8 backend of that name in this build";
  return nullptr;
}

}  // namespace kernels
}  // namespace vedet
