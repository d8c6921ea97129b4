// The aarch64 backends' kernel tables (the entry-by-entry map is in kernels_arm.h).
#include "../backends.h"
#include "kernels_arm.h"

namespace vedet {
namespace kernels {

// NEON (armv8.0): every aarch64 core, every entry. The int16-input GEMMs, the int16 attention,
// the adds and LayerNorm stay NEON on every ARM backend (smlal is as fast as anything dotprod or
// i8mm offer there).
const Int8Kernels& int8_kernels_neon() {
  static const Int8Kernels t = VEDET_INT8_FULL_TABLE(neon);
  return t;
}

// dotprod (armv8.2 sdot): the int8 GEMMs, the int8 attention's scores and both attentions' P.V.
const Int8Kernels& int8_kernels_dotprod() {
  static const Int8Kernels t = [] {
    Int8Kernels k = int8_kernels_neon();
    k.name = "dotprod";
    k.gemm_s8s8_s32 = gemm_s8s8_s32_dotprod;
    k.gemm_s8s8_requant = gemm_s8s8_requant_dotprod;
    k.gemm_s8s8_requant_s16 = gemm_s8s8_requant_s16_dotprod;
    k.gemm_dual_s8s8_requant = gemm_dual_s8s8_requant_dotprod;
    k.gemm_dual_s8s8_requant_s16 = gemm_dual_s8s8_requant_s16_dotprod;
    k.attention_s8 = attention_s8_dotprod;
    k.attention_s16 = attention_s16_dotprod;
    return k;
  }();
  return t;
}

// i8mm (armv8.6 smmla) for the int8 GEMMs, dotprod's attentions (so it needs both features).
const Int8Kernels& int8_kernels_i8mm() {
  static const Int8Kernels t = [] {
    Int8Kernels k = int8_kernels_dotprod();
    k.name = "i8mm";
    k.gemm_s8s8_s32 = gemm_s8s8_s32_i8mm;
    k.gemm_s8s8_requant = gemm_s8s8_requant_i8mm;
    k.gemm_s8s8_requant_s16 = gemm_s8s8_requant_s16_i8mm;
    k.gemm_dual_s8s8_requant = gemm_dual_s8s8_requant_i8mm;
    k.gemm_dual_s8s8_requant_s16 = gemm_dual_s8s8_requant_s16_i8mm;
    return k;
  }();
  return t;
}

bool cpu_runs_neon(const CpuFeatures& f) { return f.neon; }
bool cpu_runs_dotprod(const CpuFeatures& f) { return f.neon && f.dotprod; }
bool cpu_runs_i8mm(const CpuFeatures& f) { return f.neon && f.dotprod && f.i8mm; }

}  // namespace kernels
}  // namespace vedet
