// INTERNAL to storage/: the PostgreSQL engine on libpq. This is the only header that includes <libpq-fe.h>; no
// public header of storage/ includes it (OpenPostgres in database.h is the way in).
//
// Sessions: a pool of DatabaseOptions::reader_connections + 1 connections, each used by one thread at a time,
// connected on first use and again after a loss. Each keeps its prepared statements (PQprepare once, then
// PQsendQueryPrepared with every parameter bound in binary, results in binary, one row at a time).
//
// Transactions: a write is BEGIN (READ COMMITTED) ... COMMIT, so that writers of one row queue on its row lock
// instead of failing: two replicas relearning one skill at once both succeed with versions n+1 and n+2 (the head
// row's UPDATE ... SET last_version = last_version + 1 RETURNING waits for the other's commit and then counts
// from its value; the UNIQUE (name, version) constraint is the backstop). Every other check-then-write of the
// stores is backed by a constraint (a plan id, a token id or secret: PRIMARY KEY / UNIQUE -> kAlreadyExists; a
// report's plan: FOREIGN KEY; a pin: CHECK), and the one no constraint can guard (an upload whose content is
// already stored) takes an advisory lock on its key first (SqlSession::SerializeOn). A deadlock or serialization
// failure (SQLSTATE 40P01, 40001) is retried, up to 8 times with a short random pause. A read is BEGIN ISOLATION
// LEVEL REPEATABLE READ READ ONLY: one snapshot. A read costs one round trip for a one-query body: its BEGIN goes
// in one libpq pipeline with the first query, and its COMMIT is sent without waiting (read at the next use).
//
// Failures: a lost connection is kUnavailable at once (never a hang: connect_timeout, TCP keepalives and
// tcp_user_timeout on the socket, statement_timeout and lock_timeout on the server, and the client waits at most
// statement_timeout + 2 s for each answer, so a frozen server is given up too); the broken connection is
// dropped and the next call connects again, so a replica recovers by itself when the database is back. A pooled
// connection found dead when its transaction begins is replaced and the call goes on; a write whose connection
// was lost before COMMIT was sent is retried once on a new connection (the server rolled it back); a loss during
// COMMIT is kUnavailable saying that the outcome is unknown.
//
// Schema: the table skill_library_header (application_id, schema_version) in the connection's current_schema
// stands for SQLite's application_id and user_version; migrations are the same versions as SQLite's
// (schema.cc), each step one transaction under an advisory lock, so replicas starting at once apply it once.
#pragma once

#include <libpq-fe.h>

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "storage/database.h"
#include "storage/error.h"
#include "storage/schema.h"
#include "storage/sql.h"

namespace skill::storage::internal {

/// Maps a SQLSTATE to our code: 23505 -> kAlreadyExists, other 23 (integrity) and 22 (data) -> kInvalidArgument,
/// 40001/40P01/55P03 -> kBusy, 08 (connection), 57 (operator intervention, statement timeout) and 53300 -> kUnavailable,
/// 53 and 58 -> kIo, XX001/XX002 -> kCorrupt, the rest -> kInternal.
ErrorCode CodeOfSqlState(std::string_view sqlstate);

/// `sql` with the stores' parameters ?1 .. ?N rewritten as $1 .. $N (outside quoted literals and identifiers);
/// `parameters` gets the highest N.
std::string ToPostgresParameters(std::string_view sql, int* parameters);

class PgSession;

/// One prepared statement of a session.
class PgStatement final : public SqlCursor {
 public:
  PgStatement(PgSession& session, std::string sql, std::string name);
  ~PgStatement() override;
  PgStatement(const PgStatement&) = delete;
  PgStatement& operator=(const PgStatement&) = delete;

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
  int changes() const override { return changes_; }
  void Reset() override;
  const std::string& sql() const override { return sql_; }

 private:
  Oid ParameterType(int index) const;
  void SetBytes(int index, std::string_view bytes);
  void SetOwned(int index, std::string bytes);
  void CheckColumn(int column) const;
  void Drain();
  void FinishPipeline();

  PgSession& session_;
  std::string sql_;
  std::string name_;
  std::vector<Oid> parameter_types_;
  std::vector<std::string> owned_;  // encodings of bound numbers
  std::vector<const char*> values_;
  std::vector<int> lengths_;
  std::vector<int> formats_;
  bool started_ = false;
  bool done_ = false;
  bool pipelined_ = false;  // sent in one pipeline after the transaction's BEGIN (PgSession::BeginWithFirstStatement)
  PGresult* row_ = nullptr;
  int changes_ = 0;
};

/// The connection parameters of a database: libpq keywords and values, the defaults (timeouts, keepalives)
/// first and the caller's connection string last, so that what the caller says wins.
struct PgTarget {
  std::vector<std::string> keywords;
  std::vector<std::string> values;
  std::string location;  ///< "host=... port=... dbname=... user=..." without the password
  DatabaseOptions options;
};

/// Parses `dsn` (kInvalidArgument naming libpq's complaint, never the dsn itself: it may hold a password).
PgTarget ParseTarget(const std::string& dsn, const DatabaseOptions& options);

/// One connection with its statement cache.
class PgSession final : public SqlSession {
 public:
  /// Connects and sets the session's timeouts; throws kUnavailable if the server cannot be reached.
  explicit PgSession(const PgTarget& target);
  ~PgSession() override;
  PgSession(const PgSession&) = delete;
  PgSession& operator=(const PgSession&) = delete;

  SqlCursor& Cursor(std::string_view sql) override;
  void SerializeOn(std::string_view key) override;

  /// Runs one or more statements without parameters (transaction control, schema scripts), after a pending
  /// BEGIN. Throws StorageError.
  void Execute(const char* sql);
  /// ROLLBACK, ignoring its failure (the connection may be gone); nothing if the transaction never began.
  void RollbackQuietly();

  /// Round trips of a read (issue 20): its BEGIN is not sent on its own but in one pipeline with the first
  /// statement (PgStatement::Step), so BEGIN and the query cost one round trip; `begin_sql` must stay valid.
  void BeginWithFirstStatement(const char* begin_sql) { pending_begin_ = begin_sql; }
  /// The pending BEGIN, taken (nullptr if none).
  const char* TakePendingBegin() {
    const char* b = pending_begin_;
    pending_begin_ = nullptr;
    return b;
  }
  bool begin_pending() const { return pending_begin_ != nullptr; }
  /// Sends COMMIT without waiting for its answer (a read-only transaction's: nothing to lose); the server ends the
  /// transaction at once, and the next lease of the session reads the answer (CollectPending).
  void CommitLater();
  /// Reads the answer of a CommitLater, if any; drops the connection if it is not a success. Never throws.
  void CollectPending();
  /// Rows a statement handed out since the transaction began: a read that met a lost connection before its first
  /// row can run again on a new connection.
  long rows_delivered = 0;

  /// True once the connection is lost: the session must be replaced.
  bool broken() const { return conn_ == nullptr || PQstatus(conn_) != CONNECTION_OK; }
  /// The SQLSTATE of the last failure ("" if it had none: a lost connection).
  const std::string& last_sqlstate() const { return last_sqlstate_; }
  const std::string& location() const { return location_; }
  PGconn* get() const { return conn_; }

  /// The next result of the command in flight (PQgetResult), waiting for the server at most answer_timeout
  /// (statement_timeout + 2 s) for it: a server that is frozen, or a network that drops everything, does not
  /// hang the call. On a timeout the connection is dropped (broken() from then on), `*timed_out` is set and
  /// null returned. Never throws.
  PGresult* NextResult(bool* timed_out);
  /// The final result of the command in flight, the others cleared (null if the connection is gone). Throws
  /// kUnavailable on a timeout, naming `what`.
  PGresult* LastResult(std::string_view what);
  /// Drops the connection (after a timeout: its state is unknown).
  void Abandon();

  /// Throws StorageError for the failed `result` (may be null) of `what`: the code from its SQLSTATE, or
  /// kUnavailable if the connection is gone; the message names `what`, the server's message and the SQLSTATE.
  [[noreturn]] void Throw(const PGresult* result, std::string_view what);

 private:
  PGconn* conn_ = nullptr;
  std::chrono::milliseconds answer_timeout_{35000};
  std::string location_;
  std::string last_sqlstate_;
  const char* pending_begin_ = nullptr;
  bool commit_pending_ = false;
  int next_statement_ = 0;
  std::map<std::string, std::unique_ptr<PgStatement>, std::less<>> cache_;
};

/// The PostgreSQL engine (see the top of this file).
class PostgresDatabase final : public Database {
 public:
  PostgresDatabase(const std::string& dsn, const DatabaseOptions& options);
  ~PostgresDatabase() override;

  void Write(const std::function<void(SqlSession&)>& body) override;
  void Read(const std::function<void(SqlSession&)>& body) const override;
  /// Reads every table in one REPEATABLE READ snapshot into a new SQLite library at `destination`.
  void Backup(const std::string& destination, const BackupOptions& options = {}) const override;
  Engine engine() const override { return Engine::kPostgres; }
  const std::string& location() const override { return target_.location; }
  int schema_version() const override { return schema_version_; }

 private:
  class Lease;
  void Run(bool write, const std::function<void(SqlSession&)>& body) const;

  PgTarget target_;
  int schema_version_ = 0;
  mutable std::mutex mutex_;
  mutable std::condition_variable returned_;
  mutable std::vector<std::unique_ptr<PgSession>> slots_;  // null: not connected (yet, or since a loss)
  mutable std::vector<int> free_;
};

/// The PostgreSQL header check and migrations (schema.h's CheckHeader and Migrate for this engine): refuses a
/// schema holding tables of another application or a newer schema version (kFailedPrecondition); applies the
/// steps beyond the stored version, each in one transaction under pg_advisory_xact_lock. Returns the version.
int MigratePostgres(PgSession& session, const std::vector<Migration>& migrations);

}  // namespace skill::storage::internal
