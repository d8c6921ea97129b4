// Host-side table builders (floating point).
#include <cmath>

#include "vedet/quant/gelu_lut.h"
#include "vedet/quant/requant.h"

namespace vedet::quant {

bool build_int8_lut(double (*f)(double), double in_scale, int32_t in_zero_point,
                    double out_scale, int32_t out_zero_point, Int8Lut* out) {
  if (!(in_scale > 0.0) || !std::isfinite(in_scale)) return false;
  if (!(out_scale > 0.0) || !std::isfinite(out_scale)) return false;
  if (in_zero_point < -128 || in_zero_point > 127) return false;
  if (out_zero_point < -128 || out_zero_point > 127) return false;
  Int8Lut lut;
  for (int q = -128; q <= 127; ++q) {
    const double x = in_scale * double(q - in_zero_point);
    lut.table[q + 128] = int8_t(quantize_value(f(x), out_scale, out_zero_point, -128, 127));
  }
  *out = lut;
  return true;
}

double gelu_erf(double x) { return 0.5 * x * (1.0 + std::erf(x * 0.70710678118654752440)); }

bool build_gelu_lut(double in_scale, int32_t in_zero_point, double out_scale,
                    int32_t out_zero_point, Int8Lut* out) {
  return build_int8_lut(gelu_erf, in_scale, in_zero_point, out_scale, out_zero_point, out);
}

}  // namespace vedet::quant
