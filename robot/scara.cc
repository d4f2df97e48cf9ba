#include "robot/scara.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>
#include <utility>

#include "core/error.h"

namespace skill::learning {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Round-off allowance on limits and the reach annulus: a point computed to lie exactly on a boundary may land
// 1e-16 outside it. Far below anything physical, so nothing is clamped in effect.
constexpr double kBoundarySlack = 1e-12;
// Which side of J2 = 0 counts as the other branch (a right arm computed at J2 = -1e-17 is still right).
constexpr double kBranchSlack = 1e-9;
// Uniform time scaling overshoots by this relative margin so that round-off in the stretched times cannot
// leave a speed a hair above its limit.
constexpr double kScaleMargin = 1e-9;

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

// Interval velocities: row k is (q(k + 1) - q(k)) / (t(k + 1) - t(k)), k = 0 .. n - 2.
Eigen::MatrixXd IntervalVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& q) {
  const Eigen::Index n = t.size();
  Eigen::MatrixXd v(std::max<Eigen::Index>(n - 1, 0), q.cols());
  for (Eigen::Index k = 0; k + 1 < n; ++k) v.row(k) = (q.row(k + 1) - q.row(k)) / (t(k + 1) - t(k));
  return v;
}

// Point accelerations (n rows, n >= 2): the difference of the adjacent interval velocities over the distance
// of the intervals' midpoints; at the ends from or to rest over half an interval when `rest_at_ends`, else 0.
Eigen::MatrixXd PointAccelerations(const Eigen::VectorXd& t, const Eigen::MatrixXd& v, bool rest_at_ends) {
  const Eigen::Index n = t.size();
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, v.cols());
  if (n < 2) return a;
  for (Eigen::Index i = 1; i + 1 < n; ++i) a.row(i) = (v.row(i) - v.row(i - 1)) / (0.5 * (t(i + 1) - t(i - 1)));
  if (rest_at_ends) {
    a.row(0) = v.row(0) / (0.5 * (t(1) - t(0)));
    a.row(n - 1) = -v.row(n - 2) / (0.5 * (t(n - 1) - t(n - 2)));
  }
  return a;
}

void RequireWellFormed(const Eigen::VectorXd& t, const Eigen::MatrixXd& values, const char* what) {
  SKILL_THROW_UNLESS(t.size() >= 1, what << " has no points");
  SKILL_THROW_UNLESS(values.rows() == t.size(),
                     what << " has " << t.size() << " times but " << values.rows() << " rows of values");
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(t(i)) && values.row(i).allFinite(),
                       what << " point " << i << " is not finite (t = " << t(i) << ")");
    SKILL_THROW_UNLESS(i == 0 || t(i) > t(i - 1), what << " times not strictly increasing at point " << i << ": "
                                                       << t(i - 1) << " then " << t(i) << " s");
  }
}

// Cubic Hermite interpolation of `p` with knot derivatives `m` on the grid t(0) + k / rate_hz (see ResampleToRate).
void HermiteResample(const Eigen::VectorXd& t, const Eigen::MatrixXd& p, const Eigen::MatrixXd& m, double rate_hz,
                     Eigen::VectorXd* t_out, Eigen::MatrixXd* p_out, Eigen::MatrixXd* m_out) {
  SKILL_THROW_UNLESS(std::isfinite(rate_hz) && rate_hz > 0.0, "resampling rate must be positive, got " << rate_hz);
  const Eigen::Index n = t.size();
  const double period = 1.0 / rate_hz;
  const double span = t(n - 1) - t(0);
  // The grid's last point not past the end (the epsilon keeps an end on the grid from being lost to round-off).
  const auto last_k = static_cast<Eigen::Index>(std::floor(span * rate_hz + 1e-9));
  const bool extra = t(0) + static_cast<double>(last_k) * period < t(n - 1) - 1e-9 * std::max(1.0, span);
  const Eigen::Index count = last_k + 1 + (extra ? 1 : 0);
  t_out->resize(count);
  p_out->resize(count, p.cols());
  m_out->resize(count, p.cols());
  Eigen::Index seg = 0;
  for (Eigen::Index k = 0; k <= last_k; ++k) {
    const double tau = t(0) + static_cast<double>(k) * period;
    (*t_out)(k) = tau;
    if (n == 1) {
      p_out->row(k) = p.row(0);
      m_out->row(k) = m.row(0);
      continue;
    }
    while (seg + 2 < n && tau >= t(seg + 1)) ++seg;
    const double h = t(seg + 1) - t(seg);
    const double s = std::clamp((tau - t(seg)) / h, 0.0, 1.0);
    const double s2 = s * s;
    const double s3 = s2 * s;
    const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
    const double d00 = 6 * s2 - 6 * s, d10 = 3 * s2 - 4 * s + 1, d01 = -6 * s2 + 6 * s, d11 = 3 * s2 - 2 * s;
    p_out->row(k) = h00 * p.row(seg) + h10 * h * m.row(seg) + h01 * p.row(seg + 1) + h11 * h * m.row(seg + 1);
    m_out->row(k) = (d00 * p.row(seg) + d01 * p.row(seg + 1)) / h + d10 * m.row(seg) + d11 * m.row(seg + 1);
  }
  if (extra) {
    (*t_out)(count - 1) = t(0) + static_cast<double>(last_k + 1) * period;
    p_out->row(count - 1) = p.row(n - 1);
    m_out->row(count - 1) = m.row(n - 1);
  }
}

// The largest |velocity| and |acceleration| of the Hermite interpolant of (q, qd) on each column: on a cubic
// piece the acceleration is linear (extremes at the ends) and the velocity quadratic (extremes at the ends or
// at its vertex).
void HermitePeaks(const Eigen::VectorXd& t, const Eigen::MatrixXd& q, const Eigen::MatrixXd& qd,
                  Eigen::VectorXd* peak_v, Eigen::VectorXd* peak_a) {
  *peak_v = qd.cwiseAbs().colwise().maxCoeff().transpose();
  *peak_a = Eigen::VectorXd::Zero(q.cols());
  for (Eigen::Index i = 0; i + 1 < t.size(); ++i) {
    const double h = t(i + 1) - t(i);
    for (Eigen::Index c = 0; c < q.cols(); ++c) {
      const double slope = (q(i + 1, c) - q(i, c)) / h, m0 = qd(i, c), m1 = qd(i + 1, c);
      const double a0 = (6.0 * slope - 4.0 * m0 - 2.0 * m1) / h, a1 = (-6.0 * slope + 2.0 * m0 + 4.0 * m1) / h;
      (*peak_a)(c) = std::max({(*peak_a)(c), std::abs(a0), std::abs(a1)});
      // v(s) = A s^2 + B s + m0 on s in [0, 1].
      const double A = -6.0 * slope + 3.0 * m0 + 3.0 * m1, B = 6.0 * slope - 4.0 * m0 - 2.0 * m1;
      if (A != 0.0) {
        const double vertex = -B / (2.0 * A);
        if (vertex > 0.0 && vertex < 1.0) {
          (*peak_v)(c) = std::max((*peak_v)(c), std::abs((A * vertex + B) * vertex + m0));
        }
      }
    }
  }
}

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

Eigen::MatrixXd KnotVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& values, bool rest_at_ends) {
  RequireWellFormed(t, values, "trajectory");
  const Eigen::Index n = t.size();
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(n, values.cols());
  if (n < 2) return m;
  const Eigen::MatrixXd v = IntervalVelocities(t, values);
  if (!rest_at_ends) {
    // One-sided three-point estimates (the derivative of the parabola through the end points).
    if (n == 2) {
      m.row(0) = m.row(1) = v.row(0);
      return m;
    }
    const double h0 = t(1) - t(0), h1 = t(2) - t(1);
    m.row(0) = v.row(0) - h0 * (v.row(1) - v.row(0)) / (h0 + h1);
    const double ha = t(n - 2) - t(n - 3), hb = t(n - 1) - t(n - 2);
    m.row(n - 1) = v.row(n - 2) + hb * (v.row(n - 2) - v.row(n - 3)) / (ha + hb);
  }
  if (n == 2) return m;
  // Continuity of the Hermite pieces' second derivatives at each interior knot i (a tridiagonal system,
  // strictly diagonally dominant, solved by the Thomas algorithm):
  //   m(i-1) / h(i-1) + 2 (1 / h(i-1) + 1 / h(i)) m(i) + m(i+1) / h(i) = 3 (v(i-1) / h(i-1) + v(i) / h(i)).
  const Eigen::Index k = n - 2;  // unknowns m(1) .. m(n-2)
  Eigen::VectorXd c_prime(k);
  Eigen::MatrixXd d_prime(k, values.cols());
  for (Eigen::Index j = 0; j < k; ++j) {
    const Eigen::Index i = j + 1;
    const double h_before = t(i) - t(i - 1), h_after = t(i + 1) - t(i);
    const double a = 1.0 / h_before, b = 2.0 * (1.0 / h_before + 1.0 / h_after), c = 1.0 / h_after;
    Eigen::RowVectorXd d = 3.0 * (v.row(i - 1) / h_before + v.row(i) / h_after);
    if (i == 1) d -= a * m.row(0);
    if (i == n - 2) d -= c * m.row(n - 1);
    const double denom = j == 0 ? b : b - a * c_prime(j - 1);
    c_prime(j) = c / denom;
    d_prime.row(j) = j == 0 ? Eigen::RowVectorXd(d / denom) : Eigen::RowVectorXd((d - a * d_prime.row(j - 1)) / denom);
  }
  m.row(k) = d_prime.row(k - 1);
  for (Eigen::Index j = k - 2; j >= 0; --j) m.row(j + 1) = d_prime.row(j) - c_prime(j) * m.row(j + 2);
  return m;
}

TimeScaling ScaleTimeToLimits(const JointTrajectory& joints, const ScaraLimits& limits, double fraction,
                              bool rest_at_ends) {
  limits.CheckInvariants();
  SKILL_THROW_UNLESS(std::isfinite(fraction) && fraction > 0.0 && fraction <= 1.0,
                     "time scaling fraction of the limits must be in (0, 1], got " << fraction);
  const Eigen::MatrixXd q = joints.q;
  RequireWellFormed(joints.t, q, "joint trajectory");
  SKILL_THROW_UNLESS(joints.qd.rows() == 0 || joints.qd.rows() == joints.t.size(),
                     "joint trajectory has " << joints.t.size() << " times but " << joints.qd.rows()
                                             << " rows of velocities");
  TimeScaling result;
  result.trajectory = joints;
  const Eigen::Index n = joints.t.size();
  if (n < 2) return result;

  const Eigen::MatrixXd v = IntervalVelocities(joints.t, q);
  const Eigen::MatrixXd a = PointAccelerations(joints.t, v, rest_at_ends);
  Eigen::VectorXd peak_v = v.cwiseAbs().colwise().maxCoeff().transpose();
  Eigen::VectorXd peak_a = a.cwiseAbs().colwise().maxCoeff().transpose();
  if (joints.qd.rows() == n) {
    // The stream is resampled from the interpolant, whose peaks between the knots the knots' finite
    // differences miss (~1% for a minimum-jerk profile at 100 Hz).
    const Eigen::MatrixXd qd = joints.qd;
    Eigen::VectorXd hermite_v, hermite_a;
    HermitePeaks(joints.t, q, qd, &hermite_v, &hermite_a);
    peak_v = peak_v.cwiseMax(hermite_v);
    peak_a = peak_a.cwiseMax(hermite_a);
  }
  double scale = 1.0;
  for (Joint j : kJoints) {
    const int c = static_cast<int>(j);
    // Speeds scale with 1 / s and accelerations with 1 / s^2 under t -> t0 + s (t - t0).
    scale = std::max(scale, peak_v(c) / (fraction * limits.max_velocity[j]));
    scale = std::max(scale, std::sqrt(peak_a(c) / (fraction * limits.max_acceleration[j])));
  }
  if (scale <= 1.0) return result;
  scale *= 1.0 + kScaleMargin;
  result.scale = scale;
  const double t0 = joints.t(0);
  result.trajectory.t = (joints.t.array() - t0) * scale + t0;
  if (joints.qd.rows() > 0) result.trajectory.qd = joints.qd / scale;
  return result;
}

LocalTimeScaling RetimeLocally(const JointTrajectory& joints, const ScaraLimits& limits, double fraction,
                               bool rest_at_ends, double window_s, int iterations) {
  SKILL_THROW_UNLESS(std::isfinite(window_s) && window_s > 0.0, "local re-timing window " << window_s << " s is not > 0");
  LocalTimeScaling out;
  const TimeScaling uniform = ScaleTimeToLimits(joints, limits, fraction, rest_at_ends);  // validates too
  out.uniform_scale = uniform.scale;
  out.trajectory = joints;
  const Eigen::Index n = joints.t.size();
  if (n < 3 || uniform.scale <= 1.0) {
    out.trajectory = uniform.trajectory;
    return out;
  }
  const Eigen::MatrixXd q = joints.q;
  Eigen::VectorXd t = joints.t;
  const double duration = t(n - 1) - t(0);
  Eigen::VectorXd need(n), widened(n), smooth(n);
  for (int it = 0; it < iterations; ++it) {
    const Eigen::MatrixXd qd = KnotVelocities(t, q, rest_at_ends);
    const Eigen::MatrixXd v = IntervalVelocities(t, q);
    const Eigen::MatrixXd a = PointAccelerations(t, v, rest_at_ends);
    // The factor each knot needs: its acceleration's square root, and the speeds of the intervals beside it
    // (the finite differences and the interpolant's peak inside each).
    need.setOnes();
    for (Eigen::Index i = 0; i < n; ++i) {
      for (Joint j : kJoints) {
        const int c = static_cast<int>(j);
        const double vmax = fraction * limits.max_velocity[j], amax = fraction * limits.max_acceleration[j];
        double r = std::sqrt(std::abs(a(i, c)) / amax);
        r = std::max(r, std::abs(qd(i, c)) / vmax);
        if (i + 1 < n) r = std::max(r, std::abs(v(i, c)) / vmax);
        if (i > 0) r = std::max(r, std::abs(v(i - 1, c)) / vmax);
        need(i) = std::max(need(i), r);
      }
    }
    if (need.maxCoeff() <= 1.0) break;
    // Slightly more than asked, so that the iteration converges from above rather than creeping up to it.
    need = (need.array() > 1.0).select(need.array() * 1.02, need.array());
    // Widen over the window (a running maximum), then smooth (a running mean): the pace changes gradually,
    // so that the warp itself adds little acceleration.
    Eigen::Index lo = 0, hi = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      while (t(i) - t(lo) > window_s) ++lo;
      while (hi + 1 < n && t(hi + 1) - t(i) <= window_s) ++hi;
      widened(i) = need.segment(lo, hi - lo + 1).maxCoeff();
    }
    lo = hi = 0;
    double sum = widened(0);
    for (Eigen::Index i = 0; i < n; ++i) {
      while (hi + 1 < n && t(hi + 1) - t(i) <= window_s) sum += widened(++hi);
      while (t(i) - t(lo) > window_s) sum -= widened(lo++);
      smooth(i) = std::max(1.0, sum / static_cast<double>(hi - lo + 1));
    }
    Eigen::VectorXd stretched(n);
    stretched(0) = t(0);
    for (Eigen::Index k = 0; k + 1 < n; ++k) {
      const double f = 0.5 * (smooth(k) + smooth(k + 1));
      stretched(k + 1) = stretched(k) + (t(k + 1) - t(k)) * f;
    }
    t = stretched;
  }
  JointTrajectory retimed;
  retimed.t = t;
  retimed.q = joints.q;
  retimed.qd = KnotVelocities(t, q, rest_at_ends);
  const TimeScaling rest = ScaleTimeToLimits(retimed, limits, fraction, rest_at_ends);
  out.trajectory = rest.trajectory;
  const Eigen::VectorXd& final_t = out.trajectory.t;
  out.duration_ratio = (final_t(n - 1) - final_t(0)) / duration;
  double peak = 1.0;
  for (Eigen::Index k = 0; k + 1 < n; ++k) {
    peak = std::max(peak, (final_t(k + 1) - final_t(k)) / (joints.t(k + 1) - joints.t(k)));
  }
  out.peak_factor = peak;
  if (out.duration_ratio >= uniform.scale) {  // the warp did no better than one factor: take that
    out.trajectory = uniform.trajectory;
    out.duration_ratio = out.peak_factor = uniform.scale;
  }
  return out;
}

JointTrajectory ResampleToRate(const JointTrajectory& joints, double rate_hz) {
  const Eigen::MatrixXd q = joints.q;
  RequireWellFormed(joints.t, q, "joint trajectory");
  const Eigen::MatrixXd qd = joints.qd;
  SKILL_THROW_UNLESS(qd.rows() == joints.t.size() && qd.allFinite(),
                     "joint trajectory needs finite knot velocities for every point, has "
                         << qd.rows() << " rows for " << joints.t.size() << " points");
  Eigen::VectorXd t;
  Eigen::MatrixXd p, m;
  HermiteResample(joints.t, q, qd, rate_hz, &t, &p, &m);
  JointTrajectory out;
  out.t = std::move(t);
  out.q = p;
  out.qd = m;
  return out;
}

ToolTrajectory ResampleToRate(const ToolTrajectory& plan, double rate_hz, bool rest_at_ends) {
  const Eigen::MatrixXd pose = plan.pose;
  const Eigen::MatrixXd m = KnotVelocities(plan.t, pose, rest_at_ends);
  Eigen::VectorXd t;
  Eigen::MatrixXd p, md;
  HermiteResample(plan.t, pose, m, rate_hz, &t, &p, &md);
  ToolTrajectory out;
  out.t = std::move(t);
  out.pose = p;
  return out;
}

}  // namespace skill::learning
