// x86 SIMD versions of the int8 GEMMs, the residual add and the LayerNorm: one set per instruction set, each
// with exactly the signature of its scalar reference (gemm.h, elementwise.h) and the same bytes
// on every input satisfying its preconditions. Callers check cpu_features() first; the
// definitions live in gemm_avx2.cc, gemm_avxvnni.cc and gemm_avx512vnni.cc, each compiled with
// its own instruction-set flags only.
#pragma once
#include <cstddef>
#include <cstdint>

#include "../elementwise.h"
#include "../gemm.h"

namespace vedet {
namespace kernels {

// AVX2 + FMA (vpmaddwd on sign-extended int16; no VNNI).
void gemm_s8s8_s32_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc);
void gemm_s8s8_requant_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_avx2(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_dual_s8s8_requant_avx2(const int8_t* a, int lda, const int8_t* b, int ldb, int m, int k,
                                 const int8_t* packed_w, int n, const DualRequantParams& p,
                                 int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_avx2(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_requant_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                             const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s8_requant_s16_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                 int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_s64_avx2(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                         int64_t* c, int ldc);
void gemm_s16s16_requant_avx2(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s16_requant_s16_avx2(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                  int n, const RequantParams& p, int16_t* c, int ldc);
void add_s16s16_s16_avx2(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                         int16_t* out);
void layernorm_s16s16_avx2(const int16_t* in, int rows, const quant::LayerNormParams& p,
                           int16_t* out);

// AVX-VNNI (VEX vpdpbusd / vpdpwssd on ymm).
void gemm_s8s8_s32_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                           int32_t* c, int ldc);
void gemm_s8s8_requant_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_avxvnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_dual_s8s8_requant_avxvnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                    int k, const int8_t* packed_w, int n,
                                    const DualRequantParams& p, int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_avxvnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                        int k, const int8_t* packed_w, int n,
                                        const DualRequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_requant_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s8_requant_s16_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                    int n, const RequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_s64_avxvnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                            int64_t* c, int ldc);
void gemm_s16s16_requant_avxvnni(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                                 int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s16_requant_s16_avxvnni(const int16_t* a, int m, int k, int lda,
                                     const int16_t* packed_w, int n, const RequantParams& p,
                                     int16_t* c, int ldc);
void add_s16s16_s16_avxvnni(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                            int16_t* out);
void layernorm_s16s16_avxvnni(const int16_t* in, int rows, const quant::LayerNormParams& p,
                              int16_t* out);

// AVX-512 F/BW/DQ/VL + VNNI (vpdpbusd / vpdpwssd on zmm).
void gemm_s8s8_s32_avx512vnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                              int32_t* c, int ldc);
void gemm_s8s8_requant_avx512vnni(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                  int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s8s8_requant_s16_avx512vnni(const int8_t* a, int m, int k, int lda,
                                      const int8_t* packed_w, int n, const RequantParams& p,
                                      int16_t* c, int ldc);
void gemm_dual_s8s8_requant_avx512vnni(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                       int k, const int8_t* packed_w, int n,
                                       const DualRequantParams& p, int8_t* c, int ldc);
void gemm_dual_s8s8_requant_s16_avx512vnni(const int8_t* a, int lda, const int8_t* b, int ldb,
                                           int m, int k, const int8_t* packed_w, int n,
                                           const DualRequantParams& p, int16_t* c, int ldc);
void gemm_s16s8_requant_avx512vnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                                   int n, const RequantParams& p, int8_t* c, int ldc);
void gemm_s16s8_requant_s16_avx512vnni(const int16_t* a, int m, int k, int lda,
                                       const int8_t* packed_w, int n, const RequantParams& p,
                                       int16_t* c, int ldc);
void gemm_s16s8_s64_avx512vnni(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                               int n, int64_t* c, int ldc);
void gemm_s16s16_requant_avx512vnni(const int16_t* a, int m, int k, int lda,
                                    const int16_t* packed_w, int n, const RequantParams& p,
                                    int8_t* c, int ldc);
void gemm_s16s16_requant_s16_avx512vnni(const int16_t* a, int m, int k, int lda,
                                        const int16_t* packed_w, int n, const RequantParams& p,
                                        int16_t* c, int ldc);
void add_s16s16_s16_avx512vnni(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                               int16_t* out);
void layernorm_s16s16_avx512vnni(const int16_t* in, int rows, const quant::LayerNormParams& p,
                                 int16_t* out);

}  // namespace kernels
}  // namespace vedet
