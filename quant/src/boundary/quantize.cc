// Real values to integers and back (floating point): the converter builds multipliers with
// these, and the runtime quantises its float inputs (features, geometry) with them.
#include <cmath>
#include <cstdlib>
#include <initializer_list>

#include "vedet/quant/requant.h"

namespace vedet::quant {

int64_t round_half_up(double x) {
  if (std::isnan(x)) return 0;
  if (x >= 9.2233720368547758e18) return INT64_MAX;
  if (x < -9.2233720368547758e18) return INT64_MIN;
  const double f = std::floor(x);     // exact
  const double frac = x - f;          // exact: x and f share the exponent range
  const int64_t r = int64_t(f);
  return frac >= 0.5 ? r + 1 : r;
}

int32_t quantize_value(double x, double scale, int32_t zero_point, int32_t lo, int32_t hi) {
  const double q = x / scale;
  // Saturate before converting: anything beyond +-2^40 clamps to [lo, hi] anyway.
  const double bounded = q > 1099511627776.0 ? 1099511627776.0
                                              : (q < -1099511627776.0 ? -1099511627776.0 : q);
  return int32_t(clamp_i64(round_half_up(bounded) + zero_point, lo, hi));
}

bool try_quantize_multiplier(double scale, QuantMultiplier* out) {
  if (!(scale >= 0.0) || std::isinf(scale)) return false;  // negative or NaN or inf
  if (scale < 0x1p-32) {                                    // includes 0
    *out = QuantMultiplier();
    return true;
  }
  int e = 0;
  const double f = std::frexp(scale, &e);  // scale = f * 2^e, f in [0.5, 1)
  int64_t m = round_half_up(std::ldexp(f, 31));  // exact: f has 53 bits
  if (m == (int64_t(1) << 31)) {
    m = int64_t(1) << 30;
    e += 1;
  }
  // scale ~= m * 2^(e - 31): TFLite shift = e, right shift n = 31 - e.
  if (!QuantMultiplier::is_valid(int32_t(m), e)) return false;
  *out = QuantMultiplier::make_unchecked(int32_t(m), e);
  return true;
}

QuantMultiplier quantize_multiplier(double scale) {
  QuantMultiplier m;
  if (!try_quantize_multiplier(scale, &m)) std::abort();
  return m;
}

double multiplier_to_double(QuantMultiplier m) {
  return std::ldexp(double(m.multiplier()), -m.right_shift());
}

bool try_quantize_dual_multiplier(double sa, double sb, DualMultiplier* out) {
  for (double s : {sa, sb})
    if (!(s >= 0.0) || std::isinf(s)) return false;
  const double big = sa > sb ? sa : sb;
  if (big < 0x1p-32) {
    *out = DualMultiplier();
    return true;
  }
  QuantMultiplier m;
  if (!try_quantize_multiplier(big, &m)) return false;
  const int n = m.right_shift();
  const int64_t ma = round_half_up(std::ldexp(sa, n));
  const int64_t mb = round_half_up(std::ldexp(sb, n));
  if (ma >= (int64_t(1) << 31) || mb >= (int64_t(1) << 31)) return false;
  DualMultiplier d;
  d.ma = int32_t(ma);
  d.mb = int32_t(mb);
  d.n = n;
  if (!DualMultiplier::is_valid(d.ma, d.mb, d.n)) return false;
  *out = d;
  return true;
}

}  // namespace vedet::quant
