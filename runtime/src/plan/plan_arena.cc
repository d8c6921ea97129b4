// Offline arena planner (host side, converter): TensorFlow Lite Micro's first-fit placement
// (each buffer at the lowest offset free over its lifetime), run over a few orderings of the
// buffers, keeping the smallest arena. O(n^2) per ordering.
#include <algorithm>
#include <string>

#include "vedet/plan.h"

namespace vedet {
namespace {

// A request as the placement sees it.
struct Item {
  uint64_t footprint;  // size rounded up to the alignment: the bytes the buffer reserves
  uint32_t alignment;
  int32_t first_op;
  int32_t last_op;
  size_t index;  // position in the request vector, the final tie-break of every ordering
  uint64_t peak_live = 0;  // most bytes alive at one op of the lifetime
  int32_t peak_op = 0;     // that op

  int64_t lifetime() const { return int64_t{last_op} - first_op + 1; }
};

// Bytes an already placed buffer holds, and when.
struct PlacedRange {
  uint64_t begin;
  uint64_t end;
  int32_t first_op;
  int32_t last_op;
};

bool lifetimes_intersect(const Item& item, const PlacedRange& range) {
  return item.first_op <= range.last_op && range.first_op <= item.last_op;
}

// Lowest offset, aligned for `item`, where its footprint collides with none of the placed
// ranges whose lifetimes intersect its own. `placed` is sorted by begin. Returns UINT64_MAX
// (through align_up's saturation) when no such offset fits below 2^64.
uint64_t lowest_free_offset(const Item& item, const std::vector<PlacedRange>& placed) {
  uint64_t candidate = 0;
  for (const PlacedRange& range : placed) {
    if (!lifetimes_intersect(item, range)) continue;
    // Ranges come by increasing begin, so a gap below this one that is big enough is final.
    if (range.begin >= candidate && range.begin - candidate >= item.footprint) break;
    if (range.end > candidate) candidate = align_up(range.end, item.alignment);
  }
  return candidate;
}

// Places the items first-fit in the given order: fills offsets (indexed like the requests) and
// arena_size. False when some buffer does not fit below 2^64.
bool place_in_order(const std::vector<Item>& order, std::vector<uint64_t>& offsets,
                    uint64_t& arena_size) {
  std::vector<PlacedRange> placed;  // sorted by begin
  placed.reserve(order.size());
  arena_size = 0;
  for (const Item& item : order) {
    const uint64_t offset = lowest_free_offset(item, placed);
    if (offset > UINT64_MAX - item.footprint) return false;
    offsets[item.index] = offset;
    if (item.footprint == 0) continue;  // occupies nothing
    const PlacedRange range{offset, offset + item.footprint, item.first_op, item.last_op};
    const auto at = std::upper_bound(
        placed.begin(), placed.end(), range,
        [](const PlacedRange& a, const PlacedRange& b) { return a.begin < b.begin; });
    placed.insert(at, range);
    arena_size = std::max(arena_size, range.end);
  }
  return true;
}

// Bytes alive at an op where at least one buffer starts. The live total only grows at such ops,
// so its maximum over any op range is reached at one of them.
struct OpBreadth {
  int32_t op;
  uint64_t live;
};

// Sorted by op: a sweep over lifetime starts and ends.
std::vector<OpBreadth> breadth_at_starts(const std::vector<Item>& items, bool* overflow) {
  struct Event {
    int64_t op;
    bool is_end;  // the buffer is dead from `op` on
    uint64_t bytes;
  };
  std::vector<Event> events;
  events.reserve(2 * items.size());
  for (const Item& item : items) {
    events.push_back({item.first_op, false, item.footprint});
    events.push_back({int64_t{item.last_op} + 1, true, item.footprint});
  }
  // At one op, release before acquiring: a buffer ending at op-1 is not alive at op.
  std::sort(events.begin(), events.end(), [](const Event& a, const Event& b) {
    if (a.op != b.op) return a.op < b.op;
    return a.is_end && !b.is_end;
  });
  std::vector<OpBreadth> breadth;
  uint64_t live = 0;
  for (const Event& e : events) {
    if (e.is_end) {
      live -= e.bytes;
      continue;
    }
    if (live > UINT64_MAX - e.bytes) {
      *overflow = true;
      return {};
    }
    live += e.bytes;
    const int32_t op = static_cast<int32_t>(e.op);  // a first_op
    if (!breadth.empty() && breadth.back().op == op)
      breadth.back().live = live;
    else
      breadth.push_back({op, live});
  }
  return breadth;
}

// The busiest op of each item's lifetime (the earliest on ties), for the by-breadth ordering.
void find_peaks(std::vector<Item>& items, const std::vector<OpBreadth>& breadth) {
  for (Item& item : items) {
    auto it = std::lower_bound(breadth.begin(), breadth.end(), item.first_op,
                               [](const OpBreadth& b, int32_t op) { return b.op < op; });
    item.peak_live = 0;
    item.peak_op = item.first_op;
    for (; it != breadth.end() && it->op <= item.last_op; ++it) {
      if (it->live > item.peak_live) {
        item.peak_live = it->live;
        item.peak_op = it->op;
      }
    }
  }
}

// The orderings tried, each a strict total order (the request index breaks every tie). Greedy by
// size alone is TFLite Micro's; each of the others wins on some schedules, e.g. where a
// long-lived buffer should take the bottom of the arena before a bigger short-lived scratch.
bool by_size(const Item& a, const Item& b) {
  if (a.footprint != b.footprint) return a.footprint > b.footprint;
  if (a.first_op != b.first_op) return a.first_op < b.first_op;
  return a.index < b.index;
}

bool by_size_times_lifetime(const Item& a, const Item& b) {
  // double: an ordering key only, and exact enough (identical on every IEEE host).
  const double area_a = static_cast<double>(a.footprint) * static_cast<double>(a.lifetime());
  const double area_b = static_cast<double>(b.footprint) * static_cast<double>(b.lifetime());
  if (area_a != area_b) return area_a > area_b;
  return by_size(a, b);
}

bool by_lifetime(const Item& a, const Item& b) {
  if (a.lifetime() != b.lifetime()) return a.lifetime() > b.lifetime();
  return by_size(a, b);
}

bool by_first_use(const Item& a, const Item& b) {
  if (a.first_op != b.first_op) return a.first_op < b.first_op;
  return by_size(a, b);
}

// Greedy by breadth (Pisarchyk and Lee, "Efficient memory management for deep neural net
// inference", 2020): visit ops from the busiest down and place the buffers alive there, biggest
// first. A buffer is first reached at its lifetime's busiest op, so this is an ordering on
// (peak_live, peak_op). It packs the peak op tightly even when a bigger short-lived scratch
// elsewhere would take the bottom of the arena under greedy by size.
bool by_breadth(const Item& a, const Item& b) {
  if (a.peak_live != b.peak_live) return a.peak_live > b.peak_live;
  if (a.peak_op != b.peak_op) return a.peak_op < b.peak_op;
  return by_size(a, b);
}

}  // namespace

std::string try_plan_arena(const std::vector<BufferRequest>& requests, ArenaPlan* out) {
  if (requests.size() > kMaxArenaBuffers)
    return "arena plan: " + std::to_string(requests.size()) + " buffers, more than " +
           std::to_string(kMaxArenaBuffers);
  std::vector<Item> items;
  items.reserve(requests.size());
  for (size_t i = 0; i < requests.size(); ++i) {
    const BufferRequest& r = requests[i];
    if (const char* bad = check_buffer_request(r))
      return "arena plan: buffer " + std::to_string(i) + ": " + bad;
    items.push_back({align_up(r.size, r.alignment), r.alignment, r.first_op, r.last_op, i});
  }
  bool overflow = false;
  const std::vector<OpBreadth> breadth = breadth_at_starts(items, &overflow);
  if (overflow) return "arena plan: the buffers alive at one op exceed 2^64 bytes";
  find_peaks(items, breadth);

  ArenaPlan best;
  for (const OpBreadth& b : breadth) best.lower_bound = std::max(best.lower_bound, b.live);
  best.offsets.assign(items.size(), 0);
  bool have_best = false;
  std::vector<uint64_t> offsets(items.size());
  for (auto ordering : {by_size, by_breadth, by_size_times_lifetime, by_lifetime, by_first_use}) {
    std::vector<Item> order = items;
    std::sort(order.begin(), order.end(), ordering);  // a strict total order: deterministic
    uint64_t arena_size = 0;
    if (!place_in_order(order, offsets, arena_size)) continue;
    if (!have_best || arena_size < best.arena_size) {
      best.arena_size = arena_size;
      best.offsets = offsets;
      have_best = true;
    }
    if (best.arena_size == best.lower_bound) break;  // optimal already
  }
  if (!have_best) return "arena plan: the arena would not fit in 2^64 bytes";
  *out = std::move(best);
  return {};
}

}  // namespace vedet
