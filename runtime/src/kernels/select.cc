// The scalar table, the list of backends and the run-time selection. Compiled with the
// baseline flags only: it reads the CPU's features and hands out function pointers, and never
// executes a SIMD kernel.
#include <cstring>

#include "int8_kernels.h"
#include "vedet/cpu_features.h"

// VEDET_SCALAR_KERNELS_ONLY: a build of the runtime without the SIMD translation units
// (VEDET_SIMD_KERNELS=OFF: the sanitizer builds).
#if !defined(VEDET_SCALAR_KERNELS_ONLY) && defined(__x86_64__)
#define VEDET_X86_KERNELS 1
#elif !defined(VEDET_SCALAR_KERNELS_ONLY) && defined(__aarch64__)
#define VEDET_ARM_KERNELS 1
#endif

#include "backends.h"

namespace vedet {
namespace kernels {

// The reference: every entry is the scalar kernel of the same name.
const Int8Kernels& int8_kernels_scalar() {
  static const Int8Kernels t = VEDET_INT8_FULL_TABLE(scalar);
  return t;
}

namespace {

struct Backend {
  const Int8Kernels& (*table)();
  bool (*runs)(const CpuFeatures&);  // the CPU has every instruction the table uses
};

bool always(const CpuFeatures&) { return true; }

// Every backend of this build, best first. Adding a backend: its kernels and its table in its
// own folder, one line here, its sources in one CMake list (docs/architecture.md).
const Backend kBackends[] = {
#if defined(VEDET_X86_KERNELS)
    {int8_kernels_avx512vnni, cpu_runs_avx512vnni},
    {int8_kernels_avxvnni, cpu_runs_avxvnni},
    {int8_kernels_avx2, cpu_runs_avx2},
#endif
#if defined(VEDET_ARM_KERNELS)
    {int8_kernels_i8mm, cpu_runs_i8mm},
    {int8_kernels_dotprod, cpu_runs_dotprod},
    {int8_kernels_neon, cpu_runs_neon},
#endif
    {int8_kernels_scalar, always},
};
constexpr int kNumBackends = sizeof(kBackends) / sizeof(kBackends[0]);

}  // namespace

int int8_backend_count() { return kNumBackends; }
const Int8Kernels& int8_backend_table(int i) {
  return i >= 0 && i < kNumBackends ? kBackends[i].table() : int8_kernels_scalar();
}

const char* int8_backend_name(int i) {
  return i >= 0 && i < kNumBackends ? kBackends[i].table().name : nullptr;
}

const Int8Kernels* select_int8_kernels(const char* name, const char** why) {
  const CpuFeatures& f = cpu_features();
  if (name == nullptr || name[0] == '\0' || std::strcmp(name, "auto") == 0) {
    for (const Backend& b : kBackends)
      if (b.runs(f)) return &b.table();
    return &int8_kernels_scalar();
  }
  for (const Backend& b : kBackends) {
    if (std::strcmp(name, b.table().name) != 0) continue;
    if (!b.runs(f)) {
      if (why) *why = "this CPU lacks the instructions of that backend";
      return nullptr;
    }
    return &b.table();
  }
  if (why) *why = "no int8 backend of that name in this build";
  return nullptr;
}

}  // namespace kernels
}  // namespace vedet
