// The integer constants of the fixed-point functions (generated: quant/tools/gen_tables.py).
// Exposed so that SIMD kernels can use the very same numbers; never modify them at run time.
#pragma once

#include <cstdint>

namespace vedet::quant::detail {

// round(2^31 * 2^(-i/64)), i = 0..63: Q1.31 (values in (2^30, 2^31], hence unsigned).
extern const uint32_t kExp2Table[64];
// round(ln2^k / k! * 2^36), k = 1..4 (Q.36): Taylor coefficients of 2^-r for r in [0, 2^-6).
extern const int64_t kExp2Poly[4];
// round(log2(e) * 2^31).
extern const int64_t kLog2eQ31;
// round(2^31 / (1 + (i + 0.5) / 128)), i = 0..127: Newton seed of 1/a for a in [1, 2).
extern const int32_t kRecipTable[128];
// round(2^31 / sqrt((64 + i + 0.5) / 64)), i = 0..191: Newton seed of 1/sqrt(a), a in [1, 4).
extern const int32_t kRsqrtTable[192];

}  // namespace vedet::quant::detail
