#include "storage/versioned_store.h"

#include "storage/blob.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/sql.h"
#include "storage/validation.h"
#include "storage/write_generation.h"

namespace skill::storage {
namespace {

using Session = internal::SqlSession;
using internal::CountWriteOnExit;
using Query = internal::SqlQuery;

// The SQL of one kind of versioned record, with its table names filled in once.
struct VersionedSql {
  const char* noun;
  std::string head_exists;
  std::string insert_head;
  std::string next_version;
  std::string insert_version;
  std::string select_version;
  std::string select_served;
  std::string resolve_version;
  std::string resolve_served;
  std::string head_state;
  std::string list;
  std::string versions;
  std::string pin;
  std::string remove;

  std::string remember_deleted;

  VersionedSql(const char* noun_, const std::string& head, const std::string& versions_table,
               const std::string& deleted)
      : noun(noun_) {
    head_exists = "SELECT last_version, pinned_version FROM " + head + " WHERE name = ?1";
    // A new head goes on from the last number a deleted name of the same spelling handed out (schema v3).
    insert_head = "INSERT INTO " + head + " (name, last_version) VALUES (?1, coalesce((SELECT last_version FROM " +
                  deleted + " WHERE name = ?1), 0)) ON CONFLICT (name) DO NOTHING";
    next_version = "UPDATE " + head + " SET last_version = last_version + 1 WHERE name = ?1 RETURNING last_version";
    insert_version = "INSERT INTO " + versions_table + " (name, version, created_at, record) VALUES (?1, ?2, ?3, ?4)";
    select_version = "SELECT record FROM " + versions_table + " WHERE name = ?1 AND version = ?2";
    select_served = "SELECT v.record FROM " + head + " h JOIN " + versions_table +
                    " v ON v.name = h.name AND v.version = coalesce(h.pinned_version, h.last_version) "
                    "WHERE h.name = ?1";
    // The served version's number and created_at: the record blob is not read.
    resolve_version = "SELECT version, created_at FROM " + versions_table + " WHERE name = ?1 AND version = ?2";
    resolve_served = "SELECT v.version, v.created_at FROM " + head + " h JOIN " + versions_table +
                     " v ON v.name = h.name AND v.version = coalesce(h.pinned_version, h.last_version) "
                     "WHERE h.name = ?1";
    head_state = head_exists;
    list = "SELECT h.name, h.last_version, coalesce(h.pinned_version, 0), "
           "(SELECT count(*) FROM " + versions_table + " v WHERE v.name = h.name), "
           "(SELECT v.created_at FROM " + versions_table + " v WHERE v.name = h.name AND v.version = h.last_version) "
           "FROM " + head + " h ORDER BY h.name";
    versions = "SELECT version, created_at FROM " + versions_table + " WHERE name = ?1 ORDER BY version";
    pin = "UPDATE " + head + " SET pinned_version = ?2 WHERE name = ?1";
    remove = "DELETE FROM " + head + " WHERE name = ?1 RETURNING last_version";
    // The head being deleted started from the row's number, so its last_version is never smaller.
    remember_deleted = "INSERT INTO " + deleted + " (name, last_version) VALUES (?1, ?2) "
                       "ON CONFLICT (name) DO UPDATE SET last_version = excluded.last_version";
  }
};

template <typename Record>
const VersionedSql& Sql();

template <>
const VersionedSql& Sql<v1::Skill>() {
  static const VersionedSql sql("skill", "skills", "skill_versions", "deleted_skills");
  return sql;
}

template <>
const VersionedSql& Sql<v1::Task>() {
  static const VersionedSql sql("task", "tasks", "task_versions", "deleted_tasks");
  return sql;
}

std::string Named(const VersionedSql& sql, const std::string& name) {
  return std::string(sql.noun) + " " + Quoted(name);
}

std::string Named(const VersionedSql& sql, const std::string& name, std::uint32_t version) {
  return Named(sql, name) + " version " + std::to_string(version);
}

struct HeadState {
  bool exists = false;
  std::uint32_t last_version = 0;
  std::uint32_t pinned_version = 0;
};

HeadState ReadHead(Session& c, const VersionedSql& sql, const std::string& name) {
  HeadState state;
  Query select(c, sql.head_state);
  select.BindText(1, name);
  if (select.Step()) {
    state.exists = true;
    state.last_version = static_cast<std::uint32_t>(select.Int(0));
    state.pinned_version = select.IsNull(1) ? 0 : static_cast<std::uint32_t>(select.Int(1));
  }
  return state;
}

[[noreturn]] void ThrowNameNotFound(const VersionedSql& sql, const std::string& name) {
  throw StorageError(ErrorCode::kNotFound, Named(sql, name) + " not found");
}

[[noreturn]] void ThrowVersionNotFound(const VersionedSql& sql, const std::string& name, std::uint32_t version,
                                       const HeadState& head) {
  if (!head.exists) ThrowNameNotFound(sql, name);
  throw StorageError(ErrorCode::kNotFound, Named(sql, name, version) + " not found (latest is version " +
                                               std::to_string(head.last_version) + ")");
}

}  // namespace

template <typename Record>
std::uint64_t VersionedStore<Record>::generation() const {
  if (database_.shared()) return generation_.fetch_add(1, std::memory_order_acq_rel) + 1;
  return generation_.load(std::memory_order_acquire);
}

template <typename Record>
Record VersionedStore<Record>::Add(Record record) {
  const CountWriteOnExit count(generation_);
  const VersionedSql& sql = Sql<Record>();
  CheckName(std::string(sql.noun) + " name", record.name());
  CheckTimestamp(Named(sql, record.name()), record.created_at());
  if (record.created_at().empty()) record.set_created_at(NowRfc3339());
  database_.Write([&](Session& c) {
    // Twice at most: a concurrent Delete (another replica) can remove the head between the two statements.
    std::uint32_t version = 0;
    for (int attempt = 0; attempt < 2 && version == 0; ++attempt) {
      Query(c, sql.insert_head).BindText(1, record.name()).Run();
      Query next(c, sql.next_version);
      next.BindText(1, record.name());
      if (next.Step()) version = static_cast<std::uint32_t>(next.Int(0));
      next.Run();
    }
    if (version == 0) throw StorageError(ErrorCode::kInternal, Named(sql, record.name()) + ": no head row");
    record.set_version(version);
    // Serialized inside the transaction: the blob carries the version it is stored under.
    const std::string blob = internal::SerializeRecord(record, Named(sql, record.name(), version));
    Query insert(c, sql.insert_version);
    insert.BindText(1, record.name()).BindInt(2, version).BindText(3, record.created_at()).BindBlob(4, blob);
    insert.Run();
  });
  return record;
}

template <typename Record>
Record VersionedStore<Record>::Get(const std::string& name, std::uint32_t version) const {
  const VersionedSql& sql = Sql<Record>();
  Record record;
  database_.Read([&](Session& c) {
    Query select(c, version == 0 ? sql.select_served : sql.select_version);
    select.BindText(1, name);
    if (version != 0) select.BindInt(2, version);
    if (!select.Step()) {
      if (version == 0) ThrowNameNotFound(sql, name);
      ThrowVersionNotFound(sql, name, version, ReadHead(c, sql, name));
    }
    internal::ParseRecord(select.Blob(0), record,
                          version == 0 ? Named(sql, name) + " (served version)" : Named(sql, name, version));
  });
  return record;
}

template <typename Record>
VersionInfo VersionedStore<Record>::Resolve(const std::string& name, std::uint32_t version) const {
  const VersionedSql& sql = Sql<Record>();
  VersionInfo info;
  database_.Read([&](Session& c) {
    Query select(c, version == 0 ? sql.resolve_served : sql.resolve_version);
    select.BindText(1, name);
    if (version != 0) select.BindInt(2, version);
    if (!select.Step()) {
      if (version == 0) ThrowNameNotFound(sql, name);
      ThrowVersionNotFound(sql, name, version, ReadHead(c, sql, name));
    }
    info.version = static_cast<std::uint32_t>(select.Int(0));
    info.created_at = select.Text(1);
  });
  return info;
}

template <typename Record>
std::vector<VersionSummary> VersionedStore<Record>::List() const {
  const VersionedSql& sql = Sql<Record>();
  std::vector<VersionSummary> summaries;
  database_.Read([&](Session& c) {
    Query select(c, sql.list);
    while (select.Step()) {
      VersionSummary& s = summaries.emplace_back();
      s.name = select.Text(0);
      s.latest_version = static_cast<std::uint32_t>(select.Int(1));
      s.pinned_version = static_cast<std::uint32_t>(select.Int(2));
      s.version_count = static_cast<std::uint32_t>(select.Int(3));
      s.latest_created_at = select.Text(4);
    }
  });
  return summaries;
}

template <typename Record>
std::vector<VersionInfo> VersionedStore<Record>::Versions(const std::string& name) const {
  const VersionedSql& sql = Sql<Record>();
  std::vector<VersionInfo> versions;
  database_.Read([&](Session& c) {
    if (!ReadHead(c, sql, name).exists) ThrowNameNotFound(sql, name);
    Query select(c, sql.versions);
    select.BindText(1, name);
    while (select.Step()) {
      versions.push_back({static_cast<std::uint32_t>(select.Int(0)), select.Text(1)});
    }
  });
  return versions;
}

template <typename Record>
void VersionedStore<Record>::Pin(const std::string& name, std::uint32_t version) {
  const CountWriteOnExit count(generation_);
  const VersionedSql& sql = Sql<Record>();
  if (version == 0) {
    throw StorageError(ErrorCode::kInvalidArgument, "cannot pin version 0 of " + Named(sql, name) + ": use Unpin");
  }
  database_.Write([&](Session& c) {
    const HeadState head = ReadHead(c, sql, name);
    if (!head.exists || version > head.last_version) ThrowVersionNotFound(sql, name, version, head);
    // A name learned again after a deletion starts above 1 (schema v3): the versions below it do not exist.
    Query exists(c, sql.resolve_version);
    exists.BindText(1, name).BindInt(2, version);
    if (!exists.Step()) ThrowVersionNotFound(sql, name, version, head);
    exists.Run();
    Query(c, sql.pin).BindText(1, name).BindInt(2, version).Run();
  });
}

template <typename Record>
void VersionedStore<Record>::Unpin(const std::string& name) {
  const CountWriteOnExit count(generation_);
  const VersionedSql& sql = Sql<Record>();
  database_.Write([&](Session& c) {
    Query update(c, sql.pin);
    update.BindText(1, name).BindNull(2).Run();
    if (update.changes() == 0) ThrowNameNotFound(sql, name);
  });
}

template <typename Record>
void VersionedStore<Record>::Delete(const std::string& name) {
  const CountWriteOnExit count(generation_);
  const VersionedSql& sql = Sql<Record>();
  database_.Write([&](Session& c) {
    std::int64_t last_version = 0;
    {
      Query remove(c, sql.remove);
      remove.BindText(1, name);
      if (!remove.Step()) ThrowNameNotFound(sql, name);
      last_version = remove.Int(0);
      remove.Run();
    }
    Query(c, sql.remember_deleted).BindText(1, name).BindInt(2, last_version).Run();
  });
}

template class VersionedStore<v1::Skill>;
template class VersionedStore<v1::Task>;

}  // namespace skill::storage
