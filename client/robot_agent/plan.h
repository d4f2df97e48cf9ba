// The robot agent's view of a task plan: reading the PlanTask stream (the one place that knows the points'
// wire format) and turning the plan into the tool trajectory and gripper events the execution checks.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <grpcpp/support/sync_stream.h>

#include "client/skill_client.h"
#include "robot/scara.h"
#include "learning/skill_learner.h"
#include "skill/v1/service.pb.h"

namespace skill::robot_agent {

/// A plan the agent cannot execute as given (bad stream, events off the points, a refused check). The message
/// names the point, time and value; `details` holds one line per violation when there are several.
class PlanError : public std::runtime_error {
 public:
  explicit PlanError(const std::string& message, std::vector<std::string> details = {})
      : std::runtime_error(message), details_(std::move(details)) {}
  const std::vector<std::string>& details() const { return details_; }

 private:
  std::vector<std::string> details_;
};

/// Reads a whole PlanTask stream (client/skill_client.h; skillctl's plan reads it the same way).
using client::ReadPlan;

/// A gripper command at a plan point.
enum class GripperCommand { kNone, kOpen, kClose };

/// "none", "open" or "close".
const char* GripperCommandName(GripperCommand command);

/// A gripper event of the plan, attached to the plan point at its time.
struct PlanEvent {
  double t = 0.0;             ///< s from the plan's start
  GripperCommand command = GripperCommand::kNone;
  int operation = 0;          ///< 1-based, as the plan numbers it
  Eigen::Index point = 0;     ///< the plan point at t
};

/// What the execution needs of a plan.
struct TaskPlan {
  std::string id;
  /// t, and pose rows (x, y, z, yaw): the plan's points, yaw unwrapped (consecutive yaws differ by < pi).
  learning::ToolTrajectory tool;
  std::vector<int> operation;    ///< per point, the 1-based operation it belongs to
  std::vector<PlanEvent> events; ///< in time order
  std::vector<int> operations;   ///< the operations in the order they run
};

/// The plan as a TaskPlan. Throws PlanError if it has no points, a point has no operation, the operations
/// are not contiguous runs, or a gripper event has no action or its time is not a plan point's (within
/// max(1 us, dt / 1000)).
TaskPlan TaskPlanFromProto(const v1::Plan& plan);

/// The plan of a task planned in-process (learning::GenerateTask with its tool yaw, task.yaw, one per row): the
/// same TaskPlan the agent reads from the server's stream of that plan. For offline checks and reports. Throws
/// PlanError if task.yaw has another size than the trajectory or a gripper event falls on no row (by its row, or
/// when that is not known by its time).
TaskPlan TaskPlanFromTask(const learning::TaskTrajectory& task, const std::string& id);

/// The part of `plan` that executes operation `operation` alone: its rows (from the point where it starts,
/// the previous operation's last, to its last), its events re-indexed, times unchanged. Throws PlanError if
/// the plan has no such operation.
TaskPlan OperationPlan(const TaskPlan& plan, int operation);

}  // namespace skill::robot_agent
