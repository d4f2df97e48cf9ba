// The skill server's durable skill library: demonstrations, versioned skills and tasks, calibrations, plans,
// execution reports and access tokens, each record stored as its skill.v1 message, on one of two engines: one
// SQLite file in the server's data directory (the default), or a PostgreSQL database shared by replicas. See
// database.h for the threading and durability model and schema.cc for the tables.
//
//   storage::SkillLibrary library(storage::SkillLibrary::PathIn(data_dir));
//   const v1::DemonstrationInfo info = library.demonstrations().Add(header, samples);
//   const v1::Skill skill = library.skills().Get("peg");  // the pinned version, else the latest
#pragma once

#include <memory>
#include <string>

#include "storage/calibration_store.h"
#include "storage/database.h"
#include "storage/demonstration_store.h"
#include "storage/error.h"
#include "storage/plan_store.h"
#include "storage/token_store.h"
#include "storage/versioned_store.h"

namespace skill::storage {

/// Opens the library and hands out its typed stores. Thread-safe; not copyable or movable (hold it in a
/// std::unique_ptr or as a member). Every method throws StorageError.
class SkillLibrary {
 public:
  /// The library's file name inside the server's data directory.
  static constexpr const char* kFileName = "skill_library.sqlite3";

  /// `data_directory`/kFileName.
  static std::string PathIn(const std::string& data_directory);

  /// Opens (creating if absent) the SQLite library at `path`; see SqliteDatabase for what is checked.
  explicit SkillLibrary(const std::string& path, const DatabaseOptions& options = {});
  /// The library on an open database of either engine (OpenPostgres, or a SqliteDatabase).
  explicit SkillLibrary(std::unique_ptr<Database> database);

  DemonstrationStore& demonstrations() { return demonstrations_; }
  const DemonstrationStore& demonstrations() const { return demonstrations_; }
  SkillStore& skills() { return skills_; }
  const SkillStore& skills() const { return skills_; }
  TaskStore& tasks() { return tasks_; }
  const TaskStore& tasks() const { return tasks_; }
  CalibrationStore& calibrations() { return calibrations_; }
  const CalibrationStore& calibrations() const { return calibrations_; }
  PlanStore& plans() { return plans_; }
  const PlanStore& plans() const { return plans_; }
  ExecutionStore& executions() { return executions_; }
  const ExecutionStore& executions() const { return executions_; }
  TokenStore& tokens() { return tokens_; }
  const TokenStore& tokens() const { return tokens_; }

  /// Online backup to `destination`; see Database::Backup.
  void Backup(const std::string& destination, const BackupOptions& options = {}) const {
    database_->Backup(destination, options);
  }

  /// The SQLite file's path, or the PostgreSQL database's description (Database::location).
  const std::string& path() const { return database_->location(); }
  int schema_version() const { return database_->schema_version(); }
  Engine engine() const { return database_->engine(); }
  const Database& database() const { return *database_; }

 private:
  std::unique_ptr<Database> database_;
  DemonstrationStore demonstrations_{*database_};
  SkillStore skills_{*database_};
  TaskStore tasks_{*database_};
  CalibrationStore calibrations_{*database_};
  PlanStore plans_{*database_};
  ExecutionStore executions_{*database_};
  TokenStore tokens_{*database_};
};

}  // namespace skill::storage
