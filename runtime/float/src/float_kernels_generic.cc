// Float kernels compiled for generic (flags set per file in runtime/float/CMakeLists.txt).
#define VEDET_FP_ISA generic
#define VEDET_FP_NAME_generic "generic"
#include "float_kernels_impl.h"
