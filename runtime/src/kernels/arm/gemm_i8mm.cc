// armv8.6 int8 matrix-multiply GEMMs (smmla) over the canonical packing, bit-exact with
// gemm_scalar.cc. Compiled with the baseline flags; every function that executes smmla carries
// target("arch=armv8.2-a+i8mm") itself (the intrinsics' own target in GCC's arm_neon.h; i8mm is
// optional from armv8.2, so no armv8.6-only instruction may appear in these bodies either).
//
// smmla multiplies a 2 x 8 int8 matrix (two rows of 8 activation bytes) by an 8 x 2 one (two
// output channels of 8 weight bytes) into a 2 x 2 int32 accumulator, exactly. The canonical
// packing holds, per k-group, 16 lanes x 4 bytes; for two consecutive groups kg, kg + 1 the
// vectors x0 = W[4v..4v+3][kg], x1 = W[4v..4v+3][kg+1] give the operands of channels
// (4v, 4v + 1) and (4v + 2, 4v + 3) as zip1 / zip2 of their 32-bit lanes. So the weights are read
// in place, with no repacking and no scratch: per 8 k values, 16 channels and a pair of rows,
// 8 loads, 8 zips and 8 smmla (256 MACs); two row pairs share the zipped weights (16 smmla per
// 8 zips), i.e. 32 MACs per instruction against sdot's 16. Odd row counts pair the last row with
// itself. The dual GEMM pairs a_r with b_r, so it never wastes half an operand.
// Accumulators hold [r0 c, r0 c', r1 c, r1 c']; zip1 / zip2 of 64-bit lanes give the rows.
#include <arm_neon.h>

#include <cstring>

#include "kernels_arm.h"

#define VEDET_I8MM __attribute__((target("arch=armv8.2-a+i8mm")))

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

template <int P>
VEDET_I8MM inline void mm_step(const int8_t* w0, const int8_t* w1, const int8x16_t (&a)[P],
                               int32x4_t (&acc)[P][8]) {
  for (int v = 0; v < 4; ++v) {
    const int32x4_t x0 = vreinterpretq_s32_s8(vld1q_s8(w0 + 16 * v));
    const int32x4_t x1 = w1 ? vreinterpretq_s32_s8(vld1q_s8(w1 + 16 * v)) : vdupq_n_s32(0);
    const int8x16_t b0 = vreinterpretq_s8_s32(vzip1q_s32(x0, x1));  // channels 4v, 4v + 1
    const int8x16_t b1 = vreinterpretq_s8_s32(vzip2q_s32(x0, x1));  // channels 4v + 2, 4v + 3
    for (int p = 0; p < P; ++p) {
      acc[p][2 * v] = vmmlaq_s32(acc[p][2 * v], a[p], b0);
      acc[p][2 * v + 1] = vmmlaq_s32(acc[p][2 * v + 1], a[p], b1);
    }
  }
}

// P row pairs (rows[2p], rows[2p + 1]; the same pointer twice for a lone row) x one 16-channel
// block -> out[2P][16].
template <int P>
VEDET_I8MM VEDET_KERNEL_NOSCHED void block_i8mm(const int8_t* const* rows, int k, const int8_t* wb,
                                                int32_t* out) {
  int32x4_t acc[P][8];
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < 8; ++i) acc[p][i] = vdupq_n_s32(0);
  const int kgroups = packed_k(k) / kPackK;
  int kg = 0;
  for (; (kg + 2) * kPackK <= k; kg += 2) {
    int8x16_t a[P];
    for (int p = 0; p < P; ++p)
      a[p] =
          vcombine_s8(vld1_s8(rows[2 * p] + kg * kPackK), vld1_s8(rows[2 * p + 1] + kg * kPackK));
    mm_step<P>(wb + kg * 64, wb + (kg + 1) * 64, a, acc);
  }
  const int rem = kgroups - kg;  // 0, 1 or 2 groups, the last possibly partial
  if (rem > 0) {
    const size_t bytes = static_cast<size_t>(k - kg * kPackK);
    int8x16_t a[P];
    for (int p = 0; p < P; ++p) {
      int8_t buf[16] = {0};
      std::memcpy(buf, rows[2 * p] + kg * kPackK, bytes);
      std::memcpy(buf + 8, rows[2 * p + 1] + kg * kPackK, bytes);
      a[p] = vld1q_s8(buf);
    }
    mm_step<P>(wb + kg * 64, rem == 2 ? wb + (kg + 1) * 64 : nullptr, a, acc);
  }
  for (int p = 0; p < P; ++p)
    for (int v = 0; v < 4; ++v) {
      const int64x2_t c0 = vreinterpretq_s64_s32(acc[p][2 * v]);
      const int64x2_t c1 = vreinterpretq_s64_s32(acc[p][2 * v + 1]);
      vst1q_s32(out + 32 * p + 4 * v, vreinterpretq_s32_s64(vzip1q_s64(c0, c1)));
      vst1q_s32(out + 32 * p + 16 + 4 * v, vreinterpretq_s32_s64(vzip2q_s64(c0, c1)));
    }
}

template <class Store>
VEDET_I8MM void gemm_mm_driver(const int8_t* a, int m, int k, int lda, const int8_t* w, int n,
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
      for (int i = 0; i < 4; ++i)
        rows[i] = a + static_cast<size_t>(r + (i < cnt ? i : cnt - 1)) * lda;
      if (cnt > 2) {
        block_i8mm<2>(rows, k, wb, acc);
      } else {
        block_i8mm<1>(rows, k, wb, acc);
      }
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

template <class Out>
VEDET_I8MM void gemm_dual_mm(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                             const int8_t* w, int n, const DualRequantParams& p, Out* c, int ldc) {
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
      if (pairs == 2) {
        block_i8mm<2>(rows, k, wb, acc);
      } else {
        block_i8mm<1>(rows, k, wb, acc);
      }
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

VEDET_I8MM void gemm_s8s8_s32_i8mm(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, int32_t* c, int ldc) {
  StoreS32 st{c, ldc};
  gemm_mm_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_I8MM void gemm_s8s8_requant_i8mm(const int8_t* a, int m, int k, int lda,
                                       const int8_t* packed_w, int n, const RequantParams& p,
                                       int8_t* c, int ldc) {
  StoreRequant<int8_t> st(p, c, ldc);
  gemm_mm_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_I8MM void gemm_s8s8_requant_s16_i8mm(const int8_t* a, int m, int k, int lda,
                                           const int8_t* packed_w, int n, const RequantParams& p,
                                           int16_t* c, int ldc) {
  StoreRequant<int16_t> st(p, c, ldc);
  gemm_mm_driver(a, m, k, lda, packed_w, n, st);
}

VEDET_I8MM void gemm_dual_s8s8_requant_i8mm(const int8_t* a, int lda, const int8_t* b, int ldb,
                                            int m, int k, const int8_t* packed_w, int n,
                                            const DualRequantParams& p, int8_t* c, int ldc) {
  gemm_dual_mm(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

VEDET_I8MM void gemm_dual_s8s8_requant_s16_i8mm(const int8_t* a, int lda, const int8_t* b, int ldb,
                                                int m, int k, const int8_t* packed_w, int n,
                                                const DualRequantParams& p, int16_t* c, int ldc) {
  gemm_dual_mm(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

}  // namespace kernels
}  // namespace vedet
