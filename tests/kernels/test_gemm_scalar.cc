// The reference int8 GEMMs against a plain computation on the unpacked weights with the
// rounding rule evaluated independently (long double floor of acc*M/2^n + 1/2), on every edge
// shape: K below, at and above the packing group and block, partial output blocks, single rows.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "../../runtime/src/kernels/gemm.h"

namespace vedet {
namespace kernels {
namespace {

int64_t round_rule(int64_t x, int32_t m, int n) {
  const long double v = static_cast<long double>(x) * m / std::ldexp(1.0L, n);
  return static_cast<int64_t>(std::floor(v + 0.5L));
}

struct Case {
  int m, k, n;
};

std::vector<Case> edge_cases() {
  std::vector<Case> cs;
  for (int k : {1, 3, 4, 5, 15, 16, 17, 63, 64, 65, 256, 257})
    for (int n : {1, 15, 16, 17, 33})
      for (int m : {1, 3}) cs.push_back({m, k, n});
  cs.push_back({7, 2048, 40});
  return cs;
}

TEST(PackWeights, RoundTripsAndPadsWithZeros) {
  std::mt19937 g(1);
  for (const Case& c : edge_cases()) {
    std::vector<int8_t> w(static_cast<size_t>(c.n) * c.k);
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(g() % 255) - 127);
    std::vector<int8_t> packed(packed_weight_bytes(c.n, c.k), 99);
    pack_weights_s8(w.data(), c.n, c.k, packed.data());
    long sum_packed = 0, sum_w = 0;
    for (int o = 0; o < c.n; ++o)
      for (int i = 0; i < c.k; ++i)
        ASSERT_EQ(packed_weight_at(packed.data(), c.k, o, i), w[static_cast<size_t>(o) * c.k + i]);
    for (int8_t v : packed) sum_packed += v;
    for (int8_t v : w) sum_w += v;
    EXPECT_EQ(sum_packed, sum_w) << "padding must be zero";
  }
}

TEST(GemmScalar, Int32AccumulatorsEqualPlainLoops) {
  std::mt19937 g(2);
  for (const Case& c : edge_cases()) {
    const int lda = c.k + 3, ldc = c.n + 2;
    std::vector<int8_t> a(static_cast<size_t>(c.m) * lda), w(static_cast<size_t>(c.n) * c.k);
    for (auto& v : a) v = static_cast<int8_t>(static_cast<int>(g() % 256) - 128);
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(g() % 255) - 127);
    std::vector<int8_t> packed(packed_weight_bytes(c.n, c.k));
    pack_weights_s8(w.data(), c.n, c.k, packed.data());
    std::vector<int32_t> out(static_cast<size_t>(c.m) * ldc, 7);
    gemm_s8s8_s32_scalar(a.data(), c.m, c.k, lda, packed.data(), c.n, out.data(), ldc);
    for (int r = 0; r < c.m; ++r)
      for (int o = 0; o < c.n; ++o) {
        int64_t s = 0;
        for (int i = 0; i < c.k; ++i) s += int64_t(a[r * lda + i]) * w[static_cast<size_t>(o) * c.k + i];
        ASSERT_EQ(out[r * ldc + o], s) << c.m << "x" << c.k << "x" << c.n;
      }
  }
}

TEST(GemmScalar, RequantisedOutputFollowsTheRoundingRule) {
  std::mt19937 g(3);
  std::uniform_real_distribution<double> scale(1e-5, 0.02);
  for (const Case& c : edge_cases()) {
    const int lda = c.k, ldc = c.n + 1;
    std::vector<int8_t> a(static_cast<size_t>(c.m) * lda), w(static_cast<size_t>(c.n) * c.k);
    for (auto& v : a) v = static_cast<int8_t>(static_cast<int>(g() % 256) - 128);
    for (auto& v : w) v = static_cast<int8_t>(static_cast<int>(g() % 255) - 127);
    std::vector<int8_t> packed(packed_weight_bytes(c.n, c.k));
    pack_weights_s8(w.data(), c.n, c.k, packed.data());
    std::vector<int32_t> bias(c.n);
    std::vector<quant::QuantMultiplier> mult(c.n);
    for (int o = 0; o < c.n; ++o) {
      bias[o] = static_cast<int32_t>(g() % 20001) - 10000;
      mult[o] = quant::quantize_multiplier(scale(g));
    }
    for (int relu = 0; relu < 2; ++relu) {
      RequantParams p;
      p.bias = bias.data();
      p.multiplier = mult.data();
      p.out_zero_point = -5;
      p.out_min = relu ? -5 : -128;
      std::vector<int8_t> out(static_cast<size_t>(c.m) * ldc, 55);
      gemm_s8s8_requant_scalar(a.data(), c.m, c.k, lda, packed.data(), c.n, p, out.data(), ldc);
      for (int r = 0; r < c.m; ++r)
        for (int o = 0; o < c.n; ++o) {
          int64_t s = bias[o];
          for (int i = 0; i < c.k; ++i) s += int64_t(a[r * lda + i]) * w[static_cast<size_t>(o) * c.k + i];
          int64_t q = round_rule(s, mult[o].multiplier(), mult[o].right_shift()) + p.out_zero_point;
          q = std::max<int64_t>(p.out_min, std::min<int64_t>(127, q));
          ASSERT_EQ(out[r * ldc + o], q) << c.m << "x" << c.k << "x" << c.n << " relu " << relu;
        }
      for (int r = 0; r < c.m; ++r) EXPECT_EQ(out[r * ldc + c.n], 55) << "stride respected";
    }
  }
}

}  // namespace
}  // namespace kernels
}  // namespace vedet
