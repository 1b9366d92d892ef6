#include "core/base/thread_pool.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <memory>

namespace resectar::base {

ThreadPool::ThreadPool(int num_threads) {
  if (num_threads <= 0) num_threads = std::max(1u, std::thread::hardware_concurrency());
  workers_.reserve(num_threads);
  for (int i = 0; i < num_threads; ++i) workers_.emplace_back([this] { WorkerLoop(); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (auto& w : workers_) w.join();
}

void ThreadPool::Enqueue(std::function<void()> job) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    jobs_.push(std::move(job));
  }
  cv_.notify_one();
}

void ThreadPool::WorkerLoop() {
  for (;;) {
    std::function<void()> job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
      if (jobs_.empty()) return;  // stopping and drained
      job = std::move(jobs_.front());
      jobs_.pop();
    }
    job();
  }
}

void ThreadPool::ParallelFor(std::ptrdiff_t begin, std::ptrdiff_t end,
                             const std::function<void(std::ptrdiff_t)>& fn) {
  const std::ptrdiff_t n = end - begin;
  if (n <= 0) return;
  const std::ptrdiff_t chunks = std::min<std::ptrdiff_t>(n, (num_threads() + 1) * 4);
  if (chunks <= 1) {
    for (std::ptrdiff_t i = begin; i < end; ++i) fn(i);
    return;
  }
  // Work sharing: the caller and up to num_threads() helpers take chunks from one counter, so
  // the calling thread never idles, two callers on one pool both progress, and a call made while
  // every worker is busy (or from inside a worker) still finishes on the caller alone. The caller
  // waits for the chunks to be done, not for its helpers: a helper still queued behind a busy
  // worker (the caller itself, when called from a task of this pool) finds no chunk left and
  // returns without touching fn. (Waiting for the helpers' futures deadlocked a nested call on a
  // one-worker pool.)
  struct Shared {
    std::atomic<std::ptrdiff_t> next{0};
    std::mutex mutex;
    std::condition_variable cv;
    std::ptrdiff_t done = 0;
    std::exception_ptr first;
  };
  auto shared = std::make_shared<Shared>();
  const std::function<void(std::ptrdiff_t)>* body = &fn;  // only used for chunks the caller waits for
  auto run = [shared, begin, n, chunks, body] {
    for (;;) {
      const std::ptrdiff_t c = shared->next.fetch_add(1);
      if (c >= chunks) return;
      std::exception_ptr error;
      try {
        for (std::ptrdiff_t i = begin + n * c / chunks, e = begin + n * (c + 1) / chunks; i < e; ++i) (*body)(i);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(shared->mutex);
      if (error && !shared->first) shared->first = error;
      if (++shared->done == chunks) shared->cv.notify_all();
    }
  };
  const std::ptrdiff_t helpers = std::min<std::ptrdiff_t>(num_threads(), chunks - 1);
  for (std::ptrdiff_t h = 0; h < helpers; ++h) Enqueue(run);
  run();
  std::unique_lock<std::mutex> lock(shared->mutex);
  shared->cv.wait(lock, [&] { return shared->done == chunks; });
  if (shared->first) std::rethrow_exception(shared->first);
}

ThreadPool& SharedThreadPool() {
  // One worker fewer than the cores: the caller of ParallelFor works too.
  static ThreadPool pool(std::max(1, static_cast<int>(std::thread::hardware_concurrency()) - 1));
  return pool;
}

}  // namespace resectar::base
