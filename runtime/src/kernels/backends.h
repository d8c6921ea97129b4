// The backends' kernel tables, one per backend, each defined beside its kernels and compiled
// with the baseline flags (a table only takes its kernels' addresses), and the CPU check that
// says whether a core can run every instruction the table's kernels use. select.cc lists them.
#pragma once
#include "int8_kernels.h"
#include "vedet/cpu_features.h"

namespace vedet {
namespace kernels {

#if defined(__x86_64__)
const Int8Kernels& int8_kernels_avx2();        // x86/backends_x86.cc
const Int8Kernels& int8_kernels_avxvnni();
const Int8Kernels& int8_kernels_avx512vnni();
bool cpu_runs_avx2(const CpuFeatures& f);
bool cpu_runs_avxvnni(const CpuFeatures& f);
bool cpu_runs_avx512vnni(const CpuFeatures& f);
#elif defined(__aarch64__)
const Int8Kernels& int8_kernels_neon();        // arm/backends_arm.cc
const Int8Kernels& int8_kernels_dotprod();
const Int8Kernels& int8_kernels_i8mm();
bool cpu_runs_neon(const CpuFeatures& f);
bool cpu_runs_dotprod(const CpuFeatures& f);
bool cpu_runs_i8mm(const CpuFeatures& f);
#endif

}  // namespace kernels
}  // namespace vedet
