#include "gptq.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "vedet/quant/requant.h"
#include "vedet/thread_pool.h"

namespace vedet {

using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

void InputGram::add(const float* x, size_t n) {
  if (k_ <= 0) return;
  const Eigen::Index rows = static_cast<Eigen::Index>(n / static_cast<size_t>(k_));
  if (rows == 0) return;
  const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      xm(x, rows, k_);
  Eigen::Map<Eigen::MatrixXd> h(h_.data(), k_, k_);
  // In blocks, in double; H is symmetric, so only its lower triangle is accumulated (half the
  // work of the full product) and mirrored once at the end.
  const Eigen::Index block = 4096;
  for (Eigen::Index r0 = 0; r0 < rows; r0 += block) {
    const Eigen::Index nr = std::min(block, rows - r0);
    const Eigen::MatrixXd xb = xm.middleRows(r0, nr).cast<double>();
    h.selfadjointView<Eigen::Lower>().rankUpdate(xb.transpose());
  }
  h.triangularView<Eigen::StrictlyUpper>() = h.transpose();
  rows_ += rows;
  factor_.reset();
}

// U (upper triangular, row-major) with (H + damp * mean(diag H) * I)^-1 = U^T U. With J the
// reversal permutation and J H J = L L^T (lower Cholesky factor), H^-1 = (J L^-1 J)^T (J L^-1 J)
// and J L^-1 J is upper triangular with a positive diagonal: the Cholesky factor of H^-1 without
// forming H^-1 (one factorisation and one triangular solve instead of two and a full solve).
const std::vector<double>* InputGram::inverse_factor(double damp) const {
  if (factor_ && factor_damp_ == damp) return factor_->empty() ? nullptr : factor_.get();
  factor_ = std::make_shared<std::vector<double>>();
  factor_damp_ = damp;
  const int k = k_;
  if (k <= 0 || rows_ == 0) return nullptr;
  Eigen::MatrixXd h = Eigen::Map<const Eigen::MatrixXd>(h_.data(), k, k);
  double mean_diag = 0;
  for (int i = 0; i < k; ++i) mean_diag += h(i, i);
  mean_diag /= k;
  if (!(mean_diag > 0)) return nullptr;
  // Inputs that never vary carry no information: their weights are rounded plainly.
  for (int i = 0; i < k; ++i)
    if (h(i, i) == 0) h(i, i) = 1;
  h.diagonal().array() += damp * mean_diag;
  const Eigen::MatrixXd hr = h.reverse();  // J H J
  Eigen::LLT<Eigen::MatrixXd> llt(hr);
  if (llt.info() != Eigen::Success) return nullptr;
  Eigen::MatrixXd linv = Eigen::MatrixXd::Identity(k, k);
  llt.matrixL().solveInPlace(linv);
  factor_->resize(static_cast<size_t>(k) * k);
  Eigen::Map<RowMat>(factor_->data(), k, k) = linv.reverse().triangularView<Eigen::Upper>();
  for (double v : *factor_)
    if (!std::isfinite(v)) {
      factor_->clear();
      return nullptr;
    }
  return factor_.get();
}

bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, std::vector<int8_t>* q, ThreadPool* pool) {
  std::vector<int16_t> r;
  if (!gptq_round(w, n, k, row_scale, gram, damp, quant::kWeightMax, &r, pool)) return false;
  q->assign(r.begin(), r.end());
  return true;
}

bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, int32_t qmax, std::vector<int16_t>* q,
                ThreadPool* pool) {
  if (gram.k() != k || n <= 0) return false;
  const std::vector<double>* factor = gram.inverse_factor(damp);
  if (!factor) return false;
  const double* u = factor->data();
  std::vector<int16_t> out(static_cast<size_t>(n) * k);
  // Output rows are independent: each is rounded column by column, its error pushed onto its
  // later columns along U's row. Rows go in blocks that share each row of U while it is in
  // cache; a block's arithmetic does not depend on which thread runs it or on the others.
  constexpr int kRows = 16;
  const int blocks = (n + kRows - 1) / kRows;
  auto run_block = [&](int b, int) {
    const int o0 = b * kRows, rows = std::min(kRows, n - o0);
    std::vector<double> wd(static_cast<size_t>(rows) * k);
    for (int r = 0; r < rows; ++r)
      for (int i = 0; i < k; ++i)
        wd[static_cast<size_t>(r) * k + i] = w[static_cast<size_t>(o0 + r) * k + i];
    for (int i = 0; i < k; ++i) {
      const double* ui = u + static_cast<size_t>(i) * k;
      const double d = ui[i];
      for (int r = 0; r < rows; ++r) {
        double* wr = wd.data() + static_cast<size_t>(r) * k;
        const double s = row_scale[o0 + r];
        const int32_t qv = quant::quantize_value(wr[i], s, 0, -qmax, qmax);
        out[static_cast<size_t>(o0 + r) * k + i] = static_cast<int16_t>(qv);
        const double err = (wr[i] - qv * s) / d;
        for (int j = i + 1; j < k; ++j) wr[j] -= err * ui[j];
      }
    }
  };
  if (pool && blocks > 1)
    pool->parallel_for(blocks, run_block);
  else
    for (int b = 0; b < blocks; ++b) run_block(b, 0);
  *q = std::move(out);
  return true;
}

}  // namespace vedet
