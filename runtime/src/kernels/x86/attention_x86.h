// x86 SIMD versions of the fused streaming attention (attention.h). Each function has exactly
// the signature of its scalar reference and gives the same bytes on every input; only call one
// on a CPU with its instructions (vedet::cpu_features()):
//   *_avx2        avx2 fma
//   *_avxvnni     avx2 fma avxvnni
//   *_avx512vnni  avx512f avx512bw avx512dq avx512vl avx512vnni
// The scratch contract is attention.h's: attention_scratch_bytes(rows, hd) bytes, 8-byte aligned
// (64-byte alignment is faster, nothing more); nothing outside it or outside out's rows x hd is
// written. Parameters outside the vector path (a zero to_exp2 multiplier, a to_exp2 shift above
// 31, i.e. a scale below what prepare_softmax accepts, prob_one outside [1, 32767]) and hd < 1
// are handed to the scalar kernel, so every input gives the scalar result.
//
// Method (every backend; avxvnni is avx2's kernel with vpdpwssd for vpmaddwd + vpaddd), per
// chunk of <= 64 query rows (padded to a multiple of 4):
//   * Q is packed once as int16 pairs (q[2i], q[2i+1]) per int32; every key tile of
//     kAttentionKeyTile keys is packed into the scratch as int16 pairs of 16 (AVX-512) or 8
//     (AVX2) keys per register ("groups"), V as int16 pairs of two keys per dimension; K and V
//     of the next tile are prefetched while the current one is used. On AVX-512 and AVX-VNNI
//     int8 Q and K (attention_s8) are packed as byte quads instead: q + 128 unsigned, k signed,
//     with each key's offset -128 sum_i k_i, so that vpdpbusd multiplies 4 elements per lane
//     (half the instructions of int16 pairs).
//   * Q K^T is a register-blocked GEMM (4 rows x 4 groups with vpdpwssd or vpdpbusd, 4 rows x 2
//     groups with vpmaddwd + vpaddd, or vpdpwssd / vpdpbusd on AVX-VNNI), exact in int32 like
//     the reference's loop.
//   * one pass over the key tiles (quant/softmax.h): per block of 4 rows the tile's scores are
//     kept in scratch with their maxima; where a row's running maximum grows, its sum and int64
//     accumulators are rescaled (quant::softmax_rescale, scalar: rare); then quant::softmax_exp
//     is evaluated exactly (the score-to-exponent requantisation from 64-bit vpmuludq products,
//     then softmax_exp2's recipe in 32-bit lanes), four (AVX-512) or two (AVX2) vectors
//     interleaved; on AVX-512 the exponentials of one row block run inside the next block's
//     Q K^T loop.
//   * P V is a second register-blocked GEMM over int16 e_j pairs (8 or 4 rows x 16..64
//     dimensions) with int32 partial sums per tile (<= 256 keys), added into int64.
//   * Keys whose score difference d = s - max is below a threshold d0 have e_j = 0 by proof
//     (computed exactly per call from the recipe's bounds, see the .cc files): a vector of 16 (8)
//     keys below it is not exponentiated, and a block of 32 (16) keys with no key at or above it
//     in any row of a P V register block is not multiplied.
//   * The final requantisation per output element is the reference's scalar code.
#pragma once
#include <cstdint>

#include "../attention.h"
#include "vedet/quant/softmax.h"

namespace vedet {
namespace kernels {

void attention_s8_avx2(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* scratch);
void attention_s16_avx2(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* scratch);

void attention_s8_avxvnni(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                          const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                          int16_t* out, int ldo, void* scratch);
void attention_s16_avxvnni(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                           const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                           int16_t* out, int ldo, void* scratch);

void attention_s8_avx512vnni(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                             const int8_t* v, int ldv, int tokens, int hd,
                             const AttentionParams& p, int16_t* out, int ldo, void* scratch);
void attention_s16_avx512vnni(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                              const int8_t* v, int ldv, int tokens, int hd,
                              const AttentionParams& p, int16_t* out, int ldo, void* scratch);

// Test hooks: e[j] = the backend's vectorised evaluation of quant::softmax_exp(scores[j],
// row_max, p) for j < n, by the very code the kernel runs (including the d0 skip;
// scores above row_max are clamped to it first, as softmax_exp clamps d to 0). Returns false
// when p is outside the vector path (then e is computed by the scalar function).
bool softmax_exp_avx2(const int32_t* scores, int n, int32_t row_max,
                      const quant::SoftmaxParams& p, int32_t* e);
bool softmax_exp_avxvnni(const int32_t* scores, int n, int32_t row_max,
                         const quant::SoftmaxParams& p, int32_t* e);
bool softmax_exp_avx512vnni(const int32_t* scores, int n, int32_t row_max,
                            const quant::SoftmaxParams& p, int32_t* e);

// The exact skip threshold the kernels use: every score difference d = s - max < *d0 gives
// softmax_exp = 0 (proven from the recipe's bounds, not measured). False when p is outside the
// vector path. Both give the same value (the same scalar code, compiled in each backend's
// translation unit, so only call the one the CPU runs).
bool attention_exp_threshold_avx2(const quant::SoftmaxParams& p, int32_t* d0);
bool attention_exp_threshold_avxvnni(const quant::SoftmaxParams& p, int32_t* d0);
bool attention_exp_threshold_avx512vnni(const quant::SoftmaxParams& p, int32_t* d0);

}  // namespace kernels
}  // namespace vedet
