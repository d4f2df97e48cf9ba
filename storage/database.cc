#include "storage/database.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <thread>

#include "storage/backup_file.h"
#include "storage/error.h"
#include "storage/schema.h"
#include "storage/sqlite.h"

namespace skill::storage {
namespace {

using internal::Connection;
using internal::Query;
using internal::Transaction;

std::string PragmaText(Connection& connection, const char* pragma) {
  Query query(connection, pragma);
  return query.Step() ? query.Text(0) : std::string();
}

// PRAGMA integrity_check(N) returns "ok" or up to N messages; the first few go into the error.
void CheckIntegrity(Connection& connection) {
  constexpr int kShown = 5;
  std::vector<std::string> messages;
  try {
    Query query(connection, "PRAGMA integrity_check(20)");
    // A row may hold several messages, one per line, under a "*** in database main ***" heading.
    while (query.Step()) {
      const std::string row = query.Text(0);
      std::size_t begin = 0;
      while (begin <= row.size()) {
        std::size_t end = row.find('\n', begin);
        if (end == std::string::npos) end = row.size();
        const std::string line = row.substr(begin, end - begin);
        if (!line.empty() && line.rfind("*** in database", 0) != 0) messages.push_back(line);
        begin = end + 1;
      }
    }
  } catch (const StorageError& e) {
    // The check can report problems and then fail itself on a page it cannot read: keep both.
    if (e.code() != ErrorCode::kCorrupt) throw;
    messages.push_back(e.what());
  }
  if (messages.size() == 1 && messages[0] == "ok") return;
  std::string text = "'" + connection.path() + "' failed PRAGMA integrity_check (" + std::to_string(messages.size()) +
                     (messages.size() >= 20 ? "+" : "") + (messages.size() == 1 ? " problem): " : " problems): ");
  for (std::size_t i = 0; i < messages.size() && i < kShown; ++i) text += (i > 0 ? "; " : "") + messages[i];
  if (messages.size() > kShown) text += "; ...";
  throw StorageError(ErrorCode::kCorrupt, text);
}

std::string Errno(const std::string& what) { return what + ": " + std::strerror(errno); }

std::string ParentDirectory(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

// Makes a rename or link in `directory` durable.
void SyncDirectory(const std::string& directory) {
  const int fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw StorageError(ErrorCode::kIo, Errno("opening directory '" + directory + "' to sync it"));
  const int rc = ::fsync(fd);
  const int saved = errno;
  ::close(fd);
  if (rc != 0) {
    errno = saved;
    throw StorageError(ErrorCode::kIo, Errno("syncing directory '" + directory + "'"));
  }
}

class BackupHandle {
 public:
  BackupHandle(Connection& destination, Connection& source)
      : destination_(destination), handle_(sqlite3_backup_init(destination.get(), "main", source.get(), "main")) {
    if (handle_ == nullptr) {
      internal::ThrowSqlite(destination.get(), sqlite3_extended_errcode(destination.get()),
                            "starting the backup of '" + source.path() + "' to '" + destination.path() + "'");
    }
  }
  ~BackupHandle() {
    if (handle_ != nullptr) sqlite3_backup_finish(handle_);
  }
  BackupHandle(const BackupHandle&) = delete;
  BackupHandle& operator=(const BackupHandle&) = delete;

  sqlite3_backup* get() const { return handle_; }
  void Finish() {
    const int rc = sqlite3_backup_finish(handle_);
    handle_ = nullptr;
    if (rc != SQLITE_OK) {
      internal::ThrowSqlite(destination_.get(), rc, "finishing the backup to '" + destination_.path() + "'");
    }
  }

 private:
  Connection& destination_;
  sqlite3_backup* handle_;
};

}  // namespace

const char* EngineName(Engine engine) {
  switch (engine) {
    case Engine::kSqlite: return "sqlite";
    case Engine::kPostgres: return "postgres";
  }
  return "unknown";
}

std::unique_ptr<Connection> SqliteDatabase::OpenConnection(bool writer) const {
  auto connection = std::make_unique<Connection>(
      path_, writer ? SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE : SQLITE_OPEN_READWRITE);
  // SQLite quietly opens a write-protected file read-only; the server would only learn at its first write.
  if (sqlite3_db_readonly(connection->get(), "main") == 1) {
    throw StorageError(ErrorCode::kIo, "skill library '" + path_ + "' is read-only (file or directory permissions)");
  }
  sqlite3_busy_timeout(connection->get(), static_cast<int>(options_.busy_timeout.count()));
  // Chromium's hardening: functions in the schema (views, triggers) may not run application-defined code.
  connection->Execute("PRAGMA trusted_schema = OFF");
  if (!writer) connection->Execute("PRAGMA query_only = ON");
  return connection;
}

SqliteDatabase::SqliteDatabase(const std::string& path, const DatabaseOptions& options) : path_(path), options_(options) {
  if (options_.reader_connections < 1) {
    throw StorageError(ErrorCode::kInvalidArgument,
                       "reader_connections must be >= 1, got " + std::to_string(options_.reader_connections));
  }
  writer_ = OpenConnection(/*writer=*/true);
  Connection& w = *writer_;
  // Nothing is written before the header says the file is ours: switching a foreign file to WAL would
  // already change it.
  internal::CheckHeader(w, Migrations());
  CheckIntegrity(w);

  const std::string mode = PragmaText(w, "PRAGMA journal_mode = WAL");
  if (mode != "wal") {
    throw StorageError(ErrorCode::kIo, "'" + path_ + "' could not switch to WAL (journal_mode is '" + mode +
                                           "'): is the file system without shared memory?");
  }
  // synchronous and foreign_keys are per connection; FULL syncs the WAL at every commit, so an acknowledged
  // write survives power loss, not only a crash of the process.
  w.Execute("PRAGMA synchronous = FULL");
  w.Execute("PRAGMA foreign_keys = ON");
  // After a checkpoint, truncate a WAL that grew beyond 64 MiB (a long backup or a burst of writes).
  w.Execute("PRAGMA journal_size_limit = 67108864");
  if (PragmaText(w, "PRAGMA synchronous") != "2" || PragmaText(w, "PRAGMA foreign_keys") != "1") {
    throw StorageError(ErrorCode::kInternal, "'" + path_ + "' did not accept synchronous=FULL and foreign_keys=ON");
  }
  schema_version_ = internal::Migrate(w, Migrations());

  for (int i = 0; i < options_.reader_connections; ++i) {
    readers_.push_back(OpenConnection(/*writer=*/false));
    free_readers_.push_back(readers_.back().get());
  }
}

SqliteDatabase::~SqliteDatabase() {
  // Readers first: the writer, closing last, checkpoints the WAL into the main file and removes it.
  readers_.clear();
  writer_.reset();
}

void SqliteDatabase::Write(const std::function<void(internal::SqlSession&)>& body) {
  std::lock_guard<std::mutex> lock(writer_mutex_);
  Transaction transaction(*writer_, Transaction::Kind::kImmediate);
  body(*writer_);
  transaction.Commit();
}

void SqliteDatabase::Read(const std::function<void(internal::SqlSession&)>& body) const {
  Connection* reader = nullptr;
  {
    std::unique_lock<std::mutex> lock(readers_mutex_);
    reader_returned_.wait(lock, [this] { return !free_readers_.empty(); });
    reader = free_readers_.back();
    free_readers_.pop_back();
  }
  struct Return {
    const SqliteDatabase& db;
    Connection* reader;
    ~Return() {
      {
        std::lock_guard<std::mutex> lock(db.readers_mutex_);
        db.free_readers_.push_back(reader);
      }
      db.reader_returned_.notify_one();
    }
  } give_back{*this, reader};
  Transaction snapshot(*reader, Transaction::Kind::kDeferred);
  body(*reader);
  snapshot.Commit();
}

void SqliteDatabase::Backup(const std::string& destination, const BackupOptions& options) const {
  if (options.pages_per_step < 1) {
    throw StorageError(ErrorCode::kInvalidArgument,
                       "backup pages_per_step must be >= 1, got " + std::to_string(options.pages_per_step));
  }
  const std::string partial = internal::PrepareBackupDestination(destination);

  {
    std::unique_ptr<Connection> source = OpenConnection(/*writer=*/false);
    // The snapshot: while this read transaction is open, no commit of another connection is visible to the
    // source, so the backup never sees a change and never restarts, and WAL lets every writer go on.
    Transaction snapshot(*source, Transaction::Kind::kDeferred);
    Query(*source, "SELECT count(*) FROM sqlite_schema").Run();

    Connection target(partial, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    target.Execute("PRAGMA synchronous = FULL");
    BackupHandle backup(target, *source);
    const auto deadline_step = std::chrono::milliseconds(10);
    auto waited = std::chrono::milliseconds(0);
    for (;;) {
      const int rc = sqlite3_backup_step(backup.get(), options.pages_per_step);
      if (rc == SQLITE_DONE) break;
      if (rc == SQLITE_OK) {
        waited = std::chrono::milliseconds(0);
        if (options.progress) {
          options.progress(sqlite3_backup_remaining(backup.get()), sqlite3_backup_pagecount(backup.get()));
        }
        if (options.pause_between_steps.count() > 0) std::this_thread::sleep_for(options.pause_between_steps);
        continue;
      }
      if ((rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED) {
        // The destination is ours alone and the source is only read, so this is another process's lock.
        if (waited >= options_.busy_timeout) {
          internal::ThrowSqlite(target.get(), rc, "backing up '" + path_ + "' to '" + partial + "'");
        }
        std::this_thread::sleep_for(deadline_step);
        waited += deadline_step;
        continue;
      }
      internal::ThrowSqlite(target.get(), rc, "backing up '" + path_ + "' to '" + partial + "'");
    }
    if (options.progress) options.progress(0, sqlite3_backup_pagecount(backup.get()));
    backup.Finish();  // the target's commit, synced (synchronous=FULL)
    snapshot.Commit();
  }
  internal::PublishBackup(partial, destination);
}

namespace internal {

std::string PrepareBackupDestination(const std::string& destination) {
  struct stat status {};
  if (::stat(destination.c_str(), &status) == 0) {
    throw StorageError(ErrorCode::kAlreadyExists, "backup destination '" + destination + "' already exists");
  }
  const std::string partial = destination + ".partial";
  // A leftover of an interrupted backup is ours to replace.
  ::unlink(partial.c_str());
  ::unlink((partial + "-journal").c_str());
  ::unlink((partial + "-wal").c_str());
  ::unlink((partial + "-shm").c_str());
  return partial;
}

void PublishBackup(const std::string& partial, const std::string& destination) {
  // link() refuses an existing name where rename() would replace it.
  if (::link(partial.c_str(), destination.c_str()) != 0) {
    const ErrorCode code = errno == EEXIST ? ErrorCode::kAlreadyExists : ErrorCode::kIo;
    throw StorageError(code, Errno("naming the backup '" + destination + "'"));
  }
  ::unlink(partial.c_str());
  SyncDirectory(ParentDirectory(destination));
}

}  // namespace internal
}  // namespace skill::storage
