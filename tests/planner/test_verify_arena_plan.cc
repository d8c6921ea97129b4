// verify_arena_plan on hand-made plans: each defect has its own message; valid edge cases pass.
#include <gtest/gtest.h>

#include <vector>

#include "vedet/plan.h"

namespace vedet {
namespace {

const char* verify(const std::vector<BufferRequest>& bufs, const std::vector<uint64_t>& offsets,
                   uint64_t arena_size) {
  return verify_arena_plan(bufs.data(), offsets.data(), bufs.size(), arena_size);
}

TEST(VerifyArenaPlan, AcceptsTouchingAndTimeSharedBuffers) {
  // 0 and 1 alive together but end-to-start; 2 reuses 0's bytes after 0 is dead.
  EXPECT_EQ(verify({{64, 64, 0, 2}, {64, 64, 1, 3}, {60, 4, 3, 4}}, {0, 64, 0}, 128), nullptr);
}

TEST(VerifyArenaPlan, AcceptsEmptyBuffersAnywhereInTheArena) {
  EXPECT_EQ(verify({{128, 64, 0, 1}, {0, 64, 0, 1}, {0, 1, 0, 0}}, {0, 64, 128}, 128), nullptr);
}

TEST(VerifyArenaPlan, RejectsOverlappingLiveBuffers) {
  EXPECT_STREQ(verify({{64, 32, 0, 2}, {64, 32, 2, 3}}, {0, 32}, 128),
               "buffers alive at the same op overlap");
  // Same bytes, consecutive ops: the op that writes the second still reads the first.
  EXPECT_STREQ(verify({{64, 64, 0, 1}, {64, 64, 1, 2}}, {0, 0}, 64),
               "buffers alive at the same op overlap");
}

TEST(VerifyArenaPlan, RejectsOverlapInAlignmentPadding) {
  // Sizes 10 and 10 at offsets 0 and 16 do not share bytes, but the first one's footprint is 64.
  EXPECT_STREQ(verify({{10, 64, 0, 0}, {10, 16, 0, 0}}, {0, 16}, 64),
               "buffers alive at the same op overlap");
}

TEST(VerifyArenaPlan, RejectsMisalignedOffset) {
  EXPECT_STREQ(verify({{64, 64, 0, 0}}, {32}, 1024),
               "buffer offset is not a multiple of its alignment");
}

TEST(VerifyArenaPlan, RejectsBufferPastTheArena) {
  EXPECT_STREQ(verify({{128, 64, 0, 0}}, {0}, 100), "buffer extends past the end of the arena");
  EXPECT_STREQ(verify({{64, 64, 0, 0}}, {64}, 100), "buffer extends past the end of the arena");
  EXPECT_STREQ(verify({{0, 64, 0, 0}}, {128}, 100), "buffer extends past the end of the arena");
  // Footprint, not size: 100 bytes aligned to 64 reserve 128.
  EXPECT_STREQ(verify({{100, 64, 0, 0}}, {0}, 100), "buffer extends past the end of the arena");
}

TEST(VerifyArenaPlan, RejectsUint64WrapAround) {
  const uint64_t near_top = UINT64_MAX - 7;  // 2^64 - 8
  EXPECT_STREQ(verify({{16, 8, 0, 0}}, {near_top}, UINT64_MAX),
               "buffer offset + size overflows uint64");
  EXPECT_STREQ(verify({{UINT64_MAX, 1, 0, 0}}, {1}, UINT64_MAX),
               "buffer offset + size overflows uint64");
}

TEST(VerifyArenaPlan, RejectsFootprintOverflow) {
  EXPECT_STREQ(verify({{UINT64_MAX - 62, 64, 0, 0}}, {0}, UINT64_MAX),
               "buffer size rounded up to its alignment overflows uint64");
}

TEST(VerifyArenaPlan, RejectsFirstOpAfterLastOp) {
  EXPECT_STREQ(verify({{64, 64, 5, 4}}, {0}, 64), "buffer first_op is after its last_op");
}

TEST(VerifyArenaPlan, RejectsNegativeOps) {
  EXPECT_STREQ(verify({{64, 64, -1, 4}}, {0}, 64), "buffer first_op is negative");
  EXPECT_STREQ(verify({{64, 64, INT32_MIN, INT32_MIN}}, {0}, 64), "buffer first_op is negative");
  EXPECT_STREQ(verify({{64, 64, 0, -3}}, {0}, 64), "buffer first_op is after its last_op");
}

TEST(VerifyArenaPlan, RejectsBadAlignment) {
  EXPECT_STREQ(verify({{64, 0, 0, 0}}, {0}, 64), "buffer alignment is not a power of two");
  EXPECT_STREQ(verify({{64, 48, 0, 0}}, {0}, 64), "buffer alignment is not a power of two");
  EXPECT_STREQ(verify({{64, 0x80000001u, 0, 0}}, {0}, 64),
               "buffer alignment is not a power of two");
  EXPECT_EQ(verify({{64, 0x80000000u, 0, 0}}, {0}, 0x80000000u), nullptr);
}

TEST(VerifyArenaPlan, RejectsNullArraysAndTooManyBuffers) {
  const BufferRequest one{64, 64, 0, 0};
  const uint64_t zero = 0;
  EXPECT_STREQ(verify_arena_plan(nullptr, &zero, 1, 64),
               "arena plan has null buffer or offset array");
  EXPECT_STREQ(verify_arena_plan(&one, nullptr, 1, 64),
               "arena plan has null buffer or offset array");
  const std::vector<BufferRequest> many(kMaxArenaBuffers + 1, BufferRequest{0, 1, 0, 0});
  const std::vector<uint64_t> offsets(many.size(), 0);
  EXPECT_STREQ(verify(many, offsets, 0), "arena plan has more buffers than kMaxArenaBuffers");
}

TEST(VerifyArenaPlan, ReportsPerBufferDefectsBeforeOverlaps) {
  // Both overlapping and misaligned: the per-buffer defect is reported.
  EXPECT_STREQ(verify({{64, 64, 0, 0}, {64, 64, 0, 0}}, {0, 32}, 128),
               "buffer offset is not a multiple of its alignment");
}

}  // namespace
}  // namespace vedet
