#include "storage/sqlite.h"

#include <sstream>

namespace skill::storage::internal {

ErrorCode CodeOfSqliteResult(int rc) {
  switch (rc & 0xff) {
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return ErrorCode::kBusy;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return ErrorCode::kCorrupt;
    case SQLITE_IOERR:
    case SQLITE_FULL:
    case SQLITE_CANTOPEN:
    case SQLITE_READONLY:
    case SQLITE_PERM:
    case SQLITE_NOLFS:
    case SQLITE_PROTOCOL:
      return ErrorCode::kIo;
    case SQLITE_TOOBIG:
    case SQLITE_RANGE:
    case SQLITE_MISMATCH:
      return ErrorCode::kInvalidArgument;
    case SQLITE_CONSTRAINT:
      if (rc == SQLITE_CONSTRAINT_UNIQUE || rc == SQLITE_CONSTRAINT_PRIMARYKEY) return ErrorCode::kAlreadyExists;
      return ErrorCode::kInvalidArgument;
    default:
      return ErrorCode::kInternal;
  }
}

void ThrowSqlite(sqlite3* db, int rc, std::string_view what) {
  std::ostringstream message;
  message << what << ": ";
  // sqlite3_errmsg describes the most recent failure of `db`, which is `rc` when the caller passes it at once.
  if (db != nullptr && sqlite3_extended_errcode(db) == rc) {
    message << sqlite3_errmsg(db);
  } else {
    message << sqlite3_errstr(rc);
  }
  message << " (SQLite code " << rc << ")";
  throw StorageError(CodeOfSqliteResult(rc), message.str());
}

// ---------------------------------------------------------------------------------------------------------

Statement::Statement(Connection& connection, std::string sql) : connection_(connection), sql_(std::move(sql)) {
  const char* tail = nullptr;
  const int rc = sqlite3_prepare_v3(connection.get(), sql_.c_str(), static_cast<int>(sql_.size() + 1),
                                    SQLITE_PREPARE_PERSISTENT, &stmt_, &tail);
  if (rc != SQLITE_OK) ThrowSqlite(connection.get(), rc, "preparing \"" + sql_ + "\"");
  if (tail != nullptr && *tail != '\0') {
    sqlite3_finalize(stmt_);
    throw StorageError(ErrorCode::kInternal, "cached statement holds more than one statement: \"" + sql_ + "\"");
  }
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

// ---------------------------------------------------------------------------------------------------------

Connection::Connection(const std::string& path, int flags) : path_(path) {
  const int rc =
      sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE, nullptr);
  if (rc != SQLITE_OK) {
    std::string message = "cannot open skill library '" + path + "': " +
                          (db_ != nullptr ? sqlite3_errmsg(db_) : sqlite3_errstr(rc));
    sqlite3_close_v2(db_);
    db_ = nullptr;
    throw StorageError(CodeOfSqliteResult(rc) == ErrorCode::kCorrupt ? ErrorCode::kCorrupt : ErrorCode::kIo,
                       message);
  }
  sqlite3_extended_result_codes(db_, 1);
}

Connection::~Connection() {
  cache_.clear();  // statements are finalized before the connection closes
  sqlite3_close_v2(db_);
}

void Connection::Execute(const char* sql) {
  char* error = nullptr;
  const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &error);
  if (rc != SQLITE_OK) {
    std::string message = std::string("executing \"") + sql + "\" on '" + path_ + "'";
    sqlite3_free(error);
    ThrowSqlite(db_, rc, message);
  }
}

Statement& Connection::Cached(std::string_view sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    auto statement = std::make_unique<Statement>(*this, std::string(sql));
    it = cache_.emplace(std::string(sql), std::move(statement)).first;
  }
  return *it->second;
}

// ---------------------------------------------------------------------------------------------------------

void Statement::CheckBind(int rc, int index) {
  if (rc != SQLITE_OK) ThrowSqlite(connection_.get(), rc, "binding parameter " + std::to_string(index) + " of \"" + sql_ + "\"");
}

void Statement::BindInt(int index, std::int64_t value) { CheckBind(sqlite3_bind_int64(stmt_, index, value), index); }

void Statement::BindReal(int index, double value) { CheckBind(sqlite3_bind_double(stmt_, index, value), index); }

void Statement::BindText(int index, std::string_view value) {
  CheckBind(sqlite3_bind_text64(stmt_, index, value.data(), value.size(), SQLITE_STATIC, SQLITE_UTF8), index);
}

void Statement::BindBlob(int index, std::string_view bytes) {
  // A zero-length blob still binds as a blob (not NULL) when the pointer is non-null.
  static const char kEmpty = 0;
  const void* data = bytes.empty() ? &kEmpty : bytes.data();
  CheckBind(sqlite3_bind_blob64(stmt_, index, data, bytes.size(), SQLITE_STATIC), index);
}

void Statement::BindNull(int index) { CheckBind(sqlite3_bind_null(stmt_, index), index); }

bool Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  ThrowSqlite(connection_.get(), rc, "running \"" + sql_ + "\" on '" + connection_.path() + "'");
}

bool Statement::IsNull(int column) const { return sqlite3_column_type(stmt_, column) == SQLITE_NULL; }

std::int64_t Statement::Int(int column) const { return sqlite3_column_int64(stmt_, column); }

double Statement::Real(int column) const { return sqlite3_column_double(stmt_, column); }

std::string Statement::Text(int column) const {
  const unsigned char* text = sqlite3_column_text(stmt_, column);
  const int bytes = sqlite3_column_bytes(stmt_, column);
  return text == nullptr ? std::string() : std::string(reinterpret_cast<const char*>(text), bytes);
}

std::string_view Statement::Blob(int column) const {
  const void* data = sqlite3_column_blob(stmt_, column);
  const int bytes = sqlite3_column_bytes(stmt_, column);
  return data == nullptr ? std::string_view() : std::string_view(static_cast<const char*>(data), bytes);
}

int Statement::changes() const { return sqlite3_changes(connection_.get()); }

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

// ---------------------------------------------------------------------------------------------------------

Query::Query(Connection& connection, std::string_view sql) : statement_(connection.Cached(sql)) {
  if (statement_.in_use) {
    throw StorageError(ErrorCode::kInternal,
                       "statement already in use on this connection: \"" + statement_.sql() + "\"");
  }
  statement_.in_use = true;
}

Query::~Query() {
  statement_.Reset();
  statement_.in_use = false;
}

Query& Query::BindInt(int index, std::int64_t value) {
  statement_.BindInt(index, value);
  return *this;
}

Query& Query::BindReal(int index, double value) {
  statement_.BindReal(index, value);
  return *this;
}

Query& Query::BindText(int index, std::string_view value) {
  statement_.BindText(index, value);
  return *this;
}

Query& Query::BindBlob(int index, std::string_view bytes) {
  statement_.BindBlob(index, bytes);
  return *this;
}

Query& Query::BindNull(int index) {
  statement_.BindNull(index);
  return *this;
}

bool Query::Step() { return statement_.Step(); }

void Query::Run() {
  while (Step()) {
  }
}

bool Query::IsNull(int column) const { return statement_.IsNull(column); }
std::int64_t Query::Int(int column) const { return statement_.Int(column); }
double Query::Real(int column) const { return statement_.Real(column); }
std::string Query::Text(int column) const { return statement_.Text(column); }
std::string_view Query::Blob(int column) const { return statement_.Blob(column); }
int Query::changes() const { return statement_.changes(); }

// ---------------------------------------------------------------------------------------------------------

Transaction::Transaction(Connection& connection, Kind kind) : connection_(connection) {
  Query(connection_, kind == Kind::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED").Run();
  open_ = true;
}

Transaction::~Transaction() {
  // After a failed COMMIT SQLite may already have rolled back; only roll back an open transaction. A failure
  // here leaves nothing to do: the connection's next BEGIN would report it.
  if (open_ && sqlite3_get_autocommit(connection_.get()) == 0) {
    sqlite3_exec(connection_.get(), "ROLLBACK", nullptr, nullptr, nullptr);
  }
}

void Transaction::Commit() {
  Query(connection_, "COMMIT").Run();
  open_ = false;
}

}  // namespace skill::storage::internal
