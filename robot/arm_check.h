// The arm as part of the plan (issue 14): a robot profile, and the joint-space check of every operation of a
// task plan before the planner returns it.
//
// The check is the robot agent's first stage (client/robot_agent/execution.h) on the plan's own points: per
// operation alone, on each elbow branch the profile allows and each quarter turn of the tool yaw (square
// objects grasp the same turned), inverse kinematics within every joint range and on one branch, continuity,
// and the operation's joint speeds and accelerations after a local re-timing (RetimeLocally) of no more than
// the profile's max_slowdown. The agent then re-checks at the controller's rate and may slow a little more (its
// ease to rest at the gripper events); the planner's figure is the plan's own.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "robot/scara.h"
#include "learning/skill_learner.h"

namespace skill::learning {

/// A cell's robot: its model and the fraction of its limits the cell runs it at.
struct RobotProfile {
  std::string model = "zarm-2140";  ///< the HITBOT Z-Arm 2140 (ScaraLimits' defaults)
  ScaraLimits limits;
  /// Speeds and accelerations stay within this fraction of the limits (0.5: a peg carried by friction).
  double limit_fraction = 1.0;
  /// An operation needing to be slowed down more than this (its duration's ratio) is not the learned motion.
  double max_slowdown = 5.0;
  bool allow_left = true;   ///< the left elbow branch (J2 <= 0) may be used
  bool allow_right = true;  ///< the right one (J2 >= 0)

  /// Throws LearningError naming the field unless the limits are valid, limit_fraction in (0, 1],
  /// max_slowdown >= 1 and some branch allowed.
  void CheckInvariants() const;
};

/// The profile of a known model ("zarm-2140"); throws LearningError naming the model otherwise.
RobotProfile RobotProfileForModel(const std::string& model);

/// How one operation fits the arm.
struct OperationArmCheck {
  int operation = 0;       ///< 1-based, as the task numbers it
  bool feasible = false;
  Elbow elbow = Elbow::kRight;  ///< feasible: the branch it passes on (the first allowed, right then left)
  int quarter_turns = 0;   ///< feasible: the tool yaw turned by this many quarter turns
  double slowdown = 1.0;   ///< feasible: its duration's ratio after re-timing to the limits (1: none)
  /// Shaped (PlanTaskOnArm): the operation's path was pulled inside the feasible region; its phases' similarity
  /// (paper eq. 13) to the unconstrained ones (indexed by Phase; 1 where unchanged) and the largest shift, m.
  bool shaped = false;
  std::array<double, 3> similarity{1.0, 1.0, 1.0};
  double max_shift_m = 0.0;
  /// Not feasible: every violation of the branch tried, each "right elbow: point 60 (t = 1.2 s): J1 = ..."
  /// (the operation's own point numbers), or why its pick or place is out of the arm's reach.
  std::vector<std::string> violations;

  /// The first violation, or "".
  std::string reason() const { return violations.empty() ? std::string() : violations.front(); }
};

/// Whether `point` (base frame, m) with any tool yaw is reachable by the arm within its joint ranges on an
/// allowed branch: "" if so, else why (beyond the reach, inside the inner circle, beyond J1's range on both
/// branches, below or above Z's stroke). R is not considered (any yaw is a quarter turn from one within it).
std::string PointOutOfReach(const Eigen::Vector3d& point, const RobotProfile& profile);

/// How close to the arm's limits a home point may lie before CheckHomePoint warns.
struct HomeMargins {
  double joint_rad = 5.0 * kScaraRadPerDeg;  ///< J1 and J2 from their range's ends
  double z_m = 0.01;                         ///< Z from its stroke's ends
  double reach_m = 0.01;                     ///< the distance from the base from the reach (the stretched arm)
};

/// A task's home point (P_initial or P_final) checked against the arm when the task is learned (issue 14).
struct HomePointCheck {
  std::string error;                  ///< not "": the arm cannot reach it at all (why, as PointOutOfReach says)
  std::vector<std::string> warnings;  ///< reachable, but within `margins` of a limit on every branch reaching it
};

/// Checks the home point `name` ("parameters.initial_point") at `point` (base frame, m): an error when
/// PointOutOfReach refuses it; otherwise a warning when no allowed branch reaches it with every joint (J1, J2, Z)
/// and the distance from the base at least `margins` inside their limits, naming each branch's nearest limit.
/// Throws LearningError if the profile is invalid.
HomePointCheck CheckHomePoint(const std::string& name, const Eigen::Vector3d& point, const RobotProfile& profile,
                              const HomeMargins& margins = {});

/// How CheckTaskOnArm decided, per (operation, branch) tried: by its one-pass check (passed, failed), or by the
/// reference (a quantity within round-off of a limit, an unusual case, or a stretch near the slow-down allowance).
struct ArmCheckCounts {
  int fast_pass = 0;
  int fast_fail = 0;
  int reference = 0;
};

/// Checks each operation of `task` (tool yaw `yaw`, one per row) alone, as the file comment says. Throws
/// LearningError if the profile is invalid or `yaw` has another size than the trajectory.
///
/// Its result is CheckTaskOnArmReference's (tested on random plans, feasible and not): each branch is decided by
/// one pass over the operation's rows that serves every quarter turn (the turn changes R by a constant only),
/// with the joints from the law of cosines and dot/cross products instead of a trigonometric call per point,
/// and no message formatted; where that pass is not sure (a value within round-off of a limit, a stretch near
/// the slow-down allowance), the reference decides that branch; a refused operation gets the reference's
/// violations. `counts`, if given, is incremented by how each branch was decided.
std::vector<OperationArmCheck> CheckTaskOnArm(const TaskTrajectory& task, const Eigen::VectorXd& yaw,
                                              const RobotProfile& profile, ArmCheckCounts* counts = nullptr);

/// The same check done by the robot agent's own stage on every combination in its order (InverseKinematics,
/// ConvertToJoints, ScaleTimeToLimits and RetimeLocally per branch and quarter turn): the definition of
/// CheckTaskOnArm's result, and its explanation of a refusal. Some 15 times slower.
std::vector<OperationArmCheck> CheckTaskOnArmReference(const TaskTrajectory& task, const Eigen::VectorXd& yaw,
                                                       const RobotProfile& profile);

/// Feasibility shaping of one operation (issue 14), rows first..last of `task`, for `elbow`: every point of
/// its DMP legs is moved, in polar coordinates about the base, by a soft clamp (identity up to `width` inside a
/// bound, then an exponential approach that never crosses it; C1, slope <= 1) into the region where the
/// branch keeps J1 `j1_margin_rad` inside its range and the distance from the base between `inner_m` and the
/// reach minus `outer_margin_m` (away from the singular stretched arm); the shift is faded out within
/// `fade_m` of each phase's start and end (the goals and homes stay exact, and so do the vertical moves).
struct ShapingParams {
  double j1_margin_rad = 3.0 * kScaraRadPerDeg;
  double j1_width_rad = 10.0 * kScaraRadPerDeg;
  double outer_margin_m = 0.012;
  double outer_width_m = 0.025;
  double inner_m = 0.10;
  double inner_width_m = 0.04;
  double fade_m = 0.03;
};
void ShapeOperation(TaskTrajectory* task, int operation, Elbow elbow, const ScaraLimits& limits,
                    const ShapingParams& params = {});

/// CheckTaskOnArm, and each operation that fails it shaped (ShapeOperation, for each allowed branch, stronger
/// twice if need be) and checked again; `task` keeps the shaped rows of the operations that then pass (the
/// others are left as planned, and reported with the unshaped plan's violations). Throws as CheckTaskOnArm.
std::vector<OperationArmCheck> PlanTaskOnArm(TaskTrajectory* task, const Eigen::VectorXd& yaw,
                                             const RobotProfile& profile);

}  // namespace skill::learning
