// The int8 runtime's kernels as one table per backend, chosen at run time from the CPU's
// features. Every entry has the signature of its scalar reference (gemm.h, attention.h,
// elementwise.h) and must give the same bytes on every input. A backend's table starts from
// the table it improves on and overrides, by name, only the entries it implements (e.g. i8mm's
// attention is dotprod's); the tables live beside their kernels (x86/backends_x86.cc,
// arm/backends_arm.cc) and select.cc lists them, best first.
#pragma once
#include <cstdint>

#include "attention.h"
#include "elementwise.h"
#include "gemm.h"

namespace vedet {
namespace kernels {

struct Int8Kernels {
  const char* name;  // "scalar", "avx2", "avxvnni", "avx512vnni", "neon", "dotprod", "i8mm"

  void (*gemm_s8s8_s32)(const int8_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                        int32_t* c, int ldc);
  void (*gemm_s8s8_requant)(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                            int n, const RequantParams& p, int8_t* c, int ldc);
  void (*gemm_s8s8_requant_s16)(const int8_t* a, int m, int k, int lda, const int8_t* packed_w,
                                int n, const RequantParams& p, int16_t* c, int ldc);
  void (*gemm_dual_s8s8_requant)(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                 int k, const int8_t* packed_w, int n,
                                 const DualRequantParams& p, int8_t* c, int ldc);
  void (*gemm_dual_s8s8_requant_s16)(const int8_t* a, int lda, const int8_t* b, int ldb, int m,
                                     int k, const int8_t* packed_w, int n,
                                     const DualRequantParams& p, int16_t* c, int ldc);
  void (*gemm_s16s8_requant)(const int16_t* a, int m, int k, int lda, const int8_t* packed_w,
                             int n, const RequantParams& p, int8_t* c, int ldc);
  void (*gemm_s16s8_requant_s16)(const int16_t* a, int m, int k, int lda,
                                 const int8_t* packed_w, int n, const RequantParams& p,
                                 int16_t* c, int ldc);
  void (*gemm_s16s16_requant)(const int16_t* a, int m, int k, int lda, const int16_t* packed_w,
                              int n, const RequantParams& p, int8_t* c, int ldc);
  void (*gemm_s16s16_requant_s16)(const int16_t* a, int m, int k, int lda,
                                  const int16_t* packed_w, int n, const RequantParams& p,
                                  int16_t* c, int ldc);
  void (*gemm_s16s8_s64)(const int16_t* a, int m, int k, int lda, const int8_t* packed_w, int n,
                         int64_t* c, int ldc);
  void (*attention_s8)(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* scratch);
  void (*attention_s16)(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* scratch);
  void (*add_s16s16_s16)(const int16_t* a, const int16_t* b, size_t n, const AddParams& p,
                         int16_t* out);
  void (*layernorm_s16s16)(const int16_t* in, int rows, const quant::LayerNormParams& p,
                           int16_t* out);
};

// Every entry of Int8Kernels, in order. tests/kernels/test_kernel_tables.cc checks each entry of
// every backend against the scalar table (a test per entry is required to compile), and no
// table may leave one empty.
#define VEDET_INT8_KERNEL_ENTRIES(X) VEDET_INT8_KERNEL_ENTRIES_A(VEDET_INT8_APPLY_, X)
// The same list with one extra argument passed to every X(entry, a).
#define VEDET_INT8_KERNEL_ENTRIES_A(X, a)                                                       \
  X(gemm_s8s8_s32, a) X(gemm_s8s8_requant, a) X(gemm_s8s8_requant_s16, a)                      \
  X(gemm_dual_s8s8_requant, a) X(gemm_dual_s8s8_requant_s16, a) X(gemm_s16s8_requant, a)       \
  X(gemm_s16s8_requant_s16, a) X(gemm_s16s16_requant, a) X(gemm_s16s16_requant_s16, a)         \
  X(gemm_s16s8_s64, a) X(attention_s8, a) X(attention_s16, a) X(add_s16s16_s16, a)             \
  X(layernorm_s16s16, a)
#define VEDET_INT8_APPLY_(e, X) X(e)

// A backend table whose every entry is the kernel of the entry's name with _SUFFIX (e.g.
// gemm_s8s8_s32_avx2), named "SUFFIX". A backend that covers only some entries starts from
// another backend's table and overrides those.
#define VEDET_INT8_SET_ENTRY_(e, suffix) k.e = e##_##suffix;
#define VEDET_INT8_FULL_TABLE(SUFFIX)                                \
  [] {                                                               \
    Int8Kernels k{};                                                 \
    k.name = #SUFFIX;                                                \
    VEDET_INT8_KERNEL_ENTRIES_A(VEDET_INT8_SET_ENTRY_, SUFFIX)       \
    return k;                                                        \
  }()

// The reference table (always available).
const Int8Kernels& int8_kernels_scalar();

// Every backend this build contains, best first, whether or not the CPU can run it.
int int8_backend_count();
const char* int8_backend_name(int i);

// Backend i's table, for inspection (tests): its entries may use instructions this CPU lacks,
// so nothing in it may be called unless select_int8_kernels hands it out.
const Int8Kernels& int8_backend_table(int i);

// The table for `name` ("auto" or empty: the best the CPU runs). nullptr with *why set when the
// name is unknown to this build or the CPU lacks the instructions (never a SIGILL later).
const Int8Kernels* select_int8_kernels(const char* name, const char** why);

}  // namespace kernels
}  // namespace vedet
