#include "robot/scara.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>
#include <utility>

#include "core/error.h"
#include "robot/joint_differences.h"

namespace skill::learning {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Round-off allowance on limits and the reach annulus: a point computed to lie exactly on a boundary may land
// 1e-16 outside it. Far below anything physical, so nothing is clamped in effect.
constexpr double kBoundarySlack = 1e-12;
// Which side of J2 = 0 counts as the other branch (a right arm computed at J2 = -1e-17 is still right).
constexpr double kBranchSlack = 1e-9;
using detail::IntervalVelocities;
using detail::PointAccelerations;

constexpr Joint kJoints[kScaraJoints] = {Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR};
const char* const kPoseNames[4] = {"x", "y", "z", "yaw"};

bool IsAngular(Joint joint) { return joint != Joint::kZ; }

std::string Num(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

// A joint quantity in the units people read: degrees for the rotary joints, metres for Z; `per` is "", "/s"
// or "/s^2".
std::string JointQuantity(Joint joint, double v, const char* per = "") {
  if (IsAngular(joint)) return Num(v / kScaraRadPerDeg) + " deg" + per;
  return Num(v) + " m" + per;
}

std::string RangeText(Joint joint, double lower, double upper) {
  if (IsAngular(joint)) return "[" + Num(lower / kScaraRadPerDeg) + ", " + Num(upper / kScaraRadPerDeg) + "] deg";
  return "[" + Num(lower) + ", " + Num(upper) + "] m";
}

std::string PointText(Eigen::Index i, double t) {
  if (i < 0) return "measured start state";
  return "point " + std::to_string(i) + " (t = " + Num(t) + " s)";
}

// Collects violations, merging consecutive points that fail the same way (same kind and joint) into one
// violation that names the worst of them.
class ViolationCollector {
 public:
  explicit ViolationCollector(std::size_t max_violations) : max_(max_violations) {}

  // `severity` ranks the points of a run (a later point replaces the named one only if strictly worse).
  void Add(ViolationKind kind, int joint, Eigen::Index i, double t, double value, double limit, double severity,
           std::string message) {
    const auto key = std::make_pair(static_cast<int>(kind), joint);
    const auto open = open_.find(key);
    if (i > 0 && open != open_.end() && out_[open->second].last_index == i - 1) {
      Violation& v = out_[open->second];
      v.last_index = i;
      if (severity > severities_[open->second]) {
        severities_[open->second] = severity;
        v.index = i;
        v.t = t;
        v.value = value;
        v.limit = limit;
        v.message = std::move(message);
      }
      return;
    }
    Violation v;
    v.kind = kind;
    v.index = v.first_index = v.last_index = i;
    v.t = t;
    v.joint = joint;
    v.value = value;
    v.limit = limit;
    v.message = std::move(message);
    open_[key] = out_.size();
    out_.push_back(std::move(v));
    severities_.push_back(severity);
  }

  bool empty() const { return out_.empty(); }

  std::vector<Violation> Finish() {
    for (Violation& v : out_) {
      if (v.first_index != v.last_index) {
        v.message += " [points " + std::to_string(v.first_index) + "-" + std::to_string(v.last_index) + "]";
      }
    }
    if (out_.size() > max_) {
      const std::size_t dropped = out_.size() - max_;
      out_.resize(max_);
      if (!out_.empty()) out_.back().message += "; " + std::to_string(dropped) + " more violations not shown";
    }
    return std::move(out_);
  }

 private:
  std::size_t max_;
  std::vector<Violation> out_;
  std::vector<double> severities_;
  std::map<std::pair<int, int>, std::size_t> open_;
};

JointState RowToState(const Eigen::Matrix<double, Eigen::Dynamic, kScaraJoints>& q, Eigen::Index i) {
  return JointState{q(i, 0), q(i, 1), q(i, 2), q(i, 3)};
}

bool OnBranch(double j2, Elbow elbow, double slack) { return elbow == Elbow::kRight ? j2 >= -slack : j2 <= slack; }

void CheckMeasuredStart(const JointState& measured, Elbow elbow, const ScaraLimits& limits,
                        const MotionTolerances& tolerances, ViolationCollector* out) {
  const char* const where = "measured start state";
  bool finite = true;
  for (Joint j : kJoints) {
    if (!std::isfinite(measured[j])) {
      finite = false;
      out->Add(ViolationKind::kNonFinite, static_cast<int>(j), -1, std::numeric_limits<double>::quiet_NaN(),
               measured[j], 0.0, 0.0, std::string(where) + ": " + JointName(j) + " = " + Num(measured[j]) +
                                          " is not finite");
    }
  }
  if (!finite) return;
  for (Joint j : kJoints) {
    const double v = measured[j];
    if (v < limits.lower(j) - kBoundarySlack || v > limits.upper(j) + kBoundarySlack) {
      out->Add(ViolationKind::kJointLimit, static_cast<int>(j), -1, std::numeric_limits<double>::quiet_NaN(), v,
               v < limits.lower(j) ? limits.lower(j) : limits.upper(j), 0.0,
               std::string(where) + ": " + JointName(j) + " = " + JointQuantity(j, v) + " outside " +
                   RangeText(j, limits.lower(j), limits.upper(j)));
    }
  }
  if (!OnBranch(measured.j2, elbow, tolerances.start.j2)) {
    out->Add(ViolationKind::kElbowFlip, static_cast<int>(Joint::kJ2), -1, std::numeric_limits<double>::quiet_NaN(),
             measured.j2, 0.0, 0.0,
             std::string(where) + ": J2 = " + JointQuantity(Joint::kJ2, measured.j2) + " puts the arm on the " +
                 ElbowName(elbow == Elbow::kRight ? Elbow::kLeft : Elbow::kRight) +
                 " elbow branch, but the trajectory is planned for the " + ElbowName(elbow) +
                 " one (the arm would have to flip its elbow)");
  }
}

// CheckJointTrajectory's checks into `out`; the measured state's own checks only if `check_measured`.
void CheckJoints(const JointTrajectory& joints, Elbow elbow, const ScaraLimits& limits,
                 const JointState& measured_start, const MotionTolerances& tolerances, bool check_measured,
                 ViolationCollector* out) {
  const Eigen::Index n = joints.t.size();
  if (check_measured) CheckMeasuredStart(measured_start, elbow, limits, tolerances, out);
  if (n == 0) {
    out->Add(ViolationKind::kMalformed, -1, 0, std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0, 0.0,
             "the joint trajectory has no points");
    return;
  }
  if (joints.q.rows() != n || (joints.qd.rows() != 0 && joints.qd.rows() != n)) {
    out->Add(ViolationKind::kMalformed, -1, 0, joints.t(0), 0.0, 0.0, 0.0,
             "the joint trajectory has " + std::to_string(n) + " times, " + std::to_string(joints.q.rows()) +
                 " rows of positions and " + std::to_string(joints.qd.rows()) + " rows of velocities");
    return;
  }
  const bool has_qd = joints.qd.rows() == n;

  // Values and times: the derivative checks below mean nothing where these fail.
  bool sound = true;
  for (Eigen::Index i = 0; i < n; ++i) {
    // Names are built only for a point that has a non-finite value (this runs for every point of every plan).
    if (std::isfinite(joints.t(i)) && joints.q.row(i).allFinite() && (!has_qd || joints.qd.row(i).allFinite())) {
      continue;
    }
    std::string bad;
    auto note = [&bad](const std::string& name, double v) {
      if (std::isfinite(v)) return;
      bad += (bad.empty() ? "" : ", ") + name + " = " + Num(v);
    };
    note("t", joints.t(i));
    for (Joint j : kJoints) note(JointName(j), joints.q(i, static_cast<int>(j)));
    if (has_qd) {
      for (Joint j : kJoints) note(std::string(JointName(j)) + " velocity", joints.qd(i, static_cast<int>(j)));
    }
    if (!bad.empty()) {
      sound = false;
      out->Add(ViolationKind::kNonFinite, -1, i, joints.t(i), 0.0, 0.0, 0.0,
               PointText(i, joints.t(i)) + ": " + bad + " not finite");
    }
  }
  for (Eigen::Index i = 1; i < n; ++i) {
    if (std::isfinite(joints.t(i)) && std::isfinite(joints.t(i - 1)) && !(joints.t(i) > joints.t(i - 1))) {
      sound = false;
      out->Add(ViolationKind::kTimeNotIncreasing, -1, i, joints.t(i), joints.t(i), joints.t(i - 1), 0.0,
               PointText(i, joints.t(i)) + ": time " + Num(joints.t(i)) + " s is not after point " +
                   std::to_string(i - 1) + "'s " + Num(joints.t(i - 1)) + " s");
    }
  }

  // Ranges and branch, point by point.
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Joint j : kJoints) {
      const double v = joints.q(i, static_cast<int>(j));
      if (!std::isfinite(v)) continue;
      const double lo = limits.lower(j), hi = limits.upper(j);
      if (v < lo - kBoundarySlack || v > hi + kBoundarySlack) {
        out->Add(ViolationKind::kJointLimit, static_cast<int>(j), i, joints.t(i), v, v < lo ? lo : hi,
                 std::max(lo - v, v - hi),
                 PointText(i, joints.t(i)) + ": " + JointName(j) + " = " + JointQuantity(j, v) + " outside " +
                     RangeText(j, lo, hi));
      }
    }
    const double j2 = joints.q(i, 1);
    if (std::isfinite(j2) && !OnBranch(j2, elbow, kBranchSlack)) {
      out->Add(ViolationKind::kElbowFlip, static_cast<int>(Joint::kJ2), i, joints.t(i), j2, 0.0, 0.0,
               PointText(i, joints.t(i)) + ": J2 = " + JointQuantity(Joint::kJ2, j2) + " is on the " +
                   ElbowName(elbow == Elbow::kRight ? Elbow::kLeft : Elbow::kRight) +
                   " elbow branch, the trajectory's is " + ElbowName(elbow) + " (an elbow flip)");
    }
  }

  // The first point against the measured state.
  if (std::isfinite(measured_start.j1) && std::isfinite(measured_start.j2) &&
      std::isfinite(measured_start.z) && std::isfinite(measured_start.r)) {
    for (Joint j : kJoints) {
      const double planned = joints.q(0, static_cast<int>(j));
      if (!std::isfinite(planned)) continue;
      const double gap = std::abs(planned - measured_start[j]);
      if (gap > tolerances.start[j]) {
        out->Add(ViolationKind::kStartMismatch, static_cast<int>(j), 0, joints.t(0), planned, tolerances.start[j],
                 gap,
                 PointText(0, joints.t(0)) + ": " + JointName(j) + " = " + JointQuantity(j, planned) +
                     " but the arm is measured at " + JointQuantity(j, measured_start[j]) + " (off by " +
                     JointQuantity(j, gap) + ", tolerance " + JointQuantity(j, tolerances.start[j]) + ")");
      }
    }
  }
  if (!sound || n < 2) return;

  // Continuity: between two points the arm moves in joint space, so its tool point at the joint-space
  // midpoint must stay near the midpoint of the planned chord.
  ToolPose pb = ForwardKinematics(joints.at(0), limits);
  for (Eigen::Index i = 1; i < n; ++i) {
    const JointState a = joints.at(i - 1), b = joints.at(i);
    const JointState mid{0.5 * (a.j1 + b.j1), 0.5 * (a.j2 + b.j2), 0.5 * (a.z + b.z), 0.5 * (a.r + b.r)};
    const ToolPose pa = pb;  // the previous interval's end
    pb = ForwardKinematics(b, limits);
    const ToolPose pm = ForwardKinematics(mid, limits);
    const double deviation = std::hypot(pm.x - 0.5 * (pa.x + pb.x), pm.y - 0.5 * (pa.y + pb.y));
    if (deviation > tolerances.path_deviation_m) {
      const double step = std::hypot(pb.x - pa.x, pb.y - pa.y);
      out->Add(ViolationKind::kDiscontinuity, -1, i, joints.t(i), deviation, tolerances.path_deviation_m, deviation,
               PointText(i, joints.t(i)) + ": from point " + std::to_string(i - 1) + " the joint motion leaves the "
                   "planned path by " + Num(deviation * 1e3) + " mm (tolerance " +
                   Num(tolerances.path_deviation_m * 1e3) + " mm): J1 moves " +
                   JointQuantity(Joint::kJ1, b.j1 - a.j1) + " and J2 " + JointQuantity(Joint::kJ2, b.j2 - a.j2) +
                   " while the tool moves " + Num(step * 1e3) +
                   " mm (a wrist passing near a singular circle, an elbow flip, or too sparse a plan)");
    }
  }

  const Eigen::MatrixXd q = joints.q;
  const Eigen::MatrixXd v = IntervalVelocities(joints.t, q);
  for (Eigen::Index k = 0; k + 1 < n; ++k) {
    for (Joint j : kJoints) {
      const int c = static_cast<int>(j);
      const double speed = std::abs(v(k, c)), vmax = limits.max_velocity[j];
      if (speed > vmax) {
        out->Add(ViolationKind::kSpeedLimit, c, k + 1, joints.t(k + 1), speed, vmax, speed / vmax,
                 PointText(k + 1, joints.t(k + 1)) + ": " + JointName(j) + " speed " + JointQuantity(j, speed, "/s") +
                     " from point " + std::to_string(k) + " exceeds the limit " + JointQuantity(j, vmax, "/s"));
      }
    }
  }
  const Eigen::MatrixXd a = PointAccelerations(joints.t, v, tolerances.rest_at_ends);
  for (Eigen::Index i = 0; i < n; ++i) {
    for (Joint j : kJoints) {
      const int c = static_cast<int>(j);
      const double acc = std::abs(a(i, c)), amax = limits.max_acceleration[j];
      if (acc > amax) {
        const char* context = (i == 0 || i == n - 1) ? " (from or to rest)" : "";
        out->Add(ViolationKind::kAccelerationLimit, c, i, joints.t(i), acc, amax, acc / amax,
                 PointText(i, joints.t(i)) + ": " + JointName(j) + " acceleration " + JointQuantity(j, acc, "/s^2") +
                     context + " exceeds the limit " + JointQuantity(j, amax, "/s^2"));
      }
    }
  }
}

}  // namespace

const char* JointName(Joint joint) {
  switch (joint) {
    case Joint::kJ1: return "J1";
    case Joint::kJ2: return "J2";
    case Joint::kZ: return "Z";
    case Joint::kR: return "R";
  }
  return "?";
}

double& JointState::operator[](Joint joint) {
  switch (joint) {
    case Joint::kJ1: return j1;
    case Joint::kJ2: return j2;
    case Joint::kZ: return z;
    case Joint::kR: return r;
  }
  SKILL_DEMAND(false);
  return j1;
}

double JointState::operator[](Joint joint) const { return const_cast<JointState&>(*this)[joint]; }

const char* ElbowName(Elbow elbow) { return elbow == Elbow::kLeft ? "left" : "right"; }

double ScaraLimits::lower(Joint joint) const {
  switch (joint) {
    case Joint::kJ1: return -j1_max_rad;
    case Joint::kJ2: return -j2_max_rad;
    case Joint::kZ: return z_min_m;
    case Joint::kR: return -r_max_rad;
  }
  SKILL_DEMAND(false);
  return 0.0;
}

double ScaraLimits::upper(Joint joint) const {
  switch (joint) {
    case Joint::kJ1: return j1_max_rad;
    case Joint::kJ2: return j2_max_rad;
    case Joint::kZ: return z_max_m();
    case Joint::kR: return r_max_rad;
  }
  SKILL_DEMAND(false);
  return 0.0;
}

double ScaraLimits::min_reach_m() const { return std::abs(link1_m - link2_m); }

void ScaraLimits::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(link1_m) && link1_m > 0.0, "SCARA link1_m must be positive, got " << link1_m);
  SKILL_THROW_UNLESS(std::isfinite(link2_m) && link2_m > 0.0, "SCARA link2_m must be positive, got " << link2_m);
  // J1 within one turn: the IK's atan2 returns one representative of J1, which must be the only one in range.
  SKILL_THROW_UNLESS(std::isfinite(j1_max_rad) && j1_max_rad > 0.0 && j1_max_rad <= kPi,
                     "SCARA j1_max_rad must be in (0, pi], got " << j1_max_rad);
  SKILL_THROW_UNLESS(std::isfinite(j2_max_rad) && j2_max_rad > 0.0 && j2_max_rad <= kPi,
                     "SCARA j2_max_rad must be in (0, pi], got " << j2_max_rad);
  SKILL_THROW_UNLESS(std::isfinite(z_min_m), "SCARA z_min_m must be finite, got " << z_min_m);
  SKILL_THROW_UNLESS(std::isfinite(z_stroke_m) && z_stroke_m > 0.0,
                     "SCARA z_stroke_m must be positive, got " << z_stroke_m);
  SKILL_THROW_UNLESS(std::isfinite(r_max_rad) && r_max_rad > 0.0, "SCARA r_max_rad must be positive, got " << r_max_rad);
  for (Joint j : kJoints) {
    SKILL_THROW_UNLESS(std::isfinite(max_velocity[j]) && max_velocity[j] > 0.0,
                       "SCARA max_velocity." << JointName(j) << " must be positive, got " << max_velocity[j]);
    SKILL_THROW_UNLESS(std::isfinite(max_acceleration[j]) && max_acceleration[j] > 0.0,
                       "SCARA max_acceleration." << JointName(j) << " must be positive, got " << max_acceleration[j]);
  }
}

ToolPose ForwardKinematics(const JointState& q, const ScaraLimits& limits) {
  const double a12 = q.j1 + q.j2;
  return ToolPose{limits.link1_m * std::cos(q.j1) + limits.link2_m * std::cos(a12),
                  limits.link1_m * std::sin(q.j1) + limits.link2_m * std::sin(a12), q.z, a12 + q.r};
}

IkSolution InverseKinematics(const ToolPose& pose, Elbow elbow, const ScaraLimits& limits, double r_near) {
  IkSolution out;
  const double components[4] = {pose.x, pose.y, pose.z, pose.yaw};
  for (int c = 0; c < 4; ++c) {
    if (!std::isfinite(components[c])) {
      out.failure = IkFailure::kNonFinite;
      out.value = components[c];
      out.reason += (out.reason.empty() ? "" : ", ") + std::string(kPoseNames[c]) + " = " + Num(components[c]) +
                    " is not finite";
    }
  }
  if (!out.ok()) return out;

  const double l1 = limits.link1_m, l2 = limits.link2_m;
  const double d = std::hypot(pose.x, pose.y);
  if (d > limits.max_reach_m() + kBoundarySlack || d < limits.min_reach_m() - kBoundarySlack) {
    const bool far = d > limits.max_reach_m();
    out.failure = IkFailure::kUnreachable;
    out.value = d;
    out.reason = "(x, y) = (" + Num(pose.x) + ", " + Num(pose.y) + ") m is " + Num(d) + " m from the base, " +
                 (far ? "beyond the reach " + Num(limits.max_reach_m()) + " m"
                      : "inside the inner circle " + Num(limits.min_reach_m()) + " m");
    return out;
  }
  // Inside the annulus up to round-off: cos J2 may come out a hair beyond +-1 on its boundary.
  const double c2 = std::clamp((d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2), -1.0, 1.0);
  const double s2 = (elbow == Elbow::kRight ? 1.0 : -1.0) * std::sqrt(std::max(0.0, 1.0 - c2 * c2));
  JointState& q = out.joints;
  q.j2 = std::atan2(s2, c2);
  q.j1 = std::remainder(std::atan2(pose.y, pose.x) - std::atan2(l2 * s2, l1 + l2 * c2), 2.0 * kPi);
  q.z = pose.z;
  q.r = r_near + std::remainder(pose.yaw - q.j1 - q.j2 - r_near, 2.0 * kPi);

  for (Joint j : kJoints) {
    const double v = q[j];
    if (v < limits.lower(j) - kBoundarySlack || v > limits.upper(j) + kBoundarySlack) {
      if (out.ok()) {
        out.failure = IkFailure::kJointLimit;
        out.joint = j;
        out.value = v;
      }
      out.reason += (out.reason.empty() ? "" : "; ") + std::string(JointName(j)) + " = " + JointQuantity(j, v) +
                    " outside " + RangeText(j, limits.lower(j), limits.upper(j));
    }
  }
  if (!out.ok()) out.reason += std::string(" on the ") + ElbowName(elbow) + " elbow branch";
  return out;
}

ToolTrajectory WithConstantYaw(const Trajectory& trajectory, double yaw) {
  SKILL_THROW_UNLESS(trajectory.x.rows() == trajectory.t.size(),
                     "trajectory has " << trajectory.t.size() << " times but " << trajectory.x.rows() << " positions");
  ToolTrajectory out;
  out.t = trajectory.t;
  out.pose.resize(trajectory.t.size(), 4);
  out.pose.leftCols<3>() = trajectory.x;
  out.pose.col(3).setConstant(yaw);
  return out;
}

JointState JointTrajectory::at(Eigen::Index i) const { return RowToState(q, i); }

const char* ViolationKindName(ViolationKind kind) {
  switch (kind) {
    case ViolationKind::kMalformed: return "malformed";
    case ViolationKind::kNonFinite: return "non-finite";
    case ViolationKind::kTimeNotIncreasing: return "time not increasing";
    case ViolationKind::kUnreachable: return "unreachable";
    case ViolationKind::kJointLimit: return "joint limit";
    case ViolationKind::kElbowFlip: return "elbow flip";
    case ViolationKind::kDiscontinuity: return "discontinuity";
    case ViolationKind::kSpeedLimit: return "speed limit";
    case ViolationKind::kAccelerationLimit: return "acceleration limit";
    case ViolationKind::kStartMismatch: return "start mismatch";
  }
  return "?";
}

void MotionTolerances::CheckInvariants() const {
  for (Joint j : kJoints) {
    SKILL_THROW_UNLESS(std::isfinite(start[j]) && start[j] > 0.0,
                       "start tolerance of " << JointName(j) << " must be positive, got " << start[j]);
  }
  SKILL_THROW_UNLESS(std::isfinite(path_deviation_m) && path_deviation_m > 0.0,
                     "path_deviation_m must be positive, got " << path_deviation_m);
  SKILL_THROW_UNLESS(max_violations >= 1, "max_violations must be >= 1, got " << max_violations);
}

bool JointConversion::TimingOnly() const {
  if (violations.empty()) return false;
  return std::all_of(violations.begin(), violations.end(), [](const Violation& v) {
    return v.kind == ViolationKind::kSpeedLimit || v.kind == ViolationKind::kAccelerationLimit;
  });
}

JointConversion ConvertToJoints(const ToolTrajectory& plan, Elbow elbow, const ScaraLimits& limits,
                                const JointState& measured_start, const MotionTolerances& tolerances) {
  limits.CheckInvariants();
  tolerances.CheckInvariants();
  JointConversion result;
  ViolationCollector out(tolerances.max_violations);
  CheckMeasuredStart(measured_start, elbow, limits, tolerances, &out);

  const Eigen::Index n = plan.t.size();
  if (n == 0 || plan.pose.rows() != n) {
    out.Add(ViolationKind::kMalformed, -1, 0, n > 0 ? plan.t(0) : std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0,
            0.0,
            n == 0 ? std::string("the trajectory has no points")
                   : "the trajectory has " + std::to_string(n) + " times but " + std::to_string(plan.pose.rows()) +
                         " poses");
    result.violations = out.Finish();
    return result;
  }

  JointTrajectory joints;
  joints.t = plan.t;
  joints.q.resize(n, kScaraJoints);
  double r_near = std::isfinite(measured_start.r) ? measured_start.r : 0.0;
  // The measured state's own violations do not stop the joint checks (the start mismatch is worth knowing).
  bool plan_sound = true;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double t = plan.t(i);
    std::string bad;
    if (!std::isfinite(t)) bad = "t = " + Num(t);
    for (int c = 0; c < 4; ++c) {
      if (!std::isfinite(plan.pose(i, c))) bad += (bad.empty() ? "" : ", ") + std::string(kPoseNames[c]) + " = " +
                                                  Num(plan.pose(i, c));
    }
    if (!bad.empty()) {
      plan_sound = false;
      out.Add(ViolationKind::kNonFinite, -1, i, t, 0.0, 0.0, 0.0, PointText(i, t) + ": " + bad + " not finite");
      continue;
    }
    if (i > 0 && std::isfinite(plan.t(i - 1)) && !(t > plan.t(i - 1))) {
      plan_sound = false;
      out.Add(ViolationKind::kTimeNotIncreasing, -1, i, t, t, plan.t(i - 1), 0.0,
              PointText(i, t) + ": time " + Num(t) + " s is not after point " + std::to_string(i - 1) + "'s " +
                  Num(plan.t(i - 1)) + " s");
    }
    const IkSolution ik =
        InverseKinematics(ToolPose{plan.pose(i, 0), plan.pose(i, 1), plan.pose(i, 2), plan.pose(i, 3)}, elbow,
                          limits, r_near);
    if (ik.failure == IkFailure::kUnreachable) {
      plan_sound = false;
      const double bound = ik.value > limits.max_reach_m() ? limits.max_reach_m() : limits.min_reach_m();
      out.Add(ViolationKind::kUnreachable, -1, i, t, ik.value, bound, std::abs(ik.value - bound),
              PointText(i, t) + ": unreachable: " + ik.reason);
      continue;
    }
    SKILL_DEMAND(ik.failure != IkFailure::kNonFinite);
    const JointState& q = ik.joints;
    for (Joint j : kJoints) {
      const double v = q[j], lo = limits.lower(j), hi = limits.upper(j);
      if (v < lo - kBoundarySlack || v > hi + kBoundarySlack) {
        plan_sound = false;
        out.Add(ViolationKind::kJointLimit, static_cast<int>(j), i, t, v, v < lo ? lo : hi, std::max(lo - v, v - hi),
                PointText(i, t) + ": " + JointName(j) + " = " + JointQuantity(j, v) + " outside " +
                    RangeText(j, lo, hi) + " on the " + ElbowName(elbow) + " elbow branch");
      }
    }
    joints.q.row(i) << q.j1, q.j2, q.z, q.r;
    r_near = q.r;
  }
  if (!plan_sound) {
    result.violations = out.Finish();
    return result;
  }

  joints.qd = KnotVelocities(joints.t, joints.q, tolerances.rest_at_ends);
  CheckJoints(joints, elbow, limits, measured_start, tolerances, /*check_measured=*/false, &out);
  result.violations = out.Finish();
  if (result.ok() || result.TimingOnly()) result.joints = std::move(joints);
  return result;
}

std::vector<Violation> CheckJointTrajectory(const JointTrajectory& joints, Elbow elbow, const ScaraLimits& limits,
                                            const JointState& measured_start, const MotionTolerances& tolerances) {
  limits.CheckInvariants();
  tolerances.CheckInvariants();
  ViolationCollector out(tolerances.max_violations);
  CheckJoints(joints, elbow, limits, measured_start, tolerances, /*check_measured=*/true, &out);
  return out.Finish();
}

}  // namespace skill::learning
