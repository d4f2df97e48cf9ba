#include "storage/copy.h"

#include <algorithm>
#include <string>
#include <vector>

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
};

// Schema version 3, parents first (skills before skill_versions, plans before execution_reports).
const std::vector<Table>& Tables() {
  static const std::vector<Table> tables = {
      {"demonstrations",
       {{"id", 'i'}, {"skill", 't'}, {"frame", 'i'}, {"units", 't'}, {"rate_hz", 'r'}, {"source", 't'},
        {"sample_count", 'i'}, {"created_at", 't'}, {"samples", 'b'}, {"content_sha256", 't'}, {"up_x", 'r'},
        {"up_y", 'r'}, {"up_z", 'r'}}},
      {"skills", {{"name", 't'}, {"last_version", 'i'}, {"pinned_version", 'i'}}},
      {"skill_versions", {{"name", 't'}, {"version", 'i'}, {"created_at", 't'}, {"record", 'b'}}},
      {"tasks", {{"name", 't'}, {"last_version", 'i'}, {"pinned_version", 'i'}}},
      {"task_versions", {{"name", 't'}, {"version", 'i'}, {"created_at", 't'}, {"record", 'b'}}},
      {"calibrations", {{"id", 'i'}, {"name", 't'}, {"created_at", 't'}, {"record", 'b'}}},
      {"plans",
       {{"id", 't'}, {"task", 't'}, {"task_version", 'i'}, {"skill", 't'}, {"skill_version", 'i'}, {"created_at", 't'},
        {"record", 'b'}}},
      {"execution_reports", {{"id", 'i'}, {"plan_id", 't'}, {"cell", 't'}, {"created_at", 't'}, {"record", 'b'}}},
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
