// The LayerNorm kernel of every backend in this build (the Int8Kernels tables: x86 avx2,
// avxvnni, avx512vnni; ARM neon, dotprod, i8mm) against the scalar kernel, which defines the
// result (quant::layernorm; its accuracy against a double LayerNorm is tests/quant's). Byte
// equality on:
//   channels 1..40 (every tail of the 8-, 16- and 32-lane loops), 63..65, 127..129, 255..257,
//     511..513, 1000, 2047, 2048 (the int16 limit); 1 to 5 rows per call;
//   parameters from prepare_layernorm (realistic gammas, betas and scales) and raw ones over
//     the loader's whole accepted range: |G|, |B| <= 2^30, Fg in [0, 23], E in [0, 2^61],
//     zero points over int16;
//   rows: random full-range, Gaussian, constant (D = 0, with E = 0 the V = 1 clamp), all -32768
//     (every vpmaddwd pair sum is 2^31), one 32767 among -32768 (the largest |x - mean| / std,
//     sqrt(C - 1)), tiny values.
// Inputs, gammas and betas end at a page boundary followed by an inaccessible page (an over-read
// faults); outputs have guard elements before and after that must stay untouched; every call is
// repeated in place (out == in, as the kernels allow). A backend the CPU lacks is skipped by
// name.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "../../runtime/src/kernels/int8_kernels.h"
#include "page_guard.h"
#include "vedet/quant/layernorm.h"

namespace vedet {
namespace kernels {
namespace {

int64_t rand_range(std::mt19937_64& g, int64_t lo, int64_t hi) {
  return lo + static_cast<int64_t>(g() % static_cast<uint64_t>(hi - lo + 1));
}

std::vector<int> channel_counts() {
  std::vector<int> c;
  for (int i = 1; i <= 40; ++i) c.push_back(i);
  for (int i : {63, 64, 65, 127, 128, 129, 255, 256, 257, 511, 512, 513, 1000, 2047, 2048})
    c.push_back(i);
  return c;
}

// Parameters in the layout the kernels read, gammas and betas at a page end.
struct Params {
  quant::LayerNormParams p;
  std::string what;
  Guarded<int32_t> gamma, beta;
  explicit Params(int c) : gamma(size_t(c)), beta(size_t(c)) {}
};

// kind 0: prepare_layernorm with realistic values; 1: raw extremes; 2: raw uniform.
void fill_params(int c, int kind, std::mt19937_64& g, Params* out) {
  quant::LayerNormParams& p = out->p;
  p.channels = c;
  p.input_bits = 16;
  if (kind == 0) {
    std::normal_distribution<double> nd(0.0, 1.0);
    std::vector<float> gamma(static_cast<size_t>(c)), beta(static_cast<size_t>(c));
    for (int i = 0; i < c; ++i) {
      gamma[size_t(i)] = float((i % 7 == 3 ? -1.0 : 1.0) * (0.5 + std::fabs(nd(g))));
      beta[size_t(i)] = float(0.3 * nd(g));
    }
    const double in_scale = std::ldexp(1.0, int(rand_range(g, -14, -4)));
    const double out_scale = std::ldexp(1.0 + double(g() % 1000) / 1000.0, -12);
    const int32_t zp = int32_t(rand_range(g, -200, 200));
    quant::LayerNormQuantized q;
    if (!quant::prepare_layernorm(gamma.data(), beta.data(), c, in_scale, out_scale, zp, 16, 1e-5,
                                  &q))
      std::abort();
    std::copy(q.gamma.begin(), q.gamma.end(), out->gamma.data());
    std::copy(q.beta.begin(), q.beta.end(), out->beta.data());
    p.eps_term = q.eps_term;
    p.gamma_shift = q.gamma_shift;
    p.out_zero_point = q.out_zero_point;
    out->what = "prepared";
  } else {
    const int64_t lim = int64_t(1) << 30;
    for (int i = 0; i < c; ++i) {
      const bool edge = kind == 1 && i % 3 == 0;
      out->gamma[size_t(i)] = int32_t(edge ? (i % 2 ? lim : -lim) : rand_range(g, -lim, lim));
      out->beta[size_t(i)] =
          int32_t(edge ? (i % 4 ? -lim : lim) : rand_range(g, -lim, lim) >> (g() % 31));
    }
    const int64_t eps_choices[] = {0, 1, int64_t(1) << 61, rand_range(g, 0, int64_t(1) << 61),
                                   rand_range(g, 0, int64_t(1) << 30)};
    p.eps_term = eps_choices[g() % 5];
    p.gamma_shift = int32_t(kind == 1 ? (g() % 2 ? 0 : quant::kLayerNormMaxGammaShift)
                                      : rand_range(g, 0, quant::kLayerNormMaxGammaShift));
    p.out_zero_point = int32_t(kind == 1 ? (g() % 2 ? -32768 : 32767) : rand_range(g, -32768, 32767));
    out->what = kind == 1 ? "raw extremes" : "raw uniform";
  }
  p.gamma = out->gamma.data();
  p.beta = out->beta.data();
}

// Row kinds (see the file comment).
void fill_row(int16_t* x, int c, int kind, std::mt19937_64& g) {
  std::normal_distribution<double> nd(0.0, 1.0);
  const double spread = std::ldexp(1.0, int(rand_range(g, 0, 13)));
  for (int i = 0; i < c; ++i) {
    int64_t v = 0;
    switch (kind) {
      case 0: v = rand_range(g, -32768, 32767); break;
      case 1: v = std::llround(nd(g) * spread + double(rand_range(g, -100, 100))); break;
      case 2: v = 1234; break;
      case 3: v = -32768; break;
      case 4: v = i == c / 2 ? 32767 : -32768; break;
      default: v = rand_range(g, -1, 1); break;
    }
    x[i] = int16_t(std::min<int64_t>(32767, std::max<int64_t>(-32768, v)));
  }
}
constexpr int kRowKinds = 6;

class LayerNormKernels : public testing::TestWithParam<int> {};

TEST_P(LayerNormKernels, EqualsScalar) {
  const char* name = int8_backend_name(GetParam());
  const char* why = nullptr;
  const Int8Kernels* k = select_int8_kernels(name, &why);
  if (k == nullptr) GTEST_SKIP() << name << " skipped: " << (why ? why : "unavailable");
  // The scalar instance compares the reference with itself; it still checks the guards and
  // the in-place call.
  const Int8Kernels& ref = int8_kernels_scalar();
  std::mt19937_64 g(7100 + uint64_t(GetParam()));
  constexpr size_t kGuard = 29;
  constexpr int16_t kCanary = 0x5a5b;
  int64_t calls = 0, outputs = 0, interior = 0, prepared_outputs = 0, prepared_interior = 0;
  for (int c : channel_counts())
    for (int pk = 0; pk < 3; ++pk)
      for (int rep = 0; rep < (c <= 40 ? 4 : 2); ++rep) {
        Params prm(c);
        fill_params(c, pk, g, &prm);
        const int rows = int(1 + (g() % 5));
        const size_t n = size_t(rows) * size_t(c);
        Guarded<int16_t> in(n);
        for (int r = 0; r < rows; ++r)
          fill_row(in.data() + size_t(r) * size_t(c), c, int((calls + r) % kRowKinds), g);
        std::vector<int16_t> want(n + 2 * kGuard, kCanary), got(n + 2 * kGuard, kCanary);
        ref.layernorm_s16s16(in.data(), rows, prm.p, want.data() + kGuard);
        k->layernorm_s16s16(in.data(), rows, prm.p, got.data() + kGuard);
        for (size_t i = 0; i < want.size(); ++i) {
          const bool inside = i >= kGuard && i < kGuard + n;
          if (!inside) {
            ASSERT_EQ(got[i], kCanary) << name << " wrote outside the output at " << i;
            continue;
          }
          const size_t e = i - kGuard;
          ASSERT_EQ(got[i], want[i])
              << name << " row " << e / size_t(c) << " channel " << e % size_t(c) << " of " << c
              << " (" << prm.what << ", Fg " << prm.p.gamma_shift << ", E " << prm.p.eps_term
              << ", zp " << prm.p.out_zero_point << ", row kind "
              << (calls + int64_t(e / size_t(c))) % kRowKinds << ")";
          const bool in_range = want[i] > -32768 && want[i] < 32767;
          outputs += 1;
          interior += in_range;
          if (pk == 0) {
            prepared_outputs += 1;
            prepared_interior += in_range;
          }
        }
        // In place, as the runtime may call it.
        std::vector<int16_t> x(in.data(), in.data() + n);
        k->layernorm_s16s16(x.data(), rows, prm.p, x.data());
        ASSERT_TRUE(std::equal(x.begin(), x.end(), want.begin() + kGuard))
            << name << " in place, channels " << c << " (" << prm.what << ")";
        calls += 1;
      }
  std::printf("[cases] %s: %lld calls, %lld outputs, %.1f%% not saturated (prepared: %.1f%%)\n",
              name, static_cast<long long>(calls), static_cast<long long>(outputs),
              100.0 * double(interior) / double(outputs),
              100.0 * double(prepared_interior) / double(prepared_outputs));
  // The realistic parameters must mostly land inside the int16 range, or the test says little.
  EXPECT_GT(prepared_interior, prepared_outputs * 9 / 10);
}

INSTANTIATE_TEST_SUITE_P(Backends, LayerNormKernels, testing::Range(0, int8_backend_count()),
                         [](const testing::TestParamInfo<int>& param_info) {
                           return std::string(int8_backend_name(param_info.param));
                         });

}  // namespace
}  // namespace kernels
}  // namespace vedet
