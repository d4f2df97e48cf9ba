// The robot agent's pure core: a task plan checked and turned into the joint setpoint stream it streams to
// the controller (issue 5, "Checks before any motion"). No I/O and no RPCs: the agent's main.cc does those.
//
// The pipeline (PrepareExecution):
//  1. The plan's own points through learning::ConvertToJoints on the fixed elbow, from the arm's start:
//     anything but a timing violation (NaN, times, unreachable, a joint range on this branch, an elbow flip,
//     a discontinuity) refuses the plan, naming the plan's point. Timing violations at an isolated point (a
//     point that teleports away from its neighbours) refuse it too (FindJumps): slowing down cannot fix them.
//  2. Per stretch between gripper events (each rest to rest): Cartesian ResampleToRate, ConvertToJoints, and
//     if only timing limits are violated ScaleTimeToLimits (at most max_slowdown), then ResampleToRate of
//     the joint trajectory at the controller's rate.
//  3. Assembly at the controller's period, with a dwell at each gripper event (the point repeated at rest,
//     the gripper command on the dwell's first setpoint), and a final CheckJointTrajectory of the whole.
//  If the arm is not at the plan's first point, a separate minimum-jerk joint motion gets it there first.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "client/robot_agent/plan.h"
#include "robot/scara.h"

namespace skill::robot_agent {

/// How the plan is executed.
struct ExecutionOptions {
  double rate_hz = 500.0;                       ///< the controller's control rate
  learning::Elbow elbow = learning::Elbow::kRight;
  double gripper_dwell_s = 0.35;                ///< wait at each gripper event for the gripper to settle
  /// Each stretch between gripper events is re-timed to start and end at rest along the same path: the plan's
  /// phases end still moving (a DMP has not quite converged at tau, a hand does not stop to grasp), but the
  /// gripper acts at rest. The first and last ease_s of plan time get a pace ramping 0 -> 1 -> 0 by a
  /// smoothstep (continuous acceleration); each ramp adds ease_s to the stretch. 0 turns it off.
  double ease_s = learning::kDefaultEaseS;
  /// A plan needing more slow-down than this is refused rather than slowed (it is not the learned motion):
  /// the ratio of a stretch's re-timed duration to its planned one.
  double max_slowdown = 5.0;
  /// Issue 14: a stretch too fast for the arm is slowed locally around its slow spots (learning::RetimeLocally)
  /// rather than as a whole; false: one uniform factor per stretch (learning::ScaleTimeToLimits), as before.
  bool local_retiming = true;
  /// ScaleTimeToLimits brings speeds and accelerations within this fraction of the limits.
  double limit_fraction = 1.0;
  /// The move-to-start motion's speeds and accelerations stay within this fraction of the limits.
  double start_move_fraction = 0.5;
  learning::ScaraLimits limits;
  learning::MotionTolerances tolerances;

  /// Throws learning::LearningError naming the field unless rate, dwell (>= 0), max_slowdown (>= 1) and
  /// the fractions (in (0, 1]) are finite and in range, and the limits and tolerances are valid.
  void CheckInvariants() const;
};

/// The turns of the whole plan's tool yaw the agent tries, in quarter turns, in order, when the plan as given
/// would take R out of its range: the task's objects and holes are square (their yaws folded modulo a quarter
/// turn by the server's goal generalisation), so a turned plan grasps and seats the same.
inline constexpr std::array<int, 5> kQuarterTurns = {0, 1, -1, 2, -2};

/// The times of a stretch's samples `t` re-timed as ExecutionOptions::ease_s says (the path is untouched):
/// the pace ramps up over the first min(ease_s, duration / 4) of plan time and down over the last. The one
/// definition in robot/ (learning::EaseToRest), which the planner's arm check times stretches by too.
using learning::EaseToRest;

/// Piecewise-linear y(x) at `at` for increasing x, clamped to the ends.
double Interpolate(const Eigen::VectorXd& x, const Eigen::VectorXd& y, double at);

/// One setpoint of a stream: positions (rad, rad, m, rad), velocities, the gripper command issued when it is
/// executed, and the 1-based operation it belongs to (0: none, the move to the start).
struct StreamPoint {
  learning::JointState q;
  learning::JointState qd;
  GripperCommand gripper = GripperCommand::kNone;
  int operation = 0;
};

/// A motion as streamed: points[k] is setpoint seq k + 1 at t = k / rate_hz from the motion's start.
struct JointStream {
  double rate_hz = 0.0;
  std::vector<StreamPoint> points;

  bool empty() const { return points.empty(); }
  std::uint64_t size() const { return points.size(); }
  /// s from the first setpoint to the last.
  double duration() const { return points.empty() ? 0.0 : static_cast<double>(points.size() - 1) / rate_hz; }
  /// The stream as a learning::JointTrajectory (t = k / rate_hz), for the checks.
  learning::JointTrajectory ToJointTrajectory() const;
};

/// Where an operation lies in the task stream (seq numbers, 1-based, inclusive; 0 = no such event).
struct OperationSpan {
  int operation = 0;
  std::uint64_t first_seq = 0;
  std::uint64_t last_seq = 0;
  std::uint64_t close_seq = 0;          ///< the close dwell's first setpoint (carries CLOSE)
  std::uint64_t close_settled_seq = 0;  ///< the close dwell's last setpoint: the gripper should hold by then
  std::uint64_t open_seq = 0;           ///< the open dwell's first setpoint (carries OPEN)
  std::uint64_t open_settled_seq = 0;   ///< the open dwell's last setpoint: the gripper should be open by then
};

/// The checked streams of a plan.
struct PreparedExecution {
  JointStream move_to_start;  ///< empty when the arm already is at the plan's first point
  JointStream task;
  std::vector<OperationSpan> operations;
  double slowdown = 1.0;      ///< the largest time scaling applied to a stretch (1: none)
  std::string slowdown_note;  ///< "slowed down 1.3x to respect J1 speed", or "" when not slowed
  learning::JointState start; ///< the task stream's first point
};

/// Checks `plan` for the arm measured at `measured` and builds its streams (see the file comment). Throws
/// PlanError, whose message and details() name every violation's point, time and value, if the plan must not
/// be executed; learning::LearningError if `options` are invalid.
PreparedExecution PrepareExecution(const TaskPlan& plan, const learning::JointState& measured,
                                   const ExecutionOptions& options);

/// A joint motion streamed before an operation's own stream, on its elbow branch.
struct PreparatoryMove {
  std::string name;  ///< "start" (to the operation's first point) or "elbow-1", "elbow-2" (a branch switch)
  learning::Elbow elbow = learning::Elbow::kRight;
  JointStream stream;
};

/// One operation of a plan prepared to run on its own (issue 14): on its own elbow branch and quarter turn,
/// from where the arm will be when its turn comes.
struct OperationExecution {
  int operation = 0;
  bool feasible = false;
  learning::Elbow elbow = learning::Elbow::kRight;
  int quarter = 0;                     ///< the tool yaw turned by this many quarter turns (kQuarterTurns)
  std::vector<PreparatoryMove> moves;  ///< streamed first, in order (ex.move_to_start is among them)
  PreparedExecution ex;                ///< the operation's own stream (its move_to_start is in `moves`)
  std::string refusal;                 ///< !feasible: why, on every branch tried
  std::vector<std::string> details;    ///< !feasible: one line per violation
};

/// Prepares every operation of `plan` alone (OperationPlan), in order, each from the state the previous
/// feasible one ends in (the first from `measured`): on the first branch of `elbows` (the allowed ones, in
/// order of preference) on which its checks pass, the branch the arm is on tried first, the tool yaw turned
/// by quarter turns when R would leave its range. A branch switch happens only at rest, between operations:
/// two minimum-jerk joint moves, to the stretched arm (J2 = 0, on both branches) and on to the operation's
/// first point, each on its own branch. An operation that passes on no branch is refused with every reason;
/// the others are prepared as if it were not there. Throws learning::LearningError if `options` are invalid.
std::vector<OperationExecution> PrepareOperations(const TaskPlan& plan, const learning::JointState& measured,
                                                  const ExecutionOptions& options,
                                                  const std::vector<learning::Elbow>& elbows);

/// A minimum-jerk joint motion (the quintic 10u^3 - 15u^4 + 6u^5 per joint) from `from` to `to` at
/// options.rate_hz, rest to rest, taking the least time in which every joint stays within
/// options.start_move_fraction of its speed and acceleration limits (at least 0.2 s). Throws
/// learning::LearningError if a value is not finite.
JointStream MinimumJerkMove(const learning::JointState& from, const learning::JointState& to,
                            const ExecutionOptions& options);

/// Points of `joints` (the plan's own points converted) at which a joint's acceleration exceeds its limit
/// more than `factor` times over the larger of the accelerations two to four points either side: a point
/// away from its neighbours' path (a teleport), which a uniform slow-down would only fix by crawling through
/// the whole plan -- provided the velocity after the run of such points is back near the one before it (a
/// velocity step, such as a phase that ends in motion, is left to ScaleTimeToLimits). One violation (kind
/// kDiscontinuity) per run and joint, naming the run's worst point -- unless the run lies off the chord of its
/// neighbours by less than `min_offset_m` as a move of the tool (J1's offset times the reach, J2's times link 2,
/// Z's itself; never for R): such a kink is on the path within its tolerance (PrepareExecution passes
/// MotionTolerances::path_deviation_m), and the stretch's timing takes it.
std::vector<learning::Violation> FindJumps(const learning::JointTrajectory& joints, const learning::ScaraLimits& limits,
                                           double factor = 4.0, double min_offset_m = 0.0);

}  // namespace skill::robot_agent
