// The HITBOT Z-Arm 2140 SCARA: kinematics, and the checks a planned trajectory must pass before any motion.
//
// Frame and units: the robot base frame of sim/cell.h (x forward, z up, the table is z = 0), metres, radians,
// seconds. J1 turns the first link about the base's z axis (J1 = 0 points the arm along +x), J2 the second
// link relative to the first, Z is the height of the tool point, R turns the tool about its vertical axis.
// The tool point lies on R's axis at the end of the second link, so it does not depend on R.
//
// The robot agent plans in Cartesian space (the skill server's trajectory) and streams joints: it converts
// with ConvertToJoints, which rejects -- never clamps -- anything the arm cannot do, optionally slows an
// over-fast plan with ScaleTimeToLimits, and resamples to the controller's rate with ResampleToRate.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// Degrees to radians, for the limits' defaults (the datasheet states degrees).
inline constexpr double kScaraRadPerDeg = 3.14159265358979323846 / 180.0;

/// The four joints in the order of JointState and of JointTrajectory's columns.
enum class Joint { kJ1 = 0, kJ2 = 1, kZ = 2, kR = 3 };
inline constexpr int kScaraJoints = 4;

/// "J1", "J2", "Z" or "R".
const char* JointName(Joint joint);

/// Positions of the four joints (rad, rad, m, rad); also used for per-joint quantities such as limits and
/// tolerances (then rad/s, m/s, ... as the field says).
struct JointState {
  double j1 = 0.0;
  double j2 = 0.0;
  double z = 0.0;
  double r = 0.0;

  double& operator[](Joint joint);
  double operator[](Joint joint) const;
};

/// The elbow branch, the HITBOT SDK's `lr` (which integer the SDK uses for which side is the bridge's
/// business). Viewed from above, the elbow of a right arm lies to the right of the line from the base to the
/// tool: J2 >= 0. A left arm has J2 <= 0. J2 = 0 (the arm stretched) belongs to both.
enum class Elbow { kLeft, kRight };

/// "left" or "right".
const char* ElbowName(Elbow elbow);

/// The arm's geometry and limits. Geometry and ranges are the Z-Arm 2140's datasheet figures (DESIGN.md,
/// "The robot"). The speed and acceleration defaults are ASSUMPTIONS, chosen to be plausible for a 2 kg
/// desktop SCARA rated ~1 m/s linear: J1 and J2 at 180 deg/s give 1.26 m/s at full reach; accelerations are
/// four times the speed per second (full speed in 0.25 s). Measure the real arm before relying on them.
struct ScaraLimits {
  double link1_m = 0.200;                          ///< J1 axis to J2 axis
  double link2_m = 0.200;                          ///< J2 axis to the tool (R) axis
  double j1_max_rad = 90.0 * kScaraRadPerDeg;   ///< J1 in [-j1_max, j1_max]
  double j2_max_rad = 164.0 * kScaraRadPerDeg;  ///< J2 in [-j2_max, j2_max]
  /// Z in [z_min, z_min + z_stroke] as the tool point's height in the base frame. The default puts the
  /// 210 mm stroke on [0, 0.21] m: the table (0), the pegs' tops (0.05), and the approach and retreat
  /// heights of the demonstrations (up to ~0.18-0.20) are all inside.
  double z_min_m = 0.0;
  double z_stroke_m = 0.210;
  double r_max_rad = 180.0 * kScaraRadPerDeg;      ///< R in [-r_max, r_max]
  JointState max_velocity{180.0 * kScaraRadPerDeg, 180.0 * kScaraRadPerDeg, 0.5,
                          360.0 * kScaraRadPerDeg};  ///< rad/s, rad/s, m/s, rad/s (assumed)
  JointState max_acceleration{720.0 * kScaraRadPerDeg, 720.0 * kScaraRadPerDeg, 2.0,
                              1440.0 * kScaraRadPerDeg};  ///< rad/s^2, rad/s^2, m/s^2, rad/s^2 (assumed)

  double z_max_m() const { return z_min_m + z_stroke_m; }
  double lower(Joint joint) const;  ///< the joint's lower position limit
  double upper(Joint joint) const;  ///< the joint's upper position limit
  double min_reach_m() const;       ///< |l1 - l2|: the inner circle of the annulus the tool can reach
  double max_reach_m() const { return link1_m + link2_m; }

  /// Throws LearningError unless the links are positive and finite, the ranges non-empty and inside one
  /// turn (|J1|, |J2|, |R| <= pi), the stroke positive, and every speed and acceleration limit positive.
  void CheckInvariants() const;
};

/// The tool point and the tool's yaw (rotation about z from +x), metres and radians.
struct ToolPose {
  double x = 0.0;
  double y = 0.0;
  double z = 0.0;
  double yaw = 0.0;
};

/// Forward kinematics: x = l1 cos J1 + l2 cos(J1 + J2), y likewise with sin, z = Z, yaw = J1 + J2 + R
/// (not wrapped, so that it is continuous in the joints).
ToolPose ForwardKinematics(const JointState& joints, const ScaraLimits& limits);

enum class IkFailure {
  kNone,
  kNonFinite,    ///< a pose component is NaN or infinite
  kUnreachable,  ///< the distance from the base lies outside [|l1 - l2|, l1 + l2]
  kJointLimit,   ///< a solution exists on this branch, but a joint lies outside its range
};

/// The result of InverseKinematics: the joints, or the reason there are none.
struct IkSolution {
  JointState joints;  ///< the solution when ok(); on kJointLimit the out-of-range solution, for diagnostics
  IkFailure failure = IkFailure::kNone;
  Joint joint = Joint::kJ1;  ///< kJointLimit: the first joint out of range (J1, J2, Z, R order)
  double value = 0.0;        ///< kUnreachable: the distance from the base, m; kJointLimit: the joint's value
  std::string reason;        ///< empty when ok(); otherwise names the joint (all out-of-range joints), value, limit

  bool ok() const { return failure == IkFailure::kNone; }
};

/// Closed-form inverse kinematics on the fixed `elbow` branch: cos J2 = (d^2 - l1^2 - l2^2) / (2 l1 l2) with
/// J2's sign given by the branch, J1 = atan2(y, x) - atan2(l2 sin J2, l1 + l2 cos J2), Z = z, and
/// R = yaw - J1 - J2 + 2 pi k with k chosen to put R nearest `r_near` (the previous R on a trajectory, so R
/// turns continuously instead of wrapping; 0 for a lone pose). Never clamps and never switches branch: a
/// pose the branch cannot reach within the joint ranges is a failure that says why.
IkSolution InverseKinematics(const ToolPose& pose, Elbow elbow, const ScaraLimits& limits, double r_near = 0.0);

/// A planned tool trajectory: t(i) in seconds, pose row i = (x, y, z, yaw).
struct ToolTrajectory {
  Eigen::VectorXd t;
  Eigen::Matrix<double, Eigen::Dynamic, 4> pose;

  Eigen::Index size() const { return t.size(); }
};

/// `trajectory` with the tool held at a constant `yaw` (the skill server plans positions only).
ToolTrajectory WithConstantYaw(const Trajectory& trajectory, double yaw);

/// A joint trajectory: t(i) in seconds; q row i = (J1, J2, Z, R); qd row i = their velocities.
struct JointTrajectory {
  Eigen::VectorXd t;
  Eigen::Matrix<double, Eigen::Dynamic, kScaraJoints> q;
  Eigen::Matrix<double, Eigen::Dynamic, kScaraJoints> qd;

  Eigen::Index size() const { return t.size(); }
  JointState at(Eigen::Index i) const;  ///< row i of q
};

enum class ViolationKind {
  kMalformed,          ///< no points, or the arrays' sizes disagree
  kNonFinite,          ///< a time, a coordinate, a joint value or a velocity is NaN or infinite
  kTimeNotIncreasing,  ///< t(i) <= t(i - 1)
  kUnreachable,        ///< outside the annulus the links reach
  kJointLimit,         ///< a joint (or the measured start state) outside its range
  kElbowFlip,          ///< a point (or the measured start state) on the other elbow branch
  kDiscontinuity,      ///< the joint motion between two points leaves the planned path (a singular circle)
  kSpeedLimit,         ///< a joint's finite-difference speed over an interval exceeds its limit
  kAccelerationLimit,  ///< a joint's finite-difference acceleration exceeds its limit
  kStartMismatch,      ///< the first point is not where the arm is measured to be
};

/// "malformed", "non-finite", ..., "start mismatch".
const char* ViolationKindName(ViolationKind kind);

/// One reason a trajectory must not be executed. Consecutive points failing the same way (same kind and
/// joint) are one violation: `index` is the worst point of the run (the first one for kinds without a
/// magnitude), and [first_index, last_index] the run.
struct Violation {
  ViolationKind kind = ViolationKind::kMalformed;
  Eigen::Index index = 0;  ///< the point named in the message; -1 for the measured start state itself
  Eigen::Index first_index = 0;
  Eigen::Index last_index = 0;
  double t = 0.0;            ///< the named point's time (NaN if unknown)
  int joint = -1;            ///< static_cast<int>(Joint), or -1 when the violation is not about one joint
  double value = 0.0;        ///< the offending value (joint position, speed, distance, deviation, ...)
  double limit = 0.0;        ///< the limit or tolerance it breaks (0 when there is none)
  std::string message;       ///< "point 12 (t = 0.240 s): J1 speed 250 deg/s exceeds the limit 180 deg/s"
};

/// Tolerances and options of the checks.
struct MotionTolerances {
  /// The first point must lie within this of the measured state, per joint (rad, rad, m, rad).
  JointState start{0.5 * kScaraRadPerDeg, 0.5 * kScaraRadPerDeg, 0.001, 1.0 * kScaraRadPerDeg};
  /// Between two points the arm moves in joint space; the tool point at the joint-space midpoint must lie
  /// within this of the Cartesian chord's midpoint. Plans deviate by far less away from the singular
  /// circles (measured on minimum-jerk moves in the cell's workspace: < 0.04 mm for 8 mm steps at 100 Hz,
  /// < 1.6 mm for 50 mm steps at 15 Hz); a wrist sweeping past the inner circle or an elbow flip deviates by
  /// centimetres. Sparser plans need a Cartesian ResampleToRate first.
  double path_deviation_m = 0.005;
  /// The arm is at rest before the first point and after the last: the accelerations needed to start and
  /// stop are checked, and the end velocities of the joint trajectory are zero.
  bool rest_at_ends = true;
  /// At most this many violations are reported (the rest are counted in the message of the last one).
  std::size_t max_violations = 32;

  /// Throws LearningError unless every tolerance is positive and finite.
  void CheckInvariants() const;
};

/// A conversion's outcome: ok() when `violations` is empty.
struct JointConversion {
  /// The joint trajectory with velocities. Empty unless every violation is of speed or acceleration
  /// (TimingOnly()), so that nothing geometrically wrong can be executed by mistake and an over-fast plan
  /// can still be handed to ScaleTimeToLimits.
  JointTrajectory joints;
  std::vector<Violation> violations;

  bool ok() const { return violations.empty(); }
  /// True if there are violations and all of them are speed or acceleration limits.
  bool TimingOnly() const;
};

/// Every pre-motion check of a planned trajectory on the fixed `elbow` branch (issue 5): malformed input,
/// non-finite values, times not strictly increasing, points unreachable or outside the joint ranges after
/// inverse kinematics (R continuous from the measured R), and then CheckJointTrajectory's checks. Returns
/// the joint trajectory or every violation (up to tolerances.max_violations). Does not throw on bad
/// trajectory data; throws LearningError if `limits` or `tolerances` are invalid.
JointConversion ConvertToJoints(const ToolTrajectory& plan, Elbow elbow, const ScaraLimits& limits,
                                const JointState& measured_start, const MotionTolerances& tolerances = {});

/// The checks of a joint trajectory before it is streamed (also after ScaleTimeToLimits or ResampleToRate):
/// malformed input, non-finite values (velocities too, when qd has rows), times, joint ranges, every point
/// on the `elbow` branch, continuity (MotionTolerances::path_deviation_m), joint speeds (q(i) - q(i-1)) /
/// (t(i) - t(i-1)), accelerations between consecutive interval velocities over the distance of the
/// intervals' midpoints (from and to rest at the ends if rest_at_ends), the measured start state inside the
/// ranges and on the branch, and the first point within tolerances.start of it. Throws LearningError if
/// `limits` or `tolerances` are invalid.
std::vector<Violation> CheckJointTrajectory(const JointTrajectory& joints, Elbow elbow, const ScaraLimits& limits,
                                            const JointState& measured_start,
                                            const MotionTolerances& tolerances = {});

/// Knot velocities for Hermite interpolation: those of the cubic spline through the points with continuous
/// acceleration (C2), so that a stream resampled from them has no acceleration jumps at the knots (Hermite
/// pieces with three-point estimates instead overshoot the knots' accelerations by ~5%). End velocities zero
/// if `rest_at_ends`, else the one-sided three-point estimates; exact for a quadratic in that case.
/// Throws LearningError unless the sizes match, the times strictly increase and the values are finite.
Eigen::MatrixXd KnotVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& values, bool rest_at_ends);

/// A uniform time scaling: time from the start stretched by `scale` (>= 1), velocities divided by it and
/// accelerations by its square.
struct TimeScaling {
  double scale = 1.0;
  JointTrajectory trajectory;
};

/// The smallest uniform slow-down that brings every joint speed and acceleration within `fraction` of its
/// limit: the finite differences CheckJointTrajectory measures at the knots and, when qd is given, the peaks
/// of the cubic Hermite interpolant ResampleToRate streams from (which lie between the knots), so that the
/// resampled stream passes CheckJointTrajectory too. Scale 1 (the trajectory unchanged) if it already
/// does; never speeds up. Throws LearningError unless the trajectory is well formed (sizes, finite,
/// increasing times) and fraction is in (0, 1].
TimeScaling ScaleTimeToLimits(const JointTrajectory& joints, const ScaraLimits& limits, double fraction = 1.0,
                              bool rest_at_ends = true);

/// A local time scaling (issue 14): the trajectory's path unchanged, its intervals stretched only where a
/// joint's speed or acceleration would exceed `fraction` of its limit, by a factor that rises and falls
/// gradually over `window_s` around each slow spot, instead of one factor for the whole trajectory.
struct LocalTimeScaling {
  JointTrajectory trajectory;  ///< the re-timed trajectory, knot velocities recomputed (KnotVelocities)
  double duration_ratio = 1.0; ///< new duration over the old (what the whole stretch was slowed by)
  double peak_factor = 1.0;    ///< the largest stretch of one interval
  double uniform_scale = 1.0;  ///< what ScaleTimeToLimits alone would have needed
};

/// Re-times `joints` locally (LocalTimeScaling): iterates up to `iterations` times measuring, at every knot,
/// the slow-down its speeds (interval finite differences and the Hermite interpolant's peaks) and
/// accelerations need, widening it by a running maximum over +-window_s and smoothing it by a running mean
/// over the same window, and stretching each interval by it; any remainder is taken by a final uniform
/// ScaleTimeToLimits, so that the result always passes CheckJointTrajectory's timing checks. Never speeds up.
/// Throws as ScaleTimeToLimits, or unless window_s > 0.
LocalTimeScaling RetimeLocally(const JointTrajectory& joints, const ScaraLimits& limits, double fraction = 1.0,
                               bool rest_at_ends = true, double window_s = 0.15, int iterations = 12);

/// The plan time over which each stretch between gripper events eases to rest at each end, by default: robot-agent's
/// --ease (robot_agent::ExecutionOptions::ease_s) and the planner's RobotProfile::ease_s, so that both time a
/// stretch alike.
inline constexpr double kDefaultEaseS = 0.3;

/// The times of a stretch's samples `t` (strictly increasing) re-timed to start and end at rest along the same
/// path (the path is untouched): a plan's phases end still moving (a DMP has not quite converged at tau, a hand
/// does not stop to grasp), but the arm starts, stops and works the gripper at rest. The pace ramps 0 -> 1 over the
/// first w = min(ease_s, duration / 4) of plan time and 1 -> 0 over the last w by a smoothstep 3x^2 - 2x^3
/// (continuous acceleration); each ramp lasts 2w, so each end adds w to the stretch. The one timing of a stretch
/// before its joint limits are measured: by the robot agent before it streams the stretch and by the planner's
/// arm check (CheckTaskOnArm) before it judges it, so that the two agree. `t` unchanged if ease_s <= 0.
Eigen::VectorXd EaseToRest(const Eigen::VectorXd& t, double ease_s);

/// Resamples at `rate_hz` from the first time by cubic Hermite interpolation of positions with the knot
/// velocities qd (the C2 cubic spline when qd comes from KnotVelocities, as ConvertToJoints's does), so
/// positions and velocities at the original times are reproduced where they fall on the grid. The grid is
/// t(0) + k / rate_hz; if the last grid time falls short of the end, one more grid sample (up to one period
/// late) carries the last point and its velocity, so that the stream ends on the last point. Throws
/// LearningError unless the trajectory is well formed (qd included), and rate_hz is positive and finite.
JointTrajectory ResampleToRate(const JointTrajectory& joints, double rate_hz);

/// The same for a tool trajectory, with knot velocities from KnotVelocities (`rest_at_ends` as there);
/// yaw is interpolated as given (pass an unwrapped yaw).
ToolTrajectory ResampleToRate(const ToolTrajectory& plan, double rate_hz, bool rest_at_ends = true);

}  // namespace skill::learning
