// 256-entry int8 -> int8 lookup tables (GELU of the FFN / positional-encoding MLP).
//
// A table is built on the host, in double precision, from the input and output quantisation:
//   table[q + 128] = clamp(round_half_up(f(s_in (q - zp_in)) / s_out) + zp_out, -128, 127)
// for every q in [-128, 127]; at run time an activation is one load. For GELU f is the exact
// erf form 0.5 x (1 + erf(x / sqrt(2))) (VEDet uses nn.GELU(), not the tanh approximation).
// The table IS the definition: SIMD kernels look up the same 256 bytes (index q + 128, i.e.
// the byte q ^ 0x80).
#pragma once

#include <cstdint>

namespace vedet::quant {

struct Int8Lut {
  int8_t table[256];
};

inline int8_t lut_lookup(const Int8Lut& lut, int8_t q) { return lut.table[int(q) + 128]; }

// out[i] = lut_lookup(lut, in[i]) for i < n (in and out may be the same array).
void lut_apply(const Int8Lut& lut, const int8_t* in, int8_t* out, int64_t n);

// Host side. false (and *out untouched) unless scales are positive and finite and zero points
// lie in [-128, 127].
bool build_int8_lut(double (*f)(double), double in_scale, int32_t in_zero_point,
                    double out_scale, int32_t out_zero_point, Int8Lut* out);

// The exact erf GELU, host side: 0.5 x (1 + erf(x / sqrt(2))).
double gelu_erf(double x);

bool build_gelu_lut(double in_scale, int32_t in_zero_point, double out_scale,
                    int32_t out_zero_point, Int8Lut* out);

}  // namespace vedet::quant
