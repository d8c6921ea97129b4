// Run-time check of an arena plan read from an untrusted model file. Built with -fno-exceptions
// -fno-rtti (see sources.cmake) and allocation-free: every sum is checked before it is formed.
#include "vedet/plan.h"

#include <algorithm>

namespace vedet {
namespace {

bool is_power_of_two(uint32_t x) { return x != 0 && (x & (x - 1)) == 0; }

// Footprint of a request that passed check_buffer_request (so it cannot overflow).
uint64_t footprint(const BufferRequest& b) { return align_up(b.size, b.alignment); }

bool lifetimes_intersect(const BufferRequest& a, const BufferRequest& b) {
  return a.first_op <= b.last_op && b.first_op <= a.last_op;
}

}  // namespace

const char* check_buffer_request(const BufferRequest& request) {
  if (!is_power_of_two(request.alignment)) return "buffer alignment is not a power of two";
  if (request.first_op < 0) return "buffer first_op is negative";
  if (request.first_op > request.last_op) return "buffer first_op is after its last_op";
  if (request.size > UINT64_MAX - (uint64_t{request.alignment} - 1))
    return "buffer size rounded up to its alignment overflows uint64";
  return nullptr;
}

uint64_t arena_plan_extent(const BufferRequest* bufs, const uint64_t* offsets, size_t n) {
  uint64_t end = 0;
  for (size_t i = 0; i < n; ++i) end = std::max(end, offsets[i] + footprint(bufs[i]));
  return end;
}

const char* verify_arena_plan(const BufferRequest* bufs, const uint64_t* offsets, size_t n,
                              uint64_t arena_size) {
  if (n == 0) return nullptr;
  if (bufs == nullptr || offsets == nullptr) return "arena plan has null buffer or offset array";
  if (n > kMaxArenaBuffers) return "arena plan has more buffers than kMaxArenaBuffers";

  // Each buffer on its own first, so that the pairwise pass below can form offset + footprint.
  for (size_t i = 0; i < n; ++i) {
    if (const char* bad = check_buffer_request(bufs[i])) return bad;
    if (offsets[i] % bufs[i].alignment != 0)
      return "buffer offset is not a multiple of its alignment";
    const uint64_t bytes = footprint(bufs[i]);
    if (offsets[i] > UINT64_MAX - bytes) return "buffer offset + size overflows uint64";
    if (offsets[i] + bytes > arena_size) return "buffer extends past the end of the arena";
  }

  // Pairwise: n is bounded by kMaxArenaBuffers and a decoder has a few thousand buffers, so
  // O(n^2) is affordable and needs no scratch memory (a sweep would need a sorted copy).
  for (size_t i = 0; i < n; ++i) {
    const uint64_t begin_i = offsets[i];
    const uint64_t end_i = begin_i + footprint(bufs[i]);
    if (begin_i == end_i) continue;  // an empty buffer occupies no bytes
    for (size_t j = i + 1; j < n; ++j) {
      if (!lifetimes_intersect(bufs[i], bufs[j])) continue;
      const uint64_t begin_j = offsets[j];
      const uint64_t end_j = begin_j + footprint(bufs[j]);
      if (begin_j == end_j) continue;
      if (begin_i < end_j && begin_j < end_i) return "buffers alive at the same op overlap";
    }
  }
  return nullptr;
}

}  // namespace vedet
