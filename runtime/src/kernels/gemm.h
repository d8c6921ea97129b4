// int8 GEMM kernels of the int8 runtime. The scalar kernels in kernels/scalar/ define the
// result (rounding included); every SIMD kernel must equal them bit for bit.
#pragma once
#include <cstddef>
#include <cstdint>

#include "vedet/quant/requant.h"

namespace vedet {
namespace kernels {

// Canonical weight packing, written by the converter and read in place by every backend:
// output channels in blocks of kPackN, the reduction dimension in groups of kPackK bytes,
//   packed[((nb * kgroups + kg) * kPackN + lane) * kPackK + j] = W[nb * kPackN + lane][kg * kPackK + j]
// with zeros where n or k run out. One 64-byte row of the block is one AVX-512 VNNI operand
// (16 lanes x 4 bytes) and four NEON sdot operands (4 lanes x 4 bytes each).
constexpr int kPackN = 16;
constexpr int kPackK = 4;

inline int packed_k(int k) { return (k + kPackK - 1) / kPackK * kPackK; }
inline int packed_n(int n) { return (n + kPackN - 1) / kPackN * kPackN; }
inline size_t packed_weight_bytes(int n, int k) {
  return static_cast<size_t>(packed_n(n)) * static_cast<size_t>(packed_k(k));
}

// Host side: packs W [n x k] row-major into the canonical layout (packed_weight_bytes bytes).
void pack_weights_s8(const int8_t* w, int n, int k, int8_t* packed);

// W[o][i] read back from the canonical layout.
inline int8_t packed_weight_at(const int8_t* packed, int k, int o, int i) {
  const int kgroups = packed_k(k) / kPackK;
  const int nb = o / kPackN, lane = o % kPackN, kg = i / kPackK, j = i % kPackK;
  return packed[((static_cast<size_t>(nb) * kgroups + kg) * kPackN + lane) * kPackK + j];
}

// Requantisation fused into the GEMM's store: per output channel o,
//   out = clamp(requantize(acc + bias[o], multiplier[o]) + out_zero_point, out_min, out_max)
// where acc = sum_i a[i] * W[o][i] over the raw int8 values; the activation zero point is
// folded into bias by the converter (bias[o] = b_q[o] - a_zero_point * sum_i W[o][i]).
struct RequantParams {
  const int32_t* bias = nullptr;                       // [n]
  const quant::QuantMultiplier* multiplier = nullptr;  // [n]: s_a * s_w[o] / s_out
  int32_t out_zero_point = 0;
  int32_t out_min = -128, out_max = 127;               // e.g. out_min = zero point: fused ReLU
};

// c[m x n] (row stride ldc) = requant(a[m x k] (row stride lda) x W^T): the reference.
void gemm_s8s8_requant_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc);

// c[m x n] int32 accumulators (row stride ldc) = a x W^T, no requantisation.
void gemm_s8s8_s32_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                          int32_t* c, int ldc);

// Two inputs through the same weights, summed before one rounding: per output channel o,
//   out = clamp(requantize_dual(acc_a + bias[o], acc_b, multiplier[o]) + out_zero_point, lo, hi)
// with acc_a = sum_i a[i] W[o][i], acc_b = sum_i b[i] W[o][i]. This is K = W (X + P) computed as
// W X + W P with separate scales for the image features X and the positional encoding P (one
// scale for the sum would leave the features a handful of levels where P's range is larger).
// Both inputs are symmetric (zero point 0); bias is in acc_a's units.
struct DualRequantParams {
  const int32_t* bias = nullptr;                        // [n]
  const quant::DualMultiplier* multiplier = nullptr;    // [n]: s_a s_w[o] / s_out, s_b s_w[o] / s_out
  int32_t out_zero_point = 0;
  int32_t out_min = -128, out_max = 127;
};

// c[m x n] = requant_dual(a[m x k] x W^T, b[m x k] x W^T); a, b with row strides lda, ldb.
void gemm_dual_s8s8_requant_scalar(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                   int k, const int8_t* packed_w, int n,
                                   const DualRequantParams& p, int8_t* c, int ldc);
// The same with int16 outputs (13-bit attention keys).
void gemm_dual_s8s8_requant_s16_scalar(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                       int k, const int8_t* packed_w, int n,
                                       const DualRequantParams& p, int16_t* c, int ldc);

// int16 activations x int8 weights (the query side: the int16 residual stream, query
// encoding and attention outputs as inputs). Accumulated exactly in int64 and requantised with
// requantize_i64:
//   out = clamp(requantize_i64(acc + bias[o], multiplier[o]) + out_zero_point, lo, hi)
void gemm_s16s8_requant_scalar(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, const RequantParams& p, int8_t* c, int ldc);
// The same with int16 outputs (the sublayer outputs that feed the int16 residual adds).
void gemm_s16s8_requant_s16_scalar(const int16_t* a, int m, int k, int lda,
                                   const int8_t* packed_w, int n, const RequantParams& p,
                                   int16_t* c, int ldc);
// int8 x int8 with int16 outputs (requantize of the int32 accumulator).
void gemm_s8s8_requant_s16_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                  int n, const RequantParams& p, int16_t* c, int ldc);

// ---- int16 (12-bit) weights ----------------------------------------------------------------
// For the query-side projections, where int8 weights measurably cost accuracy
// (docs/quantization.md): weights are int16 with |w| <= kWeight16Max (12 significant bits), so
// that SIMD kernels can sum 16 int16 x int16 pairs exactly in an int32 lane before widening
// (16 * 2 * 32768 * 2047 < 2^31). The model loader checks the range.
// Canonical packing: the same blocks of kPackN output channels, the reduction dimension in
// pairs (4 bytes per lane, one 64-byte row = one AVX-512 vpdpwssd operand):
//   packed[((nb * kpairs + kp) * kPackN + lane) * 2 + j] = W[nb * kPackN + lane][kp * 2 + j]
constexpr int32_t kWeight16Max = 2047;
constexpr int kPackK16 = 2;

inline int packed_k16(int k) { return (k + kPackK16 - 1) / kPackK16 * kPackK16; }
inline size_t packed_weight16_elems(int n, int k) {
  return static_cast<size_t>(packed_n(n)) * static_cast<size_t>(packed_k16(k));
}
void pack_weights_s16(const int16_t* w, int n, int k, int16_t* packed);
inline int16_t packed_weight16_at(const int16_t* packed, int k, int o, int i) {
  const int kpairs = packed_k16(k) / kPackK16;
  const int nb = o / kPackN, lane = o % kPackN, kp = i / kPackK16, j = i % kPackK16;
  return packed[((static_cast<size_t>(nb) * kpairs + kp) * kPackN + lane) * kPackK16 + j];
}

// int16 activations x int16 weights, accumulated exactly in int64, requantised as
// gemm_s16s8_requant (requantize_i64 of acc + bias).
void gemm_s16s16_requant_scalar(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s16_requant_s16_scalar(const int16_t* a, int m, int k, int lda,
                                    const int16_t* packed_w, int n, const RequantParams& p,
                                    int16_t* c, int ldc);

// int64 accumulators of int16 x int8, no requantisation (heads leaving the integer domain).
void gemm_s16s8_s64_scalar(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                           int64_t* c, int ldc);
// The same with int16 (12-bit) weights: the heads' last layers under --int16 head-weights.
// Not in the per-backend table: the session calls this one kernel on every backend (the two
// heads' last layers have 10 output channels each, about 0.1% of the decoder's multiply-adds).
void gemm_s16s16_s64_scalar(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                            int n, int64_t* c, int ldc);

}  // namespace kernels
}  // namespace vedet
