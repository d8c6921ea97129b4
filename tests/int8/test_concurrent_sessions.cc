// The thread-safety contract of the int8 runtime (runtime/include/vedet/int8/session.h and the
// C header): a loaded Model is read-only and may be shared by any number of Sessions running on
// different threads at once; one Session runs one frame at a time. Several sessions of one model,
// each with its own worker threads, decode frames concurrently and every result equals the one
// computed alone, byte for byte. Run under ThreadSanitizer by scripts/test_sanitizers.sh (a data
// race is then a failure even when the bytes come out right), and in every ordinary build.
//
// Input (set by tests/int8/CMakeLists.txt): VEDET_INT8_MODEL, a 2-frame model.
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "vedet/c/vedet_c.h"
#include "vedet/int8/model.h"
#include "vedet/int8/session.h"

namespace vedet::int8 {
namespace {

// The model and synthetic frames: random features (a fixed seed per frame) and the past
// cameras 2 m behind the current ones, 0.5 s earlier. Only the runtime is needed (this binary
// is also built under ThreadSanitizer, where the host library is not).
struct Case {
  MappedFile file;
  Model model;
  std::vector<float> features[3], prev[3];
  std::vector<Mat4> past;
  std::string model_path;

  Case() {
    const char* m = std::getenv("VEDET_INT8_MODEL");
    if (!m) return;
    model_path = m;
    std::string err;
    if (!file.open(m, &err) || !model.load(file.data(), file.size(), &err)) {
      ADD_FAILURE() << err;
      return;
    }
    const size_t n = static_cast<size_t>(model.cameras()) * model.dims().C * model.dims().cells;
    for (int f = 0; f < 3; ++f) {
      std::mt19937 g(static_cast<unsigned>(f + 1));
      std::normal_distribution<float> d;
      features[f].resize(n);
      prev[f].resize(n);
      for (float& x : features[f]) x = d(g);
      for (float& x : prev[f]) x = d(g);
    }
    for (int c = 0; c < model.cameras(); ++c) {
      Mat4 e = model.cam2lidar()[c];
      e[0][3] -= 2.0;
      past.push_back(e);
    }
  }
  bool ok() const { return !features[0].empty(); }
};

// Detections as bytes, for exact comparison.
std::vector<unsigned char> bytes_of(const std::vector<Detection>& d, int n) {
  std::vector<unsigned char> b(static_cast<size_t>(n) * sizeof(Detection));
  if (n) std::memcpy(b.data(), d.data(), b.size());
  return b;
}

std::vector<unsigned char> decode(const Case& c, Session& s, int frame) {
  FrameInput in;
  in.features = c.features[frame].data();
  in.prev_features = c.prev[frame].data();
  in.past_cam2lidar = c.past.data();
  in.past_cameras = static_cast<int>(c.past.size());
  in.mean_dt = 0.5;
  std::vector<Detection> out(static_cast<size_t>(c.model.config().max_num));
  int n = 0;
  const char* e = s.run(in, out.data(), static_cast<int>(out.size()), &n);
  if (e) ADD_FAILURE() << e;
  return bytes_of(out, n);
}

TEST(ConcurrentSessions, SessionsOfOneModelOnDifferentThreads) {
  const Case c;
  if (!c.ok()) GTEST_SKIP() << "set VEDET_INT8_MODEL";
  constexpr int kSessions = 3, kFrames = 3;
  // Alone, first: the expected bytes of each frame.
  std::vector<std::vector<unsigned char>> alone;
  for (int i = 0; i < kSessions; ++i) {
    Session s;
    std::string err;
    ASSERT_TRUE(s.init(c.model, SessionOptions{1, nullptr, 0}, &err)) << err;
    alone.push_back(decode(c, s, i));
    ASSERT_FALSE(alone.back().empty());
  }
  EXPECT_NE(alone[0], alone[1]) << "the frames differ, so a mix-up would show";
  // Then together: sessions with 1, 2 and 2 worker threads, each on its own thread.
  std::vector<std::vector<std::vector<unsigned char>>> got(kSessions);
  std::vector<std::thread> threads;
  for (int i = 0; i < kSessions; ++i)
    threads.emplace_back([&, i] {
      Session s;
      std::string err;
      if (!s.init(c.model, SessionOptions{i == 0 ? 1 : 2, nullptr, 0}, &err)) {
        ADD_FAILURE() << err;
        return;
      }
      for (int f = 0; f < kFrames; ++f) got[i].push_back(decode(c, s, i));
    });
  for (std::thread& t : threads) t.join();
  for (int i = 0; i < kSessions; ++i) {
    ASSERT_EQ(got[i].size(), static_cast<size_t>(kFrames));
    for (int f = 0; f < kFrames; ++f) EXPECT_EQ(got[i][f], alone[i]) << "session " << i << " frame " << f;
  }
}

TEST(ConcurrentSessions, CApiSessionsOfOneModel) {
  const Case c;
  if (!c.ok()) GTEST_SKIP() << "set VEDET_INT8_MODEL";
  char err[256];
  vedet_model* m = nullptr;
  ASSERT_EQ(vedet_model_load_file(c.model_path.c_str(), &m, err, sizeof err), VEDET_OK) << err;
  const int max_num = c.model.config().max_num;
  auto run_one = [&](vedet_session* s, std::vector<vedet_detection>& out) {
    static_assert(sizeof(Mat4) == 16 * sizeof(double), "cameras x 16 doubles");
    const double* past = c.past[0][0].data();
    int n = 0;
    char e[256];
    if (vedet_session_run(s, c.features[0].data(), c.prev[0].data(), past, 0.5,
                          out.data(), max_num, &n, e, sizeof e) != VEDET_OK) {
      ADD_FAILURE() << e;
      return 0;
    }
    return n;
  };
  std::vector<std::vector<vedet_detection>> outs(3, std::vector<vedet_detection>(max_num));
  std::vector<int> counts(3, 0);
  std::vector<std::thread> threads;
  for (int i = 0; i < 3; ++i)
    threads.emplace_back([&, i] {
      vedet_session* s = nullptr;
      char e[256];
      if (vedet_session_create(m, 1 + i % 2, nullptr, 0, &s, e, sizeof e) != VEDET_OK) {
        ADD_FAILURE() << e;
        return;
      }
      for (int f = 0; f < 2; ++f) counts[i] = run_one(s, outs[i]);
      vedet_session_free(s);
    });
  for (std::thread& t : threads) t.join();
  ASSERT_GT(counts[0], 0);
  for (int i = 1; i < 3; ++i) {
    ASSERT_EQ(counts[i], counts[0]);
    EXPECT_EQ(std::memcmp(outs[i].data(), outs[0].data(), sizeof(vedet_detection) * counts[0]), 0);
  }
  vedet_model_free(m);
}

}  // namespace
}  // namespace vedet::int8
