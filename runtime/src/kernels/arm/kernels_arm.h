// aarch64 SIMD versions of the int8 kernels: three backends, each bit-exact against the scalar
// reference kernels (gemm.h, attention.h, elementwise.h) on every input that satisfies their
// documented preconditions.
//
//   neon     armv8.0 Advanced SIMD (every Cortex-A53 has it): s8 x s8 by smull/smlal pairs in
//            int16 (|w| <= 127 makes two products fit) and sadalp into int32; s16 x s8 by
//            smlal (int16 x int16 -> int32, weights sign-extended) over k-chunks of 512, then
//            int64; s16 x s16 (12-bit int16 weights) by smlal on ld2-deinterleaved weights
//            over k-chunks of 32, then int64; attention with int16 smlal scores and P.V;
//            vectorised softmax_exp.
//   dotprod  armv8.2 sdot for the s8 x s8 GEMMs, the int8 attention scores and both
//            attentions' P.V (e_j split into two bytes, see attention_dotprod.cc).
//   i8mm     armv8.6 smmla for the s8 x s8 GEMMs (the canonical 16 lanes x 4 bytes packing
//            turned into smmla's 2 x 8 operands with one zip1/zip2 per pair of k-groups).
//
// Which function each backend's table uses (functions a backend does not improve on are not
// duplicated):
//
//   entry                        neon                dotprod              i8mm
//   gemm_s8s8_s32                _neon               _dotprod             _i8mm
//   gemm_s8s8_requant            _neon               _dotprod             _i8mm
//   gemm_s8s8_requant_s16        _neon               _dotprod             _i8mm
//   gemm_dual_s8s8_requant       _neon               _dotprod             _i8mm
//   gemm_dual_s8s8_requant_s16   _neon               _dotprod             _i8mm
//   gemm_s16s8_requant           _neon               _neon                _neon
//   gemm_s16s8_requant_s16       _neon               _neon                _neon
//   gemm_s16s16_requant          _neon               _neon                _neon
//   gemm_s16s16_requant_s16      _neon               _neon                _neon
//   gemm_s16s8_s64               _neon               _neon                _neon
//   attention_s8                 _neon               _dotprod             _dotprod (*)
//   attention_s16                _neon               _dotprod             _dotprod
//   add_s16s16_s16               _neon               _neon                _neon
//
// (*) the i8mm table uses dotprod's int8 attention, so it must be selected only when the CPU has
// dotprod as well as i8mm (every core shipping i8mm has dotprod; check both HWCAP bits).
// int16 x int16 products (s16 GEMMs, 13-bit attention scores) have no dotprod/i8mm instruction
// in Advanced SIMD: smlal is the best on every backend. P.V with int16 e_j in [0, 32767] is
// the exception: e = 256 eh + el with both bytes small enough for sdot (attention_dotprod.cc).
//
// Everything here is compiled with the baseline -march=armv8-a; the dotprod and i8mm functions
// carry __attribute__((target("arch=armv8.2-a+dotprod"))) / target("arch=armv8.2-a+i8mm") on
// their own bodies, so no sdot / smmla instruction exists outside them (never call one on a CPU
// without the feature: SIGILL).
#pragma once
#include <cstddef>
#include <cstdint>

#include "../attention.h"
#include "../elementwise.h"
#include "../gemm.h"

namespace vedet {
namespace kernels {

// ---- neon (armv8.0) ----
void gemm_s8s8_s32_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc);
void gemm_s8s8_requant_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_dual_s8s8_requant_neon(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                 const int8_t* packed_w, int n, const DualRequantParams& p,
                                 int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_neon(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_requant_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                             const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s8_requant_s16_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                 int n, const RequantParams& p, int16_t* c, int ldc);
// int16 weights (gemm.h's int16 packing, |w| <= kWeight16Max): plain armv8.0, every ARM
// backend's table uses these two.
void gemm_s16s16_requant_neon(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s16_requant_s16_neon(const int16_t* a, int m, int k, int lda,
                                  const int16_t* packed_w, int n, const RequantParams& p,
                                  int16_t* c, int ldc);
void gemm_s16s8_s64_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                         int64_t* c, int ldc);
void attention_s8_neon(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* scratch);
void attention_s16_neon(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* scratch);
void add_s16s16_s16_neon(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                         int16_t* out);
void layernorm_s16s16_neon(const int16_t* in, int rows, const quant::LayerNormParams& p,
                           int16_t* out);

// ---- dotprod (armv8.2 sdot) ----
void gemm_s8s8_s32_dotprod(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                           int32_t* c, int ldc);
void gemm_s8s8_requant_dotprod(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_dotprod(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_dual_s8s8_requant_dotprod(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                    int k, const int8_t* packed_w, int n,
                                    const DualRequantParams& p, int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_dotprod(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                        int k, const int8_t* packed_w, int n,
                                        const DualRequantParams& p, int16_t* c, int ldc);
void attention_s8_dotprod(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                          const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                          int16_t* out, int ldo, void* scratch);
void attention_s16_dotprod(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                           const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                           int16_t* out, int ldo, void* scratch);

// ---- i8mm (armv8.6 smmla) ----
void gemm_s8s8_s32_i8mm(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc);
void gemm_s8s8_requant_i8mm(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_i8mm(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_dual_s8s8_requant_i8mm(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                 const int8_t* packed_w, int n, const DualRequantParams& p,
                                 int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_i8mm(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc);

// ---------------------------------------------------------------------------------------------
// Shared pieces of the three backends (defined in the neon translation units, baseline code
// callable from every backend). Not table entries.
// ---------------------------------------------------------------------------------------------
namespace arm_detail {

// Requantisation epilogue of one 16-channel block of int32 accumulators, prepared once per
// block (channels past n padded with zeros). Exactly gemm_scalar.cc's
//   clamp(requantize_wide(acc + bias, M) + zp, lo, hi)   (single)
//   clamp(requantize_dual_wide(acc_a + bias, acc_b, M) + zp, lo, hi)   (dual)
// with 64-bit lanes: smull / smlal and srshl by -n (exactly (x + 2^(n-1)) >> n).
struct RequantBlock {
  int32_t bias[16];
  int32_t mult[16];
  int64_t neg_shift[16];
  int32_t zp, lo, hi;
};
struct DualBlock {
  int32_t bias[16];
  int32_t ma[16], mb[16];
  int64_t neg_shift[16];
  int32_t zp, lo, hi;
};
void prepare_requant_block(const RequantParams& p, int o0, int nn, RequantBlock* b);
void prepare_dual_block(const DualRequantParams& p, int o0, int nn, DualBlock* b);
// acc: 16 accumulators of one row; writes c[0..nn).
void store_requant_s8(const RequantBlock& b, const int32_t* acc, int8_t* c, int nn);
void store_requant_s16(const RequantBlock& b, const int32_t* acc, int16_t* c, int nn);
void store_dual_s8(const DualBlock& b, const int32_t* acc_a, const int32_t* acc_b, int8_t* c,
                   int nn);
void store_dual_s16(const DualBlock& b, const int32_t* acc_a, const int32_t* acc_b, int16_t* c,
                    int nn);

// The fused attention driver (attention_neon.cc): the one pass over key tiles, the
// vectorised softmax_exp and the output rounding; the backend supplies the key-tile packing,
// the score kernel, the value-tile packing and the P.V kernel.
// Head dimensions of the driver: every documented one (int8: 1..256, int16: 1..128); the entry
// points hand larger ones to the scalar kernel.
constexpr int kMaxHeadDim = 256;
struct AttentionOps {
  // Keys [j0, j0 + n) of k (row stride ldk, elements of the backend's input type) into `tile`
  // (at most 4 * hd16 * kAttentionKeyTile bytes), zero rows up to a multiple of 4 keys.
  void (*pack_k)(const void* k, int ldk, int j0, int n, int hd, void* tile);
  // One query row into qbuf (at most 2 * kMaxHeadDim bytes), zero padded.
  void (*pack_q)(const void* q_row, int hd, void* qbuf);
  // scores[j] = q . k_j for j in [0, nk4) (nk4 a multiple of 4) of the packed tile.
  void (*scores)(const void* qbuf, const void* tile, int nk4, int hd, int32_t* scores);
  // Values [j0, j0 + n) of v (row stride ldv) into `tile` (at most 4 * hd16 *
  // kAttentionKeyTile bytes, 8-byte aligned).
  void (*pack_v)(const int8_t* v, int ldv, int j0, int n, int hd, void* tile);
  // acc64[0, hd8) += sum_j e[j] v_j over the packed tile's n keys (e zero from n up to a
  // multiple of 16; every e in [0, 32767]).
  void (*pv)(const int16_t* e, int n, const void* tile, int hd, int64_t* acc64);
};
void attention_driver(const void* q, size_t q_row_bytes, int rows, const void* k, int ldk,
                      const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                      int16_t* out, int ldo, void* scratch, const AttentionOps& ops);

// Test hooks of the driver's vectorised exp: e[j] = quant::softmax_exp2(u[j], prob_one) (the
// exponential itself, on any u), and e[j] = quant::softmax_exp(scores[j], row_max, p) for j in
// [0, n), returning sum_j e[j].
void softmax_exp2_neon(const uint32_t* u, int n, int32_t prob_one, int32_t* e);
int64_t softmax_exp_row_neon(const int32_t* scores, int n, int32_t row_max,
                             const quant::SoftmaxParams& p, int16_t* e);

}  // namespace arm_detail

}  // namespace kernels
}  // namespace vedet
