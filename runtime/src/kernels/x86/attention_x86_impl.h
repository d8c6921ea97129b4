// The instruction-set-independent part of the x86 fused attention (attention_ymm_impl.h, the
// body of attention_avx2.cc and attention_avxvnni.cc, and attention_avx512vnni.cc; method in
// attention_x86.h): the exactness setup (scalar), Q packing, the scratch layout and the
// one-pass chunk driver, templated on an ISA struct that those files define:
//   kLanes      int32 lanes per vector = keys per packed key group (8 or 16)
//   kQkGroups   key groups per Q K^T register tile of 4 rows (qk4x2 / qk4x4)
//   kPvRows8    P V may use 8-row register blocks (when hd16 <= 32)
//   ExpConst, make_exp_const(p)           the vector constants of softmax_exp
//   ExpRows                               the exponential step of 4 rows over one tile
//   qk_bytes<T>()                         Q and K of type T are multiplied as byte quads (Q by
//                                         pack_q_bytes, K with per-key offsets), not int16 pairs
//   pack_k<T>(k, ldk, n, hd, hw, ng, kp, kc)   K tile -> ng groups of packed words (kp) and,
//                                         for byte quads, each key's score offset (kc)
//   pack_v(v, ldv, n, hd, hd16, nb, vp)   V tile -> nb blocks of 2 kLanes keys as int16 pairs
//   qk_rows4(qp, hw, kp, kc, n, ts, tmax, prev)  scores of 4 rows over one tile into ts (row
//                                         stride kTileKeys) and their maxima; runs and
//                                         finishes the exponentials of `prev` (the previous
//                                         row block) on the way, when it is not null
//   exp_begin(x, ts, n, rmax, thr, ec, ebuf, sum, nz)  sets up the exponentials of 4 rows
//   exp_rows4(x)                          runs and finishes them (the tile's last row block)
//   pv_rows(rows8, eb, vp, hd16, bmask, acc)  acc += P V of 4 (8) rows
//
// Linkage: everything here is in an anonymous namespace, and so are the ISA structs, so every
// instantiation has internal linkage and lives in the translation unit that makes it, compiled
// with that unit's -m flags. With external linkage the linker would keep one copy of, say,
// chunk<int8_t> (or of an inline helper) and could hand the AVX-512 build of it to the AVX2
// entry points, which then fault on a CPU without AVX-512.
#pragma once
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
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"
#include "vedet/quant/tables.h"

namespace vedet {
namespace kernels {
namespace {

namespace qd = quant::detail;

constexpr int kTileKeys = kAttentionKeyTile;  // 256 keys per tile
constexpr int kChunkRows = 64;                // query rows per chunk
constexpr int kRowBlock = 4;                  // rows are padded to a multiple of this

// =============================================================================================
// Exactness setup (scalar)
// =============================================================================================
//
// The vector evaluation of softmax_exp (exp8x2 / exp16x4) follows quant::softmax_exp2 step by
// step in 32-bit lanes (every product fits by construction of the recipe). The zero bound, so
// that whole blocks of keys whose e_j are all 0 can be skipped exactly: p16 <= 2^16, so
// e <= eb(k, j) = ((TP[j] 2^16 >> s) + 1) >> 1 with s = 15 + b + k (0 when s >= 32). eb is
// non-increasing in c = 32 k + j when TP decreases in j and TP[0] <= 2 TP[31] (checked per
// call), so with c0 = the smallest c with eb(c) = 0, every u >= u0 = c0 2^21 gives e = 0. t is
// a non-decreasing function of d (requantize), so d0 = the smallest d with -t(d) < u0 (binary
// search with the scalar requantize) has: d < d0 => e = 0 exactly.

inline bool exp_threshold(const quant::SoftmaxParams& p, int32_t* d0) {
  if (p.prob_one < 1 || p.prob_one > 32767 || p.to_exp2.is_zero()) return false;
  const int n = p.to_exp2.right_shift();
  if (n < 1 || n > 31) return false;  // 31: the odd lanes' u is moved up by 32 - n
  uint32_t tp[32];
  for (int j = 0; j < 32; ++j) tp[j] = quant::softmax_table_entry(p.prob_one, j);
  if (tp[0] >= (1u << 16) || tp[0] > 2 * tp[31]) return false;
  for (int j = 1; j < 32; ++j)
    if (tp[j] >= tp[j - 1]) return false;
  const int b = quant::softmax_table_shift(p.prob_one);
  auto eb = [&](int c) {
    const int s = 15 + b + (c >> 5);
    if (s >= 32) return uint64_t(0);
    return ((uint64_t(tp[c & 31]) << 16 >> s) + 1) >> 1;
  };
  int lo = 0, hi = 33 * 32;  // eb(33 * 32) := 0 (u <= 2^31: k <= 32)
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    if (eb(mid) == 0)
      hi = mid;
    else
      lo = mid + 1;
  }
  const int64_t u0 = int64_t(lo) << 21;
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
// Q packing, prefetch
// =============================================================================================

// Q rows -> qp[r][i] = (q[r][2i], q[r][2i + 1]) as int16 pairs; rows rc..rows_p-1 and the odd
// element past hd are zero.
template <class T>
void pack_q(const T* q, int ldq, int rc, int rows_p, int hd, int hp, int32_t* qp) {
  for (int r = 0; r < rows_p; ++r) {
    for (int i = 0; i < hp; ++i) {
      int32_t lo = 0, hi = 0;
      if (r < rc) {
        const T* row = q + static_cast<size_t>(r) * ldq;
        lo = row[2 * i];
        if (2 * i + 1 < hd) hi = row[2 * i + 1];
      }
      qp[static_cast<size_t>(r) * hp + i] =
          int32_t(uint32_t(uint16_t(int16_t(lo))) | (uint32_t(uint16_t(int16_t(hi))) << 16));
    }
  }
}

// Q rows -> qp[r][i] = the bytes q[r][4i + t] + 128 (t = 0..3, low byte first) for the byte-quad
// Q K^T (unsigned times the keys' signed bytes, see the ISA's qk_dp); elements past hd and rows
// rc..rows_p-1 are q = 0 (the keys there are 0 anyway, and padded rows are never stored).
inline void pack_q_bytes(const int8_t* q, int ldq, int rc, int rows_p, int hd, int hw,
                         int32_t* qp) {
  for (int r = 0; r < rows_p; ++r) {
    const int8_t* row = r < rc ? q + static_cast<size_t>(r) * ldq : nullptr;
    for (int i = 0; i < hw; ++i) {
      uint32_t w = 0;
      for (int t = 0; t < 4; ++t) {
        const int e = 4 * i + t;
        const int x = row != nullptr && e < hd ? int(row[e]) : 0;
        w |= uint32_t(uint8_t(x + 128)) << (8 * t);
      }
      qp[static_cast<size_t>(r) * hw + i] = int32_t(w);
    }
  }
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
// Scratch layout (offsets from the base; every region a multiple of 64 bytes). W = kLanes.
// =============================================================================================

inline size_t up64(size_t n) { return (n + 63) / 64 * 64; }

struct Layout {
  int64_t* acc;   // [rows_p][hd16]
  int32_t* ebuf;  // [rows_p][128]: e pairs of the current tile
  uint32_t* nz;   // [rows_p]: 2W-key blocks of the tile with live keys
  int32_t* rmax;  // [rows_p]: running maxima
  int32_t* thr;   // [rows_p]
  int64_t* sum;   // [rows_p]
  int32_t* qp;    // [rows_p][hp]
  int32_t* kp;    // [256 / W][hw <= hp][W] + W rows of slack
  int32_t* kc;    // [256]: per-key score offsets (byte quads only)
  int32_t* vp;    // [128][hd16]
  int32_t* ts;    // [2][4][256]: the scores of two row blocks over the tile
  size_t bytes;
};

template <class Isa>
Layout carve(void* base, int rows_p, int hd16, int hp) {
  constexpr int W = Isa::kLanes;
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
  l.ebuf = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp * (kTileKeys / 2)));
  l.nz = reinterpret_cast<uint32_t*>(take(sizeof(uint32_t) * rp));
  l.rmax = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp));
  l.thr = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp));
  l.sum = reinterpret_cast<int64_t*>(take(sizeof(int64_t) * rp));
  l.qp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * rp * hp));
  l.kp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * ((kTileKeys / W) * hp + W) * W));
  l.kc = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * kTileKeys));
  l.vp = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * (kTileKeys / 2) * hd16));
  l.ts = reinterpret_cast<int32_t*>(take(sizeof(int32_t) * 2 * kRowBlock * kTileKeys));
  l.bytes = off;
  return l;
}

// =============================================================================================
// The kernel
// =============================================================================================

// One chunk of rc <= kChunkRows query rows against every key, in one pass over the key tiles
// (quant/softmax.h). Per tile: pack K and V once; per block of 4 rows the scores of the tile
// (kept in ts), the running maxima, the earlier tiles' sums rescaled where a maximum grew, then
// e_j and their sums (overlapped with the next block's Q K^T); then P V of every row.
template <class Isa, class T>
void chunk(const T* q, int ldq, int rc, const T* k, int ldk, const int8_t* v, int ldv,
           int tokens, int hd, const AttentionParams& p, int32_t d0,
           const typename Isa::ExpConst& ec, int16_t* out, int ldo, const Layout& L) {
  constexpr int W = Isa::kLanes, G = Isa::kQkGroups;
  constexpr int estride = kTileKeys / 2;  // int32 e pairs per row of ebuf
  const int hd16 = (hd + 15) / 16 * 16;
  // int32 words of one packed Q or K row: byte quads or int16 pairs.
  const int hw = Isa::template qk_bytes<T>() ? (hd + 3) / 4 : (hd + 1) / 2;
  const int rows_p = (rc + kRowBlock - 1) / kRowBlock * kRowBlock;
  const int nrb = rows_p / 4;
  if constexpr (Isa::template qk_bytes<T>())
    pack_q_bytes(q, ldq, rc, rows_p, hd, hw, L.qp);
  else
    pack_q(q, ldq, rc, rows_p, hd, hw, L.qp);
  for (int r = 0; r < rows_p; ++r) {
    L.rmax[r] = INT32_MIN;
    L.thr[r] = row_threshold(INT32_MIN, d0);
    L.sum[r] = 0;
  }
  for (size_t i = 0; i < static_cast<size_t>(rows_p) * hd16; ++i) L.acc[i] = 0;

  typename Isa::ExpRows xr[2];
  for (int t0 = 0; t0 < tokens; t0 += kTileKeys) {
    const int n = tokens - t0 < kTileKeys ? tokens - t0 : kTileKeys;
    const int ng = (n + W - 1) / W;
    const int nb = (n + 2 * W - 1) / (2 * W);  // blocks of 2W keys (one e pair per lane)
    // Whole Q K^T tiles are read: the groups past n are packed as zeros.
    Isa::pack_k(k + static_cast<size_t>(t0) * ldk, ldk, n, hd, hw, (ng + G - 1) / G * G, L.kp,
                L.kc);
    Isa::pack_v(v + static_cast<size_t>(t0) * ldv, ldv, n, hd, hd16, nb, L.vp);
    const int next = tokens - t0 - n < kTileKeys ? tokens - t0 - n : kTileKeys;  // keys of t + 1
    const T* knext = k + static_cast<size_t>(t0 + n) * ldk;
    const int8_t* vnext = v + static_cast<size_t>(t0 + n) * ldv;
    for (int rb = 0; rb < nrb; ++rb) {
      const int r0 = 4 * rb;
      prefetch_rows(knext, ldk, next * rb / nrb, next * (rb + 1) / nrb, hd);
      prefetch_rows(vnext, ldv, next * rb / nrb, next * (rb + 1) / nrb, hd);
      int32_t* ts = L.ts + static_cast<size_t>(rb & 1) * kRowBlock * kTileKeys;
      int32_t tmax[4];
      Isa::template qk_rows4<T>(L.qp + static_cast<size_t>(r0) * hw, hw, L.kp, L.kc, n, ts, tmax,
                    rb > 0 ? &xr[(rb - 1) & 1] : nullptr);
      for (int r = r0; r < r0 + 4; ++r)
        if (quant::softmax_take_tile_max(tmax[r - r0], p.softmax, &L.rmax[r], &L.sum[r],
                                         L.acc + static_cast<size_t>(r) * hd16, hd))
          L.thr[r] = row_threshold(L.rmax[r], d0);
      Isa::exp_begin(&xr[rb & 1], ts, n, L.rmax + r0, L.thr + r0, ec,
                     L.ebuf + static_cast<size_t>(r0) * estride, L.sum + r0, L.nz + r0);
    }
    Isa::exp_rows4(&xr[(nrb - 1) & 1]);
    // P V: 8-row blocks where the ISA has the registers for them, else 4-row blocks; blocks of
    // 2W keys without live keys in any row of a register block are skipped.
    int r0 = 0;
    if (Isa::kPvRows8 && hd16 <= 32) {
      for (; r0 + 8 <= rows_p; r0 += 8) {
        uint32_t bm = 0;
        for (int r = 0; r < 8; ++r) bm |= L.nz[r0 + r];
        if (bm != 0)
          Isa::pv_rows(true, L.ebuf + static_cast<size_t>(r0) * estride, L.vp, hd16, bm,
                       L.acc + static_cast<size_t>(r0) * hd16);
      }
    }
    for (; r0 < rows_p; r0 += 4) {
      uint32_t bm = 0;
      for (int r = 0; r < 4; ++r) bm |= L.nz[r0 + r];
      if (bm != 0)
        Isa::pv_rows(false, L.ebuf + static_cast<size_t>(r0) * estride, L.vp, hd16, bm,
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

// False: the parameters are outside the vector path (the caller runs the scalar kernel).
template <class Isa, class T>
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
  const Layout L =
      carve<Isa>(scratch, (rc_max + kRowBlock - 1) / kRowBlock * kRowBlock, hd16, hp);
  if (L.bytes > attention_scratch_bytes(rows, hd)) return false;  // cannot happen (see .h)
  const typename Isa::ExpConst ec = Isa::make_exp_const(p.softmax);
  for (int r0 = 0; r0 < rows; r0 += kChunkRows) {
    const int rc = rows - r0 < kChunkRows ? rows - r0 : kChunkRows;
    chunk<Isa>(q + static_cast<size_t>(r0) * ldq, ldq, rc, k, ldk, v, ldv, tokens, hd, p, d0, ec,
               out + static_cast<size_t>(r0) * ldo, ldo, L);
  }
  return true;
}

}  // namespace
}  // namespace kernels
}  // namespace vedet
