// INTERNAL to storage/: every record of one library copied into another, engine to engine, ids and versions kept
// (PostgreSQL's Backup into a SQLite file; later `skill-server migrate` the other way).
#pragma once

#include <functional>

#include "storage/sql.h"

namespace skill::storage::internal {

/// Copies every row of every table of the schema (SchemaVersion()) from `from` into the empty library `to`,
/// parents before children, inside the caller's transactions (one snapshot of `from`). `progress` (may be
/// empty) is called after every `rows_per_step` rows and at the end with the rows still to copy and the total.
/// Throws StorageError.
void CopyRecords(SqlSession& from, SqlSession& to, int rows_per_step,
                 const std::function<void(int remaining, int total)>& progress);

}  // namespace skill::storage::internal
