// The run-time functions never allocate: global operator new is counted while they run.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>

#include "vedet/quant/fixed_exp.h"
#include "vedet/quant/fixed_recip.h"
#include "vedet/quant/gelu_lut.h"
#include "vedet/quant/layernorm.h"
#include "vedet/quant/requant.h"
#include "vedet/quant/softmax.h"

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace vedet::quant {
namespace {

TEST(NoAllocation, RunTimeFunctions) {
  // Host-side preparation may allocate.
  std::vector<float> g(256, 1.0f), b(256, 0.1f);
  LayerNormQuantized ln;
  ASSERT_TRUE(prepare_layernorm(g.data(), b.data(), 256, 0.05, 0.03, 0, 8, 1e-5, &ln));
  const LayerNormParams lp = ln.params();
  SoftmaxParams sp;
  ASSERT_TRUE(prepare_softmax(0.01, 127, &sp));
  Int8Lut lut;
  ASSERT_TRUE(build_gelu_lut(0.05, 0, 0.05, 0, &lut));
  const QuantMultiplier m = quantize_multiplier(0.0123);
  std::vector<int8_t> in(256), out(256);
  std::vector<int32_t> scores(1000);
  std::vector<uint8_t> e(1000);
  for (int i = 0; i < 256; ++i) in[size_t(i)] = int8_t(i - 128);
  for (int i = 0; i < 1000; ++i) scores[size_t(i)] = i * 37 - 20000;

  const long before = g_allocations.load();
  int64_t sink = 0;
  for (int i = 0; i < 1000; ++i) {
    sink += int64_t(requantize_to_int8(i * 1000, m, 3)) + fixed_exp_q26(-i * 100000);
    sink += int64_t(fixed_reciprocal(i + 1).mantissa) + fixed_rsqrt(i + 1).mantissa;
  }
  layernorm(in.data(), out.data(), lp);
  lut_apply(lut, in.data(), out.data(), 256);
  OnePassSoftmax s(sp);
  for (int t0 = 0; t0 < 1000; t0 += 500) {
    sink += s.begin_tile(scores.data() + t0, 500);
    s.exp_tile(scores.data() + t0, 500, e.data() + t0);
  }
  sink += softmax_output_multiplier(s.sum(), m).multiplier();
  const SoftmaxRowResult r = softmax_row_full(scores.data(), 1000, sp, e.data());
  sink += r.sum;
  EXPECT_EQ(g_allocations.load(), before);
  EXPECT_NE(sink, 0);
}

}  // namespace
}  // namespace vedet::quant
