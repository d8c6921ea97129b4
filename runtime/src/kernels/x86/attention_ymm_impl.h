// Fused streaming attention on 256-bit registers, the body of attention_avx2.cc (AVX2 + FMA)
// and attention_avxvnni.cc (the same with AVX-VNNI): bit-exact with attention_scalar.cc (see
// attention_x86.h for the method). The including file defines
//   VEDET_YMM_VNNI  0: int16 multiply-adds by vpmaddwd + vpaddd; 1: by vpdpwssd (VEX)
//   VEDET_YMM(f)    the name of entry point f in that unit (f##_avx2, f##_avxvnni)
// and is compiled with its instruction set's flags. This file supplies the 8-lane pieces
// (struct Avx2); the driver, the exactness setup and the scratch layout are
// attention_x86_impl.h's, instantiated here. Everything except the four entry points and the
// test hooks has internal linkage (see attention_x86_impl.h for why that matters).
#if !defined(VEDET_YMM_VNNI) || !defined(VEDET_YMM)
#error "attention_ymm_impl.h is included by attention_avx2.cc and attention_avxvnni.cc only"
#endif
#include <cstddef>
#include <cstdint>

#include "attention_x86.h"
#include "attention_x86_impl.h"

namespace vedet {
namespace kernels {
namespace {

using quant::SoftmaxParams;

// =============================================================================================
// softmax_exp on 8 lanes: the steps of exp16x4 in attention_avx512vnni.cc (see its comment):
// u from the 64-bit products of the even and odd lanes, then quant::softmax_exp2 in 32-bit
// lanes; the 32-entry table TP is read from four registers of 8 entries by vpermd (which reads
// the low 3 bits of j) and two levels of blends on bits 3 and 4 of j (a gather is slower, much
// slower on Intel cores with the gather data sampling mitigation).
// =============================================================================================

struct ExpConst256 {
  __m256i mult;       // epi64: M
  __m256i round_n;    // epi64: 2^(n-1) - 1
  __m256i shift_n;    // epi64: n
  __m256i shift_32n;  // epi64: 32 - n
  __m256i sb;         // epi32: 15 + b
  __m256i tp[4];      // epi32: TP[8 i .. 8 i + 8) of quant::softmax_exp2 for this P
};

// TP[j] for j = bits 21..25 of u: bit 3 of j is bit 24 of u, moved to the sign bit that
// vblendvps reads by << 7; bit 4 by << 6.
inline __m256i tp_lookup(__m256i u, const ExpConst256& c) {
  const __m256i j = _mm256_srli_epi32(u, 21);
  const __m256 b3 = _mm256_castsi256_ps(_mm256_slli_epi32(u, 7));
  const __m256 b4 = _mm256_castsi256_ps(_mm256_slli_epi32(u, 6));
  const __m256 t01 = _mm256_blendv_ps(
      _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(c.tp[0], j)),
      _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(c.tp[1], j)), b3);
  const __m256 t23 = _mm256_blendv_ps(
      _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(c.tp[2], j)),
      _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(c.tp[3], j)), b3);
  return _mm256_castps_si256(_mm256_blendv_ps(t01, t23, b4));
}

#define VEDET_HI_TO_LO(x) _mm256_shuffle_epi32(x, 0xF5)  // dwords 1,1,3,3 per 128 bits
#define VEDET_EXP_A(X)                                                                      \
  const __m256i a##X = _mm256_sub_epi32(m##X, s##X);                                        \
  const __m256i ue##X = _mm256_srlv_epi64(                                                  \
      _mm256_add_epi64(_mm256_mul_epu32(a##X, c.mult), c.round_n), c.shift_n);              \
  const __m256i uh##X = _mm256_sllv_epi64(                                                  \
      _mm256_add_epi64(_mm256_mul_epu32(VEDET_HI_TO_LO(a##X), c.mult), c.round_n),          \
      c.shift_32n);                                                                         \
  const __m256i u##X = _mm256_blend_epi32(ue##X, uh##X, 0xAA);                              \
  const __m256i tp##X = tp_lookup(u##X, c);                                                 \
  const __m256i r##X = _mm256_and_si256(_mm256_srli_epi32(u##X, 5), mask16);                \
  const __m256i lin##X = _mm256_srli_epi32(_mm256_mullo_epi32(r##X, ln2), 7);
#define VEDET_EXP_B(X)                                                                      \
  const __m256i l16##X = _mm256_srli_epi32(lin##X, 14);                                     \
  const __m256i p30##X = _mm256_add_epi32(_mm256_sub_epi32(one30, lin##X),                  \
                                          _mm256_srli_epi32(_mm256_mullo_epi32(l16##X, l16##X), 3)); \
  const __m256i p16##X = _mm256_srli_epi32(_mm256_add_epi32(p30##X, round13), 14);
#define VEDET_EXP_C(X)                                                                      \
  const __m256i sh##X = _mm256_add_epi32(_mm256_srli_epi32(u##X, 26), c.sb);                \
  e##X = _mm256_and_si256(                                                                  \
      _mm256_srli_epi32(                                                                    \
          _mm256_add_epi32(_mm256_srlv_epi32(_mm256_mullo_epi32(tp##X, p16##X), sh##X), one32), \
          1),                                                                               \
      live##X);
#define VEDET_EXP_CONSTS                                                                    \
  const __m256i mask16 = _mm256_set1_epi32(0xffff);                                         \
  const __m256i ln2 = _mm256_set1_epi32(int32_t(quant::kSoftmaxLn2Q16));                    \
  const __m256i one30 = _mm256_set1_epi32(1 << 30);                                         \
  const __m256i round13 = _mm256_set1_epi32(1 << 13);                                       \
  const __m256i one32 = _mm256_set1_epi32(1);

// e = softmax_exp(s, m) for the two 8-key groups of a 16-key block of one row (interleaved: the
// dependency chain of one evaluation is long), on the lanes of valid* (all-ones lanes) with
// s >= thr, 0 elsewhere; s <= m. *any: some lane is live.
inline void exp8x2(__m256i sA, __m256i sB, __m256i m, __m256i thr, __m256i validA,
                   __m256i validB, const ExpConst256& c, __m256i* outA, __m256i* outB, bool* any) {
  const __m256i liveA = _mm256_andnot_si256(_mm256_cmpgt_epi32(thr, sA), validA);
  const __m256i liveB = _mm256_andnot_si256(_mm256_cmpgt_epi32(thr, sB), validB);
  const __m256i both = _mm256_or_si256(liveA, liveB);
  *any = !_mm256_testz_si256(both, both);
  if (!*any) {
    *outA = *outB = _mm256_setzero_si256();
    return;
  }
  const __m256i mA = m, mB = m;
  VEDET_EXP_CONSTS
  __m256i eA, eB;
  VEDET_EXP_A(A) VEDET_EXP_A(B)
  VEDET_EXP_B(A) VEDET_EXP_B(B)
  VEDET_EXP_C(A) VEDET_EXP_C(B)
  *outA = eA;
  *outB = eB;
}

// =============================================================================================
// Packing
// =============================================================================================

constexpr int kTileBlocks = kTileKeys / 16;  // 16-key blocks (8 e pairs)

inline __m256i prefix_lanes(int n) {  // all-ones in lanes < n
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// 16 elements of a row as int16 (elements >= n zero; nothing beyond is read).
inline __m256i load_elems16(const int16_t* row, int n) {
  if (n >= 16) return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(row));
  alignas(32) int16_t buf[16] = {};
  for (int i = 0; i < n; ++i) buf[i] = row[i];
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(buf));
}
inline __m256i load_elems16(const int8_t* row, int n) {
  if (n >= 16) return _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(row)));
  alignas(16) int8_t buf[16] = {};
  for (int i = 0; i < n; ++i) buf[i] = row[i];
  return _mm256_cvtepi8_epi16(_mm_load_si128(reinterpret_cast<const __m128i*>(buf)));
}
inline __m256i load_bytes32(const int8_t* row, int n) {
  if (n >= 32) return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(row));
  alignas(32) int8_t buf[32] = {};
  for (int i = 0; i < n; ++i) buf[i] = row[i];
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(buf));
}
inline __m128i load_bytes16(const int8_t* row, int n) {
  if (n >= 16) return _mm_loadu_si128(reinterpret_cast<const __m128i*>(row));
  alignas(16) int8_t buf[16] = {};
  for (int i = 0; i < n; ++i) buf[i] = row[i];
  return _mm_load_si128(reinterpret_cast<const __m128i*>(buf));
}

// 8 x 8 transpose of 32-bit elements.
inline void transpose8(__m256i (&r)[8]) {
  __m256i t[8];
#pragma GCC unroll 8
  for (int i = 0; i < 8; i += 2) {
    t[i] = _mm256_unpacklo_epi32(r[i], r[i + 1]);
    t[i + 1] = _mm256_unpackhi_epi32(r[i], r[i + 1]);
  }
  __m256i s[8];
#pragma GCC unroll 8
  for (int a = 0; a < 8; a += 4) {
    s[a] = _mm256_unpacklo_epi64(t[a], t[a + 2]);
    s[a + 1] = _mm256_unpackhi_epi64(t[a], t[a + 2]);
    s[a + 2] = _mm256_unpacklo_epi64(t[a + 1], t[a + 3]);
    s[a + 3] = _mm256_unpackhi_epi64(t[a + 1], t[a + 3]);
  }
#pragma GCC unroll 8
  for (int c = 0; c < 4; ++c) {
    r[c] = _mm256_permute2x128_si256(s[c], s[4 + c], 0x20);
    r[4 + c] = _mm256_permute2x128_si256(s[c], s[4 + c], 0x31);
  }
}

// =============================================================================================
// Microkernels (named accumulators: GCC 12 keeps arrays of vectors live across loops badly)
// =============================================================================================

#if VEDET_YMM_VNNI
#define VEDET_MA(acc, a, b) acc = _mm256_dpwssd_avx_epi32(acc, a, b)
#else
#define VEDET_MA(acc, a, b) acc = _mm256_add_epi32(acc, _mm256_madd_epi16(a, b))
#endif

// Q K^T's multiply-add: int16 pairs (VEDET_MA), or on AVX-VNNI for int8 Q and K byte quads
// (vpdpbusd) of q + 128 (unsigned, broadcast) times k (signed), whose accumulators start from
// the keys' offsets kc = -128 sum_i k_i (as attention_avx512vnni.cc's qk_dp).
template <bool kBytes>
inline __m256i qk_dp(__m256i acc, __m256i k, __m256i q) {
#if VEDET_YMM_VNNI
  if constexpr (kBytes) return _mm256_dpbusd_avx_epi32(acc, q, k);
#endif
  VEDET_MA(acc, k, q);
  return acc;
}

// Scores of 4 query rows (qp, row stride hw) against 2 key groups of 8 (kp, group stride hw * 8):
// s[r * kTileKeys + g * 8 + lane] (s: the step's first key in row 0 of the tile's scores).
template <bool kBytes>
__attribute__((noinline)) void qk4x2(const int32_t* qp, int hw, const int32_t* kp,
                                     const int32_t* kc, int32_t* s) {
  const __m256i z = _mm256_setzero_si256();
  const __m256i c0 = kBytes ? _mm256_loadu_si256(reinterpret_cast<const __m256i*>(kc)) : z;
  const __m256i c1 = kBytes ? _mm256_loadu_si256(reinterpret_cast<const __m256i*>(kc + 8)) : z;
  __m256i a00 = c0, a01 = c1, a10 = c0, a11 = c1, a20 = c0, a21 = c1, a30 = c0, a31 = c1;
  const size_t gs = static_cast<size_t>(hw) * 8;
  const int32_t* q1 = qp + hw;
  const int32_t* q2 = qp + 2 * hw;
  const int32_t* q3 = qp + 3 * hw;
  for (int i = 0; i < hw; ++i) {
    const int32_t* k = kp + static_cast<size_t>(i) * 8;
    const __m256i k0 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(k));
    const __m256i k1 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(k + gs));
    __m256i q = _mm256_set1_epi32(qp[i]);
    a00 = qk_dp<kBytes>(a00, k0, q); a01 = qk_dp<kBytes>(a01, k1, q);
    q = _mm256_set1_epi32(q1[i]);
    a10 = qk_dp<kBytes>(a10, k0, q); a11 = qk_dp<kBytes>(a11, k1, q);
    q = _mm256_set1_epi32(q2[i]);
    a20 = qk_dp<kBytes>(a20, k0, q); a21 = qk_dp<kBytes>(a21, k1, q);
    q = _mm256_set1_epi32(q3[i]);
    a30 = qk_dp<kBytes>(a30, k0, q); a31 = qk_dp<kBytes>(a31, k1, q);
  }
  auto st = [s](int r, int g, __m256i x) {
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(s + r * kTileKeys + 8 * g), x);
  };
  st(0, 0, a00); st(0, 1, a01);
  st(1, 0, a10); st(1, 1, a11);
  st(2, 0, a20); st(2, 1, a21);
  st(3, 0, a30); st(3, 1, a31);
}

// The exponential step of 4 rows over one tile (Avx2::exp_begin / exp_rows4).
struct ExpRows {
  const ExpConst256* c;
  const int32_t* ts;  // scores of row 0 (row stride kTileKeys)
  int32_t* ebuf;      // e pairs of row 0 (row stride kTileBlocks * 8)
  int64_t* sum;
  uint32_t* nz;
  int n;
  int32_t rmax[4], thr[4];
};

// int32 sums of P V for 4 rows x 16 dimensions (from d0) over the 16-key blocks of bmask, into
// part[(2 r + d) * 8] (the int64 additions are done by the caller, see pv4).
__attribute__((noinline)) void pv4_sums(const int32_t* eb, const int32_t* vp, int hd16, int d0,
                                        uint32_t bmask, int32_t* part) {
  const __m256i z = _mm256_setzero_si256();
  __m256i s00 = z, s01 = z, s10 = z, s11 = z, s20 = z, s21 = z, s30 = z, s31 = z;
  while (bmask != 0) {
    const int b = __builtin_ctz(bmask);
    bmask &= bmask - 1;
    const int32_t* vrow = vp + static_cast<size_t>(8 * b) * hd16 + d0;
    const int32_t* erow = eb + 8 * b;
    for (int l = 0; l < 8; ++l) {
      const int32_t* vl = vrow + static_cast<size_t>(l) * hd16;
      const __m256i v0 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(vl));
      const __m256i v1 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(vl + 8));
      __m256i e = _mm256_set1_epi32(erow[l]);
      VEDET_MA(s00, v0, e); VEDET_MA(s01, v1, e);
      e = _mm256_set1_epi32(erow[kTileBlocks * 8 + l]);
      VEDET_MA(s10, v0, e); VEDET_MA(s11, v1, e);
      e = _mm256_set1_epi32(erow[2 * kTileBlocks * 8 + l]);
      VEDET_MA(s20, v0, e); VEDET_MA(s21, v1, e);
      e = _mm256_set1_epi32(erow[3 * kTileBlocks * 8 + l]);
      VEDET_MA(s30, v0, e); VEDET_MA(s31, v1, e);
    }
  }
  __m256i* o = reinterpret_cast<__m256i*>(part);
  _mm256_storeu_si256(o + 0, s00); _mm256_storeu_si256(o + 1, s01);
  _mm256_storeu_si256(o + 2, s10); _mm256_storeu_si256(o + 3, s11);
  _mm256_storeu_si256(o + 4, s20); _mm256_storeu_si256(o + 5, s21);
  _mm256_storeu_si256(o + 6, s30); _mm256_storeu_si256(o + 7, s31);
}

// acc (int64, row stride hd16) += P V for 4 rows, every dimension.
void pv4(const int32_t* eb, const int32_t* vp, int hd16, uint32_t bmask, int64_t* acc) {
  alignas(32) int32_t part[64];
  for (int d0 = 0; d0 < hd16; d0 += 16) {
    pv4_sums(eb, vp, hd16, d0, bmask, part);
    for (int r = 0; r < 4; ++r)
      for (int h = 0; h < 4; ++h) {  // 4 x 4 int32 -> int64
        __m256i* a = reinterpret_cast<__m256i*>(acc + static_cast<size_t>(r) * hd16 + d0 + 4 * h);
        const __m256i v = _mm256_cvtepi32_epi64(
            _mm_load_si128(reinterpret_cast<const __m128i*>(part + 16 * r + 4 * h)));
        _mm256_storeu_si256(a, _mm256_add_epi64(_mm256_loadu_si256(a), v));
      }
  }
}

// =============================================================================================
// The hooks of attention_x86_impl.h
// =============================================================================================

struct Avx2 {
  static constexpr int kLanes = 8;       // 8-key groups
  static constexpr int kQkGroups = 2;    // qk4x2
  static constexpr bool kPvRows8 = false;  // 16 ymm: no room for 8-row P V blocks

  using ExpConst = ExpConst256;
  using ExpRows = ::vedet::kernels::ExpRows;
  static ExpConst make_exp_const(const SoftmaxParams& p) {
    ExpConst c;
    const int n = p.to_exp2.right_shift();
    c.mult = _mm256_set1_epi64x(p.to_exp2.multiplier());
    c.round_n = _mm256_set1_epi64x((int64_t(1) << (n - 1)) - 1);
    c.shift_n = _mm256_set1_epi64x(n);
    c.shift_32n = _mm256_set1_epi64x(32 - n);
    c.sb = _mm256_set1_epi32(15 + quant::softmax_table_shift(p.prob_one));
    alignas(32) int32_t tp[32];
    for (int j = 0; j < 32; ++j) tp[j] = int32_t(quant::softmax_table_entry(p.prob_one, j));
    for (int i = 0; i < 4; ++i)
      c.tp[i] = _mm256_load_si256(reinterpret_cast<const __m256i*>(tp + 8 * i));
    return c;
  }

  // int8 Q and K as byte quads on AVX-VNNI (vpdpbusd); int16 pairs otherwise (AVX2 has no
  // byte dot product that keeps the sum exact: vpmaddubsw saturates).
  template <class T>
  static constexpr bool qk_bytes() {
    return VEDET_YMM_VNNI && sizeof(T) == 1;
  }

  // K tile -> kp[g][i][8]: lane j of (g, i) = (k[8g + j][2i], k[8g + j][2i + 1]) as int16
  // pairs, or for byte quads the 4 bytes k[8g + j][4i .. 4i + 3] and kc[8g + j] = -128 x the
  // key's element sum; zero beyond the n keys and the hd elements.
  template <class T>
  static void pack_k(const T* k, int ldk, int n, int hd, int hw, int ng, int32_t* kp,
                     int32_t* kc) {
    if constexpr (qk_bytes<T>()) {
      const __m256i ones = _mm256_set1_epi8(1);
      for (int g = 0; g < ng; ++g) {
        __m256i ksum = _mm256_setzero_si256();
        for (int e0 = 0; e0 < hd; e0 += 32) {
          __m256i r[8];
#pragma GCC unroll 8
          for (int j = 0; j < 8; ++j) {
            const int key = 8 * g + j;
            r[j] = key < n ? load_bytes32(k + static_cast<size_t>(key) * ldk + e0, hd - e0)
                           : _mm256_setzero_si256();
          }
          transpose8(r);
          // As below: rows beyond hw land in the next group or in kp's slack.
          int32_t* dst = kp + (static_cast<size_t>(g) * hw + e0 / 4) * 8;
#pragma GCC unroll 8
          for (int i = 0; i < 8; ++i) {
            _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + 8 * i), r[i]);
            ksum = qk_dp<true>(ksum, r[i], ones);
          }
        }
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(kc + 8 * g),
                            _mm256_sub_epi32(_mm256_setzero_si256(), _mm256_slli_epi32(ksum, 7)));
      }
      return;
    }
    const int hp = hw;
    for (int g = 0; g < ng; ++g) {
      for (int e0 = 0; e0 < hd; e0 += 16) {
        __m256i r[8];
#pragma GCC unroll 8
        for (int j = 0; j < 8; ++j) {
          const int key = 8 * g + j;
          r[j] = key < n ? load_elems16(k + static_cast<size_t>(key) * ldk + e0, hd - e0)
                         : _mm256_setzero_si256();
        }
        transpose8(r);
        // All 8 rows: rows beyond hp land in the next group (written after this one) or in the
        // slack after the last group (kp has 8 rows of it).
        int32_t* dst = kp + (static_cast<size_t>(g) * hp + e0 / 2) * 8;
#pragma GCC unroll 8
        for (int i = 0; i < 8; ++i)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + 8 * i), r[i]);
      }
    }
  }

  // V tile -> vp[p][hd16], pairs p = 8 b + l of keys (16 b + l, 16 b + 8 + l).
  static void pack_v(const int8_t* v, int ldv, int n, int hd, int hd16, int nb, int32_t* vp) {
    for (int b = 0; b < nb; ++b) {
      for (int l = 0; l < 8; ++l) {
        const int j0 = 16 * b + l, j1 = j0 + 8;
        int32_t* dst = vp + static_cast<size_t>(8 * b + l) * hd16;
        const int8_t* r0 = v + static_cast<size_t>(j0) * ldv;
        const int8_t* r1 = v + static_cast<size_t>(j1) * ldv;
        for (int i0 = 0; i0 < hd16; i0 += 16) {
          const __m128i a = j0 < n ? load_bytes16(r0 + i0, hd - i0) : _mm_setzero_si128();
          const __m128i bb = j1 < n ? load_bytes16(r1 + i0, hd - i0) : _mm_setzero_si128();
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + i0),
                              _mm256_cvtepi8_epi16(_mm_unpacklo_epi8(a, bb)));
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + i0 + 8),
                              _mm256_cvtepi8_epi16(_mm_unpackhi_epi8(a, bb)));
        }
      }
    }
  }

  // The scores of 4 query rows over one tile of n keys into ts[r][key] and their maxima
  // (tmax[r], over the n keys); then the exponentials of prev (the previous row block), if any.
  template <class T>
  static void qk_rows4(const int32_t* qp, int hw, const int32_t* kp, const int32_t* kc,
                       int n, int32_t* ts, int32_t* tmax, ExpRows* prev) {
    const int ng = (n + 7) / 8;
    const __m256i lowest = _mm256_set1_epi32(INT32_MIN);
    __m256i mx[4] = {lowest, lowest, lowest, lowest};
    for (int g0 = 0; g0 < ng; g0 += 2) {
      int32_t* s = ts + 8 * g0;
      qk4x2<qk_bytes<T>()>(qp, hw, kp + static_cast<size_t>(g0) * hw * 8, kc + 8 * g0, s);
      for (int g = 0; g < 2; ++g) {
        const __m256i valid = prefix_lanes(n - 8 * (g0 + g));
        for (int r = 0; r < 4; ++r) {
          const __m256i sc =
              _mm256_loadu_si256(reinterpret_cast<const __m256i*>(s + r * kTileKeys + 8 * g));
          mx[r] = _mm256_max_epi32(mx[r], _mm256_blendv_epi8(lowest, sc, valid));
        }
      }
    }
    for (int r = 0; r < 4; ++r) {
      alignas(32) int32_t l[8];
      _mm256_store_si256(reinterpret_cast<__m256i*>(l), mx[r]);
      int32_t m = l[0];
      for (int i = 1; i < 8; ++i) m = l[i] > m ? l[i] : m;
      tmax[r] = m;
    }
    if (prev != nullptr) exp_rows4(prev);
  }

  static void exp_begin(ExpRows* x, const int32_t* ts, int n, const int32_t* rmax,
                        const int32_t* thr, const ExpConst& ec, int32_t* ebuf, int64_t* sum,
                        uint32_t* nz) {
    x->c = &ec;
    x->ts = ts;
    x->ebuf = ebuf;
    x->sum = sum;
    x->nz = nz;
    x->n = n;
    for (int r = 0; r < 4; ++r) {
      x->rmax[r] = rmax[r];
      x->thr[r] = thr[r];
    }
  }

  // e_j of the 4 rows: the e pairs of every 16-key block into ebuf[r][8 b + l] (low half key
  // 16 b + l, high half key 16 b + 8 + l), the sums of e added to sum[r], the blocks with live
  // keys (some e_j may be nonzero) in nz[r].
  static void exp_rows4(ExpRows* x) {
    const int n = x->n, nb = (n + 15) / 16;
    const ExpConst& ec = *x->c;
    for (int r = 0; r < 4; ++r) {
      const int32_t* sr = x->ts + r * kTileKeys;
      int32_t* er = x->ebuf + static_cast<size_t>(r) * (kTileBlocks * 8);
      const __m256i m = _mm256_set1_epi32(x->rmax[r]), thr = _mm256_set1_epi32(x->thr[r]);
      __m256i sv = _mm256_setzero_si256();
      uint32_t nzm = 0;
      for (int b = 0; b < nb; ++b) {
        const __m256i va = prefix_lanes(n - 16 * b), vb = prefix_lanes(n - 16 * b - 8);
        bool any;
        __m256i ea, eb;
        exp8x2(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(sr + 16 * b)),
               _mm256_loadu_si256(reinterpret_cast<const __m256i*>(sr + 16 * b + 8)), m, thr,
               va, vb, ec, &ea, &eb, &any);
        sv = _mm256_add_epi32(sv, _mm256_add_epi32(ea, eb));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(er + 8 * b),
                            _mm256_or_si256(ea, _mm256_slli_epi32(eb, 16)));
        if (any) nzm |= 1u << b;
      }
      alignas(32) int32_t sl[8];
      _mm256_store_si256(reinterpret_cast<__m256i*>(sl), sv);
      int64_t sum = 0;
      for (int i = 0; i < 8; ++i) sum += sl[i];
      x->sum[r] += sum;
      x->nz[r] = nzm;
    }
  }

  // rows8 is never set (kPvRows8).
  static void pv_rows(bool /*rows8*/, const int32_t* eb, const int32_t* vp, int hd16,
                      uint32_t bmask, int64_t* acc) {
    pv4(eb, vp, hd16, bmask, acc);
  }
};

}  // namespace

void VEDET_YMM(attention_s8)(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* scratch) {
  if (!attention_impl<Avx2>(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

void VEDET_YMM(attention_s16)(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* scratch) {
  if (!attention_impl<Avx2>(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

bool VEDET_YMM(softmax_exp)(const int32_t* scores, int n, int32_t row_max,
                      const quant::SoftmaxParams& p, int32_t* e) {
  int32_t d0 = 0;
  if (!exp_threshold(p, &d0)) {
    for (int j = 0; j < n; ++j) e[j] = quant::softmax_exp(scores[j], row_max, p);
    return false;
  }
  const Avx2::ExpConst ec = Avx2::make_exp_const(p);
  const __m256i m = _mm256_set1_epi32(row_max);
  const __m256i thr = _mm256_set1_epi32(row_threshold(row_max, d0));
  for (int j = 0; j < n; j += 16) {
    const int nv = n - j < 16 ? n - j : 16;
    alignas(32) int32_t s[16] = {}, o[16];
    // Scores above the maximum are clamped (softmax_exp clamps d to 0); the kernel's maximum is
    // exact, so it never needs to.
    for (int i = 0; i < nv; ++i) s[i] = scores[j + i] < row_max ? scores[j + i] : row_max;
    bool any;
    __m256i ea, eb;
    exp8x2(_mm256_load_si256(reinterpret_cast<const __m256i*>(s)),
           _mm256_load_si256(reinterpret_cast<const __m256i*>(s + 8)), m, thr, prefix_lanes(nv),
           prefix_lanes(nv - 8), ec, &ea, &eb, &any);
    _mm256_store_si256(reinterpret_cast<__m256i*>(o), ea);
    _mm256_store_si256(reinterpret_cast<__m256i*>(o + 8), eb);
    for (int i = 0; i < nv; ++i) e[j + i] = o[i];
  }
  return true;
}

bool VEDET_YMM(attention_exp_threshold)(const quant::SoftmaxParams& p, int32_t* d0) {
  return exp_threshold(p, d0);
}

}  // namespace kernels
}  // namespace vedet
