// AVX-512 VNNI kernels: vpdpbusd for int8 x int8, vpdpwssd for int16 x int8 and int16 x int16
// (12-bit weights), 16 output channels per zmm (one 64-byte row of the canonical packing is one
// operand), epilogues in zmm with 64-bit products, variable arithmetic shifts and masked stores.
//
// int8 x int8: vpdpbusd multiplies u8 x s8, so the weights go in as W ^ 0x80 = W + 128 and the
// accumulators start at bias - 128 sum_i a[r][i] (computed once per call and row). The int32
// sums wrap modulo 2^32 on the way; the final value fits int32 by the kernels' preconditions,
// so it is exact.
#include "gemm_x86.h"
#include "gemm_x86_impl.h"

namespace vedet {
namespace kernels {
namespace {

// Register tiles: rows x blocks of 16 channels, each weight vector loaded (and flipped) once per
// k-group and used for every row of the tile. Measured on Zen 5 (m = 64): 12 x 2 for int8
// (24 accumulators + 2 weight vectors + broadcast within the 32 zmm), 4 x 2 for the dual GEMM
// (two inputs: 8 rows' worth), 4 x 2 for int16 (two pair vectors per block), 12 x 2 for int16
// weights (channel lanes; 12 x 2 measured 10-20% faster than 8 x 2 at m = 64).
constexpr int kRowsS8 = 12, kBlocksS8 = 2;     // 24 accumulators
constexpr int kRowsDual = 4, kBlocksDual = 2;  // 2 x 8 accumulators
constexpr int kRowsS16 = 4, kBlocksS16 = 2;    // 16 pair accumulators
constexpr int kRowsW16 = 12, kBlocksW16 = 2;   // s16s16: 24 accumulators

inline __mmask16 mask16(int count) {
  return count >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << count) - 1);
}
inline __mmask32 mask32(int count) {
  return count >= 32 ? __mmask32(0xFFFFFFFFu) : __mmask32((1u << count) - 1);
}
inline __mmask8 mask8(int count) {
  return count >= 8 ? __mmask8(0xFF) : __mmask8((1u << count) - 1);
}
inline __m512i load512(const void* p) { return _mm512_load_si512(p); }

// acc += vpdpwssd(a, b) in place. Through the intrinsic, GCC 12 copies some accumulators to a
// fresh register and back around every instruction of the s16 tiles; the asm ties them.
VEDET_ALWAYS_INLINE void dpwssd(__m512i& acc, __m512i a, __m512i b) {
  __asm__("vpdpwssd %2, %1, %0" : "+v"(acc) : "v"(a), "v"(b));
}

struct Clamp512 {
  __m512i lo, hi, zp32, zp64, lo32, hi32;
  bool fits32;
  explicit Clamp512(const OutClamp& c)
      : lo(_mm512_set1_epi64(c.lo)),
        hi(_mm512_set1_epi64(c.hi)),
        zp32(_mm512_set1_epi32(c.zp)),
        zp64(_mm512_set1_epi64(c.zp)),
        lo32(_mm512_set1_epi32(c.fits32 ? int32_t(c.lo) : 0)),
        hi32(_mm512_set1_epi32(c.fits32 ? int32_t(c.hi) : 0)),
        fits32(c.fits32) {}
};

// Vector-order 64-bit constants of the C blocks (s8s8 and dual epilogues): per block, the 8
// even channels then the 8 odd ones.
template <int C>
void derive_s8_512(GroupConsts& g, bool dual) {
  const __m512i one = _mm512_set1_epi64(1), low = _mm512_set1_epi64(0xffffffff);
  for (int j = 0; j < C; ++j) {
    const int s = 16 * j;
    const __m512i m = load512(g.m32 + s), n = load512(g.n32 + s);
    // mul_epi32 reads the low dword of each lane: m as is gives the even channels.
    _mm512_store_si512(g.ma + s, m);
    _mm512_store_si512(g.ma + s + 8, _mm512_srli_epi64(m, 32));
    if (dual) {
      const __m512i mb = load512(g.mb32 + s);
      _mm512_store_si512(g.mb + s, mb);
      _mm512_store_si512(g.mb + s + 8, _mm512_srli_epi64(mb, 32));
    }
    const __m512i ne = _mm512_and_si512(n, low), no = _mm512_srli_epi64(n, 32);
    _mm512_store_si512(g.sh + s, ne);
    _mm512_store_si512(g.sh + s + 8, no);
    _mm512_store_si512(g.rnd + s, _mm512_sllv_epi64(one, _mm512_sub_epi64(ne, one)));
    _mm512_store_si512(g.rnd + s + 8, _mm512_sllv_epi64(one, _mm512_sub_epi64(no, one)));
  }
}

// Channel-order 64-bit constants of the C blocks (s16s8 epilogue).
template <int C>
void derive_s16_512(GroupConsts& g) {
  const __m512i one = _mm512_set1_epi64(1), c31 = _mm512_set1_epi64(31);
  for (int v = 0; v < 2 * C; ++v) {
    const int s = 8 * v;
    const __m512i m =
        _mm512_cvtepi32_epi64(_mm256_load_si256(reinterpret_cast<const __m256i*>(g.m32 + s)));
    const __m512i n =
        _mm512_cvtepi32_epi64(_mm256_load_si256(reinterpret_cast<const __m256i*>(g.n32 + s)));
    const __m512i b =
        _mm512_cvtepi32_epi64(_mm256_load_si256(reinterpret_cast<const __m256i*>(g.init + s)));
    _mm512_store_si512(g.ma + s, m);
    _mm512_store_si512(g.sh + s, n);
    _mm512_store_si512(g.bias64 + s, b);
    _mm512_store_si512(g.rnd + s, _mm512_sllv_epi64(one, _mm512_sub_epi64(n, one)));
    _mm512_store_si512(g.sh2 + s,
                       _mm512_max_epi64(_mm512_sub_epi64(n, c31), _mm512_setzero_si512()));
    g.nest_mask[v] = _mm512_cmpge_epi64_mask(n, c31);
  }
}

// 32-bit finish, valid when every shift of the group is >= 32 and the bounds fit int32:
// floor(x / 2^n) = floor(floor(x / 2^32) / 2^(n-32)), and floor(x / 2^32) is the high dword of
// x = acc M + 2^(n-1) (|x| < 2^62: it fits int32). e, o: x of the even and odd channels.
inline __m512i finish_fast_512(__m512i e, __m512i o, const GroupConsts& g, int s,
                               const Clamp512& cl) {
  const __m512i h = _mm512_mask_shuffle_epi32(o, 0x5555, e, _MM_PERM_DDBB);
  const __m512i v = _mm512_srav_epi32(h, load512(g.sh32 + s));
  return _mm512_add_epi32(_mm512_min_epi32(_mm512_max_epi32(v, cl.lo32), cl.hi32), cl.zp32);
}

// clamp(e, lo, hi) on even channels e and odd channels o, merged back to 16 channel lanes.
inline __m512i clamp_merge_512(__m512i e, __m512i o, const Clamp512& cl) {
  e = _mm512_min_epi64(_mm512_max_epi64(e, cl.lo), cl.hi);
  o = _mm512_min_epi64(_mm512_max_epi64(o, cl.lo), cl.hi);
  // Odd dword 2j + 1 takes the low dword of o's lane j.
  return _mm512_add_epi32(_mm512_mask_shuffle_epi32(e, 0xAAAA, o, _MM_PERM_CCAA), cl.zp32);
}

// 16 int32 accumulators (bias included), constants at vector-order slot s.
inline __m512i requant_512(__m512i x, const GroupConsts& g, int s, const Clamp512& cl, bool fast) {
  const __m512i e = _mm512_mul_epi32(x, load512(g.ma + s));
  const __m512i o = _mm512_mul_epi32(_mm512_srli_epi64(x, 32), load512(g.ma + s + 8));
  if (fast)
    return finish_fast_512(_mm512_add_epi64(e, load512(g.rnd + s)),
                           _mm512_add_epi64(o, load512(g.rnd + s + 8)), g, s, cl);
  return clamp_merge_512(
      _mm512_srav_epi64(_mm512_add_epi64(e, load512(g.rnd + s)), load512(g.sh + s)),
      _mm512_srav_epi64(_mm512_add_epi64(o, load512(g.rnd + s + 8)), load512(g.sh + s + 8)), cl);
}

inline __m512i requant_dual_512(__m512i xa, __m512i xb, const GroupConsts& g, int s,
                                const Clamp512& cl, bool fast) {
  const __m512i e = _mm512_add_epi64(_mm512_mul_epi32(xa, load512(g.ma + s)),
                                     _mm512_mul_epi32(xb, load512(g.mb + s)));
  const __m512i o =
      _mm512_add_epi64(_mm512_mul_epi32(_mm512_srli_epi64(xa, 32), load512(g.ma + s + 8)),
                       _mm512_mul_epi32(_mm512_srli_epi64(xb, 32), load512(g.mb + s + 8)));
  if (fast)
    return finish_fast_512(_mm512_add_epi64(e, load512(g.rnd + s)),
                           _mm512_add_epi64(o, load512(g.rnd + s + 8)), g, s, cl);
  return clamp_merge_512(
      _mm512_srav_epi64(_mm512_add_epi64(e, load512(g.rnd + s)), load512(g.sh + s)),
      _mm512_srav_epi64(_mm512_add_epi64(o, load512(g.rnd + s + 8)), load512(g.sh + s + 8)), cl);
}

// requantize_i64 of 8 int64 accumulators (channel order, slot s) followed by the clamp and the
// zero point, as int64. Fast path when all fit int32 (requantize_i64 is then the int32 rule).
inline __m512i requant_i64_512(__m512i acc, const GroupConsts& g, int s, const Clamp512& cl) {
  const __m512i i32max = _mm512_set1_epi64(INT32_MAX), i32min = _mm512_set1_epi64(INT32_MIN);
  const __m512i m = load512(g.ma + s), rnd = load512(g.rnd + s), sh = load512(g.sh + s);
  const __mmask8 outside =
      _mm512_cmpgt_epi64_mask(acc, i32max) | _mm512_cmplt_epi64_mask(acc, i32min);
  __m512i v;
  if (outside == 0) {
    v = _mm512_srav_epi64(_mm512_add_epi64(_mm512_mul_epi32(acc, m), rnd), sh);
  } else {
    // n <= 30: the int32 rule on the saturated accumulator (which saturates again: scale >= 1).
    const __m512i sat = _mm512_min_epi64(_mm512_max_epi64(acc, i32min), i32max);
    const __m512i d = _mm512_srav_epi64(_mm512_add_epi64(_mm512_mul_epi32(sat, m), rnd), sh);
    // n >= 31: acc = hi 2^31 + lo, (hi M + ((lo M + 2^(n-1)) >> 31)) >> (n - 31). hi fits int32
    // (|acc| < 2^62), so the low dword of the logical shift is enough for mul_epi32.
    const __m512i hi = _mm512_srli_epi64(acc, 31);
    const __m512i lo = _mm512_and_si512(acc, _mm512_set1_epi64(0x7fffffff));
    const __m512i lp = _mm512_srli_epi64(_mm512_add_epi64(_mm512_mul_epu32(lo, m), rnd), 31);
    const __m512i e =
        _mm512_srav_epi64(_mm512_add_epi64(_mm512_mul_epi32(hi, m), lp), load512(g.sh2 + s));
    v = _mm512_mask_blend_epi64(g.nest_mask[s / 8], d, e);
  }
  return _mm512_add_epi64(_mm512_min_epi64(_mm512_max_epi64(v, cl.lo), cl.hi), cl.zp64);
}

// Stores of 16 channel lanes (int32, or truncated like the scalar static_cast) and of 8 int64
// lanes; `count` of them.
inline void store16(int32_t* d, __m512i v, int count) {
  _mm512_mask_storeu_epi32(d, mask16(count), v);
}
inline void store16(int16_t* d, __m512i v, int count) {
  _mm256_mask_storeu_epi16(d, mask16(count), _mm512_cvtepi32_epi16(v));
}
inline void store16(int8_t* d, __m512i v, int count) {
  _mm_mask_storeu_epi8(d, mask16(count), _mm512_cvtepi32_epi8(v));
}
inline void store8q(int64_t* d, __m512i v, int count) {
  _mm512_mask_storeu_epi64(d, mask8(count), v);
}
inline void store8q(int16_t* d, __m512i v, int count) {
  _mm_mask_storeu_epi16(d, mask8(count), _mm512_cvtepi64_epi16(v));
}
inline void store8q(int8_t* d, __m512i v, int count) {
  _mm_mask_storeu_epi8(d, mask8(count), _mm512_cvtepi64_epi8(v));
}

// ---- int8 x int8 ----
//
// vpdpbusd multiplies u8 x s8: the weights go in as W ^ 0x80 = W + 128 (u8), the activations as
// they are (s8), so each accumulator gains 128 sum_i a[r][i], a per-row correction computed once
// per call (row_sums_512) and subtracted from the accumulator starts. The packed padding past k
// becomes 128 too, against activations read as zeros there.

// Rows of activations whose corrections are computed at once (a stack array).
constexpr int kRowChunk = 256;

// corr[r] = 128 sum_i a[r][i] for r in [0, rows).
inline void row_sums_512(const int8_t* a, size_t lda, int rows, int k, int32_t* corr) {
  const __m512i ones = _mm512_set1_epi8(1);
  for (int r = 0; r < rows; ++r) {
    const int8_t* p = a + r * lda;
    __m512i s = _mm512_setzero_si512();
    int i = 0;
    for (; i + 64 <= k; i += 64) s = _mm512_dpbusd_epi32(s, ones, _mm512_loadu_si512(p + i));
    if (i < k) {
      // Masked-out bytes are not read (no fault past the row).
      const __mmask64 mk = (~uint64_t(0)) >> (64 - (k - i));
      s = _mm512_dpbusd_epi32(s, ones, _mm512_maskz_loadu_epi8(mk, p + i));
    }
    corr[r] = _mm512_reduce_add_epi32(s) * 128;
  }
}

// acc[r][j] += sum_i a_r[i] (W[16 j + lane][i] + 128) for the C blocks at w[j].
template <int R, int C>
VEDET_ALWAYS_INLINE void dot_s8_512(const int8_t* const* rows, int k, const int8_t* const* w,
                                    __m512i (&acc)[R][C]) {
  const __m512i flip = _mm512_set1_epi8(static_cast<char>(0x80));
  const int kfull = k / kPackK;
  for (int kg = 0; kg < kfull; ++kg) {
    __m512i wv[C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j) wv[j] = _mm512_xor_si512(_mm512_loadu_si512(w[j] + kg * 64), flip);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi32(load_s32(rows[r] + 4 * kg));
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) acc[r][j] = _mm512_dpbusd_epi32(acc[r][j], wv[j], av);
    }
  }
  if (k % kPackK) {
    __m512i wv[C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j)
      wv[j] = _mm512_xor_si512(_mm512_loadu_si512(w[j] + kfull * 64), flip);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi32(load_tail_s8(rows[r] + 4 * kfull, k % kPackK));
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) acc[r][j] = _mm512_dpbusd_epi32(acc[r][j], wv[j], av);
    }
  }
}

// The hooks of tile_s8 / tile_dual (gemm_x86_impl.h): 16 int32 lanes, vpdpbusd on flipped
// weights (the accumulators start at bias - corr).
struct IsaAvx512Vnni {
  using Vec = __m512i;
  using Clamp = Clamp512;
  static constexpr int kLanes = 16;
  static constexpr bool kFlip = true;
  VEDET_ALWAYS_INLINE static __m512i load(const int32_t* p) { return load512(p); }
  VEDET_ALWAYS_INLINE static __m512i sub_bcast(__m512i v, int32_t s) {
    return _mm512_sub_epi32(v, _mm512_set1_epi32(s));
  }
  template <int R, int C>
  VEDET_ALWAYS_INLINE static void dot_s8(const int8_t* const* rows, int k, const int8_t* const* w,
                                         __m512i (&acc)[R][C]) {
    dot_s8_512<R, C>(rows, k, w, acc);
  }
  VEDET_ALWAYS_INLINE static __m512i requant(__m512i x, const GroupConsts& g, int s,
                                             const Clamp512& cl, bool fast) {
    return requant_512(x, g, s, cl, fast);
  }
  VEDET_ALWAYS_INLINE static __m512i requant_dual(__m512i xa, __m512i xb, const GroupConsts& g,
                                                  int s, const Clamp512& cl, bool fast) {
    return requant_dual_512(xa, xb, g, s, cl, fast);
  }
  template <class Out>
  VEDET_ALWAYS_INLINE static void store(Out* dst, __m512i v, int count) {
    store16(dst, v, count);
  }
};

template <int kMode, class Out>
void run_s8_512(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                const int32_t* bias, const quant::QuantMultiplier* mult, const OutClamp& oc, Out* c,
                int ldc) {
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp512 cl(oc);
  GroupConsts g;
  int32_t corr[kRowChunk];
  for (int rc = 0; rc < m; rc += kRowChunk) {
    const int rows = min_int(kRowChunk, m - rc);
    const int8_t* ar = a + static_cast<size_t>(rc) * lda;
    row_sums_512(ar, size_t(lda), rows, k, corr);
    int o0 = 0;
    // One group of CC blocks: constants, then every row through it (the group's weights stay
    // in L1 while the rows stream).
    auto group = [&](auto cc) {
      constexpr int CC = decltype(cc)::value;
      const int ncols = min_int(16 * CC, n - o0);
      const int8_t* w[CC];
      for (int j = 0; j < CC; ++j) w[j] = packed_w + static_cast<size_t>(o0 / 16 + j) * block_bytes;
      gather_requant(g, bias, mult, o0, ncols, 16 * CC);
      if (mult) derive_s8_512<CC>(g, false);
      for (int r0 = 0, pr = 0; r0 < rows; r0 += pr) {
        pr = panel_rows(rows - r0, kRowsS8);
        auto f = [&](auto rr) {
          constexpr int RR = decltype(rr)::value;
          tile_s8<IsaAvx512Vnni, RR, CC, kMode>(ar + static_cast<size_t>(r0) * lda, size_t(lda),
                                                corr + r0, k, w, g, cl,
                                                c + static_cast<size_t>(rc + r0) * ldc + o0,
                                                size_t(ldc), ncols);
        };
        RowDispatch<kRowsS8>::run(pr, f);
      }
      o0 += 16 * CC;
    };
    while (o0 < n) {
      if (n - o0 > 16 * (kBlocksS8 - 1))
        group(std::integral_constant<int, kBlocksS8>());
      else
        group(std::integral_constant<int, 1>());
    }
  }
}

// ---- int8 x int8, two inputs through the same weights ----

template <class Out>
void run_dual_512(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                  const int8_t* packed_w, int n, const DualRequantParams& p, Out* c, int ldc) {
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp512 cl(make_clamp(p.out_zero_point, p.out_min, p.out_max));
  GroupConsts g;
  int32_t corr_a[kRowChunk], corr_b[kRowChunk];
  for (int rc = 0; rc < m; rc += kRowChunk) {
    const int rows = min_int(kRowChunk, m - rc);
    const int8_t* ar = a + static_cast<size_t>(rc) * lda;
    const int8_t* br = b + static_cast<size_t>(rc) * ldb;
    row_sums_512(ar, size_t(lda), rows, k, corr_a);
    row_sums_512(br, size_t(ldb), rows, k, corr_b);
    int o0 = 0;
    auto group = [&](auto cc) {
      constexpr int CC = decltype(cc)::value;
      const int ncols = min_int(16 * CC, n - o0);
      const int8_t* w[CC];
      for (int j = 0; j < CC; ++j) w[j] = packed_w + static_cast<size_t>(o0 / 16 + j) * block_bytes;
      gather_dual(g, p, o0, ncols, 16 * CC);
      derive_s8_512<CC>(g, true);
      for (int r0 = 0, pr = 0; r0 < rows; r0 += pr) {
        pr = panel_rows(rows - r0, kRowsDual);
        auto f = [&](auto rr) {
          constexpr int RR = decltype(rr)::value;
          tile_dual<IsaAvx512Vnni, RR, CC>(ar + static_cast<size_t>(r0) * lda, size_t(lda),
                                           br + static_cast<size_t>(r0) * ldb, size_t(ldb),
                                           corr_a + r0, corr_b + r0, k, w, g, cl,
                                           c + static_cast<size_t>(rc + r0) * ldc + o0,
                                           size_t(ldc), ncols);
        };
        RowDispatch<kRowsDual>::run(pr, f);
      }
      o0 += 16 * CC;
    };
    while (o0 < n) {
      if (n - o0 > 16 * (kBlocksDual - 1))
        group(std::integral_constant<int, kBlocksDual>());
      else
        group(std::integral_constant<int, 1>());
    }
  }
}

// ---- int16 x int8 ----

// Pair lanes: the weights of 8 channels sign-extended to int16 per zmm (dword 2o + j holds
// channel o's int16 pair j of the k-group), the 4 int16 activations of the k-group broadcast as
// one 64-bit value; vpdpwssd adds one pair product per dword. acc[r][2j + h]: block j, channels
// 8h..8h+7.
template <int R, int C>
VEDET_ALWAYS_INLINE void dot_s16_512(const int16_t* const* rows, int kg0, int kg1, int k,
                                     const int8_t* const* w, __m512i (&acc)[R][2 * C]) {
  const int kfull = min_int(kg1, k / kPackK);
  for (int kg = kg0; kg < kfull; ++kg) {
    __m512i wv[2 * C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j) {
      const int8_t* wk = w[j] + kg * 64;
      wv[2 * j] = _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk)));
      wv[2 * j + 1] =
          _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + 32)));
    }
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi64(load_s64(rows[r] + 4 * kg));
      VEDET_UNROLL
      for (int j = 0; j < 2 * C; ++j) dpwssd(acc[r][j], av, wv[j]);
    }
  }
  if (kfull < kg1) {
    __m512i wv[2 * C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j) {
      const int8_t* wk = w[j] + kfull * 64;
      wv[2 * j] = _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk)));
      wv[2 * j + 1] =
          _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + 32)));
    }
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi64(load_tail_s16(rows[r] + 4 * kfull, k % kPackK));
      VEDET_UNROLL
      for (int j = 0; j < 2 * C; ++j) dpwssd(acc[r][j], av, wv[j]);
    }
  }
}

// One chunk of k-groups [kg0, kg1) into the int64 sums t[R][16 C] (stored at kg0 = 0, added
// after), from int32 pair accumulators that cannot overflow within a chunk.
template <int R, int C>
VEDET_NOINLINE void chunk_s16_512(const int16_t* const* rows, int kg0, int kg1, int k,
                                  const int8_t* const* w, int64_t* t) {
  __m512i acc[R][2 * C];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int j = 0; j < 2 * C; ++j) acc[r][j] = _mm512_setzero_si512();
  }
  dot_s16_512<R, C>(rows, kg0, kg1, k, w, acc);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int j = 0; j < 2 * C; ++j) {
      const __m512i x = acc[r][j];
      __m512i s = _mm512_add_epi64(_mm512_srai_epi64(_mm512_slli_epi64(x, 32), 32),
                                   _mm512_srai_epi64(x, 32));
      int64_t* dst = t + r * 16 * C + 8 * j;
      if (kg0 > 0) s = _mm512_add_epi64(s, load512(dst));
      _mm512_store_si512(dst, s);
    }
  }
}

template <int R, int C, int kMode, class Out>
VEDET_NOINLINE void tile_s16_512(const int16_t* a, size_t lda, int k, const int8_t* const* w,
                                 const GroupConsts& g, const Clamp512& cl, Out* c, size_t ldc,
                                 int ncols) {
  const int16_t* rows[R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) rows[r] = a + r * lda;
  // Exact int32 pair sums per chunk of k-groups, widened and summed in int64 here.
  alignas(64) int64_t t[R][16 * C];
  const int kgroups = (k + kPackK - 1) / kPackK;
  for (int kg0 = 0; kg0 < kgroups || kg0 == 0; kg0 += kS16ChunkGroups)
    chunk_s16_512<R, C>(rows, kg0, min_int(kgroups, kg0 + kS16ChunkGroups), k, w, &t[0][0]);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int j = 0; j < 2 * C; ++j) {
      if (8 * j >= ncols) continue;
      Out* dst = c + r * ldc + 8 * j;
      const __m512i v = load512(&t[r][8 * j]);
      if constexpr (kMode == kOutRaw)
        store8q(dst, v, ncols - 8 * j);
      else
        store8q(dst, requant_i64_512(_mm512_add_epi64(v, load512(g.bias64 + 8 * j)), g, 8 * j, cl),
                ncols - 8 * j);
    }
  }
}

template <int kMode, class Out>
void run_s16_512(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                 const RequantParams* p, Out* c, int ldc) {
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp512 cl(p ? make_clamp_sat32(p->out_zero_point, p->out_min, p->out_max)
                      : make_clamp(0, 0, 0));
  GroupConsts g;
  int o0 = 0;
  auto group = [&](auto cc) {
    constexpr int CC = decltype(cc)::value;
    const int ncols = min_int(16 * CC, n - o0);
    const int8_t* w[CC];
    for (int j = 0; j < CC; ++j) w[j] = packed_w + static_cast<size_t>(o0 / 16 + j) * block_bytes;
    if (p) {
      gather_requant(g, p->bias, p->multiplier, o0, ncols, 16 * CC);
      derive_s16_512<CC>(g);
    }
    for (int r0 = 0, pr = 0; r0 < m; r0 += pr) {
      pr = panel_rows(m - r0, kRowsS16);
      auto f = [&](auto rc) {
        constexpr int RR = decltype(rc)::value;
        tile_s16_512<RR, CC, kMode>(a + static_cast<size_t>(r0) * lda, size_t(lda), k, w, g, cl,
                                    c + static_cast<size_t>(r0) * ldc + o0, size_t(ldc), ncols);
      };
      RowDispatch<kRowsS16>::run(pr, f);
    }
    o0 += 16 * CC;
  };
  while (o0 < n) {
    if (n - o0 > 16 * (kBlocksS16 - 1))
      group(std::integral_constant<int, kBlocksS16>());
    else
      group(std::integral_constant<int, 1>());
  }
}

// ---- int16 x int16 (12-bit weights) ----

// One 64-byte row of a block (pair kp of 16 channels) is one vpdpwssd operand against the
// activation pair broadcast as a 32-bit value: the products land in channel lanes. acc[r][j]:
// block j.
template <int R, int C>
VEDET_ALWAYS_INLINE void dot_w16_512(const int16_t* const* rows, int kp0, int kp1, int k,
                                     const int16_t* const* w, __m512i (&acc)[R][C]) {
  const int kfull = min_int(kp1, k / kPackK16);
  for (int kp = kp0; kp < kfull; ++kp) {
    __m512i wv[C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j) wv[j] = _mm512_loadu_si512(w[j] + kp * (kPackN * kPackK16));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi32(load_s32(rows[r] + kPackK16 * kp));
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) dpwssd(acc[r][j], av, wv[j]);
    }
  }
  if (kfull < kp1) {
    // k odd: the last pair holds one value (nothing read past the row; the weight is 0 there).
    __m512i wv[C];
    VEDET_UNROLL
    for (int j = 0; j < C; ++j) wv[j] = _mm512_loadu_si512(w[j] + kfull * (kPackN * kPackK16));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512i av = _mm512_set1_epi32(int32_t(uint16_t(rows[r][kPackK16 * kfull])));
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) dpwssd(acc[r][j], av, wv[j]);
    }
  }
}

// R rows x C blocks: exact int32 sums per chunk of kW16ChunkPairs pairs, widened and summed in
// int64 (t, channel order), then bias and requantize_i64.
template <int R, int C, class Out>
VEDET_NOINLINE void tile_w16_512(const int16_t* a, size_t lda, int k, const int16_t* const* w,
                                 const GroupConsts& g, const Clamp512& cl, Out* c, size_t ldc,
                                 int ncols) {
  const int16_t* rows[R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) rows[r] = a + r * lda;
  alignas(64) int64_t t[R][16 * C];
  const int kpairs = (k + kPackK16 - 1) / kPackK16;
  for (int kp0 = 0; kp0 < kpairs || kp0 == 0; kp0 += kW16ChunkPairs) {
    __m512i acc[R][C];
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) acc[r][j] = _mm512_setzero_si512();
    }
    dot_w16_512<R, C>(rows, kp0, min_int(kpairs, kp0 + kW16ChunkPairs), k, w, acc);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      VEDET_UNROLL
      for (int j = 0; j < C; ++j) {
        __m512i lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(acc[r][j]));
        __m512i hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(acc[r][j], 1));
        int64_t* dst = &t[r][16 * j];
        if (kp0 > 0) {
          lo = _mm512_add_epi64(lo, load512(dst));
          hi = _mm512_add_epi64(hi, load512(dst + 8));
        }
        _mm512_store_si512(dst, lo);
        _mm512_store_si512(dst + 8, hi);
      }
    }
  }
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int v = 0; v < 2 * C; ++v) {
      if (8 * v >= ncols) continue;
      const __m512i x = _mm512_add_epi64(load512(&t[r][8 * v]), load512(g.bias64 + 8 * v));
      store8q(c + r * ldc + 8 * v, requant_i64_512(x, g, 8 * v, cl), ncols - 8 * v);
    }
  }
}

template <class Out>
void run_w16_512(const int16_t* a, int m, int k, int lda, const int16_t* packed_w, int n,
                 const RequantParams& p, Out* c, int ldc) {
  if (m <= 0 || n <= 0) return;
  const size_t block_elems = static_cast<size_t>(kPackN) * packed_k16(k);
  const Clamp512 cl(make_clamp_sat32(p.out_zero_point, p.out_min, p.out_max));
  GroupConsts g;
  int o0 = 0;
  auto group = [&](auto cc) {
    constexpr int CC = decltype(cc)::value;
    const int ncols = min_int(16 * CC, n - o0);
    const int16_t* w[CC];
    for (int j = 0; j < CC; ++j) w[j] = packed_w + static_cast<size_t>(o0 / 16 + j) * block_elems;
    gather_requant(g, p.bias, p.multiplier, o0, ncols, 16 * CC);
    derive_s16_512<CC>(g);
    for (int r0 = 0, pr = 0; r0 < m; r0 += pr) {
      pr = panel_rows(m - r0, kRowsW16);
      auto f = [&](auto rc) {
        constexpr int RR = decltype(rc)::value;
        tile_w16_512<RR, CC>(a + static_cast<size_t>(r0) * lda, size_t(lda), k, w, g, cl,
                             c + static_cast<size_t>(r0) * ldc + o0, size_t(ldc), ncols);
      };
      RowDispatch<kRowsW16>::run(pr, f);
    }
    o0 += 16 * CC;
  };
  while (o0 < n) {
    if (n - o0 > 16 * (kBlocksW16 - 1))
      group(std::integral_constant<int, kBlocksW16>());
    else
      group(std::integral_constant<int, 1>());
  }
}

}  // namespace

void gemm_s8s8_s32_avx512vnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                              int32_t* c, int ldc) {
  run_s8_512<kOutRaw>(a, m, k, lda, packed_w, n, nullptr, nullptr, make_clamp(0, 0, 0), c, ldc);
}

void gemm_s8s8_requant_avx512vnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                  int n, const RequantParams& p, int8_t* c, int ldc) {
  run_s8_512<kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                          make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_s8s8_requant_s16_avx512vnni(const int8_t* a, int m, int k, int lda,
                                      const int8_t* packed_w, int n, const RequantParams& p,
                                      int16_t* c, int ldc) {
  run_s8_512<kOutRequant>(a, m, k, lda, packed_w, n, p.bias, p.multiplier,
                          make_clamp(p.out_zero_point, p.out_min, p.out_max), c, ldc);
}

void gemm_dual_s8s8_requant_avx512vnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                       int k, const int8_t* packed_w, int n,
                                       const DualRequantParams& p, int8_t* c, int ldc) {
  run_dual_512(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_dual_s8s8_requant_s16_avx512vnni(const int8_t* a, int lda, const int8_t* b, int ldb,
                                           int m, int k, const int8_t* packed_w, int n,
                                           const DualRequantParams& p, int16_t* c, int ldc) {
  run_dual_512(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_avx512vnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, const RequantParams& p, int8_t* c, int ldc) {
  run_s16_512<kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_requant_s16_avx512vnni(const int16_t* a, int m, int k, int lda,
                                       const int8_t* packed_w, int n, const RequantParams& p,
                                       int16_t* c, int ldc) {
  run_s16_512<kOutRequant>(a, m, k, lda, packed_w, n, &p, c, ldc);
}

void gemm_s16s8_s64_avx512vnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, int64_t* c, int ldc) {
  run_s16_512<kOutRaw>(a, m, k, lda, packed_w, n, nullptr, c, ldc);
}

void gemm_s16s16_requant_avx512vnni(const int16_t* a, int m, int k, int lda,
                                    const int16_t* packed_w, int n, const RequantParams& p,
                                    int8_t* c, int ldc) {
  run_w16_512(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s16_requant_s16_avx512vnni(const int16_t* a, int m, int k, int lda,
                                        const int16_t* packed_w, int n, const RequantParams& p,
                                        int16_t* c, int ldc) {
  run_w16_512(a, m, k, lda, packed_w, n, p, c, ldc);
}

void add_s16s16_s16_avx512vnni(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                               int16_t* out) {
  const __m512i za = _mm512_set1_epi32(p.a_zero_point), zb = _mm512_set1_epi32(p.b_zero_point);
  const __m512i ma = _mm512_set1_epi64(p.multiplier.ma), mb = _mm512_set1_epi64(p.multiplier.mb);
  const __m512i rnd = _mm512_set1_epi64(int64_t(1) << (p.multiplier.n - 1));
  const __m128i cnt = _mm_cvtsi32_si128(p.multiplier.n);
  const Clamp512 cl(make_clamp(p.out_zero_point, -32768, 32767));
  for (size_t i = 0; i < n; i += 16) {
    const __mmask16 mk = mask16(n - i >= 16 ? 16 : static_cast<int>(n - i));
    const __m512i x =
        _mm512_sub_epi32(_mm512_cvtepi16_epi32(_mm256_maskz_loadu_epi16(mk, a + i)), za);
    const __m512i y =
        _mm512_sub_epi32(_mm512_cvtepi16_epi32(_mm256_maskz_loadu_epi16(mk, b + i)), zb);
    const __m512i e = _mm512_add_epi64(_mm512_mul_epi32(x, ma), _mm512_mul_epi32(y, mb));
    const __m512i o = _mm512_add_epi64(_mm512_mul_epi32(_mm512_srli_epi64(x, 32), ma),
                                       _mm512_mul_epi32(_mm512_srli_epi64(y, 32), mb));
    const __m512i r = clamp_merge_512(_mm512_sra_epi64(_mm512_add_epi64(e, rnd), cnt),
                                      _mm512_sra_epi64(_mm512_add_epi64(o, rnd), cnt), cl);
    _mm256_mask_storeu_epi16(out + i, mk, _mm512_cvtepi32_epi16(r));
  }
}

// Integer LayerNorm rows, bit-exact with quant::layernorm (the same steps as layernorm_s16_256
// in gemm_x86_impl.h, 16 channels per step, with masked loads and stores for the row's tail and
// the native 64-bit arithmetic shift): S1 and S2 by vpmaddwd (S2's pair sums as unsigned dwords,
// widened), z = requantize(C q - S1, row) saturated to int32, acc = z G + B 2^beta_shift, the
// rounding shift, + zp, clamp.
void layernorm_s16s16_avx512vnni(const int16_t* in, int rows, const quant::LayerNormParams& p,
                                 int16_t* out) {
  const int c = p.channels;
  const int out_shift = quant::kLayerNormZFracBits + p.gamma_shift;   // [23, 46]
  const int beta_shift = out_shift - quant::kLayerNormBetaFracBits;  // [7, 30]
  const __m512i cvec = _mm512_set1_epi32(c);
  const __m512i ones = _mm512_set1_epi16(1);
  const __m512i lo_dwords = _mm512_set1_epi64(0xffffffff);
  const __m512i beta_mul = _mm512_set1_epi64(int64_t(1) << beta_shift);
  const __m512i rnd_out = _mm512_set1_epi64(int64_t(1) << (out_shift - 1));
  const __m128i cnt_out = _mm_cvtsi32_si128(out_shift);
  const __m512i i32min = _mm512_set1_epi64(INT32_MIN), i32max = _mm512_set1_epi64(INT32_MAX);
  const Clamp512 cl(make_clamp(p.out_zero_point, -32768, 32767));
  for (int r = 0; r < rows; ++r) {
    const int16_t* x = in + static_cast<size_t>(r) * c;
    int16_t* y = out + static_cast<size_t>(r) * c;
    __m512i s1v = _mm512_setzero_si512(), s2v = _mm512_setzero_si512();
    for (int i = 0; i < c; i += 32) {
      const __mmask32 mk = mask32(c - i);
      const __m512i v = _mm512_maskz_loadu_epi16(mk, x + i);
      s1v = _mm512_add_epi32(s1v, _mm512_madd_epi16(v, ones));
      const __m512i sq = _mm512_madd_epi16(v, v);
      s2v = _mm512_add_epi64(s2v, _mm512_and_si512(sq, lo_dwords));
      s2v = _mm512_add_epi64(s2v, _mm512_srli_epi64(sq, 32));
    }
    const int64_t s1 = _mm512_reduce_add_epi32(s1v);
    const int64_t s2 = _mm512_reduce_add_epi64(s2v);

    const quant::QuantMultiplier row = quant::layernorm_row_multiplier(s1, s2, p);
    const __m512i m = _mm512_set1_epi64(row.multiplier());
    const __m512i rnd_z = _mm512_set1_epi64(int64_t(1) << (row.right_shift() - 1));
    const __m128i cnt_z = _mm_cvtsi32_si128(row.right_shift());
    const __m512i s1vec = _mm512_set1_epi32(int32_t(s1));
    for (int i = 0; i < c; i += 16) {
      const __mmask16 mk = mask16(c - i);
      const __m512i q = _mm512_cvtepi16_epi32(_mm256_maskz_loadu_epi16(mk, x + i));
      const __m512i cen = _mm512_sub_epi32(_mm512_mullo_epi32(q, cvec), s1vec);
      __m512i ze = _mm512_sra_epi64(_mm512_add_epi64(_mm512_mul_epi32(cen, m), rnd_z), cnt_z);
      __m512i zo = _mm512_sra_epi64(
          _mm512_add_epi64(_mm512_mul_epi32(_mm512_srli_epi64(cen, 32), m), rnd_z), cnt_z);
      ze = _mm512_min_epi64(_mm512_max_epi64(ze, i32min), i32max);
      zo = _mm512_min_epi64(_mm512_max_epi64(zo, i32min), i32max);
      const __m512i g = _mm512_maskz_loadu_epi32(mk, p.gamma + i);
      const __m512i b = _mm512_maskz_loadu_epi32(mk, p.beta + i);
      const __m512i ae =
          _mm512_add_epi64(_mm512_mul_epi32(ze, g), _mm512_mul_epi32(b, beta_mul));
      const __m512i ao =
          _mm512_add_epi64(_mm512_mul_epi32(zo, _mm512_srli_epi64(g, 32)),
                           _mm512_mul_epi32(_mm512_srli_epi64(b, 32), beta_mul));
      const __m512i v = clamp_merge_512(_mm512_sra_epi64(_mm512_add_epi64(ae, rnd_out), cnt_out),
                                        _mm512_sra_epi64(_mm512_add_epi64(ao, rnd_out), cnt_out),
                                        cl);
      _mm256_mask_storeu_epi16(y + i, mk, _mm512_cvtepi32_epi16(v));
    }
  }
}

}  // namespace kernels
}  // namespace vedet
