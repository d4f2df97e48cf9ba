// Feasibility shaping (issue 14): an operation that fails the arm check is pulled inside the region its branch can
// follow (ShapeOperation) and checked again (PlanTaskOnArm). Split from arm_check.cc, which decides; this file
// changes a plan.
#include "robot/arm_check.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "learning/metrics.h"

namespace skill::learning {
namespace {

// The soft clamp of ShapingParams: identity below hi - w, then hi - w exp(-(x - hi + w) / w) (C1, < hi).
double SoftUpper(double x, double hi, double w) {
  const double knee = hi - w;
  return x <= knee ? x : hi - w * std::exp(-(x - knee) / w);
}
double SoftLower(double x, double lo, double w) { return -SoftUpper(-x, -lo, w); }

double Smoothstep(double u) {
  u = std::clamp(u, 0.0, 1.0);
  return u * u * (3.0 - 2.0 * u);
}

// The first and last rows of `operation` (the first is the previous operation's last, where it starts).
std::pair<Eigen::Index, Eigen::Index> OperationRows(const TaskTrajectory& task, int operation) {
  Eigen::Index first = task.trajectory.size(), last = -1;
  for (const TaskSegment& s : task.segments) {
    if (s.operation != operation) continue;
    first = std::min(first, s.first_row);
    last = std::max(last, s.last_row);
  }
  return {first, last};
}

}  // namespace

void ShapeOperation(TaskTrajectory* task, int operation, Elbow elbow, const ScaraLimits& limits,
                    const ShapingParams& params) {
  const double l1 = limits.link1_m, l2 = limits.link2_m;
  const double outer = limits.max_reach_m() - params.outer_margin_m;
  const double j1_hi = limits.j1_max_rad - params.j1_margin_rad;
  Positions& x = task->trajectory.x;
  for (const TaskSegment& s : task->segments) {
    if (s.operation != operation) continue;
    const Eigen::Vector2d a = x.row(s.first_row).head<2>().transpose(), b = x.row(s.last_row).head<2>().transpose();
    // Rows strictly inside the segment (its end rows are shared with the neighbours and stay).
    for (Eigen::Index i = s.first_row + 1; i < s.last_row; ++i) {
      const Eigen::Vector2d p = x.row(i).head<2>().transpose();
      const double fade = Smoothstep(std::min((p - a).norm(), (p - b).norm()) / params.fade_m);
      if (fade <= 0.0) continue;
      const double d = p.norm(), theta = std::atan2(p.y(), p.x());
      double d2 = SoftUpper(d, outer, params.outer_width_m);
      d2 = SoftLower(d2, params.inner_m, params.inner_width_m);
      // J1 = theta - sign * beta(d) on this branch (J2 = sign * acos(...)); keep it within +-j1_hi.
      const double c2 = std::clamp((d2 * d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2), -1.0, 1.0);
      const double sign = elbow == Elbow::kRight ? 1.0 : -1.0;
      const double q2 = sign * std::acos(c2);
      const double beta = std::atan2(l2 * std::sin(q2), l1 + l2 * std::cos(q2));
      double j1 = theta - beta;
      j1 = SoftUpper(j1, j1_hi, params.j1_width_rad);
      j1 = SoftLower(j1, -j1_hi, params.j1_width_rad);
      const double theta2 = j1 + beta;
      const Eigen::Vector2d shaped(d2 * std::cos(theta2), d2 * std::sin(theta2));
      x.row(i).head<2>() = (p + fade * (shaped - p)).transpose();
    }
  }
}

std::vector<OperationArmCheck> PlanTaskOnArm(TaskTrajectory* task, const Eigen::VectorXd& yaw,
                                             const RobotProfile& profile) {
  std::vector<OperationArmCheck> checks = CheckTaskOnArm(*task, yaw, profile);
  for (OperationArmCheck& check : checks) {
    if (check.feasible) continue;
    const auto [first, last] = OperationRows(*task, check.operation);
    const Positions raw = task->trajectory.x.middleRows(first, last - first + 1);
    bool done = false;
    for (int strength = 0; strength < 3 && !done; ++strength) {
      ShapingParams params;
      params.j1_margin_rad *= 1 << strength;
      params.outer_margin_m *= 1 << strength;
      for (Elbow elbow : {Elbow::kRight, Elbow::kLeft}) {
        if (!(elbow == Elbow::kRight ? profile.allow_right : profile.allow_left)) continue;
        ShapeOperation(task, check.operation, elbow, profile.limits, params);
        // Only this operation's rows matter: check a task of them alone.
        TaskTrajectory one;
        one.trajectory.t = task->trajectory.t.segment(first, last - first + 1);
        one.trajectory.x = task->trajectory.x.middleRows(first, last - first + 1);
        for (TaskSegment s : task->segments) {
          if (s.operation != check.operation) continue;
          s.first_row -= first;
          s.last_row -= first;
          one.segments.push_back(s);
        }
        for (const GripperEvent& e : task->gripper) {
          if (e.operation != check.operation) continue;
          GripperEvent moved = e;
          if (moved.row >= 0) moved.row -= first;
          one.gripper.push_back(moved);
        }
        RobotProfile branch = profile;
        branch.allow_left = elbow == Elbow::kLeft;
        branch.allow_right = elbow == Elbow::kRight;
        const OperationArmCheck again = CheckTaskOnArm(one, yaw.segment(first, last - first + 1), branch).front();
        if (again.feasible) {
          OperationArmCheck shaped = again;
          shaped.shaped = true;
          for (const TaskSegment& s : one.segments) {
            const Eigen::Index rows = s.last_row - s.first_row + 1;
            if (rows >= 2) {
              shaped.similarity[static_cast<std::size_t>(s.phase)] =
                  Similarity(one.trajectory.x.middleRows(s.first_row, rows), raw.middleRows(s.first_row, rows));
            }
          }
          shaped.max_shift_m = (one.trajectory.x - raw).rowwise().norm().maxCoeff();
          check = shaped;
          done = true;
          break;
        }
        task->trajectory.x.middleRows(first, last - first + 1) = raw;  // undo, try the next
      }
    }
  }
  return checks;
}

}  // namespace skill::learning
