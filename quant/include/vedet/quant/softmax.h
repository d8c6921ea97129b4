// Integer softmax for attention, streamed over key tiles with results independent of tiling.
//
// Semantics ("two-pass": every output is a function of the row's FINAL maximum only)
//   scores    x_j : int32 in score units, real value s * x_j (s = score_scale, the Q*K^T
//                   accumulator scale times 1/sqrt(head_dim), as the caller defines it)
//   max       m   = max_j x_j over the whole row
//   e_j           = softmax_exp2(-t_j, P)  (P 2^(t_j / 2^26) rounded, below)  in [0, P]
//                   t_j = requantize(clamp(x_j - m, INT32_MIN, 0), to_exp2)  (Q5.26, base 2)
//                   to_exp2 = quantize_multiplier(s * log2(e) * 2^26)
//                 so e_j ~= P * exp(s (x_j - m)); the row maximum gets exactly P.
//   l             = sum_j e_j (int64, exact)
//   probability   p_j = e_j / l (not materialised: e_j are the unnormalised probabilities fed
//                 to the P*V GEMM with scale 1/l, and the GEMM result acc = sum_j e_j v_j is
//                 requantised once by softmax_output_multiplier(l, s_v / s_out)).
//
// Why two-pass and not the usual online rescale: the e_j fed to the P*V GEMM are quantised to
// a few bits RELATIVE TO THE CURRENT MAX. When the max grows by d, the exact new values would
// be round(P 2^(t - d)), which is not a function of the stored round(P 2^t) and of d (and the
// P*V accumulator only holds sum e_j v_j). Any rescale by exp(m_old - m_new) would therefore
// make the result depend on where the tiles start, and the streamed result could not match the
// full-row one bit for bit. Defining everything from the final max makes tiling irrelevant by
// construction: the max is associative, every e_j depends only on (x_j, m), and l is an exact
// integer sum. The cost is one extra pass over the keys to find m (Q*K^T computed twice, no
// extra memory: StreamingSoftmax holds one int32 and one int64 per row).
//
// Choice of P (measured, tests/quant/test_softmax.cc AgainstFloatSoftmax, quant/README.md):
// every key whose weight is below 1/(2P) of the row maximum gets e_j = 0, i.e. keys more than
// ln(2P) logits below the max are dropped: 5.5 logits for P = 127, 6.2 for 255, 11.1 for 32767.
// On long rows with a moderate spread of logits this loses a large part of the probability
// mass with 8-bit e_j (up to ~40% measured for P = 127, up to 7 output steps of error) and
// almost none with P = 32767 (int16 e_j: < 0.3% of the mass, output within one step).
//   * P = 32767 (recommended, the default): e_j int16; the P*V product is int16 x int8 ->
//     int32 (AVX2 vpmaddwd, AVX-512 vpdpwssd, NEON smlal: exact, no saturation); an int32
//     partial sum holds 512 keys (512 * 32767 * 128 < 2^31), so accumulate tiles of <= 512 keys
//     into an int64 and finish with requantize_i64_to_int8.
//   * P = 127: e_j is a valid int8 AND uint8, so P*V is a plain int8 GEMM on every ISA (AVX2
//     vpmaddubsw cannot saturate: 2 * 127 * 128 < 32768). Only where 8-bit accuracy is enough.
//   * P = 255: u8 x s8 products (VNNI vpdpbusd, i8mm usdot; AVX2 vpmaddubsw CAN saturate).
// Whatever is chosen must be the same on every ISA (it is part of the model).
//
// Masked keys: do not pass them, or pass INT32_MIN (e_j = 0 unless every key is masked).
// Requirements checked by prepare_softmax: 2^-26 <= s * log2(e) < 16 (so that a difference of
// 2^31 score units always gives e_j = 0 and the clamp above never changes a result).
#pragma once

#include <cstdint>

#include "vedet/quant/fixed_exp.h"
#include "vedet/quant/requant.h"

namespace vedet::quant {

struct SoftmaxParams {
  QuantMultiplier to_exp2;  // score units -> Q5.26 base-2 exponent (s * log2(e) * 2^26)
  int32_t prob_one = 32767;  // P: e_j at the row maximum, in [1, 32767]
};

// Host side: builds the parameters; false when score_scale or prob_one is out of range.
bool prepare_softmax(double score_scale, int32_t prob_one, SoftmaxParams* out);

// ---- The softmax's exponential: P 2^-x in 32-bit lanes (normative) --------------------------
// For u in [0, 2^31] (x = u / 2^26: Q5.26, base 2) and P in [1, 32767]:
//   k = u >> 26, j = (u >> 21) & 31, r = (u >> 5) & 0xffff      (x = k + j / 32 + r / 2^21)
//   lin = (r * kSoftmaxLn2Q16) >> 7          r ln2 / 2^21 in Q.30 (the product < 2^32, unsigned)
//   p30 = 2^30 - lin + (((lin >> 14)^2) >> 3)   2^(-r / 2^21) = 1 - y + y^2 / 2 - ..., y < 0.022
//   p16 = (p30 + 2^13) >> 14                 Q.16, <= 2^16
//   prod = TP[j] * p16                       TP[j] = round(P 2^b 2^(-j/32)) < 2^16,
//                                            b = 16 - bit length of P; prod < 2^32
//   s = 15 + b + k;  e = s >= 32 ? 0 : ((prod >> s) + 1) >> 1     (= round(prod / 2^(s+1)))
// Every product fits an unsigned 32-bit lane (AVX2 / AVX-512 vpmulld, NEON mul), the table
// has 32 entries of 16 bits (one vpermi2d, or one NEON tbl on bytes), the shift is per lane.
// e(0) = P exactly. Error bound (asserted by tests/quant/test_softmax.cc, Exp2*, and over every
// u by tests/quant/exhaustive_main.cc): |e - P 2^-x| <= 1/2 + 2^-b + 4e-6 P (1.131 for
// P = 32767; measured 0.992), and e = 0 wherever P 2^-x < 0.45.
constexpr uint32_t kSoftmaxLn2Q16 = 45426;  // round(ln 2 * 2^16)

// b: P 2^b in [2^15, 2^16).
inline int softmax_table_shift(int32_t prob_one) {
  return 16 - (highest_bit(static_cast<uint64_t>(prob_one)) + 1);
}
// TP[j] = round(P 2^b 2^(-j/32)) = round_half_up(P 2^b kExp2Table[2 j] / 2^31), j in [0, 32).
inline uint32_t softmax_table_entry(int32_t prob_one, int j) {
  const uint64_t pb = uint64_t(prob_one) << softmax_table_shift(prob_one);
  return uint32_t((pb * detail::kExp2Table[2 * j] + (uint64_t(1) << 30)) >> 31);
}

// e = P 2^(-u / 2^26), the recipe above.
inline int32_t softmax_exp2(uint32_t u, int32_t prob_one) {
  const uint32_t k = u >> 26, j = (u >> 21) & 31, r = (u >> 5) & 0xffff;
  const uint32_t lin = (r * kSoftmaxLn2Q16) >> 7;
  const uint32_t l16 = lin >> 14;
  const uint32_t p30 = (uint32_t(1) << 30) - lin + ((l16 * l16) >> 3);
  const uint32_t p16 = (p30 + (uint32_t(1) << 13)) >> 14;
  const uint32_t prod = softmax_table_entry(prob_one, int(j)) * p16;
  const uint32_t s = 15 + uint32_t(softmax_table_shift(prob_one)) + k;
  return s >= 32 ? 0 : int32_t(((prod >> s) + 1) >> 1);
}

// The normative per-element function: e_j for score x given the row's final maximum.
//   d = clamp(x - m, INT32_MIN, 0), t = requantize(d, to_exp2) (<= 0), e = softmax_exp2(-t, P)
inline int32_t softmax_exp(int32_t score, int32_t row_max, const SoftmaxParams& p) {
  const int64_t d = clamp_i64(int64_t(score) - row_max, INT32_MIN, 0);
  const int32_t t = requantize(int32_t(d), p.to_exp2);  // <= 0
  return softmax_exp2(uint32_t(-int64_t(t)), p.prob_one);
}

struct SoftmaxRowResult {
  int32_t max = INT32_MIN;  // row maximum (score units)
  int64_t sum = 0;          // l = sum of e_j
};

// Reference over a whole row of n >= 0 scores: e[j] = softmax_exp(scores[j], max) and the
// normaliser. Output type: uint8_t / int8_t need prob_one <= 255 / 127, int16_t <= 32767.
SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  uint8_t* e);
SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  int8_t* e);
SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  int16_t* e);

// Rows of a row-major matrix (row r at scores + r * cols, e + r * cols); results[rows].
void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       uint8_t* e, SoftmaxRowResult* results);
void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       int8_t* e, SoftmaxRowResult* results);
void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       int16_t* e, SoftmaxRowResult* results);

// Streaming state of one row. Usage, with the keys split into tiles of any widths (the two
// passes may even use different tilings):
//   StreamingSoftmax s(params);
//   for each tile: s.observe(scores_of_tile, width);          // pass 1: running max
//   for each tile: s.exp_tile(scores_of_tile, width, e_tile); // pass 2: e_j, running sum l
//                  acc += e_tile * V_tile                     //          (the caller's GEMM)
//   out = requantize_i64_to_int8(acc, softmax_output_multiplier(s.sum(), base), zp_out)
// The e_j, the sum and the output multiplier equal softmax_row_full's, bit for bit.
class StreamingSoftmax {
 public:
  explicit StreamingSoftmax(const SoftmaxParams& p) : params_(p) {}

  void reset() { state_ = SoftmaxRowResult(); }

  void observe(const int32_t* scores, int64_t n) {
    for (int64_t j = 0; j < n; ++j) {
      if (scores[j] > state_.max) state_.max = scores[j];
    }
  }

  void exp_tile(const int32_t* scores, int64_t n, uint8_t* e) { exp_tile_impl(scores, n, e); }
  void exp_tile(const int32_t* scores, int64_t n, int8_t* e) { exp_tile_impl(scores, n, e); }
  void exp_tile(const int32_t* scores, int64_t n, int16_t* e) { exp_tile_impl(scores, n, e); }

  int32_t max() const { return state_.max; }
  int64_t sum() const { return state_.sum; }
  const SoftmaxRowResult& result() const { return state_; }

 private:
  template <typename T>
  void exp_tile_impl(const int32_t* scores, int64_t n, T* e) {
    for (int64_t j = 0; j < n; ++j) {
      const int32_t v = softmax_exp(scores[j], state_.max, params_);
      e[j] = T(v);
      state_.sum += v;
    }
  }

  SoftmaxParams params_;
  SoftmaxRowResult state_;
};

// The multiplier that turns acc = sum_j e_j v_j (int32, v_j the value's integer minus its zero
// point) into output units: (s_v / s_out) / l, given base = quantize_multiplier(s_v / s_out).
// Integer only: 1/l from fixed_reciprocal, then M = round_half_up(M_base * m_recip / 2^(30|31))
// (a rounding of the multiplier, not of the data: the data is rounded once, by requantize).
// Relative error vs (s_v/s_out)/l: <= 2^-29. l <= 0 (empty row) gives the zero multiplier.
// Preconditions: base < 2^29 (checked by prepare_softmax_output), and base / l >= 2^-32 for
// every row, i.e. base >= keys * prob_one * 2^-32 (checked by whoever knows the number of keys:
// the converter and the model loader); below that the result is the zero multiplier although
// the int64 accumulator could still round to a nonzero output.
QuantMultiplier softmax_output_multiplier(int64_t sum, QuantMultiplier base);

// Host side: base = quantize_multiplier(value_scale / out_scale); false unless it is < 2^29.
bool prepare_softmax_output(double value_scale, double out_scale, QuantMultiplier* base);

}  // namespace vedet::quant
