#include "storage/schema.h"

#include <cstdio>
#include <sstream>

#include "storage/error.h"
#include "storage/sqlite.h"

namespace skill::storage {
namespace {

// Version 1. Records are their skill.v1 messages serialized; the columns beside them are the keys and what
// listings need without parsing a blob. STRICT tables refuse a value of the wrong type.
//  - Demonstrations keep their metadata as columns (listing reads no blob) and their samples as a Samples
//    blob in the last column, so a listing never touches the blob's overflow pages. AUTOINCREMENT: an id is
//    never reused after a deletion, so a stale id cannot name another demonstration.
//  - Skills and tasks: one head row per name (the last version handed out and the pinned one, NULL = serve
//    the latest) and one row per version; deleting the head cascades to its versions.
//  - Calibrations keep their history: every Put adds a row and the newest row of a name wins.
//  - Execution reports reference their plan; deleting a plan deletes its reports.
//  - Tokens are keyed by the SHA-256 of their secret; the secret itself is never stored.
constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE demonstrations (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  skill TEXT NOT NULL,
  frame INTEGER NOT NULL,
  units TEXT NOT NULL,
  rate_hz REAL NOT NULL,
  source TEXT NOT NULL,
  sample_count INTEGER NOT NULL CHECK (sample_count >= 0),
  created_at TEXT NOT NULL,
  samples BLOB NOT NULL
) STRICT;
CREATE INDEX demonstrations_by_skill ON demonstrations (skill, id);

CREATE TABLE skills (
  name TEXT PRIMARY KEY,
  last_version INTEGER NOT NULL CHECK (last_version >= 0),
  pinned_version INTEGER CHECK (pinned_version IS NULL OR pinned_version BETWEEN 1 AND last_version)
) STRICT;
CREATE TABLE skill_versions (
  name TEXT NOT NULL REFERENCES skills (name) ON DELETE CASCADE,
  version INTEGER NOT NULL CHECK (version >= 1),
  created_at TEXT NOT NULL,
  record BLOB NOT NULL,
  UNIQUE (name, version)
) STRICT;

CREATE TABLE tasks (
  name TEXT PRIMARY KEY,
  last_version INTEGER NOT NULL CHECK (last_version >= 0),
  pinned_version INTEGER CHECK (pinned_version IS NULL OR pinned_version BETWEEN 1 AND last_version)
) STRICT;
CREATE TABLE task_versions (
  name TEXT NOT NULL REFERENCES tasks (name) ON DELETE CASCADE,
  version INTEGER NOT NULL CHECK (version >= 1),
  created_at TEXT NOT NULL,
  record BLOB NOT NULL,
  UNIQUE (name, version)
) STRICT;

CREATE TABLE calibrations (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  created_at TEXT NOT NULL,
  record BLOB NOT NULL
) STRICT;
CREATE INDEX calibrations_by_name ON calibrations (name, id);

CREATE TABLE plans (
  id TEXT PRIMARY KEY,
  task TEXT NOT NULL,
  task_version INTEGER NOT NULL,
  skill TEXT NOT NULL,
  skill_version INTEGER NOT NULL,
  created_at TEXT NOT NULL,
  record BLOB NOT NULL
) STRICT;

CREATE TABLE execution_reports (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  plan_id TEXT NOT NULL REFERENCES plans (id) ON DELETE CASCADE,
  cell TEXT NOT NULL,
  created_at TEXT NOT NULL,
  record BLOB NOT NULL
) STRICT;
CREATE INDEX execution_reports_by_plan ON execution_reports (plan_id, id);

CREATE TABLE tokens (
  digest BLOB PRIMARY KEY CHECK (length(digest) = 32),
  id TEXT NOT NULL UNIQUE,
  created_at TEXT NOT NULL,
  record BLOB NOT NULL
) STRICT;
)sql";

std::string Hex(std::int64_t value) {
  char text[16];
  std::snprintf(text, sizeof text, "0x%08x", static_cast<unsigned>(value));
  return text;
}

std::int64_t PragmaInt(internal::Connection& connection, const char* pragma) {
  internal::Query query(connection, pragma);
  if (!query.Step()) {
    throw StorageError(ErrorCode::kInternal, std::string(pragma) + " returned no row on '" + connection.path() + "'");
  }
  return query.Int(0);
}

// Version 2 (issue 15): a demonstration's content hash, so that the same recording uploaded twice is
// recognised, and the up direction of its frame as uploaded (0, 0, 0: unset, +z). Rows stored before keep an
// empty hash (never matched) and an unset up.
constexpr const char* kSchemaV2 = R"sql(
ALTER TABLE demonstrations ADD COLUMN content_sha256 TEXT NOT NULL DEFAULT '';
ALTER TABLE demonstrations ADD COLUMN up_x REAL NOT NULL DEFAULT 0;
ALTER TABLE demonstrations ADD COLUMN up_y REAL NOT NULL DEFAULT 0;
ALTER TABLE demonstrations ADD COLUMN up_z REAL NOT NULL DEFAULT 0;
CREATE INDEX demonstrations_by_content ON demonstrations (skill, content_sha256);
)sql";

}  // namespace

const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> migrations = {
      {1, "demonstrations, versioned skills and tasks, calibrations, plans, execution reports, tokens", kSchemaV1},
      {2, "demonstration content hash and up direction", kSchemaV2},
  };
  return migrations;
}

int SchemaVersion() { return Migrations().back().to_version; }

namespace internal {

int CheckHeader(Connection& connection, const std::vector<Migration>& migrations) {
  const std::string& path = connection.path();
  std::int64_t application_id = 0;
  std::int64_t user_version = 0;
  std::int64_t schema_objects = 0;
  try {
    application_id = PragmaInt(connection, "PRAGMA application_id");
    user_version = PragmaInt(connection, "PRAGMA user_version");
    schema_objects = PragmaInt(connection, "SELECT count(*) FROM sqlite_schema");
  } catch (const StorageError& e) {
    if (e.code() == ErrorCode::kCorrupt) {
      throw StorageError(ErrorCode::kCorrupt, "'" + path + "' is not a skill library: " + e.what());
    }
    throw;
  }
  if (application_id != kApplicationId && (application_id != 0 || user_version != 0 || schema_objects != 0)) {
    std::ostringstream message;
    message << "'" << path << "' is not a skill library: it belongs to another application (application_id "
            << Hex(application_id) << ", user_version " << user_version << ", " << schema_objects
            << " schema objects; a skill library has application_id " << Hex(kApplicationId) << ")";
    throw StorageError(ErrorCode::kFailedPrecondition, message.str());
  }
  const int newest = migrations.empty() ? 0 : migrations.back().to_version;
  if (user_version > newest) {
    std::ostringstream message;
    message << "'" << path << "' has schema version " << user_version << ", newer than this build's schema version "
            << newest << ": open it with the newer skill server that wrote it";
    throw StorageError(ErrorCode::kFailedPrecondition, message.str());
  }
  if (user_version < 0) {
    throw StorageError(ErrorCode::kCorrupt, "'" + path + "' has a negative schema version " +
                                                std::to_string(user_version));
  }
  return static_cast<int>(user_version);
}

int Migrate(Connection& connection, const std::vector<Migration>& migrations) {
  int version = static_cast<int>(PragmaInt(connection, "PRAGMA user_version"));
  for (const Migration& step : migrations) {
    if (step.to_version <= version) continue;
    Transaction transaction(connection, Transaction::Kind::kImmediate);
    // Re-read under the write lock: another process may have applied this step since we looked.
    version = CheckHeader(connection, migrations);
    if (step.to_version <= version) continue;
    if (step.to_version != version + 1) {
      throw StorageError(ErrorCode::kInternal, "migration to schema version " + std::to_string(step.to_version) +
                                                   " cannot follow version " + std::to_string(version));
    }
    try {
      connection.Execute(step.sql);
    } catch (const StorageError& e) {
      throw StorageError(e.code(), "migrating '" + connection.path() + "' to schema version " +
                                       std::to_string(step.to_version) + " (" + step.description + "): " + e.what());
    }
    // PRAGMA takes no parameters; the values are integers of our own.
    connection.Execute(("PRAGMA user_version = " + std::to_string(step.to_version)).c_str());
    if (version == 0) connection.Execute(("PRAGMA application_id = " + std::to_string(kApplicationId)).c_str());
    transaction.Commit();
    version = step.to_version;
  }
  return version;
}

}  // namespace internal
}  // namespace skill::storage
