// Integer LayerNorm over one row of C channels (eps = 1e-5 in VEDet).
//
// Input q_i: int8 (C <= 65536) or int16 (C <= 2048), one scale s_in per tensor; the input zero
// point cancels out exactly and is not needed. Output: int8 or int16 with scale s_out and zero
// point zp_out. Derivation: with S1 = sum q_i, S2 = sum q_i^2 and D = C S2 - S1^2 (all int64),
//     (x_i - mean) / sqrt(var + eps) = (C q_i - S1) / sqrt(D + eps C^2 / s_in^2).
//
// Integer recipe (normative):
//   V    = max(1, D * 2^8 + E),  E = round_half_up(eps C^2 / s_in^2 * 2^8)     (V in Q.8)
//   R    = fixed_rsqrt(V) = m * 2^-e         (1/sqrt(V) = 2^-4 / sqrt(D + eps C^2 / s_in^2))
//   z_i  = requantize(C q_i - S1, M = m, n = e - 27)        normalised value, Q8.23 int32
//   acc  = z_i * G_i + B_i * 2^(23 + Fg - 16)               int64
//   out  = clamp(rounding_shift_right(acc, 23 + Fg) + zp_out)
// with per-channel G_i = round_half_up(gamma_i / s_out * 2^Fg) (int32, |G_i| <= 2^30) and
// B_i = round_half_up(beta_i / s_out * 2^16) (int32, saturated), Fg in [0, 23] the largest that
// keeps every |G_i| <= 2^30. Two roundings, both by the one rule: z_i (2^-23 of a standard
// deviation, far below an output step) and the output.
// Overflow-freedom: |C q_i - S1| < 2^27, D * 2^8 <= 2^60, E <= 2^61, |z_i G_i| < 2^61,
// |B_i 2^(Fg+7)| < 2^61.
//
// Accuracy (tests/quant/test_layernorm.cc, vs double LayerNorm of the dequantised input): the
// integer path deviates from the exact real result by < 1e-4 output step before the final
// rounding for int8 outputs (measured max |out - real| = 0.500004), so the output equals the
// correctly rounded double result except within 1e-4 of a rounding tie, where it may differ by
// one step. int16 outputs (steps 256x finer, z_i's 2^-23 resolution then shows): within 2e-3
// of a tie. Never more than one step.
#pragma once

#include <cstdint>
#include <vector>

#include "vedet/quant/requant.h"

namespace vedet::quant {

constexpr int kLayerNormZFracBits = 23;  // z_i in Q8.23
constexpr int kLayerNormVarFracBits = 8;  // V in Q.8
constexpr int kLayerNormBetaFracBits = 16;
constexpr int kLayerNormMaxGammaShift = 23;
constexpr int32_t kLayerNormMaxChannelsInt8 = 65536;
constexpr int32_t kLayerNormMaxChannelsInt16 = 2048;

// Run-time parameters: a view of integer arrays that may live in a model file.
struct LayerNormParams {
  int32_t channels = 0;
  int32_t input_bits = 8;       // 8 or 16: which input type the parameters were checked for
  int64_t eps_term = 0;         // E
  int32_t gamma_shift = 0;      // Fg
  int32_t out_zero_point = 0;
  const int32_t* gamma = nullptr;  // G[channels]
  const int32_t* beta = nullptr;   // B[channels]
};

// One row: in[channels] -> out[channels]. Preconditions: params from prepare_layernorm (or
// validated equivalently), int16 input only with input_bits == 16.
void layernorm(const int8_t* in, int8_t* out, const LayerNormParams& p);
void layernorm(const int8_t* in, int16_t* out, const LayerNormParams& p);
void layernorm(const int16_t* in, int8_t* out, const LayerNormParams& p);
void layernorm(const int16_t* in, int16_t* out, const LayerNormParams& p);

// The recipe's two steps, shared by the reference above and the SIMD kernels (runtime
// kernels/elementwise.h), which compute S1 and S2 and the per-element part vectorised.
//   layernorm_row_multiplier: R = fixed_rsqrt(V) as the multiplier of z (right shift e - 27,
//     in [3, 35]) from the row's S1 = sum q_i and S2 = sum q_i^2.
//   layernorm_value: out_i before the clamp, from q_i (C q_i - S1 < 2^27 in magnitude).
QuantMultiplier layernorm_row_multiplier(int64_t s1, int64_t s2, const LayerNormParams& p);

inline int64_t layernorm_value(int32_t q, int64_t s1, QuantMultiplier row, int32_t gamma,
                               int32_t beta, const LayerNormParams& p) {
  const int out_shift = kLayerNormZFracBits + p.gamma_shift;  // [23, 46]
  const int beta_shift = out_shift - kLayerNormBetaFracBits;   // [7, 30]
  const int32_t centred = int32_t(int64_t(p.channels) * q - s1);
  // Q8.23; |x - mean| / std <= sqrt(C - 1), so below 2^29 for int16 inputs (C <= 2048).
  const int64_t z = requantize(centred, row);
  const int64_t acc = z * gamma + int64_t(beta) * (int64_t(1) << beta_shift);
  return rounding_shift_right(acc, out_shift) + p.out_zero_point;
}

// Host side: owns the integer arrays.
struct LayerNormQuantized {
  int32_t channels = 0;
  int32_t input_bits = 8;
  int64_t eps_term = 0;
  int32_t gamma_shift = 0;
  int32_t out_zero_point = 0;
  std::vector<int32_t> gamma;
  std::vector<int32_t> beta;

  LayerNormParams params() const {
    LayerNormParams p;
    p.channels = channels;
    p.input_bits = input_bits;
    p.eps_term = eps_term;
    p.gamma_shift = gamma_shift;
    p.out_zero_point = out_zero_point;
    p.gamma = gamma.data();
    p.beta = beta.data();
    return p;
  }
};

// Builds the integer parameters from float gamma/beta (C values each), the input scale, the
// output scale and zero point (int8: [-128, 127], int16: [-32768, 32767]) and eps. Returns
// false (and leaves *out untouched) when a value is out of range: scales not positive and
// finite, C out of [1, limit for input_bits], some |gamma_i / s_out| >= 2^30, or E > 2^61.
bool prepare_layernorm(const float* gamma, const float* beta, int32_t channels,
                       double input_scale, double output_scale, int32_t output_zero_point,
                       int input_bits, double eps, LayerNormQuantized* out);

}  // namespace vedet::quant
