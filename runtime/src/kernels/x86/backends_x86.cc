// The x86 backends' kernel tables. Compiled with the baseline flags: this file only takes the
// kernels' addresses (each kernel's translation unit has its own -m flags).
#include "../backends.h"
#include "attention_x86.h"
#include "gemm_x86.h"

namespace vedet {
namespace kernels {

// AVX2 (Haswell and later; with FMA): every entry.
const Int8Kernels& int8_kernels_avx2() {
  static const Int8Kernels t = VEDET_INT8_FULL_TABLE(avx2);
  return t;
}

// AVX-VNNI (VEX-encoded vpdpbusd / vpdpwssd on 256-bit registers, e.g. Alder Lake without
// AVX-512): its own GEMMs, adds, LayerNorm and attention; AVX2's other entries.
const Int8Kernels& int8_kernels_avxvnni() {
  static const Int8Kernels t = [] {
    Int8Kernels k = int8_kernels_avx2();
    k.name = "avxvnni";
    k.gemm_s8s8_s32 = gemm_s8s8_s32_avxvnni;
    k.gemm_s8s8_requant = gemm_s8s8_requant_avxvnni;
    k.gemm_s8s8_requant_s16 = gemm_s8s8_requant_s16_avxvnni;
    k.gemm_dual_s8s8_requant = gemm_dual_s8s8_requant_avxvnni;
    k.gemm_dual_s8s8_requant_s16 = gemm_dual_s8s8_requant_s16_avxvnni;
    k.gemm_s16s8_requant = gemm_s16s8_requant_avxvnni;
    k.gemm_s16s8_requant_s16 = gemm_s16s8_requant_s16_avxvnni;
    k.gemm_s16s16_requant = gemm_s16s16_requant_avxvnni;
    k.gemm_s16s16_requant_s16 = gemm_s16s16_requant_s16_avxvnni;
    k.gemm_s16s8_s64 = gemm_s16s8_s64_avxvnni;
    k.add_s16s16_s16 = add_s16s16_s16_avxvnni;
    k.layernorm_s16s16 = layernorm_s16s16_avxvnni;
    k.attention_s8 = attention_s8_avxvnni;
    k.attention_s16 = attention_s16_avxvnni;
    return k;
  }();
  return t;
}

// AVX-512 VNNI (F, BW, DQ, VL and VNNI: Cascade Lake, Ice Lake, Zen 4 and later): every entry.
const Int8Kernels& int8_kernels_avx512vnni() {
  static const Int8Kernels t = VEDET_INT8_FULL_TABLE(avx512vnni);
  return t;
}

bool cpu_runs_avx2(const CpuFeatures& f) { return f.avx2 && f.fma; }
bool cpu_runs_avxvnni(const CpuFeatures& f) { return cpu_runs_avx2(f) && f.avxvnni; }
bool cpu_runs_avx512vnni(const CpuFeatures& f) {
  return cpu_runs_avx2(f) && f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl && f.avx512vnni;
}

}  // namespace kernels
}  // namespace vedet
