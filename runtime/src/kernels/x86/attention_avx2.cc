// Fused streaming attention, AVX2 + FMA: attention_ymm_impl.h with int16 multiply-adds by
// vpmaddwd + vpaddd. Compiled with -mavx2 -mfma.
#define VEDET_YMM_VNNI 0
#define VEDET_YMM(f) f##_avx2
#include "attention_ymm_impl.h"
