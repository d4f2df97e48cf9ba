// INTERNAL to storage/: RAII over the SQLite C API (connection, cached prepared statement, transaction).
// This is the only header that includes <sqlite3.h>; no public header of storage/ includes it.
//
// A Connection is used by one thread at a time (the Database hands it out under a lock), so it is opened
// with SQLITE_OPEN_NOMUTEX. Statements are prepared once per connection and kept in its cache; a Query is one
// use of a cached statement and resets it (and clears its bindings) when it goes out of scope.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>

#include "storage/error.h"
#include "storage/sql.h"

namespace skill::storage::internal {

/// Maps an SQLite result code to our code: BUSY/LOCKED -> kBusy, CORRUPT/NOTADB -> kCorrupt,
/// IOERR/FULL/CANTOPEN/READONLY/PERM -> kIo, TOOBIG/RANGE/MISMATCH -> kInvalidArgument, constraint
/// UNIQUE/PRIMARYKEY -> kAlreadyExists, other constraints -> kInvalidArgument, the rest -> kInternal.
ErrorCode CodeOfSqliteResult(int rc);

/// Throws StorageError for `rc` with "<what>: <sqlite message> (<extended code name>)".
[[noreturn]] void ThrowSqlite(sqlite3* db, int rc, std::string_view what);

class Connection;

/// A prepared statement owned by a connection's cache; the SQLite side of the engine-neutral SqlCursor.
class Statement final : public SqlCursor {
 public:
  Statement(Connection& connection, std::string sql);
  ~Statement() override;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  sqlite3_stmt* get() const { return stmt_; }
  const std::string& sql() const override { return sql_; }

  void BindInt(int index, std::int64_t value) override;
  void BindReal(int index, double value) override;
  void BindText(int index, std::string_view value) override;
  void BindBlob(int index, std::string_view bytes) override;
  void BindNull(int index) override;
  bool Step() override;
  bool IsNull(int column) const override;
  std::int64_t Int(int column) const override;
  double Real(int column) const override;
  std::string Text(int column) const override;
  std::string_view Blob(int column) const override;
  int changes() const override;
  void Reset() override;

 private:
  void CheckBind(int rc, int index);

  Connection& connection_;
  sqlite3_stmt* stmt_ = nullptr;
  std::string sql_;
};

/// One database connection with its statement cache; the SQLite side of the engine-neutral SqlSession.
class Connection final : public SqlSession {
 public:
  /// Opens `path` with `flags` (SQLITE_OPEN_*; NOMUTEX and EXRESCODE are added). Throws kIo if it cannot.
  Connection(const std::string& path, int flags);
  ~Connection() override;
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  sqlite3* get() const { return db_; }
  const std::string& path() const { return path_; }

  /// Runs one or more statements without results (schema scripts, pragmas whose result is not needed).
  void Execute(const char* sql);

  /// The cached statement for `sql`, prepared on first use.
  Statement& Cached(std::string_view sql);
  SqlCursor& Cursor(std::string_view sql) override { return Cached(sql); }

 private:
  sqlite3* db_ = nullptr;
  std::string path_;
  std::map<std::string, std::unique_ptr<Statement>, std::less<>> cache_;
};

/// One use of a cached statement: bind, step, read columns. Indices: parameters from 1, columns from 0.
/// Text and blob arguments are bound without a copy: they must outlive the Query's last Step().
class Query {
 public:
  Query(Connection& connection, std::string_view sql);
  ~Query();
  Query(const Query&) = delete;
  Query& operator=(const Query&) = delete;

  Query& BindInt(int index, std::int64_t value);
  Query& BindReal(int index, double value);
  Query& BindText(int index, std::string_view value);
  Query& BindBlob(int index, std::string_view bytes);
  Query& BindNull(int index);

  /// Steps once: true when a row is available, false when done. Throws StorageError otherwise.
  bool Step();
  /// Steps to completion of a statement that returns no rows.
  void Run();

  bool IsNull(int column) const;
  std::int64_t Int(int column) const;
  double Real(int column) const;
  std::string Text(int column) const;
  /// Valid until the next Step() or the end of the Query.
  std::string_view Blob(int column) const;

  /// Rows changed by the last Run() on this connection.
  int changes() const;

 private:
  Statement& statement_;
};

/// BEGIN ... COMMIT; the destructor rolls back unless Commit() ran.
class Transaction {
 public:
  enum class Kind { kDeferred, kImmediate };
  Transaction(Connection& connection, Kind kind);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  void Commit();

 private:
  Connection& connection_;
  bool open_ = false;
};

}  // namespace skill::storage::internal
