// Integer softmax: full-row reference and the normaliser multiplier (see softmax.h).
#include "vedet/quant/softmax.h"

#include "vedet/quant/fixed_recip.h"

namespace vedet::quant {
namespace {

template <typename T>
SoftmaxRowResult row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p, T* e) {
  SoftmaxRowResult r;
  for (int64_t j = 0; j < n; ++j) {
    if (scores[j] > r.max) r.max = scores[j];
  }
  for (int64_t j = 0; j < n; ++j) {
    const int32_t v = softmax_exp(scores[j], r.max, p);
    e[j] = T(v);
    r.sum += v;
  }
  return r;
}

template <typename T>
void rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p, T* e,
               SoftmaxRowResult* results) {
  for (int64_t r = 0; r < rows; ++r) {
    results[r] = row_full(scores + r * cols, cols, p, e + r * cols);
  }
}

}  // namespace

SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  uint8_t* e) {
  return row_full(scores, n, p, e);
}
SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  int8_t* e) {
  return row_full(scores, n, p, e);
}
SoftmaxRowResult softmax_row_full(const int32_t* scores, int64_t n, const SoftmaxParams& p,
                                  int16_t* e) {
  return row_full(scores, n, p, e);
}

void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       uint8_t* e, SoftmaxRowResult* results) {
  rows_full(scores, rows, cols, p, e, results);
}
void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       int8_t* e, SoftmaxRowResult* results) {
  rows_full(scores, rows, cols, p, e, results);
}
void softmax_rows_full(const int32_t* scores, int64_t rows, int64_t cols, const SoftmaxParams& p,
                       int16_t* e, SoftmaxRowResult* results) {
  rows_full(scores, rows, cols, p, e, results);
}

QuantMultiplier softmax_output_multiplier(int64_t sum, QuantMultiplier base) {
  if (sum <= 0 || base.is_zero()) return QuantMultiplier();
  const FixedPoint r = fixed_reciprocal(sum);  // 1/l = m_r * 2^-e_r
  // base / l = (M_b * m_r) * 2^-(n_b + e_r), with M_b * m_r in [2^60, 2^62).
  const int64_t prod = int64_t(base.multiplier()) * r.mantissa;
  const int drop = prod >= (int64_t(1) << 61) ? 31 : 30;  // keep the top 31 bits
  int64_t m = rounding_shift_right(prod, drop);            // [2^30, 2^31]
  int n = base.right_shift() + r.exponent - drop;
  if (m == (int64_t(1) << 31)) {
    m = int64_t(1) << 30;
    n -= 1;
  }
  // n > 62: the value is below 2^-32, for which every int32 accumulator rounds to 0.
  if (n > QuantMultiplier::kMaxRightShift) return QuantMultiplier();
  // n >= 1 whenever base < 2^29 (prepare_softmax_output) since l >= 1; saturate otherwise.
  if (n < QuantMultiplier::kMinRightShift) {
    return QuantMultiplier::make_unchecked(QuantMultiplier::kMaxMultiplier, 31 - 1);
  }
  return QuantMultiplier::make_unchecked(int32_t(m), 31 - n);
}

}  // namespace vedet::quant
