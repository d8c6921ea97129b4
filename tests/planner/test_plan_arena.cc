// plan_arena: hand cases, random instances checked by verify_arena_plan and an independent
// brute-force checker, and transformer-like decoder schedules against the lower bound.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "brute_force_check.h"
#include "transformer_schedule.h"
#include "vedet/error.h"
#include "vedet/plan.h"

namespace vedet::test {
namespace {

// Every property a plan must have, checked three ways.
void expect_valid_plan(const std::vector<BufferRequest>& bufs, const ArenaPlan& plan) {
  ASSERT_EQ(plan.offsets.size(), bufs.size());
  EXPECT_EQ(verify_arena_plan(bufs.data(), plan.offsets.data(), bufs.size(), plan.arena_size),
            nullptr);
  EXPECT_EQ(brute_force_check(bufs, plan.offsets, plan.arena_size), "");
  EXPECT_TRUE(brute_force_lower_bound(bufs) == plan.lower_bound);
  EXPECT_GE(plan.arena_size, plan.lower_bound);
}

TEST(AlignUp, RoundsToPowersOfTwo) {
  EXPECT_EQ(align_up(0, 64), 0u);
  EXPECT_EQ(align_up(1, 64), 64u);
  EXPECT_EQ(align_up(64, 64), 64u);
  EXPECT_EQ(align_up(65, 64), 128u);
  EXPECT_EQ(align_up(13, 1), 13u);
  EXPECT_EQ(align_up(UINT64_MAX, 1), UINT64_MAX);
  EXPECT_EQ(align_up(UINT64_MAX - 63, 64), UINT64_MAX - 63);
}

TEST(AlignUp, SaturatesOnOverflowAndBadAlignment) {
  EXPECT_EQ(align_up(UINT64_MAX - 62, 64), UINT64_MAX);
  EXPECT_EQ(align_up(UINT64_MAX, 2), UINT64_MAX);
  EXPECT_EQ(align_up(5, 0), UINT64_MAX);
  EXPECT_EQ(align_up(5, 3), UINT64_MAX);
  static_assert(align_up(100, 32) == 128, "usable in constant expressions");
}

TEST(PlanArena, EmptyInput) {
  const ArenaPlan plan = plan_arena({});
  EXPECT_TRUE(plan.offsets.empty());
  EXPECT_EQ(plan.arena_size, 0u);
  EXPECT_EQ(plan.lower_bound, 0u);
  EXPECT_EQ(verify_arena_plan(nullptr, nullptr, 0, 0), nullptr);
}

TEST(PlanArena, DisjointLifetimesShareOffsetZero) {
  const std::vector<BufferRequest> bufs = {{100, 64, 0, 0}, {200, 64, 1, 1}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.offsets[0], 0u);
  EXPECT_EQ(plan.offsets[1], 0u);
  EXPECT_EQ(plan.arena_size, 256u);  // the bigger footprint, 200 rounded up to 64
}

TEST(PlanArena, ProducerAndConsumerOfOneOpDoNotShare) {
  // Buffer 1 is written by op 1 while op 1 reads buffer 0.
  const std::vector<BufferRequest> bufs = {{64, 64, 0, 1}, {64, 64, 1, 2}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.arena_size, 128u);
}

TEST(PlanArena, NestedLifetimes) {
  // An outer buffer alive throughout; two inner ones, one after the other, can share bytes.
  const std::vector<BufferRequest> bufs = {
      {1000, 64, 0, 10}, {500, 64, 3, 5}, {300, 64, 6, 8}, {20, 4, 4, 4}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.lower_bound, 1024u + 512u + 20u);
  EXPECT_EQ(plan.arena_size, plan.lower_bound);
  EXPECT_EQ(plan.offsets[1], plan.offsets[2]);
}

TEST(PlanArena, AllAliveAtOnceIsTheAlignedSum) {
  const std::vector<BufferRequest> bufs = {
      {1, 64, 0, 5}, {65, 64, 1, 4}, {100, 32, 2, 3}, {7, 8, 2, 2}, {3, 1, 0, 5}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.lower_bound, 64u + 128u + 128u + 8u + 3u);
  EXPECT_EQ(plan.arena_size, plan.lower_bound);
}

TEST(PlanArena, OneOp) {
  std::vector<BufferRequest> bufs;
  for (uint64_t size : {10, 4096, 1, 777, 64}) bufs.push_back({size, 16, 0, 0});
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.arena_size, 16u + 4096u + 16u + 784u + 64u);
}

TEST(PlanArena, ZeroSizedBuffersTakeNoSpace) {
  const std::vector<BufferRequest> bufs = {{0, 64, 0, 3}, {128, 64, 0, 3}, {0, 1, 2, 2}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.arena_size, 128u);
}

TEST(PlanArena, SingleHugeBuffer) {
  const uint64_t largest_64_aligned = UINT64_MAX - 63;
  const std::vector<BufferRequest> bufs = {{largest_64_aligned, 64, 0, 0}};
  const ArenaPlan plan = plan_arena(bufs);
  expect_valid_plan(bufs, plan);
  EXPECT_EQ(plan.offsets[0], 0u);
  EXPECT_EQ(plan.arena_size, largest_64_aligned);
}

TEST(PlanArena, ArenaBeyondTwoToTheSixtyFourThrows) {
  const uint64_t half = uint64_t{1} << 63;
  EXPECT_THROW(plan_arena({{half, 64, 0, 1}, {half, 64, 1, 2}}), Error);
  EXPECT_THROW(plan_arena({{UINT64_MAX - 62, 64, 0, 0}}), Error);  // footprint overflows
}

TEST(PlanArena, BadRequestsThrow) {
  EXPECT_THROW(plan_arena({{64, 64, 0, 0}, {64, 48, 0, 0}}), Error);
  EXPECT_THROW(plan_arena({{64, 0, 0, 0}}), Error);
  EXPECT_THROW(plan_arena({{64, 64, 3, 2}}), Error);
  EXPECT_THROW(plan_arena({{64, 64, -1, 2}}), Error);
  try {
    plan_arena({{64, 64, 0, 0}, {64, 64, 5, 4}});
    FAIL() << "no exception";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "arena plan: buffer 1: buffer first_op is after its last_op");
  }
}

TEST(PlanArena, Deterministic) {
  const std::vector<BufferRequest> bufs = transformer_schedule(decoder_shapes().front());
  const ArenaPlan a = plan_arena(bufs);
  const ArenaPlan b = plan_arena(bufs);
  EXPECT_EQ(a.offsets, b.offsets);
  EXPECT_EQ(a.arena_size, b.arena_size);
  // FNV-1a of the offsets, to compare plans across hosts (x86-64 and aarch64 must agree).
  uint64_t digest = 1469598103934665603u;
  for (uint64_t offset : a.offsets) digest = (digest ^ offset) * 1099511628211u;
  std::printf("released schedule: plan digest %016llx\n", static_cast<unsigned long long>(digest));
}

// Random requests: sizes log-uniform over 6 orders of magnitude (some zero), alignments 1..256,
// lifetimes mostly short with a few long-lived buffers, over about as many ops as buffers.
std::vector<BufferRequest> random_requests(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> log10_size(0.0, 6.0);
  std::uniform_int_distribution<int> log2_alignment(0, 8);
  std::uniform_int_distribution<int> percent(0, 99);
  const int32_t ops = static_cast<int32_t>(std::max<size_t>(4, n));
  std::uniform_int_distribution<int32_t> first_op(0, ops - 1);
  std::vector<BufferRequest> bufs(n);
  for (BufferRequest& b : bufs) {
    b.size = percent(rng) < 2 ? 0 : static_cast<uint64_t>(std::pow(10.0, log10_size(rng)));
    b.alignment = uint32_t{1} << log2_alignment(rng);
    b.first_op = first_op(rng);
    const int kind = percent(rng);
    const int32_t max_length = kind < 70 ? 8 : (kind < 95 ? std::max(8, ops / 10) : ops);
    b.last_op = std::min(ops - 1, b.first_op + std::uniform_int_distribution<int32_t>(
                                                    0, max_length - 1)(rng));
  }
  return bufs;
}

TEST(PlanArena, RandomInstancesVerify) {
  const struct {
    size_t n;
    int instances;
  } sizes[] = {{1, 20}, {2, 40}, {3, 40}, {5, 40}, {8, 40}, {20, 30}, {50, 30},
               {200, 20}, {500, 8}, {1000, 4}, {2000, 3}};
  double worst_ratio = 1.0;
  for (const auto& size : sizes) {
    for (int instance = 0; instance < size.instances; ++instance) {
      const uint64_t seed = size.n * 1000 + static_cast<uint64_t>(instance);
      SCOPED_TRACE("n=" + std::to_string(size.n) + " seed=" + std::to_string(seed));
      const std::vector<BufferRequest> bufs = random_requests(size.n, seed);
      const ArenaPlan plan = plan_arena(bufs);
      expect_valid_plan(bufs, plan);
      if (plan.lower_bound > 0)
        worst_ratio = std::max(worst_ratio, static_cast<double>(plan.arena_size) /
                                                static_cast<double>(plan.lower_bound));
    }
  }
  std::printf("random instances: worst arena / lower bound = %.4f\n", worst_ratio);
}

TEST(PlanArena, TransformerSchedulesWithinTenPercentOfLowerBound) {
  for (const DecoderShape& shape : decoder_shapes()) {
    SCOPED_TRACE(shape.name);
    const std::vector<BufferRequest> bufs = transformer_schedule(shape);
    const ArenaPlan plan = plan_arena(bufs);
    expect_valid_plan(bufs, plan);
    const double ratio =
        static_cast<double>(plan.arena_size) / static_cast<double>(plan.lower_bound);
    std::printf("%-40s %4zu buffers  arena %10.3f MiB  lower bound %10.3f MiB  ratio %.4f\n",
                shape.name.c_str(), bufs.size(), plan.arena_size / 1048576.0,
                plan.lower_bound / 1048576.0, ratio);
    EXPECT_LE(ratio, 1.10);
  }
}

TEST(PlanArena, RandomTransformerShapesWithinTenPercentOfLowerBound) {
  double worst_ratio = 1.0;
  for (uint64_t seed = 1; seed <= 40; ++seed) {
    const DecoderShape shape = random_decoder_shape(seed);
    SCOPED_TRACE(shape.name);
    const std::vector<BufferRequest> bufs = transformer_schedule(shape);
    const ArenaPlan plan = plan_arena(bufs);
    expect_valid_plan(bufs, plan);
    const double ratio =
        static_cast<double>(plan.arena_size) / static_cast<double>(plan.lower_bound);
    EXPECT_LE(ratio, 1.10);
    worst_ratio = std::max(worst_ratio, ratio);
  }
  std::printf("40 random decoder shapes: worst arena / lower bound = %.4f\n", worst_ratio);
}

}  // namespace
}  // namespace vedet::test
