// Skills and tasks: named records with versions. Relearning adds a version; Get serves the pinned version if
// one is pinned, else the latest. Deleting a name deletes all its versions.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "skill/v1/skill.pb.h"

namespace skill::storage {

class Database;

/// One row of a listing: a name and its versions at a glance.
struct VersionSummary {
  std::string name;
  std::uint32_t latest_version = 0;
  std::uint32_t pinned_version = 0;  ///< 0 when none is pinned (the latest serves)
  std::uint32_t version_count = 0;
  std::string latest_created_at;     ///< created_at of the latest version
};

/// One version of a name.
struct VersionInfo {
  std::uint32_t version = 0;
  std::string created_at;
};

/// A versioned store of `Record` (v1::Skill or v1::Task: messages with name, version and created_at).
/// Thread-safe; every method throws StorageError naming the record ("skill 'peg' version 7 not found").
///
/// Versions of a name are 1, 2, 3, ... in the order they were added. They are never reused, not even after
/// Delete(name): a new record of that name goes on from the deleted name's last version (schema v3), so a
/// stored plan's "version 3" never comes to mean another model.
template <typename Record>
class VersionedStore {
 public:
  explicit VersionedStore(Database& database) : database_(database) {}

  /// Stores `record` durably as the next version of record.name() (1 for a new name) and returns it as
  /// stored: `version` assigned here (whatever the caller set), `created_at` set to now unless given.
  /// Preconditions (kInvalidArgument otherwise): the name is valid (CheckName); the record serializes
  /// within kMaxRecordBytes. The blob is the record's serialization, byte for byte.
  Record Add(Record record);

  /// Version `version` of `name`; with version 0 the pinned version, or the latest if none is pinned.
  /// kNotFound if the name or that version does not exist.
  Record Get(const std::string& name, std::uint32_t version = 0) const;

  /// The version Get(name, version) would serve and its created_at, without reading or parsing the record
  /// (cheap: for callers that cache decoded records by name, version and created_at). With version 0 the
  /// pinned version, or the latest if none is pinned. kNotFound exactly when Get would throw it.
  VersionInfo Resolve(const std::string& name, std::uint32_t version = 0) const;

  /// Every name, sorted.
  std::vector<VersionSummary> List() const;

  /// The versions of `name`, oldest first; kNotFound if the name does not exist.
  std::vector<VersionInfo> Versions(const std::string& name) const;

  /// Serves `version` (>= 1, kInvalidArgument for 0: use Unpin) of `name` from now on; kNotFound if the name
  /// or the version does not exist.
  void Pin(const std::string& name, std::uint32_t version);

  /// Serves the latest version of `name` again; kNotFound if the name does not exist.
  void Unpin(const std::string& name);

  /// Deletes `name` with all its versions; kNotFound if it does not exist.
  void Delete(const std::string& name);

  /// How many writes (Add, Pin, Unpin, Delete) of this store have ended, committed or refused. A cache of
  /// Resolve's or Get's answers read while it had one value is valid while it keeps that value: read it before
  /// the query, keep the answer only if it is unchanged. Writes by another process or another store object on
  /// the same file are not counted.
  /// On a library other processes write too (Database::shared(): PostgreSQL replicas) a local count proves
  /// nothing, so every call returns a new value: such a cache never answers, and each call asks the database.
  std::uint64_t generation() const;

 private:
  Database& database_;
  mutable std::atomic<std::uint64_t> generation_{0};
};

using SkillStore = VersionedStore<v1::Skill>;
using TaskStore = VersionedStore<v1::Task>;

extern template class VersionedStore<v1::Skill>;
extern template class VersionedStore<v1::Task>;

}  // namespace skill::storage
