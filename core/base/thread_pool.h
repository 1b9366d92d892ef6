// The project's one mechanism for parallel work in core/ (issue 8): a fixed-size thread pool
// with futures and a blocking ParallelFor in which the calling thread works too. Exceptions
// thrown by a task reach the caller through its future (and through ParallelFor). Dedicated
// pipeline threads (the live loop's decode and detection stages) stay std::thread; fem/, a leaf
// on Eigen alone, keeps its own fork-join threads.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <functional>
#include <future>
#include <mutex>
#include <queue>
#include <thread>
#include <vector>

namespace resectar::base {

class ThreadPool {
 public:
  // num_threads <= 0: one per hardware thread.
  explicit ThreadPool(int num_threads = 0);
  ~ThreadPool();  // finishes queued tasks, then joins
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(workers_.size()); }

  template <typename F>
  auto Submit(F&& f) -> std::future<decltype(f())> {
    using R = decltype(f());
    auto task = std::make_shared<std::packaged_task<R()>>(std::forward<F>(f));
    std::future<R> result = task->get_future();
    Enqueue([task] { (*task)(); });
    return result;
  }

  // Calls fn(i) for i in [begin, end) in contiguous chunks, on the caller and the pool, and
  // waits. Rethrows the first exception. Safe to call from several threads at once and from a
  // task of the same pool (the caller then does the work itself).
  void ParallelFor(std::ptrdiff_t begin, std::ptrdiff_t end,
                   const std::function<void(std::ptrdiff_t)>& fn);

 private:
  void Enqueue(std::function<void()> job);
  void WorkerLoop();

  std::vector<std::thread> workers_;
  std::queue<std::function<void()>> jobs_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
};

// A process-wide pool (cores − 1 workers) for data-parallel loops that have no pool of their
// own: shading, descriptor matching, ORB stripes.
ThreadPool& SharedThreadPool();

}  // namespace resectar::base
