// A task's plan as one domain function (issue 16): the task's goals (given, or found in an image by its
// generaliser), its home points, the skill's prepared rollouts, the tool yaw and the arm's check, composed in one
// place for every caller, a first plan and a recovery alike (the operations filter). The server converts the
// request, validates its fields, calls PlanTask and encodes the result.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/error.h"
#include "learning/skill_learner.h"
#include "robot/arm_check.h"
#include "vision/camera.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"

namespace skill::planning {

/// Why a plan cannot be made although every argument is well-formed: the scene or the arm does not allow it
/// (kPrecondition: a goal not found, no operation within reach), or it would exceed a work limit (kLimit).
class PlanRefused : public learning::LearningError {
 public:
  enum class Kind { kPrecondition, kLimit };
  PlanRefused(Kind kind, const std::string& message) : learning::LearningError(message), kind_(kind) {}
  Kind kind() const { return kind_; }

 private:
  Kind kind_;
};

/// One operation's goals as a caller gives them (base frame, m; yaws in rad, finite).
struct GivenOperation {
  Eigen::Vector3d pick = Eigen::Vector3d::Zero();
  Eigen::Vector3d place = Eigen::Vector3d::Zero();
  double pick_yaw_rad = 0.0;          ///< the gripper's yaw at the pick
  double gripper_rotation_rad = 0.0;  ///< its turn while carrying: the place's yaw is pick + this
};

/// Where the goals come from: `given` (non-empty), or the task's generaliser on `image` (seen through
/// `calibration`).
struct PlanGoals {
  std::vector<GivenOperation> given;
  const learning::GoalGeneraliser* generaliser = nullptr;
  const cv::Mat* image = nullptr;
  const learning::CameraCalibration* calibration = nullptr;
  /// From an image: plan the operations whose goals were found and leave out the others (else one goal not found
  /// refuses the plan, kPrecondition).
  bool skip_unfound = false;
  /// The operations to plan, by the task's numbers (1-based; given goals are numbered 1..n in order); empty: all.
  /// A recovery plans the operations left to do through the same path as the first plan.
  std::vector<std::uint32_t> operations;
};

/// What a plan is made from.
struct PlanInputs {
  const learning::SkillModel* skill = nullptr;
  const learning::TaskRollouts* rollouts = nullptr;   ///< PrepareTaskRollouts(*skill, dt)
  const learning::GoalLearningParams* task = nullptr;  ///< the task's home points, clearance, chaining
  const learning::RobotProfile* robot = nullptr;
  double dt = 0.0;                  ///< s between points (rollouts->dt)
  std::int64_t max_points = 0;      ///< the plan's size limit (kLimit beyond), counted before planning
};

struct TaskPlan {
  /// The planned operations' trajectory (shaped where the arm needed it), with the tool yaw of each of its rows
  /// (trajectory.yaw) and its gripper events by row.
  learning::TaskTrajectory trajectory;
  /// The goals of every operation considered (given: found, with their yaws; from the image: as found), in the
  /// task's order; the filter's and the reach's left-outs included.
  std::vector<learning::OperationGoals> goals;
  /// The task's number of each planned operation (trajectory's operation k is operation_numbers[k - 1]).
  std::vector<std::uint32_t> operation_numbers;
  /// How each operation fits the arm, by the task's numbers, sorted: the ones out of reach (not planned) and the
  /// planned ones (PlanTaskOnArm).
  std::vector<learning::OperationArmCheck> arm_checks;
};

/// The gripper's yaws at one operation's goals (the one yaw fallback of every plan, found or given): aligned
/// with the object's faces at the pick and with the hole at the place. Without the demonstration's yaws (a task
/// learned before they were kept; NaN), the demonstration's grasp direction turned as the object turned, and the
/// transport's turn.
learning::OperationYaw GripperYaws(const learning::OperationGoals& g);

/// Plans the task: goals (given or found; filtered), a pick different from its place, the size limit, the reach
/// (operations out of it left out with their reason; none within it: kPrecondition), the skill's rollouts
/// (GenerateTask), the tool yaw (ToolYawProfile) and the arm's check and shaping (PlanTaskOnArm). Throws
/// PlanRefused as said, LearningError on invalid arguments (an operation filter naming no operation, pick ==
/// place).
TaskPlan PlanTask(const PlanInputs& inputs, const PlanGoals& goals);

}  // namespace skill::planning
