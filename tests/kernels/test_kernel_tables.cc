// The runtime's own kernel tables (kernels/select.cc and each backend's table beside its
// kernels), entry by entry: for every backend of this build that the CPU runs, every entry of
// Int8Kernels gives the scalar table's bytes on random inputs over edge shapes. A table whose
// entry points at the wrong function (another operation, another output width, a kernel that
// ignores a stride) fails here even where the kernel itself is tested directly elsewhere
// (test_gemm_x86.cc, test_attention_x86.cc, test_kernels_arm.cc, test_layernorm_kernels.cc).
//
// The list of entries is VEDET_INT8_KERNEL_ENTRIES: each entry needs a check_<entry> below or
// this file does not compile, and no table may leave an entry empty.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "../../runtime/src/kernels/int8_kernels.h"
#include "vedet/quant/layernorm.h"

namespace vedet {
namespace kernels {
namespace {

using Rng = std::mt19937_64;

template <class T>
std::vector<T> random_values(Rng& g, size_t n, int lo, int hi) {
  std::uniform_int_distribution<int> d(lo, hi);
  std::vector<T> v(n);
  for (T& x : v) x = static_cast<T>(d(g));
  return v;
}

struct Shape {
  int m, k, n;
};

// Rows 1 to 17, reductions below, at and above the 4-byte groups, the 16 / 32 / 64-wide vector
// loops and the 512-long int16 chunks, outputs at and around the 16-lane blocks.
std::vector<Shape> gemm_shapes() {
  std::vector<Shape> s;
  for (int m : {1, 2, 5, 17})
    for (int k : {1, 3, 4, 31, 64, 65, 256, 300})
      for (int n : {1, 15, 16, 17, 33, 64}) s.push_back({m, k, n});
  for (int k : {511, 512, 513, 1030}) s.push_back({3, k, 20});
  return s;
}

// A padded row stride, so that a kernel ignoring lda/ldc gives different bytes.
int stride(int w, Rng& g) { return w + 1 + static_cast<int>(g() % 7); }

// Per-channel requantisation giving outputs over the whole int8 / int16 range for an
// accumulator of typical size acc_sd; sometimes a fused ReLU.
struct Requant {
  std::vector<int32_t> bias;
  std::vector<quant::QuantMultiplier> mult;
  RequantParams p;
  Requant(Rng& g, int n, double acc_sd, int out_bits)
      : bias(static_cast<size_t>(n)), mult(static_cast<size_t>(n)) {
    const double target = out_bits == 8 ? 60.0 : 12000.0;
    std::uniform_real_distribution<double> u(0.05, 3.0);
    std::uniform_int_distribution<int32_t> b(-int32_t(acc_sd), int32_t(acc_sd));
    for (int o = 0; o < n; ++o) {
      bias[size_t(o)] = b(g);
      mult[size_t(o)] = quant::quantize_multiplier(target / acc_sd * u(g));
    }
    p.bias = bias.data();
    p.multiplier = mult.data();
    p.out_zero_point = static_cast<int32_t>(g() % 11) - 5;
    p.out_min = out_bits == 8 ? -128 : -32768;
    p.out_max = out_bits == 8 ? 127 : 32767;
    if (g() % 4 == 0) p.out_min = p.out_zero_point;
  }
};

struct DualRequant {
  std::vector<int32_t> bias;
  std::vector<quant::DualMultiplier> mult;
  DualRequantParams p;
  DualRequant(Rng& g, int n, double acc_sd, int out_bits)
      : bias(static_cast<size_t>(n)), mult(static_cast<size_t>(n)) {
    const double target = out_bits == 8 ? 40.0 : 8000.0;
    std::uniform_real_distribution<double> u(0.05, 3.0);
    std::uniform_int_distribution<int32_t> b(-int32_t(acc_sd), int32_t(acc_sd));
    for (int o = 0; o < n; ++o) {
      bias[size_t(o)] = b(g);
      if (!quant::try_quantize_dual_multiplier(target / acc_sd * u(g), target / acc_sd * u(g),
                                               &mult[size_t(o)]))
        std::abort();
    }
    p.bias = bias.data();
    p.multiplier = mult.data();
    p.out_zero_point = static_cast<int32_t>(g() % 11) - 5;
    p.out_min = out_bits == 8 ? -128 : -32768;
    p.out_max = out_bits == 8 ? 127 : 32767;
  }
};

// Runs `call(table, out)` for the scalar table and the backend's, compares.
template <class Out, class Call>
::testing::AssertionResult same_bytes(const Int8Kernels& k, size_t out_elems, Call&& call) {
  std::vector<Out> want(out_elems, Out(0x5A)), got(out_elems, Out(0x5A));
  call(int8_kernels_scalar(), want.data());
  call(k, got.data());
  if (std::memcmp(want.data(), got.data(), out_elems * sizeof(Out)) == 0)
    return ::testing::AssertionSuccess();
  size_t i = 0;
  while (want[i] == got[i]) ++i;
  return ::testing::AssertionFailure() << "first difference at element " << i << ": scalar "
                                       << int64_t(want[i]) << ", " << k.name << " "
                                       << int64_t(got[i]);
}

// ---- one check per entry ----------------------------------------------------------------------

// kRequant: the entry takes RequantParams (else it writes raw accumulators).
template <class In, class W, class Out, bool kRequant, class Fn>
void check_gemm(const Int8Kernels& k, Fn Int8Kernels::*entry, const char* name) {
  const int in_bits = sizeof(In) * 8, w_bits = sizeof(W) * 8;
  const int out_bits = sizeof(Out) == 1 ? 8 : 16;
  Rng g(std::hash<std::string>()(name));
  for (const Shape& s : gemm_shapes()) {
    const int lda = stride(s.k, g), ldc = stride(s.n, g);
    const int amax = in_bits == 8 ? 127 : 32767;
    const std::vector<In> a = random_values<In>(g, size_t(s.m) * lda, -amax - 1, amax);
    const int wmax = w_bits == 8 ? 127 : kWeight16Max;
    const std::vector<W> w = random_values<W>(g, size_t(s.n) * s.k, -wmax, wmax);
    std::vector<W> packed;
    if constexpr (sizeof(W) == 1) {
      packed.resize(packed_weight_bytes(s.n, s.k));
      pack_weights_s8(w.data(), s.n, s.k, packed.data());
    } else {
      packed.resize(packed_weight16_elems(s.n, s.k));
      pack_weights_s16(w.data(), s.n, s.k, packed.data());
    }
    const double acc_sd = std::sqrt(double(s.k)) * amax * wmax / 3.0;
    Requant rq(g, s.n, acc_sd, out_bits);
    const auto r = same_bytes<Out>(k, size_t(s.m) * ldc, [&](const Int8Kernels& t, Out* c) {
      if constexpr (kRequant) {
        (t.*entry)(a.data(), s.m, s.k, lda, packed.data(), s.n, rq.p, c, ldc);
      } else {
        (t.*entry)(a.data(), s.m, s.k, lda, packed.data(), s.n, c, ldc);
      }
    });
    ASSERT_TRUE(r) << name << " m " << s.m << " k " << s.k << " n " << s.n;
  }
}

void check_gemm_s8s8_s32(const Int8Kernels& k) {
  check_gemm<int8_t, int8_t, int32_t, false>(k, &Int8Kernels::gemm_s8s8_s32, "gemm_s8s8_s32");
}
void check_gemm_s8s8_requant(const Int8Kernels& k) {
  check_gemm<int8_t, int8_t, int8_t, true>(k, &Int8Kernels::gemm_s8s8_requant, "gemm_s8s8_requant");
}
void check_gemm_s8s8_requant_s16(const Int8Kernels& k) {
  check_gemm<int8_t, int8_t, int16_t, true>(k, &Int8Kernels::gemm_s8s8_requant_s16, "gemm_s8s8_requant_s16");
}
void check_gemm_s16s8_requant(const Int8Kernels& k) {
  check_gemm<int16_t, int8_t, int8_t, true>(k, &Int8Kernels::gemm_s16s8_requant, "gemm_s16s8_requant");
}
void check_gemm_s16s8_requant_s16(const Int8Kernels& k) {
  check_gemm<int16_t, int8_t, int16_t, true>(k, &Int8Kernels::gemm_s16s8_requant_s16, "gemm_s16s8_requant_s16");
}
void check_gemm_s16s16_requant(const Int8Kernels& k) {
  check_gemm<int16_t, int16_t, int8_t, true>(k, &Int8Kernels::gemm_s16s16_requant, "gemm_s16s16_requant");
}
void check_gemm_s16s16_requant_s16(const Int8Kernels& k) {
  check_gemm<int16_t, int16_t, int16_t, true>(k, &Int8Kernels::gemm_s16s16_requant_s16, "gemm_s16s16_requant_s16");
}
void check_gemm_s16s8_s64(const Int8Kernels& k) {
  check_gemm<int16_t, int8_t, int64_t, false>(k, &Int8Kernels::gemm_s16s8_s64, "gemm_s16s8_s64");
}

template <class Out, class Fn>
void check_dual(const Int8Kernels& k, Fn Int8Kernels::*entry, int out_bits, const char* name) {
  Rng g(std::hash<std::string>()(name));
  for (const Shape& s : gemm_shapes()) {
    const int lda = stride(s.k, g), ldb = stride(s.k, g), ldc = stride(s.n, g);
    const std::vector<int8_t> a = random_values<int8_t>(g, size_t(s.m) * lda, -128, 127);
    const std::vector<int8_t> b = random_values<int8_t>(g, size_t(s.m) * ldb, -128, 127);
    const std::vector<int8_t> w = random_values<int8_t>(g, size_t(s.n) * s.k, -127, 127);
    std::vector<int8_t> packed(packed_weight_bytes(s.n, s.k));
    pack_weights_s8(w.data(), s.n, s.k, packed.data());
    DualRequant rq(g, s.n, std::sqrt(double(s.k)) * 127 * 127 / 3.0, out_bits);
    ASSERT_TRUE(same_bytes<Out>(k, size_t(s.m) * ldc, [&](const Int8Kernels& t, Out* c) {
      (t.*entry)(a.data(), lda, b.data(), ldb, s.m, s.k, packed.data(), s.n, rq.p, c, ldc);
    })) << name << " m " << s.m << " k " << s.k << " n " << s.n;
  }
}
void check_gemm_dual_s8s8_requant(const Int8Kernels& k) {
  check_dual<int8_t>(k, &Int8Kernels::gemm_dual_s8s8_requant, 8, "gemm_dual_s8s8_requant");
}
void check_gemm_dual_s8s8_requant_s16(const Int8Kernels& k) {
  check_dual<int16_t>(k, &Int8Kernels::gemm_dual_s8s8_requant_s16, 16,
                      "gemm_dual_s8s8_requant_s16");
}

template <class QK, class Fn>
void check_attention(const Int8Kernels& k, Fn Int8Kernels::*entry, const char* name) {
  Rng g(std::hash<std::string>()(name));
  const int qmax = sizeof(QK) == 1 ? 127 : kAttentionQk16Max;
  for (int rows : {1, 3, 8})
    for (int tokens : {1, 7, 255, 256, 257, 700})
      for (int hd : {16, 32, 64}) {
        const int ldq = stride(hd, g), ldk = stride(hd, g), ldv = stride(hd, g), ldo = stride(hd, g);
        const std::vector<QK> q = random_values<QK>(g, size_t(rows) * ldq, -qmax, qmax);
        const std::vector<QK> kk = random_values<QK>(g, size_t(tokens) * ldk, -qmax, qmax);
        const std::vector<int8_t> v = random_values<int8_t>(g, size_t(tokens) * ldv, -128, 127);
        AttentionParams p;
        const double spread = 1.0 + double(g() % 8);  // logit standard deviation
        ASSERT_TRUE(quant::prepare_softmax(
            spread / (double(qmax) * qmax / 3.0 * std::sqrt(double(hd))), 32767, &p.softmax));
        ASSERT_TRUE(quant::prepare_softmax_output(0.05, 0.05 * (0.5 + double(g() % 4)), &p.out_base));
        p.out_zero_point = static_cast<int32_t>(g() % 21) - 10;
        std::vector<uint64_t> scratch((attention_scratch_bytes(rows, hd) + 7) / 8);
        ASSERT_TRUE(same_bytes<int16_t>(k, size_t(rows) * ldo, [&](const Int8Kernels& t, int16_t* o) {
          (t.*entry)(q.data(), ldq, rows, kk.data(), ldk, v.data(), ldv, tokens, hd, p, o, ldo,
                     scratch.data());
        })) << name << " rows " << rows << " tokens " << tokens << " hd " << hd;
      }
}
void check_attention_s8(const Int8Kernels& k) {
  check_attention<int8_t>(k, &Int8Kernels::attention_s8, "attention_s8");
}
void check_attention_s16(const Int8Kernels& k) {
  check_attention<int16_t>(k, &Int8Kernels::attention_s16, "attention_s16");
}

void check_add_s16s16_s16(const Int8Kernels& k) {
  Rng g(11);
  for (size_t n : {size_t(1), size_t(7), size_t(16), size_t(31), size_t(64), size_t(1000)}) {
    const std::vector<int16_t> a = random_values<int16_t>(g, n, -32768, 32767);
    const std::vector<int16_t> b = random_values<int16_t>(g, n, -32768, 32767);
    AddParams p;
    std::uniform_real_distribution<double> u(0.1, 0.9);
    ASSERT_TRUE(quant::try_quantize_dual_multiplier(u(g), u(g), &p.multiplier));
    p.a_zero_point = static_cast<int32_t>(g() % 101) - 50;
    p.b_zero_point = static_cast<int32_t>(g() % 101) - 50;
    p.out_zero_point = static_cast<int32_t>(g() % 101) - 50;
    ASSERT_TRUE(same_bytes<int16_t>(k, n, [&](const Int8Kernels& t, int16_t* o) {
      t.add_s16s16_s16(a.data(), b.data(), n, p, o);
    })) << "add_s16s16_s16 n " << n;
  }
}

void check_layernorm_s16s16(const Int8Kernels& k) {
  Rng g(12);
  for (int c : {1, 15, 16, 17, 64, 255, 256, 1000})
    for (int rows : {1, 3}) {
      std::normal_distribution<double> nd;
      std::vector<float> gamma(static_cast<size_t>(c)), beta(static_cast<size_t>(c));
      for (int i = 0; i < c; ++i) {
        gamma[size_t(i)] = float(0.5 + std::fabs(nd(g)));
        beta[size_t(i)] = float(0.3 * nd(g));
      }
      quant::LayerNormQuantized q;
      ASSERT_TRUE(quant::prepare_layernorm(gamma.data(), beta.data(), c, 1.0 / 1024, 1.0 / 4096,
                                           int32_t(g() % 41) - 20, 16, 1e-5, &q));
      quant::LayerNormParams p;
      p.channels = c;
      p.input_bits = 16;
      p.gamma = q.gamma.data();
      p.beta = q.beta.data();
      p.eps_term = q.eps_term;
      p.gamma_shift = q.gamma_shift;
      p.out_zero_point = q.out_zero_point;
      const std::vector<int16_t> in = random_values<int16_t>(g, size_t(rows) * c, -20000, 20000);
      ASSERT_TRUE(same_bytes<int16_t>(k, size_t(rows) * c, [&](const Int8Kernels& t, int16_t* o) {
        t.layernorm_s16s16(in.data(), rows, p, o);
      })) << "layernorm_s16s16 channels " << c << " rows " << rows;
    }
}

std::vector<int> all_backends() {
  std::vector<int> v;
  for (int i = 0; i < int8_backend_count(); ++i) v.push_back(i);
  return v;
}

std::string backend_label(const ::testing::TestParamInfo<int>& p) {
  return int8_backend_name(p.param);
}

class KernelTable : public ::testing::TestWithParam<int> {};

// Every entry of every table of this build is set, whether or not this CPU runs it (the table is
// only read here, never called).
TEST_P(KernelTable, HasEveryEntry) {
  const char* name = int8_backend_name(GetParam());
  ASSERT_NE(name, nullptr);
  const Int8Kernels* k = &int8_backend_table(GetParam());
  EXPECT_STREQ(k->name, name);
#define VEDET_CHECK_SET(e) EXPECT_NE(k->e, nullptr) << name << "." #e;
  VEDET_INT8_KERNEL_ENTRIES(VEDET_CHECK_SET)
#undef VEDET_CHECK_SET
}

// Every entry equals the scalar table's.
#define VEDET_ENTRY_TEST(e)                                                        \
  TEST_P(KernelTable, e) {                                                         \
    const char* why = nullptr;                                                     \
    const Int8Kernels* k = select_int8_kernels(int8_backend_name(GetParam()), &why); \
    if (!k) GTEST_SKIP() << int8_backend_name(GetParam()) << ": " << why;          \
    check_##e(*k);                                                                 \
  }
VEDET_INT8_KERNEL_ENTRIES(VEDET_ENTRY_TEST)
#undef VEDET_ENTRY_TEST

INSTANTIATE_TEST_SUITE_P(Backends, KernelTable, ::testing::ValuesIn(all_backends()), backend_label);

}  // namespace
}  // namespace kernels
}  // namespace vedet
