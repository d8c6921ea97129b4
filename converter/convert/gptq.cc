#include "gptq.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>

#include "vedet/quant/requant.h"

namespace vedet {

void InputGram::add(const float* x, size_t n) {
  if (k_ <= 0) return;
  const Eigen::Index rows = static_cast<Eigen::Index>(n / static_cast<size_t>(k_));
  if (rows == 0) return;
  const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      xm(x, rows, k_);
  Eigen::Map<Eigen::MatrixXd> h(h_.data(), k_, k_);
  // In blocks, in double.
  const Eigen::Index block = 4096;
  for (Eigen::Index r0 = 0; r0 < rows; r0 += block) {
    const Eigen::Index nr = std::min(block, rows - r0);
    const Eigen::MatrixXd xb = xm.middleRows(r0, nr).cast<double>();
    h.noalias() += xb.transpose() * xb;
  }
  rows_ += rows;
}

bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, std::vector<int8_t>* q) {
  std::vector<int16_t> r;
  if (!gptq_round(w, n, k, row_scale, gram, damp, quant::kWeightMax, &r)) return false;
  q->assign(r.begin(), r.end());
  return true;
}

bool gptq_round(const float* w, int n, int k, const std::vector<double>& row_scale,
                const InputGram& gram, double damp, int32_t qmax, std::vector<int16_t>* q) {
  using Mat = Eigen::MatrixXd;
  Mat h = Eigen::Map<const Mat>(gram.matrix().data(), k, k);
  Mat wd = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
               w, n, k).cast<double>();
  // Inputs that never vary carry no information: their weights are rounded plainly.
  double mean_diag = 0;
  for (int i = 0; i < k; ++i) mean_diag += h(i, i);
  mean_diag /= k;
  if (!(mean_diag > 0)) return false;
  for (int i = 0; i < k; ++i)
    if (h(i, i) == 0) h(i, i) = 1;
  h.diagonal().array() += damp * mean_diag;
  Eigen::LLT<Mat> llt(h);
  if (llt.info() != Eigen::Success) return false;
  const Mat hinv = llt.solve(Mat::Identity(k, k));
  Eigen::LLT<Mat> llt_inv(hinv);
  if (llt_inv.info() != Eigen::Success) return false;
  const Mat u = llt_inv.matrixU();  // hinv = U^T U, U upper triangular
  std::vector<int16_t> out(static_cast<size_t>(n) * k);
  for (int i = 0; i < k; ++i) {
    const double d = u(i, i);
    for (int o = 0; o < n; ++o) {
      const double s = row_scale[o];
      const int32_t qv = quant::quantize_value(wd(o, i), s, 0, -qmax, qmax);
      out[static_cast<size_t>(o) * k + i] = static_cast<int16_t>(qv);
      const double err = (wd(o, i) - qv * s) / d;
      for (int j = i + 1; j < k; ++j) wd(o, j) -= err * u(i, j);
    }
  }
  *q = std::move(out);
  return true;
}

}  // namespace vedet
