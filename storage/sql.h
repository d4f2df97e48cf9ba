// INTERNAL to storage/: the engine-neutral SQL seam the stores are written against. An engine (SQLite in
// sqlite.h, PostgreSQL in postgres.h) implements SqlSession and SqlCursor; the stores only see these, so one
// store's logic (validation, versioning, error messages) serves both engines.
//
// The SQL the stores pass is the common subset of both dialects: parameters written ?1, ?2, ... (PostgreSQL's
// session rewrites them to $1, $2, ...), INSERT ... RETURNING for generated ids, ON CONFLICT DO NOTHING,
// coalesce, count(*). Values are always bound, never spliced into the text.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace skill::storage::internal {

/// One prepared statement of a session, used by one SqlQuery at a time. Parameters from 1, columns from 0.
/// Text and blob arguments are bound without a copy: they must outlive the statement's last Step().
class SqlCursor {
 public:
  virtual ~SqlCursor() = default;
  virtual void BindInt(int index, std::int64_t value) = 0;
  virtual void BindReal(int index, double value) = 0;
  virtual void BindText(int index, std::string_view value) = 0;
  virtual void BindBlob(int index, std::string_view bytes) = 0;
  virtual void BindNull(int index) = 0;
  /// Runs the statement on the first call (after the binds); true while a row is available.
  virtual bool Step() = 0;
  virtual bool IsNull(int column) const = 0;
  virtual std::int64_t Int(int column) const = 0;
  virtual double Real(int column) const = 0;
  virtual std::string Text(int column) const = 0;
  /// Valid until the next Step() or the end of the use.
  virtual std::string_view Blob(int column) const = 0;
  /// Rows changed by the statement once it ran.
  virtual int changes() const = 0;
  /// Ends one use: results dropped, bindings cleared, ready for the next SqlQuery.
  virtual void Reset() = 0;
  virtual const std::string& sql() const = 0;

  bool in_use = false;  ///< set by the SqlQuery using it, so two interleaved uses are caught
};

/// One connection of an engine, used by one thread at a time, inside the transaction its Database opened.
class SqlSession {
 public:
  virtual ~SqlSession() = default;
  /// The session's prepared statement for `sql` (prepared on first use, then kept).
  virtual SqlCursor& Cursor(std::string_view sql) = 0;
  /// Inside a write: from here to the end of the transaction, other writes that call it with the same `key` wait
  /// for this one (a check-then-insert that no constraint can guard). SQLite: a no-op, every write is serialised.
  /// PostgreSQL: a transaction-level advisory lock on the key's hash; statements after it see what the write
  /// that held it committed.
  virtual void SerializeOn(std::string_view key) { (void)key; }
};

/// One use of a session's statement: bind, step, read columns; resets the statement when it goes out of scope.
class SqlQuery {
 public:
  SqlQuery(SqlSession& session, std::string_view sql);
  ~SqlQuery();
  SqlQuery(const SqlQuery&) = delete;
  SqlQuery& operator=(const SqlQuery&) = delete;

  SqlQuery& BindInt(int index, std::int64_t value) { cursor_.BindInt(index, value); return *this; }
  SqlQuery& BindReal(int index, double value) { cursor_.BindReal(index, value); return *this; }
  SqlQuery& BindText(int index, std::string_view value) { cursor_.BindText(index, value); return *this; }
  SqlQuery& BindBlob(int index, std::string_view bytes) { cursor_.BindBlob(index, bytes); return *this; }
  SqlQuery& BindNull(int index) { cursor_.BindNull(index); return *this; }

  /// Steps once: true when a row is available, false when done. Throws StorageError otherwise.
  bool Step() { return cursor_.Step(); }
  /// Steps to completion.
  void Run() {
    while (Step()) {
    }
  }

  bool IsNull(int column) const { return cursor_.IsNull(column); }
  std::int64_t Int(int column) const { return cursor_.Int(column); }
  double Real(int column) const { return cursor_.Real(column); }
  std::string Text(int column) const { return cursor_.Text(column); }
  std::string_view Blob(int column) const { return cursor_.Blob(column); }
  int changes() const { return cursor_.changes(); }

 private:
  SqlCursor& cursor_;
};

}  // namespace skill::storage::internal
