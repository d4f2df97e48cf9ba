// The skill library's database engine: one interface (Database: a write transaction, a read snapshot, an online
// backup) and two engines behind it. SqliteDatabase, the embedded default, is one file in the server's data
// directory; OpenPostgres (postgres.cc) is a PostgreSQL database that several server replicas share. The stores
// (demonstration_store.h, ...) are written once against this interface and internal::SqlSession (sql.h).
//
// SQLite: one writer connection behind a mutex (SQLite allows one writer at a time anyway, and one in-process
// queue is fairer than busy-waiting on the file lock) and a fixed pool of reader connections that WAL lets run
// beside the writer, each read in its own snapshot. Every connection is used by one thread at a time; each
// keeps its prepared statements. Several processes may open the same file (SQLite's file locks arbitrate; a
// write lock held elsewhere for longer than busy_timeout is kBusy), but the server is meant to be its only user.
// Durability: WAL with synchronous=FULL, so a write has been fsync'ed to the WAL when Write() returns.
//
// PostgreSQL: see postgres.h for the transactions, retries, timeouts and reconnection.
#pragma once

#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

namespace skill::storage {

namespace internal {
class Connection;
class SqlSession;
}  // namespace internal

struct DatabaseOptions {
  int reader_connections = 4;                       ///< SQLite: size of the read pool; PostgreSQL: pool size - 1; >= 1
  std::chrono::milliseconds busy_timeout{5000};     ///< how long to wait for a lock another process holds
  // PostgreSQL only (SQLite has no server to wait for).
  std::chrono::milliseconds statement_timeout{30000};  ///< a statement running longer is cancelled (kUnavailable)
  int connect_timeout_s = 3;                           ///< libpq connect_timeout (libpq's minimum is 2)
};

/// The engines a library can live on.
enum class Engine { kSqlite, kPostgres };

/// "sqlite" or "postgres".
const char* EngineName(Engine engine);

struct BackupOptions {
  int pages_per_step = 256;                         ///< pages copied per sqlite3_backup_step (4 KiB each)
  std::chrono::milliseconds pause_between_steps{0};  ///< yields the disk to the server between steps
  /// Called after every step with the pages still to copy and the total; may be empty.
  std::function<void(int remaining, int total)> progress;
};

/// A library's database: transactions for the stores, an online backup. Thread-safe. Every method throws
/// StorageError.
class Database {
 public:
  virtual ~Database() = default;

  /// Runs `body` inside one write transaction, serialised with every other write (SQLite) or isolated from them
  /// by row locks, constraints and SqlSession::SerializeOn (PostgreSQL, see postgres.h); rolls back if `body`
  /// throws (and rethrows). When it returns the write is durable. `body` may run more than once (PostgreSQL
  /// retries a deadlock, or a write whose connection was lost before COMMIT): it must derive everything it
  /// hands back from what it reads, and keep no other effect.
  virtual void Write(const std::function<void(internal::SqlSession&)>& body) = 0;

  /// Runs `body` inside one read transaction (one consistent snapshot).
  virtual void Read(const std::function<void(internal::SqlSession&)>& body) const = 0;

  /// Copies the library, as one snapshot, into a new SQLite library file at `destination` (which must not
  /// exist; its directory must): on SQLite with the backup API (see SqliteDatabase::Backup), on PostgreSQL
  /// record by record. The copy is written to "<destination>.partial" and linked to `destination` once
  /// complete. kAlreadyExists if `destination` exists.
  virtual void Backup(const std::string& destination, const BackupOptions& options = {}) const = 0;

  virtual Engine engine() const = 0;
  /// Where the library lives, for messages and logs: the SQLite file's path, or the PostgreSQL host, port,
  /// database and user (never the password).
  virtual const std::string& location() const = 0;
  /// The schema version of the open library (SchemaVersion() once migrated).
  virtual int schema_version() const = 0;
  /// True when other processes write the same library (PostgreSQL: replicas): an answer cached in memory
  /// because this process saw no write since may be stale.
  bool shared() const { return engine() == Engine::kPostgres; }
};

/// The embedded engine: one SQLite file.
class SqliteDatabase final : public Database {
 public:
  /// Opens the library file at `path`, creating it (and nothing else: the directory must exist) if absent.
  /// In this order: refuses a file of another application or of a newer schema (kFailedPrecondition,
  /// naming the application_id or both schema versions) before writing anything; runs PRAGMA
  /// integrity_check and refuses a corrupt file (kCorrupt, with the check's first messages); switches to
  /// WAL, synchronous=FULL, foreign_keys=ON, busy_timeout, extended result codes; applies the migrations
  /// the file lacks; opens the reader pool. Throws StorageError.
  explicit SqliteDatabase(const std::string& path, const DatabaseOptions& options = {});
  ~SqliteDatabase() override;
  SqliteDatabase(const SqliteDatabase&) = delete;
  SqliteDatabase& operator=(const SqliteDatabase&) = delete;

  /// Runs `body` on the writer connection inside BEGIN IMMEDIATE ... COMMIT, serialised with every other
  /// write; rolls back if `body` throws (and rethrows). Runs `body` once.
  void Write(const std::function<void(internal::SqlSession&)>& body) override;

  /// Runs `body` on a pooled reader connection inside one read transaction (one consistent snapshot),
  /// waiting for a free reader if all are busy.
  void Read(const std::function<void(internal::SqlSession&)>& body) const override;

  /// Copies the library to `destination` (which must not exist; its directory must) with the SQLite
  /// backup API, `pages_per_step` pages at a time, while the server keeps reading and writing: the copy is
  /// the snapshot taken when the backup starts (a read transaction held for its duration, so writers are
  /// never blocked and the copy never restarts). The copy is written to "<destination>.partial", then
  /// linked to `destination`, so a crash never leaves a half copy under the final name. Throws
  /// StorageError (kAlreadyExists if `destination` exists). While it runs, checkpoints cannot pass its
  /// snapshot, so the WAL grows by what is written meanwhile (~300 MB/s copy rate here: seconds per GB).
  void Backup(const std::string& destination, const BackupOptions& options = {}) const override;

  Engine engine() const override { return Engine::kSqlite; }
  const std::string& location() const override { return path_; }
  const std::string& path() const { return path_; }
  int schema_version() const override { return schema_version_; }

 private:
  std::unique_ptr<internal::Connection> OpenConnection(bool writer) const;

  std::string path_;
  DatabaseOptions options_;
  int schema_version_ = 0;

  std::mutex writer_mutex_;
  std::unique_ptr<internal::Connection> writer_;

  std::vector<std::unique_ptr<internal::Connection>> readers_;
  mutable std::mutex readers_mutex_;
  mutable std::condition_variable reader_returned_;
  mutable std::vector<internal::Connection*> free_readers_;
};

/// Opens the PostgreSQL library named by `dsn` (a libpq connection string or postgresql:// URI; a password
/// may come from PGPASSWORD or a passfile instead), creating its tables if the database (its current_schema)
/// holds none; see postgres.h for what is checked. Throws StorageError: kUnavailable naming the host, port and
/// database if the server cannot be reached within options.connect_timeout_s, kFailedPrecondition for a
/// database of another application or a newer schema.
std::unique_ptr<Database> OpenPostgres(const std::string& dsn, const DatabaseOptions& options = {});

/// What CopyLibrary copied: the rows of each table, in copy order.
struct CopyReport {
  std::vector<std::pair<std::string, long>> tables;
  long rows = 0;
};

/// `skill-server migrate`: copies every record of `from` into `to` (a SQLite library into PostgreSQL, or either
/// way), ids, versions, pins and timestamps kept, as one snapshot of `from` and one write transaction of `to`;
/// on PostgreSQL the identity sequences are then set past the highest copied id, so that the next upload,
/// calibration or report gets a new id. Then verifies record by record, reading both again: every row of every
/// table equal, column by column (bytes and bit-exact numbers), the same number of rows. `to` must be empty
/// (kFailedPrecondition naming what it holds: a server started on it once has made an operator token) and at
/// the same schema version (kFailedPrecondition). A mismatch in the verification is kCorrupt naming the table
/// and the row. `progress` (may be empty) as in BackupOptions, over rows. Throws StorageError.
CopyReport CopyLibrary(const Database& from, Database& to,
                       const std::function<void(int remaining, int total)>& progress = {});

}  // namespace skill::storage
