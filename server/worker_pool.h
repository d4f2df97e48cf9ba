// A fixed pool of threads for work that must not run on gRPC's callback threads (learning, goal generalisation,
// planning): handlers post a job and finish their call from the job. The queue is bounded: a call that finds it
// full is refused (RESOURCE_EXHAUSTED naming the queue and its bound) rather than queued behind unbounded work.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace skill::server {

class WorkerPool {
 public:
  /// `name` names the queue in refusals ("compute"); `max_queued`: jobs that may wait (TryPost refuses more); 0 is
  /// unbounded.
  WorkerPool(const char* name, int threads, std::size_t max_queued = 0)
      : name_(name), thread_count_(threads), max_queued_(max_queued) {
    for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Run(); });
  }
  ~WorkerPool() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    for (std::thread& t : threads_) t.join();
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  /// Queues `job` unless max_queued jobs already wait (then false: the caller refuses the call); jobs still queued at
  /// destruction run before the threads stop.
  bool TryPost(std::function<void()> job) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (max_queued_ != 0 && jobs_.size() >= max_queued_) return false;
      jobs_.push_back(std::move(job));
    }
    wake_.notify_one();
    return true;
  }
  std::size_t max_queued() const { return max_queued_; }
  /// Jobs waiting now (not yet taken by a worker): the metrics endpoint's queue depth.
  std::size_t queued() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return jobs_.size();
  }
  const char* name() const { return name_; }
  int threads() const { return thread_count_; }

 private:
  void Run() {
    for (;;) {
      std::function<void()> job;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [this] { return stopping_ || !jobs_.empty(); });
        if (jobs_.empty()) return;
        job = std::move(jobs_.front());
        jobs_.pop_front();
      }
      job();
    }
  }

  const char* const name_;
  const int thread_count_;
  const std::size_t max_queued_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::function<void()>> jobs_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace skill::server
