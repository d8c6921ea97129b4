// Every float kernel table this CPU runs, against plain double-precision references, on
// shapes below, at and above the attention tile.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "float_kernels.h"

namespace vedet {
namespace fp {
namespace {

std::vector<const FloatKernels*> tables() {
  std::vector<const FloatKernels*> t;
  for (const char* n : {"generic", "avx2", "avx512"})
    if (const FloatKernels* k = select_float_kernels(n)) t.push_back(k);
    else std::printf("float kernels %s: not supported by this CPU, skipped\n", n);
  return t;
}

std::vector<float> randn(size_t n, unsigned seed, float scale = 1.f) {
  std::mt19937 g(seed);
  std::normal_distribution<float> d(0.f, scale);
  std::vector<float> v(n);
  for (float& x : v) x = d(g);
  return v;
}

TEST(FloatKernels, LinearMatchesDoubleReference) {
  for (const FloatKernels* k : tables()) {
    for (Act act : {Act::kNone, Act::kRelu, Act::kGelu}) {
      for (int rows : {1, 5, 64}) {
        const int in = 37, out = 19, ldx = 40, ldy = 23;
        auto x = randn(static_cast<size_t>(rows) * ldx, 1);
        auto w = randn(static_cast<size_t>(out) * in, 2, 0.3f);
        auto b = randn(out, 3);
        std::vector<float> y(static_cast<size_t>(rows) * ldy, 123.f);
        k->linear(x.data(), rows, in, ldx, w.data(), b.data(), out, y.data(), ldy, act);
        for (int r = 0; r < rows; ++r) {
          for (int o = 0; o < out; ++o) {
            double s = b[o];
            for (int i = 0; i < in; ++i) s += double(x[r * ldx + i]) * w[o * in + i];
            if (act == Act::kRelu) s = std::max(0.0, s);
            if (act == Act::kGelu) s = 0.5 * s * (1 + std::erf(s / std::sqrt(2.0)));
            EXPECT_NEAR(y[r * ldy + o], s, 1e-4 * (1 + std::abs(s))) << k->name;
          }
          for (int o = out; o < ldy; ++o) EXPECT_EQ(y[r * ldy + o], 123.f);  // stride respected
        }
      }
    }
  }
}

TEST(FloatKernels, AddLayerNormMatchesReference) {
  for (const FloatKernels* k : tables()) {
    const int rows = 3, c = 48;
    auto x = randn(rows * c, 4, 3.f);
    auto res = randn(rows * c, 5);
    auto g = randn(c, 6);
    auto b = randn(c, 7);
    auto y = x;
    k->add_layernorm(y.data(), res.data(), rows, c, g.data(), b.data());
    for (int r = 0; r < rows; ++r) {
      double mean = 0, var = 0;
      for (int i = 0; i < c; ++i) mean += double(x[r * c + i]) + res[r * c + i];
      mean /= c;
      for (int i = 0; i < c; ++i) {
        const double d = double(x[r * c + i]) + res[r * c + i] - mean;
        var += d * d;
      }
      var /= c;
      for (int i = 0; i < c; ++i) {
        const double e = (double(x[r * c + i]) + res[r * c + i] - mean) / std::sqrt(var + 1e-5) *
                             g[i] + b[i];
        EXPECT_NEAR(y[r * c + i], e, 1e-4) << k->name;
      }
    }
  }
}

TEST(FloatKernels, StreamingAttentionEqualsFullSoftmax) {
  for (const FloatKernels* k : tables()) {
    for (int tokens : {1, 7, kAttentionBlock - 1, kAttentionBlock, kAttentionBlock + 1, 700}) {
      const int rows = 5, hd = 8, ldq = 16, ldk = 24, ldo = 12;
      auto q = randn(rows * ldq, 8, 1.5f);
      auto kk = randn(static_cast<size_t>(tokens) * ldk, 9, 1.5f);
      auto v = randn(static_cast<size_t>(tokens) * ldk, 10);
      std::vector<float> out(rows * ldo, 0.f);
      std::vector<float> scratch(rows * (kAttentionBlock + hd + 2));
      k->attention(q.data(), ldq, rows, kk.data(), v.data(), ldk, tokens, hd, out.data(), ldo,
                   scratch.data());
      for (int r = 0; r < rows; ++r) {
        std::vector<double> s(tokens);
        double mx = -1e300;
        for (int t = 0; t < tokens; ++t) {
          double d = 0;
          for (int i = 0; i < hd; ++i) d += double(q[r * ldq + i]) * kk[t * ldk + i];
          s[t] = d;
          mx = std::max(mx, d);
        }
        double sum = 0;
        for (double& e : s) sum += (e = std::exp(e - mx));
        for (int i = 0; i < hd; ++i) {
          double o = 0;
          for (int t = 0; t < tokens; ++t) o += s[t] / sum * v[t * ldk + i];
          EXPECT_NEAR(out[r * ldo + i], o, 2e-5) << k->name << " tokens " << tokens;
        }
      }
    }
  }
}

TEST(FloatKernels, UnknownNameIsRefused) {
  EXPECT_EQ(select_float_kernels("sse9"), nullptr);
  EXPECT_NE(select_float_kernels("auto"), nullptr);
  EXPECT_NE(select_float_kernels("generic"), nullptr);
}

}  // namespace
}  // namespace fp
}  // namespace vedet
