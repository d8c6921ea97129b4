// Compile check (not linked anywhere): every run-time inline function of the public headers,
// instantiated in a translation unit built with -fno-exceptions -fno-rtti and, where the
// compiler supports it, -mgeneral-regs-only (which turns any floating-point operation into a
// compile error). See quant/CMakeLists.txt, target vedet_quant_integer_only_check.
#include "vedet/quant/calibration.h"  // host-only declarations must still parse
#include "vedet/quant/fixed_exp.h"
#include "vedet/quant/fixed_recip.h"
#include "vedet/quant/gelu_lut.h"
#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"

namespace vedet::quant::check {

int64_t use_runtime_functions(const int32_t* acc, int8_t* out8, int16_t* out16, int64_t n,
                              const SoftmaxParams& sp, const Int8Lut& lut) {
  QuantMultiplier m;
  QuantMultiplier::from_parts(1 << 30, 0, &m);
  int64_t sum = 0;
  for (int64_t i = 0; i < n; ++i) {
    out8[i] = requantize_to_int8(acc[i], m, 3);
    out16[i] = requantize_to_int16(acc[i], m, -3);
    sum += requantize(acc[i], m) + requantize_clamped(acc[i], m, 0, 0, 127);
    sum += rounding_shift_right(acc[i], 3) + int64_t(rounding_shift_right_u64(uint64_t(n), 2));
    sum += fixed_exp_q26(acc[i]) + exp2_neg_q26(acc[i]) + highest_bit(uint64_t(n) | 1);
    sum += softmax_exp(acc[i], 0, sp) + lut_lookup(lut, out8[i]);
  }
  OnePassSoftmax s(sp);
  sum += softmax_rescale(sum, s.begin_tile(acc, n));
  s.exp_tile(acc, n, out8);
  s.exp_tile(acc, n, out16);
  s.exp_tile(acc, n, reinterpret_cast<uint8_t*>(out8));
  const QuantMultiplier o = softmax_output_multiplier(s.sum(), m);
  const FixedPoint r = fixed_reciprocal(sum);
  const FixedPoint q = fixed_rsqrt(sum);
  return sum + s.max() + o.multiplier() + r.mantissa + q.mantissa;
}

}  // namespace vedet::quant::check
