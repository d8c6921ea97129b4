// verify_arena_plan must not touch the heap: this binary replaces the global allocation
// functions with counting ones and checks the count stays put across verifications.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>

#include "vedet/plan.h"

namespace {

std::atomic<long> allocations{0};

void* counted_allocate(std::size_t size, std::size_t alignment) {
  allocations.fetch_add(1, std::memory_order_relaxed);
  if (size == 0) size = 1;
  void* p = nullptr;
  if (alignment <= alignof(std::max_align_t)) {
    p = std::malloc(size);
  } else {
    size = (size + alignment - 1) / alignment * alignment;  // aligned_alloc wants a multiple
    p = std::aligned_alloc(alignment, size);
  }
  return p;
}

}  // namespace

// Every replaceable form, so that none slips through uncounted. The nothrow forms return null on
// failure; the others throw.
void* operator new(std::size_t size) {
  if (void* p = counted_allocate(size, 0)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void* operator new(std::size_t size, std::align_val_t alignment) {
  if (void* p = counted_allocate(size, static_cast<std::size_t>(alignment))) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return operator new(size, alignment);
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  return counted_allocate(size, 0);
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  return counted_allocate(size, 0);
}
void* operator new(std::size_t size, std::align_val_t alignment, const std::nothrow_t&) noexcept {
  return counted_allocate(size, static_cast<std::size_t>(alignment));
}
void* operator new[](std::size_t size, std::align_val_t alignment,
                     const std::nothrow_t&) noexcept {
  return counted_allocate(size, static_cast<std::size_t>(alignment));
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  std::free(p);
}

namespace vedet {
namespace {

TEST(VerifyArenaPlanNoHeap, CountingAllocatorIsInstalled) {
  const long before = allocations.load();
  volatile std::size_t n = 10;  // keeps the allocation from being optimised away
  std::vector<int> v(n);
  EXPECT_GT(allocations.load(), before);
  EXPECT_EQ(v.size(), 10u);
}

TEST(VerifyArenaPlanNoHeap, ValidAndInvalidPlansAllocateNothing) {
  // A plan from the planner (allocation is fine here), then defective copies of it.
  std::vector<BufferRequest> bufs;
  for (int32_t i = 0; i < 1500; ++i)
    bufs.push_back({static_cast<uint64_t>(1 + (i * 7919) % 50000), 64, i, i + (i % 13)});
  const ArenaPlan plan = plan_arena(bufs);
  std::vector<uint64_t> overlapping = plan.offsets;
  overlapping[13] = overlapping[12];  // buffer 12 lives over ops 12..24, buffer 13 at op 13
  std::vector<BufferRequest> wrapping = bufs;
  wrapping[3].size = UINT64_MAX - 10;
  std::vector<uint64_t> misaligned = plan.offsets;
  misaligned[7] += 1;

  const long before = allocations.load();
  const char* valid = verify_arena_plan(bufs.data(), plan.offsets.data(), bufs.size(),
                                        plan.arena_size);
  const char* overlap = verify_arena_plan(bufs.data(), overlapping.data(), bufs.size(),
                                          plan.arena_size);
  const char* wrap = verify_arena_plan(wrapping.data(), plan.offsets.data(), bufs.size(),
                                       plan.arena_size);
  const char* misalign = verify_arena_plan(bufs.data(), misaligned.data(), bufs.size(),
                                           plan.arena_size);
  const char* small_arena = verify_arena_plan(bufs.data(), plan.offsets.data(), bufs.size(),
                                              plan.arena_size - 1);
  const long during = allocations.load() - before;

  EXPECT_EQ(during, 0);
  EXPECT_EQ(valid, nullptr);
  EXPECT_NE(overlap, nullptr);
  EXPECT_NE(wrap, nullptr);
  EXPECT_NE(misalign, nullptr);
  EXPECT_NE(small_arena, nullptr);
}

}  // namespace
}  // namespace vedet
