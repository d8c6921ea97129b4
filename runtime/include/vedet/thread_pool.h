// A fixed pool of worker threads created once; each parallel_for splits task indices
// statically into contiguous chunks, so which thread runs a task never changes a result.
// Dispatch takes no lock while the workers are awake: a task batch is published by an atomic
// generation counter and completion is an atomic count; a worker spins briefly for the next
// batch (a decoder frame issues one every few hundred microseconds) and only then sleeps on a
// condition variable, which is the one place a mutex is taken.
#pragma once
#include <atomic>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <type_traits>
#include <vector>

namespace vedet {

class ThreadPool {
 public:
  // threads <= 0: one per hardware thread. The calling thread takes part as worker 0.
  explicit ThreadPool(int threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int size() const { return static_cast<int>(workers_.size()) + 1; }

  // fn(ctx, task, worker): worker in [0, size()) names the thread, for per-thread scratch.
  using TaskFn = void (*)(void* ctx, int task, int worker);
  // Runs fn for every task in [0, tasks); returns when all are done. Not reentrant.
  void run(int tasks, TaskFn fn, void* ctx);

  // f(task, worker)
  template <class F>
  void parallel_for(int tasks, F&& f) {
    using Fn = std::remove_reference_t<F>;
    run(tasks, [](void* c, int i, int w) { (*static_cast<Fn*>(c))(i, w); },
        const_cast<void*>(static_cast<const void*>(&f)));
  }

  static int hardware_threads();

 private:
  void worker_loop(int index);
  void run_chunk(int worker);

  std::vector<std::thread> workers_;
  std::mutex mu_;                   // only for sleeping and waking workers
  std::condition_variable start_cv_;
  std::atomic<unsigned> generation_{0};  // bumped once per batch (and on stop)
  std::atomic<int> pending_{0};          // workers still running the current batch
  std::atomic<int> sleepers_{0};         // workers blocked (or about to block) on start_cv_
  std::atomic<bool> stop_{false};
  TaskFn fn_ = nullptr;
  void* ctx_ = nullptr;
  int tasks_ = 0;
};

}  // namespace vedet
