// Fused int8 attention of one head over a block of query rows, in one pass over key tiles
// (quantization.md: the queries x tokens score matrix is never materialised).
//
// Per query row r, with s_j = sum_i q[r][i] k[j][i] (int32, real scale s_q s_k / sqrt(d)), per
// tile t of kAttentionKeyTile consecutive keys, in order (quant/softmax.h, one-pass):
//   M_t = max(M_{t-1}, max_{j in t} s_j); f = softmax_rescale_factor(M_{t-1}, M_t)
//   l = softmax_rescale(l, f) + sum_j e_j, acc[i] = softmax_rescale(acc[i], f) + sum_j e_j v[j][i]
//   with e_j = quant::softmax_exp(s_j, M_t) (int16, P at the maximum) and the tile's sum of
//   e_j v_j in int32 (<= kAttentionMaxKeyTile keys)
//   out[r][i] = clamp(requantize_i64(acc[i], softmax_output_multiplier(l, out_base)) + zp)
// The output is int16 (the query side of the decoder is int16). The tile size is part of the
// definition (the model file's attention_key_tile); Q, K, V are symmetric int8 (zero point 0).
#pragma once
#include <cstddef>
#include <cstdint>

#include "vedet/quant/softmax.h"

namespace vedet {
namespace kernels {

// An int32 partial sum of e_j v_j holds 512 keys: 512 * 32767 * 128 < 2^31.
constexpr int kAttentionMaxKeyTile = 512;
constexpr int kAttentionKeyTile = quant::kSoftmaxKeyTile;  // the definition's T

struct AttentionParams {
  quant::SoftmaxParams softmax;     // scores -> e_j
  quant::QuantMultiplier out_base;  // s_v / s_out (< 2^29, see prepare_softmax_output)
  int32_t out_zero_point = 0;
};

// Q and K in int16 with at most 13 significant bits (|q|, |k| <= kAttentionQk16Max; the
// converter's clamps and the loader guarantee it), head dimension <= kAttentionMaxHeadDim16:
// the scores then fit int32 (128 * 4095^2 < 2^31). Measured to matter (docs/quantization.md):
// int8 queries lose most of the detection agreement at 0.5 m.
constexpr int32_t kAttentionQk16Max = 4095;
constexpr int kAttentionMaxHeadDim16 = 128;

// Scratch bytes that any backend's attention may use for `rows` query rows of head dimension
// hd (64-byte aligned base): per row an int64 accumulator of hd, an int32 score tile, the row
// maximum and sum; and one key tile and one value tile repacked in any layout of up to 4 bytes
// per element, rounded up to 16 elements (SIMD kernels pack the tile they stream, so the
// caller's K and V stay plain [tokens][hd] and every backend reads the same buffers).
size_t attention_scratch_bytes(int rows, int hd);

// q: rows x hd (row stride ldq); k, v: tokens x hd (row strides ldk, ldv); out: rows x hd (row
// stride ldo). scratch: attention_scratch_bytes(rows, hd) bytes, 8-byte aligned.
void attention_s8_scalar(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                         const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                         int16_t* out, int ldo, void* scratch);
// The same with int16 (13-bit) Q and K.
void attention_s16_scalar(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                          const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                          int16_t* out, int ldo, void* scratch);

}  // namespace kernels
}  // namespace vedet
