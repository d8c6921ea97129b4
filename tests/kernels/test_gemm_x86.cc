// Bit-exactness of the x86 SIMD GEMMs and residual add (avx2, avxvnni, avx512vnni) against the
// scalar reference kernels, which define the result. Every function of every backend the CPU
// runs is compared byte for byte with its scalar counterpart on randomized inputs covering the
// documented preconditions: every edge of the packing (m, n, k swept one at a time with the
// others random, plus random combinations and the runtime's hot shapes), row strides larger
// than the rows, full-range activations, weights in [-127, 127] (int16 weights: [-2047, 2047]),
// biases up to 2^29, zero points, clamps narrower than the type (fused ReLU), and multipliers
// over the whole valid range (saturating and vanishing scales, the zero multiplier, the int64
// paths of requantize_i64). Inputs end at a page boundary followed by an inaccessible page (an
// over-read faults), and outputs carry guard elements around and between the rows that must
// stay untouched. A backend the CPU lacks is skipped with a message naming it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "../../runtime/src/kernels/elementwise.h"
#include "../../runtime/src/kernels/gemm.h"
#include "../../runtime/src/kernels/x86/gemm_x86.h"
#include "page_guard.h"
#include "vedet/cpu_features.h"
#include "vedet/quant/requant.h"

namespace vedet {
namespace kernels {
namespace {

using quant::DualMultiplier;
using quant::QuantMultiplier;

// ---------------------------------------------------------------------------------------------
// Backends
// ---------------------------------------------------------------------------------------------

struct Backend {
  const char* name;
  bool (*runs)(const CpuFeatures&);
  decltype(&gemm_s8s8_s32_scalar) s8s8_s32;
  decltype(&gemm_s8s8_requant_scalar) s8s8_requant;
  decltype(&gemm_s8s8_requant_s16_scalar) s8s8_requant_s16;
  decltype(&gemm_dual_s8s8_requant_scalar) dual;
  decltype(&gemm_dual_s8s8_requant_s16_scalar) dual_s16;
  decltype(&gemm_s16s8_requant_scalar) s16s8_requant;
  decltype(&gemm_s16s8_requant_s16_scalar) s16s8_requant_s16;
  decltype(&gemm_s16s8_s64_scalar) s16s8_s64;
  decltype(&gemm_s16s16_requant_scalar) s16s16_requant;
  decltype(&gemm_s16s16_requant_s16_scalar) s16s16_requant_s16;
  decltype(&add_s16s16_s16_scalar) add;
};

const Backend kBackends[] = {
    {"avx2", [](const CpuFeatures& f) { return f.avx2 && f.fma; }, gemm_s8s8_s32_avx2,
     gemm_s8s8_requant_avx2, gemm_s8s8_requant_s16_avx2, gemm_dual_s8s8_requant_avx2,
     gemm_dual_s8s8_requant_s16_avx2, gemm_s16s8_requant_avx2, gemm_s16s8_requant_s16_avx2,
     gemm_s16s8_s64_avx2, gemm_s16s16_requant_avx2, gemm_s16s16_requant_s16_avx2,
     add_s16s16_s16_avx2},
    {"avxvnni", [](const CpuFeatures& f) { return f.avx2 && f.fma && f.avxvnni; },
     gemm_s8s8_s32_avxvnni, gemm_s8s8_requant_avxvnni, gemm_s8s8_requant_s16_avxvnni,
     gemm_dual_s8s8_requant_avxvnni, gemm_dual_s8s8_requant_s16_avxvnni, gemm_s16s8_requant_avxvnni,
     gemm_s16s8_requant_s16_avxvnni, gemm_s16s8_s64_avxvnni, gemm_s16s16_requant_avxvnni,
     gemm_s16s16_requant_s16_avxvnni, add_s16s16_s16_avxvnni},
    {"avx512vnni",
     [](const CpuFeatures& f) {
       return f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl && f.avx512vnni && f.avx2 &&
              f.fma;
     },
     gemm_s8s8_s32_avx512vnni, gemm_s8s8_requant_avx512vnni, gemm_s8s8_requant_s16_avx512vnni,
     gemm_dual_s8s8_requant_avx512vnni, gemm_dual_s8s8_requant_s16_avx512vnni,
     gemm_s16s8_requant_avx512vnni, gemm_s16s8_requant_s16_avx512vnni, gemm_s16s8_s64_avx512vnni,
     gemm_s16s16_requant_avx512vnni, gemm_s16s16_requant_s16_avx512vnni,
     add_s16s16_s16_avx512vnni},
};
constexpr int kNumBackends = sizeof(kBackends) / sizeof(kBackends[0]);

class X86Kernels : public testing::TestWithParam<int> {
 protected:
  void SetUp() override {
    be_ = &kBackends[GetParam()];
    if (!be_->runs(cpu_features()))
      GTEST_SKIP() << "this CPU lacks the " << be_->name
                   << " instructions (has: " << cpu_features().describe() << ")";
  }
  const Backend* be_ = nullptr;
};

// ---------------------------------------------------------------------------------------------
// Random parameters
// ---------------------------------------------------------------------------------------------

int64_t rand_range(std::mt19937_64& g, int64_t lo, int64_t hi) {
  return lo + static_cast<int64_t>(g() % static_cast<uint64_t>(hi - lo + 1));
}
template <class T>
T pick(std::mt19937_64& g, const std::vector<T>& v) {
  return v[g() % v.size()];
}
double uniform(std::mt19937_64& g) { return double(g() >> 11) * 0x1p-53; }

const std::vector<int> kMs = {1,  2,  3,  4,  5,  6,  7,  8,  9,  10,
                              11, 12, 13, 14, 15, 16, 17, 63, 64, 65};
const std::vector<int> kNs = {1, 3, 15, 16, 17, 31, 32, 33, 47, 48, 64, 255, 256};
const std::vector<int> kKs = {1,   2,   3,   4,   5,   7,    8,    15,  16,  17,
                              31,  32,  33,  63,  64,  65,   127,  128, 129, 255,
                              256, 257, 511, 512, 513, 1280, 1920, 2048};

struct Shape {
  int m, k, n;
};

// Each dimension swept over its edge list with the other two random, random combinations, and
// the shapes the runtime calls (row blocks of 64).
std::vector<Shape> test_shapes(uint64_t seed) {
  std::mt19937_64 g(seed);
  std::vector<Shape> s;
  for (int m : kMs) s.push_back({m, pick(g, kKs), pick(g, kNs)});
  for (int n : kNs) s.push_back({pick(g, kMs), pick(g, kKs), n});
  for (int k : kKs) s.push_back({pick(g, kMs), k, pick(g, kNs)});
  for (int i = 0; i < 24; ++i)
    s.push_back(
        {int(rand_range(g, 1, 70)), int(rand_range(g, 1, 700)), int(rand_range(g, 1, 300))});
  s.push_back({64, 256, 256});
  s.push_back({64, 1280, 64});
  s.push_back({17, 2048, 49});
  // More rows than the kernels take at once (per-row corrections in chunks of 256 rows).
  s.push_back({300, 37, 20});
  s.push_back({513, 8, 33});
  return s;
}

// Output element type ranges.
template <class T>
struct Range {
  static constexpr int32_t lo = INT32_MIN, hi = INT32_MAX;
};
template <>
struct Range<int8_t> {
  static constexpr int32_t lo = -128, hi = 127;
};
template <>
struct Range<int16_t> {
  static constexpr int32_t lo = -32768, hi = 32767;
};

struct OutParams {
  int32_t zp, lo, hi;
};

// Zero point and clamp: full range, fused ReLU, a narrow window, an extreme zero point (every
// output at one bound), and (rarely) bounds wider than the type (the cast truncates, as in the
// scalar kernel).
template <class T>
OutParams rand_out_params(std::mt19937_64& g) {
  const int32_t tlo = Range<T>::lo, thi = Range<T>::hi;
  const int32_t span = thi - tlo;
  OutParams o{int32_t(rand_range(g, tlo / 4, thi / 4)), tlo, thi};
  switch (g() % 8) {
    case 0:
    case 1:
      break;
    case 2:
      o.lo = o.zp;  // fused ReLU
      break;
    case 3: {
      o.lo = int32_t(rand_range(g, tlo, thi));
      o.hi = int32_t(rand_range(g, o.lo, std::min<int64_t>(thi, int64_t(o.lo) + span / 8)));
      break;
    }
    case 4:
      o.zp = (g() & 1) ? INT32_MAX - 3 : INT32_MIN + 3;
      break;
    case 5:
      o.zp = 0;
      break;
    case 6:
      o.lo = int32_t(rand_range(g, tlo, 0));
      o.hi = int32_t(rand_range(g, 0, thi));
      break;
    default:
      o.lo = tlo - int32_t(rand_range(g, 0, 5000));
      o.hi = thi + int32_t(rand_range(g, 0, 5000));
      break;
  }
  return o;
}

QuantMultiplier make_mult(int32_t m, int n) {
  QuantMultiplier q;
  if (!QuantMultiplier::from_parts(m, 31 - n, &q)) std::abort();
  return q;
}

// Per-channel multiplier: mostly a scale giving outputs of about `target` steps from an
// accumulator of typical size acc_sd, else any valid (M, n), a saturating or a vanishing scale,
// or the zero multiplier.
QuantMultiplier rand_mult(std::mt19937_64& g, double acc_sd, double target, int regime) {
  const int kind = regime == 1 ? 1 : int(g() % 10);
  if (kind < 5) return quant::quantize_multiplier(target / acc_sd * (0.05 + 4.0 * uniform(g)));
  const int32_t m = int32_t(rand_range(g, int64_t(1) << 30, INT32_MAX));
  switch (kind) {
    case 5:
    case 1:
      return make_mult(m, int(rand_range(g, 1, 62)));
    case 6:
      return make_mult(m, int(rand_range(g, 1, 12)));  // huge scale: saturates
    case 7:
      return make_mult(m, int(rand_range(g, 45, 62)));  // tiny scale: 0 or +-1
    case 8:
      return QuantMultiplier();
    default:
      return make_mult(g() & 1 ? (int32_t(1) << 30) : INT32_MAX, int(rand_range(g, 1, 62)));
  }
}

DualMultiplier rand_dual(std::mt19937_64& g, double acc_sd, double target, int regime) {
  const int kind = regime == 1 ? 1 : int(g() % 10);
  DualMultiplier d;
  if (kind < 5) {
    double sa = target / acc_sd * (0.05 + 3.0 * uniform(g));
    double sb = target / acc_sd * (0.02 + 3.0 * uniform(g));
    if (kind == 1) sb = 0;
    if (kind == 2) sa = 0;
    if (kind == 3) sb = sa * 1e-4;
    if (!quant::try_quantize_dual_multiplier(sa, sb, &d)) std::abort();
    return d;
  }
  if (kind == 8) return d;  // zero
  int32_t big = int32_t(rand_range(g, int64_t(1) << 30, INT32_MAX));
  int32_t small = (g() % 5 == 0) ? 0 : int32_t(rand_range(g, 0, INT32_MAX));
  if (g() & 1) std::swap(big, small);  // either one may be the larger
  d.ma = big;
  d.mb = small;
  d.n = kind == 6 ? int32_t(rand_range(g, 1, 12))
                  : (kind == 7 ? int32_t(rand_range(g, 45, 62)) : int32_t(rand_range(g, 1, 62)));
  if (!DualMultiplier::is_valid(d.ma, d.mb, d.n)) std::abort();
  return d;
}

DualMultiplier make_dual_parts(int32_t ma, int32_t mb, int32_t n) {
  DualMultiplier m;
  m.ma = ma;
  m.mb = mb;
  m.n = n;
  if (!DualMultiplier::is_valid(ma, mb, n)) std::abort();
  return m;
}

// ---------------------------------------------------------------------------------------------
// Output comparison with guard elements
// ---------------------------------------------------------------------------------------------

template <class T>
T canary(size_t i) {
  return static_cast<T>(static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull >> 40);
}

struct Stats {
  int64_t cases = 0, outputs = 0, interior = 0;
};

// Runs `ref` and `simd` on outputs of m rows of stride ldc with `guard` elements before and
// after, and checks: equal inside [m x n], the canary everywhere else (both kernels). Counts
// the outputs strictly inside (lo, hi).
template <class T, class Ref, class Simd>
::testing::AssertionResult compare_outputs(int m, int n, int ldc, Ref ref, Simd simd, int64_t lo,
                                           int64_t hi, Stats* st) {
  const size_t guard = 37;
  const size_t total = guard + static_cast<size_t>(m) * ldc + guard;
  std::vector<T> want(total), got(total);
  for (size_t i = 0; i < total; ++i) want[i] = got[i] = canary<T>(i);
  ref(want.data() + guard);
  simd(got.data() + guard);
  for (size_t i = 0; i < total; ++i) {
    const bool inside = i >= guard && i < guard + static_cast<size_t>(m) * ldc &&
                        static_cast<int>((i - guard) % ldc) < n;
    if (!inside) {
      if (got[i] != canary<T>(i))
        return ::testing::AssertionFailure()
               << "wrote outside the output: element " << int64_t(i) - int64_t(guard) << " (m " << m
               << " n " << n << " ldc " << ldc << ")";
      continue;
    }
    if (got[i] != want[i]) {
      const size_t e = i - guard;
      return ::testing::AssertionFailure() << "row " << e / ldc << " col " << e % ldc << ": got "
                                           << int64_t(got[i]) << ", scalar " << int64_t(want[i]);
    }
    st->outputs += 1;
    if (int64_t(want[i]) > lo && int64_t(want[i]) < hi) st->interior += 1;
  }
  st->cases += 1;
  return ::testing::AssertionSuccess();
}

// ---------------------------------------------------------------------------------------------
// GEMM cases
// ---------------------------------------------------------------------------------------------

// TW: the weight type, int8 (canonical packing) or int16 with |w| <= kWeight16Max (int16
// canonical packing).
template <class TA, class TW = int8_t>
struct GemmCase {
  int m, k, n, lda, ldb, ldc;
  std::unique_ptr<Guarded<TA>> a, b;  // b: second input of the dual GEMM (int8 only)
  std::unique_ptr<Guarded<TW>> packed;
  std::vector<TW> w;  // unpacked [n x k]
  std::vector<int32_t> bias;
  std::vector<QuantMultiplier> mult;
  std::vector<DualMultiplier> dual;
};

template <class TA>
TA rand_act(std::mt19937_64& g, bool extreme) {
  const int64_t lo = sizeof(TA) == 1 ? -128 : -32768, hi = -lo - 1;
  if (extreme) return TA((g() % 4 != 0) ? lo : hi);
  return TA(rand_range(g, lo, hi));
}

template <class TW>
constexpr int32_t weight_max() {
  return sizeof(TW) == 1 ? 127 : kWeight16Max;
}

// The weights of a case packed for its kernels (int8 or int16 canonical packing).
template <class TA, class TW>
void pack_case(GemmCase<TA, TW>& c) {
  if constexpr (sizeof(TW) == 1) {
    if (!c.packed) c.packed = std::make_unique<Guarded<TW>>(packed_weight_bytes(c.n, c.k));
    pack_weights_s8(c.w.data(), c.n, c.k, c.packed->data());
  } else {
    if (!c.packed) c.packed = std::make_unique<Guarded<TW>>(packed_weight16_elems(c.n, c.k));
    pack_weights_s16(c.w.data(), c.n, c.k, c.packed->data());
  }
}

// Inputs: full-range activations (extreme: mostly the most negative value, with the weights
// at +-wmax, for the largest |acc|); weights in [-wmax, wmax] (127, or 2047 for int16).
template <class TA, class TW>
void fill_inputs(GemmCase<TA, TW>& c, std::mt19937_64& g, bool extreme, bool dual) {
  constexpr int32_t wmax = weight_max<TW>();
  c.lda = c.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 9)));
  c.ldb = c.k + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 9)));
  c.ldc = c.n + (g() % 3 == 0 ? 0 : int(rand_range(g, 1, 5)));
  // Exactly what the kernels may read: the last row ends at the guard page.
  const size_t a_len = static_cast<size_t>(c.m - 1) * c.lda + c.k;
  c.a = std::make_unique<Guarded<TA>>(a_len);
  for (size_t i = 0; i < a_len; ++i) (*c.a)[i] = rand_act<TA>(g, extreme);
  if (dual) {
    const size_t b_len = static_cast<size_t>(c.m - 1) * c.ldb + c.k;
    c.b = std::make_unique<Guarded<TA>>(b_len);
    for (size_t i = 0; i < b_len; ++i) (*c.b)[i] = rand_act<TA>(g, extreme);
  }
  std::vector<TW> w(static_cast<size_t>(c.n) * c.k);
  for (size_t i = 0; i < w.size(); ++i) {
    if (extreme)
      w[i] = TW((i / c.k) % 3 == 2 ? TW(rand_range(g, -wmax, wmax))
                                   : ((i / c.k) % 3 ? wmax : -wmax));
    else
      w[i] = TW(rand_range(g, -wmax, wmax));
  }
  c.w = std::move(w);
  pack_case(c);
}

// Biases: typical (about the accumulator's size) or up to |2^29|.
void fill_bias(std::vector<int32_t>& bias, std::mt19937_64& g, int n, double acc_sd) {
  bias.resize(static_cast<size_t>(n));
  const bool big = g() % 3 == 0;
  const int64_t lim =
      big ? (int64_t(1) << 29) : std::min<int64_t>(int64_t(1) << 29, int64_t(2 * acc_sd) + 1);
  for (auto& b : bias) b = int32_t(rand_range(g, -lim, lim));
  if (big) bias[0] = (g() & 1) ? (int32_t(1) << 29) : -(int32_t(1) << 29);
}

template <class TA, class TW = int8_t>
double acc_sd_of(int k) {
  return (sizeof(TA) == 1 ? 73.9 : 18918.0) * (sizeof(TW) == 1 ? 73.5 : 1182.0) *
         std::sqrt(double(k));
}

template <class TA, class TW = int8_t>
GemmCase<TA, TW> make_case(const Shape& s, std::mt19937_64& g, bool dual, double target,
                           bool force_extreme = false) {
  GemmCase<TA, TW> c;
  c.m = s.m;
  c.k = s.k;
  c.n = s.n;
  const bool extreme = force_extreme || g() % 8 == 0;
  fill_inputs(c, g, extreme, dual);
  const double sd = extreme ? 128.0 * weight_max<TW>() * (sizeof(TA) == 1 ? 1.0 : 256.0) * c.k
                            : acc_sd_of<TA, TW>(c.k);
  fill_bias(c.bias, g, c.n, sd);
  const int regime = g() % 4 == 0 ? 1 : 0;  // 1: every multiplier random over the whole range
  c.mult.resize(static_cast<size_t>(c.n));
  c.dual.resize(static_cast<size_t>(c.n));
  for (int o = 0; o < c.n; ++o) {
    c.mult[o] = rand_mult(g, sd, target, regime);
    c.dual[o] = rand_dual(g, sd, target, regime);
  }
  return c;
}

// The test body for the requantising single-input GEMMs (int8 or int16 activations and outputs,
// int8 or int16 weights).
template <class TA, class TC, class TW = int8_t, class Fn>
void check_requant_gemm(Fn ref, Fn simd, uint64_t seed) {
  std::mt19937_64 g(seed);
  Stats st;
  std::vector<Shape> shapes = test_shapes(seed);
  if (sizeof(TW) == 2) {
    // int16 weights: more k around the int32 chunks of the SIMD kernels (16 pairs = 32 k).
    for (int k : {30, 34, 35, 95, 96, 97, 191, 1023, 1025, 2047})
      shapes.push_back({pick(g, kMs), k, pick(g, kNs)});
  }
  for (const Shape& s : shapes) {
    GemmCase<TA, TW> c =
        make_case<TA, TW>(s, g, false, 0.15 * (double(Range<TC>::hi) - Range<TC>::lo));
    const OutParams op = rand_out_params<TC>(g);
    RequantParams p;
    p.bias = c.bias.data();
    p.multiplier = c.mult.data();
    p.out_zero_point = op.zp;
    p.out_min = op.lo;
    p.out_max = op.hi;
    ASSERT_TRUE((compare_outputs<TC>(
        c.m, c.n, c.ldc,
        [&](TC* out) { ref(c.a->data(), c.m, c.k, c.lda, c.packed->data(), c.n, p, out, c.ldc); },
        [&](TC* out) { simd(c.a->data(), c.m, c.k, c.lda, c.packed->data(), c.n, p, out, c.ldc); },
        op.lo, op.hi, &st)))
        << "m " << c.m << " k " << c.k << " n " << c.n << " lda " << c.lda << " ldc " << c.ldc
        << " zp " << op.zp << " [" << op.lo << ", " << op.hi << "]";
  }
  std::printf("[cases] %lld shapes, %lld outputs compared, %.1f%% strictly inside the clamp\n",
              static_cast<long long>(st.cases), static_cast<long long>(st.outputs),
              100.0 * double(st.interior) / double(st.outputs));
  EXPECT_GT(st.interior, st.outputs / 5) << "most outputs saturated: the test says little";
}

template <class TC, class Fn>
void check_dual_gemm(Fn ref, Fn simd, uint64_t seed) {
  std::mt19937_64 g(seed);
  Stats st;
  for (const Shape& s : test_shapes(seed)) {
    GemmCase<int8_t> c =
        make_case<int8_t>(s, g, true, 0.15 * (double(Range<TC>::hi) - Range<TC>::lo));
    const OutParams op = rand_out_params<TC>(g);
    DualRequantParams p;
    p.bias = c.bias.data();
    p.multiplier = c.dual.data();
    p.out_zero_point = op.zp;
    p.out_min = op.lo;
    p.out_max = op.hi;
    ASSERT_TRUE((compare_outputs<TC>(
        c.m, c.n, c.ldc,
        [&](TC* out) {
          ref(c.a->data(), c.lda, c.b->data(), c.ldb, c.m, c.k, c.packed->data(), c.n, p, out,
              c.ldc);
        },
        [&](TC* out) {
          simd(c.a->data(), c.lda, c.b->data(), c.ldb, c.m, c.k, c.packed->data(), c.n, p, out,
               c.ldc);
        },
        op.lo, op.hi, &st)))
        << "m " << c.m << " k " << c.k << " n " << c.n << " lda " << c.lda << " ldb " << c.ldb
        << " ldc " << c.ldc << " zp " << op.zp << " [" << op.lo << ", " << op.hi << "]";
  }
  std::printf("[cases] %lld shapes, %lld outputs compared, %.1f%% strictly inside the clamp\n",
              static_cast<long long>(st.cases), static_cast<long long>(st.outputs),
              100.0 * double(st.interior) / double(st.outputs));
  EXPECT_GT(st.interior, st.outputs / 5) << "most outputs saturated: the test says little";
}

template <class TA, class TC, class Fn>
void check_raw_gemm(Fn ref, Fn simd, uint64_t seed) {
  std::mt19937_64 g(seed);
  Stats st;
  for (const Shape& s : test_shapes(seed)) {
    GemmCase<TA> c = make_case<TA>(s, g, false, 1.0);
    ASSERT_TRUE((compare_outputs<TC>(
        c.m, c.n, c.ldc,
        [&](TC* out) { ref(c.a->data(), c.m, c.k, c.lda, c.packed->data(), c.n, out, c.ldc); },
        [&](TC* out) { simd(c.a->data(), c.m, c.k, c.lda, c.packed->data(), c.n, out, c.ldc); },
        INT64_MIN, INT64_MAX, &st)))
        << "m " << c.m << " k " << c.k << " n " << c.n << " lda " << c.lda << " ldc " << c.ldc;
  }
  std::printf("[cases] %lld shapes, %lld outputs compared\n", static_cast<long long>(st.cases),
              static_cast<long long>(st.outputs));
}

TEST_P(X86Kernels, GemmS8S8S32) {
  check_raw_gemm<int8_t, int32_t>(gemm_s8s8_s32_scalar, be_->s8s8_s32, 1001);
}
TEST_P(X86Kernels, GemmS8S8Requant) {
  check_requant_gemm<int8_t, int8_t>(gemm_s8s8_requant_scalar, be_->s8s8_requant, 1002);
}
TEST_P(X86Kernels, GemmS8S8RequantS16) {
  check_requant_gemm<int8_t, int16_t>(gemm_s8s8_requant_s16_scalar, be_->s8s8_requant_s16, 1003);
}
TEST_P(X86Kernels, GemmDualS8S8Requant) {
  check_dual_gemm<int8_t>(gemm_dual_s8s8_requant_scalar, be_->dual, 1004);
}
TEST_P(X86Kernels, GemmDualS8S8RequantS16) {
  check_dual_gemm<int16_t>(gemm_dual_s8s8_requant_s16_scalar, be_->dual_s16, 1005);
}
TEST_P(X86Kernels, GemmS16S8Requant) {
  check_requant_gemm<int16_t, int8_t>(gemm_s16s8_requant_scalar, be_->s16s8_requant, 1006);
}
TEST_P(X86Kernels, GemmS16S8RequantS16) {
  check_requant_gemm<int16_t, int16_t>(gemm_s16s8_requant_s16_scalar, be_->s16s8_requant_s16, 1007);
}
TEST_P(X86Kernels, GemmS16S8S64) {
  check_raw_gemm<int16_t, int64_t>(gemm_s16s8_s64_scalar, be_->s16s8_s64, 1008);
}
TEST_P(X86Kernels, GemmS16S16Requant) {
  check_requant_gemm<int16_t, int8_t, int16_t>(gemm_s16s16_requant_scalar, be_->s16s16_requant,
                                               1013);
}
TEST_P(X86Kernels, GemmS16S16RequantS16) {
  check_requant_gemm<int16_t, int16_t, int16_t>(gemm_s16s16_requant_s16_scalar,
                                                be_->s16s16_requant_s16, 1014);
}

// int16 weights at the extremes: all activations -32768 and weights +-2047 (|acc| up to
// 2^37, every int32 chunk of 16 pairs at 2146435072, just below 2^31, so that a chunk one pair
// longer overflows), the usual random extreme mix, k around the chunks, biases at +-2^29, every
// right shift 1..62 across the channels, and small accumulators (every 4th channel nearly
// all-zero weights) next to huge ones in the same vector.
TEST_P(X86Kernels, S16S16ExtremeAccumulatorsAndEveryShift) {
  std::mt19937_64 g(1015);
  Stats st;
  for (int k : {1, 2, 31, 32, 33, 34, 63, 64, 65, 66, 97, 1024, 1025, 2047, 2048}) {
    for (int n : {62, 64, 17}) {
      for (int all_min : {1, 0}) {
        const Shape s{int(rand_range(g, 1, 17)), k, n};
        GemmCase<int16_t, int16_t> c = make_case<int16_t, int16_t>(s, g, false, 1000.0, true);
        if (all_min)
          for (size_t i = 0; i < c.a->size(); ++i) (*c.a)[i] = -32768;
        for (int o = 3; o < n; o += 4)
          for (int i = 0; i < k; ++i)
            c.w[static_cast<size_t>(o) * k + i] = i % 61 == 7 ? int16_t(rand_range(g, -2, 2)) : 0;
        pack_case(c);
        for (int o = 0; o < n; ++o) {
          const int sh = 1 + o % 62;
          c.mult[o] = make_mult(int32_t(rand_range(g, int64_t(1) << 30, INT32_MAX)), sh);
          c.bias[o] = (o % 3 == 0) ? (int32_t(1) << 29) : (o % 3 == 1 ? -(int32_t(1) << 29) : 0);
          if (o % 4 == 3) c.bias[o] = int32_t(rand_range(g, -100, 100));
        }
        for (int zp : {0, -3, 100}) {
          RequantParams p;
          p.bias = c.bias.data();
          p.multiplier = c.mult.data();
          p.out_zero_point = zp;
          p.out_min = zp == -3 ? -3 : -32768;
          p.out_max = 32767;
          ASSERT_TRUE((compare_outputs<int16_t>(
              c.m, n, c.ldc,
              [&](int16_t* out) {
                gemm_s16s16_requant_s16_scalar(c.a->data(), c.m, k, c.lda, c.packed->data(), n, p,
                                               out, c.ldc);
              },
              [&](int16_t* out) {
                be_->s16s16_requant_s16(c.a->data(), c.m, k, c.lda, c.packed->data(), n, p, out,
                                        c.ldc);
              },
              p.out_min, p.out_max, &st)))
              << "s16s16 -> s16 m " << c.m << " k " << k << " n " << n << " zp " << zp
              << " all -32768 " << all_min;
          p.out_min = zp == -3 ? -3 : -128;
          p.out_max = 127;
          ASSERT_TRUE((compare_outputs<int8_t>(
              c.m, n, c.ldc,
              [&](int8_t* out) {
                gemm_s16s16_requant_scalar(c.a->data(), c.m, k, c.lda, c.packed->data(), n, p, out,
                                           c.ldc);
              },
              [&](int8_t* out) {
                be_->s16s16_requant(c.a->data(), c.m, k, c.lda, c.packed->data(), n, p, out,
                                    c.ldc);
              },
              p.out_min, p.out_max, &st)))
              << "s16s16 -> s8 m " << c.m << " k " << k << " n " << n << " zp " << zp
              << " all -32768 " << all_min;
        }
      }
    }
  }
  std::printf("[cases] %lld calls compared\n", static_cast<long long>(st.cases));
}

// The largest accumulators (all activations at the most negative value, weights +-127, k up
// to 2048: |acc| up to 2^33 for int16 inputs, beyond int32, through the nested int64 formula of
// requantize_i64 and its saturation), biases at +-2^29, every right shift 1..62 across the
// channels.
TEST_P(X86Kernels, ExtremeAccumulatorsAndEveryShift) {
  std::mt19937_64 g(1010);
  Stats st;
  for (int k : {4, 255, 1024, 1025, 1920, 2048}) {
    for (int n : {62, 64, 17}) {
      const Shape s{int(rand_range(g, 1, 9)), k, n};
      GemmCase<int16_t> c16 = make_case<int16_t>(s, g, false, 1000.0, true);
      GemmCase<int8_t> c8 = make_case<int8_t>(s, g, true, 40.0, true);
      // Every 4th channel of the int16 case nearly all-zero weights: small accumulators next
      // to ones beyond int32 in the same vector, with scales >= 1 (n <= 30) not saturating.
      for (int o = 3; o < n; o += 4)
        for (int i = 0; i < k; ++i)
          c16.w[static_cast<size_t>(o) * k + i] = i % 61 == 7 ? int8_t(rand_range(g, -2, 2)) : 0;
      pack_weights_s8(c16.w.data(), n, k, c16.packed->data());
      for (int o = 0; o < n; ++o) {
        const int sh = 1 + o % 62;
        const int32_t mm = int32_t(rand_range(g, int64_t(1) << 30, INT32_MAX));
        c16.mult[o] = c8.mult[o] = make_mult(mm, sh);
        c8.dual[o].n = sh;
        c16.bias[o] = c8.bias[o] =
            (o % 3 == 0) ? (int32_t(1) << 29) : (o % 3 == 1 ? -(int32_t(1) << 29) : 0);
        if (o % 4 == 3) c16.bias[o] = int32_t(rand_range(g, -100, 100));
      }
      for (int zp : {0, -3, 100}) {
        RequantParams p;
        p.bias = c16.bias.data();
        p.multiplier = c16.mult.data();
        p.out_zero_point = zp;
        p.out_min = zp == -3 ? -3 : -32768;
        p.out_max = 32767;
        ASSERT_TRUE((compare_outputs<int16_t>(
            c16.m, n, c16.ldc,
            [&](int16_t* out) {
              gemm_s16s8_requant_s16_scalar(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n,
                                            p, out, c16.ldc);
            },
            [&](int16_t* out) {
              be_->s16s8_requant_s16(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n, p,
                                     out, c16.ldc);
            },
            p.out_min, p.out_max, &st)))
            << "s16s8 m " << c16.m << " k " << k << " n " << n << " zp " << zp;
        p.out_min = zp == -3 ? -3 : -128;
        p.out_max = 127;
        ASSERT_TRUE((compare_outputs<int8_t>(
            c16.m, n, c16.ldc,
            [&](int8_t* out) {
              gemm_s16s8_requant_scalar(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n, p,
                                        out, c16.ldc);
            },
            [&](int8_t* out) {
              be_->s16s8_requant(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n, p, out,
                                 c16.ldc);
            },
            p.out_min, p.out_max, &st)))
            << "s16s8 -> s8 m " << c16.m << " k " << k << " n " << n << " zp " << zp;
        RequantParams p8 = p;
        p8.bias = c8.bias.data();
        p8.multiplier = c8.mult.data();
        ASSERT_TRUE((compare_outputs<int8_t>(
            c8.m, n, c8.ldc,
            [&](int8_t* out) {
              gemm_s8s8_requant_scalar(c8.a->data(), c8.m, k, c8.lda, c8.packed->data(), n, p8, out,
                                       c8.ldc);
            },
            [&](int8_t* out) {
              be_->s8s8_requant(c8.a->data(), c8.m, k, c8.lda, c8.packed->data(), n, p8, out,
                                c8.ldc);
            },
            p8.out_min, p8.out_max, &st)))
            << "s8s8 m " << c8.m << " k " << k << " n " << n << " zp " << zp;
        DualRequantParams pd;
        pd.bias = c8.bias.data();
        pd.multiplier = c8.dual.data();
        pd.out_zero_point = zp;
        pd.out_min = -32768;
        pd.out_max = 32767;
        ASSERT_TRUE((compare_outputs<int16_t>(
            c8.m, n, c8.ldc,
            [&](int16_t* out) {
              gemm_dual_s8s8_requant_s16_scalar(c8.a->data(), c8.lda, c8.b->data(), c8.ldb, c8.m, k,
                                                c8.packed->data(), n, pd, out, c8.ldc);
            },
            [&](int16_t* out) {
              be_->dual_s16(c8.a->data(), c8.lda, c8.b->data(), c8.ldb, c8.m, k, c8.packed->data(),
                            n, pd, out, c8.ldc);
            },
            pd.out_min, pd.out_max, &st)))
            << "dual m " << c8.m << " k " << k << " n " << n << " zp " << zp;
      }
      ASSERT_TRUE((compare_outputs<int64_t>(
          c16.m, n, c16.ldc,
          [&](int64_t* out) {
            gemm_s16s8_s64_scalar(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n, out,
                                  c16.ldc);
          },
          [&](int64_t* out) {
            be_->s16s8_s64(c16.a->data(), c16.m, k, c16.lda, c16.packed->data(), n, out, c16.ldc);
          },
          INT64_MIN, INT64_MAX, &st)))
          << "s64 m " << c16.m << " k " << k << " n " << n;
    }
  }
  std::printf("[cases] %lld calls compared\n", static_cast<long long>(st.cases));
}

// Exact ties of the rounding rule (round half up, both signs) in every epilogue: small inputs
// and power-of-two scales (M = 2^30 or 3 2^29, n = 31..34), so that a large share of the
// outputs sits exactly between two integers and none saturates.
TEST_P(X86Kernels, TiesRoundUp) {
  std::mt19937_64 g(1012);
  Stats st;
  for (int it = 0; it < 40; ++it) {
    const Shape s{int(rand_range(g, 1, 20)), pick(g, kKs), pick(g, kNs)};
    GemmCase<int8_t> c8 = make_case<int8_t>(s, g, true, 40.0);
    GemmCase<int16_t> c16 = make_case<int16_t>(s, g, false, 40.0);
    GemmCase<int16_t, int16_t> cw = make_case<int16_t, int16_t>(s, g, false, 40.0);
    auto small = [&]() { return int(rand_range(g, -3, 3)); };
    for (size_t i = 0; i < c8.a->size(); ++i) (*c8.a)[i] = int8_t(small());
    for (size_t i = 0; i < c8.b->size(); ++i) (*c8.b)[i] = int8_t(small());
    for (size_t i = 0; i < c16.a->size(); ++i) (*c16.a)[i] = int16_t(small());
    std::vector<int8_t> w(static_cast<size_t>(s.n) * s.k);
    for (auto& x : w) x = int8_t(small());
    pack_weights_s8(w.data(), s.n, s.k, c8.packed->data());
    pack_weights_s8(w.data(), s.n, s.k, c16.packed->data());
    for (size_t i = 0; i < cw.a->size(); ++i) (*cw.a)[i] = int16_t(small());
    for (size_t i = 0; i < w.size(); ++i) cw.w[i] = int16_t(w[i] * (i % 5 == 0 ? 1 : 2));
    pack_case(cw);
    for (int o = 0; o < s.n; ++o) {
      const int32_t mm = (o % 2) ? (int32_t(1) << 30) : (int32_t(3) << 29);
      const int sh = 31 + o % 4;
      c8.mult[o] = c16.mult[o] = make_mult(mm, sh);
      c8.dual[o] =
          make_dual_parts(int32_t(1) << 30, (o % 3) ? int32_t(1) << 30 : int32_t(3) << 29, sh);
      c8.bias[o] = c16.bias[o] = int32_t(rand_range(g, -50, 50));
    }
    const int m = s.m, k = s.k, n = s.n, ldc = c8.ldc;
    RequantParams p;
    p.bias = c8.bias.data();
    p.multiplier = c8.mult.data();
    p.out_zero_point = int32_t(rand_range(g, -5, 5));
    DualRequantParams pd;
    pd.bias = c8.bias.data();
    pd.multiplier = c8.dual.data();
    pd.out_zero_point = p.out_zero_point;
    const int8_t* a = c8.a->data();
    const int8_t* b = c8.b->data();
    const int16_t* a16 = c16.a->data();
    const int8_t* w8 = c8.packed->data();
    const int8_t* w16 = c16.packed->data();
    const int lda = c8.lda, ldb = c8.ldb, lda16 = c16.lda;
    ASSERT_TRUE((compare_outputs<int8_t>(
        m, n, ldc, [&](int8_t* o) { gemm_s8s8_requant_scalar(a, m, k, lda, w8, n, p, o, ldc); },
        [&](int8_t* o) { be_->s8s8_requant(a, m, k, lda, w8, n, p, o, ldc); }, -128, 127, &st)))
        << "s8s8 -> s8 m " << m << " k " << k << " n " << n;
    ASSERT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) { gemm_s8s8_requant_s16_scalar(a, m, k, lda, w8, n, p, o, ldc); },
        [&](int16_t* o) { be_->s8s8_requant_s16(a, m, k, lda, w8, n, p, o, ldc); }, -128, 127,
        &st)))
        << "s8s8 -> s16 m " << m << " k " << k << " n " << n;
    ASSERT_TRUE((compare_outputs<int8_t>(
        m, n, ldc,
        [&](int8_t* o) { gemm_dual_s8s8_requant_scalar(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); },
        [&](int8_t* o) { be_->dual(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); }, -128, 127, &st)))
        << "dual -> s8 m " << m << " k " << k << " n " << n;
    ASSERT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) {
          gemm_dual_s8s8_requant_s16_scalar(a, lda, b, ldb, m, k, w8, n, pd, o, ldc);
        },
        [&](int16_t* o) { be_->dual_s16(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); }, -128, 127,
        &st)))
        << "dual -> s16 m " << m << " k " << k << " n " << n;
    p.bias = c16.bias.data();
    p.multiplier = c16.mult.data();
    ASSERT_TRUE((compare_outputs<int8_t>(
        m, n, c16.ldc,
        [&](int8_t* o) { gemm_s16s8_requant_scalar(a16, m, k, lda16, w16, n, p, o, c16.ldc); },
        [&](int8_t* o) { be_->s16s8_requant(a16, m, k, lda16, w16, n, p, o, c16.ldc); }, -128, 127,
        &st)))
        << "s16s8 -> s8 m " << m << " k " << k << " n " << n;
    ASSERT_TRUE((compare_outputs<int16_t>(
        m, n, c16.ldc,
        [&](int16_t* o) { gemm_s16s8_requant_s16_scalar(a16, m, k, lda16, w16, n, p, o, c16.ldc); },
        [&](int16_t* o) { be_->s16s8_requant_s16(a16, m, k, lda16, w16, n, p, o, c16.ldc); }, -128,
        127, &st)))
        << "s16s8 -> s16 m " << m << " k " << k << " n " << n;
    const int16_t* aw = cw.a->data();
    const int16_t* ww = cw.packed->data();
    const int ldaw = cw.lda, ldcw = cw.ldc;
    ASSERT_TRUE((compare_outputs<int8_t>(
        m, n, ldcw,
        [&](int8_t* o) { gemm_s16s16_requant_scalar(aw, m, k, ldaw, ww, n, p, o, ldcw); },
        [&](int8_t* o) { be_->s16s16_requant(aw, m, k, ldaw, ww, n, p, o, ldcw); }, -128, 127,
        &st)))
        << "s16s16 -> s8 m " << m << " k " << k << " n " << n;
    ASSERT_TRUE((compare_outputs<int16_t>(
        m, n, ldcw,
        [&](int16_t* o) { gemm_s16s16_requant_s16_scalar(aw, m, k, ldaw, ww, n, p, o, ldcw); },
        [&](int16_t* o) { be_->s16s16_requant_s16(aw, m, k, ldaw, ww, n, p, o, ldcw); }, -128, 127,
        &st)))
        << "s16s16 -> s16 m " << m << " k " << k << " n " << n;
  }
  std::printf("[cases] %lld calls, %.1f%% of the outputs strictly inside the clamp\n",
              static_cast<long long>(st.cases), 100.0 * double(st.interior) / double(st.outputs));
  EXPECT_GT(st.interior, st.outputs / 2);
}

// Every output position outside [m x n] (the ldc padding, before the first and after the last
// row) is untouched, for every function, on shapes with partial vectors everywhere.
TEST_P(X86Kernels, OutputOutsideTheMatrixUntouched) {
  std::mt19937_64 g(1011);
  Stats st;
  for (const Shape& s : {Shape{1, 5, 1}, Shape{7, 33, 17}, Shape{13, 64, 47}, Shape{65, 129, 33},
                         Shape{3, 1, 255}, Shape{9, 1100, 31}}) {
    GemmCase<int8_t> c8 = make_case<int8_t>(s, g, true, 40.0);
    GemmCase<int16_t> c16 = make_case<int16_t>(s, g, false, 40.0);
    GemmCase<int16_t, int16_t> cw = make_case<int16_t, int16_t>(s, g, false, 40.0);
    const int ldc = s.n + 3;
    RequantParams p;
    p.bias = c8.bias.data();
    p.multiplier = c8.mult.data();
    DualRequantParams pd;
    pd.bias = c8.bias.data();
    pd.multiplier = c8.dual.data();
    const int m = s.m, k = s.k, n = s.n;
    const int8_t* a = c8.a->data();
    const int8_t* b = c8.b->data();
    const int16_t* a16 = c16.a->data();
    const int8_t* w8 = c8.packed->data();
    const int8_t* w16 = c16.packed->data();
    const int lda = c8.lda, ldb = c8.ldb, lda16 = c16.lda;
    RequantParams p16 = p;
    p16.bias = c16.bias.data();
    p16.multiplier = c16.mult.data();
    EXPECT_TRUE((compare_outputs<int32_t>(
        m, n, ldc, [&](int32_t* o) { gemm_s8s8_s32_scalar(a, m, k, lda, w8, n, o, ldc); },
        [&](int32_t* o) { be_->s8s8_s32(a, m, k, lda, w8, n, o, ldc); }, INT64_MIN, INT64_MAX,
        &st)));
    EXPECT_TRUE((compare_outputs<int8_t>(
        m, n, ldc, [&](int8_t* o) { gemm_s8s8_requant_scalar(a, m, k, lda, w8, n, p, o, ldc); },
        [&](int8_t* o) { be_->s8s8_requant(a, m, k, lda, w8, n, p, o, ldc); }, -128, 127, &st)));
    EXPECT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) { gemm_s8s8_requant_s16_scalar(a, m, k, lda, w8, n, p, o, ldc); },
        [&](int16_t* o) { be_->s8s8_requant_s16(a, m, k, lda, w8, n, p, o, ldc); }, -128, 127,
        &st)));
    EXPECT_TRUE((compare_outputs<int8_t>(
        m, n, ldc,
        [&](int8_t* o) { gemm_dual_s8s8_requant_scalar(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); },
        [&](int8_t* o) { be_->dual(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); }, -128, 127, &st)));
    EXPECT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) {
          gemm_dual_s8s8_requant_s16_scalar(a, lda, b, ldb, m, k, w8, n, pd, o, ldc);
        },
        [&](int16_t* o) { be_->dual_s16(a, lda, b, ldb, m, k, w8, n, pd, o, ldc); }, -128, 127,
        &st)));
    EXPECT_TRUE((compare_outputs<int8_t>(
        m, n, ldc,
        [&](int8_t* o) { gemm_s16s8_requant_scalar(a16, m, k, lda16, w16, n, p16, o, ldc); },
        [&](int8_t* o) { be_->s16s8_requant(a16, m, k, lda16, w16, n, p16, o, ldc); }, -128, 127,
        &st)));
    EXPECT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) { gemm_s16s8_requant_s16_scalar(a16, m, k, lda16, w16, n, p16, o, ldc); },
        [&](int16_t* o) { be_->s16s8_requant_s16(a16, m, k, lda16, w16, n, p16, o, ldc); }, -128,
        127, &st)));
    EXPECT_TRUE((compare_outputs<int64_t>(
        m, n, ldc, [&](int64_t* o) { gemm_s16s8_s64_scalar(a16, m, k, lda16, w16, n, o, ldc); },
        [&](int64_t* o) { be_->s16s8_s64(a16, m, k, lda16, w16, n, o, ldc); }, INT64_MIN, INT64_MAX,
        &st)));
    RequantParams pw = p;
    pw.bias = cw.bias.data();
    pw.multiplier = cw.mult.data();
    const int16_t* aw = cw.a->data();
    const int16_t* ww = cw.packed->data();
    const int ldaw = cw.lda;
    EXPECT_TRUE((compare_outputs<int8_t>(
        m, n, ldc,
        [&](int8_t* o) { gemm_s16s16_requant_scalar(aw, m, k, ldaw, ww, n, pw, o, ldc); },
        [&](int8_t* o) { be_->s16s16_requant(aw, m, k, ldaw, ww, n, pw, o, ldc); }, -128, 127,
        &st)));
    EXPECT_TRUE((compare_outputs<int16_t>(
        m, n, ldc,
        [&](int16_t* o) { gemm_s16s16_requant_s16_scalar(aw, m, k, ldaw, ww, n, pw, o, ldc); },
        [&](int16_t* o) { be_->s16s16_requant_s16(aw, m, k, ldaw, ww, n, pw, o, ldc); }, -128,
        127, &st)));
  }
  EXPECT_EQ(st.cases, 6 * 10);
}

// ---------------------------------------------------------------------------------------------
// Residual add
// ---------------------------------------------------------------------------------------------

TEST_P(X86Kernels, AddS16S16S16) {
  std::mt19937_64 g(1020);
  std::vector<size_t> lengths;
  for (size_t n = 0; n <= 40; ++n) lengths.push_back(n);
  for (size_t n : {63, 64, 65, 255, 256, 257, 1000, 4099}) lengths.push_back(n);
  std::vector<AddParams> params;
  auto add = [&](DualMultiplier m, int32_t za, int32_t zb, int32_t zo) {
    AddParams p;
    p.multiplier = m;
    p.a_zero_point = za;
    p.b_zero_point = zb;
    p.out_zero_point = zo;
    params.push_back(p);
  };
  add(make_dual_parts(1 << 30, 1 << 30, 31), 0, 0, 0);  // a/2 + b/2: ties
  add(make_dual_parts(1 << 30, 3 << 29, 31), -1, 2, -7);
  add(make_dual_parts(INT32_MAX, 1 << 30, 1), 5, -5, 0);  // saturating
  add(make_dual_parts(INT32_MAX, INT32_MAX - 3, 62), 0, 0, 9);
  add(DualMultiplier(), 3, 4, -7);  // zero multiplier
  add(make_dual_parts(1 << 30, 0, 30), 32767, -32768, 12345);
  add(make_dual_parts(0, INT32_MAX, 33), 0, 0, INT32_MAX - 2);
  add(make_dual_parts(0, INT32_MAX, 33), 0, 0, INT32_MIN + 2);
  for (int i = 0; i < 40; ++i) {
    DualMultiplier m;
    ASSERT_TRUE(quant::try_quantize_dual_multiplier(
        std::ldexp(0.5 + uniform(g), int(rand_range(g, -12, 3))),
        std::ldexp(0.5 + uniform(g), int(rand_range(g, -12, 3))) * (i % 5 == 0 ? 0.0 : 1.0), &m));
    add(m, int32_t(rand_range(g, -40000, 40000)), int32_t(rand_range(g, -40000, 40000)),
        int32_t(rand_range(g, -40000, 40000)));
  }
  for (int i = 0; i < 20; ++i)  // any valid parts
    add(make_dual_parts(int32_t(rand_range(g, int64_t(1) << 30, INT32_MAX)),
                        int32_t(rand_range(g, 0, INT32_MAX)), int32_t(rand_range(g, 1, 62))),
        int32_t(rand_range(g, -100, 100)), int32_t(rand_range(g, -100, 100)),
        int32_t(rand_range(g, -100, 100)));
  int64_t calls = 0, inside = 0, total = 0;
  for (const AddParams& p : params)
    for (size_t n : lengths) {
      Guarded<int16_t> a(n), b(n);
      for (size_t i = 0; i < n; ++i) {
        a[i] = int16_t(rand_range(g, -32768, 32767));
        b[i] = int16_t(rand_range(g, -32768, 32767));
        if (i % 17 == 3) a[i] = (i & 32) ? 32767 : -32768;
        if (i % 13 == 5) b[i] = (i & 64) ? 32767 : -32768;
      }
      Stats st;
      ASSERT_TRUE((compare_outputs<int16_t>(
          1, int(n), int(n),
          [&](int16_t* o) { add_s16s16_s16_scalar(a.data(), b.data(), n, p, o); },
          [&](int16_t* o) { be_->add(a.data(), b.data(), n, p, o); }, -32768, 32767, &st)))
          << "n " << n << " ma " << p.multiplier.ma << " mb " << p.multiplier.mb << " shift "
          << p.multiplier.n << " za " << p.a_zero_point << " zb " << p.b_zero_point << " zo "
          << p.out_zero_point;
      // In place (out == a, out == b): the runtime's residual adds.
      std::vector<int16_t> want(n);
      add_s16s16_s16_scalar(a.data(), b.data(), n, p, want.data());
      std::vector<int16_t> x(a.data(), a.data() + n), y(b.data(), b.data() + n);
      be_->add(x.data(), y.data(), n, p, x.data());
      ASSERT_TRUE(std::equal(want.begin(), want.end(), x.begin())) << "in place (a), n " << n;
      x.assign(a.data(), a.data() + n);
      be_->add(x.data(), y.data(), n, p, y.data());
      ASSERT_TRUE(std::equal(want.begin(), want.end(), y.begin())) << "in place (b), n " << n;
      calls += 1;
      inside += st.interior;
      total += st.outputs;
    }
  std::printf("[cases] %lld calls, %lld outputs, %.1f%% not saturated\n",
              static_cast<long long>(calls), static_cast<long long>(total),
              100.0 * double(inside) / double(total));
}

INSTANTIATE_TEST_SUITE_P(Backends, X86Kernels, testing::Range(0, kNumBackends),
                         [](const testing::TestParamInfo<int>& param_info) {
                           return std::string(kBackends[param_info.param].name);
                         });

}  // namespace
}  // namespace kernels
}  // namespace vedet
