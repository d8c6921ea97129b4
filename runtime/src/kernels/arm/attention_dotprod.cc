// int8 fused attention with sdot scores (armv8.2 dot product), bit-exact with
// attention_scalar.cc. The one pass over key tiles, softmax_exp, P.V and the output rounding are
// the shared driver's (attention_neon.cc); this file supplies the key-tile packing (int8 rows zero padded
// to hd8) and the score kernel: per key, hd8 / 16 sdot (plus one 64-bit sdot when hd8 is an odd
// multiple of 8), four keys reduced by two addp. int8 x int8 in int32 is exact.
// attention_s16 has no dot-product form (13-bit operands): the table uses attention_s16_neon.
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

const arm_detail::AttentionScoreOps kOpsS8Dotprod = {pack_k_s8, pack_q_s8, scores_s8_dotprod};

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

}  // namespace kernels
}  // namespace vedet
