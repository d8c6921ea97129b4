// Host-side construction of the softmax parameters (floating point).
#include <cmath>

#include "vedet/quant/softmax.h"

namespace vedet::quant {

bool prepare_softmax(double score_scale, int32_t prob_one, SoftmaxParams* out) {
  if (!(score_scale > 0.0) || std::isinf(score_scale)) return false;
  if (prob_one < 1 || prob_one > 32767) return false;
  const double log2e = 1.4426950408889634074;  // log2(e)
  const double exp2_scale = score_scale * log2e * 0x1p26;
  if (!(exp2_scale >= 1.0) || !(exp2_scale < 0x1p30)) return false;
  SoftmaxParams p;
  if (!try_quantize_multiplier(exp2_scale, &p.to_exp2)) return false;
  p.prob_one = prob_one;
  *out = p;
  return true;
}

bool prepare_softmax_output(double value_scale, double out_scale, QuantMultiplier* base) {
  if (!(value_scale > 0.0) || !(out_scale > 0.0)) return false;
  QuantMultiplier m;
  if (!try_quantize_multiplier(value_scale / out_scale, &m)) return false;
  if (!m.is_zero() && m.right_shift() < 2) return false;  // n >= 2 means base < 2^29
  *base = m;
  return true;
}

}  // namespace vedet::quant
