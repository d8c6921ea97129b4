// Float kernels compiled for avx2 (flags set per file in runtime/float/CMakeLists.txt).
#define VEDET_FP_ISA avx2
#define VEDET_FP_NAME_avx2 "avx2"
#include "float_kernels_impl.h"
