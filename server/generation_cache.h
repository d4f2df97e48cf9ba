// A small in-memory cache of a store's answers that lives exactly as long as the store is not written, for the
// lookups every call makes (the caller of a token, the version serving a name).
#pragma once

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

namespace skill::server {

/// Answers read from one store of the library, kept in memory while that store's write generation (storage's
/// TokenStore::generation(), VersionedStore::generation()) is unchanged: every write of the store, through any
/// call, drops them all. A reader reads the generation before it queries the store and keeps the answer under that
/// generation, so an answer read before a write that ended meanwhile is never kept for calls made after it.
/// Thread-safe. Holds at most kMaxEntries answers (then starts again empty).
template <typename Value>
class GenerationCache {
 public:
  static constexpr std::size_t kMaxEntries = 4096;

  /// The answer kept under `key` for the store's current `generation`, or nothing.
  std::optional<Value> Find(const std::string& key, std::uint64_t generation) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (generation != generation_) return std::nullopt;
    const auto it = entries_.find(key);
    if (it == entries_.end()) return std::nullopt;
    return it->second;
  }

  /// Keeps `value`, read from the store after it was at `generation`, under `key`; an answer of an older
  /// generation than the newest seen is dropped.
  void Put(const std::string& key, std::uint64_t generation, Value value) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (generation < generation_) return;
    if (generation > generation_ || entries_.size() >= kMaxEntries) {
      entries_.clear();
      generation_ = generation;
    }
    entries_[key] = std::move(value);
  }

 private:
  std::mutex mutex_;
  std::uint64_t generation_ = 0;
  std::unordered_map<std::string, Value> entries_;
};

}  // namespace skill::server
