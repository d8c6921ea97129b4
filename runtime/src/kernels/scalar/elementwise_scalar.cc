// Reference element-wise kernels. Define the result.
#include "../elementwise.h"

namespace vedet {
namespace kernels {

void add_s16s16_s16_scalar(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                           int16_t* out) {
  for (size_t i = 0; i < n; ++i)
    out[i] = static_cast<int16_t>(quant::requantize_dual_clamped(
        int32_t(a[i]) - p.a_zero_point, int32_t(b[i]) - p.b_zero_point, p.multiplier,
        p.out_zero_point, -32768, 32767));
}

void layernorm_s16s16_scalar(const int16_t* in, int rows, const quant::LayerNormParams& p,
                             int16_t* out) {
  const size_t c = static_cast<size_t>(p.channels);
  for (int r = 0; r < rows; ++r) quant::layernorm(in + r * c, out + r * c, p);
}

void fourier_s8_scalar(const int64_t* g, int d, const int64_t* freq, int bands,
                       const int8_t* sin_table, int8_t* out) {
  constexpr uint32_t kMask = kSinTableSize - 1;
  constexpr uint32_t kQuarter = kSinTableSize / 4;
  for (int j = 0; j < d; ++j)
    for (int b = 0; b < bands; ++b) {
      // g (Q.30) * f (Q.24) = g f 2^54; the phase g f / 2 turns in 2^-32 units is g f 2^31.
      const int64_t prod = g[j] * freq[b];
      const uint32_t turns = static_cast<uint32_t>(
          static_cast<uint64_t>((prod + (int64_t(1) << 22)) >> 23));
      const uint32_t idx = ((turns + (uint32_t(1) << 15)) >> 16) & kMask;
      out[j * bands + b] = sin_table[idx];
      out[d * bands + j * bands + b] = sin_table[(idx + kQuarter) & kMask];
    }
}

}  // namespace kernels
}  // namespace vedet
