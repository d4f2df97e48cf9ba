// Plans (whole-task trajectories as the server computed them, by the id the server gave them) and the
// execution reports cells send about them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "skill/v1/skill.pb.h"

namespace skill::storage {

class Database;

/// Thread-safe; every method throws StorageError naming the plan.
class PlanStore {
 public:
  explicit PlanStore(Database& database) : database_(database) {}

  /// Stores `plan` (its header and columns as PlanTask streamed them) durably under plan.header().plan_id() and
  /// returns it as stored (`created_at` set to now unless given). kAlreadyExists if a plan with that id exists.
  /// Preconditions (kInvalidArgument otherwise): the plan is in today's form (the old form's id and points empty:
  /// that form is read, never written); the id is a valid name (CheckName); the record serializes within
  /// kMaxRecordBytes.
  v1::Plan Add(v1::Plan plan);

  /// The plan `id`, in today's form also when it was stored in the one before issue 16 (id, points, ...); kNotFound if
  /// there is none.
  v1::Plan Get(const std::string& id) const;

  /// Deletes plan `id` and its execution reports; kNotFound if there is none.
  void Delete(const std::string& id);

 private:
  Database& database_;
};

/// Thread-safe; every method throws StorageError naming the report or its plan.
class ExecutionStore {
 public:
  explicit ExecutionStore(Database& database) : database_(database) {}

  /// Stores `report` durably and returns it as stored: `id` assigned here (never reused), `created_at`
  /// set to now unless given. kNotFound if its plan does not exist. Precondition: the record serializes
  /// within kMaxRecordBytes.
  v1::ExecutionReport Add(v1::ExecutionReport report);

  /// The reports of plan `plan_id`, oldest first; kNotFound if the plan does not exist.
  std::vector<v1::ExecutionReport> ListForPlan(const std::string& plan_id) const;

  /// Every report of every plan, oldest first.
  std::vector<v1::ExecutionReport> ListAll() const;

 private:
  Database& database_;
};

}  // namespace skill::storage
