// Fused attention on Advanced SIMD (armv8.0), bit-exact with attention_scalar.cc, and the
// driver shared with the dotprod backend.
//
// Structure (attention.h): all query rows of the call advance together over key tiles of
// kAttentionKeyTile keys, in order, so that each tile of K (and of V) is packed once into
// scratch and read by every row; one pass (quant/softmax.h). Per tile, pack K, and V as int16;
// per row, the scores of the tile, the running maximum (when it grows, the row's sum and int64
// accumulators are rescaled by quant::softmax_rescale), e_j = softmax_exp (vectorised, below),
// their sum, and sum_j e_j v_j in int32 (<= 256 keys) added into the row's int64 accumulators.
//   output: softmax_output_multiplier(l) and requantize_i64 per element (scalar, rows x hd).
//
// Scratch (attention_scratch_bytes): per row hd16 int64 accumulators, 256 int32 scores and 64
// bytes of row state; then the K tile and the V tile (<= 4 * hd16 * 256 bytes each).
//
// The backend's AttentionOps supply the K and V tile packing, the scores and P.V; neon's:
// Scores: K tile rows sign-extended to int16, zero padded to hd8; q . k_j by smlal /
// smlal2 (int16 x int16 -> int32), four keys reduced by two addp. P.V: the V tile as int16
// [key][hd8]; per 8 keys, 8 dims: one load and smlal / smlal2 by element with e_j; groups of
// 8 keys whose e_j are all 0 are skipped (exact). dotprod's are in attention_dotprod.cc.
//
// softmax_exp, vectorised exactly (two vectors of 4 keys per step, side by side):
//   d = min(sqsub(s, m), 0) = clamp(s - m, INT32_MIN, 0); t = sqxtn(srshl(smull(d, M), -n))
//   (the score-to-exponent requantisation in 64-bit lanes), u = -t (u32, <= 2^31), then
//   quant::softmax_exp2 in 32-bit lanes: k, j, r by shifts and masks, TP[j] by one tbl on the
//   table's bytes, lin / p30 / p16 by mul and shifts (p16 = urshr(p30, 14)), prod = TP[j] p16,
//   e = urshl(prod, -(16 + b + k)).
// Groups of 8 keys with k >= 17 - b everywhere are 0 without the polynomial (the recipe's
// s >= 32). About 20 instructions per 4 keys. tests/kernels/test_kernels_arm.cc compares the
// exp2 part with quant::softmax_exp2 and the whole with quant::softmax_exp on sweeps of every
// octave, table entry and rounding edge.
#include <arm_neon.h>

#include <cstring>

#include "kernels_arm.h"
#include "vedet/quant/tables.h"

// GCC: no pre-register-allocation scheduling in the micro-kernels. sched1 interleaves the
// unrolled steps so that every weight / key vector stays live at once, which spills the
// accumulators (and, for the by-element smlal whose element operand must sit in v0-v15, adds
// register moves); the post-allocation scheduler still runs.
#if defined(__GNUC__) && !defined(__clang__)
#define VEDET_KERNEL_NOSCHED __attribute__((optimize("no-schedule-insns")))
#else
#define VEDET_KERNEL_NOSCHED
#endif

namespace vedet {
namespace kernels {
namespace arm_detail {

namespace {

inline int round_up(int x, int m) { return (x + m - 1) / m * m; }

// ---------------------------------------------------------------------------------------------
// softmax_exp
// ---------------------------------------------------------------------------------------------

struct ExpCtx {
  int32x4_t row_max;
  int32x4_t mult;
  int64x2_t neg_n;
  uint8x16x4_t tp;  // the 32 entries TP[j] of quant::softmax_exp2 as little-endian uint16
  int32x4_t neg_sb;  // -(16 + b): the rounding shift right by 16 + b + k is urshl by neg_sb - k
  uint32_t kzero;    // 17 - b: from this octave on, e = 0 (15 + b + k >= 32)
};

ExpCtx make_exp_ctx(int32_t row_max, const quant::SoftmaxParams& sp) {
  ExpCtx c;
  c.row_max = vdupq_n_s32(row_max);
  c.mult = vdupq_n_s32(sp.to_exp2.multiplier());
  c.neg_n = vdupq_n_s64(-int64_t(sp.to_exp2.right_shift()));
  uint16_t tp[32];
  for (int j = 0; j < 32; ++j) tp[j] = uint16_t(quant::softmax_table_entry(sp.prob_one, j));
  uint8_t bytes[64];
  std::memcpy(bytes, tp, sizeof bytes);  // aarch64 Linux is little-endian
  c.tp = vld1q_u8_x4(bytes);
  const int b = quant::softmax_table_shift(sp.prob_one);
  c.neg_sb = vdupq_n_s32(-(16 + b));
  c.kzero = uint32_t(17 - b);
  return c;
}

// quant::softmax_exp2 of two vectors of four u (u32, <= 2^31): e (u32, <= P). The two
// dependency chains run step by step side by side (the kernels are compiled without
// pre-allocation scheduling, so in-order cores issue them in this order). The table read is one
// tbl on bytes: lane j gets bytes 2j, 2j + 1 and two out-of-range indices (0xff: zero); and
// the final ((prod >> s) + 1) >> 1 is urshl by -(s + 1) (0 for s + 1 > 32, as the recipe's
// s >= 32).
inline void exp2p_8(uint32x4_t ua, uint32x4_t ub, const ExpCtx& c, uint32x4_t* ea,
                    uint32x4_t* eb) {
  const uint32x4_t ka = vshrq_n_u32(ua, 26), kb = vshrq_n_u32(ub, 26);
  if (vminvq_u32(vminq_u32(ka, kb)) >= c.kzero) {
    *ea = *eb = vdupq_n_u32(0);
    return;
  }
  // 2j = (u >> 20) & 62; the index bytes (2j, 2j + 1, 0xff, 0xff) = (2j | 2j << 8) | 0xffff0100.
  const uint32x4_t m62 = vdupq_n_u32(62), idx_hi = vdupq_n_u32(0xffff0100u);
  const uint32x4_t ja = vandq_u32(vshrq_n_u32(ua, 20), m62), jb = vandq_u32(vshrq_n_u32(ub, 20), m62);
  const uint32x4_t ia = vorrq_u32(vsliq_n_u32(ja, ja, 8), idx_hi),
                   ib = vorrq_u32(vsliq_n_u32(jb, jb, 8), idx_hi);
  const uint32x4_t tpa = vreinterpretq_u32_u8(vqtbl4q_u8(c.tp, vreinterpretq_u8_u32(ia))),
                   tpb = vreinterpretq_u32_u8(vqtbl4q_u8(c.tp, vreinterpretq_u8_u32(ib)));
  const uint32x4_t m16 = vdupq_n_u32(0xffff), ln2 = vdupq_n_u32(quant::kSoftmaxLn2Q16);
  const uint32x4_t ra = vandq_u32(vshrq_n_u32(ua, 5), m16), rb = vandq_u32(vshrq_n_u32(ub, 5), m16);
  const uint32x4_t lina = vshrq_n_u32(vmulq_u32(ra, ln2), 7), linb = vshrq_n_u32(vmulq_u32(rb, ln2), 7);
  const uint32x4_t l16a = vshrq_n_u32(lina, 14), l16b = vshrq_n_u32(linb, 14);
  const uint32x4_t one30 = vdupq_n_u32(1u << 30);
  const uint32x4_t p30a = vaddq_u32(vsubq_u32(one30, lina), vshrq_n_u32(vmulq_u32(l16a, l16a), 3)),
                   p30b = vaddq_u32(vsubq_u32(one30, linb), vshrq_n_u32(vmulq_u32(l16b, l16b), 3));
  const uint32x4_t p16a = vrshrq_n_u32(p30a, 14), p16b = vrshrq_n_u32(p30b, 14);
  const int32x4_t cnta = vsubq_s32(c.neg_sb, vreinterpretq_s32_u32(ka)),
                  cntb = vsubq_s32(c.neg_sb, vreinterpretq_s32_u32(kb));
  *ea = vrshlq_u32(vmulq_u32(tpa, p16a), cnta);
  *eb = vrshlq_u32(vmulq_u32(tpb, p16b), cntb);
}

// e_j of two vectors of four scores (u32, <= P), side by side as above.
inline void exp8(int32x4_t sa, int32x4_t sb, const ExpCtx& c, uint32x4_t* ea, uint32x4_t* eb) {
  const int32x4_t z = vdupq_n_s32(0);
  const int32x4_t da = vminq_s32(vqsubq_s32(sa, c.row_max), z),
                  db = vminq_s32(vqsubq_s32(sb, c.row_max), z);
  const int64x2_t pa0 = vrshlq_s64(vmull_s32(vget_low_s32(da), vget_low_s32(c.mult)), c.neg_n),
                  pb0 = vrshlq_s64(vmull_s32(vget_low_s32(db), vget_low_s32(c.mult)), c.neg_n);
  const int64x2_t pa1 = vrshlq_s64(vmull_high_s32(da, c.mult), c.neg_n),
                  pb1 = vrshlq_s64(vmull_high_s32(db, c.mult), c.neg_n);
  const int32x4_t ta = vqmovn_high_s64(vqmovn_s64(pa0), pa1),  // <= 0: d M <= 0
                  tb = vqmovn_high_s64(vqmovn_s64(pb0), pb1);
  // -INT32_MIN wraps to 2^31.
  exp2p_8(vreinterpretq_u32_s32(vnegq_s32(ta)), vreinterpretq_u32_s32(vnegq_s32(tb)), c, ea, eb);
}

// e[0, n4) from scores[0, n4) (n4 a multiple of 4, the scores readable); returns nothing, the
// caller zeroes the padding and sums. The context is copied in, so that its vectors stay in
// registers (through the reference GCC reloads them around every store to e).
__attribute__((noinline)) VEDET_KERNEL_NOSCHED void exp_block(const int32_t* scores, int n4,
                                                              const ExpCtx& ctx, int16_t* e) {
  const ExpCtx c = ctx;
  int j = 0;
  for (; j + 8 <= n4; j += 8) {
    uint32x4_t xa, xb;
    exp8(vld1q_s32(scores + j), vld1q_s32(scores + j + 4), c, &xa, &xb);
    vst1q_s16(e + j, vreinterpretq_s16_u16(vmovn_high_u32(vmovn_u32(xa), xb)));
  }
  if (j < n4) {
    uint32x4_t xa, xb;
    const int32x4_t s = vld1q_s32(scores + j);
    exp8(s, s, c, &xa, &xb);
    vst1_s16(e + j, vreinterpret_s16_u16(vmovn_u32(xa)));
  }
}

// sum of e[0, n8) (n8 a multiple of 8, every e in [0, 32767]).
inline int64_t sum_e(const int16_t* e, int n8) {
  uint32x4_t s = vdupq_n_u32(0);
  for (int j = 0; j < n8; j += 8) s = vpadalq_u16(s, vreinterpretq_u16_s16(vld1q_s16(e + j)));
  return int64_t(vaddvq_u32(s));
}

// ---------------------------------------------------------------------------------------------
// P.V: acc64[d0 .. d0 + 8 CH) += sum_j e_j v_j over the tile (nk8 keys, zero e past the tile).
// ---------------------------------------------------------------------------------------------

template <int L, int CH>
inline void pv_key(const int16_t* vrow, int16x8_t ev, int32x4_t (&acc)[2 * CH]) {
  for (int c = 0; c < CH; ++c) {
    const int16x8_t vv = vld1q_s16(vrow + 8 * c);
    acc[2 * c] = vmlal_laneq_s16(acc[2 * c], vget_low_s16(vv), ev, L);
    acc[2 * c + 1] = vmlal_high_laneq_s16(acc[2 * c + 1], vv, ev, L);
  }
}

template <int CH>
__attribute__((noinline)) VEDET_KERNEL_NOSCHED void pv_chunk(const int16_t* e, int nk8,
                                                             const int16_t* vt, int hd8, int d0,
                                                             int64_t* acc64) {
  int32x4_t acc[2 * CH];
  for (int i = 0; i < 2 * CH; ++i) acc[i] = vdupq_n_s32(0);
  for (int j = 0; j < nk8; j += 8) {
    const int16x8_t ev = vld1q_s16(e + j);
    if (vmaxvq_u16(vreinterpretq_u16_s16(ev)) == 0) continue;
    const int16_t* vr = vt + static_cast<size_t>(j) * hd8 + d0;
    pv_key<0, CH>(vr, ev, acc);
    pv_key<1, CH>(vr + hd8, ev, acc);
    pv_key<2, CH>(vr + 2 * hd8, ev, acc);
    pv_key<3, CH>(vr + 3 * hd8, ev, acc);
    pv_key<4, CH>(vr + 4 * hd8, ev, acc);
    pv_key<5, CH>(vr + 5 * hd8, ev, acc);
    pv_key<6, CH>(vr + 6 * hd8, ev, acc);
    pv_key<7, CH>(vr + 7 * hd8, ev, acc);
  }
  for (int i = 0; i < 2 * CH; ++i) {
    int64_t* dst = acc64 + d0 + 4 * i;
    vst1q_s64(dst, vaddw_s32(vld1q_s64(dst), vget_low_s32(acc[i])));
    vst1q_s64(dst + 2, vaddw_high_s32(vld1q_s64(dst + 2), acc[i]));
  }
}

void pv_tile(const int16_t* e, int nk8, const int16_t* vt, int hd8, int64_t* acc64) {
  int d0 = 0;
  for (; d0 + 32 <= hd8; d0 += 32) pv_chunk<4>(e, nk8, vt, hd8, d0, acc64);
  switch ((hd8 - d0) / 8) {
    case 3:
      pv_chunk<3>(e, nk8, vt, hd8, d0, acc64);
      break;
    case 2:
      pv_chunk<2>(e, nk8, vt, hd8, d0, acc64);
      break;
    case 1:
      pv_chunk<1>(e, nk8, vt, hd8, d0, acc64);
      break;
    default:
      break;
  }
}

// V tile: keys [j0, j0 + n) as int16 rows of hd8 (zero padded), zero rows up to a multiple of 8.
void pack_v_neon(const int8_t* v, int ldv, int j0, int n, int hd, void* tile) {
  int16_t* vt = static_cast<int16_t*>(tile);
  const int hd8 = round_up(hd, 8), nk8 = round_up(n, 8);
  for (int j = 0; j < n; ++j) {
    const int8_t* src = v + static_cast<size_t>(j0 + j) * ldv;
    int16_t* dst = vt + static_cast<size_t>(j) * hd8;
    int i = 0;
    for (; i + 8 <= hd; i += 8) vst1q_s16(dst + i, vmovl_s8(vld1_s8(src + i)));
    for (; i < hd; ++i) dst[i] = src[i];
    for (; i < hd8; ++i) dst[i] = 0;
  }
  std::memset(vt + static_cast<size_t>(n) * hd8, 0,
              sizeof(int16_t) * static_cast<size_t>(nk8 - n) * hd8);
}

void pv_neon(const int16_t* e, int n, const void* tile, int hd, int64_t* acc64) {
  pv_tile(e, round_up(n, 8), static_cast<const int16_t*>(tile), round_up(hd, 8), acc64);
}

// ---------------------------------------------------------------------------------------------
// neon score ops (int16 rows of hd8)
// ---------------------------------------------------------------------------------------------

template <class T>
void pack_k_neon(const void* kv, int ldk, int j0, int n, int hd, void* tile) {
  const T* k = static_cast<const T*>(kv);
  int16_t* kt = static_cast<int16_t*>(tile);
  const int hd8 = round_up(hd, 8);
  for (int j = 0; j < n; ++j) {
    const T* src = k + static_cast<size_t>(j0 + j) * ldk;
    int16_t* dst = kt + static_cast<size_t>(j) * hd8;
    int i = 0;
    if constexpr (sizeof(T) == 1) {
      for (; i + 8 <= hd; i += 8) vst1q_s16(dst + i, vmovl_s8(vld1_s8(src + i)));
    } else {
      for (; i + 8 <= hd; i += 8) vst1q_s16(dst + i, vld1q_s16(src + i));
    }
    for (; i < hd; ++i) dst[i] = src[i];
    for (; i < hd8; ++i) dst[i] = 0;
  }
  const int nk4 = round_up(n, 4);
  std::memset(kt + static_cast<size_t>(n) * hd8, 0,
              sizeof(int16_t) * static_cast<size_t>(nk4 - n) * hd8);
}

template <class T>
void pack_q_neon(const void* qv, int hd, void* qbuf) {
  const T* q = static_cast<const T*>(qv);
  int16_t* dst = static_cast<int16_t*>(qbuf);
  const int hd8 = round_up(hd, 8);
  for (int i = 0; i < hd; ++i) dst[i] = q[i];
  for (int i = hd; i < hd8; ++i) dst[i] = 0;
}

VEDET_KERNEL_NOSCHED void scores_neon(const void* qbuf, const void* tile, int nk4, int hd,
                                      int32_t* scores) {
  const int16_t* q = static_cast<const int16_t*>(qbuf);
  const int16_t* kt = static_cast<const int16_t*>(tile);
  const int hd8 = round_up(hd, 8);
  for (int j = 0; j < nk4; j += 4) {
    const int16_t* k0 = kt + static_cast<size_t>(j) * hd8;
    int32x4_t a0 = vdupq_n_s32(0), a1 = a0, a2 = a0, a3 = a0;
    for (int i = 0; i < hd8; i += 8) {
      const int16x8_t qv = vld1q_s16(q + i);
      const int16x8_t x0 = vld1q_s16(k0 + i), x1 = vld1q_s16(k0 + hd8 + i);
      const int16x8_t x2 = vld1q_s16(k0 + 2 * hd8 + i), x3 = vld1q_s16(k0 + 3 * hd8 + i);
      a0 = vmlal_high_s16(vmlal_s16(a0, vget_low_s16(x0), vget_low_s16(qv)), x0, qv);
      a1 = vmlal_high_s16(vmlal_s16(a1, vget_low_s16(x1), vget_low_s16(qv)), x1, qv);
      a2 = vmlal_high_s16(vmlal_s16(a2, vget_low_s16(x2), vget_low_s16(qv)), x2, qv);
      a3 = vmlal_high_s16(vmlal_s16(a3, vget_low_s16(x3), vget_low_s16(qv)), x3, qv);
    }
    vst1q_s32(scores + j, vpaddq_s32(vpaddq_s32(a0, a1), vpaddq_s32(a2, a3)));
  }
}

int32_t max_of(const int32_t* s, int n, int32_t m) {
  int j = 0;
  if (n >= 4) {
    int32x4_t mv = vdupq_n_s32(m);
    for (; j + 4 <= n; j += 4) mv = vmaxq_s32(mv, vld1q_s32(s + j));
    m = vmaxvq_s32(mv);
  }
  for (; j < n; ++j) m = s[j] > m ? s[j] : m;
  return m;
}

struct RowState {
  int32_t max;
  int32_t pad;
  int64_t sum;
};

}  // namespace

void softmax_exp2_neon(const uint32_t* u, int n, int32_t prob_one, int32_t* e) {
  quant::SoftmaxParams p;
  p.prob_one = prob_one;
  const ExpCtx c = make_exp_ctx(0, p);
  uint32_t ub[8];
  int32_t eb[8];
  for (int j = 0; j < n; j += 8) {
    const int cnt = n - j < 8 ? n - j : 8;
    for (int i = 0; i < 8; ++i) ub[i] = i < cnt ? u[j + i] : 0;
    uint32x4_t xa, xb;
    exp2p_8(vld1q_u32(ub), vld1q_u32(ub + 4), c, &xa, &xb);
    vst1q_s32(eb, vreinterpretq_s32_u32(xa));
    vst1q_s32(eb + 4, vreinterpretq_s32_u32(xb));
    for (int i = 0; i < cnt; ++i) e[j + i] = eb[i];
  }
}

int64_t softmax_exp_row_neon(const int32_t* scores, int n, int32_t row_max,
                             const quant::SoftmaxParams& p, int16_t* e) {
  const ExpCtx c = make_exp_ctx(row_max, p);
  int64_t sum = 0;
  for (int j = 0; j < n; j += 8) {
    const int cnt = n - j < 8 ? n - j : 8;
    int32_t s[8] = {row_max, row_max, row_max, row_max, row_max, row_max, row_max, row_max};
    std::memcpy(s, scores + j, sizeof(int32_t) * static_cast<size_t>(cnt));
    uint32x4_t xa, xb;
    exp8(vld1q_s32(s), vld1q_s32(s + 4), c, &xa, &xb);
    uint32_t x[8];
    vst1q_u32(x, xa);
    vst1q_u32(x + 4, xb);
    for (int i = 0; i < cnt; ++i) {
      e[j + i] = int16_t(x[i]);
      sum += x[i];
    }
  }
  return sum;
}

void attention_driver(const void* q, size_t q_row_bytes, int rows, const void* k, int ldk,
                      const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                      int16_t* out, int ldo, void* scratch, const AttentionOps& ops) {
  constexpr int kTile = kAttentionKeyTile;
  static_assert(kTile % 8 == 0 && kTile <= kAttentionMaxKeyTile, "int32 partial sums of P*V");
  const int hd8 = round_up(hd, 8), hd16 = round_up(hd, 16);
  const int r_alloc = rows < 1 ? 1 : rows;
  char* base = static_cast<char*>(scratch);
  int64_t* acc64 = reinterpret_cast<int64_t*>(base);
  base += sizeof(int64_t) * static_cast<size_t>(hd16) * r_alloc;
  int32_t* scores = reinterpret_cast<int32_t*>(base);
  base += sizeof(int32_t) * static_cast<size_t>(kTile) * r_alloc;
  RowState* state = reinterpret_cast<RowState*>(base);
  base += 64 * static_cast<size_t>(r_alloc);
  void* ktile = base;
  base += 4 * static_cast<size_t>(hd16) * kTile;
  void* vtile = base;

  const char* qb = static_cast<const char*>(q);
  alignas(16) unsigned char qbuf[2 * kMaxHeadDim];  // pack_q: at most hd8 int16
  alignas(16) int16_t e[kTile];  // kTile: a multiple of 16
  const int ntiles = (tokens + kTile - 1) / kTile;
  const ExpCtx exp_base = make_exp_ctx(0, p.softmax);

  for (int r = 0; r < rows; ++r) {
    state[r].max = INT32_MIN;
    state[r].sum = 0;
    std::memset(acc64 + static_cast<size_t>(r) * hd16, 0,
                sizeof(int64_t) * static_cast<size_t>(hd8));
  }
  // One pass over the tiles, in order (quant/softmax.h): per tile pack K and V once; per row
  // the scores, the running maximum (the earlier tiles' sums rescaled when it grows), e_j,
  // their sum and sum_j e_j v_j.
  for (int t = 0; t < ntiles; ++t) {
    const int j0 = t * kTile;
    const int n = tokens - j0 < kTile ? tokens - j0 : kTile;
    const int nk4 = round_up(n, 4), nk16 = round_up(n, 16);
    ops.pack_k(k, ldk, j0, n, hd, ktile);
    ops.pack_v(v, ldv, j0, n, hd, vtile);
    for (int r = 0; r < rows; ++r) {
      ops.pack_q(qb + static_cast<size_t>(r) * q_row_bytes, hd, qbuf);
      ops.scores(qbuf, ktile, nk4, hd, scores);
      int64_t* acc = acc64 + static_cast<size_t>(r) * hd16;
      quant::softmax_take_tile_max(max_of(scores, n, state[r].max), p.softmax, &state[r].max,
                                   &state[r].sum, acc, hd);
      ExpCtx c = exp_base;  // the row's maximum into the constants made once per call
      c.row_max = vdupq_n_s32(state[r].max);
      exp_block(scores, nk4, c, e);
      for (int j = n; j < nk16; ++j) e[j] = 0;
      state[r].sum += sum_e(e, nk16);
      ops.pv(e, n, vtile, hd, acc);
    }
  }

  for (int r = 0; r < rows; ++r) {
    const quant::QuantMultiplier m = quant::softmax_output_multiplier(state[r].sum, p.out_base);
    const int64_t* a = acc64 + static_cast<size_t>(r) * hd16;
    int16_t* o = out + static_cast<size_t>(r) * ldo;
    for (int i = 0; i < hd; ++i)
      o[i] = static_cast<int16_t>(quant::clamp_i64(
          int64_t(quant::requantize_i64(a[i], m)) + p.out_zero_point, -32768, 32767));
  }
}

namespace {
const AttentionOps kOpsS8 = {pack_k_neon<int8_t>, pack_q_neon<int8_t>, scores_neon, pack_v_neon,
                             pv_neon};
const AttentionOps kOpsS16 = {pack_k_neon<int16_t>, pack_q_neon<int16_t>, scores_neon, pack_v_neon,
                              pv_neon};
}  // namespace

}  // namespace arm_detail

void attention_s8_neon(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* scratch) {
  if (hd > arm_detail::kMaxHeadDim) {  // beyond the documented range: the reference
    attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
    return;
  }
  arm_detail::attention_driver(q, static_cast<size_t>(ldq), rows, k, ldk, v, ldv, tokens, hd, p,
                               out, ldo, scratch, arm_detail::kOpsS8);
}

void attention_s16_neon(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* scratch) {
  if (hd > arm_detail::kMaxHeadDim) {
    attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
    return;
  }
  arm_detail::attention_driver(q, sizeof(int16_t) * static_cast<size_t>(ldq), rows, k, ldk, v, ldv,
                               tokens, hd, p, out, ldo, scratch, arm_detail::kOpsS16);
}

}  // namespace kernels
}  // namespace vedet
