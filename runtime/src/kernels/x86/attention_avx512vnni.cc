// Fused streaming attention, AVX-512 (F, BW, DQ, VL) + VNNI. Bit-exact with
// attention_scalar.cc (see attention_x86.h for the method). Compiled with
// -mavx512f -mavx512bw -mavx512dq -mavx512vl -mavx512vnni -mavx2 -mfma. This file supplies the
// 16-lane pieces (struct Avx512Vnni); the driver, the exactness setup and the scratch layout are
// attention_x86_impl.h's, instantiated here. Everything except the four entry points and the
// test hooks has internal linkage (see attention_x86_impl.h for why that matters).
#include <cstddef>
#include <cstdint>

#include "attention_x86.h"
#include "attention_x86_impl.h"

namespace vedet {
namespace kernels {
namespace {

using quant::SoftmaxParams;

// =============================================================================================
// softmax_exp on 16 lanes
// =============================================================================================

struct ExpConst512 {
  __m512i mult;       // epi64: M of to_exp2 (0 <= M < 2^31)
  __m512i shift_n;    // epi64: n
  __m512i shift_32n;  // epi64: 32 - n
  __m512i tp0, tp1;   // epi32: the 32 entries TP[j] of quant::softmax_exp2 (for this P)
  int64_t m_mult;     // M
  uint64_t bias;      // 2^(n-1) - 1 + (15 + b) 2^(26 + n)
};

// The per-row constant of exp16x4: epi64 m M + bias (mod 2^64; the lanes' values are exact).
inline int64_t exp_row_const_s(int32_t m, const ExpConst512& c) {
  return int64_t(uint64_t(int64_t(m) * c.m_mult) + c.bias);
}
inline __m512i exp_row_const(int32_t m, const ExpConst512& c) {
  return _mm512_set1_epi64(exp_row_const_s(m, c));
}

// e = softmax_exp(s, m) on the lanes of `valid` with s >= thr = row_threshold(m, d0) ("live"),
// 0 elsewhere (exact: below thr e = 0 by the bound). m is the running row maximum (given as
// cm = exp_row_const(m)) and s <= m (the kernel's m includes the tile's scores; the test hook
// clamps). Per live lane, with a = m - s in [0, -d0] (< 2^31):
//   u  = -requantize(-a, to_exp2) = (a M + 2^(n-1) - 1) >> n   (floor((h - aM) / 2^n), negated);
//        live lanes have u < (17 - b) 2^26 (e = 0 from k >= 17 - b; b >= 1 as P <= 32767), so
//        u' = u + (15 + b) 2^26 < 2^31 carries the final shift count 15 + b + k in its top bits.
//        u' = (cm - s M) >> n (cm - s M = a M + bias exactly) with 64-bit products for the
//        even lanes (low dwords) and the odd lanes (moved down); the odd lanes' u' lands in the
//        high dword by << (32 - n) instead (n <= 31)
//   then quant::softmax_exp2 step by step in 32-bit lanes: j (vpermi2d reads only the low 5
//   bits of the index: u' rotated left by 11), r (its top 16 bits), lin, p30 + 2^13, p16,
//   prod = TP[j] p16, e = ((prod >> sh) + 1) >> 1 with sh = u' >> 26 (vpsrlvd gives 0 for
//   counts >= 32, as the recipe's s >= 32 case; prod >> sh < 2^16 as sh >= 16, so vpavgw with
//   0 rounds the low word and leaves the high word 0).
// The macros evaluate one step for the suffix X, so that exp16x4 can interleave four vectors.
#define VEDET_HI_TO_LO(x) _mm512_shuffle_epi32(x, _MM_PERM_DDBB)  // dwords 1,1,3,3,...
#define VEDET_EXP_A(X)                                                                      \
  const __m512i ue##X =                                                                     \
      _mm512_srlv_epi64(_mm512_sub_epi64(cm##X, _mm512_mul_epi32(s##X, c.mult)), c.shift_n); \
  const __m512i uh##X = _mm512_sllv_epi64(                                                  \
      _mm512_sub_epi64(cm##X, _mm512_mul_epi32(VEDET_HI_TO_LO(s##X), c.mult)), c.shift_32n); \
  const __m512i u##X = _mm512_mask_blend_epi32(0xAAAA, ue##X, uh##X);
// l16 * l16 < 2^24 with a zero high word: vpmaddwd (cheaper than vpmulld on Intel).
#define VEDET_EXP_B(X)                                                                      \
  const __m512i ur##X = _mm512_rol_epi32(u##X, 11);                                         \
  const __m512i tp##X = _mm512_permutex2var_epi32(c.tp0, ur##X, c.tp1);                     \
  const __m512i r##X = _mm512_srli_epi32(ur##X, 16);                                        \
  const __m512i lin##X = _mm512_srli_epi32(_mm512_mullo_epi32(r##X, ln2), 7);               \
  const __m512i l16##X = _mm512_srli_epi32(lin##X, 14);                                     \
  const __m512i p30##X = _mm512_add_epi32(_mm512_sub_epi32(one30r, lin##X),                 \
                                          _mm512_srli_epi32(_mm512_madd_epi16(l16##X, l16##X), 3));
#define VEDET_EXP_C(X)                                                                      \
  const __m512i p16##X = _mm512_srli_epi32(p30##X, 14);                                     \
  e##X = _mm512_avg_epu16(                                                                  \
      _mm512_maskz_srlv_epi32(live##X, _mm512_mullo_epi32(tp##X, p16##X),                   \
                              _mm512_srli_epi32(u##X, 26)),                                 \
      zero);
#define VEDET_EXP_CONSTS                                                                    \
  const __m512i ln2 = _mm512_set1_epi32(int32_t(quant::kSoftmaxLn2Q16));                    \
  const __m512i one30r = _mm512_set1_epi32((1 << 30) + (1 << 13));                          \
  const __m512i zero = _mm512_setzero_si512();

// Four vectors of one row at once (64 keys; lanes outside each group's valid mask are 0).
inline void exp16x4(const int32_t* sp, __m512i cm, __m512i thr, const __mmask16* valid,
                    const ExpConst512& c, __m512i* out, __mmask16* live_out) {
  const __m512i sA = _mm512_loadu_si512(sp), sB = _mm512_loadu_si512(sp + 16),
                sC = _mm512_loadu_si512(sp + 32), sD = _mm512_loadu_si512(sp + 48);
  const __mmask16 liveA = _mm512_mask_cmpge_epi32_mask(valid[0], sA, thr);
  const __mmask16 liveB = _mm512_mask_cmpge_epi32_mask(valid[1], sB, thr);
  const __mmask16 liveC = _mm512_mask_cmpge_epi32_mask(valid[2], sC, thr);
  const __mmask16 liveD = _mm512_mask_cmpge_epi32_mask(valid[3], sD, thr);
  live_out[0] = liveA;
  live_out[1] = liveB;
  live_out[2] = liveC;
  live_out[3] = liveD;
  if ((liveA | liveB | liveC | liveD) == 0) {
    out[0] = out[1] = out[2] = out[3] = _mm512_setzero_si512();
    return;
  }
  const __m512i cmA = cm, cmB = cm, cmC = cm, cmD = cm;
  VEDET_EXP_CONSTS
  __m512i eA, eB, eC, eD;
  VEDET_EXP_A(A) VEDET_EXP_A(B) VEDET_EXP_A(C) VEDET_EXP_A(D)
  VEDET_EXP_B(A) VEDET_EXP_B(B) VEDET_EXP_B(C) VEDET_EXP_B(D)
  VEDET_EXP_C(A) VEDET_EXP_C(B) VEDET_EXP_C(C) VEDET_EXP_C(D)
  out[0] = eA;
  out[1] = eB;
  out[2] = eC;
  out[3] = eD;
}

// =============================================================================================
// Packing
// =============================================================================================

constexpr int kTileBlocks = kTileKeys / 32;  // 32-key blocks (16 e pairs)

// The first key (of two consecutive ones) of e pair l in a 32-key block: the order of
// vpackusdw(e[keys 0..15], e[keys 16..31]), which packs 4 dwords of each per 128-bit lane.
constexpr int kpair(int l) { return (l & 2) * 8 + 4 * (l >> 2) + 2 * (l & 1); }

inline __mmask32 prefix_mask32(int n) {
  return n >= 32 ? ~__mmask32(0) : n <= 0 ? __mmask32(0) : __mmask32((1u << n) - 1);
}
inline __mmask64 prefix_mask64(int n) {
  return n >= 64 ? ~__mmask64(0) : n <= 0 ? __mmask64(0) : __mmask64((uint64_t(1) << n) - 1);
}
inline __mmask16 prefix_mask16(int n) {
  return n >= 16 ? __mmask16(0xffff) : n <= 0 ? __mmask16(0) : __mmask16((1u << n) - 1);
}

// 32 elements row[e0 .. e0 + 32) as int16 (elements >= n zero; nothing beyond is read).
inline __m512i load_elems32(const int16_t* row, int n) {
  return _mm512_maskz_loadu_epi16(prefix_mask32(n), row);
}
inline __m512i load_elems32(const int8_t* row, int n) {
  return _mm512_cvtepi8_epi16(_mm256_maskz_loadu_epi8(prefix_mask32(n), row));
}

// 16 x 16 transpose of 32-bit elements: r[j][i] -> r[i][j].
inline void transpose16(__m512i (&r)[16]) {
  __m512i t[16];
#pragma GCC unroll 16
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_unpacklo_epi32(r[i], r[i + 1]);
    t[i + 1] = _mm512_unpackhi_epi32(r[i], r[i + 1]);
  }
  __m512i s[16];
#pragma GCC unroll 16
  for (int a = 0; a < 16; a += 4) {
    s[a] = _mm512_unpacklo_epi64(t[a], t[a + 2]);
    s[a + 1] = _mm512_unpackhi_epi64(t[a], t[a + 2]);
    s[a + 2] = _mm512_unpacklo_epi64(t[a + 1], t[a + 3]);
    s[a + 3] = _mm512_unpackhi_epi64(t[a + 1], t[a + 3]);
  }
  // s[4a + c], 128-bit lane L = rows 4a..4a+3 of column 4L + c.
#pragma GCC unroll 16
  for (int c = 0; c < 4; ++c) {
    const __m512i u0 = _mm512_shuffle_i32x4(s[c], s[4 + c], 0x44);
    const __m512i u1 = _mm512_shuffle_i32x4(s[c], s[4 + c], 0xee);
    const __m512i u2 = _mm512_shuffle_i32x4(s[8 + c], s[12 + c], 0x44);
    const __m512i u3 = _mm512_shuffle_i32x4(s[8 + c], s[12 + c], 0xee);
    r[c] = _mm512_shuffle_i32x4(u0, u2, 0x88);
    r[4 + c] = _mm512_shuffle_i32x4(u0, u2, 0xdd);
    r[8 + c] = _mm512_shuffle_i32x4(u1, u3, 0x88);
    r[12 + c] = _mm512_shuffle_i32x4(u1, u3, 0xdd);
  }
}

// =============================================================================================
// Microkernels (named accumulators: GCC 12 keeps arrays of vectors live across loops badly)
// =============================================================================================

#define VEDET_DP(acc, a, b) acc = _mm512_dpwssd_epi32(acc, a, b)
#define VEDET_ROWS4(X) X(0) X(1) X(2) X(3)

// Q K^T's multiply-add: int16 pairs (vpdpwssd), or for int8 Q and K byte quads (vpdpbusd) of
// q + 128 (unsigned, broadcast) times k (signed): sum_i (q_i + 128) k_i = q.k + 128 sum_i k_i,
// so each key's accumulators start from its offset kc = -128 sum_i k_i (pack_k), and the sum is
// exact in int32 (|terms| <= 255 * 128 * hd).
template <bool kBytes>
inline __m512i qk_dp(__m512i acc, __m512i k, __m512i q) {
  if constexpr (kBytes)
    return _mm512_dpbusd_epi32(acc, q, k);
  else
    return _mm512_dpwssd_epi32(acc, k, q);
}
#define VEDET_ROWS8(X) X(0) X(1) X(2) X(3) X(4) X(5) X(6) X(7)

// Scores of 4 query rows (qp, row stride hw) against 4 key groups (kp, group stride hw * 16):
// the accumulators a<row><group> (starting from the groups' offsets kc for byte quads), one
// word i of Q (a pair or a quad of elements) per VEDET_QK_STEP.
#define VEDET_QK_DECL                                                                     \
  const __m512i z = _mm512_setzero_si512();                                               \
  const __m512i c0 = kBytes ? _mm512_loadu_si512(kc) : z;                                 \
  const __m512i c1 = kBytes ? _mm512_loadu_si512(kc + 16) : z;                            \
  const __m512i c2 = kBytes ? _mm512_loadu_si512(kc + 32) : z;                            \
  const __m512i c3 = kBytes ? _mm512_loadu_si512(kc + 48) : z;                            \
  __m512i a00 = c0, a01 = c1, a02 = c2, a03 = c3, a10 = c0, a11 = c1, a12 = c2, a13 = c3; \
  __m512i a20 = c0, a21 = c1, a22 = c2, a23 = c3, a30 = c0, a31 = c1, a32 = c2, a33 = c3; \
  const size_t gs = static_cast<size_t>(hw) * 16;                                         \
  const int32_t* q1 = qp + hw;                                                            \
  const int32_t* q2 = qp + 2 * hw;                                                        \
  const int32_t* q3 = qp + 3 * hw;
#define VEDET_QDP(acc, kk, q) acc = qk_dp<kBytes>(acc, kk, q)
#define VEDET_QK_STEP                                                                        \
  const int32_t* k = kp + static_cast<size_t>(i) * 16;                                       \
  const __m512i k0 = _mm512_loadu_si512(k), k1 = _mm512_loadu_si512(k + gs),                 \
                k2 = _mm512_loadu_si512(k + 2 * gs), k3 = _mm512_loadu_si512(k + 3 * gs);    \
  __m512i q = _mm512_set1_epi32(qp[i]);                                                      \
  VEDET_QDP(a00, k0, q); VEDET_QDP(a01, k1, q); VEDET_QDP(a02, k2, q); VEDET_QDP(a03, k3, q); \
  q = _mm512_set1_epi32(q1[i]);                                                              \
  VEDET_QDP(a10, k0, q); VEDET_QDP(a11, k1, q); VEDET_QDP(a12, k2, q); VEDET_QDP(a13, k3, q); \
  q = _mm512_set1_epi32(q2[i]);                                                              \
  VEDET_QDP(a20, k0, q); VEDET_QDP(a21, k1, q); VEDET_QDP(a22, k2, q); VEDET_QDP(a23, k3, q); \
  q = _mm512_set1_epi32(q3[i]);                                                              \
  VEDET_QDP(a30, k0, q); VEDET_QDP(a31, k1, q); VEDET_QDP(a32, k2, q); VEDET_QDP(a33, k3, q);
// s[r * kTileKeys + g * 16 + lane] = a<r><g> (s: the step's first key in row 0 of the tile).
#define VEDET_QK_ROW(r, x0, x1, x2, x3)                                                   \
  _mm512_storeu_si512(s + r * kTileKeys + 0, x0);                                         \
  _mm512_storeu_si512(s + r * kTileKeys + 16, x1);                                        \
  _mm512_storeu_si512(s + r * kTileKeys + 32, x2);                                        \
  _mm512_storeu_si512(s + r * kTileKeys + 48, x3);
#define VEDET_QK_STORE                                                                    \
  VEDET_QK_ROW(0, a00, a01, a02, a03) VEDET_QK_ROW(1, a10, a11, a12, a13)                 \
  VEDET_QK_ROW(2, a20, a21, a22, a23) VEDET_QK_ROW(3, a30, a31, a32, a33)

// The scores of one step (4 rows x 64 keys) into the tile layout above.
template <bool kBytes>
__attribute__((noinline)) void qk4x4(const int32_t* qp, int hw, const int32_t* kp,
                                     const int32_t* kc, int32_t* s) {
  VEDET_QK_DECL
  for (int i = 0; i < hw; ++i) {
    VEDET_QK_STEP
  }
  VEDET_QK_STORE
}

// The exponential step of 4 rows over one tile: their scores (ts), the constants of their
// running maxima, where e, its sums and the live blocks go.
struct ExpRows {
  alignas(64) int32_t sums[4 * 16];  // int32 partial sums of e per row
  const ExpConst512* c;
  const int32_t* ts;  // scores of row 0 (row stride kTileKeys)
  int32_t* ebuf;      // e pairs of row 0 (row stride kTileBlocks * 16)
  int64_t* sum;       // the rows' l (the sums are added when finished)
  uint32_t* nz_out;
  int64_t cm[4];  // exp_row_const of each row
  int32_t thr[4];
  int n;               // keys of the tile
  int g0;              // the current step's first 16-key group
  __mmask16 valid[4];  // its groups' valid keys
  uint32_t nz[4];
};

inline void exp_step(ExpRows* x, int g0) {
  x->g0 = g0;
  for (int g = 0; g < 4; ++g) x->valid[g] = prefix_mask16(x->n - 16 * (g0 + g));
}

inline void exp_finish(ExpRows* x) {
  for (int r = 0; r < 4; ++r) {
    x->nz_out[r] = x->nz[r];
    x->sum[r] += _mm512_reduce_add_epi32(_mm512_load_si512(x->sums + 16 * r));
  }
}

// The e of pair p (row p / 2, groups 2 (p % 2), + 1) of the current step: packed into ebuf,
// added to the sums, the block marked in nz when it has live keys.
inline void exp_pair(ExpRows* x, int p) {
  const int r = p >> 1, h = p & 1;
  const int32_t* sp = x->ts + r * kTileKeys + (x->g0 + 2 * h) * 16;
  const __m512i sA = _mm512_loadu_si512(sp), sB = _mm512_loadu_si512(sp + 16);
  const __m512i thr = _mm512_set1_epi32(x->thr[r]);
  const __mmask16 liveA = _mm512_mask_cmpge_epi32_mask(x->valid[2 * h], sA, thr);
  const __mmask16 liveB = _mm512_mask_cmpge_epi32_mask(x->valid[2 * h + 1], sB, thr);
  const int b = x->g0 / 2 + h;  // the 32-key block
  int32_t* eb = x->ebuf + r * (kTileBlocks * 16) + 16 * b;
  if ((liveA | liveB) == 0) {
    _mm512_storeu_si512(eb, _mm512_setzero_si512());
    return;
  }
  const ExpConst512& c = *x->c;
  const __m512i cmA = _mm512_set1_epi64(x->cm[r]), cmB = cmA;
  VEDET_EXP_CONSTS
  __m512i eA, eB;
  VEDET_EXP_A(A) VEDET_EXP_A(B)
  VEDET_EXP_B(A) VEDET_EXP_B(B)
  VEDET_EXP_C(A) VEDET_EXP_C(B)
  // e <= P < 2^15: the pair packs without saturating and sums as int16 by vpdpwssd.
  const __m512i e = _mm512_packus_epi32(eA, eB);
  _mm512_storeu_si512(eb, e);
  int32_t* sv = x->sums + 16 * r;
  _mm512_store_si512(sv, _mm512_dpwssd_epi32(_mm512_load_si512(sv), e, _mm512_set1_epi16(1)));
  x->nz[r] |= 1u << b;
}

// qk4x4 of one step (into s) with the 8 exp_pair of x's current step (the previous row block,
// same keys) spread over its loop, so that the exponentials overlap the dot-product chains.
template <bool kBytes>
__attribute__((noinline)) void qk4x4_exp(const int32_t* qp, int hw, const int32_t* kp,
                                         const int32_t* kc, int32_t* s, ExpRows* x) {
  VEDET_QK_DECL
  // One pair per iteration of the first 8 (spreading them over the loop measured no faster).
  for (int i = 0; i < hw; ++i) {
    VEDET_QK_STEP
    if (i < 8) exp_pair(x, i);
  }
  for (int p = hw; p < 8; ++p) exp_pair(x, p);
  VEDET_QK_STORE
}

// acc[0..16) += s (int32 -> int64).
inline void add_to_i64(int64_t* acc, __m512i s) {
  const __m512i lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(s));
  const __m512i hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(s, 1));
  _mm512_storeu_si512(acc, _mm512_add_epi64(_mm512_loadu_si512(acc), lo));
  _mm512_storeu_si512(acc + 8, _mm512_add_epi64(_mm512_loadu_si512(acc + 8), hi));
}

// P V for R rows (e pairs at eb[r * 128 + p]) and D 16-dimension vectors from dimension d0
// over the 32-key blocks of bmask, added into acc (int64, row stride hd16).
#define VEDET_PV_DECL1(r) __m512i s##r##0 = z;
#define VEDET_PV_DECL2(r) __m512i s##r##0 = z, s##r##1 = z;
#define VEDET_PV_DECL4(r) __m512i s##r##0 = z, s##r##1 = z, s##r##2 = z, s##r##3 = z;
#define VEDET_PV_BODY1(r) e = _mm512_set1_epi32(erow[r * 128 + l]); VEDET_DP(s##r##0, v0, e);
#define VEDET_PV_BODY2(r) \
  e = _mm512_set1_epi32(erow[r * 128 + l]); VEDET_DP(s##r##0, v0, e); VEDET_DP(s##r##1, v1, e);
#define VEDET_PV_BODY4(r)                                                                  \
  e = _mm512_set1_epi32(erow[r * 128 + l]); VEDET_DP(s##r##0, v0, e); VEDET_DP(s##r##1, v1, e); \
  VEDET_DP(s##r##2, v2, e); VEDET_DP(s##r##3, v3, e);
// The int32 sums go through a small buffer before the int64 additions: with the additions in
// the same function GCC 12 copies every accumulator around each vpdpwssd.
#define VEDET_PV_FLUSH1(r) _mm512_storeu_si512(part + (r * D + 0) * 16, s##r##0);
#define VEDET_PV_FLUSH2(r) VEDET_PV_FLUSH1(r) _mm512_storeu_si512(part + (r * D + 1) * 16, s##r##1);
#define VEDET_PV_FLUSH4(r)                                                                \
  VEDET_PV_FLUSH2(r) _mm512_storeu_si512(part + (r * D + 2) * 16, s##r##2);               \
  _mm512_storeu_si512(part + (r * D + 3) * 16, s##r##3);
#define VEDET_PV_LOAD1 const __m512i v0 = _mm512_loadu_si512(vl);
#define VEDET_PV_LOAD2 VEDET_PV_LOAD1 const __m512i v1 = _mm512_loadu_si512(vl + 16);
#define VEDET_PV_LOAD4                                                                    \
  VEDET_PV_LOAD2 const __m512i v2 = _mm512_loadu_si512(vl + 32);                          \
  const __m512i v3 = _mm512_loadu_si512(vl + 48);
#define VEDET_DEFINE_PV(NAME, ROWS, R, DD)                                                    \
  __attribute__((noinline)) void NAME##_sums(const int32_t* eb, const int32_t* vp, int hd16,  \
                                             int d0, uint32_t bmask, int32_t* part) {         \
    constexpr int D = DD;                                                                     \
    const __m512i z = _mm512_setzero_si512();                                                 \
    ROWS(VEDET_PV_DECL##DD)                                                                   \
    while (bmask != 0) {                                                                      \
      const int b = __builtin_ctz(bmask);                                                     \
      bmask &= bmask - 1;                                                                     \
      const int32_t* vrow = vp + static_cast<size_t>(16 * b) * hd16 + d0;                     \
      const int32_t* erow = eb + 16 * b;                                                      \
      for (int l = 0; l < 16; ++l) {                                                          \
        const int32_t* vl = vrow + static_cast<size_t>(l) * hd16;                             \
        VEDET_PV_LOAD##DD                                                                     \
        __m512i e;                                                                            \
        ROWS(VEDET_PV_BODY##DD)                                                               \
      }                                                                                       \
    }                                                                                         \
    ROWS(VEDET_PV_FLUSH##DD)                                                                  \
  }                                                                                           \
  void NAME(const int32_t* eb, const int32_t* vp, int hd16, int d0, uint32_t bmask,           \
            int64_t* acc) {                                                                   \
    alignas(64) int32_t part[R * DD * 16];                                                    \
    NAME##_sums(eb, vp, hd16, d0, bmask, part);                                               \
    for (int r = 0; r < R; ++r)                                                               \
      for (int d = 0; d < DD; ++d)                                                            \
        add_to_i64(acc + r * hd16 + d0 + 16 * d, _mm512_load_si512(part + (r * DD + d) * 16)); \
  }
VEDET_DEFINE_PV(pv8x1, VEDET_ROWS8, 8, 1)
VEDET_DEFINE_PV(pv8x2, VEDET_ROWS8, 8, 2)
VEDET_DEFINE_PV(pv4x1, VEDET_ROWS4, 4, 1)
VEDET_DEFINE_PV(pv4x2, VEDET_ROWS4, 4, 2)
VEDET_DEFINE_PV(pv4x4, VEDET_ROWS4, 4, 4)

// =============================================================================================
// The hooks of attention_x86_impl.h
// =============================================================================================

struct Avx512Vnni {
  static constexpr int kLanes = 16;      // 16-key groups
  static constexpr int kQkGroups = 4;    // qk4x4
  static constexpr bool kPvRows8 = true;  // 32 zmm: pv8x1 / pv8x2

  using ExpConst = ExpConst512;
  using ExpRows = ::vedet::kernels::ExpRows;
  static ExpConst make_exp_const(const SoftmaxParams& p) {
    ExpConst c;
    const int n = p.to_exp2.right_shift();
    const int sb = 15 + quant::softmax_table_shift(p.prob_one);  // 16..30
    c.mult = _mm512_set1_epi64(p.to_exp2.multiplier());
    c.shift_n = _mm512_set1_epi64(n);
    c.shift_32n = _mm512_set1_epi64(32 - n);
    alignas(64) uint32_t tp[32];
    for (int j = 0; j < 32; ++j) tp[j] = quant::softmax_table_entry(p.prob_one, j);
    c.tp0 = _mm512_load_si512(tp);
    c.tp1 = _mm512_load_si512(tp + 16);
    c.m_mult = p.to_exp2.multiplier();
    c.bias = ((uint64_t(1) << (n - 1)) - 1) + (uint64_t(sb) << (26 + n));
    return c;
  }

  // int8 Q and K are multiplied as bytes (qk_dp); 13-bit ones as int16 pairs.
  template <class T>
  static constexpr bool qk_bytes() {
    return sizeof(T) == 1;
  }

  // K tile -> kp[g][i][16]: lane j of (g, i) = (k[16g + j][2i], k[16g + j][2i + 1]) as int16
  // pairs, or for int8 the 4 bytes k[16g + j][4i .. 4i + 3] and kc[16g + j] = -128 x the key's
  // element sum; zero beyond the n keys and the hd elements; ng groups written.
  template <class T>
  static void pack_k(const T* k, int ldk, int n, int hd, int hw, int ng, int32_t* kp,
                     int32_t* kc) {
    if constexpr (qk_bytes<T>()) {
      const __m512i ones = _mm512_set1_epi8(1);
      for (int g = 0; g < ng; ++g) {
        __m512i ksum = _mm512_setzero_si512();
        for (int e0 = 0; e0 < hd; e0 += 64) {
          __m512i r[16];
#pragma GCC unroll 16
          for (int j = 0; j < 16; ++j) {
            const int key = 16 * g + j;
            r[j] = key < n ? _mm512_maskz_loadu_epi8(prefix_mask64(hd - e0),
                                                     k + static_cast<size_t>(key) * ldk + e0)
                           : _mm512_setzero_si512();
          }
          transpose16(r);
          // As below: rows beyond hw land in the next group or in kp's slack.
          int32_t* dst = kp + (static_cast<size_t>(g) * hw + e0 / 4) * 16;
#pragma GCC unroll 16
          for (int i = 0; i < 16; ++i) {
            _mm512_storeu_si512(dst + 16 * i, r[i]);
            ksum = _mm512_dpbusd_epi32(ksum, ones, r[i]);
          }
        }
        _mm512_storeu_si512(kc + 16 * g,
                            _mm512_sub_epi32(_mm512_setzero_si512(), _mm512_slli_epi32(ksum, 7)));
      }
      return;
    }
    const int hp = hw;
    for (int g = 0; g < ng; ++g) {
      for (int e0 = 0; e0 < hd; e0 += 32) {
        __m512i r[16];
#pragma GCC unroll 16
        for (int j = 0; j < 16; ++j) {
          const int key = 16 * g + j;
          r[j] = key < n ? load_elems32(k + static_cast<size_t>(key) * ldk + e0, hd - e0)
                         : _mm512_setzero_si512();
        }
        transpose16(r);
        // All 16 rows: rows beyond hp land in the next group (written after this one) or in the
        // slack after the last group (kp has 16 rows of it).
        int32_t* dst = kp + (static_cast<size_t>(g) * hp + e0 / 2) * 16;
#pragma GCC unroll 16
        for (int i = 0; i < 16; ++i) _mm512_storeu_si512(dst + 16 * i, r[i]);
      }
    }
  }

  // V tile -> vp[p][hd16] for pairs p = 16 b + l of keys (32 b + kpair(l), 32 b + kpair(l) + 1):
  // element i is (v[key0][i], v[key1][i]) as int16; zero beyond n keys and hd. nb blocks written.
  static void pack_v(const int8_t* v, int ldv, int n, int hd, int hd16, int nb, int32_t* vp) {
    for (int b = 0; b < nb; ++b) {
      for (int l = 0; l < 16; ++l) {
        const int j0 = 32 * b + kpair(l), j1 = j0 + 1;
        int32_t* dst = vp + static_cast<size_t>(16 * b + l) * hd16;
        const int8_t* r0 = v + static_cast<size_t>(j0) * ldv;
        const int8_t* r1 = v + static_cast<size_t>(j1) * ldv;
        for (int i0 = 0; i0 < hd16; i0 += 16) {
          const __mmask16 m = prefix_mask16(hd - i0);
          const __m128i a = j0 < n ? _mm_maskz_loadu_epi8(m, r0 + i0) : _mm_setzero_si128();
          const __m128i bb = j1 < n ? _mm_maskz_loadu_epi8(m, r1 + i0) : _mm_setzero_si128();
          const __m256i ab =
              _mm256_set_m128i(_mm_unpackhi_epi8(a, bb), _mm_unpacklo_epi8(a, bb));
          _mm512_storeu_si512(dst + i0, _mm512_cvtepi8_epi16(ab));
        }
      }
    }
  }

  // The scores of 4 query rows over one tile of n keys into ts[r][key] and their maxima
  // (tmax[r], over the n keys); with prev, the exponentials of the previous row block run
  // inside the Q K^T loops (step by step: the same keys) and are finished.
  template <class T>
  static void qk_rows4(const int32_t* qp, int hw, const int32_t* kp, const int32_t* kc, int n,
                       int32_t* ts, int32_t* tmax, ExpRows* prev) {
    constexpr bool kBytes = qk_bytes<T>();
    const int ng = (n + 15) / 16;
    __m512i m0 = _mm512_set1_epi32(INT32_MIN), m1 = m0, m2 = m0, m3 = m0;
    for (int g0 = 0; g0 < ng; g0 += 4) {
      const int32_t* kg = kp + static_cast<size_t>(g0) * hw * 16;
      int32_t* s = ts + 16 * g0;
      if (prev != nullptr) {
        exp_step(prev, g0);
        qk4x4_exp<kBytes>(qp, hw, kg, kc + 16 * g0, s, prev);
      } else {
        qk4x4<kBytes>(qp, hw, kg, kc + 16 * g0, s);
      }
      for (int g = 0; g < 4; ++g) {
        const __mmask16 valid = prefix_mask16(n - 16 * (g0 + g));
        const int32_t* sg = s + 16 * g;
        m0 = _mm512_mask_max_epi32(m0, valid, m0, _mm512_loadu_si512(sg));
        m1 = _mm512_mask_max_epi32(m1, valid, m1, _mm512_loadu_si512(sg + kTileKeys));
        m2 = _mm512_mask_max_epi32(m2, valid, m2, _mm512_loadu_si512(sg + 2 * kTileKeys));
        m3 = _mm512_mask_max_epi32(m3, valid, m3, _mm512_loadu_si512(sg + 3 * kTileKeys));
      }
    }
    tmax[0] = _mm512_reduce_max_epi32(m0);
    tmax[1] = _mm512_reduce_max_epi32(m1);
    tmax[2] = _mm512_reduce_max_epi32(m2);
    tmax[3] = _mm512_reduce_max_epi32(m3);
    if (prev != nullptr) exp_finish(prev);
  }

  static void exp_begin(ExpRows* x, const int32_t* ts, int n, const int32_t* rmax,
                        const int32_t* thr, const ExpConst& ec, int32_t* ebuf, int64_t* sum,
                        uint32_t* nz) {
    x->c = &ec;
    x->ts = ts;
    x->ebuf = ebuf;
    x->sum = sum;
    x->nz_out = nz;
    x->n = n;
    for (int r = 0; r < 4; ++r) {
      x->cm[r] = exp_row_const_s(rmax[r], ec);
      x->thr[r] = thr[r];
      x->nz[r] = 0;
      _mm512_store_si512(x->sums + 16 * r, _mm512_setzero_si512());
    }
  }

  static void exp_rows4(ExpRows* x) {
    const int ng = (x->n + 15) / 16;
    for (int g0 = 0; g0 < ng; g0 += 4) {
      exp_step(x, g0);
      for (int p = 0; p < 8; ++p) exp_pair(x, p);
    }
    exp_finish(x);
  }

  // All hd16 / 16 dimension vectors of 8 (rows8; hd16 <= 32) or 4 rows.
  static void pv_rows(bool rows8, const int32_t* eb, const int32_t* vp, int hd16, uint32_t bmask,
                      int64_t* acc) {
    const int nd = hd16 / 16;
    if (rows8) {
      if (nd == 2)
        pv8x2(eb, vp, hd16, 0, bmask, acc);
      else
        pv8x1(eb, vp, hd16, 0, bmask, acc);
      return;
    }
    int d = 0;
    for (; d + 4 <= nd; d += 4) pv4x4(eb, vp, hd16, 16 * d, bmask, acc);
    if (nd - d >= 2) {
      pv4x2(eb, vp, hd16, 16 * d, bmask, acc);
      d += 2;
    }
    if (nd - d == 1) pv4x1(eb, vp, hd16, 16 * d, bmask, acc);
  }

};

}  // namespace

void attention_s8_avx512vnni(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                             const int8_t* v, int ldv, int tokens, int hd,
                             const AttentionParams& p, int16_t* out, int ldo, void* scratch) {
  if (!attention_impl<Avx512Vnni>(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

void attention_s16_avx512vnni(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                              const int8_t* v, int ldv, int tokens, int hd,
                              const AttentionParams& p, int16_t* out, int ldo, void* scratch) {
  if (!attention_impl<Avx512Vnni>(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

bool softmax_exp_avx512vnni(const int32_t* scores, int n, int32_t row_max,
                            const quant::SoftmaxParams& p, int32_t* e) {
  int32_t d0 = 0;
  if (!exp_threshold(p, &d0)) {
    for (int j = 0; j < n; ++j) e[j] = quant::softmax_exp(scores[j], row_max, p);
    return false;
  }
  const Avx512Vnni::ExpConst ec = Avx512Vnni::make_exp_const(p);
  const __m512i m = _mm512_set1_epi32(row_max);
  const __m512i cm = exp_row_const(row_max, ec);
  const __m512i thr = _mm512_set1_epi32(row_threshold(row_max, d0));
  alignas(64) int32_t s[64];
  for (int j = 0; j < n; j += 64) {
    __mmask16 valid[4], live[4];
    __m512i ev[4];
    for (int g = 0; g < 4; ++g) {
      valid[g] = prefix_mask16(n - j - 16 * g);
      // Scores above the maximum are clamped (softmax_exp clamps d to 0); the kernel's maximum
      // is exact, so it never needs to.
      const __m512i sc = _mm512_maskz_loadu_epi32(valid[g], scores + j + 16 * g);
      _mm512_store_si512(s + 16 * g, _mm512_min_epi32(sc, m));
    }
    exp16x4(s, cm, thr, valid, ec, ev, live);
    for (int g = 0; g < 4; ++g) _mm512_mask_storeu_epi32(e + j + 16 * g, valid[g], ev[g]);
  }
  return true;
}

bool attention_exp_threshold_avx512vnni(const quant::SoftmaxParams& p, int32_t* d0) {
  return exp_threshold(p, d0);
}

}  // namespace kernels
}  // namespace vedet