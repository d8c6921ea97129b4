// The x86 SIMD attention kernels (runtime/src/kernels/x86/attention_*.cc) against the scalar
// reference (attention_scalar.cc, quant::softmax_exp), byte for byte:
//   * the vectorised softmax_exp of each backend (the kernel's own code path, including the
//     exact d0 skip) equals quant::softmax_exp on strided sweeps of the score difference over
//     the whole int32 range and beyond (clamped), densely near 0 and near d0, for many to_exp2
//     multipliers (every shift the host builder can produce) and prob_one values;
//   * the skip threshold d0 is sound (softmax_exp = 0 below it) and tight;
//   * attention_s8 / attention_s16 of each backend equal the scalar kernels on randomized
//     shapes (rows, tokens across tile edges, head dimensions, strides), peaked and flat
//     scores, full-range values, zero points, output scales that saturate;
//   * nothing outside out's rows x hd and nothing beyond attention_scratch_bytes is written,
//     the result does not depend on the scratch content or its alignment (8 bytes suffices).
// A backend the CPU cannot run is skipped with GTEST_SKIP naming it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <initializer_list>
#include <random>
#include <string>
#include <vector>

#include "../../runtime/src/kernels/attention.h"
#include "../../runtime/src/kernels/x86/attention_x86.h"
#include "vedet/cpu_features.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"

namespace vedet {
namespace kernels {
namespace {

using quant::SoftmaxParams;

using AttS8 = void (*)(const int8_t*, int, int, const int8_t*, int, const int8_t*, int, int, int,
                       const AttentionParams&, int16_t*, int, void*);
using AttS16 = void (*)(const int16_t*, int, int, const int16_t*, int, const int8_t*, int, int,
                        int, const AttentionParams&, int16_t*, int, void*);
using ExpHook = bool (*)(const int32_t*, int, int32_t, const SoftmaxParams&, int32_t*);
using ThrHook = bool (*)(const SoftmaxParams&, int32_t*);

struct Backend {
  const char* name;
  bool (*runs)();
  AttS8 s8;
  AttS16 s16;
  ExpHook exp;
  ThrHook thr;
};

bool runs_avx2() {
  const CpuFeatures& f = cpu_features();
  return f.avx2 && f.fma;
}
bool runs_avxvnni() {
  const CpuFeatures& f = cpu_features();
  return f.avx2 && f.fma && f.avxvnni;
}
bool runs_avx512vnni() {
  const CpuFeatures& f = cpu_features();
  return f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl && f.avx512vnni && f.avx2 && f.fma;
}

const Backend kBackends[] = {
    {"avx2", runs_avx2, attention_s8_avx2, attention_s16_avx2, softmax_exp_avx2,
     attention_exp_threshold_avx2},
    {"avxvnni", runs_avxvnni, attention_s8_avxvnni, attention_s16_avxvnni, softmax_exp_avxvnni,
     attention_exp_threshold_avxvnni},
    {"avx512vnni", runs_avx512vnni, attention_s8_avx512vnni, attention_s16_avx512vnni,
     softmax_exp_avx512vnni, attention_exp_threshold_avx512vnni},
};

#define SKIP_IF_UNSUPPORTED(b)                                                               \
  do {                                                                                      \
    if (!(b).runs())                                                                        \
      GTEST_SKIP() << "this CPU lacks the instructions of the " << (b).name << " backend (" \
                   << cpu_features().describe() << ")";                                     \
  } while (0)

void report(const std::string& what, double value) {
  std::printf("[measured] %s = %.6g\n", what.c_str(), value);
}

class AttentionX86 : public ::testing::TestWithParam<int> {
 protected:
  const Backend& backend() const { return kBackends[GetParam()]; }
};

// =============================================================================================
// softmax_exp
// =============================================================================================

// Every to_exp2 the host builder can produce (M in [2^30, 2^31), n in [1, 30]) and the edges.
std::vector<SoftmaxParams> exp_param_sets() {
  std::vector<SoftmaxParams> out;
  const double log2e = 1.4426950408889634;
  const double smin = 1.0 / (log2e * 0x1p26);  // exp2_scale = 1
  const double scales[] = {smin, smin * 1.5, 1e-7, 3e-6, 1e-4, 2.7e-3, 0.05, 0.7, 3.3, 11.0};
  const int32_t probs[] = {32767, 255, 127, 1, 12345, 32766, 2, 16384};
  int i = 0;
  for (double s : scales) {
    SoftmaxParams p;
    EXPECT_TRUE(quant::prepare_softmax(s, probs[i % 8], &p)) << s;
    out.push_back(p);
    ++i;
  }
  for (int32_t P : probs) {
    SoftmaxParams p;
    EXPECT_TRUE(quant::prepare_softmax(1.7e-5, P, &p));
    out.push_back(p);
  }
  // Raw parts: every shift 1..30, random multipliers, including the extremes.
  std::mt19937_64 g(77);
  for (int n = 1; n <= 30; ++n) {
    SoftmaxParams p;
    const int64_t random_m = (int64_t(1) << 30) + int64_t(g() % (uint64_t(1) << 30));
    const int32_t m = n % 3 == 0 ? (int32_t(1) << 30) : n % 3 == 1 ? INT32_MAX : int32_t(random_m);
    EXPECT_TRUE(quant::QuantMultiplier::from_parts(m, 31 - n, &p.to_exp2));
    p.prob_one = probs[n % 8];
    out.push_back(p);
  }
  return out;
}

// Score differences to test: the whole range [-2^32 + 1, 0] strided, dense near 0 and near d0.
std::vector<int64_t> diffs_for(int32_t d0) {
  std::vector<int64_t> d;
  const int64_t lo = int64_t(INT32_MIN) - INT32_MAX;  // INT32_MIN - INT32_MAX
  for (int64_t x = 0; x >= lo; x -= 4099) d.push_back(x);  // ~1.05M values
  d.push_back(lo);
  for (int64_t x = -(int64_t(1) << 16); x <= 0; ++x) d.push_back(x);
  for (int64_t x = int64_t(d0) - 70000; x <= int64_t(d0) + 70000; ++x)
    if (x <= 0) d.push_back(x);
  for (int b = 0; b < 33; ++b) {
    const int64_t x = -(int64_t(1) << b);
    for (int64_t y = x - 3; y <= x + 3; ++y)
      if (y <= 0 && y >= lo) d.push_back(y);
  }
  return d;
}

TEST_P(AttentionX86, SoftmaxExpEqualsScalarOnSweeps) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  int64_t checked = 0, nonzero = 0;
  for (const SoftmaxParams& p : exp_param_sets()) {
    int32_t d0 = 0;
    ASSERT_TRUE(b.thr(p, &d0));
    const std::vector<int64_t> diffs = diffs_for(d0);
    // Row maxima: differences realised as s = max + d inside int32.
    for (int32_t m : {INT32_MAX, 0, 123456789, -1000}) {
      std::vector<int32_t> s, want, got;
      for (int64_t d : diffs) {
        const int64_t sc = int64_t(m) + d;
        if (sc < INT32_MIN || sc > INT32_MAX) continue;
        s.push_back(int32_t(sc));
      }
      // Scores above the maximum (clamped to d = 0) and odd lengths (lane tails).
      s.push_back(m == INT32_MAX ? m : m + 1);
      s.push_back(m);
      want.resize(s.size());
      got.assign(s.size(), -7);
      for (size_t j = 0; j < s.size(); ++j) want[j] = quant::softmax_exp(s[j], m, p);
      ASSERT_TRUE(b.exp(s.data(), int(s.size()), m, p, got.data()));
      for (size_t j = 0; j < s.size(); ++j) {
        ASSERT_EQ(got[j], want[j]) << b.name << ": score " << s[j] << " max " << m << " d "
                                   << int64_t(s[j]) - m << " M " << p.to_exp2.multiplier()
                                   << " n " << p.to_exp2.right_shift() << " P " << p.prob_one;
        nonzero += want[j] != 0;
      }
      checked += int64_t(s.size());
    }
  }
  EXPECT_GT(checked, 100000000 / 2);
  EXPECT_GT(nonzero, 1000000);
  report(std::string(b.name) + ": softmax_exp values compared", double(checked));
}

TEST_P(AttentionX86, SoftmaxExpRandomPairsAndShortLengths) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  std::mt19937_64 g(78);
  const std::vector<SoftmaxParams> sets = exp_param_sets();
  for (int it = 0; it < 3000; ++it) {
    const SoftmaxParams& p = sets[size_t(it) % sets.size()];
    const int n = int(g() % 40);
    const int32_t m = int32_t(g());
    std::vector<int32_t> s(size_t(n) + 1), want(size_t(n) + 1), got(size_t(n) + 1, -5);
    for (int j = 0; j < n; ++j) {
      const int mode = int(g() % 3);
      const int64_t span = mode == 0 ? (int64_t(1) << 32) : mode == 1 ? (int64_t(1) << 20) : 64;
      const int64_t sc = int64_t(m) - int64_t(g() % uint64_t(span));
      s[size_t(j)] = int32_t(std::max<int64_t>(INT32_MIN, sc));
      want[size_t(j)] = quant::softmax_exp(s[size_t(j)], m, p);
    }
    b.exp(s.data(), n, m, p, got.data());
    for (int j = 0; j < n; ++j) ASSERT_EQ(got[size_t(j)], want[size_t(j)]) << b.name << " j " << j;
    EXPECT_EQ(got[size_t(n)], -5) << "written past n";
  }
}

TEST_P(AttentionX86, SkipThresholdIsSoundAndTight) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  double worst_gap = 0.0;
  for (const SoftmaxParams& p : exp_param_sets()) {
    int32_t d0 = 0;
    ASSERT_TRUE(b.thr(p, &d0));
    ASSERT_GT(int64_t(d0), int64_t(INT32_MIN));
    // Sound: every d < d0 gives 0 (dense just below d0, then strided down to INT32_MIN).
    for (int64_t d = int64_t(d0) - 1; d >= int64_t(d0) - 200000 && d >= INT32_MIN; --d)
      ASSERT_EQ(quant::softmax_exp(int32_t(d), 0, p), 0) << "d " << d << " d0 " << d0;
    for (int64_t d = int64_t(d0) - 1; d >= INT32_MIN; d -= 9973)
      ASSERT_EQ(quant::softmax_exp(int32_t(d), 0, p), 0) << "d " << d << " d0 " << d0;
    // Tight: the last nonzero difference is within 1/32 octave (+ rounding) of d0.
    int64_t last_nonzero = 0;
    const int64_t step = std::max<int64_t>(1, -int64_t(d0) / 200000);
    for (int64_t d = 0; d >= int64_t(d0); d -= step)
      if (quant::softmax_exp(int32_t(d), 0, p) != 0) last_nonzero = d;
    // 1/32 octave of the exponent (the bound's granularity: one entry of softmax_exp2's
    // table; to_exp2 maps one score unit to R / 2^26 octaves), the sampling step and the
    // integer granularity of d.
    const double slack = double(last_nonzero - d0);
    const double cell = std::ldexp(1.0, 21) / quant::multiplier_to_double(p.to_exp2);
    EXPECT_LE(slack, cell + double(step) + 2.0)
        << "d0 " << d0 << " last nonzero " << last_nonzero << " P " << p.prob_one;
    if (d0 < -1000) worst_gap = std::max(worst_gap, slack / double(-int64_t(d0)));
  }
  report(std::string(b.name) + ": skip threshold slack (fraction of |d0|)", worst_gap);
}

TEST_P(AttentionX86, ParametersOutsideTheVectorPathFallBack) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  SoftmaxParams p;  // zero multiplier: every e_j = P
  p.prob_one = 1000;
  const int32_t s[5] = {0, -5, INT32_MIN, 7, 3};
  int32_t e[5];
  EXPECT_FALSE(b.exp(s, 5, 7, p, e));
  for (int j = 0; j < 5; ++j) EXPECT_EQ(e[j], quant::softmax_exp(s[j], 7, p));
  // Scale below 1 (n = 40): the scalar kernel's result.
  SoftmaxParams q;
  ASSERT_TRUE(quant::QuantMultiplier::from_parts(int32_t(1) << 30, 31 - 40, &q.to_exp2));
  q.prob_one = 32767;
  EXPECT_FALSE(b.exp(s, 5, 7, q, e));
  for (int j = 0; j < 5; ++j) EXPECT_EQ(e[j], quant::softmax_exp(s[j], 7, q));
}

// =============================================================================================
// Kernels
// =============================================================================================

template <class T>
struct Case {
  int rows = 0, tokens = 0, hd = 0, ldq = 0, ldk = 0, ldv = 0, ldo = 0;
  std::vector<T> q, k;
  std::vector<int8_t> v;
  AttentionParams p;
};

template <class T>
constexpr int32_t qk_max() {
  return sizeof(T) == 1 ? 127 : kAttentionQk16Max;
}
template <class T>
constexpr int32_t qk_min() {
  return sizeof(T) == 1 ? -128 : -kAttentionQk16Max;
}

// Score scale for a logit standard deviation `spread` with uniform values (E[x^2] = max^2 / 3),
// clamped to what prepare_softmax accepts.
template <class T>
double scale_for(double spread, int hd) {
  const double m = qk_max<T>();
  double s = spread / (m * m / 3.0 * std::sqrt(double(hd)));
  const double log2e = 1.4426950408889634;
  s = std::max(s, 1.0001 / (log2e * 0x1p26));
  s = std::min(s, 11.0);
  return s;
}

template <class T>
Case<T> make_case(std::mt19937_64& g, int rows, int tokens, int hd, bool padded, double spread,
                  int32_t prob_one, double base, int32_t zp) {
  Case<T> c;
  c.rows = rows;
  c.tokens = tokens;
  c.hd = hd;
  c.ldq = padded ? hd + 1 + int(g() % 9) : hd;
  c.ldk = padded ? hd + int(g() % 40) : hd;
  c.ldv = padded ? hd + 1 + int(g() % 13) : hd;
  c.ldo = padded ? hd + 1 + int(g() % 7) : hd;
  // Buffers exactly as large as the strides require (the last row has only hd elements), so a
  // read past the end is caught by the sanitizers / guard pages of the allocator.
  auto need = [](int n, int ld, int w) { return n <= 0 ? size_t(0) : size_t(n - 1) * ld + w; };
  c.q.resize(need(rows, c.ldq, hd));
  c.k.resize(need(tokens, c.ldk, hd));
  c.v.resize(need(tokens, c.ldv, hd));
  std::uniform_int_distribution<int> qk(qk_min<T>(), qk_max<T>()), vv(-128, 127);
  for (auto& x : c.q) x = T(qk(g));
  for (auto& x : c.k) x = T(qk(g));
  for (auto& x : c.v) x = int8_t(vv(g));
  // Query 4 against every other key scaled from it by a factor rising along the row: its
  // maximum grows in every key tile, so every tile rescales the earlier tiles' sums.
  if (rows > 4)
    for (int j = 0; j < tokens; j += 2)
      for (int i = 0; i < hd; ++i)
        c.k[size_t(j) * c.ldk + i] =
            T(std::lround(double(c.q[size_t(4) * c.ldq + i]) * (j + 1) / tokens));
  // Special rows: a key equal to query 1 late in the row (max found in the last tile); query
  // 2 zero (all scores equal); query 3 at the extremes against an extreme key (largest and
  // smallest scores).
  if (rows > 1 && tokens > 0)
    for (int i = 0; i < hd; ++i)
      c.k[size_t(tokens - 1) * c.ldk + i] = c.q[size_t(1) * c.ldq + i];
  if (rows > 2)
    for (int i = 0; i < hd; ++i) c.q[size_t(2) * c.ldq + i] = 0;
  if (rows > 3 && tokens > 2) {
    for (int i = 0; i < hd; ++i) {
      c.q[size_t(3) * c.ldq + i] = T(qk_max<T>());
      c.k[size_t(tokens / 2) * c.ldk + i] = T(qk_max<T>());
      c.k[size_t(tokens / 3) * c.ldk + i] = T(qk_min<T>());
    }
  }
  EXPECT_TRUE(quant::prepare_softmax(scale_for<T>(spread, hd), prob_one, &c.p.softmax));
  EXPECT_TRUE(quant::prepare_softmax_output(0.05 * base, 0.05, &c.p.out_base));
  c.p.out_zero_point = zp;
  return c;
}

constexpr int16_t kCanary = -31111;

struct RunResult {
  std::vector<int16_t> dense;
  bool guards_ok = true;
  std::string why;
};

// Runs fn with an output buffer surrounded by canaries (before the first row, the ldo padding,
// after the last row) and a scratch of exactly attention_scratch_bytes at offset `misalign`
// (multiple of 8) inside a larger buffer filled with `fill`; checks what lies outside.
template <class T, class Fn>
RunResult run_kernel(Fn fn, const Case<T>& c, uint8_t fill, size_t misalign) {
  RunResult res;
  const size_t bytes = attention_scratch_bytes(c.rows, c.hd);
  constexpr size_t kGuard = 4096;
  std::vector<uint64_t> buf((misalign + bytes + kGuard + 64) / 8 + 8);
  unsigned char* base = reinterpret_cast<unsigned char*>(buf.data());
  const size_t lead = (64 - reinterpret_cast<uintptr_t>(base) % 64) % 64;  // 64-byte aligned start
  std::memset(base, fill, buf.size() * 8);
  unsigned char* scratch = base + lead + misalign;
  constexpr size_t kPre = 37;
  std::vector<int16_t> out(kPre + size_t(std::max(c.rows, 1)) * c.ldo + 29, kCanary);
  int16_t* o = out.data() + kPre;
  fn(c.q.empty() ? nullptr : c.q.data(), c.ldq, c.rows, c.k.empty() ? nullptr : c.k.data(), c.ldk,
     c.v.empty() ? nullptr : c.v.data(), c.ldv, c.tokens, c.hd, c.p, o, c.ldo, scratch);
  for (unsigned char* x = base; x < scratch; ++x)
    if (*x != fill) {
      res.guards_ok = false;
      res.why = "scratch written before its start";
      break;
    }
  for (unsigned char* x = scratch + bytes; x < base + buf.size() * 8; ++x)
    if (*x != fill) {
      res.guards_ok = false;
      res.why = "scratch written beyond attention_scratch_bytes = " + std::to_string(bytes) +
                " at +" + std::to_string(x - scratch);
      break;
    }
  for (size_t i = 0; i < kPre; ++i)
    if (out[i] != kCanary) res.guards_ok = false, res.why = "written before out";
  res.dense.resize(size_t(c.rows) * c.hd);
  for (int r = 0; r < c.rows; ++r) {
    for (int i = 0; i < c.hd; ++i) res.dense[size_t(r) * c.hd + i] = o[size_t(r) * c.ldo + i];
    for (int i = c.hd; i < c.ldo; ++i)
      if (o[size_t(r) * c.ldo + i] != kCanary)
        res.guards_ok = false, res.why = "ldo padding written, row " + std::to_string(r);
  }
  for (size_t i = kPre + size_t(c.rows) * c.ldo; i < out.size(); ++i)
    if (out[i] != kCanary) res.guards_ok = false, res.why = "written past the last row";
  return res;
}

template <class T>
void scalar_fn(const T* q, int ldq, int rows, const T* k, int ldk, const int8_t* v, int ldv,
               int tokens, int hd, const AttentionParams& p, int16_t* out, int ldo, void* s);
template <>
void scalar_fn<int8_t>(const int8_t* q, int ldq, int rows, const int8_t* k, int ldk,
                       const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                       int16_t* out, int ldo, void* s) {
  attention_s8_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, s);
}
template <>
void scalar_fn<int16_t>(const int16_t* q, int ldq, int rows, const int16_t* k, int ldk,
                        const int8_t* v, int ldv, int tokens, int hd, const AttentionParams& p,
                        int16_t* out, int ldo, void* s) {
  attention_s16_scalar(q, ldq, rows, k, ldk, v, ldv, tokens, hd, p, out, ldo, s);
}

template <class T>
struct Stats {
  int64_t cases = 0, outputs = 0, saturated = 0, zero_e_rows = 0;
};

// thr: the backend's threshold hook; when given, the case's parameters must be inside the vector
// path (so that a silent fallback to the scalar kernel cannot pass for the SIMD kernel).
template <class T, class Fn>
void check_case(Fn fn, const char* name, const Case<T>& c, uint8_t fill, size_t misalign,
                Stats<T>* st, ThrHook thr = nullptr) {
  SCOPED_TRACE(testing::Message() << name << (sizeof(T) == 1 ? " s8" : " s16") << " rows "
                                  << c.rows << " tokens " << c.tokens << " hd " << c.hd
                                  << " ldq/ldk/ldv/ldo " << c.ldq << "/" << c.ldk << "/" << c.ldv
                                  << "/" << c.ldo << " P " << c.p.softmax.prob_one << " M "
                                  << c.p.softmax.to_exp2.multiplier() << " n "
                                  << c.p.softmax.to_exp2.right_shift() << " zp "
                                  << c.p.out_zero_point << " misalign " << misalign);
  if (thr != nullptr) {
    int32_t d0 = 0;
    ASSERT_TRUE(thr(c.p.softmax, &d0)) << "parameters outside the vector path";
  }
  const RunResult want = run_kernel<T>(scalar_fn<T>, c, 0xA5, 0);
  ASSERT_TRUE(want.guards_ok) << "scalar: " << want.why;
  const RunResult got = run_kernel<T>(fn, c, fill, misalign);
  ASSERT_TRUE(got.guards_ok) << got.why;
  for (size_t i = 0; i < want.dense.size(); ++i) {
    ASSERT_EQ(int(got.dense[i]), int(want.dense[i])) << "row " << i / size_t(c.hd) << " dim "
                                                     << i % size_t(c.hd);
    st->saturated += want.dense[i] == 32767 || want.dense[i] == -32768;
  }
  st->cases += 1;
  st->outputs += int64_t(want.dense.size());
}

template <class T, class Fn>
void randomized_suite(Fn fn, const char* name, uint64_t seed, ThrHook thr) {
  std::mt19937_64 g(seed);
  Stats<T> st;
  const int rows_list[] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 63, 64};
  const int token_list[] = {1, 2, 15, 16, 17, 255, 256, 257, 511, 512, 513, 900, 1500};
  std::vector<int> hds = {1, 2, 3, 4, 7, 8, 16, 31, 32, 33, 64, 128};
  // int8: the byte-quad K packing (AVX-512) in 64-element blocks, the last one partial.
  if (sizeof(T) == 1) hds.insert(hds.end(), {65, 100, 200, 255, 256});
  const double spreads[] = {0.02, 1.0, 4.0, 30.0, 400.0};  // flat ... most e_j = 0
  const int32_t probs[] = {32767, 255, 127, 32767, 4000};
  const double bases[] = {1.0, 0.7, 40.0, 300.0, 2.5};  // s_v / s_out (300: int16 saturates)
  const int32_t zps[] = {0, -3, 1000, -20000, 7};
  int ci = 0;
  for (int hd : hds)
    for (int tokens : token_list) {
      const int sel = ci++;
      const int rows = rows_list[(sel * 7) % 19];
      const Case<T> c =
          make_case<T>(g, rows, tokens, hd, sel % 3 != 0, spreads[sel % 5], probs[(sel / 5) % 5],
                       bases[(sel / 3) % 5], zps[(sel / 2) % 5]);
      check_case<T>(fn, name, c, uint8_t(sel * 37), size_t(8 * (sel % 8)), &st, thr);
      if (testing::Test::HasFatalFailure()) return;
    }
  // Every row count against a few shapes (row blocks of 4 and 8, the chunk of 64, several
  // chunks).
  for (int rows : {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 63, 64, 65, 130})
    for (int hd : {8, 32}) {
      const int sel = ci++;
      const Case<T> c = make_case<T>(g, rows, 300 + rows, hd, true, spreads[sel % 5], 32767,
                                     bases[sel % 5], zps[sel % 5]);
      check_case<T>(fn, name, c, 0x3C, 0, &st, thr);
      if (testing::Test::HasFatalFailure()) return;
    }
  // Long rows (cross-attention-like, reduced).
  for (int hd : {32, 8}) {
    const Case<T> c = make_case<T>(g, 64, 5003, hd, hd == 8, 3.0, 32767, 40.0, 0);
    check_case<T>(fn, name, c, 0x00, 0, &st, thr);
    if (testing::Test::HasFatalFailure()) return;
  }
  EXPECT_GT(st.saturated, 10) << "the int16 clamp was exercised";
  report(std::string(name) + (sizeof(T) == 1 ? " s8" : " s16") + ": cases", double(st.cases));
  report(std::string(name) + (sizeof(T) == 1 ? " s8" : " s16") + ": outputs compared",
         double(st.outputs));
}

TEST_P(AttentionX86, S16EqualsScalarRandomized) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  randomized_suite<int16_t>(b.s16, b.name, 1601, b.thr);
}

TEST_P(AttentionX86, S8EqualsScalarRandomized) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  randomized_suite<int8_t>(b.s8, b.name, 801, b.thr);
}

// The released shape (rows 64, hd 32) with 13-bit values and the hd 8 test configuration,
// self- and (shortened) cross-attention token counts, interleaved-head strides (ldk = C).
TEST_P(AttentionX86, ReleasedShapesEqualScalar) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  std::mt19937_64 g(1602);
  Stats<int16_t> st;
  for (int hd : {32, 8})
    for (int tokens : {900, 2400})
      for (double spread : {0.5, 3.0, 12.0}) {
        Case<int16_t> c = make_case<int16_t>(g, 64, tokens, hd, false, spread, 32767, 60.0, 0);
        // Interleaved heads: row stride C = 8 hd, the head at an offset inside the row.
        const int C = 8 * hd;
        std::vector<int16_t> k2(size_t(tokens) * C), q2(size_t(64) * C);
        std::vector<int8_t> v2(size_t(tokens) * C);
        for (int j = 0; j < tokens; ++j)
          for (int i = 0; i < C; ++i) {
            k2[size_t(j) * C + i] = int16_t(int(g() % 8191) - 4095);
            v2[size_t(j) * C + i] = int8_t(int(g() % 256) - 128);
          }
        for (auto& x : q2) x = int16_t(int(g() % 8191) - 4095);
        const int off = 3 * hd;
        Case<int16_t> d = c;
        d.ldq = d.ldk = d.ldv = C;
        d.q.assign(q2.begin() + off, q2.end());
        d.k.assign(k2.begin() + off, k2.end());
        d.v.assign(v2.begin() + off, v2.end());
        check_case<int16_t>(b.s16, b.name, c, 0x11, 0, &st, b.thr);
        check_case<int16_t>(b.s16, b.name, d, 0x22, 8, &st, b.thr);
        if (HasFatalFailure()) return;
      }
}

TEST_P(AttentionX86, ExtremeScoresAndDegenerateShapes) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  std::mt19937_64 g(1603);
  Stats<int16_t> st16;
  Stats<int8_t> st8;
  // hd 128 at +-4095: scores up to 128 * 4095^2 (near INT32_MAX) and down to its negative
  // (score differences below INT32_MIN, clamped), with the largest score scale.
  for (double spread : {0.02, 3.0, 1e9}) {
    Case<int16_t> c = make_case<int16_t>(g, 9, 700, 128, true, spread, 32767, 1.0, 5);
    for (int j = 0; j < c.tokens; ++j)
      for (int i = 0; i < 128; ++i)
        if (j % 3 != 2) c.k[size_t(j) * c.ldk + i] = int16_t(j % 3 == 0 ? 4095 : -4095);
    for (int i = 0; i < 128; ++i) c.q[i] = 4095, c.q[size_t(1) * c.ldq + i] = -4095;
    check_case<int16_t>(b.s16, b.name, c, 0x5A, 0, &st16, b.thr);
    if (HasFatalFailure()) return;
  }
  // hd 256 int8 at -128: the largest int8 scores.
  {
    Case<int8_t> c = make_case<int8_t>(g, 5, 520, 256, false, 1e9, 255, 1.0, 0);
    for (auto& x : c.k) x = -128;
    for (auto& x : c.q) x = int8_t(g() & 1 ? -128 : 127);
    check_case<int8_t>(b.s8, b.name, c, 0x5A, 0, &st8, b.thr);
    if (HasFatalFailure()) return;
  }
  // tokens 0 (outputs are the zero point), rows 0 (nothing written), hd 1.
  for (int rows : {0, 1, 5}) {
    Case<int16_t> c = make_case<int16_t>(g, rows, 0, 16, true, 1.0, 32767, 1.0, -77);
    check_case<int16_t>(b.s16, b.name, c, 0x01, 0, &st16, b.thr);
    Case<int8_t> d = make_case<int8_t>(g, rows, 3, 1, true, 1.0, 127, 1.0, 3);
    check_case<int8_t>(b.s8, b.name, d, 0x01, 0, &st8, b.thr);
    if (HasFatalFailure()) return;
  }
  // Parameters outside the vector path: the scalar result (zero multiplier: uniform weights).
  {
    Case<int16_t> c = make_case<int16_t>(g, 6, 333, 32, true, 1.0, 32767, 1.0, 0);
    c.p.softmax.to_exp2 = quant::QuantMultiplier();
    check_case<int16_t>(b.s16, b.name, c, 0x01, 0, &st16);
  }
}

// The kernel's result on the case with scratch filled with 0, against other fills and
// misalignments of the scratch (8 bytes is the contract), guards intact.
template <class T, class Fn>
void scratch_independence(Fn fn, const char* what, std::mt19937_64& g, std::initializer_list<int> hds) {
  for (int hd : hds) {
    const Case<T> c = make_case<T>(g, 13, 777, hd, true, 3.0, 32767, 2.0, 1);
    const RunResult a = run_kernel<T>(fn, c, 0x00, 0);
    for (uint8_t fill : {uint8_t(0xFF), uint8_t(0x5C), uint8_t(0x80)})
      for (size_t mis : {size_t(8), size_t(24), size_t(56)}) {
        const RunResult r = run_kernel<T>(fn, c, fill, mis);
        EXPECT_TRUE(r.guards_ok) << r.why;
        EXPECT_EQ(a.dense, r.dense) << what << " hd " << hd << " fill " << int(fill)
                                    << " misalign " << mis;
      }
  }
}

TEST_P(AttentionX86, ResultDoesNotDependOnScratchContentOrAlignment) {
  const Backend& b = backend();
  SKIP_IF_UNSUPPORTED(b);
  std::mt19937_64 g(1604);
  scratch_independence<int16_t>(b.s16, "s16", g, {7, 32, 64});
  // int8 Q and K (their own packing and key offsets on AVX-512 and AVX-VNNI).
  scratch_independence<int8_t>(b.s8, "s8", g, {7, 32, 100});
}

INSTANTIATE_TEST_SUITE_P(Backends, AttentionX86, ::testing::Values(0, 1, 2),
                         [](const ::testing::TestParamInfo<int>& pi) {
                           return std::string(kBackends[pi.param].name);
                         });

}  // namespace
}  // namespace kernels
}  // namespace vedet
