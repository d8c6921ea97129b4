#include <cstring>

#include "float_kernels.h"
#include "vedet/cpu_features.h"

namespace vedet {
namespace fp {

const FloatKernels* select_float_kernels(const char* name) {
  const bool any = name == nullptr || name[0] == '\0' || std::strcmp(name, "auto") == 0;
#if defined(__x86_64__) && !defined(VEDET_SCALAR_KERNELS_ONLY)
  const CpuFeatures& f = cpu_features();
  const bool has512 = f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl && f.fma;
  const bool has2 = f.avx2 && f.fma;
  if (any) {
    if (has512) return &float_kernels_avx512();
    if (has2) return &float_kernels_avx2();
    return &float_kernels_generic();
  }
  if (std::strcmp(name, "avx512") == 0) return has512 ? &float_kernels_avx512() : nullptr;
  if (std::strcmp(name, "avx2") == 0) return has2 ? &float_kernels_avx2() : nullptr;
#else
  if (any) return &float_kernels_generic();
#endif
  if (std::strcmp(name, "generic") == 0) return &float_kernels_generic();
  return nullptr;
}

}  // namespace fp
}  // namespace vedet
