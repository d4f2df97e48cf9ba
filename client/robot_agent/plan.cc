#include "client/robot_agent/plan.h"

#include <algorithm>
#include <cmath>
#include <sstream>


namespace skill::robot_agent {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::string Num(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

}  // namespace

const char* GripperCommandName(GripperCommand command) {
  switch (command) {
    case GripperCommand::kNone: return "none";
    case GripperCommand::kOpen: return "open";
    case GripperCommand::kClose: return "close";
  }
  return "?";
}

TaskPlan TaskPlanFromProto(const v1::Plan& plan) {
  const v1::PlanHeader& h = plan.header();
  const v1::TrajectoryChunk& c = plan.columns();
  const int n = c.t_size();
  const std::string& id = h.plan_id();
  if (n == 0) throw PlanError("plan " + id + ": no points");
  if (c.x_size() != n || c.y_size() != n || c.z_size() != n || (c.r_size() != 0 && c.r_size() != n)) {
    throw PlanError("plan " + id + ": columns of " + std::to_string(c.x_size()) + ", " + std::to_string(c.y_size()) +
                    ", " + std::to_string(c.z_size()) + " and " + std::to_string(c.r_size()) +
                    " values of x, y, z and r for " + std::to_string(n) + " of t");
  }
  TaskPlan out;
  out.id = id;
  // The columns straight into the tool trajectory.
  out.tool.t = Eigen::Map<const Eigen::VectorXd>(c.t().data(), n);
  out.tool.pose.resize(n, 4);
  out.tool.pose.col(0) = Eigen::Map<const Eigen::VectorXd>(c.x().data(), n);
  out.tool.pose.col(1) = Eigen::Map<const Eigen::VectorXd>(c.y().data(), n);
  out.tool.pose.col(2) = Eigen::Map<const Eigen::VectorXd>(c.z().data(), n);
  if (c.r_size() == n) {
    // Unwrap: the tool's yaw matters modulo 2 pi, and the IK keeps R continuous from a continuous yaw. NaN stays
    // NaN for the checks to name.
    double previous_yaw = 0.0;
    for (int i = 0; i < n; ++i) {
      double yaw = c.r(i);
      if (i > 0 && std::isfinite(yaw) && std::isfinite(previous_yaw)) {
        yaw -= 2.0 * kPi * std::round((yaw - previous_yaw) / (2.0 * kPi));
      }
      previous_yaw = yaw;
      out.tool.pose(i, 3) = yaw;
    }
  } else {
    out.tool.pose.col(3).setZero();
  }
  // Each point's operation from the header's segments (in order, each point in one).
  out.operation.assign(static_cast<std::size_t>(n), 0);
  for (const v1::TrajectorySegment& s : h.segments()) {
    for (std::uint64_t i = s.first(); i <= s.last() && i < static_cast<std::uint64_t>(n); ++i) {
      out.operation[static_cast<std::size_t>(i)] = static_cast<int>(s.operation());
    }
  }
  for (int i = 0; i < n; ++i) {
    const int op = out.operation[static_cast<std::size_t>(i)];
    if (op == 0) {
      throw PlanError("plan " + id + ": point " + std::to_string(i) + " (t = " + Num(c.t(i)) +
                      " s) belongs to no operation (operation 0)");
    }
    if (out.operations.empty() || out.operations.back() != op) {
      if (std::find(out.operations.begin(), out.operations.end(), op) != out.operations.end()) {
        throw PlanError("plan " + id + ": point " + std::to_string(i) + " (t = " + Num(c.t(i)) +
                        " s) returns to operation " + std::to_string(op) + " after another one");
      }
      out.operations.push_back(op);
    }
  }
  const double dt = h.dt() > 0.0 ? h.dt() : (n > 1 ? (c.t(n - 1) - c.t(0)) / (n - 1) : 0.0);
  for (int k = 0; k < h.gripper_events_size(); ++k) {
    const v1::GripperEvent& e = h.gripper_events(k);
    PlanEvent event;
    event.t = e.t();
    event.operation = static_cast<int>(e.operation());
    switch (e.action()) {
      case v1::GRIPPER_CLOSE: event.command = GripperCommand::kClose; break;
      case v1::GRIPPER_OPEN: event.command = GripperCommand::kOpen; break;
      default:
        throw PlanError("plan " + id + ": gripper event " + std::to_string(k) + " (t = " + Num(e.t()) +
                        " s) has no action (" + std::to_string(static_cast<int>(e.action())) + ")");
    }
    // The event's point as the plan gives it; without one, the point nearest its time.
    Eigen::Index best = 0;
    if (e.has_point() && e.point() < static_cast<std::uint32_t>(n)) {
      best = static_cast<Eigen::Index>(e.point());
    } else {
      for (Eigen::Index i = 1; i < n; ++i) {
        if (std::abs(out.tool.t(i) - e.t()) < std::abs(out.tool.t(best) - e.t())) best = i;
      }
    }
    // The server puts events on points' times exactly; allow for rounding only.
    if (!std::isfinite(e.t()) || !(std::abs(out.tool.t(best) - e.t()) <= std::max(1e-6, 1e-3 * dt))) {
      throw PlanError("plan " + id + ": gripper event " + std::to_string(k) + " (" +
                      GripperCommandName(event.command) + ", t = " + Num(e.t()) + " s) falls on no plan point (" +
                      (e.has_point() ? "its point " : "the nearest is point ") + std::to_string(best) + " at t = " +
                      Num(out.tool.t(best)) + " s, dt " + Num(dt) + " s)");
    }
    event.point = best;
    out.events.push_back(event);
  }
  std::stable_sort(out.events.begin(), out.events.end(),
                   [](const PlanEvent& a, const PlanEvent& b) { return a.point < b.point; });
  return out;
}

TaskPlan TaskPlanFromTask(const learning::TaskTrajectory& task, const std::string& id) {
  const Eigen::VectorXd& yaw = task.yaw;
  const Eigen::Index n = task.trajectory.size();
  if (n == 0 || yaw.size() != n) {
    throw PlanError("plan " + id + ": " + std::to_string(n) + " points but " + std::to_string(yaw.size()) + " yaws");
  }
  TaskPlan out;
  out.id = id;
  out.tool.t = task.trajectory.t;
  out.tool.pose.resize(n, 4);
  out.tool.pose.leftCols<3>() = task.trajectory.x;
  out.tool.pose.col(3) = yaw;
  out.operation.assign(static_cast<std::size_t>(n), 0);
  // Each segment's first row repeats the previous segment's last: the later segment's operation owns it only
  // when it is the segment's own first sample (the task's very first row).
  for (const learning::TaskSegment& s : task.segments) {
    for (Eigen::Index i = s.first_row; i <= s.last_row; ++i) {
      if (out.operation[static_cast<std::size_t>(i)] == 0) out.operation[static_cast<std::size_t>(i)] = s.operation;
    }
    if (out.operations.empty() || out.operations.back() != s.operation) out.operations.push_back(s.operation);
  }
  for (const learning::GripperEvent& e : task.gripper) {
    Eigen::Index best = e.row;
    if (best < 0 || best >= n) {  // not known by row: the row at its time
      best = 0;
      for (Eigen::Index i = 1; i < n; ++i) {
        if (std::abs(out.tool.t(i) - e.t) < std::abs(out.tool.t(best) - e.t)) best = i;
      }
    }
    if (!(std::abs(out.tool.t(best) - e.t) <= 1e-6)) {
      throw PlanError("plan " + id + ": gripper event at t = " + Num(e.t) + " s falls on no point");
    }
    PlanEvent event;
    event.t = e.t;
    event.command = e.action == learning::GripperAction::kClose ? GripperCommand::kClose : GripperCommand::kOpen;
    event.operation = e.operation;
    event.point = best;
    out.events.push_back(event);
  }
  return out;
}

TaskPlan OperationPlan(const TaskPlan& plan, int operation) {
  Eigen::Index first = -1, last = -1;
  for (std::size_t i = 0; i < plan.operation.size(); ++i) {
    if (plan.operation[i] != operation) continue;
    if (first < 0) first = static_cast<Eigen::Index>(i);
    last = static_cast<Eigen::Index>(i);
  }
  if (first < 0) throw PlanError("plan " + plan.id + ": no operation " + std::to_string(operation));
  if (first > 0) --first;  // the operation starts where the previous one ended
  TaskPlan out;
  out.id = plan.id + "/op" + std::to_string(operation);
  const Eigen::Index n = last - first + 1;
  out.tool.t = plan.tool.t.segment(first, n);
  out.tool.pose = plan.tool.pose.middleRows(first, n);
  out.operation.assign(static_cast<std::size_t>(n), operation);
  out.operations = {operation};
  for (const PlanEvent& e : plan.events) {
    if (e.operation != operation) continue;
    PlanEvent moved = e;
    moved.point = e.point - first;
    out.events.push_back(moved);
  }
  return out;
}

}  // namespace skill::robot_agent
