// Integer softmax for attention, in one pass over fixed key tiles.
//
// Semantics ("one-pass": the keys of a row are taken in order, in tiles of kSoftmaxKeyTile = T
// consecutive keys, the last one possibly shorter; T is a constant of the model file)
//   scores    x_j : int32 in score units, real value s * x_j (s = score_scale, the Q*K^T
//                   accumulator scale times 1/sqrt(head_dim), as the caller defines it)
//   running max   M_t = max(M_{t-1}, max_{j in tile t} x_j),  M_{-1} = INT32_MIN
//   e_j           = softmax_exp(x_j, M_t) for j in tile t: softmax_exp2(-u_j, P) with
//                   u_j = requantize(clamp(x_j - M_t, INT32_MIN, 0), to_exp2)  (Q5.26, base 2)
//                   to_exp2 = quantize_multiplier(s * log2(e) * 2^26)
//                 so e_j ~= P * exp(s (x_j - M_t)); the tile's maximum, if it is the running
//                 one, gets exactly P.
//   rescale       f_t = softmax_rescale_factor(M_{t-1}, M_t) = exp2_neg_q26(requantize(
//                   clamp(M_{t-1} - M_t, INT32_MIN, 0), to_exp2))  (Q1.30; 2^30 when the max
//                   did not grow, ~0 for the first tile)
//   sums          l_t   = softmax_rescale(l_{t-1}, f_t) + sum_{j in t} e_j                (int64)
//                 a_t,i = softmax_rescale(a_{t-1,i}, f_t) + sum_{j in t} e_j v_j,i        (int64)
//                   softmax_rescale(a, f) = rounding_shift_right(a f, 30), exact in 64 bits
//   output        out_i = requantize_i64(a_i, softmax_output_multiplier(l, s_v / s_out)) + zp
//                   with l, a the sums after the last tile.
// Each key is scored once (Q K^T is computed once per pair). When the running max grows, the
// sums of the earlier tiles are scaled down by the fixed-point 2^-(growth), rounded once by the
// one rounding rule; the e_j of a tile are quantised relative to the max known at that tile.
// The tile size and the key order are part of the definition, so every backend and thread
// count gives the same bits (threads split queries and heads, never the keys of a row). A row
// of at most T keys is one tile: f = ~0 on zero sums, and the result is the plain softmax over
// the row's maximum (softmax_row_full).
// Error against the exact softmax, beyond that of the per-key e_j: each rescale rounds the
// sums by at most 1/2 unit (an output error of <= 1/2 base / l <= 1/(2P) base units, l >= P
// as the row's maximum key keeps e = P), and f_t has the exponential's relative error (< 2^-29
// + 1 lsb of Q1.30); the weights of earlier tiles keep more precision than when quantised
// against the final max (their e_j were rounded relative to a smaller M). Measured:
// tests/quant/test_softmax.cc AgainstFloatSoftmax and quant/README.md.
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

// The normative per-element function: e_j for score x given the running maximum M_t.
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

// One tile over a whole row of n >= 0 scores: e[j] = softmax_exp(scores[j], max) and the
// normaliser (the one-pass result when n <= kSoftmaxKeyTile). Output type: uint8_t / int8_t need
// prob_one <= 255 / 127, int16_t <= 32767.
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

// The key tile of the definition above (the model file's attention_key_tile).
constexpr int kSoftmaxKeyTile = 256;

// f_t of the recipe: 2^-(growth of the max) in Q1.30, 2^30 exactly when new_max <= old_max.
inline int32_t softmax_rescale_factor(int32_t old_max, int32_t new_max, const SoftmaxParams& p) {
  const int64_t d = clamp_i64(int64_t(old_max) - new_max, INT32_MIN, 0);
  return exp2_neg_q26(requantize(int32_t(d), p.to_exp2));
}

// rounding_shift_right(a f, 30) for |a| < 2^62 and f in [0, 2^30], without a 128-bit product:
// a = h 2^32 + lo (lo unsigned) gives a f / 2^30 = 4 h f + lo f / 2^30, and only the second
// term needs rounding (4 h f is an integer; lo f + 2^29 < 2^63).
inline int64_t softmax_rescale(int64_t a, int32_t f) {
  const int64_t h = a >> 32;
  const uint64_t lo = uint64_t(a) & 0xffffffffu;
  return 4 * h * f + int64_t((lo * uint64_t(f) + (uint64_t(1) << 29)) >> 30);
}

// The rescale step of the recipe for one row, as a kernel keeps it: takes a tile's maximum into
// *row_max and, when that grows, rescales the row's l (*sum) and its n sums of e_j v_j (acc) by
// f_t (skipped when f_t = 2^30, the identity). True when the maximum grew.
inline bool softmax_take_tile_max(int32_t tile_max, const SoftmaxParams& p, int32_t* row_max,
                                  int64_t* sum, int64_t* acc, int n) {
  if (tile_max <= *row_max) return false;
  const int32_t f = softmax_rescale_factor(*row_max, tile_max, p);
  *row_max = tile_max;
  if (f != kExpOne) {
    *sum = softmax_rescale(*sum, f);
    for (int i = 0; i < n; ++i) acc[i] = softmax_rescale(acc[i], f);
  }
  return true;
}

// State of one row over its tiles. Usage, tiles of kSoftmaxKeyTile keys in order:
//   OnePassSoftmax s(params);
//   for each tile: f = s.begin_tile(scores_of_tile, width);   // running max, l rescaled
//                  if (f != kExpOne) acc_i = softmax_rescale(acc_i, f) for every i
//                  s.exp_tile(scores_of_tile, width, e_tile); // e_j, l += sum e_j
//                  acc += e_tile * V_tile                     // (the caller's GEMM)
//   out = requantize_i64(acc, softmax_output_multiplier(s.sum(), base)) + zp_out
class OnePassSoftmax {
 public:
  explicit OnePassSoftmax(const SoftmaxParams& p) : params_(p) {}

  void reset() { state_ = SoftmaxRowResult(); }

  // Takes the tile's maximum into the running one and rescales l; returns f_t.
  int32_t begin_tile(const int32_t* scores, int64_t n) {
    int32_t m = state_.max;
    for (int64_t j = 0; j < n; ++j) {
      if (scores[j] > m) m = scores[j];
    }
    const int32_t f = softmax_rescale_factor(state_.max, m, params_);
    state_.max = m;
    if (f != kExpOne) state_.sum = softmax_rescale(state_.sum, f);
    return f;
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
