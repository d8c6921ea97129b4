// The aarch64 SIMD int8 kernels (runtime/src/kernels/arm/: neon, dotprod, i8mm) against the
// scalar kernels that define the results: every function of every backend the CPU has must give
// the scalar function's bytes exactly, on randomized shapes that cover every edge of the
// packing, the micro-kernels' row groups and the k tails:
//   m 1..17, 63, 64, 65; n 1, 3, 15, 16, 17, 31, 32, 33, 48, 256;
//   k 1..9, 15, 16, 17, 31, 32, 33, 63, 64, 65, 255, 256, 257, 511, 512, 513, 1280, 2048
// (each swept with the others random, plus random combinations), row strides larger than the
// rows, output clamps and zero points (fused ReLU, narrow ranges, extreme zero points), extreme
// multipliers (n = 1 and 62, M = 2^30 for exact ties, M = 2^31 - 1, the zero multiplier) and
// extreme inputs. The int16 x int16 GEMMs (12-bit int16 weights) get the same sweeps, with
// every activation at -32768 and weights at +-kWeight16Max (accumulators beyond 2^31, every
// int32 partial sum of the neon kernel at its bound). Outputs live inside guard zones: the
// whole buffer (guards, row padding and values) must equal the scalar run's. Attention: rows
// 1..17 and 64, tokens 0, 1, 15, 16, 17, 255, 256, 257, 513, 900, 3000, head dimensions 1..256
// (int8) / 1..128 (int16), peaked, flat and equal scores, the scratch of exactly
// attention_scratch_bytes with a guard zone after it.
// The vectorised softmax_exp is compared with quant::softmax_exp on sweeps of the exponent.
//
// Run under qemu-aarch64 with QEMU_CPU = max (all three), cortex-a76 (no i8mm: skipped),
// cortex-a53 (neon only). A backend the CPU lacks is skipped by name (GTEST_SKIP), never run.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <ostream>
#include <random>
#include <string>
#include <vector>

#include "../../runtime/src/kernels/arm/kernels_arm.h"
#include "vedet/cpu_features.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"
#include "vedet/quant/tables.h"

namespace vedet {
namespace kernels {
namespace {

using quant::DualMultiplier;
using quant::QuantMultiplier;

// ---------------------------------------------------------------------------------------------
// Backends
// ---------------------------------------------------------------------------------------------

enum class Isa { kNeon, kDotprod, kI8mm };

const char* isa_name(Isa i) {
  switch (i) {
    case Isa::kNeon:
      return "neon";
    case Isa::kDotprod:
      return "dotprod";
    case Isa::kI8mm:
      return "i8mm";
  }
  return "?";
}

bool cpu_has(Isa i) {
  const CpuFeatures& f = cpu_features();
  switch (i) {
    case Isa::kNeon:
      return f.neon;
    case Isa::kDotprod:
      return f.dotprod;
    case Isa::kI8mm:
      return f.i8mm;
  }
  return false;
}

void PrintTo(Isa i, std::ostream* os) { *os << isa_name(i); }

std::string isa_param_name(const testing::TestParamInfo<Isa>& info) { return isa_name(info.param); }

#define REQUIRE_ISA(isa)                                                                     \
  do {                                                                                       \
    if (!cpu_has(isa))                                                                       \
      GTEST_SKIP() << "backend " << isa_name(isa)                                            \
                   << ": this CPU lacks it (features: " << cpu_features().describe() << ")"; \
  } while (0)

using GemmS32Fn = void (*)(const int8_t*, int, int, int, const int8_t*, int, int32_t*, int);
using GemmS8Fn = void (*)(const int8_t*, int, int, int, const int8_t*, int, const RequantParams&,
                          int8_t*, int);
using GemmS8S16Fn = void (*)(const int8_t*, int, int, int, const int8_t*, int, const RequantParams&,
                             int16_t*, int);
using DualS8Fn = void (*)(const int8_t*, int, const int8_t*, int, int, int, const int8_t*, int,
                          const DualRequantParams&, int8_t*, int);
using DualS16Fn = void (*)(const int8_t*, int, const int8_t*, int, int, int, const int8_t*, int,
                           const DualRequantParams&, int16_t*, int);
using AttnS8Fn = void (*)(const int8_t*, int, int, const int8_t*, int, const int8_t*, int, int, int,
                          const AttentionParams&, int16_t*, int, void*);
using AttnS16Fn = void (*)(const int16_t*, int, int, const int16_t*, int, const int8_t*, int, int,
                           int, const AttentionParams&, int16_t*, int, void*);

struct S8Fns {
  GemmS32Fn s32;
  GemmS8Fn requant;
  GemmS8S16Fn requant_s16;
  DualS8Fn dual;
  DualS16Fn dual_s16;
};

S8Fns s8_fns(Isa i) {
  switch (i) {
    case Isa::kNeon:
      return {gemm_s8s8_s32_neon, gemm_s8s8_requant_neon, gemm_s8s8_requant_s16_neon,
              gemm_dual_s8s8_requant_neon, gemm_dual_s8s8_requant_s16_neon};
    case Isa::kDotprod:
      return {gemm_s8s8_s32_dotprod, gemm_s8s8_requant_dotprod, gemm_s8s8_requant_s16_dotprod,
              gemm_dual_s8s8_requant_dotprod, gemm_dual_s8s8_requant_s16_dotprod};
    case Isa::kI8mm:
      return {gemm_s8s8_s32_i8mm, gemm_s8s8_requant_i8mm, gemm_s8s8_requant_s16_i8mm,
              gemm_dual_s8s8_requant_i8mm, gemm_dual_s8s8_requant_s16_i8mm};
  }
  return {};
}

AttnS8Fn attention_s8_fn(Isa i) {
  return i == Isa::kNeon ? attention_s8_neon : attention_s8_dotprod;
}

// ---------------------------------------------------------------------------------------------
// Random helpers
// ---------------------------------------------------------------------------------------------

int64_t rand_range(std::mt19937_64& g, int64_t lo, int64_t hi) {
  return lo + static_cast<int64_t>(g() % static_cast<uint64_t>(hi - lo + 1));
}
template <class T>
T pick(std::mt19937_64& g, const std::vector<T>& v) {
  return v[static_cast<size_t>(g() % v.size())];
}

const std::vector<int> kMs = {1,  2,  3,  4,  5,  6,  7,  8,  9,  10,
                              11, 12, 13, 14, 15, 16, 17, 63, 64, 65};
const std::vector<int> kNs = {1, 3, 15, 16, 17, 31, 32, 33, 48, 256};
const std::vector<int> kKs = {1,  2,  3,  4,  5,  6,   7,   8,   9,   15,  16,  17,   31,
                              32, 33, 63, 64, 65, 255, 256, 257, 511, 512, 513, 1280, 2048};

QuantMultiplier qm(int32_t m, int n) {
  QuantMultiplier q;
  if (!QuantMultiplier::from_parts(m, 31 - n, &q))
    ADD_FAILURE() << "invalid multiplier " << m << " " << n;
  return q;
}

// Buffer with guard zones on both sides; data() points past the leading guard.
template <class T>
struct Guarded {
  static constexpr size_t kGuard = 37;
  std::vector<T> buf;
  explicit Guarded(size_t n, T fill) : buf(n + 2 * kGuard, fill) {}
  T* data() { return buf.data() + kGuard; }
};

template <class T>
::testing::AssertionResult same_buffers(const std::vector<T>& want, const std::vector<T>& got,
                                        size_t guard, int ld) {
  for (size_t i = 0; i < want.size(); ++i) {
    if (want[i] != got[i]) {
      const long off = static_cast<long>(i) - static_cast<long>(guard);
      return ::testing::AssertionFailure()
             << "first difference at element " << off << " (row " << (off >= 0 ? off / ld : -1)
             << ", column " << (off >= 0 ? off % ld : off) << "): scalar " << int64_t(want[i])
             << ", simd " << int64_t(got[i]);
    }
  }
  return ::testing::AssertionSuccess();
}

// ---------------------------------------------------------------------------------------------
// int8 x int8 GEMMs
// ---------------------------------------------------------------------------------------------

struct Shape {
  int m, n, k;
};

enum class Data { kRandom, kExtreme, kSmall, kExtremeMixed };

// Multiplier of one channel: mostly in the range that keeps outputs near the clamp range, with
// the extremes mixed in.
QuantMultiplier rand_multiplier(std::mt19937_64& g, int k, int out_bits) {
  const int sel = int(g() % 12);
  if (sel == 0) return QuantMultiplier();                                // zero multiplier
  if (sel == 1) return qm(int32_t(1) << 30, int(rand_range(g, 1, 62)));  // exact ties
  if (sel == 2) return qm(INT32_MAX, int(rand_range(g, 1, 62)));
  if (sel == 3) return qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)), int(g() % 2 ? 1 : 62));
  // |acc| ~ 2^13 sqrt(k): aim the output at ~2^(out_bits - 2).
  int bits = 13;
  for (int kk = k; kk > 1; kk >>= 2) ++bits;
  const int n = std::clamp(31 + bits - (out_bits - 2) + int(rand_range(g, -3, 3)), 1, 62);
  return qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)), n);
}

DualMultiplier rand_dual(std::mt19937_64& g, int k, int out_bits) {
  DualMultiplier d;
  const int sel = int(g() % 10);
  if (sel == 0) return d;  // zero
  int bits = 13;
  for (int kk = k; kk > 1; kk >>= 2) ++bits;
  d.n =
      sel == 1
          ? 1
          : (sel == 2 ? 62
                      : std::clamp(31 + bits - (out_bits - 2) + int(rand_range(g, -3, 3)), 1, 62));
  d.ma = int32_t(rand_range(g, 1 << 30, INT32_MAX));
  d.mb = int32_t(rand_range(g, 0, INT32_MAX));
  if (sel == 3) d.mb = 0;
  if (sel == 4) d.ma = d.mb = int32_t(1) << 30;  // ties of (a + b) / 2^(n-30)
  if (sel == 5) d.mb = INT32_MAX;
  if (g() % 2) std::swap(d.ma, d.mb);
  EXPECT_TRUE(DualMultiplier::is_valid(d.ma, d.mb, d.n));
  return d;
}

struct Clamp {
  int32_t zp, lo, hi;
};

Clamp rand_clamp(std::mt19937_64& g, int32_t tmin, int32_t tmax) {
  const int sel = int(g() % 8);
  const int32_t zp_small = int32_t(rand_range(g, tmin / 2, tmax / 2));
  switch (sel) {
    case 0:
      return {0, tmin, tmax};
    case 1:
      return {zp_small, zp_small, tmax};  // fused ReLU
    case 2: {
      const int32_t a = int32_t(rand_range(g, tmin, tmax)), b = int32_t(rand_range(g, tmin, tmax));
      return {zp_small, std::min(a, b), std::max(a, b)};
    }
    case 3:
      return {INT32_MAX, tmin, tmax};  // saturating zero points
    case 4:
      return {INT32_MIN, tmin, tmax};
    case 5:
      return {tmax, tmin, tmax};
    case 6: {
      const int32_t x = int32_t(rand_range(g, tmin, tmax));
      return {zp_small, x, x};  // lo = hi
    }
    default:
      return {zp_small, tmin, tmax};
  }
}

struct S8Case {
  Shape s;
  int lda, ldb, ldc;
  std::vector<int8_t> a, b, packed;
  std::vector<int32_t> bias, bias_dual;
  std::vector<QuantMultiplier> mult, mult16;
  std::vector<DualMultiplier> dual, dual16;
  Clamp c8, c16, d8, d16;
};

S8Case make_s8_case(std::mt19937_64& g, Shape s, Data data) {
  S8Case c;
  c.s = s;
  c.lda = s.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 19)));
  c.ldb = s.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 11)));
  c.ldc = s.n + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 7)));
  c.a.resize(static_cast<size_t>(s.m) * c.lda);
  c.b.resize(static_cast<size_t>(s.m) * c.ldb);
  std::vector<int8_t> w(static_cast<size_t>(s.n) * s.k);
  const int wsign = g() % 2 ? 1 : -1;
  for (size_t i = 0; i < c.a.size(); ++i) {
    if (data == Data::kExtreme) {
      c.a[i] = (i / 7) % 3 == 0 ? int8_t(127) : int8_t(-128);
    } else if (data == Data::kSmall) {
      c.a[i] = int8_t(rand_range(g, -3, 3));
    } else {
      c.a[i] = int8_t(rand_range(g, -128, 127));
    }
  }
  for (size_t i = 0; i < c.b.size(); ++i)
    c.b[i] = data == Data::kExtreme ? int8_t(-128) : int8_t(rand_range(g, -128, 127));
  for (size_t i = 0; i < w.size(); ++i) {
    if (data == Data::kExtreme) {
      w[i] = int8_t(((i / static_cast<size_t>(s.k)) % 2 ? 127 : -127) * wsign);
    } else {
      w[i] = int8_t(rand_range(g, -127, 127));
    }
  }
  c.packed.resize(packed_weight_bytes(s.n, s.k));
  pack_weights_s8(w.data(), s.n, s.k, c.packed.data());
  c.bias.resize(s.n);
  c.bias_dual.resize(s.n);
  c.mult.resize(s.n);
  c.mult16.resize(s.n);
  c.dual.resize(s.n);
  c.dual16.resize(s.n);
  for (int o = 0; o < s.n; ++o) {
    const int sel = int(g() % 6);
    const int64_t lim = sel == 0 ? (int64_t(1) << 30) - 1 : (sel == 1 ? 0 : int64_t(1) << 20);
    c.bias[o] = int32_t(rand_range(g, -lim, lim));
    c.bias_dual[o] = int32_t(rand_range(g, -lim / 2, lim / 2));  // |acc_a + bias| < 2^30
    c.mult[o] = rand_multiplier(g, s.k, 8);
    c.mult16[o] = rand_multiplier(g, s.k, 16);
    c.dual[o] = rand_dual(g, s.k, 8);
    c.dual16[o] = rand_dual(g, s.k, 16);
  }
  c.c8 = rand_clamp(g, -128, 127);
  c.c16 = rand_clamp(g, -32768, 32767);
  c.d8 = rand_clamp(g, -128, 127);
  c.d16 = rand_clamp(g, -32768, 32767);
  return c;
}

template <class Out, class Run>
::testing::AssertionResult compare_out(const S8Case& c, Out canary, Run run) {
  const size_t n = static_cast<size_t>(c.s.m) * c.ldc;
  Guarded<Out> want(n, canary), got(n, canary);
  run(want.data(), true);
  run(got.data(), false);
  return same_buffers(want.buf, got.buf, Guarded<Out>::kGuard, c.ldc);
}

// Runs all five s8 GEMMs of `isa` against the scalar ones on one case.
void check_s8_case(Isa isa, const S8Case& c) {
  const S8Fns f = s8_fns(isa);
  const Shape s = c.s;
  SCOPED_TRACE(testing::Message() << isa_name(isa) << " m " << s.m << " n " << s.n << " k " << s.k
                                  << " lda " << c.lda << " ldb " << c.ldb << " ldc " << c.ldc);
  EXPECT_TRUE(compare_out<int32_t>(c, int32_t(0x5a5a5a5a), [&](int32_t* out, bool ref) {
    (ref ? gemm_s8s8_s32_scalar : f.s32)(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, out,
                                         c.ldc);
  })) << "gemm_s8s8_s32";
  RequantParams p8;
  p8.bias = c.bias.data();
  p8.multiplier = c.mult.data();
  p8.out_zero_point = c.c8.zp;
  p8.out_min = c.c8.lo;
  p8.out_max = c.c8.hi;
  EXPECT_TRUE(compare_out<int8_t>(c, int8_t(0x5a),
                                  [&](int8_t* out, bool ref) {
                                    (ref ? gemm_s8s8_requant_scalar : f.requant)(
                                        c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p8, out,
                                        c.ldc);
                                  }))
      << "gemm_s8s8_requant zp " << p8.out_zero_point << " [" << p8.out_min << ", " << p8.out_max
      << "]";
  RequantParams p16 = p8;
  p16.multiplier = c.mult16.data();
  p16.out_zero_point = c.c16.zp;
  p16.out_min = c.c16.lo;
  p16.out_max = c.c16.hi;
  EXPECT_TRUE(compare_out<int16_t>(c, int16_t(0x5a5a),
                                   [&](int16_t* out, bool ref) {
                                     (ref ? gemm_s8s8_requant_s16_scalar : f.requant_s16)(
                                         c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p16,
                                         out, c.ldc);
                                   }))
      << "gemm_s8s8_requant_s16 zp " << p16.out_zero_point << " [" << p16.out_min << ", "
      << p16.out_max << "]";
  DualRequantParams d8;
  d8.bias = c.bias_dual.data();
  d8.multiplier = c.dual.data();
  d8.out_zero_point = c.d8.zp;
  d8.out_min = c.d8.lo;
  d8.out_max = c.d8.hi;
  EXPECT_TRUE(compare_out<int8_t>(c, int8_t(-91),
                                  [&](int8_t* out, bool ref) {
                                    (ref ? gemm_dual_s8s8_requant_scalar : f.dual)(
                                        c.a.data(), c.lda, c.b.data(), c.ldb, s.m, s.k,
                                        c.packed.data(), s.n, d8, out, c.ldc);
                                  }))
      << "gemm_dual_s8s8_requant zp " << d8.out_zero_point << " [" << d8.out_min << ", "
      << d8.out_max << "]";
  DualRequantParams d16 = d8;
  d16.multiplier = c.dual16.data();
  d16.out_zero_point = c.d16.zp;
  d16.out_min = c.d16.lo;
  d16.out_max = c.d16.hi;
  EXPECT_TRUE(compare_out<int16_t>(c, int16_t(-23131),
                                   [&](int16_t* out, bool ref) {
                                     (ref ? gemm_dual_s8s8_requant_s16_scalar : f.dual_s16)(
                                         c.a.data(), c.lda, c.b.data(), c.ldb, s.m, s.k,
                                         c.packed.data(), s.n, d16, out, c.ldc);
                                   }))
      << "gemm_dual_s8s8_requant_s16 zp " << d16.out_zero_point << " [" << d16.out_min << ", "
      << d16.out_max << "]";
}

// A random value of `list` such that m n k stays below the budget (the scalar reference runs
// under qemu too).
constexpr int64_t kMacBudget = 300000;

Shape complete_shape(std::mt19937_64& g, int m, int n, int k) {
  for (int tries = 0; tries < 1000; ++tries) {
    const int mm = m ? m : pick(g, kMs), nn = n ? n : pick(g, kNs), kk = k ? k : pick(g, kKs);
    if (int64_t(mm) * nn * kk <= kMacBudget || tries == 999) return {mm, nn, kk};
  }
  return {1, 1, 1};
}

class S8Gemm : public testing::TestWithParam<Isa> {};

TEST_P(S8Gemm, SweepM) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(1001);
  for (int m : kMs) {
    // Every row-group remainder of every backend against full and partial channel blocks.
    check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, m, 0, 0), Data::kRandom));
    check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, m, 17, 0), Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S8Gemm, SweepN) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(1002);
  for (int n : kNs) {
    check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, 0, n, 0), Data::kRandom));
    check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, 0, n, 0), Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S8Gemm, SweepK) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(1003);
  for (int k : kKs) {
    for (int rep = 0; rep < 3; ++rep)
      check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, 0, 0, k), Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S8Gemm, RandomCombinations) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(1004);
  for (int it = 0; it < 100; ++it) {
    check_s8_case(GetParam(), make_s8_case(g, complete_shape(g, 0, 0, 0),
                                           it % 5 == 4 ? Data::kSmall : Data::kRandom));
    if (HasFailure()) return;
  }
  // A few large ones: every row group, channel block and k step at once.
  for (const Shape s : {Shape{65, 256, 257}, Shape{17, 48, 2048}, Shape{63, 33, 513}}) {
    check_s8_case(GetParam(), make_s8_case(g, s, Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S8Gemm, ExtremeInputsAndMultipliers) {
  // Every activation at -128 / 127, weights at +-127: the largest |acc| (and the int16 pair sums
  // of the neon kernel at their bound 2 * 128 * 127), with every multiplier kind.
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(1005);
  for (const Shape s : {Shape{3, 17, 2048}, Shape{5, 33, 1280}, Shape{2, 16, 513}, Shape{9, 31, 64},
                        Shape{1, 48, 257}, Shape{4, 3, 9}, Shape{65, 1, 7}}) {
    check_s8_case(GetParam(), make_s8_case(g, s, Data::kExtreme));
    if (HasFailure()) return;
  }
}

INSTANTIATE_TEST_SUITE_P(Arm, S8Gemm, testing::Values(Isa::kNeon, Isa::kDotprod, Isa::kI8mm),
                         isa_param_name);

// ---------------------------------------------------------------------------------------------
// int16 x int8 GEMMs (neon; the dotprod and i8mm tables use these)
// ---------------------------------------------------------------------------------------------

struct S16Case {
  Shape s;
  int lda, ldc;
  std::vector<int16_t> a;
  std::vector<int8_t> packed;
  std::vector<int32_t> bias;
  std::vector<QuantMultiplier> mult8, mult16;
  Clamp c8, c16;
};

// base_bits: log2 of a typical |a w| (21 for int8 weights, 25 for 12-bit int16 weights).
QuantMultiplier rand_multiplier_s16(std::mt19937_64& g, int k, int out_bits, int base_bits = 21) {
  const int sel = int(g() % 10);
  if (sel == 0) return QuantMultiplier();
  if (sel == 1) return qm(int32_t(1) << 30, int(rand_range(g, 1, 62)));
  if (sel == 2)
    return qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)), int(rand_range(g, 1, 30)));  // scale >= 1
  if (sel == 3) return qm(INT32_MAX, int(g() % 2 ? 31 : 62));
  int bits = base_bits;  // |acc| ~ 2^base_bits sqrt(k)
  for (int kk = k; kk > 1; kk >>= 2) ++bits;
  const int n = std::clamp(31 + bits - (out_bits - 2) + int(rand_range(g, -3, 3)), 1, 62);
  return qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)), n);
}

S16Case make_s16_case(std::mt19937_64& g, Shape s, Data data) {
  S16Case c;
  c.s = s;
  c.lda = s.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 13)));
  c.ldc = s.n + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 5)));
  c.a.resize(static_cast<size_t>(s.m) * c.lda);
  std::vector<int8_t> w(static_cast<size_t>(s.n) * s.k);
  const int sign = g() % 2 ? 1 : -1;
  for (size_t i = 0; i < c.a.size(); ++i) {
    if (data == Data::kExtreme) {
      c.a[i] = (i / 5) % 4 == 3 ? int16_t(32767) : int16_t(-32768);
    } else if (data == Data::kSmall) {
      c.a[i] = int16_t(rand_range(g, -300, 300));
    } else {
      c.a[i] = int16_t(rand_range(g, -32768, 32767));
    }
  }
  for (size_t i = 0; i < w.size(); ++i)
    w[i] = data == Data::kExtreme ? int8_t(((i / static_cast<size_t>(s.k)) % 2 ? -127 : 127) * sign)
                                  : int8_t(rand_range(g, -127, 127));
  c.packed.resize(packed_weight_bytes(s.n, s.k));
  pack_weights_s8(w.data(), s.n, s.k, c.packed.data());
  c.bias.resize(s.n);
  c.mult8.resize(s.n);
  c.mult16.resize(s.n);
  for (int o = 0; o < s.n; ++o) {
    const int sel = int(g() % 4);
    const int64_t lim = sel == 0 ? int64_t(INT32_MAX) : (sel == 1 ? 0 : int64_t(1) << 26);
    c.bias[o] = int32_t(rand_range(g, -lim, lim));
    c.mult8[o] = rand_multiplier_s16(g, s.k, 8);
    c.mult16[o] = rand_multiplier_s16(g, s.k, 16);
  }
  // Blocks where every channel takes the same requantisation path, too.
  if (g() % 4 == 0) {
    const bool large = g() % 2;
    for (int o = 0; o < s.n; ++o) {
      c.mult8[o] = qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)),
                      large ? int(rand_range(g, 31, 62)) : int(rand_range(g, 1, 30)));
      c.mult16[o] = qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)),
                       large ? int(rand_range(g, 31, 62)) : int(rand_range(g, 1, 30)));
    }
  }
  c.c8 = rand_clamp(g, -128, 127);
  c.c16 = rand_clamp(g, -32768, 32767);
  return c;
}

void check_s16_case(const S16Case& c) {
  const Shape s = c.s;
  SCOPED_TRACE(testing::Message() << "neon m " << s.m << " n " << s.n << " k " << s.k << " lda "
                                  << c.lda << " ldc " << c.ldc);
  const size_t n_out = static_cast<size_t>(s.m) * c.ldc;
  {
    Guarded<int64_t> want(n_out, int64_t(0x5a5a5a5a5a5a5a5a)),
        got(n_out, int64_t(0x5a5a5a5a5a5a5a5a));
    gemm_s16s8_s64_scalar(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, want.data(), c.ldc);
    gemm_s16s8_s64_neon(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, got.data(), c.ldc);
    EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int64_t>::kGuard, c.ldc))
        << "gemm_s16s8_s64";
  }
  RequantParams p;
  p.bias = c.bias.data();
  p.multiplier = c.mult8.data();
  p.out_zero_point = c.c8.zp;
  p.out_min = c.c8.lo;
  p.out_max = c.c8.hi;
  {
    Guarded<int8_t> want(n_out, int8_t(0x5a)), got(n_out, int8_t(0x5a));
    gemm_s16s8_requant_scalar(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, want.data(),
                              c.ldc);
    gemm_s16s8_requant_neon(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, got.data(),
                            c.ldc);
    EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int8_t>::kGuard, c.ldc))
        << "gemm_s16s8_requant zp " << p.out_zero_point << " [" << p.out_min << ", " << p.out_max
        << "]";
  }
  p.multiplier = c.mult16.data();
  p.out_zero_point = c.c16.zp;
  p.out_min = c.c16.lo;
  p.out_max = c.c16.hi;
  {
    Guarded<int16_t> want(n_out, int16_t(0x5a5a)), got(n_out, int16_t(0x5a5a));
    gemm_s16s8_requant_s16_scalar(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, want.data(),
                                  c.ldc);
    gemm_s16s8_requant_s16_neon(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, got.data(),
                                c.ldc);
    EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int16_t>::kGuard, c.ldc))
        << "gemm_s16s8_requant_s16 zp " << p.out_zero_point << " [" << p.out_min << ", "
        << p.out_max << "]";
  }
}

class S16Gemm : public testing::TestWithParam<Isa> {};

TEST_P(S16Gemm, SweepMNK) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2001);
  for (int m : kMs) check_s16_case(make_s16_case(g, complete_shape(g, m, 0, 0), Data::kRandom));
  for (int n : kNs) check_s16_case(make_s16_case(g, complete_shape(g, 0, n, 0), Data::kRandom));
  for (int k : kKs) {
    check_s16_case(make_s16_case(g, complete_shape(g, 0, 0, k), Data::kRandom));
    check_s16_case(make_s16_case(g, complete_shape(g, 0, 0, k), Data::kSmall));
  }
}

TEST_P(S16Gemm, RandomCombinations) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2002);
  for (int it = 0; it < 100; ++it) {
    check_s16_case(
        make_s16_case(g, complete_shape(g, 0, 0, 0), it % 4 == 3 ? Data::kSmall : Data::kRandom));
    if (HasFailure()) return;
  }
  for (const Shape s : {Shape{65, 256, 257}, Shape{17, 48, 2048}, Shape{63, 33, 513}}) {
    check_s16_case(make_s16_case(g, s, Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S16Gemm, ExtremeInputsBeyondInt32) {
  // |acc| > 2^31 (k = 2048 of -32768 x +-127), across the int32 chunk boundaries of 512 k values:
  // the int64 path of requantize_i64 and the chunked accumulation.
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2003);
  for (const Shape s : {Shape{5, 17, 2048}, Shape{4, 16, 1280}, Shape{3, 33, 513}, Shape{2, 3, 512},
                        Shape{1, 31, 511}, Shape{6, 15, 4096}}) {
    check_s16_case(make_s16_case(g, s, Data::kExtreme));
    if (HasFailure()) return;
  }
}

INSTANTIATE_TEST_SUITE_P(Arm, S16Gemm, testing::Values(Isa::kNeon), isa_param_name);

// ---------------------------------------------------------------------------------------------
// int16 x int16 GEMMs (12-bit int16 weights; neon, every table uses these)
// ---------------------------------------------------------------------------------------------

struct W16Case {
  Shape s;
  int lda, ldc;
  std::vector<int16_t> a, packed;
  std::vector<int32_t> bias;
  std::vector<QuantMultiplier> mult8, mult16;
  Clamp c8, c16;
};

// Data: kRandom full-range activations and weights in [-kWeight16Max, kWeight16Max] with the
// bounds mixed in; kSmall activations in [-300, 300]; kExtreme every activation -32768 and every
// weight of a channel +-kWeight16Max (the largest |acc|, beyond 2^31 from k = 33 on, and every
// int32 partial sum at its bound); kExtremeMixed activations -32768 / 32767 in runs.
W16Case make_w16_case(std::mt19937_64& g, Shape s, Data data) {
  W16Case c;
  c.s = s;
  c.lda = s.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 13)));
  c.ldc = s.n + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 5)));
  c.a.resize(static_cast<size_t>(s.m) * c.lda);
  std::vector<int16_t> w(static_cast<size_t>(s.n) * s.k);
  const int sign = g() % 2 ? 1 : -1;
  for (size_t i = 0; i < c.a.size(); ++i) {
    if (data == Data::kExtreme) {
      c.a[i] = int16_t(-32768);
    } else if (data == Data::kExtremeMixed) {
      c.a[i] = (i / 5) % 4 == 3 ? int16_t(32767) : int16_t(-32768);
    } else if (data == Data::kSmall) {
      c.a[i] = int16_t(rand_range(g, -300, 300));
    } else {
      const int sel = int(g() % 16);
      c.a[i] = sel == 0 ? int16_t(-32768)
                        : (sel == 1 ? int16_t(32767) : int16_t(rand_range(g, -32768, 32767)));
    }
  }
  const int16_t wmax = int16_t(kWeight16Max);
  for (size_t i = 0; i < w.size(); ++i) {
    if (data == Data::kExtreme || data == Data::kExtremeMixed) {
      w[i] = int16_t(((i / static_cast<size_t>(s.k)) % 2 ? -wmax : wmax) * sign);
    } else {
      const int sel = int(g() % 16);
      w[i] = sel == 0 ? int16_t(-wmax)
                      : (sel == 1 ? wmax : int16_t(rand_range(g, -kWeight16Max, kWeight16Max)));
    }
  }
  c.packed.resize(packed_weight16_elems(s.n, s.k));
  pack_weights_s16(w.data(), s.n, s.k, c.packed.data());
  c.bias.resize(s.n);
  c.mult8.resize(s.n);
  c.mult16.resize(s.n);
  for (int o = 0; o < s.n; ++o) {
    const int sel = int(g() % 4);
    const int64_t lim = sel == 0 ? int64_t(INT32_MAX) : (sel == 1 ? 0 : int64_t(1) << 30);
    c.bias[o] = int32_t(rand_range(g, -lim, lim));
    c.mult8[o] = rand_multiplier_s16(g, s.k, 8, 25);
    c.mult16[o] = rand_multiplier_s16(g, s.k, 16, 25);
  }
  // Blocks where every channel takes the same requantisation path (n <= 30 / n >= 31), too.
  if (g() % 4 == 0) {
    const bool large = g() % 2;
    for (int o = 0; o < s.n; ++o) {
      c.mult8[o] = qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)),
                      large ? int(rand_range(g, 31, 62)) : int(rand_range(g, 1, 30)));
      c.mult16[o] = qm(int32_t(rand_range(g, 1 << 30, INT32_MAX)),
                       large ? int(rand_range(g, 31, 62)) : int(rand_range(g, 1, 30)));
    }
  }
  c.c8 = rand_clamp(g, -128, 127);
  c.c16 = rand_clamp(g, -32768, 32767);
  return c;
}

void check_w16_case(const W16Case& c) {
  const Shape s = c.s;
  SCOPED_TRACE(testing::Message() << "neon m " << s.m << " n " << s.n << " k " << s.k << " lda "
                                  << c.lda << " ldc " << c.ldc);
  const size_t n_out = static_cast<size_t>(s.m) * c.ldc;
  RequantParams p;
  p.bias = c.bias.data();
  p.multiplier = c.mult8.data();
  p.out_zero_point = c.c8.zp;
  p.out_min = c.c8.lo;
  p.out_max = c.c8.hi;
  {
    Guarded<int8_t> want(n_out, int8_t(0x5a)), got(n_out, int8_t(0x5a));
    gemm_s16s16_requant_scalar(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, want.data(),
                               c.ldc);
    gemm_s16s16_requant_neon(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p, got.data(),
                             c.ldc);
    EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int8_t>::kGuard, c.ldc))
        << "gemm_s16s16_requant zp " << p.out_zero_point << " [" << p.out_min << ", "
        << p.out_max << "]";
  }
  p.multiplier = c.mult16.data();
  p.out_zero_point = c.c16.zp;
  p.out_min = c.c16.lo;
  p.out_max = c.c16.hi;
  {
    Guarded<int16_t> want(n_out, int16_t(0x5a5a)), got(n_out, int16_t(0x5a5a));
    gemm_s16s16_requant_s16_scalar(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p,
                                   want.data(), c.ldc);
    gemm_s16s16_requant_s16_neon(c.a.data(), s.m, s.k, c.lda, c.packed.data(), s.n, p,
                                 got.data(), c.ldc);
    EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int16_t>::kGuard, c.ldc))
        << "gemm_s16s16_requant_s16 zp " << p.out_zero_point << " [" << p.out_min << ", "
        << p.out_max << "]";
  }
}

class S16W16Gemm : public testing::TestWithParam<Isa> {};

TEST_P(S16W16Gemm, SweepM) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2101);
  for (int m : kMs) {
    // Every row group (4, 3, 2, 1) against full and partial channel blocks.
    check_w16_case(make_w16_case(g, complete_shape(g, m, 0, 0), Data::kRandom));
    check_w16_case(make_w16_case(g, complete_shape(g, m, 17, 0), Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S16W16Gemm, SweepN) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2102);
  for (int n : kNs) {
    check_w16_case(make_w16_case(g, complete_shape(g, 0, n, 0), Data::kRandom));
    check_w16_case(make_w16_case(g, complete_shape(g, 0, n, 0), Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S16W16Gemm, SweepK) {
  // Every k tail (odd k: the padded half pair) and the int32 chunk boundaries of 32 k values.
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2103);
  for (int k : kKs) {
    for (int rep = 0; rep < 2; ++rep)
      check_w16_case(make_w16_case(g, complete_shape(g, 0, 0, k), Data::kRandom));
    check_w16_case(make_w16_case(g, complete_shape(g, 0, 0, k), Data::kSmall));
    check_w16_case(make_w16_case(g, complete_shape(g, 0, 0, k), Data::kExtreme));
    if (HasFailure()) return;
  }
}

TEST_P(S16W16Gemm, RandomCombinations) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2104);
  for (int it = 0; it < 100; ++it) {
    check_w16_case(
        make_w16_case(g, complete_shape(g, 0, 0, 0), it % 4 == 3 ? Data::kSmall : Data::kRandom));
    if (HasFailure()) return;
  }
  // Every row group, channel block and k step at once; the decoder's shapes (blocks of 64 query
  // rows, 256 channels, k 256).
  for (const Shape s : {Shape{65, 256, 257}, Shape{17, 48, 2048}, Shape{63, 33, 513},
                        Shape{64, 256, 256}}) {
    check_w16_case(make_w16_case(g, s, Data::kRandom));
    if (HasFailure()) return;
  }
}

TEST_P(S16W16Gemm, ExtremeInputsBeyondInt32) {
  // Every activation -32768 with weights +-2047: every int32 partial sum at its bound
  // 32 * 32768 * 2047 and |acc| beyond 2^31 from k = 33 on (the int64 path of requantize_i64),
  // across the chunk boundaries and the k tails; then activations mixing -32768 and 32767.
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(2105);
  const Shape shapes[] = {Shape{5, 17, 2048}, Shape{4, 16, 1280}, Shape{3, 33, 513},
                          Shape{2, 3, 512},   Shape{1, 31, 511},  Shape{6, 15, 4096},
                          Shape{4, 16, 32},   Shape{5, 16, 33},   Shape{7, 17, 31},
                          Shape{3, 32, 64},   Shape{4, 48, 65},   Shape{9, 1, 63},
                          Shape{65, 16, 97},  Shape{2, 256, 256}};
  for (const Data d : {Data::kExtreme, Data::kExtremeMixed}) {
    for (const Shape s : shapes) {
      check_w16_case(make_w16_case(g, s, d));
      if (HasFailure()) return;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Arm, S16W16Gemm, testing::Values(Isa::kNeon), isa_param_name);

// ---------------------------------------------------------------------------------------------
// Residual add (neon; every table uses it)
// ---------------------------------------------------------------------------------------------

class AddS16 : public testing::TestWithParam<Isa> {};

TEST_P(AddS16, EveryValueAndLengthEqualsScalar) {
  REQUIRE_ISA(GetParam());
  std::mt19937_64 g(3001);
  // Every int16 a against b cycling through its range, lengths 0..20 for the tails.
  std::vector<int16_t> a(65536 + 21), b(65536 + 21);
  for (size_t i = 0; i < a.size(); ++i) {
    a[i] = int16_t(int(i % 65536) - 32768);
    b[i] = int16_t(int((uint32_t(i) * 40503u + 12345u) & 0xffffu) - 32768);
  }
  struct AddCase {
    DualMultiplier m;
    int32_t za, zb, zo;
  };
  std::vector<AddCase> cases = {
      {{1 << 30, 1 << 30, 31}, 0, 0, 0},  // ties a/2 + b/2
      {{1 << 30, 3 << 29, 31}, -1, 2, -7},
      {{INT32_MAX, 1 << 30, 1}, 5, -5, 0},  // saturating
      {{INT32_MAX, INT32_MAX - 3, 62}, 0, 0, 9},
      {{}, 3, 4, -7},                            // zero multiplier
      {{1 << 30, 0, 30}, 32767, -32768, 12345},  // identity with zero points
      {{(1 << 30) + 12345, 777777, 33}, -100, 100, 32767},
  };
  for (int i = 0; i < 8; ++i) {
    AddCase c;
    c.m.n = int32_t(rand_range(g, 1, 62));
    c.m.ma = int32_t(rand_range(g, 1 << 30, INT32_MAX));
    c.m.mb = int32_t(rand_range(g, 0, INT32_MAX));
    if (g() % 2) std::swap(c.m.ma, c.m.mb);
    c.za = int32_t(rand_range(g, -40000, 40000));
    c.zb = int32_t(rand_range(g, -40000, 40000));
    c.zo = int32_t(rand_range(g, -40000, 40000));
    cases.push_back(c);
  }
  for (const AddCase& c : cases) {
    ASSERT_TRUE(DualMultiplier::is_valid(c.m.ma, c.m.mb, c.m.n));
    AddParams p;
    p.multiplier = c.m;
    p.a_zero_point = c.za;
    p.b_zero_point = c.zb;
    p.out_zero_point = c.zo;
    SCOPED_TRACE(testing::Message() << "ma " << c.m.ma << " mb " << c.m.mb << " n " << c.m.n
                                    << " za " << c.za << " zb " << c.zb << " zo " << c.zo);
    for (size_t len : {size_t(65536 + 21), size_t(0), size_t(1), size_t(7), size_t(8), size_t(9),
                       size_t(15), size_t(17)}) {
      Guarded<int16_t> want(len, int16_t(-12345)), got(len, int16_t(-12345));
      const size_t off = len < 100 ? static_cast<size_t>(g() % 1000) : 0;
      add_s16s16_s16_scalar(a.data() + off, b.data() + off, len, p, want.data());
      add_s16s16_s16_neon(a.data() + off, b.data() + off, len, p, got.data());
      ASSERT_TRUE(same_buffers(want.buf, got.buf, Guarded<int16_t>::kGuard, 1 << 30))
          << "n " << len;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Arm, AddS16, testing::Values(Isa::kNeon), isa_param_name);

// ---------------------------------------------------------------------------------------------
// softmax_exp (the attention driver's vectorised version)
// ---------------------------------------------------------------------------------------------

TEST(ArmSoftmaxExp, Exp2EqualsScalarOnSweeps) {
  // The exponential before the score conversion, for several P: dense near 0, every octave
  // (2^26) and table entry (2^21) with the rounding edges of r (2^5) and of the polynomial
  // around them, random values and a strided sweep of [0, 2^31].
  REQUIRE_ISA(Isa::kNeon);
  std::vector<uint32_t> u;
  for (uint32_t x = 0; x <= 200000; ++x) u.push_back(x);
  for (int64_t kk = 0; kk <= 32; ++kk)
    for (int64_t h = 0; h < 32; ++h)
      for (int64_t d = -70; d <= 70; ++d) {
        const int64_t v = kk * (int64_t(1) << 26) + h * (int64_t(1) << 21) + d;
        if (v >= 0 && v <= (int64_t(1) << 31)) u.push_back(uint32_t(v));
      }
  std::mt19937_64 g(4002);
  for (int i = 0; i < 2000000; ++i) u.push_back(uint32_t(rand_range(g, 0, int64_t(1) << 31)));
  for (int64_t x = 0; x <= (int64_t(1) << 31); x += 509) u.push_back(uint32_t(x));
  u.push_back(uint32_t(1) << 31);
  for (int32_t one : {1, 127, 255, 20000, 32767}) {
    std::vector<int32_t> e(u.size() + 3, -1);
    arm_detail::softmax_exp2_neon(u.data(), int(u.size()), one, e.data());
    int64_t nonzero = 0;
    for (size_t i = 0; i < u.size(); ++i) {
      ASSERT_EQ(e[i], quant::softmax_exp2(u[i], one)) << "u " << u[i] << " P " << one;
      nonzero += e[i] != 0;
    }
    for (size_t i = u.size(); i < e.size(); ++i) ASSERT_EQ(e[i], -1) << "written past n";
    if (one > 127) {
      EXPECT_GT(nonzero, int64_t(u.size()) / 4);
    }
  }
}

void check_exp(const std::vector<int32_t>& scores, int32_t row_max, const quant::SoftmaxParams& p,
               const char* what) {
  std::vector<int16_t> e(scores.size() + 8, int16_t(-777));
  const int64_t sum =
      arm_detail::softmax_exp_row_neon(scores.data(), int(scores.size()), row_max, p, e.data());
  int64_t want_sum = 0;
  for (size_t j = 0; j < scores.size(); ++j) {
    const int32_t want = quant::softmax_exp(scores[j], row_max, p);
    want_sum += want;
    ASSERT_EQ(int(e[j]), want) << what << ": score " << scores[j] << " max " << row_max << " M "
                               << p.to_exp2.multiplier() << " n " << p.to_exp2.right_shift()
                               << " P " << p.prob_one;
  }
  for (size_t j = scores.size(); j < e.size(); ++j) ASSERT_EQ(e[j], -777) << "written past n";
  EXPECT_EQ(sum, want_sum) << what;
}

TEST(ArmSoftmaxExp, EqualsScalarOnExponentSweeps) {
  REQUIRE_ISA(Isa::kNeon);
  // to_exp2 = 2^30 * 2^-30 (t = d): every 2^26 octave, every 2^20 step (the table's 2^21 and
  // the midpoints) and the rounding edges around them, a dense run near 0 and a strided sweep
  // of the whole range [INT32_MIN, 0].
  quant::SoftmaxParams unit;
  unit.to_exp2 = qm(int32_t(1) << 30, 30);
  std::vector<int32_t> s;
  for (int64_t x = 0; x >= -70000; --x) s.push_back(int32_t(x));
  for (int64_t kk = 0; kk <= 32; ++kk)
    for (int64_t h = 0; h < 64; ++h)
      for (int64_t d : {-3, -2, -1, 0, 1, 2, 3, 63, 64, 65, 1023, 1024}) {
        const int64_t u = kk * (int64_t(1) << 26) + h * (int64_t(1) << 20) + d;
        if (u >= 0 && u <= (int64_t(1) << 31)) s.push_back(int32_t(-u));
      }
  for (int64_t x = 0; x >= INT32_MIN; x -= 4093) s.push_back(int32_t(x));
  s.push_back(INT32_MIN);
  s.push_back(INT32_MIN + 1);
  for (int32_t P : {32767, 255, 127, 1, 12345}) {
    unit.prob_one = P;
    check_exp(s, 0, unit, "unit multiplier");
    if (HasFatalFailure()) return;
  }
  // Scores and maxima at the int32 ends (s - m below INT32_MIN: clamped), real multipliers.
  std::mt19937_64 g(4001);
  for (int it = 0; it < 12; ++it) {
    quant::SoftmaxParams p;
    const double scale =
        std::ldexp(1.0, int(rand_range(g, -30, 2))) * (1.0 + double(g() % 1000) / 1000.0);
    if (!quant::prepare_softmax(scale, int32_t(rand_range(g, 1, 32767)), &p)) continue;
    const int32_t row_max = it % 3 == 0 ? INT32_MAX : int32_t(rand_range(g, -1000000, 1000000));
    std::vector<int32_t> sc;
    for (int j = 0; j < 20000; ++j) {
      const int sel = int(g() % 4);
      int64_t x = sel == 0 ? int64_t(row_max) - rand_range(g, 0, 1000)
                           : (sel == 1 ? rand_range(g, INT32_MIN, row_max)
                                       : int64_t(row_max) - (int64_t(1) << rand_range(g, 0, 32)) +
                                             rand_range(g, -2, 2));
      x = std::clamp<int64_t>(x, INT32_MIN, row_max);
      sc.push_back(int32_t(x));
    }
    sc.push_back(INT32_MIN);
    sc.push_back(row_max);
    check_exp(sc, row_max, p, "prepared multiplier");
    if (HasFatalFailure()) return;
  }
  // The default (zero) multiplier: every e_j is P.
  quant::SoftmaxParams zero;
  check_exp({INT32_MIN, -5, 0, 7, -100000}, 7, zero, "zero multiplier");
}

// ---------------------------------------------------------------------------------------------
// Attention
// ---------------------------------------------------------------------------------------------

template <class T>
struct AttnCase {
  int rows, tokens, hd, ldq, ldk, ldv, ldo;
  std::vector<T> q, k;
  std::vector<int8_t> v;
  AttentionParams p;
};

enum class Scores { kRandom, kPeaked, kFlat };

template <class T>
AttnCase<T> make_attn_case(std::mt19937_64& g, int rows, int tokens, int hd, Scores kind) {
  AttnCase<T> c;
  c.rows = rows;
  c.tokens = tokens;
  c.hd = hd;
  const bool padded = g() % 3 != 0;
  c.ldq = hd + (padded ? int(rand_range(g, 1, 9)) : 0);
  c.ldk = hd + (padded ? int(rand_range(g, 1, 9)) : 0);
  c.ldv = hd + (padded ? int(rand_range(g, 1, 9)) : 0);
  c.ldo = hd + (padded ? int(rand_range(g, 1, 9)) : 0);
  const int32_t qmax = sizeof(T) == 1 ? 127 : kAttentionQk16Max;
  const int32_t qmin = sizeof(T) == 1 ? -128 : -kAttentionQk16Max;
  // Exact-size buffers (the last row ends at hd): reads past it would be out of bounds.
  c.q.resize(static_cast<size_t>(std::max(rows - 1, 0)) * c.ldq + hd);
  c.k.resize(static_cast<size_t>(std::max(tokens - 1, 0)) * c.ldk + hd);
  c.v.resize(static_cast<size_t>(std::max(tokens - 1, 0)) * c.ldv + hd);
  for (auto& x : c.q) x = T(rand_range(g, qmin, qmax));
  for (auto& x : c.k) x = T(rand_range(g, qmin, qmax));
  for (auto& x : c.v) x = int8_t(rand_range(g, -128, 127));
  if (g() % 4 == 0) {
    // Extremes: q and k at the bounds (the largest scores), v at -128.
    for (int i = 0; i < hd; ++i) c.q[static_cast<size_t>(i)] = T(qmax);
    for (int j = 0; j < std::min(tokens, 40); ++j)
      for (int i = 0; i < hd; ++i) {
        c.k[static_cast<size_t>(j) * c.ldk + i] = T(j % 2 ? qmin : qmax);
        c.v[static_cast<size_t>(j) * c.ldv + i] = int8_t(-128);
      }
  }
  // Row 3 against every other key scaled from it by a factor rising along the row: its maximum
  // grows in every key tile, so every tile rescales the earlier tiles' sums.
  if (rows > 3)
    for (int j = 0; j < tokens; j += 2)
      for (int i = 0; i < hd; ++i)
        c.k[static_cast<size_t>(j) * c.ldk + i] =
            T(std::lround(double(c.q[static_cast<size_t>(3) * c.ldq + i]) * (j + 1) / tokens));
  // Row 1 meets its own copy in the last key (the maximum found late); row 2 is 0 (all scores
  // equal: uniform weights).
  if (rows > 1 && tokens > 0)
    for (int i = 0; i < hd; ++i)
      c.k[static_cast<size_t>(tokens - 1) * c.ldk + i] = c.q[static_cast<size_t>(c.ldq) + i];
  if (rows > 2)
    for (int i = 0; i < hd; ++i) c.q[static_cast<size_t>(2) * c.ldq + i] = 0;
  // Score scale: real logit spread of ~0.3 (flat), ~3 (random), ~60 (peaked).
  const double spread = kind == Scores::kFlat ? 0.3 : (kind == Scores::kPeaked ? 60.0 : 3.0);
  const double sd = double(qmax) * double(qmax) / 3.0 * std::sqrt(double(hd));
  double scale = spread / sd;
  const double log2e = 1.4426950408889634;
  scale = std::clamp(scale, 1.0001 / (log2e * 0x1p26), 15.9 / log2e);
  const int32_t probs[] = {32767, 32767, 255, 127, 1, 20000};
  EXPECT_TRUE(quant::prepare_softmax(scale, probs[g() % 6], &c.p.softmax)) << scale;
  const double bases[] = {1.0, 0.8, 1.7, 120.0, 300.0, 0.05};
  EXPECT_TRUE(quant::prepare_softmax_output(bases[g() % 6], 1.0, &c.p.out_base));
  const int32_t zps[] = {0, -3, 1000, -32768, 32767};
  c.p.out_zero_point = zps[g() % 5];
  return c;
}

template <class T, class Fn>
void check_attention(Fn fn, const char* name, const AttnCase<T>& c) {
  SCOPED_TRACE(testing::Message() << name << " rows " << c.rows << " tokens " << c.tokens << " hd "
                                  << c.hd << " ldq " << c.ldq << " ldk " << c.ldk << " ldv "
                                  << c.ldv << " ldo " << c.ldo << " P " << c.p.softmax.prob_one);
  const size_t bytes = attention_scratch_bytes(c.rows, c.hd);
  constexpr size_t kGuard = 256;
  // The simd scratch starts 8 bytes into its buffer: 8-byte aligned only (the documented
  // minimum), filled with a pattern; the guard zone after attention_scratch_bytes must stay.
  std::vector<uint64_t> s_want((bytes + 7) / 8), s_buf((bytes + kGuard + 7) / 8 + 1);
  std::memset(s_buf.data(), 0xA7, s_buf.size() * 8);
  uint64_t* s_got = s_buf.data() + 1;
  const size_t s_got_words = s_buf.size() - 1;
  const size_t n_out = static_cast<size_t>(c.rows) * c.ldo;
  Guarded<int16_t> want(n_out, int16_t(-31111)), got(n_out, int16_t(-31111));
  if constexpr (sizeof(T) == 1) {
    attention_s8_scalar(c.q.data(), c.ldq, c.rows, c.k.data(), c.ldk, c.v.data(), c.ldv, c.tokens,
                        c.hd, c.p, want.data(), c.ldo, s_want.data());
  } else {
    attention_s16_scalar(c.q.data(), c.ldq, c.rows, c.k.data(), c.ldk, c.v.data(), c.ldv, c.tokens,
                         c.hd, c.p, want.data(), c.ldo, s_want.data());
  }
  fn(c.q.data(), c.ldq, c.rows, c.k.data(), c.ldk, c.v.data(), c.ldv, c.tokens, c.hd, c.p,
     got.data(), c.ldo, s_got);
  EXPECT_TRUE(same_buffers(want.buf, got.buf, Guarded<int16_t>::kGuard, c.ldo));
  const unsigned char* sg = reinterpret_cast<const unsigned char*>(s_got);
  size_t touched = 0;
  for (size_t i = bytes; i < s_got_words * 8; ++i) touched += sg[i] != 0xA7;
  EXPECT_EQ(s_buf[0], 0xA7A7A7A7A7A7A7A7ull) << "scratch written before its start";
  EXPECT_EQ(touched, 0u) << "scratch written beyond attention_scratch_bytes = " << bytes;
}

const std::vector<int> kRows = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 64};
const std::vector<int> kTokens = {0, 1, 15, 16, 17, 255, 256, 257, 513, 900, 3000};
const std::vector<int> kHd8 = {1,  2,  3,  4,  5,  6,  7,   8,   9,   15, 16,
                               17, 24, 31, 32, 33, 64, 127, 128, 255, 256};
const std::vector<int> kHd16 = {1,  2,  3,  4,  5,  6,  7,  8,   9,  15,
                                16, 17, 24, 31, 32, 33, 64, 127, 128};

// rows x tokens x hd within the budget (the scalar runs under qemu too).
constexpr int64_t kAttnBudget = 500000;

template <class T, class Fn>
void attention_sweeps(Fn fn, const char* name, const std::vector<int>& hds, uint64_t seed) {
  std::mt19937_64 g(seed);
  auto complete = [&](int rows, int tokens, int hd) {
    for (int tries = 0;; ++tries) {
      const int r = rows ? rows : pick(g, kRows), t = tokens >= 0 ? tokens : pick(g, kTokens),
                h = hd ? hd : pick(g, hds);
      if (int64_t(r) * std::max(t, 1) * h <= kAttnBudget || tries > 1000)
        return std::array<int, 3>{r, t, h};
    }
  };
  const Scores kinds[] = {Scores::kRandom, Scores::kPeaked, Scores::kFlat};
  int ci = 0;
  for (int rows : kRows) {
    const auto s = complete(rows, -1, 0);
    check_attention(fn, name, make_attn_case<T>(g, s[0], s[1], s[2], kinds[ci++ % 3]));
  }
  for (int tokens : kTokens) {
    for (int rep = 0; rep < 2; ++rep) {
      const auto s = complete(0, tokens, 0);
      check_attention(fn, name, make_attn_case<T>(g, s[0], s[1], s[2], kinds[ci++ % 3]));
    }
  }
  for (int hd : hds) {
    const auto s = complete(0, -1, hd);
    check_attention(fn, name, make_attn_case<T>(g, s[0], s[1], s[2], kinds[ci++ % 3]));
  }
  for (int it = 0; it < 30; ++it) {
    const auto s = complete(0, -1, 0);
    check_attention(fn, name, make_attn_case<T>(g, s[0], s[1], s[2], kinds[ci++ % 3]));
  }
  // The decoder's shapes: hd 32 and 8, long rows.
  check_attention(fn, name, make_attn_case<T>(g, 4, 3000, 32, Scores::kRandom));
  check_attention(fn, name, make_attn_case<T>(g, 16, 3000, 32, Scores::kPeaked));
  check_attention(fn, name, make_attn_case<T>(g, 17, 900, 8, Scores::kPeaked));
  check_attention(fn, name, make_attn_case<T>(g, 64, 257, 8, Scores::kFlat));
  // Beyond the documented head dimensions (the scalar fallback; int16 scores keep to int32).
  if (sizeof(T) == 1) check_attention(fn, name, make_attn_case<T>(g, 3, 300, 300, Scores::kRandom));
  // The largest sums of e_j v_j a tile can hold: every score equal (q = 0), so every e_j = P =
  // 32767, against V all -128 or all 127, over whole and partial tiles; and the largest 13-bit
  // scores, q and k all at +-4095 (|score| = hd 4095^2, < 2^31 at hd 128).
  for (int8_t vfill : {int8_t(-128), int8_t(127)})
    for (int tokens : {256, 512, 300}) {
      AttnCase<T> c = make_attn_case<T>(g, 3, tokens, 32, Scores::kFlat);
      std::fill(c.q.begin(), c.q.end(), T(0));
      std::fill(c.v.begin(), c.v.end(), vfill);
      EXPECT_TRUE(quant::prepare_softmax(1e-3, 32767, &c.p.softmax));
      check_attention(fn, name, c);
    }
  if (sizeof(T) == 2)
    for (int sign : {1, -1}) {
      AttnCase<T> c = make_attn_case<T>(g, 2, 300, 128, Scores::kPeaked);
      const T qmax = T(kAttentionQk16Max);
      std::fill(c.q.begin(), c.q.end(), qmax);
      for (size_t i = 0; i < c.k.size(); ++i) c.k[i] = T(((i / c.ldk) % 2 ? sign : -sign) * qmax);
      check_attention(fn, name, c);
    }
}

class AttentionS8 : public testing::TestWithParam<Isa> {};

TEST_P(AttentionS8, EqualsScalarOnSweeps) {
  REQUIRE_ISA(GetParam());
  attention_sweeps<int8_t>(attention_s8_fn(GetParam()), isa_name(GetParam()), kHd8,
                           5001 + uint64_t(GetParam()));
}

INSTANTIATE_TEST_SUITE_P(Arm, AttentionS8, testing::Values(Isa::kNeon, Isa::kDotprod),
                         isa_param_name);

class AttentionS16 : public testing::TestWithParam<Isa> {};

TEST_P(AttentionS16, EqualsScalarOnSweeps) {
  REQUIRE_ISA(GetParam());
  attention_sweeps<int16_t>(GetParam() == Isa::kNeon ? attention_s16_neon : attention_s16_dotprod,
                            isa_name(GetParam()), kHd16, 6001 + uint64_t(GetParam()));
}

INSTANTIATE_TEST_SUITE_P(Arm, AttentionS16, testing::Values(Isa::kNeon, Isa::kDotprod),
                         isa_param_name);

TEST(ArmKernels, ReportsTheCpu) {
  std::printf("[cpu] %s\n", cpu_features().describe().c_str());
  std::fflush(stdout);
  EXPECT_TRUE(cpu_features().neon) << "every aarch64 Linux CPU has Advanced SIMD";
}

}  // namespace
}  // namespace kernels
}  // namespace vedet
