// Session::run allocates nothing: every global operator new and delete (plain, array, sized,
// aligned, nothrow) and the C allocator (malloc, calloc, realloc, free and the aligned
// variants, forwarded to glibc's __libc_* entry points) are replaced in this binary and
// counted while a warmed-up session decodes a frame, with 1 and 2 threads, with an arena
// allocated by init() and with the caller's.
//
// LongRun: 10,000 frames in one session, with no allocation and no growth of the resident
// memory after the first frames, and the same detections for the same input every time.
//
// Inputs (set by tests/int8/CMakeLists.txt): VEDET_INT8_MODEL, VEDET_INT8_CASE.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "vedet/host/inputs.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"

// ---- counting allocator ----------------------------------------------------------------------

namespace {
std::atomic<long> g_new{0}, g_malloc{0}, g_free{0};
}  // namespace

extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void __libc_free(void*);
void* __libc_memalign(size_t, size_t);

void* malloc(size_t n) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(n);
}
void* calloc(size_t n, size_t m) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(n, m);
}
void* realloc(void* p, size_t n) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}
void free(void* p) noexcept {
  if (p) g_free.fetch_add(1, std::memory_order_relaxed);
  __libc_free(p);
}
void* aligned_alloc(size_t a, size_t n) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(a, n);
}
void* memalign(size_t a, size_t n) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, size_t a, size_t n) noexcept {
  g_malloc.fetch_add(1, std::memory_order_relaxed);
  if (a < sizeof(void*) || (a & (a - 1)) != 0) return EINVAL;
  void* p = __libc_memalign(a, n);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
}  // extern "C"

namespace {
void* counted_new(size_t n, size_t align) {
  g_new.fetch_add(1, std::memory_order_relaxed);
  if (n == 0) n = 1;
  return align > alignof(std::max_align_t) ? __libc_memalign(align, n) : __libc_malloc(n);
}
void counted_delete(void* p) {
  if (p) g_free.fetch_add(1, std::memory_order_relaxed);
  __libc_free(p);
}
}  // namespace

void* operator new(size_t n) {
  if (void* p = counted_new(n, 0)) return p;
  throw std::bad_alloc();
}
void* operator new[](size_t n) {
  if (void* p = counted_new(n, 0)) return p;
  throw std::bad_alloc();
}
void* operator new(size_t n, const std::nothrow_t&) noexcept { return counted_new(n, 0); }
void* operator new[](size_t n, const std::nothrow_t&) noexcept { return counted_new(n, 0); }
void* operator new(size_t n, std::align_val_t a) {
  if (void* p = counted_new(n, static_cast<size_t>(a))) return p;
  throw std::bad_alloc();
}
void* operator new[](size_t n, std::align_val_t a) {
  if (void* p = counted_new(n, static_cast<size_t>(a))) return p;
  throw std::bad_alloc();
}
void* operator new(size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new(n, static_cast<size_t>(a));
}
void* operator new[](size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return counted_new(n, static_cast<size_t>(a));
}
void operator delete(void* p) noexcept { counted_delete(p); }
void operator delete[](void* p) noexcept { counted_delete(p); }
void operator delete(void* p, size_t) noexcept { counted_delete(p); }
void operator delete[](void* p, size_t) noexcept { counted_delete(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { counted_delete(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { counted_delete(p); }
void operator delete(void* p, std::align_val_t) noexcept { counted_delete(p); }
void operator delete[](void* p, std::align_val_t) noexcept { counted_delete(p); }
void operator delete(void* p, size_t, std::align_val_t) noexcept { counted_delete(p); }
void operator delete[](void* p, size_t, std::align_val_t) noexcept { counted_delete(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  counted_delete(p);
}
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  counted_delete(p);
}

namespace vedet::int8 {
namespace {

struct Counts {
  long news, mallocs, frees;
};
Counts now() { return {g_new.load(), g_malloc.load(), g_free.load()}; }

// Keeps the compiler from eliding an allocation whose result is otherwise unused.
void escape(void* p) { asm volatile("" : : "r"(p) : "memory"); }

// The counters see what the rest of this file does.
TEST(NoAlloc, CountersWork) {
  const Counts a = now();
  auto* v = new std::vector<int>(100);
  escape(v);
  delete v;
  void* p = std::malloc(10);
  escape(p);
  p = std::realloc(p, 1000);
  escape(p);
  std::free(p);
  void* q = std::aligned_alloc(64, 128);
  escape(q);
  std::free(q);
  char* w = new (std::align_val_t(128)) char[256];
  escape(w);
  ::operator delete[](w, std::align_val_t(128));
  const Counts b = now();
  EXPECT_GE(b.news - a.news, 3);
  EXPECT_GE(b.mallocs - a.mallocs, 3);
  EXPECT_GE(b.frees - a.frees, 5);  // realloc frees inside
}

class NoAllocRun : public ::testing::TestWithParam<std::tuple<int, bool>> {};

// The int8 fixture (VEDET_INT8_MODEL, VEDET_INT8_CASE): the model mapped and loaded, the
// case's two frames of features and its motion.
struct Fixture {
  MappedFile file;
  Model model;
  NpyArray features, prev;
  Motion motion;
};

void load_fixture(Fixture* c) {
  const char* model_path = std::getenv("VEDET_INT8_MODEL");
  const char* dir = std::getenv("VEDET_INT8_CASE");
  ASSERT_TRUE(model_path && dir) << "set VEDET_INT8_MODEL and VEDET_INT8_CASE";
  std::string err;
  ASSERT_TRUE(c->file.open(model_path, &err)) << err;
  ASSERT_TRUE(c->model.load(c->file.data(), c->file.size(), &err)) << err;
  c->features = load_npy(std::string(dir) + "/features.npy");
  c->prev = load_npy(std::string(dir) + "/prev_features.npy");
  Rig rig;
  for (int cam = 0; cam < c->model.cameras(); ++cam) {
    RigCamera rc;
    rc.name = "camera " + std::to_string(cam);
    rc.cam2lidar = c->model.cam2lidar()[cam];
    rig.cameras.push_back(rc);
  }
  c->motion = load_motion(std::string(dir) + "/motion.json", rig);
}

TEST_P(NoAllocRun, SecondRunAllocatesNothing) {
  const int threads = std::get<0>(GetParam());
  const bool caller_arena = std::get<1>(GetParam());
  Fixture c;
  ASSERT_NO_FATAL_FAILURE(load_fixture(&c));
  const Model& model = c.model;
  const NpyArray& features = c.features;
  const NpyArray& prev = c.prev;
  const Motion& motion = c.motion;
  std::string err;

  const uint64_t need = Session::required_arena_bytes(model, threads);
  void* arena = caller_arena ? std::aligned_alloc(64, (need + 63) / 64 * 64) : nullptr;
  Session session;
  ASSERT_TRUE(session.init(model, SessionOptions{threads, arena, caller_arena ? need : 0}, &err))
      << err;
  ASSERT_EQ(session.threads(), threads);

  FrameInput in;
  in.features = features.data.data();
  in.prev_features = prev.data.data();
  in.past_cam2lidar = motion.past_cam2lidar.data();
  in.past_cameras = static_cast<int>(motion.past_cam2lidar.size());
  in.mean_dt = motion.mean_dt();
  std::vector<Detection> out(static_cast<size_t>(model.config().max_num));
  int n1 = 0, n2 = 0;
  const char* e = session.run(in, out.data(), static_cast<int>(out.size()), &n1);  // warm-up
  ASSERT_EQ(e, nullptr) << e;
  const std::vector<Detection> first(out.begin(), out.begin() + n1);

  const Counts before = now();
  e = session.run(in, out.data(), static_cast<int>(out.size()), &n2);
  const Counts after = now();
  ASSERT_EQ(e, nullptr) << e;
  EXPECT_EQ(session.last_image_network_ms(), 0.0) << "a frame from features runs no image network";
  EXPECT_EQ(after.news - before.news, 0) << "operator new calls during run()";
  EXPECT_EQ(after.mallocs - before.mallocs, 0) << "malloc/calloc/realloc calls during run()";
  EXPECT_EQ(after.frees - before.frees, 0) << "free/operator delete calls during run()";

  // Same frame, same detections.
  ASSERT_EQ(n1, n2);
  for (int i = 0; i < n1; ++i) {
    EXPECT_EQ(first[i].label, out[i].label);
    EXPECT_EQ(first[i].score, out[i].score);
  }
  std::free(arena);
}

// Resident pages of this process (/proc/self/statm), read without allocating.
long resident_pages() {
  char buf[128];
  const int fd = ::open("/proc/self/statm", O_RDONLY);
  if (fd < 0) return -1;
  const ssize_t n = ::read(fd, buf, sizeof buf - 1);
  ::close(fd);
  if (n <= 0) return -1;
  buf[n] = '\0';
  char* p = buf;
  std::strtol(p, &p, 10);  // size
  return std::strtol(p, &p, 10);
}

// Two different frames (the case's frames swapped for the second), alternating for 10,000 frames
// on 2 threads: after a warm-up of each, not one allocation or free, the resident memory never
// above what it was after the warm-up, and every frame's detections equal to that frame's first.
TEST(LongRun, TenThousandFramesWithoutAllocationOrGrowth) {
  Fixture c;
  ASSERT_NO_FATAL_FAILURE(load_fixture(&c));
  const Model& model = c.model;
  const NpyArray& a = c.features;
  const NpyArray& b = c.prev;
  const Motion& motion = c.motion;
  std::string err;
  Session session;
  ASSERT_TRUE(session.init(model, SessionOptions{2, nullptr, 0}, &err)) << err;

  FrameInput in[2];
  for (int f = 0; f < 2; ++f) {
    in[f].features = (f == 0 ? a : b).data.data();
    in[f].prev_features = (f == 0 ? b : a).data.data();
    in[f].past_cam2lidar = motion.past_cam2lidar.data();
    in[f].past_cameras = static_cast<int>(motion.past_cam2lidar.size());
    in[f].mean_dt = motion.mean_dt();
  }
  const int cap = model.config().max_num;
  std::vector<Detection> want[2], out(static_cast<size_t>(cap));
  for (int f = 0; f < 2; ++f) {
    int n = 0;
    const char* e = session.run(in[f], out.data(), cap, &n);
    ASSERT_EQ(e, nullptr) << e;
    want[f].assign(out.begin(), out.begin() + n);
  }
  ASSERT_NE(std::memcmp(want[0].data(), want[1].data(),
                        std::min(want[0].size(), want[1].size()) * sizeof(Detection)), 0)
      << "the two frames must differ";
  for (int f = 0; f < 2; ++f) {  // a second warm-up of each (pages first touched by the other)
    int n = 0;
    ASSERT_EQ(session.run(in[f], out.data(), cap, &n), nullptr);
  }

  constexpr int kFrames = 10000;
  const long rss0 = resident_pages();
  ASSERT_GT(rss0, 0);
  long rss_max = rss0;
  int mismatched = 0;
  const Counts before = now();
  for (int i = 0; i < kFrames; ++i) {
    const int f = i % 2;
    int n = 0;
    const char* e = session.run(in[f], out.data(), cap, &n);
    if (e || n != static_cast<int>(want[f].size()) ||
        std::memcmp(out.data(), want[f].data(), static_cast<size_t>(n) * sizeof(Detection)) != 0)
      ++mismatched;
    if (i % 500 == 499) rss_max = std::max(rss_max, resident_pages());
  }
  const Counts after = now();
  const long page_kib = ::sysconf(_SC_PAGESIZE) / 1024;
  EXPECT_EQ(mismatched, 0) << "frames whose detections differ from that frame's first";
  EXPECT_EQ(after.news - before.news, 0) << "operator new calls in " << kFrames << " frames";
  EXPECT_EQ(after.mallocs - before.mallocs, 0) << "malloc calls in " << kFrames << " frames";
  EXPECT_EQ(after.frees - before.frees, 0) << "frees in " << kFrames << " frames";
  EXPECT_LE(rss_max, rss0) << "resident memory grew from " << rss0 * page_kib << " KiB to "
                           << rss_max * page_kib << " KiB";
  std::printf("%d frames: resident %ld KiB after the warm-up, at most %ld KiB during the run\n",
              kFrames, rss0 * page_kib, rss_max * page_kib);
}

INSTANTIATE_TEST_SUITE_P(Threads, NoAllocRun,
                         ::testing::Combine(::testing::Values(1, 2), ::testing::Bool()),
                         [](const ::testing::TestParamInfo<std::tuple<int, bool>>& p) {
                           return std::to_string(std::get<0>(p.param)) + "_threads_" +
                                  (std::get<1>(p.param) ? "caller_arena" : "own_arena");
                         });

}  // namespace
}  // namespace vedet::int8

namespace vedet::int8 {
namespace {

// A model with an image network (VEDET_INT8_IMAGES_MODEL): from camera images at the input size
// and at the rig's original size (the session's resize), the second run allocates nothing.
TEST(NoAllocImages, SecondRunAllocatesNothing) {
  const char* path = std::getenv("VEDET_INT8_IMAGES_MODEL");
  ASSERT_TRUE(path) << "set VEDET_INT8_IMAGES_MODEL";
  MappedFile file;
  Model model;
  std::string err;
  ASSERT_TRUE(file.open(path, &err)) << err;
  ASSERT_TRUE(model.load(file.data(), file.size(), &err)) << err;
  ASSERT_NE(model.image_network(), nullptr);
  const ImageLayout& l = model.layout();
  for (int threads : {1, 2})
    for (bool original : {false, true}) {
      const int h = original ? model.original_h() : l.input_h, w = original ? model.original_w() : l.input_w;
      std::vector<std::vector<uint8_t>> images;
      std::vector<const uint8_t*> ptrs;
      for (int c = 0; c < model.cameras(); ++c) {
        images.emplace_back(static_cast<size_t>(h) * w * 3);
        for (size_t i = 0; i < images.back().size(); ++i) images.back()[i] = static_cast<uint8_t>((i * 7 + c * 31) % 251);
        ptrs.push_back(images.back().data());
      }
      Session session;
      ASSERT_TRUE(session.init(model, SessionOptions{threads, nullptr, 0}, &err)) << err;
      FrameInput in;
      in.images = {ptrs.data(), h, w, 0};
      std::vector<Detection> out(static_cast<size_t>(model.config().max_num));
      int n = 0;
      const char* e = session.run(in, out.data(), static_cast<int>(out.size()), &n);
      ASSERT_EQ(e, nullptr) << e;
      const auto t0 = std::chrono::steady_clock::now();
      const Counts before = now();
      e = session.run(in, out.data(), static_cast<int>(out.size()), &n);
      const Counts after = now();
      const double wall_ms =
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      ASSERT_EQ(e, nullptr) << e;
      // The image network's share of the frame: some time, and within the frame's.
      EXPECT_GT(session.last_image_network_ms(), 0.0);
      EXPECT_LE(session.last_image_network_ms(), wall_ms);
      EXPECT_EQ(after.news - before.news, 0) << threads << " threads, original size " << original;
      EXPECT_EQ(after.mallocs - before.mallocs, 0) << threads << " threads, original size " << original;
      EXPECT_EQ(after.frees - before.frees, 0) << threads << " threads, original size " << original;
    }
}

}  // namespace
}  // namespace vedet::int8
