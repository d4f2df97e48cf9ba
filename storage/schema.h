// The skill library's format: the application id that marks a library as ours, the schema version, and the
// migrations that bring an older library up to it, one step per transaction. The same versions on both engines:
// each step has its SQLite script (PRAGMA user_version) and its PostgreSQL script (skill_library_header).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace skill::storage {

/// PRAGMA application_id of every skill library: "SKLB" in ASCII.
inline constexpr std::int32_t kApplicationId = 0x534B4C42;

/// One schema step: applied to a file at user_version to_version - 1, it leaves it at to_version.
struct Migration {
  int to_version;
  const char* description;
  const char* sql;  ///< one or more statements (SQLite)
  const char* postgres_sql = nullptr;  ///< the same step on PostgreSQL (postgres.cc); nullptr: SQLite only
};

/// The migrations of this build, in order; the last one's to_version is the schema version.
const std::vector<Migration>& Migrations();

/// The schema version this build writes (and the newest it opens).
int SchemaVersion();

namespace internal {
class Connection;

/// Refuses a file that is not a skill library or is newer than `migrations` know: throws
/// StorageError(kFailedPrecondition) naming the file and, for a foreign file, its application_id, for a newer
/// one both schema versions; kCorrupt if the file is not an SQLite database at all. Writes nothing.
/// Returns the file's user_version.
int CheckHeader(Connection& connection, const std::vector<Migration>& migrations);

/// Applies every step of `migrations` beyond the file's user_version, each in its own BEGIN IMMEDIATE
/// transaction that also sets user_version (and, on the first step, application_id), so a crash leaves the
/// file at a step boundary. A step another process applied meanwhile is skipped. Returns the final version.
int Migrate(Connection& connection, const std::vector<Migration>& migrations);
}  // namespace internal

}  // namespace skill::storage
