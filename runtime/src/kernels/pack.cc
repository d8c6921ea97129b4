#include <cstring>

#include "gemm.h"

namespace vedet {
namespace kernels {

void pack_weights_s8(const int8_t* w, int n, int k, int8_t* packed) {
  std::memset(packed, 0, packed_weight_bytes(n, k));
  const int kgroups = packed_k(k) / kPackK;
  for (int o = 0; o < n; ++o)
    for (int i = 0; i < k; ++i) {
      const int nb = o / kPackN, lane = o % kPackN, kg = i / kPackK, j = i % kPackK;
      packed[((static_cast<size_t>(nb) * kgroups + kg) * kPackN + lane) * kPackK + j] =
          w[static_cast<size_t>(o) * k + i];
    }
}

void pack_weights_s16(const int16_t* w, int n, int k, int16_t* packed) {
  std::memset(packed, 0, sizeof(int16_t) * packed_weight16_elems(n, k));
  const int kpairs = packed_k16(k) / kPackK16;
  for (int o = 0; o < n; ++o)
    for (int i = 0; i < k; ++i) {
      const int nb = o / kPackN, lane = o % kPackN, kp = i / kPackK16, j = i % kPackK16;
      packed[((static_cast<size_t>(nb) * kpairs + kp) * kPackN + lane) * kPackK16 + j] =
          w[static_cast<size_t>(o) * k + i];
    }
}

}  // namespace kernels
}  // namespace vedet
