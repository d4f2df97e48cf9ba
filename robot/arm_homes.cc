// A task's home points checked against the arm when the task is learned (issue 14): a home the arm cannot reach
// is refused then, not at the first plan; one near a limit is a warning the operator sees.
#include <algorithm>
#include <cmath>
#include <sstream>

#include "robot/arm_check.h"

namespace skill::learning {
namespace {

std::string Num(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

constexpr double kDegPerRad = 1.0 / kScaraRadPerDeg;

}  // namespace

HomePointCheck CheckHomePoint(const std::string& name, const Eigen::Vector3d& point, const RobotProfile& profile,
                              const HomeMargins& margins) {
  HomePointCheck out;
  const std::string reason = PointOutOfReach(point, profile);  // checks the profile
  if (!reason.empty()) {
    out.error = name + " " + reason;
    return out;
  }
  const ScaraLimits& l = profile.limits;
  const std::string where = name + " (" + Num(point.x()) + ", " + Num(point.y()) + ", " + Num(point.z()) + ") m";
  // Limits every branch shares: Z's stroke, the distance from the base (the stretched arm is singular).
  const double d = std::hypot(point.x(), point.y());
  if (point.z() - l.z_min_m < margins.z_m || l.z_max_m() - point.z() < margins.z_m) {
    out.warnings.push_back(where + ": Z = " + Num(point.z()) + " m is within " + Num(1000.0 * margins.z_m) +
                           " mm of the stroke's end [" + Num(l.z_min_m) + ", " + Num(l.z_max_m()) + "] m");
  }
  if (l.max_reach_m() - d < margins.reach_m) {
    out.warnings.push_back(where + ": " + Num(d) + " m from the base, within " + Num(1000.0 * margins.reach_m) +
                           " mm of the reach " + Num(l.max_reach_m()) + " m (near the singular stretched arm)");
  }
  // J1 and J2: the home is fine when some allowed branch keeps both a margin inside their ranges.
  std::string branches;
  for (Elbow e : {Elbow::kRight, Elbow::kLeft}) {
    if (!(e == Elbow::kRight ? profile.allow_right : profile.allow_left)) continue;
    const IkSolution ik = InverseKinematics(ToolPose{point.x(), point.y(), point.z(), 0.0}, e, l);
    const std::string branch = std::string(ElbowName(e)) + " elbow: ";
    if (!ik.ok() && !(ik.failure == IkFailure::kJointLimit && ik.joint == Joint::kR)) {
      branches += (branches.empty() ? "" : "; ") + branch + ik.reason;
      continue;
    }
    const double m1 = l.j1_max_rad - std::abs(ik.joints.j1), m2 = l.j2_max_rad - std::abs(ik.joints.j2);
    if (m1 >= margins.joint_rad && m2 >= margins.joint_rad) return out;
    const bool j1 = m1 <= m2;
    branches += (branches.empty() ? "" : "; ") + branch + (j1 ? "J1 = " : "J2 = ") +
                Num((j1 ? ik.joints.j1 : ik.joints.j2) * kDegPerRad) + " deg, " + Num((j1 ? m1 : m2) * kDegPerRad) +
                " deg inside its range +-" + Num((j1 ? l.j1_max_rad : l.j2_max_rad) * kDegPerRad) + " deg";
  }
  out.warnings.push_back(where + ": within " + Num(margins.joint_rad * kDegPerRad) +
                         " deg of a joint limit on every elbow branch that reaches it (" + branches + ")");
  return out;
}

}  // namespace skill::learning
