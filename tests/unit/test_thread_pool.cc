#include <gtest/gtest.h>

#include <atomic>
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

}  // namespace
}  // namespace vedet
