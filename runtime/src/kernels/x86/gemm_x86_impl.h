// Shared pieces of the x86 GEMM translation units (gemm_avx2.cc, gemm_avxvnni.cc,
// gemm_avx512vnni.cc). Everything here has internal linkage (anonymous namespace), so each
// translation unit gets its own copy compiled with its own instruction-set flags and no
// instantiation can be shared between units built for different CPUs.
//
// The width-independent part (always): per-channel requantisation constants of a group of
// output channels, clamp bounds, partial loads, the loop helpers and the int8 x int8 register
// tiles (tile_s8, tile_dual; gemm_avx512vnni.cc uses them too). The 256-bit part (when
// VEDET_GEMM_X86_256 is defined before the include: AVX2 and AVX-VNNI): the epilogues, the loops
// and the residual add and LayerNorm shared by both, parameterised by the instruction set's
// inner products (a policy class `Isa` defined in gemm_avx2.cc and gemm_avxvnni.cc).
#pragma once
// GCC 12.2's AVX-512 headers trip -Wuninitialized on their own _mm512_undefined_* (GCC bug
// 105593, fixed in 12.3): silenced for the header only.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#else
#include <immintrin.h>
#endif

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

#include "../elementwise.h"
#include "../gemm.h"

namespace vedet {
namespace kernels {
namespace {

// ---------------------------------------------------------------------------------------------
// Scalar helpers
// ---------------------------------------------------------------------------------------------

// Output channels handled by one pass over the rows (one register tile wide): at most 64.
constexpr int kMaxGroup = 64;

// s16s8 accumulators stay exact in int32 lanes over 256 k-groups (1024 k values): one lane
// gets one product pair per k-group, |pair| <= 2 * 32768 * 127, 256 pairs < 2^31.
constexpr int kS16ChunkGroups = 256;

// s16s16 accumulators (int16 weights, |w| <= kWeight16Max = 2047) stay exact in int32 lanes
// over 16 pairs (32 k values): one lane gets one pair sum per pair, |pair| <= 2 * 32768 * 2047
// = 134152192, and 16 * 134152192 = 2146435072 < 2^31. Widened to int64 after every chunk.
constexpr int kW16ChunkPairs = 16;
static_assert(int64_t(kW16ChunkPairs) * 2 * 32768 * kWeight16Max <= INT32_MAX,
              "s16s16 chunk overflows int32");

inline int32_t load_s32(const void* p) {
  int32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline int64_t load_s64(const void* p) {
  int64_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
// The last, partial k-group of a row: t in [1, 3] values, zeros after them (so that nothing
// is read past the row; the packed weights are zero there).
inline int32_t load_tail_s8(const int8_t* p, int t) {
  uint8_t b[4] = {0, 0, 0, 0};
  std::memcpy(b, p, static_cast<size_t>(t));
  return load_s32(b);
}
inline int64_t load_tail_s16(const int16_t* p, int t) {
  int16_t v[4] = {0, 0, 0, 0};
  std::memcpy(v, p, static_cast<size_t>(t) * sizeof(int16_t));
  return load_s64(v);
}

// Register tiles are arrays of vectors indexed by compile-time loop counters: fully unrolled,
// they become plain registers (a loop left rolled would keep the accumulators in memory).
#define VEDET_UNROLL _Pragma("GCC unroll 32")
#define VEDET_ALWAYS_INLINE inline __attribute__((always_inline))
// Each register tile is its own function: inlined into the loops around it, GCC's register
// allocation of the accumulators degrades (copies around every vpdpbusd).
#define VEDET_NOINLINE __attribute__((noinline))

inline int min_int(int a, int b) { return a < b ? a : b; }
inline int64_t clamp64(int64_t v, int64_t lo, int64_t hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

// Per-channel constants of a group of output channels, prepared once per group and reused for
// every row. The scalar gather copies bias, multiplier and shift in channel order; the
// instruction set's code derives the 64-bit constants its epilogues read (derive_*). The 64-bit
// products are formed on the even and odd int32 lanes separately (mul_epi32), so for the s8s8
// epilogues those are in "vector order": per vector of W int32 lanes, the W/2 even channels,
// then the W/2 odd ones. The s16s8 epilogues work on int64 lanes in channel order.
struct GroupConsts {
  alignas(64) int32_t init[kMaxGroup];    // accumulator start: bias (0 without one)
  alignas(64) int32_t init_b[kMaxGroup];  // dual: the second accumulator's start, 0
  alignas(64) int32_t m32[kMaxGroup];     // multiplier M (dual: Ma)
  alignas(64) int32_t mb32[kMaxGroup];    // dual: Mb
  alignas(64) int32_t n32[kMaxGroup];     // right shift n
  alignas(64) int32_t sh32[kMaxGroup];    // n - 32, for the 32-bit epilogue
  bool all_n32 = false;                   // every n >= 32 (see finish_fast_*)
  alignas(64) int64_t ma[kMaxGroup];      // M (dual: Ma)
  alignas(64) int64_t mb[kMaxGroup];      // dual: Mb
  alignas(64) int64_t rnd[kMaxGroup];     // 2^(n-1)
  alignas(64) int64_t rndo[kMaxGroup];    // 2^(n-1) + 2^62 (AVX2 shift emulation)
  alignas(64) int64_t sh[kMaxGroup];      // n
  alignas(64) int64_t off[kMaxGroup];     // 2^(62-n)
  alignas(64) int64_t sh2[kMaxGroup];     // s16s8, n >= 31: n - 31 (else 0)
  alignas(64) int64_t off2[kMaxGroup];    // 2^(62 - sh2)
  alignas(64) int64_t nest[kMaxGroup];    // s16s8: -1 where n >= 31 (nested int64 formula)
  alignas(64) int64_t bias64[kMaxGroup];  // s16s8: bias widened
  uint8_t nest_mask[kMaxGroup / 8];       // `nest` as bits, per 8 channels
};

// Channels [o0, o0 + count) of a single-multiplier GEMM; up to `total` padded with harmless
// values (their outputs are never stored). bias and mult may be nullptr (no requantisation).
inline void gather_requant(GroupConsts& g, const int32_t* bias, const quant::QuantMultiplier* mult,
                           int o0, int count, int total) {
  bool all_n32 = true;
  for (int i = 0; i < total; ++i) {
    const bool real = i < count;
    const int n = real && mult ? mult[o0 + i].right_shift() : 62;
    g.init[i] = real && bias ? bias[o0 + i] : 0;
    g.m32[i] = real && mult ? mult[o0 + i].multiplier() : 0;
    g.n32[i] = n;
    g.sh32[i] = n - 32;
    all_n32 = all_n32 && n >= 32;
  }
  g.all_n32 = all_n32;
}

inline void gather_dual(GroupConsts& g, const DualRequantParams& p, int o0, int count, int total) {
  bool all_n32 = true;
  for (int i = 0; i < total; ++i) {
    const bool real = i < count;
    const int n = real ? p.multiplier[o0 + i].n : 62;
    g.init[i] = real ? p.bias[o0 + i] : 0;
    g.init_b[i] = 0;
    g.m32[i] = real ? p.multiplier[o0 + i].ma : 0;
    g.mb32[i] = real ? p.multiplier[o0 + i].mb : 0;
    g.n32[i] = n;
    g.sh32[i] = n - 32;
    all_n32 = all_n32 && n >= 32;
  }
  g.all_n32 = all_n32;
}

// out = clamp(v + zp, lo, hi) is computed as clamp(v, lo - zp, hi - zp) + zp on the int64 v, so
// that the final add happens in int32 without overflow. For the s16s8 kernels the scalar
// reference saturates v to int32 first: clamp(clamp(v, INT32_MIN, INT32_MAX), L, H) is
// clamp(v, clamp(INT32_MIN, L, H), clamp(INT32_MAX, L, H)).
// When both bounds fit int32 and every shift of a group is >= 32, v itself fits int32 (the
// 32-bit epilogue, fits32).
struct OutClamp {
  int64_t lo, hi;  // bounds on v
  int32_t zp;
  bool fits32;
};
inline OutClamp make_clamp(int32_t zp, int32_t lo, int32_t hi) {
  OutClamp c;
  c.lo = int64_t(lo) - zp;
  c.hi = int64_t(hi) - zp;
  c.zp = zp;
  c.fits32 = c.lo >= INT32_MIN && c.hi <= INT32_MAX;
  return c;
}
inline OutClamp make_clamp_sat32(int32_t zp, int32_t lo, int32_t hi) {
  OutClamp c = make_clamp(zp, lo, hi);
  const int64_t l = c.lo, h = c.hi;
  c.lo = clamp64(INT32_MIN, l, h);
  c.hi = clamp64(INT32_MAX, l, h);
  c.fits32 = true;
  return c;
}

// Rows of the next panel when `left` rows remain, panels of at most R: the last two panels
// share what is left of 2R (e.g. 64 rows with R = 12: 12 12 12 12 8 8), so that no small
// panel runs with too few accumulators to hide the dot-product latency.
inline int panel_rows(int left, int r) {
  return left >= 2 * r ? r : (left > r ? (left + 1) / 2 : left);
}

// Calls f(std::integral_constant<int, r>) for r = rows in [1, R].
template <int R>
struct RowDispatch {
  template <class F>
  static void run(int rows, F& f) {
    if (rows == R)
      f(std::integral_constant<int, R>());
    else
      RowDispatch<R - 1>::run(rows, f);
  }
};
template <>
struct RowDispatch<0> {
  template <class F>
  static void run(int, F&) {}
};

// Output kinds of the kernels (template parameter kMode).
enum : int { kOutRaw = 0, kOutRequant = 1 };

// ---------------------------------------------------------------------------------------------
// int8 x int8 register tiles, any vector width
// ---------------------------------------------------------------------------------------------
// R rows x V vectors of W = Isa::kLanes int32 channel lanes (the group's channels from w[0]).
// Besides kFlip and dot_s8<R, V> (see the 256-bit part), Isa supplies the vector width: Vec,
// kLanes, Clamp, load(p), sub_bcast(v, s) = v - s in every lane, requant(x, g, s, cl, fast),
// requant_dual(xa, xb, g, s, cl, fast) and store(dst, v, count) (Vec256 below, IsaAvx512Vnni in
// gemm_avx512vnni.cc).

// corr: the rows' corrections (row sums times 128) when kFlip.
template <class Isa, int R, int V, int kMode, class Out>
VEDET_NOINLINE void tile_s8(const int8_t* a, size_t lda, const int32_t* corr, int k,
                            const int8_t* const* w, const GroupConsts& g,
                            const typename Isa::Clamp& cl, Out* c, size_t ldc, int ncols) {
  using Vec = typename Isa::Vec;
  constexpr int W = Isa::kLanes;
  const bool fast = g.all_n32 && cl.fits32;
  const int8_t* rows[R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) rows[r] = a + r * lda;
  Vec acc[R][V];
  VEDET_UNROLL
  for (int v = 0; v < V; ++v) {
    const Vec init = Isa::load(g.init + W * v);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) acc[r][v] = Isa::kFlip ? Isa::sub_bcast(init, corr[r]) : init;
  }
  Isa::template dot_s8<R, V>(rows, k, w, acc);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int v = 0; v < V; ++v) {
      if (W * v >= ncols) continue;
      Out* dst = c + r * ldc + W * v;
      const int count = min_int(W, ncols - W * v);
      if constexpr (kMode == kOutRaw)
        Isa::store(dst, acc[r][v], count);
      else
        Isa::store(dst, Isa::requant(acc[r][v], g, W * v, cl, fast), count);
    }
  }
}

// Two inputs through the same weights.
template <class Isa, int R, int V, class Out>
VEDET_NOINLINE void tile_dual(const int8_t* a, size_t lda, const int8_t* b, size_t ldb,
                              const int32_t* corr_a, const int32_t* corr_b, int k,
                              const int8_t* const* w, const GroupConsts& g,
                              const typename Isa::Clamp& cl, Out* c, size_t ldc, int ncols) {
  using Vec = typename Isa::Vec;
  constexpr int W = Isa::kLanes;
  const bool fast = g.all_n32 && cl.fits32;
  // Rows 0..R-1 are a's, R..2R-1 b's: one 2R-row inner product.
  const int8_t* rows[2 * R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    rows[r] = a + r * lda;
    rows[R + r] = b + r * ldb;
  }
  Vec acc[2 * R][V];
  VEDET_UNROLL
  for (int v = 0; v < V; ++v) {
    const Vec ia = Isa::load(g.init + W * v), ib = Isa::load(g.init_b + W * v);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      acc[r][v] = Isa::kFlip ? Isa::sub_bcast(ia, corr_a[r]) : ia;
      acc[R + r][v] = Isa::kFlip ? Isa::sub_bcast(ib, corr_b[r]) : ib;
    }
  }
  Isa::template dot_s8<2 * R, V>(rows, k, w, acc);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int v = 0; v < V; ++v)
      if (W * v < ncols)
        Isa::store(c + r * ldc + W * v,
                   Isa::requant_dual(acc[r][v], acc[R + r][v], g, W * v, cl, fast),
                   min_int(W, ncols - W * v));
  }
}

#if defined(VEDET_GEMM_X86_256)
// ---------------------------------------------------------------------------------------------
// 256-bit part (AVX2 and AVX-VNNI)
// ---------------------------------------------------------------------------------------------
// Tiles are R rows x 8 V output channels (V vectors of 8 int32 channel lanes). The policy class
// Isa derives from Vec256 (the vector width of tile_s8 / tile_dual) and supplies the inner
// products (see gemm_avx2.cc / gemm_avxvnni.cc):
//   kFlip: the int8 products use vpdpbusd on W ^ 0x80 = W + 128 (u8) x a (s8), the accumulators
//          then start at bias - 128 sum_i a[r][i];
//   kRowsS8, kVecS8, kRowsDual, kVecDual, kRowsS16 (s16s8 tiles are R x 8 channels);
//   dot_s8<R, V>(rows, k, w, acc)      acc[r][v] += sum a x W over the whole k, channel lanes;
//   kRowsW16 (s16s16 tiles are R x 16 channels, one packed block);
//   dp16(acc, a, b)                    acc += the int16 pair products of a and b (vpdpwssd, or
//          vpmaddwd + vpaddd), per int32 lane (the s16s8 and s16s16 inner products,
//          dot_s16_256 and dot_w16_256, are written once here on top of it).

// Arithmetic right shift of int64 lanes by per-lane counts in [0, 62], for values x with
// x + 2^62 in [0, 2^64) as an unsigned number: (x + 2^62) >> n is then floor(x / 2^n) + 2^(62-n)
// exactly (AVX2 has no 64-bit arithmetic shift). `xo` is x + 2^62, `off` 2^(62-n).
inline __m256i sra_offset(__m256i xo, __m256i n, __m256i off) {
  return _mm256_sub_epi64(_mm256_srlv_epi64(xo, n), off);
}

// The rule's rounding shift right by one count n in [1, 62] for every int64 lane, with x in
// (-2^62, 2^62): (x + 2^(n-1) + 2^62) >> n (logical) - 2^(62-n), as sra_offset.
struct RoundShift256 {
  __m256i rndo, off;
  __m128i cnt;
  explicit RoundShift256(int n)
      : rndo(_mm256_set1_epi64x((int64_t(1) << (n - 1)) + (int64_t(1) << 62))),
        off(_mm256_set1_epi64x(int64_t(1) << (62 - n))),
        cnt(_mm_cvtsi32_si128(n)) {}
  __m256i operator()(__m256i x) const {
    return _mm256_sub_epi64(_mm256_srl_epi64(_mm256_add_epi64(x, rndo), cnt), off);
  }
};

inline __m256i clamp_epi64_256(__m256i v, __m256i lo, __m256i hi) {
  v = _mm256_blendv_epi8(v, lo, _mm256_cmpgt_epi64(lo, v));
  return _mm256_blendv_epi8(v, hi, _mm256_cmpgt_epi64(v, hi));
}

// Low dwords of the int64 lanes of e (even channels) and o (odd channels) interleaved back into
// channel order.
inline __m256i merge_even_odd_256(__m256i e, __m256i o) {
  return _mm256_blend_epi32(e, _mm256_shuffle_epi32(o, 0xA0), 0xAA);
}

struct Clamp256 {
  __m256i lo, hi, zp32, zp64, lo32, hi32;
  bool fits32;
  explicit Clamp256(const OutClamp& c)
      : lo(_mm256_set1_epi64x(c.lo)),
        hi(_mm256_set1_epi64x(c.hi)),
        zp32(_mm256_set1_epi32(c.zp)),
        zp64(_mm256_set1_epi64x(c.zp)),
        lo32(_mm256_set1_epi32(c.fits32 ? int32_t(c.lo) : 0)),
        hi32(_mm256_set1_epi32(c.fits32 ? int32_t(c.hi) : 0)),
        fits32(c.fits32) {}
};

inline __m256i load256(const void* p) { return _mm256_load_si256(static_cast<const __m256i*>(p)); }
inline void store256(void* p, __m256i v) { _mm256_store_si256(static_cast<__m256i*>(p), v); }

// Vector-order 64-bit constants of the V vectors of 8 channels (s8s8 and dual epilogues).
template <int V>
void derive_s8_256(GroupConsts& g, bool dual) {
  const __m256i one = _mm256_set1_epi64x(1), low = _mm256_set1_epi64x(0xffffffff);
  const __m256i c62 = _mm256_set1_epi64x(62), big = _mm256_set1_epi64x(int64_t(1) << 62);
  for (int v = 0; v < V; ++v) {
    const int s = 8 * v;
    const __m256i m = load256(g.m32 + s), n = load256(g.n32 + s);
    // mul_epi32 reads the low dword of each lane: m as is gives the even channels.
    store256(g.ma + s, m);
    store256(g.ma + s + 4, _mm256_srli_epi64(m, 32));
    if (dual) {
      const __m256i mb = load256(g.mb32 + s);
      store256(g.mb + s, mb);
      store256(g.mb + s + 4, _mm256_srli_epi64(mb, 32));
    }
    const __m256i ns[2] = {_mm256_and_si256(n, low), _mm256_srli_epi64(n, 32)};
    for (int h = 0; h < 2; ++h) {
      const __m256i r = _mm256_sllv_epi64(one, _mm256_sub_epi64(ns[h], one));
      store256(g.sh + s + 4 * h, ns[h]);
      store256(g.rnd + s + 4 * h, r);
      store256(g.rndo + s + 4 * h, _mm256_add_epi64(r, big));
      store256(g.off + s + 4 * h, _mm256_sllv_epi64(one, _mm256_sub_epi64(c62, ns[h])));
    }
  }
}

// Channel-order 64-bit constants of 8 `vecs` channels (s16s8 and s16s16 epilogues).
inline void derive_s16_256(GroupConsts& g, int vecs = 1) {
  const __m256i one = _mm256_set1_epi64x(1), c62 = _mm256_set1_epi64x(62);
  const __m256i c30 = _mm256_set1_epi64x(30), c31 = _mm256_set1_epi64x(31);
  const __m256i big = _mm256_set1_epi64x(int64_t(1) << 62);
  for (int h = 0; h < 2 * vecs; ++h) {
    const int s = 4 * h;
    const __m256i m =
        _mm256_cvtepi32_epi64(_mm_load_si128(reinterpret_cast<const __m128i*>(g.m32 + s)));
    const __m256i n =
        _mm256_cvtepi32_epi64(_mm_load_si128(reinterpret_cast<const __m128i*>(g.n32 + s)));
    const __m256i b =
        _mm256_cvtepi32_epi64(_mm_load_si128(reinterpret_cast<const __m128i*>(g.init + s)));
    const __m256i r = _mm256_sllv_epi64(one, _mm256_sub_epi64(n, one));
    const __m256i nest = _mm256_cmpgt_epi64(n, c30);
    const __m256i sh2 = _mm256_and_si256(_mm256_sub_epi64(n, c31), nest);
    store256(g.ma + s, m);
    store256(g.sh + s, n);
    store256(g.bias64 + s, b);
    store256(g.rnd + s, r);
    store256(g.rndo + s, _mm256_add_epi64(r, big));
    store256(g.off + s, _mm256_sllv_epi64(one, _mm256_sub_epi64(c62, n)));
    store256(g.sh2 + s, sh2);
    store256(g.off2 + s, _mm256_sllv_epi64(one, _mm256_sub_epi64(c62, sh2)));
    store256(g.nest + s, nest);
  }
}

// 32-bit epilogue, valid when every shift of the group is >= 32 and the bounds fit int32:
// floor(x / 2^n) = floor(floor(x / 2^32) / 2^(n-32)), and floor(x / 2^32) is the high dword of
// x = acc M + 2^(n-1) (|x| < 2^62, so it fits int32). e, o: x of the even and odd channels.
inline __m256i finish_fast_256(__m256i e, __m256i o, const GroupConsts& g, int s,
                               const Clamp256& cl) {
  const __m256i h = _mm256_blend_epi32(_mm256_shuffle_epi32(e, 0xF5), o, 0xAA);
  const __m256i v = _mm256_srav_epi32(h, load256(g.sh32 + s));
  return _mm256_add_epi32(_mm256_min_epi32(_mm256_max_epi32(v, cl.lo32), cl.hi32), cl.zp32);
}

// Requantisation of 8 int32 accumulators (channel order, bias included) with the constants at
// vector-order slot s: clamp((x M + 2^(n-1)) >> n, lo, hi) + zp as int32.
inline __m256i requant_256(__m256i x, const GroupConsts& g, int s, const Clamp256& cl, bool fast) {
  __m256i e = _mm256_mul_epi32(x, _mm256_load_si256(reinterpret_cast<const __m256i*>(g.ma + s)));
  __m256i o = _mm256_mul_epi32(_mm256_srli_epi64(x, 32),
                               _mm256_load_si256(reinterpret_cast<const __m256i*>(g.ma + s + 4)));
  if (fast)
    return finish_fast_256(_mm256_add_epi64(e, load256(g.rnd + s)),
                           _mm256_add_epi64(o, load256(g.rnd + s + 4)), g, s, cl);
  const __m256i* rndo = reinterpret_cast<const __m256i*>(g.rndo + s);
  const __m256i* sh = reinterpret_cast<const __m256i*>(g.sh + s);
  const __m256i* off = reinterpret_cast<const __m256i*>(g.off + s);
  e = sra_offset(_mm256_add_epi64(e, _mm256_load_si256(rndo)), _mm256_load_si256(sh),
                 _mm256_load_si256(off));
  o = sra_offset(_mm256_add_epi64(o, _mm256_load_si256(rndo + 1)), _mm256_load_si256(sh + 1),
                 _mm256_load_si256(off + 1));
  e = clamp_epi64_256(e, cl.lo, cl.hi);
  o = clamp_epi64_256(o, cl.lo, cl.hi);
  return _mm256_add_epi32(merge_even_odd_256(e, o), cl.zp32);
}

// The same for the sum of two accumulators with their own multipliers and one shift.
inline __m256i requant_dual_256(__m256i xa, __m256i xb, const GroupConsts& g, int s,
                                const Clamp256& cl, bool fast) {
  const __m256i* ma = reinterpret_cast<const __m256i*>(g.ma + s);
  const __m256i* mb = reinterpret_cast<const __m256i*>(g.mb + s);
  __m256i e = _mm256_add_epi64(_mm256_mul_epi32(xa, _mm256_load_si256(ma)),
                               _mm256_mul_epi32(xb, _mm256_load_si256(mb)));
  __m256i o =
      _mm256_add_epi64(_mm256_mul_epi32(_mm256_srli_epi64(xa, 32), _mm256_load_si256(ma + 1)),
                       _mm256_mul_epi32(_mm256_srli_epi64(xb, 32), _mm256_load_si256(mb + 1)));
  if (fast)
    return finish_fast_256(_mm256_add_epi64(e, load256(g.rnd + s)),
                           _mm256_add_epi64(o, load256(g.rnd + s + 4)), g, s, cl);
  const __m256i* rndo = reinterpret_cast<const __m256i*>(g.rndo + s);
  const __m256i* sh = reinterpret_cast<const __m256i*>(g.sh + s);
  const __m256i* off = reinterpret_cast<const __m256i*>(g.off + s);
  e = sra_offset(_mm256_add_epi64(e, _mm256_load_si256(rndo)), _mm256_load_si256(sh),
                 _mm256_load_si256(off));
  o = sra_offset(_mm256_add_epi64(o, _mm256_load_si256(rndo + 1)), _mm256_load_si256(sh + 1),
                 _mm256_load_si256(off + 1));
  e = clamp_epi64_256(e, cl.lo, cl.hi);
  o = clamp_epi64_256(o, cl.lo, cl.hi);
  return _mm256_add_epi32(merge_even_odd_256(e, o), cl.zp32);
}

// requantize_i64 of 4 int64 accumulators (channel order, slot s), then the clamp and zp as
// int64. Fast path when every accumulator fits int32 (then requantize_i64 is the int32 rule);
// otherwise the nested formula of requantize_i64 for n >= 31 and saturation for n <= 30.
inline __m256i requant_i64_256(__m256i acc, const GroupConsts& g, int s, const Clamp256& cl) {
  const __m256i i32max = _mm256_set1_epi64x(INT32_MAX), i32min = _mm256_set1_epi64x(INT32_MIN);
  const __m256i m = _mm256_load_si256(reinterpret_cast<const __m256i*>(g.ma + s));
  const __m256i rndo = _mm256_load_si256(reinterpret_cast<const __m256i*>(g.rndo + s));
  const __m256i sh = _mm256_load_si256(reinterpret_cast<const __m256i*>(g.sh + s));
  const __m256i off = _mm256_load_si256(reinterpret_cast<const __m256i*>(g.off + s));
  const __m256i outside =
      _mm256_or_si256(_mm256_cmpgt_epi64(acc, i32max), _mm256_cmpgt_epi64(i32min, acc));
  __m256i v;
  if (_mm256_testz_si256(outside, outside)) {
    v = sra_offset(_mm256_add_epi64(_mm256_mul_epi32(acc, m), rndo), sh, off);
  } else {
    // n <= 30: the int32 rule on the saturated accumulator (saturates again when it was out of
    // range, the scale being >= 1).
    const __m256i sat = clamp_epi64_256(acc, i32min, i32max);
    const __m256i d = sra_offset(_mm256_add_epi64(_mm256_mul_epi32(sat, m), rndo), sh, off);
    // n >= 31: acc = hi 2^31 + lo, (hi M + ((lo M + 2^(n-1)) >> 31)) >> (n - 31). hi fits int32
    // (|acc| < 2^62), so the low dword of the logical shift is enough for mul_epi32.
    const __m256i hi = _mm256_srli_epi64(acc, 31);
    const __m256i lo = _mm256_and_si256(acc, _mm256_set1_epi64x(0x7fffffff));
    const __m256i rnd = _mm256_load_si256(reinterpret_cast<const __m256i*>(g.rnd + s));
    const __m256i lp = _mm256_srli_epi64(_mm256_add_epi64(_mm256_mul_epu32(lo, m), rnd), 31);
    const __m256i y = _mm256_add_epi64(_mm256_add_epi64(_mm256_mul_epi32(hi, m), lp),
                                       _mm256_set1_epi64x(int64_t(1) << 62));
    const __m256i e = sra_offset(y, _mm256_load_si256(reinterpret_cast<const __m256i*>(g.sh2 + s)),
                                 _mm256_load_si256(reinterpret_cast<const __m256i*>(g.off2 + s)));
    v = _mm256_blendv_epi8(d, e, _mm256_load_si256(reinterpret_cast<const __m256i*>(g.nest + s)));
  }
  return _mm256_add_epi64(clamp_epi64_256(v, cl.lo, cl.hi), cl.zp64);
}

// Stores of 8 channel lanes (int32 values already in the output's range or to be truncated
// like the scalar static_cast), `count` in [1, 8] of them.
inline void store8(int32_t* dst, __m256i v, int count) {
  if (count == 8) {
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst), v);
    return;
  }
  alignas(32) int32_t t[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(t), v);
  std::memcpy(dst, t, static_cast<size_t>(count) * sizeof(int32_t));
}
inline void store8(int16_t* dst, __m256i v, int count) {
  // clang-format off
  const __m256i ctl = _mm256_setr_epi8(0, 1, 4, 5, 8, 9, 12, 13, -1, -1, -1, -1, -1, -1, -1, -1,
                                       0, 1, 4, 5, 8, 9, 12, 13, -1, -1, -1, -1, -1, -1, -1, -1);
  // clang-format on
  const __m256i p = _mm256_permute4x64_epi64(_mm256_shuffle_epi8(v, ctl), 0x08);
  const __m128i r = _mm256_castsi256_si128(p);
  if (count == 8) {
    _mm_storeu_si128(reinterpret_cast<__m128i*>(dst), r);
    return;
  }
  alignas(16) int16_t t[8];
  _mm_store_si128(reinterpret_cast<__m128i*>(t), r);
  std::memcpy(dst, t, static_cast<size_t>(count) * sizeof(int16_t));
}
inline void store8(int8_t* dst, __m256i v, int count) {
  // clang-format off
  const __m256i ctl = _mm256_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
                                       0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1);
  // clang-format on
  const __m256i p = _mm256_shuffle_epi8(v, ctl);
  const __m128i r = _mm_unpacklo_epi32(_mm256_castsi256_si128(p), _mm256_extracti128_si256(p, 1));
  if (count == 8) {
    _mm_storel_epi64(reinterpret_cast<__m128i*>(dst), r);
    return;
  }
  alignas(16) int8_t t[16];
  _mm_store_si128(reinterpret_cast<__m128i*>(t), r);
  std::memcpy(dst, t, static_cast<size_t>(count));
}
inline void store8(int64_t* dst, __m256i lo4, __m256i hi4, int count) {
  if (count == 8) {
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst), lo4);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + 4), hi4);
    return;
  }
  alignas(32) int64_t t[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(t), lo4);
  _mm256_store_si256(reinterpret_cast<__m256i*>(t + 4), hi4);
  std::memcpy(dst, t, static_cast<size_t>(count) * sizeof(int64_t));
}

// Low dwords of two vectors of 4 int64 lanes as 8 int32 lanes (values known to fit).
inline __m256i narrow_64x8(__m256i lo4, __m256i hi4) {
  const __m256i idx = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
  const __m256i a = _mm256_permutevar8x32_epi32(lo4, idx);
  const __m256i b = _mm256_permutevar8x32_epi32(hi4, idx);
  return _mm256_blend_epi32(a, b, 0xF0);
}

// Sum of the two int32 lanes of each 64-bit lane of the pair accumulator p, exact in int64:
// lane o of the result = int64(p[2o]) + int64(p[2o + 1]).
inline __m256i pair_sum_64(__m256i p) {
  const __m256i sign = _mm256_srai_epi32(p, 31);
  const __m256i even = _mm256_blend_epi32(p, _mm256_shuffle_epi32(sign, 0xA0), 0xAA);
  const __m256i odd = _mm256_blend_epi32(_mm256_srli_epi64(p, 32), sign, 0xAA);
  return _mm256_add_epi64(even, odd);
}

// The vector-width hooks of tile_s8 / tile_dual for 8 int32 lanes: IsaAvx2 and IsaAvxVnni
// derive from this.
struct Vec256 {
  using Vec = __m256i;
  using Clamp = Clamp256;
  static constexpr int kLanes = 8;
  VEDET_ALWAYS_INLINE static __m256i load(const int32_t* p) { return load256(p); }
  VEDET_ALWAYS_INLINE static __m256i sub_bcast(__m256i v, int32_t s) {
    return _mm256_sub_epi32(v, _mm256_set1_epi32(s));
  }
  VEDET_ALWAYS_INLINE static __m256i requant(__m256i x, const GroupConsts& g, int s,
                                             const Clamp256& cl, bool fast) {
    return requant_256(x, g, s, cl, fast);
  }
  VEDET_ALWAYS_INLINE static __m256i requant_dual(__m256i xa, __m256i xb, const GroupConsts& g,
                                                  int s, const Clamp256& cl, bool fast) {
    return requant_dual_256(xa, xb, g, s, cl, fast);
  }
  template <class Out>
  VEDET_ALWAYS_INLINE static void store(Out* dst, __m256i v, int count) {
    store8(dst, v, count);
  }
};

// Weight pointer of the 8 channels starting at o (o a multiple of 8) in the canonical packing.
inline const int8_t* weights_at(const int8_t* packed_w, size_t block_bytes, int o) {
  return packed_w + static_cast<size_t>(o / kPackN) * block_bytes + (o % kPackN) * kPackK;
}

// ---- int8 x int8, single input ----
//
// With kFlip (vpdpbusd, u8 x s8) the weights go in as W ^ 0x80 = W + 128 and each accumulator
// gains 128 sum_i a[r][i], a per-row correction computed once per call (row_sums_256) and
// subtracted from the accumulator starts.

// Rows of activations whose corrections are computed at once (a stack array).
constexpr int kRowChunk = 256;

// corr[r] = 128 sum_i a[r][i] for r in [0, rows): maddubs(1, a) pairs (no saturation, |.| <=
// 256), widened by madd with 1.
inline void row_sums_256(const int8_t* a, size_t lda, int rows, int k, int32_t* corr) {
  const __m256i ones = _mm256_set1_epi8(1), ones16 = _mm256_set1_epi16(1);
  for (int r = 0; r < rows; ++r) {
    const int8_t* p = a + r * lda;
    __m256i s = _mm256_setzero_si256();
    int i = 0;
    for (; i + 32 <= k; i += 32) {
      const __m256i x = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + i));
      s = _mm256_add_epi32(s, _mm256_madd_epi16(_mm256_maddubs_epi16(ones, x), ones16));
    }
    const __m128i h = _mm_add_epi32(_mm256_castsi256_si128(s), _mm256_extracti128_si256(s, 1));
    const __m128i q = _mm_add_epi32(h, _mm_shuffle_epi32(h, 0x4E));
    int32_t sum = _mm_cvtsi128_si32(_mm_add_epi32(q, _mm_shuffle_epi32(q, 0xB1)));
    for (; i < k; ++i) sum += p[i];
    corr[r] = sum * 128;
  }
}

template <class Isa, int kMode, class Out>
void run_s8_256(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                const int32_t* bias, const quant::QuantMultiplier* mult, const OutClamp& oc, Out* c,
                int ldc) {
  constexpr int R = Isa::kRowsS8, V = Isa::kVecS8, G = 8 * V;
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp256 cl(oc);
  GroupConsts g;
  int32_t corr[kRowChunk];
  for (int rc = 0; rc < m; rc += kRowChunk) {
    const int rows = min_int(kRowChunk, m - rc);
    const int8_t* ar = a + static_cast<size_t>(rc) * lda;
    if (Isa::kFlip) row_sums_256(ar, size_t(lda), rows, k, corr);
    for (int o0 = 0; o0 < n; o0 += G) {
      const int ncols = min_int(G, n - o0);
      const int8_t* w[V];
      for (int v = 0; v < V; ++v) w[v] = weights_at(packed_w, block_bytes, o0 + 8 * v);
      gather_requant(g, bias, mult, o0, ncols, G);
      if (mult) derive_s8_256<V>(g, false);
      for (int r0 = 0, pr = 0; r0 < rows; r0 += pr) {
        pr = panel_rows(rows - r0, R);
        auto f = [&](auto rr) {
          constexpr int RR = decltype(rr)::value;
          tile_s8<Isa, RR, V, kMode>(ar + static_cast<size_t>(r0) * lda, size_t(lda), corr + r0, k,
                                     w, g, cl, c + static_cast<size_t>(rc + r0) * ldc + o0,
                                     size_t(ldc), ncols);
        };
        RowDispatch<R>::run(pr, f);
      }
    }
  }
}

// ---- int8 x int8, two inputs through the same weights ----

template <class Isa, class Out>
void run_dual_256(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                  const int8_t* packed_w, int n, const DualRequantParams& p, Out* c, int ldc) {
  constexpr int R = Isa::kRowsDual, V = Isa::kVecDual, G = 8 * V;
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp256 cl(make_clamp(p.out_zero_point, p.out_min, p.out_max));
  GroupConsts g;
  int32_t corr_a[kRowChunk], corr_b[kRowChunk];
  for (int rc = 0; rc < m; rc += kRowChunk) {
    const int rows = min_int(kRowChunk, m - rc);
    const int8_t* ar = a + static_cast<size_t>(rc) * lda;
    const int8_t* br = b + static_cast<size_t>(rc) * ldb;
    if (Isa::kFlip) {
      row_sums_256(ar, size_t(lda), rows, k, corr_a);
      row_sums_256(br, size_t(ldb), rows, k, corr_b);
    }
    for (int o0 = 0; o0 < n; o0 += G) {
      const int ncols = min_int(G, n - o0);
      const int8_t* w[V];
      for (int v = 0; v < V; ++v) w[v] = weights_at(packed_w, block_bytes, o0 + 8 * v);
      gather_dual(g, p, o0, ncols, G);
      derive_s8_256<V>(g, true);
      for (int r0 = 0, pr = 0; r0 < rows; r0 += pr) {
        pr = panel_rows(rows - r0, R);
        auto f = [&](auto rr) {
          constexpr int RR = decltype(rr)::value;
          tile_dual<Isa, RR, V>(
              ar + static_cast<size_t>(r0) * lda, size_t(lda), br + static_cast<size_t>(r0) * ldb,
              size_t(ldb), corr_a + r0, corr_b + r0, k, w, g, cl,
              c + static_cast<size_t>(rc + r0) * ldc + o0, size_t(ldc), ncols);
        };
        RowDispatch<R>::run(pr, f);
      }
    }
  }
}

// ---- int16 x int8 (int64 accumulators) ----

// Pair lanes: lane 2o + j of acc[r][h] gets the products of channel 4h + o with the int16 pair j
// of each k-group in [kg0, kg1): the 4 int16 activations of a k-group broadcast as one 64-bit
// value against the sign-extended weights of 4 channels per vector.
template <class Isa, int R>
VEDET_ALWAYS_INLINE void dot_s16_256(const int16_t* const* rows, int kg0, int kg1, int k,
                                     const int8_t* w, __m256i (&acc)[R][2]) {
  const int kfull = min_int(kg1, k / kPackK);
  for (int kg = kg0; kg < kfull; ++kg) {
    const int8_t* wk = w + kg * 64;
    const __m256i w0 = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk)));
    const __m256i w1 =
        _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk + 16)));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m256i av = _mm256_set1_epi64x(load_s64(rows[r] + 4 * kg));
      Isa::dp16(acc[r][0], av, w0);
      Isa::dp16(acc[r][1], av, w1);
    }
  }
  if (kfull < kg1) {
    const int8_t* wk = w + kfull * 64;
    const __m256i w0 = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk)));
    const __m256i w1 =
        _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(wk + 16)));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m256i av = _mm256_set1_epi64x(load_tail_s16(rows[r] + 4 * kfull, k % kPackK));
      Isa::dp16(acc[r][0], av, w0);
      Isa::dp16(acc[r][1], av, w1);
    }
  }
}

// One chunk of k-groups [kg0, kg1) into the int64 sums t[R][8] (stored at kg0 = 0, added after),
// from int32 pair accumulators that cannot overflow within a chunk.
template <class Isa, int R>
VEDET_NOINLINE void chunk_s16_256(const int16_t* const* rows, int kg0, int kg1, int k,
                                  const int8_t* w, int64_t* t) {
  __m256i acc[R][2];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) acc[r][0] = acc[r][1] = _mm256_setzero_si256();
  dot_s16_256<Isa, R>(rows, kg0, kg1, k, w, acc);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int h = 0; h < 2; ++h) {
      __m256i s = pair_sum_64(acc[r][h]);
      int64_t* dst = t + r * 8 + 4 * h;
      if (kg0 > 0) s = _mm256_add_epi64(s, load256(dst));
      store256(dst, s);
    }
  }
}

template <class Isa, int R, int kMode, class Out>
VEDET_NOINLINE void tile_s16_256(const int16_t* a, size_t lda, int k, const int8_t* w,
                                 const GroupConsts& g, const Clamp256& cl, Out* c, size_t ldc,
                                 int ncols) {
  const int16_t* rows[R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) rows[r] = a + r * lda;
  // Exact int32 pair sums per chunk of k-groups, widened and summed in int64 here.
  alignas(32) int64_t t[R][8];
  const int kgroups = (k + kPackK - 1) / kPackK;
  for (int kg0 = 0; kg0 < kgroups || kg0 == 0; kg0 += kS16ChunkGroups)
    chunk_s16_256<Isa, R>(rows, kg0, min_int(kgroups, kg0 + kS16ChunkGroups), k, w, &t[0][0]);
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    __m256i lo4 = _mm256_load_si256(reinterpret_cast<const __m256i*>(&t[r][0]));
    __m256i hi4 = _mm256_load_si256(reinterpret_cast<const __m256i*>(&t[r][4]));
    Out* dst = c + r * ldc;
    if constexpr (kMode == kOutRaw) {
      store8(dst, lo4, hi4, ncols);
    } else {
      lo4 = _mm256_add_epi64(lo4, _mm256_load_si256(reinterpret_cast<const __m256i*>(g.bias64)));
      hi4 =
          _mm256_add_epi64(hi4, _mm256_load_si256(reinterpret_cast<const __m256i*>(g.bias64 + 4)));
      const __m256i q = narrow_64x8(requant_i64_256(lo4, g, 0, cl), requant_i64_256(hi4, g, 4, cl));
      store8(dst, q, ncols);
    }
  }
}

template <class Isa, int kMode, class Out>
void run_s16_256(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                 const RequantParams* p, Out* c, int ldc) {
  constexpr int R = Isa::kRowsS16;
  if (m <= 0 || n <= 0) return;
  const int kgroups = (k + kPackK - 1) / kPackK;
  const size_t block_bytes = static_cast<size_t>(kgroups) * kPackN * kPackK;
  const Clamp256 cl(p ? make_clamp_sat32(p->out_zero_point, p->out_min, p->out_max)
                      : make_clamp(0, 0, 0));
  GroupConsts g;
  for (int o0 = 0; o0 < n; o0 += 8) {
    const int ncols = min_int(8, n - o0);
    const int8_t* w = weights_at(packed_w, block_bytes, o0);
    if (p) {
      gather_requant(g, p->bias, p->multiplier, o0, ncols, 8);
      derive_s16_256(g);
    }
    for (int r0 = 0, pr = 0; r0 < m; r0 += pr) {
      pr = panel_rows(m - r0, R);
      auto f = [&](auto rc) {
        constexpr int RR = decltype(rc)::value;
        tile_s16_256<Isa, RR, kMode>(a + static_cast<size_t>(r0) * lda, size_t(lda), k, w, g, cl,
                                     c + static_cast<size_t>(r0) * ldc + o0, size_t(ldc), ncols);
      };
      RowDispatch<R>::run(pr, f);
    }
  }
}

// ---- int16 x int16 (12-bit weights, int64 accumulators) ----
//
// One packed row of a block (pair kp of 16 channels, 64 bytes) is two vectors of 8 channels'
// int16 pairs; the activation pair is broadcast as one 32-bit value, so the pair products land
// in channel lanes directly. acc[r][v]: channels 8v..8v+7 of the block.
template <class Isa, int R>
VEDET_ALWAYS_INLINE void dot_w16_256(const int16_t* const* rows, int kp0, int kp1, int k,
                                     const int16_t* w, __m256i (&acc)[R][2]) {
  const int kfull = min_int(kp1, k / kPackK16);
  for (int kp = kp0; kp < kfull; ++kp) {
    const int16_t* wk = w + kp * (kPackN * kPackK16);
    const __m256i w0 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk));
    const __m256i w1 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + 16));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m256i av = _mm256_set1_epi32(load_s32(rows[r] + kPackK16 * kp));
      Isa::dp16(acc[r][0], av, w0);
      Isa::dp16(acc[r][1], av, w1);
    }
  }
  if (kfull < kp1) {
    // k odd: the last pair holds one value (nothing read past the row; the weight is 0 there).
    const int16_t* wk = w + kfull * (kPackN * kPackK16);
    const __m256i w0 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk));
    const __m256i w1 = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + 16));
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m256i av =
          _mm256_set1_epi32(int32_t(uint16_t(rows[r][kPackK16 * kfull])));
      Isa::dp16(acc[r][0], av, w0);
      Isa::dp16(acc[r][1], av, w1);
    }
  }
}

// R rows x one block of 16 channels: exact int32 sums per chunk of kW16ChunkPairs pairs,
// widened and summed in int64 (t), then bias and requantize_i64.
template <class Isa, int R, class Out>
VEDET_NOINLINE void tile_w16_256(const int16_t* a, size_t lda, int k, const int16_t* w,
                                 const GroupConsts& g, const Clamp256& cl, Out* c, size_t ldc,
                                 int ncols) {
  const int16_t* rows[R];
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) rows[r] = a + r * lda;
  alignas(32) int64_t t[R][16];
  const int kpairs = (k + kPackK16 - 1) / kPackK16;
  for (int kp0 = 0; kp0 < kpairs || kp0 == 0; kp0 += kW16ChunkPairs) {
    __m256i acc[R][2];
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) acc[r][0] = acc[r][1] = _mm256_setzero_si256();
    dot_w16_256<Isa, R>(rows, kp0, min_int(kpairs, kp0 + kW16ChunkPairs), k, w, acc);
    VEDET_UNROLL
    for (int r = 0; r < R; ++r) {
      VEDET_UNROLL
      for (int v = 0; v < 2; ++v) {
        __m256i lo = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(acc[r][v]));
        __m256i hi = _mm256_cvtepi32_epi64(_mm256_extracti128_si256(acc[r][v], 1));
        int64_t* dst = &t[r][8 * v];
        if (kp0 > 0) {
          lo = _mm256_add_epi64(lo, load256(dst));
          hi = _mm256_add_epi64(hi, load256(dst + 4));
        }
        store256(dst, lo);
        store256(dst + 4, hi);
      }
    }
  }
  VEDET_UNROLL
  for (int r = 0; r < R; ++r) {
    VEDET_UNROLL
    for (int v = 0; v < 2; ++v) {
      if (8 * v >= ncols) continue;
      const int s = 8 * v;
      const __m256i lo4 = _mm256_add_epi64(load256(&t[r][s]), load256(g.bias64 + s));
      const __m256i hi4 = _mm256_add_epi64(load256(&t[r][s + 4]), load256(g.bias64 + s + 4));
      const __m256i q =
          narrow_64x8(requant_i64_256(lo4, g, s, cl), requant_i64_256(hi4, g, s + 4, cl));
      store8(c + r * ldc + s, q, min_int(8, ncols - s));
    }
  }
}

template <class Isa, class Out>
void run_w16_256(const int16_t* a, int m, int k, int lda, const int16_t* packed_w, int n,
                 const RequantParams& p, Out* c, int ldc) {
  constexpr int R = Isa::kRowsW16;
  if (m <= 0 || n <= 0) return;
  const size_t block_elems = static_cast<size_t>(kPackN) * packed_k16(k);
  const Clamp256 cl(make_clamp_sat32(p.out_zero_point, p.out_min, p.out_max));
  GroupConsts g;
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int ncols = min_int(kPackN, n - o0);
    const int16_t* w = packed_w + static_cast<size_t>(o0 / kPackN) * block_elems;
    gather_requant(g, p.bias, p.multiplier, o0, ncols, kPackN);
    derive_s16_256(g, 2);
    for (int r0 = 0, pr = 0; r0 < m; r0 += pr) {
      pr = panel_rows(m - r0, R);
      auto f = [&](auto rc) {
        constexpr int RR = decltype(rc)::value;
        tile_w16_256<Isa, RR>(a + static_cast<size_t>(r0) * lda, size_t(lda), k, w, g, cl,
                              c + static_cast<size_t>(r0) * ldc + o0, size_t(ldc), ncols);
      };
      RowDispatch<R>::run(pr, f);
    }
  }
}

// ---- residual add ----

inline void add_s16_256(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                        int16_t* out) {
  const __m256i za = _mm256_set1_epi32(p.a_zero_point), zb = _mm256_set1_epi32(p.b_zero_point);
  const __m256i ma = _mm256_set1_epi64x(p.multiplier.ma), mb = _mm256_set1_epi64x(p.multiplier.mb);
  const RoundShift256 shift(p.multiplier.n);
  const Clamp256 cl(make_clamp(p.out_zero_point, -32768, 32767));
  auto step = [&](const int16_t* pa, const int16_t* pb, int16_t* po, int count) {
    const __m256i x = _mm256_sub_epi32(
        _mm256_cvtepi16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(pa))), za);
    const __m256i y = _mm256_sub_epi32(
        _mm256_cvtepi16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(pb))), zb);
    __m256i e = _mm256_add_epi64(_mm256_mul_epi32(x, ma), _mm256_mul_epi32(y, mb));
    __m256i o = _mm256_add_epi64(_mm256_mul_epi32(_mm256_srli_epi64(x, 32), ma),
                                 _mm256_mul_epi32(_mm256_srli_epi64(y, 32), mb));
    e = clamp_epi64_256(shift(e), cl.lo, cl.hi);
    o = clamp_epi64_256(shift(o), cl.lo, cl.hi);
    store8(po, _mm256_add_epi32(merge_even_odd_256(e, o), cl.zp32), count);
  };
  size_t i = 0;
  for (; i + 8 <= n; i += 8) step(a + i, b + i, out + i, 8);
  if (i < n) {
    // The tail through zero-padded copies (never reads past the inputs).
    alignas(16) int16_t ta[8] = {0}, tb[8] = {0};
    const int rest = static_cast<int>(n - i);
    std::memcpy(ta, a + i, static_cast<size_t>(rest) * sizeof(int16_t));
    std::memcpy(tb, b + i, static_cast<size_t>(rest) * sizeof(int16_t));
    step(ta, tb, out + i, rest);
  }
}

// Integer LayerNorm rows (layernorm_s16s16_scalar), bit-exact with quant::layernorm:
//   S1 by vpmaddwd with ones (int32 lanes, |S1| < 2^27), S2 by vpmaddwd of the row with itself:
//   a pair sum q0^2 + q1^2 is in [0, 2^31], exact as an unsigned dword (it wraps as a signed one
//   only for two -32768), widened to 64-bit lanes before it is summed;
//   per element, 8 channels per step in even/odd int64 lanes: z = requantize(C q - S1, row)
//   (vpmuldq, the offset shift, saturated to int32 like the scalar), acc = z G + B 2^beta_shift
//   (|acc| < 2^62, so acc + 2^62 stays below 2^64 for the offset shift), + zp, clamp.
// The rows' rsqrt is the scalar quant::layernorm_row_multiplier.
inline void layernorm_s16_256(const int16_t* in, int rows, const quant::LayerNormParams& p,
                              int16_t* out) {
  const int c = p.channels;
  const int out_shift = quant::kLayerNormZFracBits + p.gamma_shift;   // [23, 46]
  const int beta_shift = out_shift - quant::kLayerNormBetaFracBits;  // [7, 30]
  const __m256i cvec = _mm256_set1_epi32(c);
  const __m256i ones = _mm256_set1_epi16(1);
  const __m256i lo_dwords = _mm256_set1_epi64x(0xffffffff);
  const __m256i beta_mul = _mm256_set1_epi64x(int64_t(1) << beta_shift);
  const RoundShift256 shift_out(out_shift);
  const __m256i i32min = _mm256_set1_epi64x(INT32_MIN), i32max = _mm256_set1_epi64x(INT32_MAX);
  const Clamp256 cl(make_clamp(p.out_zero_point, -32768, 32767));
  for (int r = 0; r < rows; ++r) {
    const int16_t* x = in + static_cast<size_t>(r) * c;
    int16_t* y = out + static_cast<size_t>(r) * c;
    __m256i s1v = _mm256_setzero_si256(), s2v = _mm256_setzero_si256();
    int i = 0;
    for (; i + 16 <= c; i += 16) {
      const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(x + i));
      s1v = _mm256_add_epi32(s1v, _mm256_madd_epi16(v, ones));
      const __m256i sq = _mm256_madd_epi16(v, v);
      s2v = _mm256_add_epi64(s2v, _mm256_and_si256(sq, lo_dwords));
      s2v = _mm256_add_epi64(s2v, _mm256_srli_epi64(sq, 32));
    }
    alignas(32) int32_t l1[8];
    alignas(32) int64_t l2[4];
    _mm256_store_si256(reinterpret_cast<__m256i*>(l1), s1v);
    _mm256_store_si256(reinterpret_cast<__m256i*>(l2), s2v);
    int64_t s1 = 0, s2 = l2[0] + l2[1] + l2[2] + l2[3];
    for (int j = 0; j < 8; ++j) s1 += l1[j];
    for (; i < c; ++i) {
      s1 += x[i];
      s2 += int64_t(x[i]) * x[i];
    }

    const quant::QuantMultiplier row = quant::layernorm_row_multiplier(s1, s2, p);
    const __m256i m = _mm256_set1_epi64x(row.multiplier());
    const RoundShift256 shift_z(row.right_shift());  // [3, 35]
    const __m256i s1vec = _mm256_set1_epi32(int32_t(s1));
    auto step = [&](const int16_t* px, const int32_t* pg, const int32_t* pb, int16_t* py,
                    int count) {
      const __m256i q =
          _mm256_cvtepi16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(px)));
      const __m256i cen = _mm256_sub_epi32(_mm256_mullo_epi32(q, cvec), s1vec);
      __m256i ze = _mm256_mul_epi32(cen, m);
      __m256i zo = _mm256_mul_epi32(_mm256_srli_epi64(cen, 32), m);
      ze = clamp_epi64_256(shift_z(ze), i32min, i32max);
      zo = clamp_epi64_256(shift_z(zo), i32min, i32max);
      const __m256i g = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(pg));
      const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(pb));
      const __m256i ae = _mm256_add_epi64(_mm256_mul_epi32(ze, g), _mm256_mul_epi32(b, beta_mul));
      const __m256i ao = _mm256_add_epi64(_mm256_mul_epi32(zo, _mm256_srli_epi64(g, 32)),
                                    _mm256_mul_epi32(_mm256_srli_epi64(b, 32), beta_mul));
      const __m256i ye = clamp_epi64_256(shift_out(ae), cl.lo, cl.hi);
      const __m256i yo = clamp_epi64_256(shift_out(ao), cl.lo, cl.hi);
      store8(py, _mm256_add_epi32(merge_even_odd_256(ye, yo), cl.zp32), count);
    };
    i = 0;
    for (; i + 8 <= c; i += 8) step(x + i, p.gamma + i, p.beta + i, y + i, 8);
    if (i < c) {
      // The tail through zero-padded copies (never reads past the row or the parameters).
      alignas(16) int16_t tx[8] = {0};
      alignas(32) int32_t tg[8] = {0}, tb[8] = {0};
      const size_t rest = static_cast<size_t>(c - i);
      std::memcpy(tx, x + i, rest * sizeof(int16_t));
      std::memcpy(tg, p.gamma + i, rest * sizeof(int32_t));
      std::memcpy(tb, p.beta + i, rest * sizeof(int32_t));
      step(tx, tg, tb, y + i, static_cast<int>(rest));
    }
  }
}

#endif  // VEDET_GEMM_X86_256

}  // namespace
}  // namespace kernels
}  // namespace vedet
