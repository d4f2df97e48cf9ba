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
  const int n = plan.points_size();
  if (n == 0) throw PlanError("plan " + plan.id() + ": no points");
  TaskPlan out;
  out.id = plan.id();
  out.tool.t.resize(n);
  out.tool.pose.resize(n, 4);
  out.operation.resize(static_cast<std::size_t>(n));
  double previous_yaw = 0.0;
  for (int i = 0; i < n; ++i) {
    const v1::TrajectoryPoint& p = plan.points(i);
    // Unwrap: the tool's yaw matters modulo 2 pi, and the IK keeps R continuous from a continuous yaw. NaN
    // stays NaN for the checks to name.
    double yaw = p.r();
    if (i > 0 && std::isfinite(yaw) && std::isfinite(previous_yaw)) {
      yaw -= 2.0 * kPi * std::round((yaw - previous_yaw) / (2.0 * kPi));
    }
    previous_yaw = yaw;
    out.tool.t(i) = p.t();
    out.tool.pose.row(i) << p.position().x(), p.position().y(), p.position().z(), yaw;
    if (p.operation() == 0) {
      throw PlanError("plan " + plan.id() + ": point " + std::to_string(i) + " (t = " + Num(p.t()) +
                      " s) belongs to no operation (operation 0)");
    }
    const int op = static_cast<int>(p.operation());
    out.operation[static_cast<std::size_t>(i)] = op;
    if (out.operations.empty() || out.operations.back() != op) {
      if (std::find(out.operations.begin(), out.operations.end(), op) != out.operations.end()) {
        throw PlanError("plan " + plan.id() + ": point " + std::to_string(i) + " (t = " + Num(p.t()) +
                        " s) returns to operation " + std::to_string(op) + " after another one");
      }
      out.operations.push_back(op);
    }
  }
  const double dt = plan.dt() > 0.0 ? plan.dt() : (n > 1 ? (plan.points(n - 1).t() - plan.points(0).t()) / (n - 1) : 0.0);
  for (int k = 0; k < plan.gripper_events_size(); ++k) {
    const v1::GripperEvent& e = plan.gripper_events(k);
    PlanEvent event;
    event.t = e.t();
    event.operation = static_cast<int>(e.operation());
    switch (e.action()) {
      case v1::GRIPPER_CLOSE: event.command = GripperCommand::kClose; break;
      case v1::GRIPPER_OPEN: event.command = GripperCommand::kOpen; break;
      default:
        throw PlanError("plan " + plan.id() + ": gripper event " + std::to_string(k) + " (t = " + Num(e.t()) +
                        " s) has no action (" + std::to_string(static_cast<int>(e.action())) + ")");
    }
    // The point nearest the event's time (times increase where the checks pass; search them all anyway).
    Eigen::Index best = 0;
    for (Eigen::Index i = 1; i < n; ++i) {
      if (std::abs(out.tool.t(i) - e.t()) < std::abs(out.tool.t(best) - e.t())) best = i;
    }
    // The server puts events on points' times exactly; allow for rounding only.
    if (!std::isfinite(e.t()) || !(std::abs(out.tool.t(best) - e.t()) <= std::max(1e-6, 1e-3 * dt))) {
      throw PlanError("plan " + plan.id() + ": gripper event " + std::to_string(k) + " (" +
                      GripperCommandName(event.command) + ", t = " + Num(e.t()) +
                      " s) falls on no plan point (the nearest is point " + std::to_string(best) + " at t = " +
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
