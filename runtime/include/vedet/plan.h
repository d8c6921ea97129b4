// Arena memory plan of the int8 decoder: every activation buffer of the op schedule gets a byte
// offset in one static arena, so that buffers alive at the same op never share bytes.
//
// A buffer occupies its footprint [offset, offset + align_up(size, alignment)): kernels may read
// and write the padding after the last element (whole-vector tails), so the padding is reserved
// too. Two buffers whose lifetimes [first_op, last_op] intersect must have disjoint footprints.
// Offsets are relative to the arena base, which the runtime aligns to the largest alignment.
//
// try_plan_arena() allocates and reports bad requests as text (the runtime plans the image
// network at load with it); plan_arena() is its throwing form for the host (converter).
// verify_arena_plan() and check_buffer_request() are for the runtime, which re-checks the plan
// read from an untrusted model file: no heap, no exceptions, no RTTI, robust to any input.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vedet {

struct BufferRequest {
  uint64_t size = 0;       // bytes
  uint32_t alignment = 1;  // of the offset; a power of two (e.g. 64)
  int32_t first_op = 0;    // op that produces the buffer
  int32_t last_op = 0;     // last op that reads it; alive over [first_op, last_op] inclusive
};

struct ArenaPlan {
  std::vector<uint64_t> offsets;  // one per request, in request order
  uint64_t arena_size = 0;        // max over buffers of offset + footprint
  uint64_t lower_bound = 0;       // max over ops of the summed footprints alive at that op
};

// More buffers than this are rejected by both functions: verification is O(n^2) and must stay
// bounded on untrusted input (a decoder schedule has a few thousand at most).
constexpr size_t kMaxArenaBuffers = size_t{1} << 16;

// The smallest multiple of `alignment` that is >= value. Saturates: returns UINT64_MAX when that
// multiple does not fit in uint64, or when alignment is not a power of two (0 included).
// UINT64_MAX is therefore "no answer" except for align_up(UINT64_MAX, 1); callers that must tell
// the two apart compare value with UINT64_MAX - (alignment - 1) first.
constexpr uint64_t align_up(uint64_t value, uint32_t alignment) {
  if (alignment == 0 || (alignment & (alignment - 1)) != 0) return UINT64_MAX;
  const uint64_t mask = uint64_t{alignment} - 1;
  if (value > UINT64_MAX - mask) return UINT64_MAX;
  return (value + mask) & ~mask;
}

// Places the buffers: first fit (lowest free offset) in five orderings (by size as in TFLite
// Micro, by breadth of the busiest op, by size x lifetime, by lifetime, by first use), keeping the
// smallest arena. Deterministic; O(n^2) time for n buffers.
// Throws vedet::Error naming the first bad request (see check_buffer_request), when there are
// more than kMaxArenaBuffers, or when the arena would not fit in uint64.
ArenaPlan plan_arena(const std::vector<BufferRequest>& requests);
// The same without exceptions: empty on success (*out set), else the message.
std::string try_plan_arena(const std::vector<BufferRequest>& requests, ArenaPlan* out);

// The request on its own: nullptr if usable, else a static message (bad alignment, negative op,
// first_op > last_op, footprint overflowing uint64).
const char* check_buffer_request(const BufferRequest& request);

// nullptr if the plan is valid, else a static message saying what is wrong. Valid: n <=
// kMaxArenaBuffers, every request passes check_buffer_request, every offset is aligned, every
// footprint lies inside [0, arena_size) without wrapping, and buffers with intersecting
// lifetimes have disjoint footprints. bufs and offsets may be null only when n == 0.
// O(n^2) time, no allocation.
const char* verify_arena_plan(const BufferRequest* bufs, const uint64_t* offsets, size_t n,
                              uint64_t arena_size);

// The arena a plan needs: max over buffers of offset + footprint (0 when n == 0), which is the
// arena_size plan_arena reports. Only for a plan verify_arena_plan accepted (no overflow).
uint64_t arena_plan_extent(const BufferRequest* bufs, const uint64_t* offsets, size_t n);

}  // namespace vedet
