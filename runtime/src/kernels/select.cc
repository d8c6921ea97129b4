// The backend tables and their run-time selection. Compiled with the baseline flags only: it
// reads the CPU's features and hands out function pointers, and never executes a SIMD kernel.
#include <cstring>

#include "int8_kernels.h"
#include "vedet/cpu_features.h"

// VEDET_SCALAR_KERNELS_ONLY: a build of the runtime without the SIMD translation units (the
// loader's fuzzer, compiled file by file with sanitizers).
#if !defined(VEDET_SCALAR_KERNELS_ONLY) && defined(__x86_64__)
#define VEDET_X86_KERNELS 1
#elif !defined(VEDET_SCALAR_KERNELS_ONLY) && defined(__aarch64__)
#define VEDET_ARM_KERNELS 1
#endif

#if defined(VEDET_X86_KERNELS)
#include "x86/attention_x86.h"
#include "x86/gemm_x86.h"
#elif defined(VEDET_ARM_KERNELS)
#include "arm/kernels_arm.h"
#endif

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
      gemm_s16s16_requant_scalar,
      gemm_s16s16_requant_s16_scalar,
      gemm_s16s8_s64_scalar,
      attention_s8_scalar,
      attention_s16_scalar,
      add_s16s16_s16_scalar,
      layernorm_s16s16_scalar,
  };
  return t;
}

namespace {

#if defined(VEDET_X86_KERNELS)
const Int8Kernels* avx2_table() {
  static const Int8Kernels t = {
      "avx2",
      gemm_s8s8_s32_avx2,
      gemm_s8s8_requant_avx2,
      gemm_s8s8_requant_s16_avx2,
      gemm_dual_s8s8_requant_avx2,
      gemm_dual_s8s8_requant_s16_avx2,
      gemm_s16s8_requant_avx2,
      gemm_s16s8_requant_s16_avx2,
      gemm_s16s16_requant_avx2,
      gemm_s16s16_requant_s16_avx2,
      gemm_s16s8_s64_avx2,
      attention_s8_avx2,
      attention_s16_avx2,
      add_s16s16_s16_avx2,
      layernorm_s16s16_avx2,
  };
  return &t;
}
// AVX-VNNI (VEX-encoded vpdpbusd / vpdpwssd on 256-bit registers, e.g. Alder Lake without
// AVX-512): its own GEMMs, AVX2's attention.
const Int8Kernels* avxvnni_table() {
  static const Int8Kernels t = {
      "avxvnni",
      gemm_s8s8_s32_avxvnni,
      gemm_s8s8_requant_avxvnni,
      gemm_s8s8_requant_s16_avxvnni,
      gemm_dual_s8s8_requant_avxvnni,
      gemm_dual_s8s8_requant_s16_avxvnni,
      gemm_s16s8_requant_avxvnni,
      gemm_s16s8_requant_s16_avxvnni,
      gemm_s16s16_requant_avxvnni,
      gemm_s16s16_requant_s16_avxvnni,
      gemm_s16s8_s64_avxvnni,
      attention_s8_avx2,
      attention_s16_avx2,
      add_s16s16_s16_avxvnni,
      layernorm_s16s16_avxvnni,
  };
  return &t;
}
const Int8Kernels* avx512vnni_table() {
  static const Int8Kernels t = {
      "avx512vnni",
      gemm_s8s8_s32_avx512vnni,
      gemm_s8s8_requant_avx512vnni,
      gemm_s8s8_requant_s16_avx512vnni,
      gemm_dual_s8s8_requant_avx512vnni,
      gemm_dual_s8s8_requant_s16_avx512vnni,
      gemm_s16s8_requant_avx512vnni,
      gemm_s16s8_requant_s16_avx512vnni,
      gemm_s16s16_requant_avx512vnni,
      gemm_s16s16_requant_s16_avx512vnni,
      gemm_s16s8_s64_avx512vnni,
      attention_s8_avx512vnni,
      attention_s16_avx512vnni,
      add_s16s16_s16_avx512vnni,
      layernorm_s16s16_avx512vnni,
  };
  return &t;
}
bool has_avx2(const CpuFeatures& f) { return f.avx2 && f.fma; }
bool has_avxvnni(const CpuFeatures& f) { return has_avx2(f) && f.avxvnni; }
bool has_avx512vnni(const CpuFeatures& f) {
  return has_avx2(f) && f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl && f.avx512vnni;
}
#endif

#if defined(VEDET_ARM_KERNELS)
// NEON (armv8.0): every aarch64 core. The int16-input GEMMs, the int16 attention and the adds
// are NEON on every ARM backend (smlal is as fast as anything dotprod or i8mm offer there).
const Int8Kernels* neon_table() {
  static const Int8Kernels t = {
      "neon",
      gemm_s8s8_s32_neon,
      gemm_s8s8_requant_neon,
      gemm_s8s8_requant_s16_neon,
      gemm_dual_s8s8_requant_neon,
      gemm_dual_s8s8_requant_s16_neon,
      gemm_s16s8_requant_neon,
      gemm_s16s8_requant_s16_neon,
      gemm_s16s16_requant_neon,
      gemm_s16s16_requant_s16_neon,
      gemm_s16s8_s64_neon,
      attention_s8_neon,
      attention_s16_neon,
      add_s16s16_s16_neon,
      layernorm_s16s16_neon,
  };
  return &t;
}
const Int8Kernels* dotprod_table() {
  static const Int8Kernels t = [] {
    Int8Kernels k = *neon_table();
    k.name = "dotprod";
    k.gemm_s8s8_s32 = gemm_s8s8_s32_dotprod;
    k.gemm_s8s8_requant = gemm_s8s8_requant_dotprod;
    k.gemm_s8s8_requant_s16 = gemm_s8s8_requant_s16_dotprod;
    k.gemm_dual_s8s8_requant = gemm_dual_s8s8_requant_dotprod;
    k.gemm_dual_s8s8_requant_s16 = gemm_dual_s8s8_requant_s16_dotprod;
    k.attention_s8 = attention_s8_dotprod;
    return k;
  }();
  return &t;
}
// i8mm: smmla for the int8 GEMMs, dotprod's int8 attention (so it needs both features).
const Int8Kernels* i8mm_table() {
  static const Int8Kernels t = [] {
    Int8Kernels k = *dotprod_table();
    k.name = "i8mm";
    k.gemm_s8s8_s32 = gemm_s8s8_s32_i8mm;
    k.gemm_s8s8_requant = gemm_s8s8_requant_i8mm;
    k.gemm_s8s8_requant_s16 = gemm_s8s8_requant_s16_i8mm;
    k.gemm_dual_s8s8_requant = gemm_dual_s8s8_requant_i8mm;
    k.gemm_dual_s8s8_requant_s16 = gemm_dual_s8s8_requant_s16_i8mm;
    return k;
  }();
  return &t;
}
bool has_neon(const CpuFeatures& f) { return f.neon; }
bool has_dotprod(const CpuFeatures& f) { return f.neon && f.dotprod; }
bool has_i8mm(const CpuFeatures& f) { return f.neon && f.dotprod && f.i8mm; }
#endif

struct Backend {
  const char* name;
  const Int8Kernels* (*table)();
  bool (*runs)(const CpuFeatures&);  // the CPU has every instruction the table uses
};

const Int8Kernels* scalar_table() { return &int8_kernels_scalar(); }
bool always(const CpuFeatures&) { return true; }

// Best first.
const Backend kBackends[] = {
#if defined(VEDET_X86_KERNELS)
    {"avx512vnni", avx512vnni_table, has_avx512vnni},
    {"avxvnni", avxvnni_table, has_avxvnni},
    {"avx2", avx2_table, has_avx2},
#endif
#if defined(VEDET_ARM_KERNELS)
    {"i8mm", i8mm_table, has_i8mm},
    {"dotprod", dotprod_table, has_dotprod},
    {"neon", neon_table, has_neon},
#endif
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
