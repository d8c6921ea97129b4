// AVX-VNNI kernels (VEX-encoded vpdpbusd / vpdpwssd on ymm, 16 vector registers): the CPUs with
// AVX-VNNI but no AVX-512 (Alder Lake and later client cores). Loops and epilogues are the
// 256-bit ones of gemm_x86_impl.h; this file supplies the inner products.
#define VEDET_GEMM_X86_256 1
#include "gemm_x86.h"
#include "gemm_x86_impl.h"

namespace vedet {
namespace kernels {
namespace {

// acc += vpdpbusd / vpdpwssd (VEX) in place. Through the intrinsics, GCC 12 copies some
// accumulators to a fresh register and back around every instruction; the asm ties them.
VEDET_ALWAYS_INLINE void dpbusd(__m256i& acc, __m256i a, __m256i b) {
  __asm__("%{vex%} vpdpbusd %2, %1, %0" : "+x"(acc) : "x"(a), "x"(b));
}
VEDET_ALWAYS_INLINE void dpwssd(__m256i& acc, __m256i a, __m256i b) {
  __asm__("%{vex%} vpdpwssd %2, %1, %0" : "+x"(acc) : "x"(a), "x"(b));
}

struct IsaAvxVnni : Vec256 {
  // vpdpbusd multiplies u8 x s8: the weights go in as W ^ 0x80 = W + 128 and the accumulators
  // start at bias - 128 sum_i a[r][i] (exact: the int32 sums wrap modulo 2^32 and the final
  // value fits int32 by the kernels' preconditions).
  static constexpr bool kFlip = true;
  // Tiles: 6 rows x 16 channels (12 accumulators + 2 weight vectors + broadcast + the 0x80
  // constant: all 16 ymm), dual 3 rows x 16 channels (two inputs: 12 accumulators), s16s8
  // 6 rows x 8 channels.
  static constexpr int kRowsS8 = 6, kVecS8 = 2, kRowsDual = 3, kVecDual = 2, kRowsS16 = 6;
  // s16s16: 6 rows x 16 channels (12 accumulators + 2 weight vectors + broadcast).
  static constexpr int kRowsW16 = 6;

  VEDET_ALWAYS_INLINE static void dp16(__m256i& acc, __m256i a, __m256i b) { dpwssd(acc, a, b); }

  template <int R, int V>
  VEDET_ALWAYS_INLINE static void dot_s8(const int8_t* const* rows, int k, const int8_t* const* w,
                                         __m256i (&acc)[R][V]) {
    const __m256i flip = _mm256_set1_epi8(static_cast<char>(0x80));
    const int kfull = k / kPackK;
    for (int kg = 0; kg < kfull; ++kg) {
      __m256i wv[V];
      VEDET_UNROLL
      for (int v = 0; v < V; ++v)
        wv[v] = _mm256_xor_si256(
            _mm256_loadu_si256(reinterpret_cast<const __m256i*>(w[v] + kg * 64)), flip);
      VEDET_UNROLL
      for (int r = 0; r < R; ++r) {
        const __m256i av = _mm256_set1_epi32(load_s32(rows[r] + 4 * kg));
        VEDET_UNROLL
        for (int v = 0; v < V; ++v) dpbusd(acc[r][v], wv[v], av);
      }
    }
    if (k % kPackK) {
      __m256i wv[V];
      VEDET_UNROLL
      for (int v = 0; v < V; ++v)
        wv[v] = _mm256_xor_si256(
            _mm256_loadu_si256(reinterpret_cast<const __m256i*>(w[v] + kfull * 64)), flip);
      VEDET_UNROLL
      for (int r = 0; r < R; ++r) {
        const __m256i av = _mm256_set1_epi32(load_tail_s8(rows[r] + 4 * kfull, k % kPackK));
        VEDET_UNROLL
        for (int v = 0; v < V; ++v) dpbusd(acc[r][v], wv[v], av);
      }
    }
  }
};

using Isa = IsaAvxVnni;

}  // namespace

void gemm_s8s8_s32_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                           int32_t* c, int ldc) {
  run_s8_256<Isa, kOutRaw>(a, m, k, lda, packed_w, n, nullptr, nullptr, make_clamp(0, 0, 0), c,
                           ldc);
}

void gemm_s8s8_requant_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, const RequantParams& p, int8_t* c, int ldc) {
  run_s8_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                               make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_s8s8_requant_s16_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, const RequantParams& p, int16_t* c, int ldc) {
  run_s8_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                               make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_dual_s8s8_requant_avxvnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                    int k, const int8_t* packed_w, int n,
                                    const DualRequantParams& p, int8_t* c, int ldc) {
  run_dual_256<Isa>(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_dual_s8s8_requant_s16_avxvnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                        int k, const int8_t* packed_w, int n,
                                        const DualRequantParams& p, int16_t* c, int ldc) {
  run_dual_256<Isa>(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int8_t* c, int ldc) {
  run_s16_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_requant_s16_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                    int n, const RequantParams& p, int16_t* c, int ldc) {
  run_s16_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_s64_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            int64_t* c, int ldc) {
  run_s16_256<Isa, kOutRaw>(a, m, k, lda, packed_w, n, nullptr, c, ldc);
}

void gemm_s16s16_requant_avxvnni(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                 int n, const RequantParams& p, int8_t* c, int ldc) {
  run_w16_256<Isa>(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s16_requant_s16_avxvnni(const int16_t* a, int m, int k, int lda,
                                     const int16_t* packed_w, int n, const RequantParams& p,
                                     int16_t* c, int ldc) {
  run_w16_256<Isa>(a, m, k, lda, packed_w, n, p, c, ldc);
}

void add_s16s16_s16_avxvnni(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                            int16_t* out) {
  add_s16_256(a, b, n, p, out);
}

void layernorm_s16s16_avxvnni(const int16_t* in, int rows, const quant::LayerNormParams& p,
                            int16_t* out) {
  layernorm_s16_256(in, rows, p, out);
}

}  // namespace kernels
}  // namespace vedet
