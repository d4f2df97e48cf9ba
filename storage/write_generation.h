// The stores' write generations (TokenStore::generation(), VersionedStore::generation()): how many writes of a
// store have ended, for the server's caches of their answers.
#pragma once

#include <atomic>
#include <cstdint>

namespace skill::storage::internal {

/// Counts one write of a store in `generation` when it ends, however it ends (committed or refused).
class CountWriteOnExit {
 public:
  explicit CountWriteOnExit(std::atomic<std::uint64_t>& generation) : generation_(generation) {}
  ~CountWriteOnExit() { generation_.fetch_add(1, std::memory_order_acq_rel); }
  CountWriteOnExit(const CountWriteOnExit&) = delete;
  CountWriteOnExit& operator=(const CountWriteOnExit&) = delete;

 private:
  std::atomic<std::uint64_t>& generation_;
};

}  // namespace skill::storage::internal
