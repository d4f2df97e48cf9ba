#include "storage/plan_store.h"

#include <algorithm>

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

bool IsLegacy(const v1::Plan& plan) {
  return !plan.has_header() && !plan.has_columns() &&
         (!plan.id().empty() || plan.points_size() > 0 || plan.gripper_events_size() > 0);
}

// A record stored before issue 16 (the header's fields one by one, one TrajectoryPoint per point) in today's form:
// the header's fields moved into the header, its segments the runs of the points' operation and phase (the old
// points had theirs from the stream's segments), each gripper event's point the one at its time (the nearest),
// the points' t, x, y, z and r as columns (their velocities dropped: readers derive them from the positions, the
// same central differences the old records held).
void FromLegacy(v1::Plan* plan) {
  v1::PlanHeader& h = *plan->mutable_header();
  h.set_plan_id(plan->id());
  h.set_task(plan->task());
  h.set_task_version(plan->task_version());
  h.set_skill(plan->skill());
  h.set_skill_version(plan->skill_version());
  h.mutable_goals()->Swap(plan->mutable_goals());
  h.set_points(static_cast<std::uint32_t>(plan->points_size()));
  h.mutable_gripper_events()->Swap(plan->mutable_gripper_events());
  h.set_dt(plan->dt());
  h.set_robot_model(plan->robot_model());
  h.mutable_arm_checks()->Swap(plan->mutable_arm_checks());
  const int n = plan->points_size();
  v1::TrajectoryChunk& c = *plan->mutable_columns();
  for (auto* column : {c.mutable_t(), c.mutable_x(), c.mutable_y(), c.mutable_z(), c.mutable_r()}) column->Reserve(n);
  for (int i = 0; i < n; ++i) {
    const v1::TrajectoryPoint& p = plan->points(i);
    c.add_t(p.t());
    c.add_x(p.position().x());
    c.add_y(p.position().y());
    c.add_z(p.position().z());
    c.add_r(p.r());
    v1::TrajectorySegment* last = h.segments_size() > 0 ? h.mutable_segments(h.segments_size() - 1) : nullptr;
    if (last != nullptr && last->operation() == p.operation() && last->phase() == p.phase()) {
      last->set_last(static_cast<std::uint32_t>(i));
      continue;
    }
    v1::TrajectorySegment* s = h.add_segments();
    s->set_operation(p.operation());
    s->set_phase(p.phase());
    s->set_first(static_cast<std::uint32_t>(i));
    s->set_last(static_cast<std::uint32_t>(i));
  }
  for (v1::GripperEvent& e : *h.mutable_gripper_events()) {
    if (n == 0) break;
    const double* t = c.t().data();
    const double* at = std::lower_bound(t, t + n, e.t());
    std::ptrdiff_t i = at - t;
    if (i == n || (i > 0 && e.t() - t[i - 1] <= t[i] - e.t())) --i;
    e.set_point(static_cast<std::uint32_t>(i));
  }
  plan->clear_id();
  plan->clear_task();
  plan->clear_task_version();
  plan->clear_skill();
  plan->clear_skill_version();
  plan->clear_goals();
  plan->clear_dt();
  plan->clear_points();
  plan->clear_robot_model();
}

}  // namespace

v1::Plan PlanStore::Add(v1::Plan plan) {
  // One form is written (header and columns); the one before issue 16 is only read (Get).
  if (!plan.id().empty() || plan.points_size() > 0) {
    throw StorageError(ErrorCode::kInvalidArgument,
                       Named(plan.id().empty() ? plan.header().plan_id() : plan.id()) +
                           ": in the form before issue 16 (id " + Quoted(plan.id()) + ", " +
                           std::to_string(plan.points_size()) + " points), which is read only; give header and columns");
  }
  const std::string& id = plan.header().plan_id();
  CheckName("plan id", id);
  CheckTimestamp(Named(id), plan.created_at());
  if (plan.created_at().empty()) plan.set_created_at(NowRfc3339());
  const std::string blob = internal::SerializeRecord(plan, Named(id));
  database_.Write([&](Session& c) {
    if (PlanExists(c, id)) throw StorageError(ErrorCode::kAlreadyExists, Named(id) + " already exists");
    Query insert(c,
                 "INSERT INTO plans (id, task, task_version, skill, skill_version, created_at, record) "
                 "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    const v1::PlanHeader& h = plan.header();
    insert.BindText(1, id)
        .BindText(2, h.task())
        .BindInt(3, h.task_version())
        .BindText(4, h.skill())
        .BindInt(5, h.skill_version())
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
  if (IsLegacy(plan)) FromLegacy(&plan);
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
