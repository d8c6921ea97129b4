// The dotprod backend's fused attention, bit-exact with attention_scalar.cc. The one pass over
// key tiles, softmax_exp and the output rounding are the shared driver's (attention_neon.cc);
// this file supplies:
//   * int8 scores (attention_s8): the key tile as int8 rows zero padded to hd8; per key,
//     hd8 / 16 sdot (plus one 64-bit sdot when hd8 is an odd multiple of 8), four keys reduced
//     by two addp.
//   * 13-bit int16 scores (attention_s16) by sdot on the operands split into bytes (below).
//   * P.V by sdot for both. e_j in [0, 32767] is split into bytes, e = 256 eh + el with
//     eh = e >> 8 in [0, 127] and el = e & 255; sdot is signed x signed, so el enters as
//     el - 128 (el ^ 0x80 read as int8) and the missing 128 sum_j v_j is added from the tile's
//     column sums:  sum_j e_j v_j = 256 sum_j eh_j v_j + sum_j (el_j - 128) v_j + 128 sum_j v_j.
//     Every term is exact in int32 over a tile of <= 256 keys (|256 * 127 * 128 * 256| < 2^31,
//     and the sum is the true sum_j e_j v_j, < 2^30), so the result equals the int16 smlal
//     product bit for bit. The V tile is packed in groups of 4 keys, vt[g][d][k] = v[4g + k][d]
//     (an sdot by element takes 4 keys x 4 dims per register), followed by 128 x the column sums
//     of each 16 keys (int32). Per 16 keys whose e_j are not all 0 (all-zero groups are skipped,
//     exactly: they add nothing, and their column sums are not added either) and 4 dims: 8 sdot
//     for 16 keys against neon's 16 smlal by element, with sdot's higher throughput.
#include <arm_neon.h>

#include <cstring>

#include "kernels_arm.h"

#define VEDET_DOTPROD __attribute__((target("arch=armv8.2-a+dotprod")))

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

namespace {

inline int round_up8(int x) { return (x + 7) / 8 * 8; }

void pack_k_s8(const void* kv, int ldk, int j0, int n, int hd, void* tile) {
  const int8_t* k = static_cast<const int8_t*>(kv);
  int8_t* kt = static_cast<int8_t*>(tile);
  const int hd8 = round_up8(hd);
  for (int j = 0; j < n; ++j) {
    const int8_t* src = k + static_cast<size_t>(j0 + j) * ldk;
    int8_t* dst = kt + static_cast<size_t>(j) * hd8;
    std::memcpy(dst, src, static_cast<size_t>(hd));
    std::memset(dst + hd, 0, static_cast<size_t>(hd8 - hd));
  }
  const int nk4 = (n + 3) / 4 * 4;
  std::memset(kt + static_cast<size_t>(n) * hd8, 0, static_cast<size_t>(nk4 - n) * hd8);
}

void pack_q_s8(const void* qv, int hd, void* qbuf) {
  int8_t* dst = static_cast<int8_t*>(qbuf);
  std::memcpy(dst, qv, static_cast<size_t>(hd));
  std::memset(dst + hd, 0, static_cast<size_t>(round_up8(hd) - hd));
}

VEDET_DOTPROD VEDET_KERNEL_NOSCHED void scores_s8_dotprod(const void* qbuf, const void* tile,
                                                          int nk4, int hd, int32_t* scores) {
  const int8_t* q = static_cast<const int8_t*>(qbuf);
  const int8_t* kt = static_cast<const int8_t*>(tile);
  const int hd8 = round_up8(hd);
  const int hd16 = hd8 / 16 * 16;
  const bool half = hd8 != hd16;
  for (int j = 0; j < nk4; j += 4) {
    const int8_t* k0 = kt + static_cast<size_t>(j) * hd8;
    int32x4_t a0 = vdupq_n_s32(0), a1 = a0, a2 = a0, a3 = a0;
    for (int i = 0; i < hd16; i += 16) {
      const int8x16_t qv = vld1q_s8(q + i);
      a0 = vdotq_s32(a0, vld1q_s8(k0 + i), qv);
      a1 = vdotq_s32(a1, vld1q_s8(k0 + hd8 + i), qv);
      a2 = vdotq_s32(a2, vld1q_s8(k0 + 2 * hd8 + i), qv);
      a3 = vdotq_s32(a3, vld1q_s8(k0 + 3 * hd8 + i), qv);
    }
    if (half) {
      const int8x8_t qv = vld1_s8(q + hd16);
      const int32x2_t z = vdup_n_s32(0);
      a0 = vaddq_s32(a0, vcombine_s32(vdot_s32(z, vld1_s8(k0 + hd16), qv), z));
      a1 = vaddq_s32(a1, vcombine_s32(vdot_s32(z, vld1_s8(k0 + hd8 + hd16), qv), z));
      a2 = vaddq_s32(a2, vcombine_s32(vdot_s32(z, vld1_s8(k0 + 2 * hd8 + hd16), qv), z));
      a3 = vaddq_s32(a3, vcombine_s32(vdot_s32(z, vld1_s8(k0 + 3 * hd8 + hd16), qv), z));
    }
    vst1q_s32(scores + j, vpaddq_s32(vpaddq_s32(a0, a1), vpaddq_s32(a2, a3)));
  }
}

// ---- 13-bit scores (attention_s16) by sdot ----
// |q|, |k| <= 4095 split as x = 64 xh + xl with xl = x & 63 in [0, 63] and xh = x >> 6 in
// [-64, 63], both int8:  q . k = 4096 (qh . kh) + 64 (qh . kl + ql . kh) + ql . kl,
// 4 hd byte products per key where neon's smlal does hd int16 ones, at sdot's throughput. The
// three dot products are summed in int32 with wrapping shifts and adds, so the result is the
// true score exactly (it fits int32: 128 * 4095^2 < 2^31) whatever the partial terms.
// Key rows: [kh (hd16 bytes) | kl (hd16 bytes)], zero padded; the query: [qh | ql].

inline int round_up16(int x) { return (x + 15) / 16 * 16; }

inline void split13(const int16_t* x, int n, int8_t* hi, int8_t* lo) {
  int i = 0;
  for (; i + 8 <= n; i += 8) {
    const int16x8_t v = vld1q_s16(x + i);
    vst1_s8(hi + i, vmovn_s16(vshrq_n_s16(v, 6)));
    vst1_s8(lo + i, vmovn_s16(vandq_s16(v, vdupq_n_s16(63))));
  }
  for (; i < n; ++i) {
    hi[i] = int8_t(x[i] >> 6);
    lo[i] = int8_t(x[i] & 63);
  }
}

void pack_k_s13(const void* kv, int ldk, int j0, int n, int hd, void* tile) {
  const int16_t* k = static_cast<const int16_t*>(kv);
  int8_t* kt = static_cast<int8_t*>(tile);
  const int hd16 = round_up16(hd), row = 2 * hd16;
  const int nk4 = (n + 3) / 4 * 4;
  std::memset(kt, 0, static_cast<size_t>(nk4) * row);
  for (int j = 0; j < n; ++j) {
    int8_t* dst = kt + static_cast<size_t>(j) * row;
    split13(k + static_cast<size_t>(j0 + j) * ldk, hd, dst, dst + hd16);
  }
}

void pack_q_s13(const void* qv, int hd, void* qbuf) {
  int8_t* dst = static_cast<int8_t*>(qbuf);
  const int hd16 = round_up16(hd);
  std::memset(dst, 0, static_cast<size_t>(2 * hd16));
  split13(static_cast<const int16_t*>(qv), hd, dst, dst + hd16);
}

VEDET_DOTPROD VEDET_KERNEL_NOSCHED void scores_s13_dotprod(const void* qbuf, const void* tile,
                                                           int nk4, int hd, int32_t* scores) {
  const int8_t* q = static_cast<const int8_t*>(qbuf);
  const int8_t* kt = static_cast<const int8_t*>(tile);
  const int hd16 = round_up16(hd), row = 2 * hd16;
  for (int j = 0; j < nk4; j += 4) {
    const int8_t* k0 = kt + static_cast<size_t>(j) * row;
    const int32x4_t z = vdupq_n_s32(0);
    int32x4_t h0 = z, h1 = z, h2 = z, h3 = z;  // qh . kh
    int32x4_t m0 = z, m1 = z, m2 = z, m3 = z;  // qh . kl + ql . kh
    int32x4_t l0 = z, l1 = z, l2 = z, l3 = z;  // ql . kl
    for (int i = 0; i < hd16; i += 16) {
      const int8x16_t qh = vld1q_s8(q + i), ql = vld1q_s8(q + hd16 + i);
      // Per key: its two rows, then the four products (llvm-mca's Cortex-A55 model runs this
      // order in 49 cycles per step, loads first and products grouped by kind in 54).
#define VEDET_S13_KEY(K)                                          \
      {                                                           \
        const int8x16_t kh = vld1q_s8(k0 + (K) * row + i);        \
        const int8x16_t kl = vld1q_s8(k0 + (K) * row + hd16 + i); \
        h##K = vdotq_s32(h##K, kh, qh);                           \
        m##K = vdotq_s32(vdotq_s32(m##K, kl, qh), kh, ql);        \
        l##K = vdotq_s32(l##K, kl, ql);                           \
      }
      VEDET_S13_KEY(0)
      VEDET_S13_KEY(1)
      VEDET_S13_KEY(2)
      VEDET_S13_KEY(3)
#undef VEDET_S13_KEY
    }
    const int32x4_t h = vpaddq_s32(vpaddq_s32(h0, h1), vpaddq_s32(h2, h3));
    const int32x4_t m = vpaddq_s32(vpaddq_s32(m0, m1), vpaddq_s32(m2, m3));
    const int32x4_t l = vpaddq_s32(vpaddq_s32(l0, l1), vpaddq_s32(l2, l3));
    vst1q_s32(scores + j, vaddq_s32(vaddq_s32(vshlq_n_s32(h, 12), vshlq_n_s32(m, 6)), l));
  }
}

// ---- P.V ----

// 4 keys (rows r[0..3], any of them the zero row) x 16 dims from d into 4 registers of
// 4 dims x 4 keys: out + 16 i holds dims d + 4 i .. d + 4 i + 3, each as 4 consecutive keys.
inline void transpose4x16(const int8_t* const (&r)[4], int d, int8_t* out) {
  const int8x16_t a = vld1q_s8(r[0] + d), b = vld1q_s8(r[1] + d);
  const int8x16_t c = vld1q_s8(r[2] + d), e = vld1q_s8(r[3] + d);
  const int16x8_t ab0 = vreinterpretq_s16_s8(vzip1q_s8(a, b)), ab1 = vreinterpretq_s16_s8(vzip2q_s8(a, b));
  const int16x8_t ce0 = vreinterpretq_s16_s8(vzip1q_s8(c, e)), ce1 = vreinterpretq_s16_s8(vzip2q_s8(c, e));
  vst1q_s8(out, vreinterpretq_s8_s16(vzip1q_s16(ab0, ce0)));
  vst1q_s8(out + 16, vreinterpretq_s8_s16(vzip2q_s16(ab0, ce0)));
  vst1q_s8(out + 32, vreinterpretq_s8_s16(vzip1q_s16(ab1, ce1)));
  vst1q_s8(out + 48, vreinterpretq_s8_s16(vzip2q_s16(ab1, ce1)));
}

// V tile [j0, j0 + n): nk16 / 4 groups of hd8 x 4 bytes (keys and dims past n and hd zero),
// then int32 cs[nk16 / 16][hd8] = 128 sum of the group's 16 keys per dim.
void pack_v_bytes(const int8_t* v, int ldv, int j0, int n, int hd, void* tile) {
  const int hd8 = round_up8(hd), hd16 = round_up16(hd), nk16 = round_up16(n);
  int8_t* vt = static_cast<int8_t*>(tile);
  alignas(16) int8_t pad[4][arm_detail::kMaxHeadDim + 16];  // rows whose tail (or whole) is read padded
  int32_t* cs = reinterpret_cast<int32_t*>(vt + static_cast<size_t>(nk16) * hd8);
  for (int g = 0; g < nk16 / 4; ++g) {
    const int8_t* r[4];
    for (int k = 0; k < 4; ++k) {
      const int key = 4 * g + k;
      if (key < n && hd == hd16) {
        r[k] = v + static_cast<size_t>(j0 + key) * ldv;
      } else {
        std::memset(pad[k], 0, static_cast<size_t>(hd16));
        if (key < n) std::memcpy(pad[k], v + static_cast<size_t>(j0 + key) * ldv, static_cast<size_t>(hd));
        r[k] = pad[k];
      }
    }
    int8_t* dst = vt + static_cast<size_t>(g) * hd8 * 4;
    int d = 0;
    for (; d + 16 <= hd8; d += 16) transpose4x16(r, d, dst + 4 * d);
    if (d < hd8) {  // hd8 = d + 8: the first two registers
      alignas(16) int8_t t[64];
      transpose4x16(r, d, t);
      std::memcpy(dst + 4 * d, t, 32);
    }
    if (g % 4 == 3) {  // the 16 keys of group g / 4 are packed: their column sums
      int32_t* c = cs + static_cast<size_t>(g / 4) * hd8;
      const int8_t* gb = vt + static_cast<size_t>(g - 3) * hd8 * 4;
      for (int dd = 0; dd < hd8; dd += 4) {
        int32x4_t s = vdupq_n_s32(0);
        for (int q = 0; q < 4; ++q) {  // sum of 4 keys per dim: pairwise widening adds
          const int8x16_t x = vld1q_s8(gb + static_cast<size_t>(q) * hd8 * 4 + 4 * dd);
          s = vpadalq_s16(s, vpaddlq_s8(x));
        }
        vst1q_s32(c + dd, vshlq_n_s32(s, 7));
      }
    }
  }
}

// acc64[d0, d0 + 4 ND) += sum_j e_j v_j over nk16 keys (the split above).
template <int ND>
VEDET_DOTPROD VEDET_KERNEL_NOSCHED __attribute__((noinline)) void pv_bytes_chunk(
    const int16_t* e, int nk16, const int8_t* vt, const int32_t* cs, int hd8, int d0,
    int64_t* acc64) {
  int32x4_t hi[ND], lo[ND];
  for (int i = 0; i < ND; ++i) hi[i] = lo[i] = vdupq_n_s32(0);
  const size_t gstride = static_cast<size_t>(hd8) * 4;
  for (int j = 0; j < nk16; j += 16) {
    const uint16x8_t e0 = vld1q_u16(reinterpret_cast<const uint16_t*>(e + j));
    const uint16x8_t e1 = vld1q_u16(reinterpret_cast<const uint16_t*>(e + j + 8));
    if (vmaxvq_u16(vorrq_u16(e0, e1)) == 0) continue;
    const int8x16_t eh = vreinterpretq_s8_u8(vshrn_high_n_u16(vshrn_n_u16(e0, 8), e1, 8));
    const int8x16_t el =
        vreinterpretq_s8_u8(veorq_u8(vmovn_high_u16(vmovn_u16(e0), e1), vdupq_n_u8(0x80)));
    const int32_t* c = cs + static_cast<size_t>(j / 16) * hd8 + d0;
    for (int i = 0; i < ND; ++i) lo[i] = vaddq_s32(lo[i], vld1q_s32(c + 4 * i));
    const int8_t* g = vt + static_cast<size_t>(j / 4) * gstride + 4 * d0;
#define VEDET_PV_GROUP(L)                                        \
    for (int i = 0; i < ND; ++i) {                               \
      const int8x16_t x = vld1q_s8(g + (L) * gstride + 16 * i);  \
      hi[i] = vdotq_laneq_s32(hi[i], x, eh, L);                  \
      lo[i] = vdotq_laneq_s32(lo[i], x, el, L);                  \
    }
    VEDET_PV_GROUP(0)
    VEDET_PV_GROUP(1)
    VEDET_PV_GROUP(2)
    VEDET_PV_GROUP(3)
#undef VEDET_PV_GROUP
  }
  for (int i = 0; i < ND; ++i) {
    const int32x4_t s = vaddq_s32(vshlq_n_s32(hi[i], 8), lo[i]);
    int64_t* dst = acc64 + d0 + 4 * i;
    vst1q_s64(dst, vaddw_s32(vld1q_s64(dst), vget_low_s32(s)));
    vst1q_s64(dst + 2, vaddw_high_s32(vld1q_s64(dst + 2), s));
  }
}

void pv_bytes(const int16_t* e, int n, const void* tile, int hd, int64_t* acc64) {
  const int hd8 = round_up8(hd), nk16 = round_up16(n);
  const int8_t* vt = static_cast<const int8_t*>(tile);
  const int32_t* cs = reinterpret_cast<const int32_t*>(vt + static_cast<size_t>(nk16) * hd8);
  int d0 = 0;
  for (; d0 + 32 <= hd8; d0 += 32) pv_bytes_chunk<8>(e, nk16, vt, cs, hd8, d0, acc64);
  switch ((hd8 - d0) / 8) {
    case 3:
      pv_bytes_chunk<6>(e, nk16, vt, cs, hd8, d0, acc64);
      break;
    case 2:
      pv_bytes_chunk<4>(e, nk16, vt, cs, hd8, d0, acc64);
      break;
    case 1:
      pv_bytes_chunk<2>(e, nk16, vt, cs, hd8, d0, acc64);
      break;
    default:
      break;
  }
}

const arm_detail::AttentionOps kOpsS8Dotprod = {pack_k_s8, pack_q_s8, scores_s8_dotprod,
                                                pack_v_bytes, pv_bytes};
const arm_detail::AttentionOps kOpsS13Dotprod = {pack_k_s13, pack_q_s13, scores_s13_dotprod,
                                                 pack_v_bytes, pv_bytes};

}  // namespace

VEDET_DOTPROD void attention_s8_dotprod(const int8_t* q, int ldq, int rows, const int8_t* k,
                                        int ldk, const int8_t* v, int ldv, int tokens, int hd,
                                        const AttentionParams& p, int16_t* out, int ldo,
                                        void* scratch) {
  if (hd > arm_detail::kMaxHeadDim) {  // beyond the documented range: the reference
    attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
    return;
  }
  arm_detail::attention_driver(q, static_cast<size_t>(ldq), rows, k, ldk, v, ldv, tokens, hd, p,
                               out, ldo, scratch, kOpsS8Dotprod);
}

VEDET_DOTPROD void attention_s16_dotprod(const int16_t* q, int ldq, int rows, const int16_t* k,
                                         int ldk, const int8_t* v, int ldv, int tokens, int hd,
                                         const AttentionParams& p, int16_t* out, int ldo,
                                         void* scratch) {
  if (hd > arm_detail::kMaxHeadDim) {
    attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, scratch);
    return;
  }
  arm_detail::attention_driver(q, sizeof(int16_t) * static_cast<size_t>(ldq), rows, k, ldk, v, ldv,
                               tokens, hd, p, out, ldo, scratch, kOpsS13Dotprod);
}

}  // namespace kernels
}  // namespace vedet
