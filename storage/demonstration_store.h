// Demonstrations: the hand trajectories learning starts from, kept by id and listed by skill.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "skill/v1/skill.pb.h"

namespace skill::storage {

class Database;

/// Thread-safe; every method throws StorageError (the message names the demonstration).
class DemonstrationStore {
 public:
  explicit DemonstrationStore(Database& database) : database_(database) {}

  /// Stores one demonstration durably and returns its info as stored: `id` assigned here (never reused,
  /// even after a deletion), `samples` set to the sample count, `created_at` set to now unless given.
  /// Preconditions (kInvalidArgument otherwise): info.skill is a valid name (see CheckName); t, x, y, z
  /// have the same length, at most kMaxSamples; rate_hz is finite and >= 0; the record is within
  /// kMaxRecordBytes. The samples blob is stored byte for byte as `samples` serializes.
  v1::DemonstrationInfo Add(const v1::DemonstrationInfo& info, const v1::Samples& samples);

  /// Add, unless `skill` already holds a demonstration with the same content (ContentHash): then that one's
  /// info, with `duplicate` set, and nothing is stored. Check and insert are one write transaction, so two
  /// identical uploads at once store one demonstration. The stored info carries `content_sha256`.
  v1::DemonstrationInfo AddUnlessDuplicate(const v1::DemonstrationInfo& info, const v1::Samples& samples);

  /// The SHA-256 (hex) identifying a demonstration's content: its frame and its samples as stored.
  static std::string ContentHash(v1::Frame frame, const std::string& samples_blob);

  /// The demonstration with its samples; kNotFound if there is none with `id`.
  v1::Demonstration Get(std::uint64_t id) const;

  /// The infos (no samples) of `skill`'s demonstrations by increasing id; every skill's when `skill` is "".
  std::vector<v1::DemonstrationInfo> List(const std::string& skill) const;

  /// `skill`'s demonstrations with their samples, by increasing id (what learning needs), in one snapshot.
  std::vector<v1::Demonstration> GetAll(const std::string& skill) const;

  /// Deletes the demonstrations with `ids` (duplicates count once), all or none: kNotFound naming the
  /// smallest id that does not exist.
  void Delete(const std::vector<std::uint64_t>& ids);

 private:
  v1::DemonstrationInfo Insert(const v1::DemonstrationInfo& info, const v1::Samples& samples, bool unless_duplicate);

  Database& database_;
};

}  // namespace skill::storage
