#include "storage/plan_store.h"

#include "storage/blob.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/sql.h"
#include "storage/validation.h"

namespace skill::storage {
namespace {
using Session = internal::SqlSession;
using Query = internal::SqlQuery;

std::string Named(const std::string& id) { return "plan " + Quoted(id); }

bool PlanExists(Session& c, const std::string& id) {
  Query select(c, "SELECT 1 FROM plans WHERE id = ?1");
  select.BindText(1, id);
  return select.Step();
}

// The rows of a `SELECT id, record FROM execution_reports ...`, in their order.
void ReadReports(Query& select, std::vector<v1::ExecutionReport>& reports) {
  while (select.Step()) {
    internal::ParseRecord(select.Blob(1), reports.emplace_back(), "execution report " + std::to_string(select.Int(0)));
  }
}

}  // namespace

v1::Plan PlanStore::Add(v1::Plan plan) {
  CheckName("plan id", plan.id());
  CheckTimestamp(Named(plan.id()), plan.created_at());
  if (plan.created_at().empty()) plan.set_created_at(NowRfc3339());
  const std::string blob = internal::SerializeRecord(plan, Named(plan.id()));
  database_.Write([&](Session& c) {
    if (PlanExists(c, plan.id())) throw StorageError(ErrorCode::kAlreadyExists, Named(plan.id()) + " already exists");
    Query insert(c,
                 "INSERT INTO plans (id, task, task_version, skill, skill_version, created_at, record) "
                 "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    insert.BindText(1, plan.id())
        .BindText(2, plan.task())
        .BindInt(3, plan.task_version())
        .BindText(4, plan.skill())
        .BindInt(5, plan.skill_version())
        .BindText(6, plan.created_at())
        .BindBlob(7, blob)
        .Run();
  });
  return plan;
}

v1::Plan PlanStore::Get(const std::string& id) const {
  v1::Plan plan;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT record FROM plans WHERE id = ?1");
    select.BindText(1, id);
    if (!select.Step()) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
    internal::ParseRecord(select.Blob(0), plan, Named(id));
  });
  return plan;
}

void PlanStore::Delete(const std::string& id) {
  database_.Write([&](Session& c) {
    Query remove(c, "DELETE FROM plans WHERE id = ?1");
    remove.BindText(1, id).Run();
    if (remove.changes() == 0) throw StorageError(ErrorCode::kNotFound, Named(id) + " not found");
  });
}

v1::ExecutionReport ExecutionStore::Add(v1::ExecutionReport report) {
  const std::string what = "execution report of " + Named(report.plan_id());
  CheckTimestamp(what, report.created_at());
  if (report.created_at().empty()) report.set_created_at(NowRfc3339());
  report.set_id(0);
  // Checked against the size the record will have with its id (at most 10 more bytes).
  CheckRecordBytes(what, report.ByteSizeLong() + 16);
  database_.Write([&](Session& c) {
    if (!PlanExists(c, report.plan_id())) {
      throw StorageError(ErrorCode::kNotFound, what + ": " + Named(report.plan_id()) + " not found");
    }
    // The id is the row's: take the next one first, so the blob carries the id it is stored under.
    std::int64_t id = 0;
    {
      Query insert(c,
                   "INSERT INTO execution_reports (plan_id, cell, created_at, record) VALUES (?1, ?2, ?3, ?4) RETURNING id");
      insert.BindText(1, report.plan_id()).BindText(2, report.cell()).BindText(3, report.created_at()).BindBlob(4, "");
      if (!insert.Step()) throw StorageError(ErrorCode::kInternal, what + ": the insert returned no id");
      id = insert.Int(0);
      insert.Run();
    }
    report.set_id(static_cast<std::uint64_t>(id));
    const std::string blob = internal::SerializeRecord(report, "execution report " + std::to_string(id));
    Query update(c, "UPDATE execution_reports SET record = ?2 WHERE id = ?1");
    update.BindInt(1, id).BindBlob(2, blob).Run();
  });
  return report;
}

std::vector<v1::ExecutionReport> ExecutionStore::ListForPlan(const std::string& plan_id) const {
  std::vector<v1::ExecutionReport> reports;
  database_.Read([&](Session& c) {
    if (!PlanExists(c, plan_id)) throw StorageError(ErrorCode::kNotFound, Named(plan_id) + " not found");
    Query select(c, "SELECT id, record FROM execution_reports WHERE plan_id = ?1 ORDER BY id");
    select.BindText(1, plan_id);
    ReadReports(select, reports);
  });
  return reports;
}

std::vector<v1::ExecutionReport> ExecutionStore::ListAll() const {
  std::vector<v1::ExecutionReport> reports;
  database_.Read([&](Session& c) {
    Query select(c, "SELECT id, record FROM execution_reports ORDER BY id");
    ReadReports(select, reports);
  });
  return reports;
}

}  // namespace skill::storage
