// AVX2 kernels (no VNNI): int8 and int16 products by vpmaddwd on int16, which is exact here
// (|a w| pair sums <= 2 * 32768 * 127, or 2 * 32768 * 2047 for the int16 weights; vpmaddubsw is not used for the products, it saturates
// int16 pair sums of full-range int8). Loops and epilogues are the 256-bit ones of
// gemm_x86_impl.h; this file supplies the inner products.
#define VEDET_GEMM_X86_256 1
#include "gemm_x86.h"
#include "gemm_x86_impl.h"

namespace vedet {
namespace kernels {
namespace {

// acc += vpmaddwd(a, b) with the sum in place (through the intrinsics GCC 12 moves the
// accumulators between registers on every step).
VEDET_ALWAYS_INLINE void madd_acc(__m256i& acc, __m256i a, __m256i b) {
  __m256i t;
  __asm__("vpmaddwd %3, %2, %1\n\tvpaddd %1, %0, %0" : "+x"(acc), "=&x"(t) : "x"(a), "x"(b));
}
// The 4 int8 activations of a k-group sign-extended to int16 and repeated in every 64-bit lane.
VEDET_ALWAYS_INLINE __m256i bcast_a8(const int8_t* p) {
  return _mm256_cvtepi8_epi16(_mm_broadcastd_epi32(_mm_cvtsi32_si128(load_s32(p))));
}

struct IsaAvx2 : Vec256 {
  static constexpr bool kFlip = false;
  // Tiles: 4 rows x 8 channels (8 pair accumulators + 2 weight vectors + broadcast + product),
  // dual 2 rows x 8 channels, s16s8 4 rows x 8 channels.
  static constexpr int kRowsS8 = 4, kVecS8 = 1, kRowsDual = 2, kVecDual = 1, kRowsS16 = 4;
  // s16s16: 6 rows x 16 channels (12 accumulators + 2 weight vectors + broadcast + product).
  static constexpr int kRowsW16 = 6;

  // int16 x int16 pairs (the weights are int8 or |w| <= 2047: vpmaddwd's only overflow,
  // -32768 * -32768 twice, cannot occur).
  VEDET_ALWAYS_INLINE static void dp16(__m256i& acc, __m256i a, __m256i b) { madd_acc(acc, a, b); }

  // Pair lanes: the weights of 4 channels sign-extended to int16 per vector (lane 2o + j holds
  // channel o's pair j of the k-group), the 4 activations of the k-group sign-extended and
  // repeated in every 64-bit lane; the pairs are summed into channel lanes at the end.
  template <int R, int V>
  VEDET_ALWAYS_INLINE static void dot_s8(const int8_t* const* rows, int k, const int8_t* const* w,
                                         __m256i (&acc)[R][V]) {
    __m256i p[R][2 * V];
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      VEDET_UNROLL
      for (int j = 0; j < 2 * V; ++j) p[r][j] = _mm256_setzero_si256();
    }
    const int kfull = k / kPackK;
    for (int kg = 0; kg < kfull; ++kg) {
      __m256i wv[2 * V];
      VEDET_UNROLL
      for (int v = 0; v < V; ++v) {
        const int8_t* wk = w[v] + kg * 64;
        wv[2 * v] = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk)));
        wv[2 * v + 1] =
            _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk + 16)));
      }
      VEDET_UNROLL
      for (int r = 0; r < R; ++r) {
        const __m256i av = bcast_a8(rows[r] + 4 * kg);
        VEDET_UNROLL
        for (int j = 0; j < 2 * V; ++j) madd_acc(p[r][j], av, wv[j]);
      }
    }
    if (k % kPackK) {
      __m256i wv[2 * V];
      VEDET_UNROLL
      for (int v = 0; v < V; ++v) {
        const int8_t* wk = w[v] + kfull * 64;
        wv[2 * v] = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk)));
        wv[2 * v + 1] =
            _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk + 16)));
      }
      VEDET_UNROLL
      for (int r = 0; r < R; ++r) {
        const __m256i av =
            _mm256_cvtepi8_epi16(_mm_set1_epi32(load_tail_s8(rows[r] + 4 * kfull, k % kPackK)));
        VEDET_UNROLL
        for (int j = 0; j < 2 * V; ++j) madd_acc(p[r][j], av, wv[j]);
      }
    }
    // hadd gives channels [0 1 4 5 | 2 3 6 7]; the permute restores their order (int32 sums
    // exact: |acc| <= 2^14 k).
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      VEDET_UNROLL
      for (int v = 0; v < V; ++v)
        acc[r][v] = _mm256_add_epi32(
            acc[r][v],
            _mm256_permute4x64_epi64(_mm256_hadd_epi32(p[r][2 * v], p[r][2 * v + 1]), 0xD8));
    }
  }

};

using Isa = IsaAvx2;

}  // namespace

void gemm_s8s8_s32_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc) {
  run_s8_256<Isa, kOutRaw>(a, m, k, lda, packed_w, n, nullptr, nullptr, make_clamp(0, 0, 0), c,
                           ldc);
}

void gemm_s8s8_requant_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            const RequantParams& p, int8_t* c, int ldc) {
  run_s8_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                               make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_s8s8_requant_s16_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc) {
  run_s8_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                               make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_dual_s8s8_requant_avx2(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                 const int8_t* packed_w, int n, const DualRequantParams& p,
                                 int8_t* c, int ldc) {
  run_dual_256<Isa>(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_dual_s8s8_requant_s16_avx2(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc) {
  run_dual_256<Isa>(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                             const RequantParams& p, int8_t* c, int ldc) {
  run_s16_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_requant_s16_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                 int n, const RequantParams& p, int16_t* c, int ldc) {
  run_s16_256<Isa, kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_s64_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                         int64_t* c, int ldc) {
  run_s16_256<Isa, kOutRaw>(a, m, k, lda, packed_w, n, nullptr, c, ldc);
}

void gemm_s16s16_requant_avx2(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc) {
  run_w16_256<Isa>(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s16_requant_s16_avx2(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                  int n, const RequantParams& p, int16_t* c, int ldc) {
  run_w16_256<Isa>(a, m, k, lda, packed_w, n, p, c, ldc);
}

void add_s16s16_s16_avx2(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                         int16_t* out) {
  add_s16_256(a, b, n, p, out);
}

void layernorm_s16s16_avx2(const int16_t* in, int rows, const quant::LayerNormParams& p,
                         int16_t* out) {
  layernorm_s16_256(in, rows, p, out);
}

}  // namespace kernels
}  // namespace vedet
