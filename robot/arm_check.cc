#include "robot/arm_check.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"
#include "learning/metrics.h"

namespace skill::learning {
namespace {

constexpr double kQuarter = 0.5 * 3.14159265358979323846;
constexpr int kTurns[] = {0, 1, -1, 2, -2};  // as the robot agent tries them

std::string Num(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

bool IsTiming(const Violation& v) {
  return v.kind == ViolationKind::kSpeedLimit || v.kind == ViolationKind::kAccelerationLimit;
}

std::vector<Elbow> Allowed(const RobotProfile& p) {
  std::vector<Elbow> out;
  if (p.allow_right) out.push_back(Elbow::kRight);
  if (p.allow_left) out.push_back(Elbow::kLeft);
  return out;
}

// One operation's rows on one branch and turn: "" if they pass, else the violations (empty vector never).
std::vector<std::string> CheckRows(const ToolTrajectory& rows, const std::vector<Eigen::Index>& bounds, Elbow elbow,
                                   const RobotProfile& profile, double* slowdown) {
  std::vector<std::string> out;
  const std::string branch = std::string(ElbowName(elbow)) + " elbow: ";
  const IkSolution first = InverseKinematics(
      ToolPose{rows.pose(0, 0), rows.pose(0, 1), rows.pose(0, 2), rows.pose(0, 3)}, elbow, profile.limits);
  if (!first.ok()) {
    out.push_back(branch + "point 0 (t = " + Num(rows.t(0)) + " s): " + first.reason);
    return out;
  }
  // Geometry over the whole operation (one branch, R continuous); timing per stretch between gripper events,
  // each from rest to rest as the agent runs it.
  MotionTolerances tol;
  const JointConversion all = ConvertToJoints(rows, elbow, profile.limits, first.joints, tol);
  for (const Violation& v : all.violations) {
    if (!IsTiming(v)) out.push_back(branch + v.message);
  }
  if (!out.empty()) return out;
  if (all.ok()) return out;  // within the full limits at rest ends; the fraction is checked below
  *slowdown = 1.0;
  for (std::size_t s = 0; s + 1 < bounds.size(); ++s) {
    const Eigen::Index a = bounds[s], b = bounds[s + 1];
    if (b - a < 2) continue;
    JointTrajectory stretch;
    stretch.t = all.joints.t.segment(a, b - a + 1);
    stretch.q = all.joints.q.middleRows(a, b - a + 1);
    // One uniform factor from the knots' finite differences first (cheap): well within the allowance, the
    // stretch passes (the agent's local re-timing only does better). Near it, the local re-timing decides.
    const double uniform = ScaleTimeToLimits(stretch, profile.limits, profile.limit_fraction, true).scale;
    if (uniform * 1.1 <= profile.max_slowdown) {
      *slowdown = std::max(*slowdown, uniform);
      continue;
    }
    stretch.qd = KnotVelocities(stretch.t, stretch.q, /*rest_at_ends=*/true);
    const LocalTimeScaling r = RetimeLocally(stretch, profile.limits, profile.limit_fraction, /*rest_at_ends=*/true);
    *slowdown = std::max(*slowdown, r.duration_ratio);
    if (r.duration_ratio > profile.max_slowdown) {
      out.push_back(branch + "points " + std::to_string(a) + "-" + std::to_string(b) + " (t = " + Num(rows.t(a)) +
                    "-" + Num(rows.t(b)) + " s) would have to be slowed down " + Num(r.duration_ratio) +
                    "x (locally up to " + Num(r.peak_factor) + "x) to stay within " +
                    Num(100.0 * profile.limit_fraction) + "% of the joint limits, more than the allowed " +
                    Num(profile.max_slowdown) + "x");
    }
  }
  return out;
}

}  // namespace

void RobotProfile::CheckInvariants() const {
  limits.CheckInvariants();
  SKILL_THROW_UNLESS(std::isfinite(limit_fraction) && limit_fraction > 0.0 && limit_fraction <= 1.0,
                     "robot profile limit_fraction: " << limit_fraction << ", expected in (0, 1]");
  SKILL_THROW_UNLESS(std::isfinite(max_slowdown) && max_slowdown >= 1.0,
                     "robot profile max_slowdown: " << max_slowdown << ", expected >= 1");
  SKILL_THROW_UNLESS(allow_left || allow_right, "robot profile: no elbow branch allowed");
}

RobotProfile RobotProfileForModel(const std::string& model) {
  SKILL_THROW_UNLESS(model == "zarm-2140", "robot model '" << model << "' is not known (known: zarm-2140)");
  RobotProfile p;
  p.model = model;
  return p;
}

std::string PointOutOfReach(const Eigen::Vector3d& point, const RobotProfile& profile) {
  profile.CheckInvariants();
  const ScaraLimits& l = profile.limits;
  if (!point.allFinite()) return "the point is not finite";
  const double d = std::hypot(point.x(), point.y());
  std::ostringstream s;
  s << "(" << Num(point.x()) << ", " << Num(point.y()) << ", " << Num(point.z()) << ") m: ";
  if (d > l.max_reach_m()) {
    s << Num(d) << " m from the base, beyond the arm's reach " << Num(l.max_reach_m()) << " m";
    return s.str();
  }
  if (d < l.min_reach_m()) {
    s << Num(d) << " m from the base, inside the inner circle " << Num(l.min_reach_m()) << " m";
    return s.str();
  }
  if (point.z() < l.z_min_m || point.z() > l.z_max_m()) {
    s << "Z = " << Num(point.z()) << " m outside the stroke [" << Num(l.z_min_m) << ", " << Num(l.z_max_m()) << "] m";
    return s.str();
  }
  // The stretched arm (J2 = 0) is singular: the joints cannot follow a path through it, nor one to a point on
  // it from any side but radially, and the arm's own repeatability puts it on either branch.
  constexpr double kSingularMargin = 0.002;
  if (d > l.max_reach_m() - kSingularMargin) {
    s << Num(d) << " m from the base, within " << Num(kSingularMargin * 1000.0)
      << " mm of the reach: the arm stretched (J2 = 0) is singular there";
    return s.str();
  }
  std::string branches;
  for (Elbow e : Allowed(profile)) {
    const IkSolution ik = InverseKinematics(ToolPose{point.x(), point.y(), point.z(), 0.0}, e, l);
    if (ik.ok() || (ik.failure == IkFailure::kJointLimit && ik.joint == Joint::kR)) return "";
    branches += (branches.empty() ? "" : "; ") + ik.reason;
  }
  s << "no elbow branch reaches it within the joint ranges (" << branches << ")";
  return s.str();
}

std::vector<OperationArmCheck> CheckTaskOnArm(const TaskTrajectory& task, const Eigen::VectorXd& yaw,
                                              const RobotProfile& profile) {
  profile.CheckInvariants();
  const Eigen::Index n = task.trajectory.size();
  SKILL_THROW_UNLESS(yaw.size() == n, "arm check: " << yaw.size() << " yaws for " << n << " points");
  std::vector<int> operations;
  for (const TaskSegment& s : task.segments) {
    if (operations.empty() || operations.back() != s.operation) operations.push_back(s.operation);
  }
  std::vector<OperationArmCheck> out;
  for (int op : operations) {
    Eigen::Index first = n, last = -1;
    for (const TaskSegment& s : task.segments) {
      if (s.operation != op) continue;
      first = std::min(first, s.first_row);
      last = std::max(last, s.last_row);
    }
    OperationArmCheck check;
    check.operation = op;
    const Eigen::Index m = last - first + 1;
    ToolTrajectory rows;
    rows.t = task.trajectory.t.segment(first, m);
    rows.pose.resize(m, 4);
    rows.pose.leftCols<3>() = task.trajectory.x.middleRows(first, m);
    // The stretches between the operation's gripper events (rows relative to `first`).
    std::vector<Eigen::Index> bounds{0};
    for (const GripperEvent& e : task.gripper) {
      if (e.operation != op) continue;
      for (Eigen::Index i = 0; i < m; ++i) {
        if (std::abs(rows.t(i) - e.t) <= 1e-9) bounds.push_back(i);
      }
    }
    bounds.push_back(m - 1);
    std::sort(bounds.begin(), bounds.end());
    bounds.erase(std::unique(bounds.begin(), bounds.end()), bounds.end());
    for (Elbow elbow : Allowed(profile)) {
      for (int quarter : kTurns) {
        rows.pose.col(3) = yaw.segment(first, m).array() + quarter * kQuarter;
        double slowdown = 1.0;
        std::vector<std::string> v = CheckRows(rows, bounds, elbow, profile, &slowdown);
        if (v.empty()) {
          check.feasible = true;
          check.elbow = elbow;
          check.quarter_turns = quarter;
          check.slowdown = slowdown;
          check.violations.clear();
          break;
        }
        const bool about_r = std::any_of(v.begin(), v.end(), [](const std::string& x) {
          return x.find(": R = ") != std::string::npos || x.find("; R = ") != std::string::npos;
        });
        if (quarter == 0) check.violations.insert(check.violations.end(), v.begin(), v.end());
        if (!about_r) break;
      }
      if (check.feasible) break;
    }
    out.push_back(std::move(check));
  }
  return out;
}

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
      for (Elbow elbow : Allowed(profile)) {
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
          if (e.operation == check.operation) one.gripper.push_back(e);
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
