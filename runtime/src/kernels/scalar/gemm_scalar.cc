// Reference int8 GEMMs: plain loops over the canonical packing. These define the result.
#include "../gemm.h"

namespace vedet {
namespace kernels {

namespace {

// acc for output channel block nb, lane: sum over k of a[i] * W[o][i].
inline int32_t dot_packed(const int8_t* a, int k, const int8_t* block, int lane) {
  int32_t acc = 0;
  const int kgroups = packed_k(k) / kPackK;
  for (int kg = 0; kg < kgroups; ++kg) {
    const int8_t* wv = block + (static_cast<size_t>(kg) * kPackN + lane) * kPackK;
    for (int j = 0; j < kPackK; ++j) {
      const int i = kg * kPackK + j;
      if (i < k) acc += static_cast<int32_t>(a[i]) * static_cast<int32_t>(wv[j]);
    }
  }
  return acc;
}

inline int64_t dot_packed_s16(const int16_t* a, int k, const int8_t* block, int lane) {
  int64_t acc = 0;
  const int kgroups = packed_k(k) / kPackK;
  for (int kg = 0; kg < kgroups; ++kg) {
    const int8_t* wv = block + (static_cast<size_t>(kg) * kPackN + lane) * kPackK;
    for (int j = 0; j < kPackK; ++j) {
      const int i = kg * kPackK + j;
      if (i < k) acc += static_cast<int64_t>(a[i]) * static_cast<int64_t>(wv[j]);
    }
  }
  return acc;
}

}  // namespace

void gemm_s8s8_s32_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                          int32_t* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int8_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o)
      c[static_cast<size_t>(r) * ldc + o] =
          dot_packed(ar, k, packed_w + (o / kPackN) * block_bytes, o % kPackN);
  }
}

void gemm_s8s8_requant_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int8_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o) {
      const int32_t acc = dot_packed(ar, k, packed_w + (o / kPackN) * block_bytes, o % kPackN);
      // acc + bias cannot overflow int32 for k <= 2^16 (|acc| <= 2^14 k) and |bias| < 2^30,
      // which the converter guarantees.
      c[static_cast<size_t>(r) * ldc + o] = static_cast<int8_t>(quant::requantize_clamped(
          acc + p.bias[o], p.multiplier[o], p.out_zero_point, p.out_min, p.out_max));
    }
  }
}

namespace {
template <class Out>
void gemm_dual_impl(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                   int k, const int8_t* packed_w, int n,
                                   const DualRequantParams& p, Out* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int8_t* ar = a + static_cast<size_t>(r) * lda;
    const int8_t* br = b + static_cast<size_t>(r) * ldb;
    for (int o = 0; o < n; ++o) {
      const int8_t* block = packed_w + (o / kPackN) * block_bytes;
      const int32_t acc_a = dot_packed(ar, k, block, o % kPackN);
      const int32_t acc_b = dot_packed(br, k, block, o % kPackN);
      c[static_cast<size_t>(r) * ldc + o] = static_cast<Out>(quant::requantize_dual_clamped(
          acc_a + p.bias[o], acc_b, p.multiplier[o], p.out_zero_point, p.out_min, p.out_max));
    }
  }
}
}  // namespace

void gemm_dual_s8s8_requant_scalar(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                   int k, const int8_t* packed_w, int n,
                                   const DualRequantParams& p, int8_t* c, int ldc) {
  gemm_dual_impl(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

void gemm_dual_s8s8_requant_s16_scalar(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                       int k, const int8_t* packed_w, int n,
                                       const DualRequantParams& p, int16_t* c, int ldc) {
  gemm_dual_impl(a, lda, b, ldb, m, k, packed_w, n, p, c, ldc);
}

namespace {
template <class Out>
void gemm_s16s8_requant_impl(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                             int n, const RequantParams& p, Out* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int16_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o) {
      const int64_t acc =
          dot_packed_s16(ar, k, packed_w + (o / kPackN) * block_bytes, o % kPackN) + p.bias[o];
      const int64_t v = int64_t(quant::requantize_i64(acc, p.multiplier[o])) + p.out_zero_point;
      c[static_cast<size_t>(r) * ldc + o] = static_cast<Out>(quant::clamp_i64(v, p.out_min, p.out_max));
    }
  }
}
}  // namespace

namespace {
inline int64_t dot_packed16(const int16_t* a, int k, const int16_t* block, int lane) {
  int64_t acc = 0;
  const int kpairs = packed_k16(k) / kPackK16;
  for (int kp = 0; kp < kpairs; ++kp) {
    const int16_t* wv = block + (static_cast<size_t>(kp) * kPackN + lane) * kPackK16;
    for (int j = 0; j < kPackK16; ++j) {
      const int i = kp * kPackK16 + j;
      if (i < k) acc += static_cast<int64_t>(a[i]) * static_cast<int64_t>(wv[j]);
    }
  }
  return acc;
}

template <class Out>
void gemm_s16s16_requant_impl(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, Out* c, int ldc) {
  const size_t block_elems = static_cast<size_t>(kPackN) * packed_k16(k);
  for (int r = 0; r < m; ++r) {
    const int16_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o) {
      const int64_t acc =
          dot_packed16(ar, k, packed_w + (o / kPackN) * block_elems, o % kPackN) + p.bias[o];
      const int64_t v = int64_t(quant::requantize_i64(acc, p.multiplier[o])) + p.out_zero_point;
      c[static_cast<size_t>(r) * ldc + o] = static_cast<Out>(quant::clamp_i64(v, p.out_min, p.out_max));
    }
  }
}
}  // namespace

void gemm_s16s16_requant_scalar(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                int n, const RequantParams& p, int8_t* c, int ldc) {
  gemm_s16s16_requant_impl(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s16_requant_s16_scalar(const int16_t* a, int m, int k, int lda,
                                    const int16_t* packed_w, int n, const RequantParams& p,
                                    int16_t* c, int ldc) {
  gemm_s16s16_requant_impl(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_scalar(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, const RequantParams& p, int8_t* c, int ldc) {
  gemm_s16s8_requant_impl(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s16s8_requant_s16_scalar(const int16_t* a, int m, int k, int lda,
                                   const int8_t* packed_w, int n, const RequantParams& p,
                                   int16_t* c, int ldc) {
  gemm_s16s8_requant_impl(a, m, k, lda, packed_w, n, p, c, ldc);
}

void gemm_s8s8_requant_s16_scalar(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                  int n, const RequantParams& p, int16_t* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int8_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o) {
      const int32_t acc = dot_packed(ar, k, packed_w + (o / kPackN) * block_bytes, o % kPackN);
      c[static_cast<size_t>(r) * ldc + o] = static_cast<int16_t>(quant::requantize_clamped(
          acc + p.bias[o], p.multiplier[o], p.out_zero_point, p.out_min, p.out_max));
    }
  }
}

void gemm_s16s8_s64_scalar(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                           int64_t* c, int ldc) {
  const size_t block_bytes = static_cast<size_t>(kPackN) * packed_k(k);
  for (int r = 0; r < m; ++r) {
    const int16_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o)
      c[static_cast<size_t>(r) * ldc + o] =
          dot_packed_s16(ar, k, packed_w + (o / kPackN) * block_bytes, o % kPackN);
  }
}

void gemm_s16s16_s64_scalar(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                            int n, int64_t* c, int ldc) {
  const size_t block_elems = static_cast<size_t>(kPackN) * packed_k16(k);
  for (int r = 0; r < m; ++r) {
    const int16_t* ar = a + static_cast<size_t>(r) * lda;
    for (int o = 0; o < n; ++o)
      c[static_cast<size_t>(r) * ldc + o] =
          dot_packed16(ar, k, packed_w + (o / kPackN) * block_elems, o % kPackN);
  }
}

}  // namespace kernels
}  // namespace vedet
