// Session::run allocates nothing: every global operator new and delete (plain, array, sized,
// aligned, nothrow) and the C allocator (malloc, calloc, realloc, free and the aligned
// variants, forwarded to glibc's __libc_* entry points) are replaced in this binary and
// counted while a warmed-up session decodes a frame, with 1 and 2 threads, with an arena
// allocated by init() and with the caller's.
//
// Inputs (set by tests/int8/CMakeLists.txt): VEDET_INT8_MODEL, VEDET_INT8_CASE.
#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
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

TEST_P(NoAllocRun, SecondRunAllocatesNothing) {
  const int threads = std::get<0>(GetParam());
  const bool caller_arena = std::get<1>(GetParam());
  const char* model_path = std::getenv("VEDET_INT8_MODEL");
  const char* dir = std::getenv("VEDET_INT8_CASE");
  ASSERT_TRUE(model_path && dir) << "set VEDET_INT8_MODEL and VEDET_INT8_CASE";

  MappedFile file;
  std::string err;
  ASSERT_TRUE(file.open(model_path, &err)) << err;
  Model model;
  ASSERT_TRUE(model.load(file.data(), file.size(), &err)) << err;
  const NpyArray features = load_npy(std::string(dir) + "/features.npy");
  const NpyArray prev = load_npy(std::string(dir) + "/prev_features.npy");
  Rig rig;
  for (int c = 0; c < model.cameras(); ++c) {
    RigCamera cam;
    cam.name = "camera " + std::to_string(c);
    cam.cam2lidar = model.cam2lidar()[c];
    rig.cameras.push_back(cam);
  }
  const Motion motion = load_motion(std::string(dir) + "/motion.json", rig);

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

INSTANTIATE_TEST_SUITE_P(Threads, NoAllocRun,
                         ::testing::Combine(::testing::Values(1, 2), ::testing::Bool()),
                         [](const ::testing::TestParamInfo<std::tuple<int, bool>>& p) {
                           return std::to_string(std::get<0>(p.param)) + "_threads_" +
                                  (std::get<1>(p.param) ? "caller_arena" : "own_arena");
                         });

}  // namespace
}  // namespace vedet::int8
