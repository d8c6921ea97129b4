// armv8.0 Advanced SIMD GEMMs over the canonical packing (gemm.h), bit-exact with
// gemm_scalar.cc.
//
// s8 x s8: one packed row of a block (k-group kg: 16 lanes x 4 bytes) is four 16-byte vectors;
// the 4 activation bytes of kg are broadcast to all four 32-bit lanes. smull multiplies the
// low halves (output lanes 4v, 4v+1, 4 bytes each), smlal adds the same positions of group
// kg + 1: |a w + a' w'| <= 2 * 128 * 127 = 32512 fits int16 because the weights lie in
// [-127, 127] (the packing's precondition). sadalp folds pairs into int32, a final addp per
// pair of vectors leaves one int32 per output channel. Per pair of k-groups, 16 channels and
// one row: 8 smull + 8 smlal + 8 sadalp (128 MACs); two rows share the 8 weight loads.
//
// s16 x s8: each 16-byte weight vector (4 lanes x 4 bytes) is transposed by one tbl to
// [j][lane] order and sign-extended (sxtl, sxtl2) to int16, then smlal by element multiplies it
// with the activation a[4 kg + j] (lane form, no broadcast): one int32 lane per output channel.
// |a w| <= 32768 * 127, so 512 products (128 k-groups, 512 k values) fit an int32 lane; the
// partial sums are then added into int64. Four rows share the transposed weights.
//
// s16 x s16 (int16 weights, |w| <= kWeight16Max = 2047): one packed pair kp of a block is 16
// lanes x 2 int16; two ld2 deinterleave it into [j][lane 0..7] and [j][lane 8..15], and smlal
// by element multiplies them with a[2 kp + j] exactly as above (one int32 lane per output
// channel, no transposition or sign extension needed). |a w| <= 32768 * 2047 < 2^26, so an int32
// lane holds 32 products exactly (32 * 32768 * 2047 = 2146435072 <= 2^31 - 1): every 16 pairs
// (32 k values) the partial sums are added into int64. Four rows share the weight loads; the
// requantisation is the s16 x s8 one (requantize_i64 per 64-bit lane).
#include <arm_neon.h>

#include <algorithm>
#include <cstring>

#include "kernels_arm.h"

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

using arm_detail::DualBlock;
using arm_detail::RequantBlock;

namespace {

// ---------------------------------------------------------------------------------------------
// s8 x s8 micro-kernel: R rows (R = 1, 2) x one 16-channel block -> out[R][16] int32.
// ---------------------------------------------------------------------------------------------

inline int8x16_t bcast4(int8x8_t a8, int half) {
  const int32x2_t v = vreinterpret_s32_s8(a8);
  return vreinterpretq_s8_s32(half == 0 ? vdupq_lane_s32(v, 0) : vdupq_lane_s32(v, 1));
}

template <int R>
inline void pair_step(const int8_t* w0, const int8_t* w1, const int8x16_t (&a0)[R],
                      const int8x16_t (&a1)[R], int32x4_t (&acc)[R][8]) {
  for (int v = 0; v < 4; ++v) {
    const int8x16_t x0 = vld1q_s8(w0 + 16 * v);
    const int8x16_t x1 = vld1q_s8(w1 + 16 * v);
    for (int r = 0; r < R; ++r) {
      int16x8_t lo = vmull_s8(vget_low_s8(x0), vget_low_s8(a0[r]));
      lo = vmlal_s8(lo, vget_low_s8(x1), vget_low_s8(a1[r]));
      acc[r][2 * v] = vpadalq_s16(acc[r][2 * v], lo);
      int16x8_t hi = vmull_high_s8(x0, a0[r]);
      hi = vmlal_high_s8(hi, x1, a1[r]);
      acc[r][2 * v + 1] = vpadalq_s16(acc[r][2 * v + 1], hi);
    }
  }
}

template <int R>
inline void single_step(const int8_t* w0, const int8x16_t (&a0)[R], int32x4_t (&acc)[R][8]) {
  for (int v = 0; v < 4; ++v) {
    const int8x16_t x0 = vld1q_s8(w0 + 16 * v);
    for (int r = 0; r < R; ++r) {
      acc[r][2 * v] = vpadalq_s16(acc[r][2 * v], vmull_s8(vget_low_s8(x0), vget_low_s8(a0[r])));
      acc[r][2 * v + 1] = vpadalq_s16(acc[r][2 * v + 1], vmull_high_s8(x0, a0[r]));
    }
  }
}

template <int R>
VEDET_KERNEL_NOSCHED void block_s8_neon(const int8_t* const* rows, int k, const int8_t* wb,
                                        int32_t* out) {
  int32x4_t acc[R][8];
  for (int r = 0; r < R; ++r)
    for (int i = 0; i < 8; ++i) acc[r][i] = vdupq_n_s32(0);
  const int kgroups = packed_k(k) / kPackK;
  int kg = 0;
  for (; (kg + 2) * kPackK <= k; kg += 2) {
    int8x16_t a0[R], a1[R];
    for (int r = 0; r < R; ++r) {
      const int8x8_t a8 = vld1_s8(rows[r] + kg * kPackK);
      a0[r] = bcast4(a8, 0);
      a1[r] = bcast4(a8, 1);
    }
    pair_step<R>(wb + kg * 64, wb + (kg + 1) * 64, a0, a1, acc);
  }
  const int rem = kgroups - kg;  // 0, 1 or 2 groups, the last one possibly partial
  if (rem > 0) {
    int8x16_t a0[R], a1[R];
    for (int r = 0; r < R; ++r) {
      int8_t buf[8] = {0, 0, 0, 0, 0, 0, 0, 0};
      std::memcpy(buf, rows[r] + kg * kPackK, static_cast<size_t>(k - kg * kPackK));
      const int8x8_t a8 = vld1_s8(buf);
      a0[r] = bcast4(a8, 0);
      a1[r] = bcast4(a8, 1);
    }
    if (rem == 2) {
      pair_step<R>(wb + kg * 64, wb + (kg + 1) * 64, a0, a1, acc);
    } else {
      single_step<R>(wb + kg * 64, a0, acc);
    }
  }
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < 4; ++v)
      vst1q_s32(out + 16 * r + 4 * v, vpaddq_s32(acc[r][2 * v], acc[r][2 * v + 1]));
}

// Rows in pairs, blocks of 16 channels outer (the block's weights stay in L1 across rows).
template <class Store>
void gemm_s8_driver(const int8_t* a, int m, int k, int lda, const int8_t* w, int n, Store& st) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int nn = n - o0 < kPackN ? n - o0 : kPackN;
    const int8_t* wb = w + static_cast<size_t>(o0 / kPackN) * block_bytes;
    st.prepare(o0, nn);
    int32_t acc[2 * 16];
    int r = 0;
    for (; r + 2 <= m; r += 2) {
      const int8_t* rows[2] = {a + static_cast<size_t>(r) * lda,
                               a + static_cast<size_t>(r + 1) * lda};
      block_s8_neon<2>(rows, k, wb, acc);
      st.store(r, acc, o0, nn);
      st.store(r + 1, acc + 16, o0, nn);
    }
    if (r < m) {
      const int8_t* rows[1] = {a + static_cast<size_t>(r) * lda};
      block_s8_neon<1>(rows, k, wb, acc);
      st.store(r, acc, o0, nn);
    }
  }
}

struct StoreS32 {
  int32_t* c;
  int ldc;
  void prepare(int, int) {}
  void store(int r, const int32_t* acc, int o0, int nn) {
    std::memcpy(c + static_cast<size_t>(r) * ldc + o0, acc,
                sizeof(int32_t) * static_cast<size_t>(nn));
  }
};

template <class Out>
struct StoreRequant {
  const RequantParams& p;
  Out* c;
  int ldc;
  RequantBlock blk;
  StoreRequant(const RequantParams& pp, Out* cc, int l) : p(pp), c(cc), ldc(l), blk() {}
  void prepare(int o0, int nn) { arm_detail::prepare_requant_block(p, o0, nn, &blk); }
  void store(int r, const int32_t* acc, int o0, int nn) {
    Out* dst = c + static_cast<size_t>(r) * ldc + o0;
    if constexpr (sizeof(Out) == 1) {
      arm_detail::store_requant_s8(blk, acc, dst, nn);
    } else {
      arm_detail::store_requant_s16(blk, acc, dst, nn);
    }
  }
};

template <class Out>
void gemm_dual_neon(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                    const int8_t* w, int n, const DualRequantParams& p, Out* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  DualBlock blk;
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int nn = n - o0 < kPackN ? n - o0 : kPackN;
    const int8_t* wb = w + static_cast<size_t>(o0 / kPackN) * block_bytes;
    arm_detail::prepare_dual_block(p, o0, nn, &blk);
    int32_t acc[2 * 16];
    for (int r = 0; r < m; ++r) {
      const int8_t* rows[2] = {a + static_cast<size_t>(r) * lda, b + static_cast<size_t>(r) * ldb};
      block_s8_neon<2>(rows, k, wb, acc);
      Out* dst = c + static_cast<size_t>(r) * ldc + o0;
      if constexpr (sizeof(Out) == 1) {
        arm_detail::store_dual_s8(blk, acc, acc + 16, dst, nn);
      } else {
        arm_detail::store_dual_s16(blk, acc, acc + 16, dst, nn);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// s16 x s8: R rows (1..4) x one 16-channel block -> int64 accumulators out[R][16].
// ---------------------------------------------------------------------------------------------

constexpr int kS16ChunkGroups = 128;  // 512 products of |.| <= 32768 * 127 per int32 lane

template <int G, int R>
inline void s16_group(const int8_t* wg, const int16x8_t (&a)[R], uint8x16_t tr,
                      int32x4_t (&acc)[R][4]) {
  for (int v = 0; v < 4; ++v) {
    const int8x16_t t = vqtbl1q_s8(vld1q_s8(wg + 16 * v), tr);  // [j][lane 4v..4v+3]
    const int16x8_t w01 = vmovl_s8(vget_low_s8(t));             // j = 0, 1
    const int16x8_t w23 = vmovl_high_s8(t);                     // j = 2, 3
    for (int r = 0; r < R; ++r) {
      int32x4_t x = acc[r][v];
      x = vmlal_laneq_s16(x, vget_low_s16(w01), a[r], 4 * G + 0);
      x = vmlal_high_laneq_s16(x, w01, a[r], 4 * G + 1);
      x = vmlal_laneq_s16(x, vget_low_s16(w23), a[r], 4 * G + 2);
      x = vmlal_high_laneq_s16(x, w23, a[r], 4 * G + 3);
      acc[r][v] = x;
    }
  }
}

template <int R>
VEDET_KERNEL_NOSCHED void block_s16_neon(const int16_t* const* rows, int k, const int8_t* wb,
                                         int64_t* out) {
  static const uint8_t kTranspose[16] = {0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15};
  const uint8x16_t tr = vld1q_u8(kTranspose);
  int64x2_t acc64[R][8];
  for (int r = 0; r < R; ++r)
    for (int i = 0; i < 8; ++i) acc64[r][i] = vdupq_n_s64(0);
  const int kgroups = packed_k(k) / kPackK;
  for (int c0 = 0; c0 < kgroups; c0 += kS16ChunkGroups) {
    const int c1 = kgroups - c0 < kS16ChunkGroups ? kgroups : c0 + kS16ChunkGroups;
    int32x4_t acc[R][4];
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < 4; ++v) acc[r][v] = vdupq_n_s32(0);
    int kg = c0;
    for (; kg + 2 <= c1 && (kg + 2) * kPackK <= k; kg += 2) {
      int16x8_t a[R];
      for (int r = 0; r < R; ++r) a[r] = vld1q_s16(rows[r] + kg * kPackK);
      s16_group<0, R>(wb + kg * 64, a, tr, acc);
      s16_group<1, R>(wb + (kg + 1) * 64, a, tr, acc);
    }
    if (kg < c1) {  // the last one or two groups of k, with zero-padded activations
      const int ng = c1 - kg;
      int16x8_t a[R];
      for (int r = 0; r < R; ++r) {
        int16_t buf[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        std::memcpy(buf, rows[r] + kg * kPackK,
                    sizeof(int16_t) * static_cast<size_t>(k - kg * kPackK));
        a[r] = vld1q_s16(buf);
      }
      s16_group<0, R>(wb + kg * 64, a, tr, acc);
      if (ng == 2) s16_group<1, R>(wb + (kg + 1) * 64, a, tr, acc);
    }
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < 4; ++v) {
        acc64[r][2 * v] = vaddw_s32(acc64[r][2 * v], vget_low_s32(acc[r][v]));
        acc64[r][2 * v + 1] = vaddw_high_s32(acc64[r][2 * v + 1], acc[r][v]);
      }
  }
  for (int r = 0; r < R; ++r)
    for (int i = 0; i < 8; ++i) vst1q_s64(out + 16 * r + 2 * i, acc64[r][i]);
}

// ---------------------------------------------------------------------------------------------
// s16 x s16: R rows (1..4) x one 16-channel block of int16 weights -> int64 out[R][16].
// ---------------------------------------------------------------------------------------------

constexpr int kW16ChunkPairs = 16;  // 32 products of |.| <= 32768 * 2047 per int32 lane
static_assert(int64_t(kPackK16) * kW16ChunkPairs * 32768 * kWeight16Max <= INT32_MAX,
              "the int32 partial sums of one chunk must be exact");

// Pair kp (weights wp: 16 lanes x 2) times activations a[r][2P], a[r][2P + 1]. One half
// block (8 lanes) at a time through every row, so that only two weight vectors are live beside
// the 4R accumulators and the R activation vectors (which smlal by element needs in v0-v15).
template <int P, int R>
inline void w16_pair(const int16_t* wp, const int16x8_t (&a)[R], int32x4_t (&acc)[R][4]) {
  for (int h = 0; h < 2; ++h) {
    const int16x8x2_t w = vld2q_s16(wp + 16 * h);  // val[j]: W[8h + lane][2 kp + j], lanes 0..7
    for (int r = 0; r < R; ++r) {
      int32x4_t x = acc[r][2 * h], y = acc[r][2 * h + 1];
      x = vmlal_laneq_s16(x, vget_low_s16(w.val[0]), a[r], 2 * P);
      x = vmlal_laneq_s16(x, vget_low_s16(w.val[1]), a[r], 2 * P + 1);
      y = vmlal_high_laneq_s16(y, w.val[0], a[r], 2 * P);
      y = vmlal_high_laneq_s16(y, w.val[1], a[r], 2 * P + 1);
      acc[r][2 * h] = x;
      acc[r][2 * h + 1] = y;
    }
  }
}

template <int R>
VEDET_KERNEL_NOSCHED void block_s16w16_neon(const int16_t* const* rows, int k, const int16_t* wb,
                                            int64_t* out) {
  constexpr int kPairElems = kPackN * kPackK16;  // 32 int16 per pair of a block
  int64x2_t acc64[R][8];
  for (int r = 0; r < R; ++r)
    for (int i = 0; i < 8; ++i) acc64[r][i] = vdupq_n_s64(0);
  const int kpairs = packed_k16(k) / kPackK16;
  for (int c0 = 0; c0 < kpairs; c0 += kW16ChunkPairs) {
    const int c1 = kpairs - c0 < kW16ChunkPairs ? kpairs : c0 + kW16ChunkPairs;
    int32x4_t acc[R][4];
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < 4; ++v) acc[r][v] = vdupq_n_s32(0);
    int kp = c0;
    for (; kp + 4 <= c1 && (kp + 4) * kPackK16 <= k; kp += 4) {
      int16x8_t a[R];
      for (int r = 0; r < R; ++r) a[r] = vld1q_s16(rows[r] + kp * kPackK16);
      const int16_t* wp = wb + static_cast<size_t>(kp) * kPairElems;
      w16_pair<0, R>(wp, a, acc);
      w16_pair<1, R>(wp + kPairElems, a, acc);
      w16_pair<2, R>(wp + 2 * kPairElems, a, acc);
      w16_pair<3, R>(wp + 3 * kPairElems, a, acc);
    }
    if (kp < c1) {  // the last 1..4 pairs of the chunk, with zero-padded activations
      const int np = c1 - kp;
      const int na = std::min(k - kp * kPackK16, np * kPackK16);
      int16x8_t a[R];
      for (int r = 0; r < R; ++r) {
        int16_t buf[8] = {0, 0, 0, 0, 0, 0, 0, 0};
        std::memcpy(buf, rows[r] + kp * kPackK16, sizeof(int16_t) * static_cast<size_t>(na));
        a[r] = vld1q_s16(buf);
      }
      const int16_t* wp = wb + static_cast<size_t>(kp) * kPairElems;
      w16_pair<0, R>(wp, a, acc);
      if (np > 1) w16_pair<1, R>(wp + kPairElems, a, acc);
      if (np > 2) w16_pair<2, R>(wp + 2 * kPairElems, a, acc);
      if (np > 3) w16_pair<3, R>(wp + 3 * kPairElems, a, acc);
    }
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < 4; ++v) {
        acc64[r][2 * v] = vaddw_s32(acc64[r][2 * v], vget_low_s32(acc[r][v]));
        acc64[r][2 * v + 1] = vaddw_high_s32(acc64[r][2 * v + 1], acc[r][v]);
      }
  }
  for (int r = 0; r < R; ++r)
    for (int i = 0; i < 8; ++i) vst1q_s64(out + 16 * r + 2 * i, acc64[r][i]);
}

// The int16-activation micro-kernels by weight type.
template <int R>
inline void block_s16_any(const int16_t* const* rows, int k, const int8_t* wb, int64_t* out) {
  block_s16_neon<R>(rows, k, wb, out);
}
template <int R>
inline void block_s16_any(const int16_t* const* rows, int k, const int16_t* wb, int64_t* out) {
  block_s16w16_neon<R>(rows, k, wb, out);
}

// requantize_i64 per 64-bit lane, exact (requant.h): for n <= 30 the product of the saturated
// accumulator (any accumulator outside int32 saturates, as the scale is >= 1); for n >= 31
// acc = hi 2^31 + lo and (hi M + ((lo M + 2^(n-1)) >> 31)) >> (n - 31) (nested floors).
struct S16Block {
  int64_t bias[16];
  int32_t mult[16];
  int64_t neg_n[16];    // -n          (n <= 30: srshl)
  int64_t rnd[16];      // 2^(n-1)     (n >= 31)
  int64_t neg_n31[16];  // -(n - 31)   (n >= 31: sshl, arithmetic)
  int64_t use_split[16];
  bool any_small, any_large;
  int32_t zp, lo, hi;
};

void prepare_s16_block(const RequantParams& p, int o0, int nn, S16Block* b) {
  b->any_small = b->any_large = false;
  for (int i = 0; i < 16; ++i) {
    const bool valid = i < nn;
    const int n = valid ? p.multiplier[o0 + i].right_shift() : 62;
    b->bias[i] = valid ? p.bias[o0 + i] : 0;
    b->mult[i] = valid ? p.multiplier[o0 + i].multiplier() : 0;
    b->neg_n[i] = -int64_t(n);
    b->rnd[i] = int64_t(1) << (n - 1);
    b->neg_n31[i] = n >= 31 ? -int64_t(n - 31) : 0;
    b->use_split[i] = n >= 31 ? -1 : 0;
    if (valid) (n >= 31 ? b->any_large : b->any_small) = true;
  }
  b->zp = p.out_zero_point;
  b->lo = p.out_min;
  b->hi = p.out_max;
}

// Channels 2i, 2i + 1: requantize_i64(acc + bias) saturated to int32.
inline int32x2_t requant_i64_pair(const S16Block& b, const int64_t* acc, int i) {
  const int64x2_t x = vaddq_s64(vld1q_s64(acc + 2 * i), vld1q_s64(b.bias + 2 * i));
  const int32x2_t m = vld1_s32(b.mult + 2 * i);
  int64x2_t r;
  int64x2_t ra = vdupq_n_s64(0), rb = vdupq_n_s64(0);
  if (b.any_small) {
    ra = vrshlq_s64(vmull_s32(vqmovn_s64(x), m), vld1q_s64(b.neg_n + 2 * i));
  }
  if (b.any_large) {
    const int32x2_t hi = vmovn_s64(vshrq_n_s64(x, 31));
    const int32x2_t lo = vmovn_s64(vandq_s64(x, vdupq_n_s64(0x7fffffff)));
    const int64x2_t low_part = vaddq_s64(vmull_s32(lo, m), vld1q_s64(b.rnd + 2 * i));
    const int64x2_t sum = vaddq_s64(vmull_s32(hi, m), vshrq_n_s64(low_part, 31));
    rb = vshlq_s64(sum, vld1q_s64(b.neg_n31 + 2 * i));
  }
  if (b.any_small && b.any_large) {
    r = vbslq_s64(vreinterpretq_u64_s64(vld1q_s64(b.use_split + 2 * i)), rb, ra);
  } else {
    r = b.any_large ? rb : ra;
  }
  return vqmovn_s64(r);
}

template <class Out>
void store_s16_block(const S16Block& b, const int64_t* acc, Out* c, int nn) {
  const int32x4_t zp = vdupq_n_s32(b.zp), lo = vdupq_n_s32(b.lo), hi = vdupq_n_s32(b.hi);
  int32x4_t y[4];
  for (int v = 0; v < 4; ++v) {
    int32x4_t q =
        vcombine_s32(requant_i64_pair(b, acc, 2 * v), requant_i64_pair(b, acc, 2 * v + 1));
    // clamp(q + zp, lo, hi) with q, zp, lo, hi int32: the saturating add changes nothing.
    q = vqaddq_s32(q, zp);
    y[v] = vminq_s32(vmaxq_s32(q, lo), hi);
  }
  const int16x8_t h0 = vmovn_high_s32(vmovn_s32(y[0]), y[1]);
  const int16x8_t h1 = vmovn_high_s32(vmovn_s32(y[2]), y[3]);
  Out tmp[16];
  if constexpr (sizeof(Out) == 1) {
    vst1q_s8(tmp, vmovn_high_s16(vmovn_s16(h0), h1));
  } else {
    vst1q_s16(tmp, h0);
    vst1q_s16(tmp + 8, h1);
  }
  std::memcpy(c, tmp, sizeof(Out) * static_cast<size_t>(nn));
}

// Rows in fours, blocks of 16 channels outer; W: int8_t (canonical packing) or int16_t (the
// int16 packing).
template <class W, class Store>
void gemm_s16_driver(const int16_t* a, int m, int k, int lda, const W* w, int n, Store& st) {
  const size_t block_elems =
      static_cast<size_t>(kPackN) * (sizeof(W) == 1 ? packed_k(k) : packed_k16(k));
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int nn = n - o0 < kPackN ? n - o0 : kPackN;
    const W* wb = w + static_cast<size_t>(o0 / kPackN) * block_elems;
    st.prepare(o0, nn);
    int64_t acc[4 * 16];
    int r = 0;
    for (; r + 4 <= m; r += 4) {
      const int16_t* rows[4];
      for (int i = 0; i < 4; ++i) rows[i] = a + static_cast<size_t>(r + i) * lda;
      block_s16_any<4>(rows, k, wb, acc);
      for (int i = 0; i < 4; ++i) st.store(r + i, acc + 16 * i, o0, nn);
    }
    const int rem = m - r;
    if (rem > 0) {
      const int16_t* rows[3];
      for (int i = 0; i < rem; ++i) rows[i] = a + static_cast<size_t>(r + i) * lda;
      if (rem == 3) block_s16_any<3>(rows, k, wb, acc);
      if (rem == 2) block_s16_any<2>(rows, k, wb, acc);
      if (rem == 1) block_s16_any<1>(rows, k, wb, acc);
      for (int i = 0; i < rem; ++i) st.store(r + i, acc + 16 * i, o0, nn);
    }
  }
}

struct StoreS64 {
  int64_t* c;
  int ldc;
  void prepare(int, int) {}
  void store(int r, const int64_t* acc, int o0, int nn) {
    std::memcpy(c + static_cast<size_t>(r) * ldc + o0, acc,
                sizeof(int64_t) * static_cast<size_t>(nn));
  }
};

template <class Out>
struct StoreS16Requant {
  const RequantParams& p;
  Out* c;
  int ldc;
  S16Block blk;
  StoreS16Requant(const RequantParams& pp, Out* cc, int l) : p(pp), c(cc), ldc(l), blk() {}
  void prepare(int o0, int nn) { prepare_s16_block(p, o0, nn, &blk); }
  void store(int r, const int64_t* acc, int o0, int nn) {
    store_s16_block(blk, acc, c + static_cast<size_t>(r) * ldc + o0, nn);
  }
};

}  // namespace

void gemm_s8s8_s32_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc) {
  StoreS32 st{c, ldc};
  gemm_s8_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s8s8_requant_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            const RequantParams& p, int8_t* c, int ldc) {
  StoreRequant<int8_t> st(p, c, ldc);
  gemm_s8_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s8s8_requant_s16_neon(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc) {
  StoreRequant<int16_t> st(p, c, ldc);
  gemm_s8_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_dual_s8s8_requant_neon(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                 const int8_t* packed_w, int n, const DualRequantParams& p,
                                 int8_t* c, int ldc) {
  gemm_dual_neon(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_dual_s8s8_requant_s16_neon(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc) {
  gemm_dual_neon(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                             const RequantParams& p, int8_t* c, int ldc) {
  StoreS16Requant<int8_t> st(p, c, ldc);
  gemm_s16_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s16s8_requant_s16_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                 int n, const RequantParams& p, int16_t* c, int ldc) {
  StoreS16Requant<int16_t> st(p, c, ldc);
  gemm_s16_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s16s16_requant_neon(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc) {
  StoreS16Requant<int8_t> st(p, c, ldc);
  gemm_s16_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s16s16_requant_s16_neon(const int16_t* a, int m, int k, int lda,
                                  const int16_t* packed_w, int n, const RequantParams& p,
                                  int16_t* c, int ldc) {
  StoreS16Requant<int16_t> st(p, c, ldc);
  gemm_s16_driver(a, m, k, lda, packed_w, n, st);
}

void gemm_s16s8_s64_neon(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                         int64_t* c, int ldc) {
  StoreS64 st{c, ldc};
  gemm_s16_driver(a, m, k, lda, packed_w, n, st);
}

}  // namespace kernels
}  // namespace vedet
