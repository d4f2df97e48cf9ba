// The PostgreSQL engine (see postgres.h). Over 600 lines on purpose, for now: its parts (the binary codec of
// parameters and columns, PgStatement, PgSession, the pool and its retries in PostgresDatabase::Run) share one
// libpq connection state machine (single-row mode, the pipeline a read's BEGIN travels in, the COMMIT read at the
// next lease), and each half of that machine is only correct beside the other; apart, those file-private rules
// would have to become declarations in postgres.h. The part that stands alone, MigratePostgres (~110 lines), is
// the one to move out (postgres_schema.cc) when the file grows again.
#include "storage/postgres.h"

#include <endian.h>
#include <poll.h>

#include <algorithm>
#include <cerrno>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>
#include <thread>

#include "storage/backup_file.h"
#include "storage/copy.h"
#include "storage/sqlite.h"

namespace skill::storage::internal {
namespace {

// Type OIDs of pg_type (catalog/pg_type_d.h is a server header; these numbers are fixed since PostgreSQL 7).
constexpr Oid kBoolOid = 16;
constexpr Oid kByteaOid = 17;
constexpr Oid kNameOid = 19;
constexpr Oid kInt8Oid = 20;
constexpr Oid kInt2Oid = 21;
constexpr Oid kInt4Oid = 23;
constexpr Oid kTextOid = 25;
constexpr Oid kFloat4Oid = 700;
constexpr Oid kFloat8Oid = 701;
constexpr Oid kBpcharOid = 1042;
constexpr Oid kVarcharOid = 1043;

bool IsText(Oid type) {
  return type == kTextOid || type == kVarcharOid || type == kNameOid || type == kBpcharOid;
}

std::string Trimmed(const char* text) {
  std::string s = text != nullptr ? text : "";
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  // libpq's messages may span lines ("connection to server ... failed: ...\n\tIs the server running ...").
  for (char& c : s) {
    if (c == '\n' || c == '\t') c = ' ';
  }
  return s;
}

template <typename Int>
std::string BigEndian(Int value) {
  std::string bytes(sizeof(Int), '\0');
  for (std::size_t i = 0; i < sizeof(Int); ++i) {
    bytes[sizeof(Int) - 1 - i] = static_cast<char>(static_cast<std::uint64_t>(value) >> (8 * i));
  }
  return bytes;
}

std::uint64_t ReadBigEndian(const char* data, int length) {
  std::uint64_t value = 0;
  for (int i = 0; i < length; ++i) value = (value << 8) | static_cast<unsigned char>(data[i]);
  return value;
}

bool IsRetryableConflict(const std::string& sqlstate) { return sqlstate == "40001" || sqlstate == "40P01"; }

}  // namespace

ErrorCode CodeOfSqlState(std::string_view s) {
  if (s.size() != 5) return ErrorCode::kUnavailable;  // no SQLSTATE: a client-side failure (the connection)
  const std::string_view cls = s.substr(0, 2);
  if (s == "23505") return ErrorCode::kAlreadyExists;
  if (cls == "23" || cls == "22") return ErrorCode::kInvalidArgument;
  if (s == "40001" || s == "40P01" || s == "55P03") return ErrorCode::kBusy;
  if (cls == "08" || cls == "57" || s == "53300") return ErrorCode::kUnavailable;
  if (cls == "53" || cls == "58") return ErrorCode::kIo;
  if (s == "XX001" || s == "XX002") return ErrorCode::kCorrupt;
  return ErrorCode::kInternal;
}

std::string ToPostgresParameters(std::string_view sql, int* parameters) {
  std::string out;
  out.reserve(sql.size() + 8);
  int highest = 0;
  char quote = 0;
  for (std::size_t i = 0; i < sql.size(); ++i) {
    const char c = sql[i];
    if (quote != 0) {
      if (c == quote) quote = 0;  // a doubled quote reopens at once: same result
      out += c;
      continue;
    }
    if (c == '\'' || c == '"') {
      quote = c;
      out += c;
      continue;
    }
    if (c == '?' && i + 1 < sql.size() && sql[i + 1] >= '0' && sql[i + 1] <= '9') {
      int n = 0;
      std::size_t j = i + 1;
      while (j < sql.size() && sql[j] >= '0' && sql[j] <= '9') n = n * 10 + (sql[j++] - '0');
      highest = std::max(highest, n);
      out += '$';
      out.append(sql.substr(i + 1, j - i - 1));
      i = j - 1;
      continue;
    }
    out += c;
  }
  if (parameters != nullptr) *parameters = highest;
  return out;
}

// ---------------------------------------------------------------------------------------------------------

PgStatement::PgStatement(PgSession& session, std::string sql, std::string name)
    : session_(session), sql_(std::move(sql)), name_(std::move(name)) {
  int parameters = 0;
  const std::string text = ToPostgresParameters(sql_, &parameters);
  const std::string preparing = "preparing \"" + sql_ + "\"";
  if (PQsendPrepare(session_.get(), name_.c_str(), text.c_str(), 0, nullptr) != 1) session_.Throw(nullptr, preparing);
  PGresult* prepared = session_.LastResult(preparing);
  if (PQresultStatus(prepared) != PGRES_COMMAND_OK) session_.Throw(prepared, preparing);
  PQclear(prepared);
  // The parameter types the server inferred, so that every value is sent in its binary form.
  const std::string describing = "describing \"" + sql_ + "\"";
  if (PQsendDescribePrepared(session_.get(), name_.c_str()) != 1) session_.Throw(nullptr, describing);
  PGresult* described = session_.LastResult(describing);
  if (PQresultStatus(described) != PGRES_COMMAND_OK) session_.Throw(described, describing);
  const int n = PQnparams(described);
  for (int i = 0; i < n; ++i) parameter_types_.push_back(PQparamtype(described, i));
  PQclear(described);
  owned_.resize(n);
  values_.assign(n, nullptr);
  lengths_.assign(n, 0);
  formats_.assign(n, 1);
}

PgStatement::~PgStatement() { PQclear(row_); }

Oid PgStatement::ParameterType(int index) const {
  if (index < 1 || index > static_cast<int>(parameter_types_.size())) {
    throw StorageError(ErrorCode::kInternal, "binding parameter " + std::to_string(index) + " of \"" + sql_ +
                                                 "\", which has " + std::to_string(parameter_types_.size()));
  }
  return parameter_types_[index - 1];
}

void PgStatement::SetBytes(int index, std::string_view bytes) {
  static const char kEmpty = 0;
  values_[index - 1] = bytes.empty() ? &kEmpty : bytes.data();  // non-null: an empty value, not NULL
  lengths_[index - 1] = static_cast<int>(bytes.size());
}

void PgStatement::SetOwned(int index, std::string bytes) {
  owned_[index - 1] = std::move(bytes);
  SetBytes(index, owned_[index - 1]);
}

void PgStatement::BindInt(int index, std::int64_t value) {
  const Oid type = ParameterType(index);
  const auto out_of_range = [&](const char* name) {
    throw StorageError(ErrorCode::kInvalidArgument, "parameter " + std::to_string(index) + " of \"" + sql_ + "\": " +
                                                        std::to_string(value) + " does not fit " + name);
  };
  switch (type) {
    case kInt8Oid: SetOwned(index, BigEndian<std::int64_t>(value)); return;
    case kInt4Oid:
      if (value < std::numeric_limits<std::int32_t>::min() || value > std::numeric_limits<std::int32_t>::max()) {
        out_of_range("integer");
      }
      SetOwned(index, BigEndian<std::int32_t>(static_cast<std::int32_t>(value)));
      return;
    case kInt2Oid:
      if (value < std::numeric_limits<std::int16_t>::min() || value > std::numeric_limits<std::int16_t>::max()) {
        out_of_range("smallint");
      }
      SetOwned(index, BigEndian<std::int16_t>(static_cast<std::int16_t>(value)));
      return;
    case kFloat8Oid: BindReal(index, static_cast<double>(value)); return;
    case kBoolOid: SetOwned(index, std::string(1, value != 0 ? '\1' : '\0')); return;
    default:
      if (IsText(type)) {
        SetOwned(index, std::to_string(value));
        return;
      }
  }
  throw StorageError(ErrorCode::kInternal, "parameter " + std::to_string(index) + " of \"" + sql_ +
                                               "\" has type oid " + std::to_string(type) + ", not an integer");
}

void PgStatement::BindReal(int index, double value) {
  const Oid type = ParameterType(index);
  if (type == kFloat8Oid) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &value, sizeof bits);
    SetOwned(index, BigEndian<std::uint64_t>(bits));
    return;
  }
  if (type == kFloat4Oid) {
    const float f = static_cast<float>(value);
    std::uint32_t bits = 0;
    std::memcpy(&bits, &f, sizeof bits);
    SetOwned(index, BigEndian<std::uint32_t>(bits));
    return;
  }
  throw StorageError(ErrorCode::kInternal, "parameter " + std::to_string(index) + " of \"" + sql_ +
                                               "\" has type oid " + std::to_string(type) + ", not a float");
}

void PgStatement::BindText(int index, std::string_view value) {
  const Oid type = ParameterType(index);
  if (!IsText(type) && type != kByteaOid) {
    throw StorageError(ErrorCode::kInternal, "parameter " + std::to_string(index) + " of \"" + sql_ +
                                                 "\" has type oid " + std::to_string(type) + ", not text");
  }
  SetBytes(index, value);  // the binary form of text is its bytes; the server checks the encoding
}

void PgStatement::BindBlob(int index, std::string_view bytes) {
  const Oid type = ParameterType(index);
  if (type != kByteaOid && !IsText(type)) {
    throw StorageError(ErrorCode::kInternal, "parameter " + std::to_string(index) + " of \"" + sql_ +
                                                 "\" has type oid " + std::to_string(type) + ", not bytea");
  }
  SetBytes(index, bytes);
}

void PgStatement::BindNull(int index) {
  ParameterType(index);
  values_[index - 1] = nullptr;
  lengths_[index - 1] = 0;
}

bool PgStatement::Step() {
  PGconn* conn = session_.get();
  if (!started_) {
    started_ = true;
    done_ = false;
    changes_ = 0;
    // The transaction's first statement: its BEGIN goes in one pipeline with it (one round trip for both).
    const char* begin = session_.TakePendingBegin();
    if (begin != nullptr) {
      if (PQenterPipelineMode(conn) != 1 || PQsendQueryParams(conn, begin, 0, nullptr, nullptr, nullptr, nullptr, 0) != 1) {
        done_ = true;
        session_.Throw(nullptr, std::string("sending \"") + begin + "\"");
      }
      pipelined_ = true;
    }
    const int n = static_cast<int>(parameter_types_.size());
    if (PQsendQueryPrepared(conn, name_.c_str(), n, values_.data(), lengths_.data(), formats_.data(), 1) != 1 ||
        (pipelined_ && PQpipelineSync(conn) != 1)) {
      done_ = true;
      session_.Throw(nullptr, "sending \"" + sql_ + "\"");
    }
    if (pipelined_) {
      bool timed_out = false;
      PGresult* began = session_.NextResult(&timed_out);
      if (timed_out) {
        done_ = true;
        throw StorageError(ErrorCode::kUnavailable, std::string("running \"") + begin + "\" on PostgreSQL (" +
                                                        session_.location() +
                                                        "): no answer within the timeout; the connection was dropped");
      }
      if (began == nullptr || PQresultStatus(began) != PGRES_COMMAND_OK) {
        Drain();  // the query, aborted with the pipeline, and the sync
        try {
          session_.Throw(began, std::string("running \"") + begin + "\"");
        } catch (...) {
          PQclear(began);
          throw;
        }
      }
      PQclear(began);
      while (PGresult* rest = session_.NextResult(&timed_out)) PQclear(rest);  // the end of BEGIN's results
    }
    PQsetSingleRowMode(conn);  // rows one at a time: a large listing or a backup never sits whole in memory
  }
  if (done_) return false;
  PQclear(row_);
  row_ = nullptr;
  bool timed_out = false;
  PGresult* result = session_.NextResult(&timed_out);
  if (timed_out) {
    done_ = true;
    throw StorageError(ErrorCode::kUnavailable, "running \"" + sql_ + "\" on PostgreSQL (" + session_.location() +
                                                    "): no answer within the timeout; the connection was dropped");
  }
  if (result == nullptr) {
    done_ = true;
    return false;
  }
  switch (PQresultStatus(result)) {
    case PGRES_SINGLE_TUPLE:
      row_ = result;
      ++session_.rows_delivered;
      return true;
    case PGRES_TUPLES_OK:
    case PGRES_COMMAND_OK: {
      const char* tuples = PQcmdTuples(result);
      changes_ = tuples != nullptr && *tuples != '\0' ? std::atoi(tuples) : 0;
      PQclear(result);
      Drain();
      return false;
    }
    default: {
      Drain();  // after an error PQgetResult still returns null once: the connection is ready again
      std::string message = "running \"" + sql_ + "\"";
      try {
        session_.Throw(result, message);
      } catch (...) {
        PQclear(result);
        throw;
      }
    }
  }
}

void PgStatement::Drain() {
  done_ = true;
  PQclear(row_);
  row_ = nullptr;
  bool timed_out = false;
  while (PGresult* rest = session_.NextResult(&timed_out)) PQclear(rest);
  if (pipelined_) FinishPipeline();
}

// After the pipelined statement's results: the sync's result, then out of pipeline mode (the connection is then
// as after any statement). On a lost connection there is nothing more to read.
void PgStatement::FinishPipeline() {
  pipelined_ = false;
  PGconn* conn = session_.get();
  for (int results = 0; conn != nullptr && results < 8; ++results) {
    bool timed_out = false;
    PGresult* r = session_.NextResult(&timed_out);
    conn = session_.get();  // null after a timeout
    if (r == nullptr) {
      if (timed_out || session_.broken()) return;
      continue;  // the end of an aborted command's results
    }
    const bool sync = PQresultStatus(r) == PGRES_PIPELINE_SYNC;
    PQclear(r);
    if (sync) break;
  }
  if (conn != nullptr) PQexitPipelineMode(conn);
}

void PgStatement::Reset() {
  if (started_ && !done_) Drain();  // the rows nobody read
  PQclear(row_);
  row_ = nullptr;
  started_ = false;
  done_ = false;
  std::fill(values_.begin(), values_.end(), nullptr);
  std::fill(lengths_.begin(), lengths_.end(), 0);
}

void PgStatement::CheckColumn(int column) const {
  if (row_ == nullptr || column < 0 || column >= PQnfields(row_)) {
    throw StorageError(ErrorCode::kInternal, "column " + std::to_string(column) + " of \"" + sql_ +
                                                 "\" read without a row or beyond the result");
  }
}

bool PgStatement::IsNull(int column) const {
  CheckColumn(column);
  return PQgetisnull(row_, 0, column) == 1;
}

std::int64_t PgStatement::Int(int column) const {
  CheckColumn(column);
  if (PQgetisnull(row_, 0, column)) return 0;  // as sqlite3_column_int64
  const char* data = PQgetvalue(row_, 0, column);
  const int length = PQgetlength(row_, 0, column);
  switch (PQftype(row_, column)) {
    case kInt8Oid: return static_cast<std::int64_t>(ReadBigEndian(data, 8));
    case kInt4Oid: return static_cast<std::int32_t>(ReadBigEndian(data, 4));
    case kInt2Oid: return static_cast<std::int16_t>(ReadBigEndian(data, 2));
    case kBoolOid: return length > 0 && data[0] != 0 ? 1 : 0;
    default: break;
  }
  throw StorageError(ErrorCode::kInternal, "column " + std::to_string(column) + " of \"" + sql_ +
                                               "\" has type oid " + std::to_string(PQftype(row_, column)) +
                                               ", not an integer");
}

double PgStatement::Real(int column) const {
  CheckColumn(column);
  if (PQgetisnull(row_, 0, column)) return 0.0;
  const char* data = PQgetvalue(row_, 0, column);
  const Oid type = PQftype(row_, column);
  if (type == kFloat8Oid) {
    const std::uint64_t bits = ReadBigEndian(data, 8);
    double value = 0.0;
    std::memcpy(&value, &bits, sizeof value);
    return value;
  }
  if (type == kFloat4Oid) {
    const auto bits = static_cast<std::uint32_t>(ReadBigEndian(data, 4));
    float value = 0.0f;
    std::memcpy(&value, &bits, sizeof value);
    return value;
  }
  return static_cast<double>(Int(column));
}

std::string PgStatement::Text(int column) const { return std::string(Blob(column)); }

std::string_view PgStatement::Blob(int column) const {
  CheckColumn(column);
  if (PQgetisnull(row_, 0, column)) return {};
  return std::string_view(PQgetvalue(row_, 0, column), static_cast<std::size_t>(PQgetlength(row_, 0, column)));
}

// ---------------------------------------------------------------------------------------------------------

PgTarget ParseTarget(const std::string& dsn, const DatabaseOptions& options) {
  char* error = nullptr;
  PQconninfoOption* parsed = PQconninfoParse(dsn.c_str(), &error);
  if (parsed == nullptr) {
    std::string message = "the PostgreSQL connection string does not parse: " +
                          (error != nullptr ? Trimmed(error) : std::string("out of memory"));
    PQfreemem(error);
    throw StorageError(ErrorCode::kInvalidArgument, message);
  }
  std::map<std::string, std::string> given;
  for (const PQconninfoOption* o = parsed; o->keyword != nullptr; ++o) {
    if (o->val != nullptr && *o->val != '\0') given[o->keyword] = o->val;
  }
  PQconninfoFree(parsed);
  PgTarget target;
  target.options = options;
  // Defaults first: fail fast rather than hang when the database or the network is gone.
  const std::vector<std::pair<std::string, std::string>> defaults = {
      {"connect_timeout", std::to_string(std::max(2, options.connect_timeout_s))},
      {"keepalives", "1"},
      {"keepalives_idle", "5"},
      {"keepalives_interval", "2"},
      {"keepalives_count", "3"},
      {"tcp_user_timeout", "10000"},  // ms: unacknowledged data on a dead peer fails within 10 s
      {"application_name", "skill-server"},
      {"client_encoding", "UTF8"},
  };
  for (const auto& [k, v] : defaults) {
    target.keywords.push_back(k);
    target.values.push_back(v);
  }
  target.keywords.push_back("dbname");
  target.values.push_back(dsn);  // expanded by libpq (expand_dbname): its keywords override the defaults
  const auto part = [&](const char* key, const char* fallback) {
    const auto it = given.find(key);
    return it != given.end() ? it->second : std::string(fallback);
  };
  target.location = "host=" + part("host", part("hostaddr", "(default)").c_str()) + " port=" + part("port", "(default)") +
                    " dbname=" + part("dbname", "(default)") + " user=" + part("user", "(default)");
  return target;
}

PgSession::PgSession(const PgTarget& target)
    : answer_timeout_(target.options.statement_timeout + std::chrono::seconds(2)), location_(target.location) {
  std::vector<const char*> keywords, values;
  for (std::size_t i = 0; i < target.keywords.size(); ++i) {
    keywords.push_back(target.keywords[i].c_str());
    values.push_back(target.values[i].c_str());
  }
  keywords.push_back(nullptr);
  values.push_back(nullptr);
  conn_ = PQconnectdbParams(keywords.data(), values.data(), 1);
  if (conn_ == nullptr || PQstatus(conn_) != CONNECTION_OK) {
    const std::string why = conn_ != nullptr ? Trimmed(PQerrorMessage(conn_)) : "out of memory";
    PQfinish(conn_);
    conn_ = nullptr;
    throw StorageError(ErrorCode::kUnavailable, "cannot connect to PostgreSQL (" + location_ + "): " + why);
  }
  if (PQserverVersion(conn_) < 120000) {
    const int version = PQserverVersion(conn_);
    PQfinish(conn_);
    conn_ = nullptr;
    throw StorageError(ErrorCode::kFailedPrecondition, "PostgreSQL (" + location_ + ") is version " +
                                                           std::to_string(version) + ", older than 12");
  }
  // Our own integers, not caller values: formatted into the text as PRAGMAs are on SQLite.
  const auto& o = target.options;
  const std::string setup = "SET statement_timeout = " + std::to_string(o.statement_timeout.count()) +
                            "; SET lock_timeout = " + std::to_string(o.busy_timeout.count()) +
                            "; SET idle_in_transaction_session_timeout = 60000; SET synchronous_commit = on";
  try {
    Execute(setup.c_str());
  } catch (...) {
    PQfinish(conn_);  // the destructor does not run for a constructor that throws
    conn_ = nullptr;
    throw;
  }
}

PgSession::~PgSession() {
  cache_.clear();
  PQfinish(conn_);
}

SqlCursor& PgSession::Cursor(std::string_view sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    auto statement = std::make_unique<PgStatement>(*this, std::string(sql), "s" + std::to_string(++next_statement_));
    it = cache_.emplace(std::string(sql), std::move(statement)).first;
  }
  return *it->second;
}

void PgSession::SerializeOn(std::string_view key) {
  SqlQuery(*this, "SELECT pg_advisory_xact_lock(hashtextextended(?1, 0))").BindText(1, key).Run();
}

PGresult* PgSession::NextResult(bool* timed_out) {
  *timed_out = false;
  if (conn_ == nullptr) return nullptr;
  const auto deadline = std::chrono::steady_clock::now() + answer_timeout_;
  while (PQisBusy(conn_) == 1) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      *timed_out = true;
      Abandon();
      return nullptr;
    }
    pollfd p{PQsocket(conn_), POLLIN, 0};
    const int rc = ::poll(&p, 1, static_cast<int>(std::min<long long>(left.count(), 1000)));
    if (rc < 0 && errno != EINTR) break;             // PQgetResult reports the failure
    if (rc > 0 && PQconsumeInput(conn_) != 1) break;  // the connection is gone: likewise
  }
  return PQgetResult(conn_);
}

PGresult* PgSession::LastResult(std::string_view what) {
  PGresult* last = nullptr;
  bool timed_out = false;
  while (PGresult* r = NextResult(&timed_out)) {
    // Keep the first failure of a multi-statement script; else the last result.
    if (last != nullptr && PQresultStatus(last) == PGRES_FATAL_ERROR) {
      PQclear(r);
      continue;
    }
    PQclear(last);
    last = r;
  }
  if (timed_out) {
    PQclear(last);
    throw StorageError(ErrorCode::kUnavailable, std::string(what) + " on PostgreSQL (" + location_ +
                                                    "): no answer within the timeout; the connection was dropped");
  }
  return last;
}

void PgSession::Abandon() {
  PQfinish(conn_);
  conn_ = nullptr;
}

void PgSession::Execute(const char* sql) {
  if (const char* begin = TakePendingBegin()) Execute(begin);  // a statement that cannot share its pipeline
  if (PQsendQuery(conn_, sql) != 1) Throw(nullptr, std::string("sending \"") + sql + "\"");
  PGresult* result = LastResult(std::string("executing \"") + sql + "\"");
  const ExecStatusType status = PQresultStatus(result);
  if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
    std::string what = std::string("executing \"") + sql + "\"";
    try {
      Throw(result, what);
    } catch (...) {
      PQclear(result);
      throw;
    }
  }
  PQclear(result);
}

void PgSession::RollbackQuietly() {
  if (TakePendingBegin() != nullptr) return;  // the transaction never began
  if (broken()) return;
  if (PQsendQuery(conn_, "ROLLBACK") != 1) return;
  bool timed_out = false;
  while (PGresult* r = NextResult(&timed_out)) PQclear(r);
}

void PgSession::CommitLater() {
  if (broken()) return;
  if (PQsendQuery(conn_, "COMMIT") != 1) {
    Abandon();  // its state is unknown: the next lease connects again
    return;
  }
  commit_pending_ = true;
}

void PgSession::CollectPending() {
  if (!commit_pending_) return;
  commit_pending_ = false;
  bool ok = false;
  bool timed_out = false;
  while (PGresult* r = NextResult(&timed_out)) {
    ok = PQresultStatus(r) == PGRES_COMMAND_OK;
    PQclear(r);
  }
  if (!ok && conn_ != nullptr) Abandon();
}

void PgSession::Throw(const PGresult* result, std::string_view what) {
  const char* state = result != nullptr ? PQresultErrorField(result, PG_DIAG_SQLSTATE) : nullptr;
  last_sqlstate_ = state != nullptr ? state : "";
  std::ostringstream message;
  message << what << " on PostgreSQL (" << location_ << "): ";
  const char* primary = result != nullptr ? PQresultErrorField(result, PG_DIAG_MESSAGE_PRIMARY) : nullptr;
  if (primary != nullptr) {
    message << primary;
    if (const char* detail = PQresultErrorField(result, PG_DIAG_MESSAGE_DETAIL)) message << " (" << detail << ")";
  } else {
    message << Trimmed(PQerrorMessage(conn_));
  }
  ErrorCode code = CodeOfSqlState(last_sqlstate_);
  if (broken()) {
    code = ErrorCode::kUnavailable;
    message << " [connection lost]";
  } else if (!last_sqlstate_.empty()) {
    message << " (SQLSTATE " << last_sqlstate_ << ")";
  }
  throw StorageError(code, message.str());
}

// ---------------------------------------------------------------------------------------------------------

int MigratePostgres(PgSession& session, const std::vector<Migration>& migrations) {
  const std::string& where = session.location();
  const int newest = migrations.empty() ? 0 : migrations.back().to_version;
  // The header: whether this schema is ours, and at which version. Read again under the lock before each step.
  const auto read_header = [&]() -> int {
    SqlQuery schema(session, "SELECT current_schema() IS NOT NULL, coalesce(current_schema(), ''), "
                             "(SELECT count(*) FROM pg_catalog.pg_tables WHERE schemaname = current_schema()), "
                             "(SELECT count(*) FROM pg_catalog.pg_tables WHERE schemaname = current_schema() "
                             "AND tablename = 'skill_library_header')");
    if (!schema.Step()) throw StorageError(ErrorCode::kInternal, "no row for the schema query on " + where);
    if (schema.Int(0) == 0) {
      throw StorageError(ErrorCode::kFailedPrecondition,
                         "PostgreSQL (" + where + "): no schema of search_path exists (create it, or fix search_path)");
    }
    const std::string name = schema.Text(1);
    const std::int64_t tables = schema.Int(2);
    const bool has_header = schema.Int(3) == 1;
    schema.Run();
    if (!has_header) {
      if (tables != 0) {
        throw StorageError(ErrorCode::kFailedPrecondition,
                           "PostgreSQL (" + where + ") schema '" + name + "' is not a skill library: it belongs to "
                           "another application (" + std::to_string(tables) + " tables and no skill_library_header)");
      }
      return 0;
    }
    SqlQuery header(session, "SELECT application_id, schema_version FROM skill_library_header");
    if (!header.Step()) {
      throw StorageError(ErrorCode::kCorrupt, "PostgreSQL (" + where + "): skill_library_header has no row");
    }
    const std::int64_t application_id = header.Int(0);
    const std::int64_t version = header.Int(1);
    header.Run();
    if (application_id != kApplicationId) {
      std::ostringstream message;
      message << "PostgreSQL (" << where << ") schema '" << name << "' is not a skill library: its "
              << "skill_library_header has application_id " << application_id << ", a skill library has "
              << kApplicationId;
      throw StorageError(ErrorCode::kFailedPrecondition, message.str());
    }
    if (version > newest) {
      std::ostringstream message;
      message << "PostgreSQL (" << where << ") schema '" << name << "' has schema version " << version
              << ", newer than this build's schema version " << newest
              << ": open it with the newer skill server that wrote it";
      throw StorageError(ErrorCode::kFailedPrecondition, message.str());
    }
    if (version < 0) throw StorageError(ErrorCode::kCorrupt, "PostgreSQL (" + where + "): negative schema version");
    return static_cast<int>(version);
  };

  session.Execute("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY");
  int version = 0;
  try {
    version = read_header();
    session.Execute("COMMIT");
  } catch (...) {
    session.RollbackQuietly();
    throw;
  }
  for (const Migration& step : migrations) {
    if (step.to_version <= version) continue;
    if (step.postgres_sql == nullptr) {
      throw StorageError(ErrorCode::kInternal, "migration to schema version " + std::to_string(step.to_version) +
                                                   " has no PostgreSQL script");
    }
    session.Execute("BEGIN");
    try {
      // One replica migrates at a time; the others wait here and then find the step applied.
      SqlQuery(session, "SELECT pg_advisory_xact_lock(?1)").BindInt(1, kApplicationId).Run();
      version = read_header();
      if (step.to_version <= version) {
        session.Execute("COMMIT");
        continue;
      }
      if (step.to_version != version + 1) {
        throw StorageError(ErrorCode::kInternal, "migration to schema version " + std::to_string(step.to_version) +
                                                     " cannot follow version " + std::to_string(version));
      }
      try {
        session.Execute(step.postgres_sql);
      } catch (const StorageError& e) {
        throw StorageError(e.code(), "migrating PostgreSQL (" + where + ") to schema version " +
                                         std::to_string(step.to_version) + " (" + step.description + "): " + e.what());
      }
      if (version == 0) {
        session.Execute(
            "CREATE TABLE skill_library_header (singleton BOOLEAN PRIMARY KEY DEFAULT TRUE CHECK (singleton), "
            "application_id BIGINT NOT NULL, schema_version BIGINT NOT NULL)");
        SqlQuery(session, "INSERT INTO skill_library_header (application_id, schema_version) VALUES (?1, ?2)")
            .BindInt(1, kApplicationId)
            .BindInt(2, step.to_version)
            .Run();
      } else {
        SqlQuery(session, "UPDATE skill_library_header SET schema_version = ?1").BindInt(1, step.to_version).Run();
      }
      session.Execute("COMMIT");
    } catch (...) {
      session.RollbackQuietly();
      throw;
    }
    version = step.to_version;
  }
  return version;
}

// ---------------------------------------------------------------------------------------------------------

// A pooled session for one transaction; a broken one is dropped when the lease ends (the next call connects again).
class PostgresDatabase::Lease {
 public:
  explicit Lease(const PostgresDatabase& db) : db_(db) {
    std::unique_lock<std::mutex> lock(db_.mutex_);
    db_.returned_.wait(lock, [&] { return !db_.free_.empty(); });
    slot_ = db_.free_.back();
    db_.free_.pop_back();
    session_ = db_.slots_[slot_].get();
    lock.unlock();
    if (session_ != nullptr) session_->CollectPending();  // the previous read's COMMIT
    if (session_ == nullptr || session_->broken()) {
      try {
        auto fresh = std::make_unique<PgSession>(db_.target_);
        std::lock_guard<std::mutex> relock(db_.mutex_);
        db_.slots_[slot_] = std::move(fresh);
        session_ = db_.slots_[slot_].get();
      } catch (...) {
        Give(true);
        throw;
      }
    }
  }
  ~Lease() {
    if (slot_ >= 0) Give(session_ == nullptr || session_->broken());
  }
  Lease(const Lease&) = delete;
  Lease& operator=(const Lease&) = delete;

  PgSession& session() { return *session_; }

 private:
  void Give(bool drop) {
    {
      std::lock_guard<std::mutex> lock(db_.mutex_);
      if (drop) db_.slots_[slot_].reset();
      db_.free_.push_back(slot_);
    }
    slot_ = -1;
    db_.returned_.notify_one();
  }

  const PostgresDatabase& db_;
  int slot_ = -1;
  PgSession* session_ = nullptr;
};

PostgresDatabase::PostgresDatabase(const std::string& dsn, const DatabaseOptions& options)
    : target_(ParseTarget(dsn, options)) {
  if (options.reader_connections < 1) {
    throw StorageError(ErrorCode::kInvalidArgument,
                       "reader_connections must be >= 1, got " + std::to_string(options.reader_connections));
  }
  const int sessions = options.reader_connections + 1;
  slots_.resize(sessions);
  for (int i = sessions - 1; i >= 0; --i) free_.push_back(i);
  // The first connection now: an unreachable database is an error at start, with libpq's reason.
  Lease lease(*this);
  schema_version_ = MigratePostgres(lease.session(), Migrations());
}

PostgresDatabase::~PostgresDatabase() = default;

void PostgresDatabase::Run(bool write, const std::function<void(SqlSession&)>& body) const {
  constexpr int kMaxConflicts = 8;
  int conflicts = 0;
  bool reconnected = false;
  std::minstd_rand jitter(static_cast<unsigned>(std::chrono::steady_clock::now().time_since_epoch().count()));
  for (;;) {
    Lease lease(*this);
    PgSession& s = lease.session();
    bool began = false;
    bool committing = false;
    try {
      s.rows_delivered = 0;
      if (write) {
        s.Execute("BEGIN ISOLATION LEVEL READ COMMITTED");
      } else {
        s.BeginWithFirstStatement("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY");  // sent with the first query
      }
      began = true;
      body(s);
      committing = true;
      if (write) {
        s.Execute("COMMIT");
      } else if (s.TakePendingBegin() == nullptr) {
        s.CommitLater();  // read only: the answer is read at the session's next use
      }
      return;
    } catch (const StorageError& e) {
      if (s.broken()) {
        // Safe to run again on a new connection: nothing began, or (a write) the server rolled back what did.
        // A read's body may have handed rows out already, so a read only goes on if it had none yet.
        if (!reconnected && !committing && (!began || write || s.rows_delivered == 0)) {
          reconnected = true;
          continue;
        }
        if (committing) {
          throw StorageError(ErrorCode::kUnavailable,
                             std::string(e.what()) + "; the connection was lost during COMMIT, so the write may or "
                                                     "may not be stored");
        }
        throw;
      }
      const bool conflict = IsRetryableConflict(s.last_sqlstate());
      s.RollbackQuietly();
      if (write && conflict && ++conflicts < kMaxConflicts) {
        std::this_thread::sleep_for(std::chrono::microseconds(std::uniform_int_distribution<int>(
            100 << conflicts / 2, 1000 << conflicts / 2)(jitter)));
        continue;
      }
      throw;
    } catch (...) {
      s.RollbackQuietly();
      throw;
    }
  }
}

void PostgresDatabase::Write(const std::function<void(SqlSession&)>& body) { Run(true, body); }

void PostgresDatabase::Read(const std::function<void(SqlSession&)>& body) const { Run(false, body); }

void PostgresDatabase::Backup(const std::string& destination, const BackupOptions& options) const {
  if (options.pages_per_step < 1) {
    throw StorageError(ErrorCode::kInvalidArgument,
                       "backup pages_per_step must be >= 1, got " + std::to_string(options.pages_per_step));
  }
  const std::string partial = PrepareBackupDestination(destination);
  {
    // A plain SQLite file without a journal: a copy that fails half way is discarded anyway, and written once
    // (not into a WAL and then again into the file) it costs half the writes. One commit, synced (FULL).
    Connection target(partial, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    target.Execute("PRAGMA journal_mode = OFF");
    target.Execute("PRAGMA synchronous = FULL");
    Migrate(target, Migrations());
    Read([&](SqlSession& from) {
      // A large library streams for longer than a call's statement_timeout; the client still gives up on a
      // server that stops answering (NextResult).
      static_cast<PgSession&>(from).Execute("SET LOCAL statement_timeout = 0");
      Transaction copy(target, Transaction::Kind::kImmediate);
      CopyRecords(from, target, options.pages_per_step, options.progress);
      copy.Commit();
    });
  }
  PublishBackup(partial, destination);
}

}  // namespace skill::storage::internal

namespace skill::storage {

std::unique_ptr<Database> OpenPostgres(const std::string& dsn, const DatabaseOptions& options) {
  return std::make_unique<internal::PostgresDatabase>(dsn, options);
}

}  // namespace skill::storage
