#include "server/call_reactors.h"

namespace skill::server {

std::atomic<std::uint64_t> CallLog::calls_done_{0};
thread_local UnaryEnd* t_unary_end = nullptr;

grpc::Status QueueFull(const WorkerPool& pool) {
  return {StatusCode::RESOURCE_EXHAUSTED, std::string("the ") + pool.name() + " queue is full: max_queued_jobs = " +
                                              std::to_string(pool.max_queued()) + " jobs already wait for its " +
                                              std::to_string(pool.threads()) + " worker(s); try again later"};
}

std::uint64_t CallsDone() { return CallLog::calls_done_.load(std::memory_order_relaxed); }

}  // namespace skill::server
