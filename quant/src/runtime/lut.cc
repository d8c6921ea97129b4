// Run-time table lookup (see gelu_lut.h).
#include "vedet/quant/gelu_lut.h"

namespace vedet::quant {

void lut_apply(const Int8Lut& lut, const int8_t* in, int8_t* out, int64_t n) {
  for (int64_t i = 0; i < n; ++i) out[i] = lut_lookup(lut, in[i]);
}

}  // namespace vedet::quant
