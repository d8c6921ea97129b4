// Weight rounding that minimises a layer's output error on the calibration inputs instead of
// the weights' own rounding error (GPTQ: Frantar et al., "GPTQ: Accurate Post-Training
// Quantization for Generative Pre-trained Transformers", ICLR 2023). Host side only: the model
// file and the kernels are unchanged, only which int8 value each weight gets.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace vedet {

class ThreadPool;

// Accumulates H = sum over input rows x of x x^T (k x k, double).
class InputGram {
 public:
  explicit InputGram(int k = 0) : k_(k), h_(static_cast<size_t>(k) * k, 0.0) {}
  int k() const { return k_; }
  int64_t rows() const { return rows_; }
  // n values = n / k rows of k inputs.
  void add(const float* x, size_t n);
  const std::vector<double>& matrix() const { return h_; }
  // U (k x k row-major, upper triangular) with (H + damp * mean(diag H) * I)^-1 = U^T U,
  // computed once and kept until the next add (every linear reading this input shares it);
  // null when the damped matrix is not positive definite or nothing was added.
  const std::vector<double>* inverse_factor(double damp) const;

 private:
  int k_ = 0;
  int64_t rows_ = 0;
  std::vector<double> h_;
  mutable std::shared_ptr<std::vector<double>> factor_;
  mutable double factor_damp_ = 0;
};

// Rounds w (n x k row-major, float) to int8 with the given per-row scales, column by column,
// pushing each column's rounding error onto the later columns through the inverse of
// H + damp * mean(diag H) * I (the GPTQ update). Returns false (q untouched) when the damped
// matrix is not positive definite. Rows are independent: with a pool they are split across its
// threads, with the same result for any number of threads.
bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, std::vector<int8_t>* q,
                ThreadPool* pool = nullptr);
// The same to integers in [-qmax, qmax] (qmax <= 32767: the 12-bit int16 weights use 2047).
bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, int32_t qmax, std::vector<int16_t>* q,
                ThreadPool* pool = nullptr);

}  // namespace vedet
