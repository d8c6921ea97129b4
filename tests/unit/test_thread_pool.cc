#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "vedet/thread_pool.h"

namespace vedet {
namespace {

TEST(ThreadPool, RunsEveryTaskExactlyOnce) {
  for (int threads : {1, 2, 3}) {
    ThreadPool pool(threads);
    EXPECT_EQ(pool.size(), threads);
    for (int tasks : {0, 1, 2, 7, 100}) {
      std::vector<std::atomic<int>> hits(tasks);
      std::atomic<int> bad_worker{0};
      pool.parallel_for(tasks, [&](int i, int w) {
        hits[i]++;
        if (w < 0 || w >= threads) bad_worker++;
      });
      for (int i = 0; i < tasks; ++i) EXPECT_EQ(hits[i].load(), 1);
      EXPECT_EQ(bad_worker.load(), 0);
    }
  }
}

// The static split: task i always runs on the worker whose contiguous chunk holds it.
TEST(ThreadPool, SplitIsStatic) {
  ThreadPool pool(3);
  for (int tasks : {2, 3, 5, 64, 121}) {
    std::vector<int> who(tasks, -1);
    pool.parallel_for(tasks, [&](int i, int w) { who[i] = w; });
    for (int i = 0; i < tasks; ++i) {
      int expect = 0;
      while (static_cast<long long>(tasks) * (expect + 1) / 3 <= i) ++expect;
      EXPECT_EQ(who[i], expect) << "task " << i << " of " << tasks;
    }
  }
}

// Many batches back to back (workers spinning) and batches after the workers went to sleep:
// every batch completes, sees the writes of the previous one and none is lost or run twice.
TEST(ThreadPool, BackToBackAndAfterSleeping) {
  ThreadPool pool(2);
  std::vector<long long> acc(64, 0);
  long long expect = 0;
  for (int round = 0; round < 20000; ++round) {
    pool.parallel_for(64, [&](int i, int) { acc[i] += i + round; });
    expect += round;
  }
  for (int i = 0; i < 64; ++i) EXPECT_EQ(acc[i], expect + 20000LL * i);
  for (int round = 0; round < 5; ++round) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));  // past the spin: workers sleep
    std::atomic<int> ran{0};
    pool.parallel_for(10, [&](int, int) { ran++; });
    EXPECT_EQ(ran.load(), 10);
  }
}

// Destroying a pool whose workers sleep, spin or never ran returns (no hang).
TEST(ThreadPool, DestroysInEveryState) {
  { ThreadPool idle(2); }
  {
    ThreadPool spinning(2);
    spinning.parallel_for(4, [](int, int) {});
  }
  {
    ThreadPool sleeping(3);
    sleeping.parallel_for(4, [](int, int) {});
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  SUCCEED();
}

}  // namespace
}  // namespace vedet
