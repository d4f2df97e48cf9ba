#include "robot/arm_check.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"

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

// One operation's rows on one branch and turn, by the agent's own conversion: no violations if they pass; and
// whether any of them is about R's range (then another quarter turn may pass).
struct RowsCheck {
  std::vector<std::string> violations;
  bool about_r = false;
};

RowsCheck CheckRows(const ToolTrajectory& rows, const std::vector<Eigen::Index>& bounds, Elbow elbow,
                    const RobotProfile& profile, double* slowdown) {
  RowsCheck out;
  const std::string branch = std::string(ElbowName(elbow)) + " elbow: ";
  const ScaraLimits& l = profile.limits;
  const IkSolution first = InverseKinematics(
      ToolPose{rows.pose(0, 0), rows.pose(0, 1), rows.pose(0, 2), rows.pose(0, 3)}, elbow, l);
  if (!first.ok()) {
    out.violations.push_back(branch + "point 0 (t = " + Num(rows.t(0)) + " s): " + first.reason);
    // The reason names every joint out of its range, R among them.
    out.about_r = first.failure == IkFailure::kJointLimit &&
                  (first.joints.r < l.lower(Joint::kR) - 1e-12 || first.joints.r > l.upper(Joint::kR) + 1e-12);
    return out;
  }
  // Geometry over the whole operation (one branch, R continuous); timing per stretch between gripper events,
  // each from rest to rest as the agent runs it.
  MotionTolerances tol;
  const JointConversion all = ConvertToJoints(rows, elbow, l, first.joints, tol);
  for (const Violation& v : all.violations) {
    if (IsTiming(v)) continue;
    out.violations.push_back(branch + v.message);
    out.about_r = out.about_r || (v.kind == ViolationKind::kJointLimit && v.joint == static_cast<int>(Joint::kR));
  }
  if (!out.violations.empty()) return out;
  // Every stretch within the profile's fraction of the limits, from and to rest: also when the whole operation
  // is within the full limits (a fraction below 1, and a stretch's rest at a gripper event, can need more).
  *slowdown = 1.0;
  for (std::size_t s = 0; s + 1 < bounds.size(); ++s) {
    const Eigen::Index a = bounds[s], b = bounds[s + 1];
    if (b - a < 2) continue;
    JointTrajectory stretch;
    stretch.t = all.joints.t.segment(a, b - a + 1);
    stretch.q = all.joints.q.middleRows(a, b - a + 1);
    // One uniform factor from the knots' finite differences first (cheap): well within the allowance, the
    // stretch passes (the agent's local re-timing only does better). Near it, the local re-timing decides.
    const double uniform = ScaleTimeToLimits(stretch, l, profile.limit_fraction, true).scale;
    if (uniform * 1.1 <= profile.max_slowdown) {
      *slowdown = std::max(*slowdown, uniform);
      continue;
    }
    stretch.qd = KnotVelocities(stretch.t, stretch.q, /*rest_at_ends=*/true);
    const LocalTimeScaling r = RetimeLocally(stretch, l, profile.limit_fraction, /*rest_at_ends=*/true);
    *slowdown = std::max(*slowdown, r.duration_ratio);
    if (r.duration_ratio > profile.max_slowdown) {
      out.violations.push_back(branch + "points " + std::to_string(a) + "-" + std::to_string(b) + " (t = " +
                               Num(rows.t(a)) + "-" + Num(rows.t(b)) + " s) would have to be slowed down " +
                               Num(r.duration_ratio) + "x (locally up to " + Num(r.peak_factor) +
                               "x) to stay within " + Num(100.0 * profile.limit_fraction) +
                               "% of the joint limits, more than the allowed " + Num(profile.max_slowdown) + "x");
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
  // The text is made only for a point out of reach (this runs for every goal of every plan).
  const auto where = [&point]() {
    return "(" + Num(point.x()) + ", " + Num(point.y()) + ", " + Num(point.z()) + ") m: ";
  };
  if (d > l.max_reach_m()) {
    return where() + Num(d) + " m from the base, beyond the arm's reach " + Num(l.max_reach_m()) + " m";
  }
  if (d < l.min_reach_m()) {
    return where() + Num(d) + " m from the base, inside the inner circle " + Num(l.min_reach_m()) + " m";
  }
  if (point.z() < l.z_min_m || point.z() > l.z_max_m()) {
    return where() + "Z = " + Num(point.z()) + " m outside the stroke [" + Num(l.z_min_m) + ", " + Num(l.z_max_m()) +
           "] m";
  }
  // The stretched arm (J2 = 0) is singular: the joints cannot follow a path through it, nor one to a point on
  // it from any side but radially, and the arm's own repeatability puts it on either branch.
  constexpr double kSingularMargin = 0.002;
  if (d > l.max_reach_m() - kSingularMargin) {
    return where() + Num(d) + " m from the base, within " + Num(kSingularMargin * 1000.0) +
           " mm of the reach: the arm stretched (J2 = 0) is singular there";
  }
  std::string branches;
  for (Elbow e : Allowed(profile)) {
    const IkSolution ik = InverseKinematics(ToolPose{point.x(), point.y(), point.z(), 0.0}, e, l);
    if (ik.ok() || (ik.failure == IkFailure::kJointLimit && ik.joint == Joint::kR)) return "";
    branches += (branches.empty() ? "" : "; ") + ik.reason;
  }
  return where() + "no elbow branch reaches it within the joint ranges (" + branches + ")";
}

namespace {

// One operation of a task: its rows [first, last] and the stretches between its gripper events (row offsets from
// `first`, sorted, 0 and last - first included).
struct OperationSpan {
  int operation = 0;
  Eigen::Index first = 0;
  Eigen::Index last = -1;
  std::vector<Eigen::Index> bounds;
};

std::vector<OperationSpan> Operations(const TaskTrajectory& task) {
  const Eigen::Index n = task.trajectory.size();
  std::vector<OperationSpan> out;
  for (const TaskSegment& s : task.segments) {
    if (out.empty() || out.back().operation != s.operation) {
      OperationSpan span;
      span.operation = s.operation;
      span.first = n;
      out.push_back(std::move(span));
    }
  }
  for (OperationSpan& op : out) {
    for (const TaskSegment& s : task.segments) {
      if (s.operation != op.operation) continue;
      op.first = std::min(op.first, s.first_row);
      op.last = std::max(op.last, s.last_row);
    }
    const Eigen::Index m = op.last - op.first + 1;
    op.bounds.push_back(0);
    // The rows at each of its gripper events' times (the times increase: a binary search, then the rows within
    // 1e-9 s).
    const double* t = task.trajectory.t.data();
    for (const GripperEvent& e : task.gripper) {
      if (e.operation != op.operation) continue;
      for (const double* p = std::lower_bound(t + op.first, t + op.first + m, e.t - 1e-9);
           p != t + op.first + m && std::abs(*p - e.t) <= 1e-9; ++p) {
        op.bounds.push_back(p - (t + op.first));
      }
    }
    op.bounds.push_back(m - 1);
    std::sort(op.bounds.begin(), op.bounds.end());
    op.bounds.erase(std::unique(op.bounds.begin(), op.bounds.end()), op.bounds.end());
  }
  return out;
}

// The reference check of one operation on one branch (the agent's ConvertToJoints on each quarter turn, as the
// robot agent tries them): true and `check` filled if a turn passes; otherwise the quarter-0 violations are
// appended to `violations` (if given).
bool ReferenceElbow(const TaskTrajectory& task, const Eigen::VectorXd& yaw, const OperationSpan& op, Elbow elbow,
                    const RobotProfile& profile, OperationArmCheck* check, std::vector<std::string>* violations) {
  const Eigen::Index m = op.last - op.first + 1;
  ToolTrajectory rows;
  rows.t = task.trajectory.t.segment(op.first, m);
  rows.pose.resize(m, 4);
  rows.pose.leftCols<3>() = task.trajectory.x.middleRows(op.first, m);
  for (int quarter : kTurns) {
    rows.pose.col(3) = yaw.segment(op.first, m).array() + quarter * kQuarter;
    double slowdown = 1.0;
    RowsCheck r = CheckRows(rows, op.bounds, elbow, profile, &slowdown);
    if (r.violations.empty()) {
      check->feasible = true;
      check->elbow = elbow;
      check->quarter_turns = quarter;
      check->slowdown = slowdown;
      return true;
    }
    if (quarter == 0 && violations != nullptr) {
      violations->insert(violations->end(), r.violations.begin(), r.violations.end());
    }
    if (!r.about_r) return false;  // another quarter turn changes R only
  }
  return false;
}

// The fast check of one operation on one branch: the same decision as ReferenceElbow on every quarter turn, from
// one pass over the rows (a few vectorised array passes: each point's and each step's quantities are independent
// of the others') without a trigonometric call per point, or kUnsure where a quantity lies within round-off of a
// limit (or the case is unusual: a big step, J1 near its +-pi wrap, a non-finite value, a stretch near the
// slow-down allowance), for the reference to decide. Why one pass serves every quarter turn: the turn changes
// only R, by a constant (R = yaw - J1 - J2 + 2 pi k, continuous along the operation), so J1, J2 and Z, the
// continuity and every joint's speeds and accelerations are the same on all turns and only R's range is checked
// per turn.
//
// The joint quantities without atan2/sincos (law of cosines and dot/cross products):
//   cos J2 = (d^2 - l1^2 - l2^2) / (2 l1 l2), sin J2 = +-sqrt(1 - cos^2 J2) on the branch;
//   d^2 (cos J1, sin J1) = w = (x k1 + y k2, y k1 - x k2), k = (l1 + l2 cos J2, l2 sin J2), |k| = d;
//   the ranges |J1| <= J1max and |J2| <= J2max as cos J1 >= cos J1max and cos J2 >= cos J2max;
//   each step's joint increment as the angle between consecutive unit vectors, asin(cross) by its series;
//   the joint-space midpoint's deviation from the chord (CheckJoints' continuity) bounded by
//   (l1 dJ1^2 + l2 d(J1 + J2)^2) / 8 (each link's arc sagitta), computed exactly only where the bound reaches the
//   tolerance.
enum class Verdict { kPass, kFail, kUnsure };

struct FastElbowResult {
  Verdict verdict = Verdict::kUnsure;
  int quarter_turns = 0;
  double slowdown = 1.0;
};

// The angle from unit vector a to unit vector b given cross = a x b = sin(angle) and dot = a . b. Small steps by
// the series of asin (|s| <= 0.05: the first omitted term, 63 s^11 / 2816, is below 2.3e-15 |s|).
inline double StepAngle(double cross, double dot) {
  if (dot > 0.0 && std::abs(cross) <= 0.05) {
    const double q = cross * cross;
    return cross * (1.0 + q * (1.0 / 6.0 + q * (3.0 / 40.0 + q * (5.0 / 112.0 + q * (35.0 / 1152.0)))));
  }
  return std::atan2(cross, dot);
}

// The series of StepAngle on arrays (the caller handles the elements outside its range).
template <typename A>
auto AsinSeries(const A& s) {
  const auto q = s * s;
  return s * (1.0 + q * (1.0 / 6.0 + q * (3.0 / 40.0 + q * (5.0 / 112.0 + q * (35.0 / 1152.0)))));
}

// The smallest and largest of 0 and the prefix sums of d[0 .. n - 1] (kept in registers: a separate function).
[[gnu::noinline]] void PrefixSumRange(const double* d, Eigen::Index n, double* lo, double* hi) {
  double sum = 0.0, mn = 0.0, mx = 0.0;
  for (Eigen::Index k = 0; k < n; ++k) {
    sum += d[k];
    mn = sum < mn ? sum : mn;
    mx = sum > mx ? sum : mx;
  }
  *lo = mn;
  *hi = mx;
}

// Scratch columns for FastElbow, per thread, grown but never shrunk (no allocation per plan once warm).
enum ScratchColumn {
  kD2, kC2, kS2, kUx, kUy,               // per point
  kCross1, kDot1, kCross2, kDot2,        // per interval
  kStepJ1, kStepJ2, kStepR, kInvH,       // per interval
  kVJ1, kVJ2, kVZ, kVR,                  // per interval: the joint velocities
  kInvSpan,                              // per interior point: 2 / (t(i + 1) - t(i - 1))
  kScratchColumns
};
using Scratch = Eigen::Array<double, Eigen::Dynamic, kScratchColumns>;

FastElbowResult FastElbow(const TaskTrajectory& task, const Eigen::VectorXd& yaw, const OperationSpan& op,
                          Elbow elbow, const RobotProfile& profile) {
  FastElbowResult out;
  const ScaraLimits& L = profile.limits;
  // Margins: far above the round-off between this computation and the reference's (~1e-15 relative), far below
  // anything physical. Within them the reference decides.
  constexpr double kLen = 1e-10, kCos = 1e-9, kAngle = 1e-9, kRel = 1e-9, kSlack = 1e-12;
  constexpr double kPi = 3.14159265358979323846;
  const double l1 = L.link1_m, l2 = L.link2_m, sumsq = l1 * l1 + l2 * l2, inv_2l1l2 = 1.0 / (2.0 * l1 * l2);
  const double sigma = elbow == Elbow::kRight ? 1.0 : -1.0;
  const double reach_hi = L.max_reach_m(), reach_lo = L.min_reach_m();
  const double d2_fail_hi = (reach_hi + kLen) * (reach_hi + kLen), d2_sure_hi = (reach_hi - kLen) * (reach_hi - kLen);
  const double d2_fail_lo = reach_lo > kLen ? (reach_lo - kLen) * (reach_lo - kLen) : -1.0;
  const double d2_sure_lo = (reach_lo + kLen) * (reach_lo + kLen);
  const double cos_j1 = std::cos(L.j1_max_rad), cos_j2 = std::cos(L.j2_max_rad);
  const double z_lo = L.z_min_m - kSlack, z_hi = L.z_max_m() + kSlack;
  const double tol = MotionTolerances{}.path_deviation_m;
  const Eigen::Index m = op.last - op.first + 1;
  const auto t = task.trajectory.t.segment(op.first, m).array();
  const auto x = task.trajectory.x.col(0).segment(op.first, m).array();
  const auto y = task.trajectory.x.col(1).segment(op.first, m).array();
  const auto z = task.trajectory.x.col(2).segment(op.first, m).array();
  const auto w = yaw.segment(op.first, m).array();
  // Every value finite: v * 0 is 0 for a finite v and NaN otherwise, and the sum of those is NaN if any is (one
  // vectorised pass; Eigen's allFinite tests element by element).
  if (!std::isfinite((t * 0.0 + x * 0.0 + y * 0.0 + z * 0.0 + w * 0.0).sum())) return out;
  if (m >= 2 && !((t.tail(m - 1) - t.head(m - 1)).minCoeff() > 0.0)) return out;
  // Z is the pose's z: the reference's very comparison.
  if (z.minCoeff() < z_lo || z.maxCoeff() > z_hi) {
    out.verdict = Verdict::kFail;
    return out;
  }

  // The branch is tried at the operation's ends and gripper events first (where a branch usually fails: the pick
  // or the place beyond J1's range on it), before the passes over every row.
  for (const Eigen::Index b : op.bounds) {
    const double px = x(b), py = y(b), pd2 = px * px + py * py;
    const double pc2 = std::clamp((pd2 - sumsq) * inv_2l1l2, -1.0, 1.0);
    const double ps2 = sigma * std::sqrt(std::max(0.0, 1.0 - pc2 * pc2));
    const double pwx = px * (l1 + l2 * pc2) + py * (l2 * ps2);  // d^2 cos J1, as below
    if (pd2 > d2_fail_hi || pd2 < d2_fail_lo || pc2 < cos_j2 - kCos || pwx < (cos_j1 - kCos) * pd2) {
      out.verdict = Verdict::kFail;
      return out;
    }
  }

  thread_local Scratch scratch;
  if (scratch.rows() < m) scratch.resize(m, Eigen::NoChange);
  const auto col = [&](ScratchColumn c, Eigen::Index n) { return scratch.col(c).head(n); };

  // Every point's own checks (the reach, J2's and J1's ranges), all points at once (independent of each other).
  auto d2 = col(kD2, m), c2 = col(kC2, m), s2 = col(kS2, m), ux = col(kUx, m), uy = col(kUy, m);
  d2 = x * x + y * y;
  const double d2_max = d2.maxCoeff(), d2_min = d2.minCoeff();
  if (d2_max > d2_fail_hi || d2_min < d2_fail_lo) {
    out.verdict = Verdict::kFail;
    return out;
  }
  if (d2_max > d2_sure_hi || d2_min < d2_sure_lo) return out;
  c2 = ((d2 - sumsq) * inv_2l1l2).max(-1.0).min(1.0);
  const double c2_min = c2.minCoeff();
  if (c2_min < cos_j2 - kCos) {
    out.verdict = Verdict::kFail;
    return out;
  }
  if (c2_min < cos_j2 + kCos) return out;
  s2 = sigma * (1.0 - c2 * c2).max(0.0).sqrt();
  // d^2 (cos J1, sin J1) = (x k1 + y k2, y k1 - x k2), k = (l1 + l2 cos J2, l2 sin J2); divided by d^2.
  uy = 1.0 / d2;  // (for the moment)
  ux = (x * (l1 + l2 * c2) + y * (l2 * s2)) * uy;
  uy = (y * (l1 + l2 * c2) - x * (l2 * s2)) * uy;
  const double cos_j1_min = ux.minCoeff();
  if (cos_j1_min < cos_j1 - kCos) {
    out.verdict = Verdict::kFail;
    return out;
  }
  if (cos_j1_min < cos_j1 + kCos) return out;
  if (L.j1_max_rad > 0.5 * kPi && cos_j1_min < 0.0) return out;  // J1 may wrap at +-pi: the reference's business
  const double j1_0 = std::atan2(uy(0), ux(0)), j2_0 = std::atan2(s2(0), c2(0));

  double r_min = 0.0, r_max = 0.0;
  if (m >= 2) {
    const Eigen::Index n = m - 1;  // intervals
    auto cross1 = col(kCross1, n), dot1 = col(kDot1, n), cross2 = col(kCross2, n), dot2 = col(kDot2, n);
    auto d_j1 = col(kStepJ1, n), d_j2 = col(kStepJ2, n), d_r = col(kStepR, n), inv_h = col(kInvH, n);
    cross1 = ux.head(n) * uy.tail(n) - uy.head(n) * ux.tail(n);
    dot1 = ux.head(n) * ux.tail(n) + uy.head(n) * uy.tail(n);
    cross2 = c2.head(n) * s2.tail(n) - s2.head(n) * c2.tail(n);
    dot2 = c2.head(n) * c2.tail(n) + s2.head(n) * s2.tail(n);
    d_j1 = AsinSeries(cross1);
    d_j2 = AsinSeries(cross2);
    // Steps past the series' range (fast or sparse plans): atan2.
    if (cross1.abs().maxCoeff() > 0.05 || dot1.minCoeff() <= 0.0 || cross2.abs().maxCoeff() > 0.05 ||
        dot2.minCoeff() <= 0.0) {
      for (Eigen::Index k = 0; k < n; ++k) {
        d_j1(k) = StepAngle(cross1(k), dot1(k));
        d_j2(k) = StepAngle(cross2(k), dot2(k));
      }
    }
    if (d_j1.abs().maxCoeff() > 1.0 || d_j2.abs().maxCoeff() > 1.0) return out;
    d_r = (w.tail(n) - w.head(n)) - (d_j1 + d_j2);
    if (d_r.abs().maxCoeff() > 3.0) return out;  // R's nearest turn would be ambiguous
    // Continuity (CheckJoints): the arcs' sagittas bound the deviation; exact only near the tolerance.
    const double sagitta = ((l1 * d_j1.square() + l2 * (d_j1 + d_j2).square()) * 0.125).maxCoeff();
    if (sagitta >= tol * (1.0 - 1e-6)) {
      for (Eigen::Index k = 0; k < n; ++k) {
        const double dj12 = d_j1(k) + d_j2(k);
        if ((l1 * d_j1(k) * d_j1(k) + l2 * dj12 * dj12) * 0.125 < tol * (1.0 - 1e-6)) continue;
        // Link 1's and link 2's (J1 + J2) directions at both ends, and at the joint-space midpoint (bisectors).
        const double ax = ux(k), ay = uy(k), bx = ux(k + 1), by = uy(k + 1);
        const double avx = c2(k) * ax - s2(k) * ay, avy = s2(k) * ax + c2(k) * ay;
        const double bvx = c2(k + 1) * bx - s2(k + 1) * by, bvy = s2(k + 1) * bx + c2(k + 1) * by;
        const double n1 = std::hypot(ax + bx, ay + by), n2 = std::hypot(avx + bvx, avy + bvy);
        const double dx = l1 * (ax + bx) / n1 + l2 * (avx + bvx) / n2 - 0.5 * (l1 * (ax + bx) + l2 * (avx + bvx));
        const double dy = l1 * (ay + by) / n1 + l2 * (avy + bvy) / n2 - 0.5 * (l1 * (ay + by) + l2 * (avy + bvy));
        const double dev = std::hypot(dx, dy);
        if (dev > tol * (1.0 + 1e-8)) {
          out.verdict = Verdict::kFail;
          return out;
        }
        if (dev > tol * (1.0 - 1e-8)) return out;
      }
    }
    // R's offset from point 0 along the operation (its range on each quarter turn below).
    PrefixSumRange(d_r.data(), n, &r_min, &r_max);
    // Timing: per stretch between gripper events, its speeds and its accelerations (from and to rest at its
    // ends) as ScaleTimeToLimits measures them.
    // Plans come at one dt: then 1 / h, and the interior points' 2 / (t(i + 1) - t(i - 1)), are one value (the
    // intervals agree within 1e-13, far inside the margins).
    inv_h = t.tail(n) - t.head(n);
    const double h_min = inv_h.minCoeff(), h_max = inv_h.maxCoeff();
    const bool uniform = h_max - h_min <= 1e-13 * h_min;
    if (uniform) {
      inv_h.setConstant(1.0 / h_min);
    } else {
      inv_h = 1.0 / inv_h;
    }
    auto v_j1 = col(kVJ1, n), v_j2 = col(kVJ2, n), v_z = col(kVZ, n), v_r = col(kVR, n);
    v_j1 = d_j1 * inv_h;
    v_j2 = d_j2 * inv_h;
    v_z = (z.tail(n) - z.head(n)) * inv_h;
    v_r = d_r * inv_h;
    auto inv_span = col(kInvSpan, m);
    if (m >= 3) {
      if (uniform) {
        inv_span.segment(1, m - 2).setConstant(1.0 / h_min);
      } else {
        inv_span.segment(1, m - 2) = 2.0 / (t.tail(m - 2) - t.head(m - 2));
      }
    }
    const double f = profile.limit_fraction;
    const double inv_v[4] = {1.0 / (f * L.max_velocity.j1), 1.0 / (f * L.max_velocity.j2),
                             1.0 / (f * L.max_velocity.z), 1.0 / (f * L.max_velocity.r)};
    const double inv_a[4] = {1.0 / (f * L.max_acceleration.j1), 1.0 / (f * L.max_acceleration.j2),
                             1.0 / (f * L.max_acceleration.z), 1.0 / (f * L.max_acceleration.r)};
    for (std::size_t s = 0; s + 1 < op.bounds.size(); ++s) {
      const Eigen::Index a = op.bounds[s], b = op.bounds[s + 1];
      if (b - a < 2) continue;
      double scale = 1.0;
      const ScratchColumn velocity[4] = {kVJ1, kVJ2, kVZ, kVR};
      for (int c = 0; c < 4; ++c) {
        const auto v = scratch.col(velocity[c]);
        const double peak_v = v.segment(a, b - a).abs().maxCoeff();
        double peak_a = std::max(std::abs(v(a)) * 2.0 * inv_h(a), std::abs(v(b - 1)) * 2.0 * inv_h(b - 1));
        // Interior points a + 1 .. b - 1: the difference of the intervals beside each over half their span.
        peak_a = std::max(peak_a, ((v.segment(a + 1, b - a - 1) - v.segment(a, b - a - 1)).abs() *
                                   inv_span.segment(a + 1, b - a - 1)).maxCoeff());
        scale = std::max({scale, peak_v * inv_v[c], std::sqrt(peak_a * inv_a[c])});
      }
      if (scale > 1.0) scale *= 1.0 + 1e-9;  // ScaleTimeToLimits' margin
      // Within the allowance by a margin the stretch passes on its uniform factor; near it the reference's local
      // re-timing decides.
      if (!(scale * 1.1 <= profile.max_slowdown * (1.0 - kRel))) return out;
      out.slowdown = std::max(out.slowdown, scale);
    }
  }
  // J1, J2, Z, continuity and timing pass on every quarter turn: the first turn whose R stays in its range.
  const double r_hi = L.r_max_rad;
  for (int quarter : kTurns) {
    const double r0 = std::remainder((yaw(op.first) + quarter * kQuarter) - j1_0 - j2_0, 2.0 * kPi);
    if (std::abs(r0) > kPi - kAngle) return out;
    const double lo = r0 + r_min, hi = r0 + r_max;
    if (lo >= -r_hi + kAngle && hi <= r_hi - kAngle) {
      out.verdict = Verdict::kPass;
      out.quarter_turns = quarter;
      return out;
    }
    if (!(lo < -r_hi - kAngle || hi > r_hi + kAngle)) return out;
  }
  out.verdict = Verdict::kFail;
  return out;
}

// The branches of `allowed` that reach `point` within J1's and J2's ranges.
std::vector<Elbow> BranchesReaching(const Eigen::Vector3d& point, const std::vector<Elbow>& allowed,
                                    const ScaraLimits& limits) {
  std::vector<Elbow> out;
  for (Elbow e : allowed) {
    const IkSolution ik = InverseKinematics(ToolPose{point.x(), point.y(), point.z(), 0.0}, e, limits);
    if (ik.ok() || (ik.failure == IkFailure::kJointLimit && ik.joint != Joint::kJ1 && ik.joint != Joint::kJ2)) {
      out.push_back(e);
    }
  }
  return out;
}

// Why an operation refused on every branch would have needed a branch switch while holding the object: its pick
// reachable only on one branch and its place only on the other ("" otherwise). A switch passes through the
// stretched arm, which is done only at rest between operations (robot_agent::PrepareOperations), never carrying.
std::string SwitchWhileHolding(const TaskTrajectory& task, const OperationSpan& op, const RobotProfile& profile) {
  Eigen::Index pick = -1, place = -1;
  for (const TaskSegment& s : task.segments) {
    if (s.operation != op.operation) continue;
    if (s.phase == Phase::kApproachPick) pick = s.last_row;
    if (s.phase == Phase::kArrivePlace) place = s.last_row;
  }
  if (pick < 0 || place < 0) return "";
  const std::vector<Elbow> allowed = Allowed(profile);
  const Eigen::Vector3d p = task.trajectory.x.row(pick).transpose(), q = task.trajectory.x.row(place).transpose();
  const std::vector<Elbow> at_pick = BranchesReaching(p, allowed, profile.limits);
  const std::vector<Elbow> at_place = BranchesReaching(q, allowed, profile.limits);
  if (at_pick.size() != 1 || at_place.size() != 1 || at_pick[0] == at_place[0]) return "";
  return std::string("the pick (") + Num(p.x()) + ", " + Num(p.y()) + ", " + Num(p.z()) + ") m is reachable only on the " +
         ElbowName(at_pick[0]) + " elbow and the place (" + Num(q.x()) + ", " + Num(q.y()) + ", " + Num(q.z()) +
         ") m only on the " + ElbowName(at_place[0]) +
         " one: the operation would need an elbow switch while holding the object (a switch passes through the "
         "stretched arm and is made only at rest between operations)";
}

// The reference check of one operation, every allowed branch (the explanation of a refusal).
OperationArmCheck ReferenceOperation(const TaskTrajectory& task, const Eigen::VectorXd& yaw, const OperationSpan& op,
                                     const RobotProfile& profile) {
  OperationArmCheck check;
  check.operation = op.operation;
  for (Elbow elbow : Allowed(profile)) {
    if (ReferenceElbow(task, yaw, op, elbow, profile, &check, &check.violations)) {
      check.violations.clear();
      break;
    }
  }
  if (!check.feasible) {
    const std::string why = SwitchWhileHolding(task, op, profile);
    if (!why.empty()) check.violations.insert(check.violations.begin(), why);
  }
  return check;
}

void CheckInputs(const TaskTrajectory& task, const Eigen::VectorXd& yaw, const RobotProfile& profile) {
  profile.CheckInvariants();
  const Eigen::Index n = task.trajectory.size();
  SKILL_THROW_UNLESS(yaw.size() == n, "arm check: " << yaw.size() << " yaws for " << n << " points");
}

}  // namespace

std::vector<OperationArmCheck> CheckTaskOnArm(const TaskTrajectory& task, const Eigen::VectorXd& yaw,
                                              const RobotProfile& profile, ArmCheckCounts* counts) {
  CheckInputs(task, yaw, profile);
  std::vector<OperationArmCheck> out;
  for (const OperationSpan& op : Operations(task)) {
    OperationArmCheck check;
    check.operation = op.operation;
    for (Elbow elbow : Allowed(profile)) {
      const FastElbowResult fast = FastElbow(task, yaw, op, elbow, profile);
      if (fast.verdict == Verdict::kPass) {
        if (counts != nullptr) ++counts->fast_pass;
        check.feasible = true;
        check.elbow = elbow;
        check.quarter_turns = fast.quarter_turns;
        check.slowdown = fast.slowdown;
        break;
      }
      if (fast.verdict == Verdict::kFail) {
        if (counts != nullptr) ++counts->fast_fail;
        continue;
      }
      if (counts != nullptr) ++counts->reference;
      if (ReferenceElbow(task, yaw, op, elbow, profile, &check, nullptr)) break;
    }
    // A refusal is explained by the reference's own violations (the quarter-0 ones of each branch).
    if (!check.feasible) check = ReferenceOperation(task, yaw, op, profile);
    out.push_back(std::move(check));
  }
  return out;
}

std::vector<OperationArmCheck> CheckTaskOnArmReference(const TaskTrajectory& task, const Eigen::VectorXd& yaw,
                                                       const RobotProfile& profile) {
  CheckInputs(task, yaw, profile);
  std::vector<OperationArmCheck> out;
  for (const OperationSpan& op : Operations(task)) out.push_back(ReferenceOperation(task, yaw, op, profile));
  return out;
}

}  // namespace skill::learning
