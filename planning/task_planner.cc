#include "planning/task_planner.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace skill::planning {
namespace {

bool Wanted(const std::vector<std::uint32_t>& operations, std::uint32_t number) {
  return operations.empty() || std::find(operations.begin(), operations.end(), number) != operations.end();
}

}  // namespace

learning::OperationYaw GripperYaws(const learning::OperationGoals& g) {
  const double pick = std::isfinite(g.pick_yaw_rad) ? g.pick_yaw_rad : g.pick.rotation_rad;
  const double place = std::isfinite(g.place_yaw_rad) ? g.place_yaw_rad : pick + g.gripper_rotation_rad;
  return {pick, place};
}

TaskPlan PlanTask(const PlanInputs& inputs, const PlanGoals& goals) {
  SKILL_THROW_UNLESS(inputs.skill != nullptr && inputs.rollouts != nullptr && inputs.task != nullptr &&
                         inputs.robot != nullptr,
                     "plan: a skill, its rollouts, the task's parameters and the robot are needed");
  const learning::SkillModel& skill = *inputs.skill;
  const learning::GoalLearningParams& p = *inputs.task;
  TaskPlan result;
  learning::TaskPoints points;
  points.initial = p.initial_point;
  points.final_point = p.final_point;
  points.approach_clearance_m = p.approach_clearance_m;
  points.chain_operations = p.chain_operations;  // paper Algorithm 2 line 12 unless the task chains
  std::vector<learning::OperationYaw> yaws;
  std::vector<std::uint32_t>& operation_numbers = result.operation_numbers;
  // The filter names operations of the goals only (1..known).
  const auto check_filter = [&goals](std::size_t known) {
    for (std::uint32_t number : goals.operations) {
      SKILL_THROW_UNLESS(number >= 1 && number <= known,
                         "operations: " << number << " is not an operation of the task (1.." << known << ")");
    }
  };
  if (!goals.given.empty()) {
    check_filter(goals.given.size());
    for (std::size_t i = 0; i < goals.given.size(); ++i) {
      const GivenOperation& op = goals.given[i];
      const auto number = static_cast<std::uint32_t>(i + 1);
      learning::OperationGoals g;
      g.operation = static_cast<int>(number);
      g.pick.found = true;
      g.pick.point = op.pick;
      g.place.found = true;
      g.place.point = op.place;
      g.gripper_rotation_rad = op.gripper_rotation_rad;
      g.pick_yaw_rad = op.pick_yaw_rad;
      g.place_yaw_rad = op.pick_yaw_rad + op.gripper_rotation_rad;
      result.goals.push_back(g);
      if (!Wanted(goals.operations, number)) continue;
      points.operations.emplace_back(op.pick, op.place);
      yaws.push_back(GripperYaws(g));
      operation_numbers.push_back(number);
    }
  } else {
    SKILL_THROW_UNLESS(goals.generaliser != nullptr && goals.image != nullptr && goals.calibration != nullptr,
                       "goals: give an image or explicit goals");
    result.goals = goals.generaliser->Generalise(*goals.image, *goals.calibration);
    check_filter(result.goals.size());
    const learning::OperationGoals* first_unfound = nullptr;
    for (const learning::OperationGoals& g : result.goals) {
      if (!Wanted(goals.operations, static_cast<std::uint32_t>(g.operation))) continue;
      if (!g.pick.found || !g.place.found) {
        if (first_unfound == nullptr) first_unfound = &g;
        if (goals.skip_unfound) continue;
        throw PlanRefused(PlanRefused::Kind::kPrecondition,
                          "operation " + std::to_string(g.operation) + ": " + (g.pick.found ? "place" : "pick") +
                              " not found in the image: " + (g.pick.found ? g.place.rejection : g.pick.rejection));
      }
      points.operations.emplace_back(g.pick.point, g.place.point);
      yaws.push_back(GripperYaws(g));
      operation_numbers.push_back(static_cast<std::uint32_t>(g.operation));
    }
    if (points.operations.empty()) {
      throw PlanRefused(PlanRefused::Kind::kPrecondition,
                        "no operation's goals were found in the image (skip_unfound): " +
                            (first_unfound == nullptr ? std::string("the task has none")
                                                      : "operation " + std::to_string(first_unfound->operation) + ": " +
                                                            (first_unfound->pick.found ? first_unfound->place.rejection
                                                                                       : first_unfound->pick.rejection)));
    }
  }
  for (std::size_t i = 0; i < points.operations.size(); ++i) {
    SKILL_THROW_UNLESS((points.operations[i].first - points.operations[i].second).norm() >= 1e-6,
                       "operation " << operation_numbers[i] << ": pick == place");
  }
  // The plan's size before it is made: per operation each phase lasts its DMP's tau, plus four vertical moves with
  // an approach clearance.
  const double dt = inputs.dt;
  double seconds_per_operation = 0.0;
  for (learning::Phase phase : {learning::Phase::kApproachPick, learning::Phase::kArrivePlace, learning::Phase::kWithdraw}) {
    seconds_per_operation += skill.primitive(phase).dmp.tau + dt;
  }
  if (points.approach_clearance_m > 0.0) seconds_per_operation += 4.0 * (points.vertical_move_s + dt);
  const double expected = static_cast<double>(points.operations.size()) * seconds_per_operation / dt;
  if (!(expected <= static_cast<double>(inputs.max_points))) {
    throw PlanRefused(PlanRefused::Kind::kLimit, "plan: about " + std::to_string(static_cast<long long>(expected)) +
                                                     " points, over max_points_per_request = " +
                                                     std::to_string(inputs.max_points));
  }
  // Issue 14: the arm is part of the plan. An operation whose pick or place the cell's robot cannot reach is
  // refused before planning, with its reason; every other one is checked in joint space, shaped if need be.
  const learning::RobotProfile& robot = *inputs.robot;
  {
    learning::TaskPoints reachable = points;
    reachable.operations.clear();
    std::vector<learning::OperationYaw> reachable_yaws;
    std::vector<std::uint32_t> reachable_numbers;
    const Eigen::Vector3d up(0.0, 0.0, points.approach_clearance_m);
    std::string first_reason;
    for (std::size_t i = 0; i < points.operations.size(); ++i) {
      const auto& [pick, place] = points.operations[i];
      std::string why;
      for (const auto& [what, point] : {std::pair<const char*, Eigen::Vector3d>{"pick", pick}, {"place", place},
                                        {"above the pick", pick + up}, {"above the place", place + up}}) {
        const std::string r = learning::PointOutOfReach(point, robot);
        if (!r.empty() && why.empty()) why = std::string(what) + " " + r;
      }
      if (why.empty()) {
        reachable.operations.push_back(points.operations[i]);
        reachable_yaws.push_back(yaws[i]);
        reachable_numbers.push_back(operation_numbers[i]);
        continue;
      }
      learning::OperationArmCheck c;
      c.operation = static_cast<int>(operation_numbers[i]);
      c.violations.push_back(why);
      result.arm_checks.push_back(std::move(c));
      if (first_reason.empty()) first_reason = "operation " + std::to_string(operation_numbers[i]) + ": " + why;
    }
    if (reachable.operations.empty()) {
      throw PlanRefused(PlanRefused::Kind::kPrecondition,
                        "no operation is within the reach of the robot (" + robot.model + "): " + first_reason);
    }
    points = std::move(reachable);
    yaws = std::move(reachable_yaws);
    operation_numbers = std::move(reachable_numbers);
  }
  result.trajectory = learning::GenerateTask(skill, points, *inputs.rollouts);
  result.trajectory.yaw = learning::ToolYawProfile(result.trajectory, yaws);
  for (learning::OperationArmCheck& check :
       learning::PlanTaskOnArm(&result.trajectory, result.trajectory.yaw, robot)) {
    check.operation = static_cast<int>(operation_numbers[static_cast<std::size_t>(check.operation - 1)]);
    result.arm_checks.push_back(std::move(check));
  }
  std::sort(result.arm_checks.begin(), result.arm_checks.end(),
            [](const learning::OperationArmCheck& a, const learning::OperationArmCheck& b) {
              return a.operation < b.operation;
            });
  return result;
}

}  // namespace skill::planning
