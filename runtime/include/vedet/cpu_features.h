// What the running CPU can execute, detected once (cpuid + XGETBV on x86, getauxval HWCAP on
// aarch64 Linux). Kernels are chosen from this, never from compile-time flags alone.
#pragma once
#include <string>

namespace vedet {

struct CpuFeatures {
  // x86
  bool avx2 = false, fma = false;
  bool avx512f = false, avx512bw = false, avx512dq = false, avx512vl = false;
  bool avx512vnni = false, avxvnni = false;
  // aarch64
  bool neon = false, dotprod = false, i8mm = false;

  std::string describe() const;  // e.g. "avx2 fma avx512f ... avx512vnni"
};

const CpuFeatures& cpu_features();

}  // namespace vedet
