// Integer LayerNorm (see layernorm.h for the recipe and its bounds).
#include "vedet/quant/layernorm.h"

#include <cassert>

#include "vedet/quant/fixed_recip.h"
#include "vedet/quant/requant.h"

namespace vedet::quant {
namespace {

template <typename In, typename Out>
void layernorm_row(const In* in, Out* out, const LayerNormParams& p, int32_t out_min,
                   int32_t out_max) {
  assert(p.channels >= 1);
  assert(sizeof(In) == 1 ? p.channels <= kLayerNormMaxChannelsInt8
                         : (p.input_bits == 16 && p.channels <= kLayerNormMaxChannelsInt16));
  const int64_t c = p.channels;
  int64_t s1 = 0;
  int64_t s2 = 0;
  for (int64_t i = 0; i < c; ++i) {
    const int64_t q = in[i];
    s1 += q;
    s2 += q * q;
  }
  const QuantMultiplier row = layernorm_row_multiplier(s1, s2, p);
  for (int64_t i = 0; i < c; ++i)
    out[i] = Out(clamp_i64(layernorm_value(in[i], s1, row, p.gamma[i], p.beta[i], p), out_min,
                           out_max));
}

}  // namespace

QuantMultiplier layernorm_row_multiplier(int64_t s1, int64_t s2, const LayerNormParams& p) {
  // D = C S2 - S1^2 >= 0 (Cauchy-Schwarz), V = max(1, D 2^8 + E).
  const int64_t d = int64_t(p.channels) * s2 - s1 * s1;
  int64_t v = (d << kLayerNormVarFracBits) + p.eps_term;
  if (v < 1) v = 1;  // constant row with E = 0: C q_i - S1 = 0 anyway
  // z = (C q - S1) * 2^(4 + 23) / sqrt(V) = (C q - S1) * m * 2^-(e - 27).
  const FixedPoint r = fixed_rsqrt(v);  // e in [30, 62] -> n in [3, 35]
  const int n = r.exponent - (kLayerNormZFracBits + kLayerNormVarFracBits / 2);
  return QuantMultiplier::make_unchecked(r.mantissa, 31 - n);
}

void layernorm(const int8_t* in, int8_t* out, const LayerNormParams& p) {
  layernorm_row(in, out, p, -128, 127);
}
void layernorm(const int8_t* in, int16_t* out, const LayerNormParams& p) {
  layernorm_row(in, out, p, -32768, 32767);
}
void layernorm(const int16_t* in, int8_t* out, const LayerNormParams& p) {
  layernorm_row(in, out, p, -128, 127);
}
void layernorm(const int16_t* in, int16_t* out, const LayerNormParams& p) {
  layernorm_row(in, out, p, -32768, 32767);
}

}  // namespace vedet::quant
