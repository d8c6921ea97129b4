// Fused streaming attention, AVX-512 (F, BW, DQ, VL) + VNNI. Bit-exact with
// attention_scalar.cc (see attention_x86.h for the method). Compiled with
// -mavx512f -mavx512bw -mavx512dq -mavx512vl -mavx512vnni -mavx2 -mfma; everything here except
// the four entry points and the test hooks has internal linkage.
// GCC 12.2's AVX-512 headers trip -Wuninitialized on their own _mm512_undefined_* (GCC bug
// 105593, fixed in 12.3): silenced for the header only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop

#include <cstddef>
#include <cstdint>

#include "../attention.h"
#include "attention_x86.h"
#include "vedet/quant/fixed_exp.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"
#include "vedet/quant/tables.h"

namespace vedet {
namespace kernels {
namespace {

using quant::SoftmaxParams;
namespace qd = quant::detail;

// =============================================================================================
// Exactness setup (scalar; the same code as in attention_avx2.cc)
// =============================================================================================
//
// The vector evaluation of softmax_exp (exp16x4 below) follows the recipe of fixed_exp.h step by
// step; it relies on these properties of the constants (checked once):
//   * every Horner value a (c4, then c_i - round(a lo / 2^32)) is in [0, 2^36) for every
//     lo < 2^26, so the products a lo are exact in 64 bits and the rounding shifts are the
//     reference's (non-negative operands: logical = arithmetic shifts); c4 and c3 < 2^32 (they
//     are multiplied as 32-bit operands);
//   * the table is decreasing with 2 T[63] >= T[0] and T[0] <= 2^31 (used by the zero bound).
// Zero bound: p32 <= 2^32, so y = round(T[hi] p32 / 2^(33+k)) <= yb(k, hi) = round(T[hi] /
// 2^(k+1)) and e = round(y P / 2^30) <= eb(k, hi) = round(yb P / 2^30). eb is non-increasing in
// c = 64 k + hi (the table properties above), so with c0 = the smallest c with eb(c) = 0 (or
// 31 * 64: k >= 31 is 0 by the recipe), every u = -t >= u0 = c0 2^20 gives e = 0. t is a
// non-decreasing function of d (requantize), so d0 = the smallest d with -t(d) < u0 (binary
// search with the scalar requantize) has: d < d0 => e = 0 exactly; d >= d0 => 0 <= u < u0 <=
// 31 * 2^26 (no clamp of t, k <= 30), which is what the vector code assumes on its live lanes.

bool compute_constants_ok() {
  const int64_t lo_max = (int64_t(1) << 26) - 1;
  auto rmul = [lo_max](int64_t a) { return (a * lo_max + (int64_t(1) << 31)) >> 32; };
  const int64_t c1 = qd::kExp2Poly[0], c2 = qd::kExp2Poly[1], c3 = qd::kExp2Poly[2],
                c4 = qd::kExp2Poly[3];
  const int64_t lim = int64_t(1) << 36;
  if (c4 < 0 || c4 >= (int64_t(1) << 32) || c3 >= (int64_t(1) << 32)) return false;
  // a_{i} <= c_i (the subtracted term is >= 0) and a_{i} >= c_i - rmul(c_{i+1}).
  if (c3 - rmul(c4) < 0 || c2 - rmul(c3) < 0 || c1 - rmul(c2) < 0) return false;
  if (c1 >= lim || c2 >= lim || c3 >= lim || rmul(c1) > lim) return false;
  if (qd::kExp2Table[0] > (uint32_t(1) << 31)) return false;
  for (int i = 1; i < 64; ++i)
    if (qd::kExp2Table[i] >= qd::kExp2Table[i - 1]) return false;
  return uint64_t(qd::kExp2Table[63]) * 2 >= qd::kExp2Table[0];
}

// Evaluated per call (some tens of ns): no function-local static, hence no __cxa_guard.
bool constants_ok() { return compute_constants_ok(); }

bool exp_threshold(const SoftmaxParams& p, int32_t* d0) {
  if (!constants_ok()) return false;
  if (p.prob_one < 1 || p.prob_one > 32767 || p.to_exp2.is_zero()) return false;
  const int n = p.to_exp2.right_shift();
  if (n < 1 || n > 31) return false;  // 31: the odd lanes' u is moved up by 32 - n
  const int64_t P = p.prob_one;
  auto eb = [P](int c) {
    const int k = c >> 6, hi = c & 63;
    const uint64_t yb = (uint64_t(qd::kExp2Table[hi]) + (uint64_t(1) << k)) >> (k + 1);
    return (int64_t(yb) * P + (int64_t(1) << 29)) >> 30;
  };
  int lo = 0, hi = 31 * 64;  // eb(31 * 64) := 0
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    if (eb(mid) == 0)
      hi = mid;
    else
      lo = mid + 1;
  }
  const int64_t u0 = int64_t(lo) << 20;
  auto u_of = [&p](int64_t d) { return -int64_t(quant::requantize(int32_t(d), p.to_exp2)); };
  if (u_of(INT32_MIN) < u0) return false;  // never with prepare_softmax's range (scale >= 1)
  int64_t dlo = INT32_MIN, dhi = 0;  // u(dlo) >= u0 > u(dhi) (u(0) = 0)
  while (dhi - dlo > 1) {
    const int64_t mid = dlo + (dhi - dlo) / 2;
    if (u_of(mid) < u0)
      dhi = mid;
    else
      dlo = mid;
  }
  *d0 = int32_t(dhi);
  return true;
}

inline int32_t row_threshold(int32_t row_max, int32_t d0) {
  const int64_t t = int64_t(row_max) + d0;
  return t < INT32_MIN ? INT32_MIN : int32_t(t);
}

// =============================================================================================
// softmax_exp on 16 lanes
// =============================================================================================

struct ExpConst {
  __m512i mult;     // epi64: M of to_exp2
  __m512i round_n;  // epi64: 2^(n-1) - 1
  __m512i shift_n;  // epi64: n
  __m512i shift_32n;  // epi64: 32 - n
  __m512i t0, t1, t2, t3;  // kExp2Table
  __m512i p_hi;     // epi32: P << 16 (vpmaddwd: (y >> 16) P)
  __m512i p_lo;     // epi32: P (vpmulhuw: ((y mod 2^16) P) >> 16)
};

ExpConst make_exp_const(const SoftmaxParams& p) {
  ExpConst c;
  const int n = p.to_exp2.right_shift();
  c.mult = _mm512_set1_epi64(p.to_exp2.multiplier());
  c.round_n = _mm512_set1_epi64((int64_t(1) << (n - 1)) - 1);
  c.shift_n = _mm512_set1_epi64(n);
  c.shift_32n = _mm512_set1_epi64(32 - n);
  c.t0 = _mm512_loadu_si512(qd::kExp2Table);
  c.t1 = _mm512_loadu_si512(qd::kExp2Table + 16);
  c.t2 = _mm512_loadu_si512(qd::kExp2Table + 32);
  c.t3 = _mm512_loadu_si512(qd::kExp2Table + 48);
  c.p_hi = _mm512_set1_epi32(p.prob_one << 16);
  c.p_lo = _mm512_set1_epi32(p.prob_one);
  return c;
}

// e = softmax_exp(s, m) on the lanes of `valid` with s >= thr = row_threshold(m, d0) ("live"),
// 0 elsewhere (exact: below thr e = 0 by the bound). m is the row maximum broadcast and s <= m
// (the kernel's m is the exact row maximum; the test hook clamps). Lanes hold 32-bit values;
// 64-bit products are formed for the even lanes (low dwords) and the odd lanes (moved down)
// separately ("e" / "o" values, 64-bit; vpmuludq reads only the low dword of each qword).
// Per live lane, with a = m - s in [0, -d0] (< 2^31):
//   u  = -requantize(-a, to_exp2) = (a M + 2^(n-1) - 1) >> n   (floor((h - aM) / 2^n), negated);
//        the odd lanes' u lands in the high dword by << (32 - n) instead (n <= 31; u < 2^31)
//   k  = u >> 26, hi = (u >> 20) & 63, lo = (u & (2^20 - 1)) << 6   (fixed_exp.h's k, hi, lo)
//   Horner, exactly the reference's int64 steps a <- c_i - ((a lo + 2^31) >> 32):
//     a3 = ((c3 2^32 + 2^31 - 1) - c4 lo) >> 32   (c - floor(z / 2^32) = floor((c 2^32 - z +
//          2^32 - 1) / 2^32); < 2^32, kept in the low dword)
//     a2, a1 as written (64-bit), q = (a1 lo + 2^31 + 7 2^32) >> 36 = (r4 + 7) >> 4, so that
//     p32 = round(p36 / 16) = 2^32 - q
//   D  = floor(T p32 / 2^32) = T - ceil(T q / 2^32)
//   y  = (T p32 + 2^(32+k)) >> (33+k) = (D + 2^k) >> (k+1) = ((D >> k) + 1) >> 1  (nested floors)
//   e  = (y P + 2^29) >> 30 = ((y >> 16) P + (((y mod 2^16) P) >> 16) + 2^13) >> 14
//        (y <= 2^30: vpmaddwd for the high half, vpmulhuw for the low half, no 64-bit product)
// The macros evaluate one step for the suffix X, so that exp16x4 can interleave four vectors
// (the dependency chain of one evaluation is ~80 cycles; independent ones fill the pipes).
#define VEDET_HI_TO_LO(x) _mm512_shuffle_epi32(x, _MM_PERM_DDBB)  // dwords 1,1,3,3,...
#define VEDET_EXP_A(X)                                                                      \
  const __m512i a##X = _mm512_sub_epi32(m##X, s##X);                                        \
  const __m512i ue##X = _mm512_srlv_epi64(                                                  \
      _mm512_add_epi64(_mm512_mul_epu32(a##X, c.mult), c.round_n), c.shift_n);              \
  const __m512i uh##X = _mm512_sllv_epi64(                                                  \
      _mm512_add_epi64(_mm512_mul_epu32(VEDET_HI_TO_LO(a##X), c.mult), c.round_n),          \
      c.shift_32n);                                                                         \
  const __m512i u##X = _mm512_mask_blend_epi32(0xAAAA, ue##X, uh##X);
#define VEDET_EXP_B(X)                                                                      \
  const __m512i k##X = _mm512_srli_epi32(u##X, 26);                                         \
  const __m512i idx##X = _mm512_srli_epi32(u##X, 20);                                       \
  const __m512i t##X = _mm512_mask_blend_epi32(                                             \
      _mm512_test_epi32_mask(idx##X, bit5), _mm512_permutex2var_epi32(c.t0, idx##X, c.t1),  \
      _mm512_permutex2var_epi32(c.t2, idx##X, c.t3));                                       \
  const __m512i l32##X = _mm512_srli_epi32(_mm512_slli_epi32(u##X, 12), 6);                 \
  const __m512i le##X = _mm512_and_si512(l32##X, low32);                                    \
  const __m512i lo##X = _mm512_srli_epi64(l32##X, 32);
#define VEDET_EXP_C(X)                                                                      \
  const __m512i a3e##X = VEDET_HI_TO_LO(_mm512_sub_epi64(c3p, _mm512_mul_epu32(c4, le##X))); \
  const __m512i a3o##X = VEDET_HI_TO_LO(_mm512_sub_epi64(c3p, _mm512_mul_epu32(c4, lo##X))); \
  const __m512i a2e##X = _mm512_sub_epi64(                                                  \
      c2, _mm512_srli_epi64(_mm512_add_epi64(_mm512_mul_epu32(a3e##X, le##X), half), 32));  \
  const __m512i a2o##X = _mm512_sub_epi64(                                                  \
      c2, _mm512_srli_epi64(_mm512_add_epi64(_mm512_mul_epu32(a3o##X, lo##X), half), 32));
#define VEDET_EXP_D(X)                                                                      \
  const __m512i a1e##X = _mm512_sub_epi64(                                                  \
      c1, _mm512_srli_epi64(_mm512_add_epi64(_mm512_mullo_epi64(a2e##X, le##X), half), 32)); \
  const __m512i a1o##X = _mm512_sub_epi64(                                                  \
      c1, _mm512_srli_epi64(_mm512_add_epi64(_mm512_mullo_epi64(a2o##X, lo##X), half), 32)); \
  const __m512i qe##X =                                                                     \
      _mm512_srli_epi64(_mm512_add_epi64(_mm512_mullo_epi64(a1e##X, le##X), q_round), 36);  \
  const __m512i qo##X =                                                                     \
      _mm512_srli_epi64(_mm512_add_epi64(_mm512_mullo_epi64(a1o##X, lo##X), q_round), 36);
#define VEDET_EXP_E(X)                                                                      \
  const __m512i we##X = _mm512_add_epi64(_mm512_mul_epu32(t##X, qe##X), ones32);            \
  const __m512i wo##X =                                                                     \
      _mm512_add_epi64(_mm512_mul_epu32(VEDET_HI_TO_LO(t##X), qo##X), ones32);              \
  const __m512i d##X = _mm512_sub_epi32(                                                    \
      t##X, _mm512_mask_blend_epi32(0xAAAA, VEDET_HI_TO_LO(we##X), wo##X));                 \
  const __m512i y##X = _mm512_maskz_srli_epi32(                                             \
      live##X, _mm512_add_epi32(_mm512_srlv_epi32(d##X, k##X), one32), 1);                 \
  e##X = _mm512_srli_epi32(                                                                 \
      _mm512_add_epi32(_mm512_add_epi32(_mm512_madd_epi16(y##X, c.p_hi),                    \
                                        _mm512_mulhi_epu16(y##X, c.p_lo)),                  \
                       round13),                                                            \
      14);
#define VEDET_EXP_CONSTS                                                                    \
  const __m512i half = _mm512_set1_epi64(int64_t(1) << 31);                                 \
  const __m512i bit5 = _mm512_set1_epi32(32);                                               \
  const __m512i one32 = _mm512_set1_epi32(1);                                               \
  const __m512i round13 = _mm512_set1_epi32(1 << 13);                                       \
  const __m512i low32 = _mm512_set1_epi64(0xffffffff);                                      \
  const __m512i c4 = _mm512_set1_epi64(qd::kExp2Poly[3]);                                   \
  const __m512i c3p = _mm512_set1_epi64(                                                    \
      int64_t((uint64_t(qd::kExp2Poly[2]) << 32) + (uint64_t(1) << 31) - 1));               \
  const __m512i c2 = _mm512_set1_epi64(qd::kExp2Poly[1]);                                   \
  const __m512i c1 = _mm512_set1_epi64(qd::kExp2Poly[0]);                                   \
  const __m512i q_round = _mm512_set1_epi64((int64_t(1) << 31) + (int64_t(7) << 32));       \
  const __m512i ones32 = low32;

// Four vectors of one row at once (64 keys; lanes outside each group's valid mask are 0).
inline void exp16x4(const int32_t* sp, __m512i m, __m512i thr, const __mmask16* valid,
                    const ExpConst& c, __m512i* out, __mmask16* live_out) {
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
  const __m512i mA = m, mB = m, mC = m, mD = m;
  VEDET_EXP_CONSTS
  __m512i eA, eB, eC, eD;
  VEDET_EXP_A(A) VEDET_EXP_A(B) VEDET_EXP_A(C) VEDET_EXP_A(D)
  VEDET_EXP_B(A) VEDET_EXP_B(B) VEDET_EXP_B(C) VEDET_EXP_B(D)
  VEDET_EXP_C(A) VEDET_EXP_C(B) VEDET_EXP_C(C) VEDET_EXP_C(D)
  VEDET_EXP_D(A) VEDET_EXP_D(B) VEDET_EXP_D(C) VEDET_EXP_D(D)
  VEDET_EXP_E(A) VEDET_EXP_E(B) VEDET_EXP_E(C) VEDET_EXP_E(D)
  out[0] = eA;
  out[1] = eB;
  out[2] = eC;
  out[3] = eD;
}

// =============================================================================================
// Packing
// =============================================================================================

constexpr int kTileKeys = kAttentionKeyTile;   // 256 keys per tile
constexpr int kTileGroups = kTileKeys / 16;    // 16-key groups
constexpr int kTileBlocks = kTileKeys / 32;    // 32-key blocks (16 e pairs)
constexpr int kChunkRows = 64;                 // query rows per chunk
constexpr int kRowBlock = 4;                   // rows are padded to a multiple of this

inline __mmask32 prefix_mask32(int n) {
  return n >= 32 ? ~__mmask32(0) : n <= 0 ? __mmask32(0) : __mmask32((1u << n) - 1);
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

// K tile -> kp[g][i][16]: lane j of (g, i) = (k[16g + j][2i], k[16g + j][2i + 1]) as int16, zero
// beyond the n keys and the hd elements; ng groups written.
template <class T>
void pack_k(const T* k, int ldk, int n, int hd, int hp, int ng, int32_t* kp) {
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

// V tile -> vp[p][hd16] for pairs p = 16 b + l of keys (32 b + l, 32 b + 16 + l): element i is
// (v[key0][i], v[key1][i]) as int16; zero beyond n keys and hd. nb blocks written.
void pack_v(const int8_t* v, int ldv, int n, int hd, int hd16, int nb, int32_t* vp) {
  for (int b = 0; b < nb; ++b) {
    for (int l = 0; l < 16; ++l) {
      const int j0 = 32 * b + l, j1 = j0 + 16;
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

template <class T>
void pack_q(const T* q, int ldq, int rc, int rows_p, int hd, int hp, int32_t* qp) {
  for (int r = 0; r < rows_p; ++r) {
    for (int i = 0; i < hp; ++i) {
      int32_t lo = 0, hi = 0;
      if (r < rc) {  // rows rc..rows_p-1 are zero padding
        const T* row = q + static_cast<size_t>(r) * ldq;
        lo = row[2 * i];
        if (2 * i + 1 < hd) hi = row[2 * i + 1];
      }
      qp[static_cast<size_t>(r) * hp + i] =
          int32_t(uint32_t(uint16_t(int16_t(lo))) | (uint32_t(uint16_t(int16_t(hi))) << 16));
    }
  }
}

// =============================================================================================
// Microkernels (named accumulators: GCC 12 keeps arrays of vectors live across loops badly)
// =============================================================================================

#define VEDET_DP(acc, a, b) acc = _mm512_dpwssd_epi32(acc, a, b)
#define VEDET_ROWS4(X) X(0) X(1) X(2) X(3)
#define VEDET_ROWS8(X) X(0) X(1) X(2) X(3) X(4) X(5) X(6) X(7)

// Scores of 4 query rows (qp, row stride hp) against 4 key groups (kp, group stride hp * 16):
// s[(4 r + g) * 16 + lane].
__attribute__((noinline)) void qk4x4(const int32_t* qp, int hp, const int32_t* kp, int32_t* s) {
  const __m512i z = _mm512_setzero_si512();
  __m512i a00 = z, a01 = z, a02 = z, a03 = z, a10 = z, a11 = z, a12 = z, a13 = z;
  __m512i a20 = z, a21 = z, a22 = z, a23 = z, a30 = z, a31 = z, a32 = z, a33 = z;
  const size_t gs = static_cast<size_t>(hp) * 16;
  const int32_t* q1 = qp + hp;
  const int32_t* q2 = qp + 2 * hp;
  const int32_t* q3 = qp + 3 * hp;
  for (int i = 0; i < hp; ++i) {
    const int32_t* k = kp + static_cast<size_t>(i) * 16;
    const __m512i k0 = _mm512_loadu_si512(k), k1 = _mm512_loadu_si512(k + gs),
                  k2 = _mm512_loadu_si512(k + 2 * gs), k3 = _mm512_loadu_si512(k + 3 * gs);
    __m512i q = _mm512_set1_epi32(qp[i]);
    VEDET_DP(a00, k0, q); VEDET_DP(a01, k1, q); VEDET_DP(a02, k2, q); VEDET_DP(a03, k3, q);
    q = _mm512_set1_epi32(q1[i]);
    VEDET_DP(a10, k0, q); VEDET_DP(a11, k1, q); VEDET_DP(a12, k2, q); VEDET_DP(a13, k3, q);
    q = _mm512_set1_epi32(q2[i]);
    VEDET_DP(a20, k0, q); VEDET_DP(a21, k1, q); VEDET_DP(a22, k2, q); VEDET_DP(a23, k3, q);
    q = _mm512_set1_epi32(q3[i]);
    VEDET_DP(a30, k0, q); VEDET_DP(a31, k1, q); VEDET_DP(a32, k2, q); VEDET_DP(a33, k3, q);
  }
  _mm512_storeu_si512(s + 0 * 16, a00); _mm512_storeu_si512(s + 1 * 16, a01);
  _mm512_storeu_si512(s + 2 * 16, a02); _mm512_storeu_si512(s + 3 * 16, a03);
  _mm512_storeu_si512(s + 4 * 16, a10); _mm512_storeu_si512(s + 5 * 16, a11);
  _mm512_storeu_si512(s + 6 * 16, a12); _mm512_storeu_si512(s + 7 * 16, a13);
  _mm512_storeu_si512(s + 8 * 16, a20); _mm512_storeu_si512(s + 9 * 16, a21);
  _mm512_storeu_si512(s + 10 * 16, a22); _mm512_storeu_si512(s + 11 * 16, a23);
  _mm512_storeu_si512(s + 12 * 16, a30); _mm512_storeu_si512(s + 13 * 16, a31);
  _mm512_storeu_si512(s + 14 * 16, a32); _mm512_storeu_si512(s + 15 * 16, a33);
}

// acc[0..16) += s (int32 -> int64).
inline void add_to_i64(int64_t* acc, __m512i s) {
  const __m512i lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(s));
  const __m512i hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(s, 1));
  _mm512_storeu_si512(acc, _mm512_add_epi64(_mm512_loadu_si512(acc), lo));
  _mm512_storeu_si512(acc + 8, _mm512_add_epi64(_mm512_loadu_si512(acc + 8), hi));
}

// Pass 1 for 4 query rows and one tile of n keys: lanemax[r][lane] = max(lanemax, scores).
void max_rows4(const int32_t* qp, int hp, const int32_t* kp, int n, int32_t* lanemax,
               int32_t* sbuf) {
  const int ng = (n + 15) / 16;
  for (int g0 = 0; g0 < ng; g0 += 4) {
    qk4x4(qp, hp, kp + static_cast<size_t>(g0) * hp * 16, sbuf);
    for (int r = 0; r < 4; ++r) {
      __m512i mx = _mm512_loadu_si512(lanemax + 16 * r);
      for (int g = 0; g < 4; ++g) {
        const __mmask16 valid = prefix_mask16(n - 16 * (g0 + g));
        mx = _mm512_mask_max_epi32(mx, valid, mx, _mm512_loadu_si512(sbuf + (4 * r + g) * 16));
      }
      _mm512_storeu_si512(lanemax + 16 * r, mx);
    }
  }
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

// All hd16 / 16 dimension vectors of 8 (rows8; hd16 <= 32) or 4 rows.
void pv_rows(bool rows8, const int32_t* eb, const int32_t* vp, int hd16, uint32_t bmask,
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

// Pass 2 (e_j) for 4 query rows and one tile of n keys: the e pairs of every 32-key block into
// ebuf[r][16 b + l] (low half key 32 b + l, high half key 32 b + 16 + l), the sums of e added to
// sum[r], the blocks with live keys (some e_j may be nonzero) in nz[r].
void exp_rows4(const int32_t* qp, int hp, const int32_t* kp, int n, const int32_t* rmax,
               const int32_t* thr, const ExpConst& ec, int32_t* ebuf, int64_t* sum,
               uint32_t* nz, int32_t* sbuf) {
  const int ng = (n + 15) / 16;
  uint32_t nz0 = 0, nz1 = 0, nz2 = 0, nz3 = 0;
  __m512i sv0 = _mm512_setzero_si512(), sv1 = sv0, sv2 = sv0, sv3 = sv0;
  const __m512i m0 = _mm512_set1_epi32(rmax[0]), m1 = _mm512_set1_epi32(rmax[1]),
                m2 = _mm512_set1_epi32(rmax[2]), m3 = _mm512_set1_epi32(rmax[3]);
  const __m512i t0 = _mm512_set1_epi32(thr[0]), t1 = _mm512_set1_epi32(thr[1]),
                t2 = _mm512_set1_epi32(thr[2]), t3 = _mm512_set1_epi32(thr[3]);
  for (int g0 = 0; g0 < ng; g0 += 4) {
    qk4x4(qp, hp, kp + static_cast<size_t>(g0) * hp * 16, sbuf);
    __mmask16 valid[4];
    for (int g = 0; g < 4; ++g) valid[g] = prefix_mask16(n - 16 * (g0 + g));
    const int b0 = g0 / 2;  // the step's two 32-key blocks: b0, b0 + 1
#pragma GCC unroll 4
    for (int r = 0; r < 4; ++r) {
      const __m512i mv = r == 0 ? m0 : r == 1 ? m1 : r == 2 ? m2 : m3;
      const __m512i tv = r == 0 ? t0 : r == 1 ? t1 : r == 2 ? t2 : t3;
      __mmask16 lv[4];
      __m512i e[4];
      exp16x4(sbuf + 4 * r * 16, mv, tv, valid, ec, e, lv);
      const __m512i es =
          _mm512_add_epi32(_mm512_add_epi32(e[0], e[1]), _mm512_add_epi32(e[2], e[3]));
      const uint32_t bits =
          ((lv[0] | lv[1]) != 0 ? 1u << b0 : 0u) | ((lv[2] | lv[3]) != 0 ? 2u << b0 : 0u);
      if (r == 0) sv0 = _mm512_add_epi32(sv0, es), nz0 |= bits;
      if (r == 1) sv1 = _mm512_add_epi32(sv1, es), nz1 |= bits;
      if (r == 2) sv2 = _mm512_add_epi32(sv2, es), nz2 |= bits;
      if (r == 3) sv3 = _mm512_add_epi32(sv3, es), nz3 |= bits;
      int32_t* eb = ebuf + static_cast<size_t>(r) * (kTileBlocks * 16) + 16 * b0;
      _mm512_storeu_si512(eb, _mm512_or_si512(e[0], _mm512_slli_epi32(e[1], 16)));
      _mm512_storeu_si512(eb + 16, _mm512_or_si512(e[2], _mm512_slli_epi32(e[3], 16)));
    }
  }
  nz[0] = nz0;
  nz[1] = nz1;
  nz[2] = nz2;
  nz[3] = nz3;
  sum[0] += _mm512_reduce_add_epi32(sv0);
  sum[1] += _mm512_reduce_add_epi32(sv1);
  sum[2] += _mm512_reduce_add_epi32(sv2);
  sum[3] += _mm512_reduce_add_epi32(sv3);
}

// Prefetches rows [r0, r1) (the first `width` elements of each; row stride ld elements) into L1:
// the next tile, spread over the row blocks of the current one.
template <class T>
inline void prefetch_rows(const T* base, int ld, int r0, int r1, int width) {
  const size_t row_bytes = sizeof(T) * static_cast<size_t>(width);
  for (int r = r0; r < r1; ++r) {
    const char* p = reinterpret_cast<const char*>(base + static_cast<size_t>(r) * ld);
    for (size_t off = 0; off < row_bytes; off += 64) _mm_prefetch(p + off, _MM_HINT_T0);
    _mm_prefetch(p + row_bytes - 1, _MM_HINT_T0);
  }
}

// =============================================================================================
// Scratch layout (offsets from the base; every region a multiple of 64 bytes)
// =============================================================================================

inline size_t up64(size_t n) { return (n + 63) / 64 * 64; }

struct Layout {
  int64_t* acc;      // [rows_p][hd16]
  int32_t* ebuf;     // [rows_p][128]: e pairs of the current tile
  uint32_t* nz;      // [rows_p]: 32-key blocks of the tile with live keys
  int32_t* lanemax;  // [rows_p][16]: pass-1 running maxima per lane
  int32_t* rmax;     // [rows_p]
  int32_t* thr;      // [rows_p]
  int64_t* sum;      // [rows_p]
  int32_t* qp;       // [rows_p][hp]
  int32_t* kp;       // [16][hp][16] + 16 rows of slack
  int32_t* vp;       // [128][hd16]
  int32_t* sbuf;     // [16][16]: scores of 4 rows x 64 keys
  size_t bytes;
};

Layout carve(void* base, int rows_p, int hd16, int hp) {
  char* p = static_cast<char*>(base);
  size_t off = 0;
  auto take = [&](size_t bytes) {
    char* q = p + off;
    off += up64(bytes);
    return q;
  };
  const size_t rp = static_cast<size_t>(rows_p);
  Layout l;
  l.acc = reinterpret_cast<int64_t*>(take(sizeof(int64_t) * rp * hd16));
  l.ebuf = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp * kTileBlocks * 16));
  l.nz = reinterpret_cast<uint32_t*>(take(sizeof(uint32_t) * rp));
  l.lanemax = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp * 16));
  l.rmax = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp));
  l.thr = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp));
  l.sum = reinterpret_cast<int64_t*>(take(sizeof(int64_t) * rp));
  l.qp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp * hp));
  l.kp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * (kTileGroups * hp + 16) * 16));
  l.vp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * (kTileKeys / 2) * hd16));
  l.sbuf = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * 16 * 16));
  l.bytes = off;
  return l;
}

// =============================================================================================
// The kernel
// =============================================================================================

template <class T>
void chunk(const T* q, int ldq, int rc, const T* k, int ldk, const int8_t* v, int ldv,
           int tokens, int hd, const AttentionParams& p, int32_t d0, const ExpConst& ec,
           int16_t* out, int ldo, const Layout& L) {
  const int hd16 = (hd + 15) / 16 * 16;
  const int hp = (hd + 1) / 2;
  const int rows_p = (rc + kRowBlock - 1) / kRowBlock * kRowBlock;
  pack_q(q, ldq, rc, rows_p, hd, hp, L.qp);

  // Pass 1: the exact row maxima.
  for (int r = 0; r < rows_p; ++r)
    _mm512_storeu_si512(L.lanemax + 16 * r, _mm512_set1_epi32(INT32_MIN));
  for (int t0 = 0; t0 < tokens; t0 += kTileKeys) {
    const int n = tokens - t0 < kTileKeys ? tokens - t0 : kTileKeys;
    const int ng = (n + 15) / 16;
    const int ng4 = (ng + 3) / 4 * 4;
    pack_k(k + static_cast<size_t>(t0) * ldk, ldk, n, hd, hp, ng4, L.kp);
    const int next = tokens - t0 - n < kTileKeys ? tokens - t0 - n : kTileKeys;  // keys of t + 1
    const T* knext = k + static_cast<size_t>(t0 + n) * ldk;
    const int nrb = rows_p / 4;
    for (int r0 = 0; r0 < rows_p; r0 += 4) {
      const int rb = r0 / 4;
      prefetch_rows(knext, ldk, next * rb / nrb, next * (rb + 1) / nrb, hd);
      max_rows4(L.qp + static_cast<size_t>(r0) * hp, hp, L.kp, n, L.lanemax + 16 * r0, L.sbuf);
    }
  }
  for (int r = 0; r < rows_p; ++r) {
    const int32_t m = _mm512_reduce_max_epi32(_mm512_loadu_si512(L.lanemax + 16 * r));
    L.rmax[r] = m;
    L.thr[r] = row_threshold(m, d0);
    L.sum[r] = 0;
  }
  for (size_t i = 0; i < static_cast<size_t>(rows_p) * hd16; ++i) L.acc[i] = 0;

  // Pass 2: e_j, l and sum_j e_j v_j.
  for (int t0 = 0; t0 < tokens; t0 += kTileKeys) {
    const int n = tokens - t0 < kTileKeys ? tokens - t0 : kTileKeys;
    const int ng = (n + 15) / 16;
    const int ng4 = (ng + 3) / 4 * 4;
    const int nb = (n + 31) / 32;
    pack_k(k + static_cast<size_t>(t0) * ldk, ldk, n, hd, hp, ng4, L.kp);
    pack_v(v + static_cast<size_t>(t0) * ldv, ldv, n, hd, hd16, nb, L.vp);
    const int next = tokens - t0 - n < kTileKeys ? tokens - t0 - n : kTileKeys;
    const T* knext = k + static_cast<size_t>(t0 + n) * ldk;
    const int8_t* vnext = v + static_cast<size_t>(t0 + n) * ldv;
    const int nrb = rows_p / 4;
    for (int r0 = 0; r0 < rows_p; r0 += 4) {
      const int rb = r0 / 4;
      prefetch_rows(knext, ldk, next * rb / nrb, next * (rb + 1) / nrb, hd);
      prefetch_rows(vnext, ldv, next * rb / nrb, next * (rb + 1) / nrb, hd);
      exp_rows4(L.qp + static_cast<size_t>(r0) * hp, hp, L.kp, n, L.rmax + r0, L.thr + r0, ec,
                L.ebuf + static_cast<size_t>(r0) * (kTileBlocks * 16), L.sum + r0, L.nz + r0,
                L.sbuf);
    }
    // P V: 8-row blocks for up to 2 dimension vectors, else 4-row blocks; blocks of 32 keys
    // without live keys in any row of a register block are skipped.
    int r0 = 0;
    if (hd16 <= 32) {
      for (; r0 + 8 <= rows_p; r0 += 8) {
        uint32_t bm = 0;
        for (int r = 0; r < 8; ++r) bm |= L.nz[r0 + r];
        if (bm != 0)
          pv_rows(true, L.ebuf + static_cast<size_t>(r0) * (kTileBlocks * 16), L.vp, hd16, bm,
                  L.acc + static_cast<size_t>(r0) * hd16);
      }
    }
    for (; r0 < rows_p; r0 += 4) {
      uint32_t bm = 0;
      for (int r = 0; r < 4; ++r) bm |= L.nz[r0 + r];
      if (bm != 0)
        pv_rows(false, L.ebuf + static_cast<size_t>(r0) * (kTileBlocks * 16), L.vp, hd16, bm,
                L.acc + static_cast<size_t>(r0) * hd16);
    }
  }

  // Output (scalar, as the reference).
  for (int r = 0; r < rc; ++r) {
    const quant::QuantMultiplier m = quant::softmax_output_multiplier(L.sum[r], p.out_base);
    const int64_t* a = L.acc + static_cast<size_t>(r) * hd16;
    int16_t* o = out + static_cast<size_t>(r) * ldo;
    for (int i = 0; i < hd; ++i)
      o[i] = static_cast<int16_t>(quant::clamp_i64(
          int64_t(quant::requantize_i64(a[i], m)) + p.out_zero_point, -32768, 32767));
  }
}

template <class T>
bool attention_impl(const T* q, int ldq, int rows, const T* k, int ldk, const int8_t* v, int ldv,
                    int tokens, int hd, const AttentionParams& p, int16_t* out, int ldo,
                    void* scratch) {
  int32_t d0 = 0;
  if (hd < 1 || !exp_threshold(p.softmax, &d0)) return false;
  if (rows <= 0) return true;
  if (tokens < 0) tokens = 0;
  const int hd16 = (hd + 15) / 16 * 16;
  const int hp = (hd + 1) / 2;
  const int rc_max = rows < kChunkRows ? rows : kChunkRows;
  const Layout L = carve(scratch, (rc_max + kRowBlock - 1) / kRowBlock * kRowBlock, hd16, hp);
  if (L.bytes > attention_scratch_bytes(rows, hd)) return false;  // cannot happen (see .h)
  const ExpConst ec = make_exp_const(p.softmax);
  for (int r0 = 0; r0 < rows; r0 += kChunkRows) {
    const int rc = rows - r0 < kChunkRows ? rows - r0 : kChunkRows;
    chunk(q + static_cast<size_t>(r0) * ldq, ldq, rc, k, ldk, v, ldv, tokens, hd, p, d0, ec,
          out + static_cast<size_t>(r0) * ldo, ldo, L);
  }
  return true;
}

}  // namespace

void attention_s8_avx512vnni(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                             const int8_t* v, int ldv, int tokens, int hd,
                             const AttentionParams& p, int16_t* out, int ldo, void* scratch) {
  if (!attention_impl(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

void attention_s16_avx512vnni(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                              const int8_t* v, int ldv, int tokens, int hd,
                              const AttentionParams& p, int16_t* out, int ldo, void* scratch) {
  if (!attention_impl(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch))
    attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
}

bool softmax_exp_avx512vnni(const int32_t* scores, int n, int32_t row_max,
                            const quant::SoftmaxParams& p, int32_t* e) {
  int32_t d0 = 0;
  if (!exp_threshold(p, &d0)) {
    for (int j = 0; j < n; ++j) e[j] = quant::softmax_exp(scores[j], row_max, p);
    return false;
  }
  const ExpConst ec = make_exp_const(p);
  const __m512i m = _mm512_set1_epi32(row_max);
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
    exp16x4(s, m, thr, valid, ec, ev, live);
    for (int g = 0; g < 4; ++g) _mm512_mask_storeu_epi32(e + j + 16 * g, valid[g], ev[g]);
  }
  return true;
}

bool attention_exp_threshold_avx512vnni(const quant::SoftmaxParams& p, int32_t* d0) {
  return exp_threshold(p, d0);
}

}  // namespace kernels
}  // namespace vedet
