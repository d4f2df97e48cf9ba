#include "storage/copy.h"

#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "storage/database.h"
#include "storage/error.h"

namespace skill::storage::internal {
namespace {

// A column and how to carry its value: i integer, r real, t text, b blob (any of them may be NULL).
struct Column {
  const char* name;
  char kind;
};

struct Table {
  const char* name;
  std::vector<Column> columns;
  const char* order = "1";         // the key, for reading both copies in one order
  const char* identity = nullptr;  // the column a PostgreSQL identity generates
};

// Schema version 3, parents first (skills before skill_versions, plans before execution_reports).
const std::vector<Table>& Tables() {
  static const std::vector<Table> tables = {
      {"demonstrations",
       {{"id", 'i'}, {"skill", 't'}, {"frame", 'i'}, {"units", 't'}, {"rate_hz", 'r'}, {"source", 't'},
        {"sample_count", 'i'}, {"created_at", 't'}, {"samples", 'b'}, {"content_sha256", 't'}, {"up_x", 'r'},
        {"up_y", 'r'}, {"up_z", 'r'}},
       "1",
       "id"},
      {"skills", {{"name", 't'}, {"last_version", 'i'}, {"pinned_version", 'i'}}},
      {"skill_versions", {{"name", 't'}, {"version", 'i'}, {"created_at", 't'}, {"record", 'b'}}, "1, 2"},
      {"tasks", {{"name", 't'}, {"last_version", 'i'}, {"pinned_version", 'i'}}},
      {"task_versions", {{"name", 't'}, {"version", 'i'}, {"created_at", 't'}, {"record", 'b'}}, "1, 2"},
      {"calibrations", {{"id", 'i'}, {"name", 't'}, {"created_at", 't'}, {"record", 'b'}}, "1", "id"},
      {"plans",
       {{"id", 't'}, {"task", 't'}, {"task_version", 'i'}, {"skill", 't'}, {"skill_version", 'i'}, {"created_at", 't'},
        {"record", 'b'}}},
      {"execution_reports", {{"id", 'i'}, {"plan_id", 't'}, {"cell", 't'}, {"created_at", 't'}, {"record", 'b'}},
       "1",
       "id"},
      {"tokens", {{"digest", 'b'}, {"id", 't'}, {"created_at", 't'}, {"record", 'b'}}},
      {"deleted_skills", {{"name", 't'}, {"last_version", 'i'}}},
      {"deleted_tasks", {{"name", 't'}, {"last_version", 'i'}}},
  };
  return tables;
}

}  // namespace

void CopyRecords(SqlSession& from, SqlSession& to, int rows_per_step,
                 const std::function<void(int remaining, int total)>& progress) {
  const auto& tables = Tables();
  int total = 0;
  for (const Table& table : tables) {
    SqlQuery count(from, std::string("SELECT count(*) FROM ") + table.name);
    if (count.Step()) total += static_cast<int>(count.Int(0));
    count.Run();
  }
  int copied = 0;
  for (const Table& table : tables) {
    std::string names, parameters;
    for (std::size_t i = 0; i < table.columns.size(); ++i) {
      names += (i > 0 ? ", " : "") + std::string(table.columns[i].name);
      parameters += (i > 0 ? ", ?" : "?") + std::to_string(i + 1);
    }
    SqlQuery select(from, "SELECT " + names + " FROM " + table.name + " ORDER BY 1");
    while (select.Step()) {
      SqlQuery insert(to, std::string("INSERT INTO ") + table.name + " (" + names + ") VALUES (" + parameters + ")");
      // Text and blobs are bound without a copy: they live in `select`'s row until its next Step.
      for (std::size_t i = 0; i < table.columns.size(); ++i) {
        const int column = static_cast<int>(i);
        const int index = column + 1;
        if (select.IsNull(column)) {
          insert.BindNull(index);
          continue;
        }
        switch (table.columns[i].kind) {
          case 'i': insert.BindInt(index, select.Int(column)); break;
          case 'r': insert.BindReal(index, select.Real(column)); break;
          case 't': insert.BindText(index, select.Blob(column)); break;
          default: insert.BindBlob(index, select.Blob(column)); break;
        }
      }
      insert.Run();
      ++copied;
      if (progress && rows_per_step > 0 && copied % rows_per_step == 0) progress(std::max(0, total - copied), total);
    }
  }
  if (progress) progress(0, std::max(total, copied));
}

}  // namespace skill::storage::internal

namespace skill::storage {
namespace {

long CountRows(internal::SqlSession& session, const char* table) {
  internal::SqlQuery count(session, std::string("SELECT count(*) FROM ") + table);
  const long n = count.Step() ? static_cast<long>(count.Int(0)) : 0;
  count.Run();
  return n;
}

// Whether column `c` of the current rows of `a` and `b` holds the same value (NULL equals NULL; numbers bit for bit).
bool SameValue(const internal::SqlQuery& a, const internal::SqlQuery& b, int c, char kind) {
  if (a.IsNull(c) || b.IsNull(c)) return a.IsNull(c) == b.IsNull(c);
  switch (kind) {
    case 'i': return a.Int(c) == b.Int(c);
    case 'r': {
      const double x = a.Real(c), y = b.Real(c);
      return std::memcmp(&x, &y, sizeof x) == 0;
    }
    default: return a.Blob(c) == b.Blob(c);
  }
}

}  // namespace

CopyReport CopyLibrary(const Database& from, Database& to, const std::function<void(int, int)>& progress) {
  using internal::SqlQuery;
  using internal::SqlSession;
  if (from.schema_version() != to.schema_version()) {
    throw StorageError(ErrorCode::kFailedPrecondition,
                       "cannot copy " + from.location() + " (schema version " + std::to_string(from.schema_version()) +
                           ") into " + to.location() + " (schema version " + std::to_string(to.schema_version()) +
                           "): open both with the same skill server");
  }
  const auto& tables = internal::Tables();
  CopyReport report;
  from.Read([&](SqlSession& source) {
    to.Write([&](SqlSession& destination) {
      report = CopyReport();  // the body may run again (PostgreSQL retries a write whose connection was lost)
      std::string held;
      for (const auto& table : tables) {
        if (const long n = CountRows(destination, table.name)) {
          held += (held.empty() ? "" : ", ") + std::to_string(n) + " " + table.name;
        }
      }
      if (!held.empty()) {
        throw StorageError(ErrorCode::kFailedPrecondition,
                           "the destination library " + to.location() + " is not empty (" + held +
                               "): copy into an empty one (a server started on it once made an operator token)");
      }
      internal::CopyRecords(source, destination, 256, progress);
      for (const auto& table : tables) {
        const long n = CountRows(destination, table.name);
        report.tables.emplace_back(table.name, n);
        report.rows += n;
      }
      if (to.engine() == Engine::kPostgres) {
        // The ids were inserted explicitly, which does not advance an identity's sequence: set it past them.
        for (const auto& table : tables) {
          if (table.identity == nullptr) continue;
          const std::string name = table.name, id = table.identity;
          SqlQuery(destination, "SELECT setval(pg_get_serial_sequence('" + name + "', '" + id + "'), (SELECT coalesce(max(" +
                                    id + "), 0) FROM " + name + ") + 1, false)")
              .Run();
        }
      }
    });
  });
  // Record by record, both read again: what `to` now holds is what `from` holds.
  from.Read([&](SqlSession& source) {
    to.Read([&](SqlSession& destination) {
      for (const auto& table : tables) {
        std::string names;
        for (std::size_t i = 0; i < table.columns.size(); ++i) {
          names += (i > 0 ? ", " : "") + std::string(table.columns[i].name);
        }
        const std::string sql = "SELECT " + names + " FROM " + table.name + " ORDER BY " + table.order;
        SqlQuery a(source, sql);
        SqlQuery b(destination, sql);
        for (long row = 0;; ++row) {
          const bool more_a = a.Step(), more_b = b.Step();
          if (more_a != more_b) {
            throw StorageError(ErrorCode::kCorrupt, std::string("verifying the copy: table ") + table.name + " has " +
                                                        (more_a ? "fewer" : "more") + " rows in " + to.location() +
                                                        " than in " + from.location());
          }
          if (!more_a) break;
          for (std::size_t i = 0; i < table.columns.size(); ++i) {
            if (!SameValue(a, b, static_cast<int>(i), table.columns[i].kind)) {
              throw StorageError(ErrorCode::kCorrupt, std::string("verifying the copy: table ") + table.name +
                                                          ", row " + std::to_string(row + 1) + " in key order, column " +
                                                          table.columns[i].name + " differs");
            }
          }
        }
      }
    });
  });
  return report;
}

}  // namespace skill::storage
