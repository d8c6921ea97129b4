#include "peak.h"

#include "vedet/cpu_features.h"

namespace vedet {
namespace bench {

#if defined(__x86_64__)
uint64_t peak_avx2(uint64_t);
uint64_t peak_avxvnni(uint64_t);
uint64_t peak_avx512vnni(uint64_t);
#elif defined(__aarch64__)
uint64_t peak_neon(uint64_t);
uint64_t peak_dotprod(uint64_t);
uint64_t peak_i8mm(uint64_t);
#endif

std::vector<PeakLoop> peak_loops() {
  const CpuFeatures& f = cpu_features();
  std::vector<PeakLoop> v;
#if defined(__x86_64__)
  if (f.avx512f && f.avx512bw && f.avx512vnni)
    v.push_back({"avx512vnni", "vpdpbusd zmm (int8)", peak_avx512vnni});
  if (f.avxvnni) v.push_back({"avxvnni", "vpdpbusd ymm (int8)", peak_avxvnni});
  if (f.avx2) v.push_back({"avx2", "vpmaddwd+vpaddd ymm (int16)", peak_avx2});
#elif defined(__aarch64__)
  if (f.i8mm) v.push_back({"i8mm", "smmla (int8)", peak_i8mm});
  if (f.dotprod) v.push_back({"dotprod", "sdot (int8)", peak_dotprod});
  if (f.neon) v.push_back({"neon", "smlal (int16)", peak_neon});
#endif
  (void)f;
  return v;
}

}  // namespace bench
}  // namespace vedet
