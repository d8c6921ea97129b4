// Host-side construction of the integer LayerNorm parameters (floating point).
#include <cmath>
#include <utility>

#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"

namespace vedet::quant {

bool prepare_layernorm(const float* gamma, const float* beta, int32_t channels,
                       double input_scale, double output_scale, int32_t output_zero_point,
                       int input_bits, double eps, LayerNormQuantized* out) {
  if (input_bits != 8 && input_bits != 16) return false;
  const int32_t max_c = input_bits == 8 ? kLayerNormMaxChannelsInt8 : kLayerNormMaxChannelsInt16;
  if (channels < 1 || channels > max_c) return false;
  if (!(input_scale > 0.0) || !std::isfinite(input_scale)) return false;
  if (!(output_scale > 0.0) || !std::isfinite(output_scale)) return false;
  if (!(eps >= 0.0) || !std::isfinite(eps)) return false;
  if (output_zero_point < -32768 || output_zero_point > 32767) return false;

  double max_g = 0.0;
  for (int32_t i = 0; i < channels; ++i) {
    if (!std::isfinite(gamma[i]) || !std::isfinite(beta[i])) return false;
    max_g = std::fmax(max_g, std::fabs(double(gamma[i]) / output_scale));
  }
  // Largest Fg <= 23 with every |G_i| <= 2^30 after rounding.
  int fg = kLayerNormMaxGammaShift;
  while (fg >= 0 && round_half_up(std::ldexp(max_g, fg)) > (int64_t(1) << 30)) --fg;
  if (fg < 0) return false;

  const double c = double(channels);
  const double e = std::ldexp(eps * c * c / (input_scale * input_scale), kLayerNormVarFracBits);
  if (!(e <= 0x1p61)) return false;

  LayerNormQuantized q;
  q.channels = channels;
  q.input_bits = input_bits;
  q.eps_term = round_half_up(e);
  q.gamma_shift = fg;
  q.out_zero_point = output_zero_point;
  q.gamma.resize(size_t(channels));
  q.beta.resize(size_t(channels));
  for (int32_t i = 0; i < channels; ++i) {
    q.gamma[size_t(i)] = int32_t(round_half_up(std::ldexp(double(gamma[i]) / output_scale, fg)));
    const int64_t b = round_half_up(std::ldexp(double(beta[i]) / output_scale,
                                               kLayerNormBetaFracBits));
    q.beta[size_t(i)] = int32_t(clamp_i64(b, INT32_MIN, INT32_MAX));
  }
  *out = std::move(q);
  return true;
}

}  // namespace vedet::quant
