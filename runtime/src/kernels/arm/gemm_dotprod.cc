// armv8.2 dot-product GEMMs (sdot) over the canonical packing, bit-exact with gemm_scalar.cc.
// Compiled with the baseline flags; every function that executes sdot carries
// target("arch=armv8.2-a+dotprod") itself.
//
// One packed row of a block (k-group kg, 16 lanes x 4 bytes) is four sdot operands; 16
// activation bytes (4 groups) of a row are one register and sdot by element picks the group:
//   acc[r][v] += W[lanes 4v..4v+3][4 kg .. 4 kg + 3] . a_r[4 kg .. 4 kg + 3]
// Four rows x 16 channels = 16 accumulators; per 4 k-groups: 16 weight loads, 4 activation
// loads, 64 sdot (1024 MACs). sdot is exact (int8 x int8 summed in int32). The k tail (fewer
// than 16 bytes left) reads a zero-padded copy of the activations and only the groups that
// exist in the packing. Requantisation: the shared epilogue (epilogue_neon.cc).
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

using arm_detail::DualBlock;
using arm_detail::RequantBlock;

namespace {

template <int G, int R>
VEDET_DOTPROD inline void dp_group(const int8_t* wg, const int8x16_t (&a)[R],
                                   int32x4_t (&acc)[R][4]) {
  const int8x16_t w0 = vld1q_s8(wg), w1 = vld1q_s8(wg + 16);
  const int8x16_t w2 = vld1q_s8(wg + 32), w3 = vld1q_s8(wg + 48);
  for (int r = 0; r < R; ++r) {
    acc[r][0] = vdotq_laneq_s32(acc[r][0], w0, a[r], G);
    acc[r][1] = vdotq_laneq_s32(acc[r][1], w1, a[r], G);
    acc[r][2] = vdotq_laneq_s32(acc[r][2], w2, a[r], G);
    acc[r][3] = vdotq_laneq_s32(acc[r][3], w3, a[r], G);
  }
}

// R rows (1..4) x one 16-channel block -> out[R][16].
template <int R>
VEDET_DOTPROD VEDET_KERNEL_NOSCHED void block_dotprod(const int8_t* const* rows, int k,
                                                      const int8_t* wb, int32_t* out) {
  int32x4_t acc[R][4];
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < 4; ++v) acc[r][v] = vdupq_n_s32(0);
  const int kgroups = packed_k(k) / kPackK;
  int kg = 0;
  for (; (kg + 4) * kPackK <= k; kg += 4) {
    int8x16_t a[R];
    for (int r = 0; r < R; ++r) a[r] = vld1q_s8(rows[r] + kg * kPackK);
    const int8_t* wg = wb + kg * 64;
    dp_group<0, R>(wg, a, acc);
    dp_group<1, R>(wg + 64, a, acc);
    dp_group<2, R>(wg + 128, a, acc);
    dp_group<3, R>(wg + 192, a, acc);
  }
  const int rem = kgroups - kg;  // 0..4 groups, the last possibly partial
  if (rem > 0) {
    int8x16_t a[R];
    for (int r = 0; r < R; ++r) {
      int8_t buf[16] = {0};
      std::memcpy(buf, rows[r] + kg * kPackK, static_cast<size_t>(k - kg * kPackK));
      a[r] = vld1q_s8(buf);
    }
    const int8_t* wg = wb + kg * 64;
    dp_group<0, R>(wg, a, acc);
    if (rem > 1) dp_group<1, R>(wg + 64, a, acc);
    if (rem > 2) dp_group<2, R>(wg + 128, a, acc);
    if (rem > 3) dp_group<3, R>(wg + 192, a, acc);
  }
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < 4; ++v) vst1q_s32(out + 16 * r + 4 * v, acc[r][v]);
}

// Row pointers rows[0..cnt) (cnt <= 4) -> out[cnt][16].
VEDET_DOTPROD inline void block_rows(const int8_t* const* rows, int cnt, int k, const int8_t* wb,
                                     int32_t* out) {
  switch (cnt) {
    case 4:
      block_dotprod<4>(rows, k, wb, out);
      break;
    case 3:
      block_dotprod<3>(rows, k, wb, out);
      break;
    case 2:
      block_dotprod<2>(rows, k, wb, out);
      break;
    default:
      block_dotprod<1>(rows, k, wb, out);
      break;
  }
}

template <class Store>
VEDET_DOTPROD void gemm_dp_driver(const int8_t* a, int m, int k, int lda, const int8_t* w, int n,
                                  Store& st) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int nn = n - o0 < kPackN ? n - o0 : kPackN;
    const int8_t* wb = w + static_cast<size_t>(o0 / kPackN) * block_bytes;
    st.prepare(o0, nn);
    int32_t acc[4 * 16];
    for (int r = 0; r < m; r += 4) {
      const int cnt = m - r < 4 ? m - r : 4;
      const int8_t* rows[4];
      for (int i = 0; i < cnt; ++i) rows[i] = a + static_cast<size_t>(r + i) * lda;
      block_rows(rows, cnt, k, wb, acc);
      for (int i = 0; i < cnt; ++i) st.store(r + i, acc + 16 * i, o0, nn);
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

// Rows of a and b interleaved as the micro-kernel's rows: a_r, b_r, a_r+1, b_r+1.
template <class Out>
VEDET_DOTPROD void gemm_dual_dp(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                const int8_t* w, int n, const DualRequantParams& p, Out* c,
                                int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  DualBlock blk;
  for (int o0 = 0; o0 < n; o0 += kPackN) {
    const int nn = n - o0 < kPackN ? n - o0 : kPackN;
    const int8_t* wb = w + static_cast<size_t>(o0 / kPackN) * block_bytes;
    arm_detail::prepare_dual_block(p, o0, nn, &blk);
    int32_t acc[4 * 16];
    for (int r = 0; r < m; r += 2) {
      const int pairs = m - r < 2 ? 1 : 2;
      const int8_t* rows[4];
      for (int i = 0; i < pairs; ++i) {
        rows[2 * i] = a + static_cast<size_t>(r + i) * lda;
        rows[2 * i + 1] = b + static_cast<size_t>(r + i) * ldb;
      }
      block_rows(rows, 2 * pairs, k, wb, acc);
      for (int i = 0; i < pairs; ++i) {
        Out* dst = c + static_cast<size_t>(r + i) * ldc + o0;
        if constexpr (sizeof(Out) == 1) {
          arm_detail::store_dual_s8(blk, acc + 32 * i, acc + 32 * i + 16, dst, nn);
        } else {
          arm_detail::store_dual_s16(blk, acc + 32 * i, acc + 32 * i + 16, dst, nn);
        }
      }
    }
  }
}

}  // namespace

VEDET_DOTPROD void gemm_s8s8_s32_dotprod(const int8_t* a, int m, int k, int lda,
                                         const int8_t* packed_w, int n, int32_t* c, int ldc) {
  StoreS32 st{c, ldc};
  gemm_dp_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_DOTPROD void gemm_s8s8_requant_dotprod(const int8_t* a, int m, int k, int lda,
                                             const int8_t* packed_w, int n, const RequantParams& p,
                                             int8_t* c, int ldc) {
  StoreRequant<int8_t> st(p, c, ldc);
  gemm_dp_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_DOTPROD void gemm_s8s8_requant_s16_dotprod(const int8_t* a, int m, int k, int lda,
                                                 const int8_t* packed_w, int n,
                                                 const RequantParams& p, int16_t* c, int ldc) {
  StoreRequant<int16_t> st(p, c, ldc);
  gemm_dp_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_DOTPROD void gemm_dual_s8s8_requant_dotprod(const int8_t* a, int lda, const int8_t* b,
                                                  int ldb, int m, int k, const int8_t* packed_w,
                                                  int n, const DualRequantParams& p, int8_t* c,
                                                  int ldc) {
  gemm_dual_dp(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

VEDET_DOTPROD void gemm_dual_s8s8_requant_s16_dotprod(const int8_t* a, int lda, const int8_t* b,
                                                      int ldb, int m, int k, const int8_t* packed_w,
                                                      int n, const DualRequantParams& p, int16_t* c,
                                                      int ldc) {
  gemm_dual_dp(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

}  // namespace kernels
}  // namespace vedet
