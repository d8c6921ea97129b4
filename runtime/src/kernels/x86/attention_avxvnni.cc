// Fused streaming attention, AVX-VNNI (256-bit vpdpwssd, e.g. Alder Lake without AVX-512):
// attention_ymm_impl.h with the multiply-adds of Q K^T and P V by vpdpwssd, one instruction
// where AVX2 needs two. Compiled with -mavx2 -mfma -mavxvnni.
#define VEDET_YMM_VNNI 1
#define VEDET_YMM(f) f##_avxvnni
#include "attention_ymm_impl.h"
