// Access tokens: the SHA-256 of a token's secret maps to its TokenInfo. The secret itself is never stored,
// so a copy of the library file grants nothing.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "skill/v1/skill.pb.h"

namespace skill::storage {

class Database;

/// The shortest secret accepted, bytes (128 bits).
inline constexpr std::size_t kMinTokenSecretBytes = 16;

/// Thread-safe; every method throws StorageError naming the token by its public id (never by its secret).
class TokenStore {
 public:
  explicit TokenStore(Database& database) : database_(database) {}

  /// Stores `info` durably under SHA-256(`secret`) and returns it as stored (`created_at` set to now unless
  /// given). kAlreadyExists if a token with info.id() or with the same secret exists. Preconditions
  /// (kInvalidArgument otherwise): info.id is a valid name (CheckName); the secret has at least
  /// kMinTokenSecretBytes bytes.
  v1::TokenInfo Add(std::string_view secret, v1::TokenInfo info);

  /// The token whose secret is `secret`, revoked or not (the caller decides), or nothing. Not finding one
  /// is the common answer on the authentication path, so it is not an exception.
  std::optional<v1::TokenInfo> Find(std::string_view secret) const;

  /// The token with public id `id`; kNotFound if there is none.
  v1::TokenInfo Get(const std::string& id) const;

  /// Every token, sorted by id.
  std::vector<v1::TokenInfo> List() const;

  /// Marks token `id` revoked (it stays listed); kNotFound if there is none.
  void Revoke(const std::string& id);

  /// Deletes token `id`; kNotFound if there is none.
  void Delete(const std::string& id);

  /// How many writes (Add, Revoke, Delete) of this store have ended, committed or refused. A cache of Find's
  /// answers read while it had one value is valid while it keeps that value: read it before Find, keep the
  /// answer only if it is unchanged. Writes by another process or another TokenStore are not counted.
  /// On a library other processes write too (Database::shared(): PostgreSQL replicas) a local count proves
  /// nothing, so every call returns a new value: such a cache never answers, and each call asks the database.
  std::uint64_t generation() const;

 private:
  Database& database_;
  mutable std::atomic<std::uint64_t> generation_{0};
};

}  // namespace skill::storage
