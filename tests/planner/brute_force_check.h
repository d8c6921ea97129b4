// An independent check of arena plans for the tests: written differently from
// verify_arena_plan (division instead of masks, 128-bit ends, a per-op lower bound) so that the
// two do not share a mistake.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "vedet/plan.h"

namespace vedet::test {

using u128 = unsigned __int128;

inline u128 footprint_of(const BufferRequest& b) {
  const u128 a = b.alignment;
  return (u128{b.size} + a - 1) / a * a;
}

// Empty when valid, else what is wrong and with which buffers.
inline std::string brute_force_check(const std::vector<BufferRequest>& bufs,
                                     const std::vector<uint64_t>& offsets, uint64_t arena_size) {
  if (offsets.size() != bufs.size()) return "offset count differs from buffer count";
  for (size_t i = 0; i < bufs.size(); ++i) {
    if (offsets[i] % bufs[i].alignment != 0) return "buffer " + std::to_string(i) + " misaligned";
    if (u128{offsets[i]} + footprint_of(bufs[i]) > arena_size)
      return "buffer " + std::to_string(i) + " outside the arena";
  }
  for (size_t i = 0; i < bufs.size(); ++i) {
    for (size_t j = 0; j < bufs.size(); ++j) {
      if (i == j) continue;
      const bool alive_together =
          bufs[i].first_op <= bufs[j].last_op && bufs[j].first_op <= bufs[i].last_op;
      const u128 begin_i = offsets[i], end_i = begin_i + footprint_of(bufs[i]);
      const u128 begin_j = offsets[j], end_j = begin_j + footprint_of(bufs[j]);
      const bool bytes_shared =
          begin_i < end_i && begin_j < end_j && begin_i < end_j && begin_j < end_i;
      if (alive_together && bytes_shared)
        return "buffers " + std::to_string(i) + " and " + std::to_string(j) + " overlap";
    }
  }
  return "";
}

// Max over ops of the live footprints. The maximum is reached at some buffer's first op, so
// summing at every first_op is enough.
inline u128 brute_force_lower_bound(const std::vector<BufferRequest>& bufs) {
  u128 best = 0;
  for (const BufferRequest& at : bufs) {
    u128 live = 0;
    for (const BufferRequest& b : bufs)
      if (b.first_op <= at.first_op && at.first_op <= b.last_op) live += footprint_of(b);
    if (live > best) best = live;
  }
  return best;
}

}  // namespace vedet::test
