// Element-wise int8 kernels of the decoder: the residual add and the integer Fourier encoding.
#pragma once
#include <cstddef>
#include <cstdint>

#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"

namespace vedet {
namespace kernels {

// Residual add into int16 (the LayerNorm input): per element
//   out = clamp(requantize_dual(a - za, b - zb, m) + zo, -32768, 32767)
// One rounding of the exact sum of the two rescaled terms. a is the int16 residual stream, b
// the int16 output of the sublayer (or the query encoding, for x + query_pos).
struct AddParams {
  quant::DualMultiplier multiplier;  // s_a / s_out, s_b / s_out
  int32_t a_zero_point = 0, b_zero_point = 0, out_zero_point = 0;
};
void add_s16s16_s16_scalar(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                           int16_t* out);

// Integer LayerNorm of `rows` contiguous rows of p.channels int16 values into int16: every row
// by quant::layernorm's recipe (quant/layernorm.h), which defines the result. The SIMD versions
// vectorise S1, S2 and the per-element part; the per-row rsqrt stays the scalar
// quant::layernorm_row_multiplier. Preconditions: p.input_bits == 16, channels in [1, 2048];
// out may equal in (each element is read before it is written).
void layernorm_s16s16_scalar(const int16_t* in, int rows, const quant::LayerNormParams& p,
                             int16_t* out);

// Integer Fourier encoding (docs/inference.md, "Token geometry and positional encoding"): for d input values g_j (fixed point
// Q.30 in int64, |g_j| < 8) and bands frequencies f_k (fixed point Q.24 in int64, f_k < 64),
//   out[j * bands + k]            = sin_table[idx(g_j f_k)]          (sin(pi g_j f_k))
//   out[d * bands + j * bands + k] = sin_table[idx(g_j f_k) + 2^14]  (cos)
// where the phase g f / 2 in turns is taken to 2^-32 turn units, U = (g f + 2^22) >> 23 mod 2^32,
// and idx(U) = ((U + 2^15) >> 16) mod 2^16. sin_table[i] = round(127 sin(2 pi i / 2^16)) comes
// from the model file; the output has scale 1/127.
constexpr int kSinTableBits = 16;
constexpr int kSinTableSize = 1 << kSinTableBits;
constexpr int kFourierFreqFracBits = 24;
constexpr int kGeomFracBits = 30;
void fourier_s8_scalar(const int64_t* g, int d, const int64_t* freq, int bands,
                       const int8_t* sin_table, int8_t* out);

}  // namespace kernels
}  // namespace vedet
