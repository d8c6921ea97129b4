// Implementation of the float kernels; included by one .cc per instruction set, which defines
// VEDET_FP_ISA (the name suffix) and renames Eigen's namespace so that no template instance
// compiled with one ISA's flags can be merged with another's by the linker.
#ifndef VEDET_FP_ISA
#error "define VEDET_FP_ISA before including float_kernels_impl.h"
#endif

#define VEDET_CAT2(a, b) a##b
#define VEDET_CAT(a, b) VEDET_CAT2(a, b)
#define Eigen VEDET_CAT(Eigen_, VEDET_FP_ISA)

#include <Eigen/Core>
#include <cmath>
#include <unsupported/Eigen/SpecialFunctions>

#include "float_kernels.h"

namespace vedet {
namespace fp {
namespace VEDET_CAT(isa_, VEDET_FP_ISA) {
namespace {

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Stride = Eigen::OuterStride<>;
using ConstRowMap = Eigen::Map<const RowMat, 0, Stride>;
using RowMap = Eigen::Map<RowMat, 0, Stride>;
using ConstVec = Eigen::Map<const Eigen::RowVectorXf>;

void linear(const float* x, int rows, int in, int ldx, const float* w, const float* b, int out,
            float* y, int ldy, Act act) {
  ConstRowMap X(x, rows, in, Stride(ldx));
  ConstRowMap W(w, out, in, Stride(in));
  RowMap Y(y, rows, out, Stride(ldy));
  Y.noalias() = X * W.transpose();
  if (b) Y.rowwise() += ConstVec(b, out);
  if (act == Act::kRelu) {
    Y = Y.cwiseMax(0.f);
  } else if (act == Act::kGelu) {
    // exact GELU: 0.5 x (1 + erf(x / sqrt 2))
    for (int r = 0; r < rows; ++r) {
      auto row = Y.row(r).array();
      row = 0.5f * row * (1.f + (row * float(M_SQRT1_2)).erf());
    }
  }
}

void add_layernorm(float* x, const float* res, int rows, int c, const float* gamma,
                   const float* beta) {
  ConstVec g(gamma, c), bt(beta, c);
  for (int r = 0; r < rows; ++r) {
    Eigen::Map<Eigen::RowVectorXf> row(x + static_cast<size_t>(r) * c, c);
    if (res) row += ConstVec(res + static_cast<size_t>(r) * c, c);
    const float mean = row.mean();
    row.array() -= mean;
    const float var = row.squaredNorm() / c;
    row *= 1.f / std::sqrt(var + 1e-5f);
    row = row.cwiseProduct(g) + bt;
  }
}

void attention(const float* q, int ldq, int rows, const float* k, const float* v, int ldk,
               int tokens, int hd, float* out, int ldo, float* scratch) {
  ConstRowMap Q(q, rows, hd, Stride(ldq));
  float* s_buf = scratch;
  float* acc_buf = s_buf + static_cast<size_t>(rows) * kAttentionBlock;
  float* m_buf = acc_buf + static_cast<size_t>(rows) * hd;
  float* l_buf = m_buf + rows;
  RowMap Acc(acc_buf, rows, hd, Stride(hd));
  Acc.setZero();
  for (int r = 0; r < rows; ++r) {
    m_buf[r] = -INFINITY;
    l_buf[r] = 0.f;
  }
  for (int t0 = 0; t0 < tokens; t0 += kAttentionBlock) {
    const int n = std::min(kAttentionBlock, tokens - t0);
    ConstRowMap K(k + static_cast<size_t>(t0) * ldk, n, hd, Stride(ldk));
    ConstRowMap V(v + static_cast<size_t>(t0) * ldk, n, hd, Stride(ldk));
    RowMap S(s_buf, rows, n, Stride(kAttentionBlock));
    S.noalias() = Q * K.transpose();
    // Online softmax: keep the running max m and sum l; rescale what was accumulated.
    for (int r = 0; r < rows; ++r) {
      auto srow = S.row(r).array();
      const float m_new = std::max(m_buf[r], srow.maxCoeff());
      const float rescale = std::exp(m_buf[r] - m_new);
      srow = (srow - m_new).exp();
      l_buf[r] = l_buf[r] * rescale + srow.sum();
      m_buf[r] = m_new;
      Acc.row(r) *= rescale;
    }
    Acc.noalias() += S * V;
  }
  RowMap O(out, rows, hd, Stride(ldo));
  for (int r = 0; r < rows; ++r) O.row(r) = Acc.row(r) / l_buf[r];
}

}  // namespace

const FloatKernels& table() {
  static const FloatKernels k = {VEDET_CAT(VEDET_FP_NAME_, VEDET_FP_ISA), linear, add_layernorm,
                                 attention};
  return k;
}

}  // namespace VEDET_CAT(isa_, VEDET_FP_ISA)

const FloatKernels& VEDET_CAT(float_kernels_, VEDET_FP_ISA)() {
  return VEDET_CAT(isa_, VEDET_FP_ISA)::table();
}

}  // namespace fp
}  // namespace vedet

#undef Eigen
