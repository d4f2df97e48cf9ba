// `skill-server restore --backup FILE --data-dir DIR [--force]`: puts a backup (skillctl backup, or the Backup call)
// back as the data directory's library, offline. The backup is copied next to the library, opened and checked
// there (SQLite's integrity check, the schema version, its records counted) and only then renamed into place, so a
// bad backup leaves the directory as it was. Refused while a skill-server runs on DIR (every server holds a shared
// lock on DIR/skill-server.lock; restore takes it exclusively), and over an existing library unless --force (which
// keeps the old library beside it as skill_library.sqlite3.before-restore-TIME).
#pragma once

#include <string>

#include <CLI/CLI.hpp>

namespace skill::server {

struct RestoreOptions {
  std::string backup;
  bool force = false;
};

/// Adds the `restore` subcommand to skill-server's app (its --data-dir is the app's own).
CLI::App* AddRestoreCommand(CLI::App& app, RestoreOptions& options);

/// Runs the restore into `data_dir`; prints what was restored (stdout) or why not (stderr, "skill-server: error:
/// ..."). Returns the exit status: 0, 1 (the backup is not a usable library, or an I/O error), 2 (refused: no such
/// file, a running server, an existing library without --force).
int RunRestore(const RestoreOptions& options, const std::string& data_dir);

/// The data directory's lock file, DIR/skill-server.lock.
std::string LockPathIn(const std::string& data_dir);

/// Takes the shared lock a running server holds on `data_dir` (kept until the process ends; several servers may
/// share a directory). Throws ConfigError if a restore holds it exclusively.
void HoldDataDirLock(const std::string& data_dir);

}  // namespace skill::server
