// Float kernels compiled for avx512 (flags set per file in runtime/float/CMakeLists.txt).
#define VEDET_FP_ISA avx512
#define VEDET_FP_NAME_avx512 "avx512"
#include "float_kernels_impl.h"
