// Issue 16: a task's plan composed by one domain function (planning/task_planner.h): the same trajectory as the
// parts composed by hand, the operations filter (a recovery plans the operations left through the path of a first
// plan), the given yaws kept with the goals, the reach and the size limit refused with their kinds.
#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "learning/skill_learner.h"
#include "planning/task_planner.h"
#include "sim/demonstrator.h"

namespace skill::planning {
namespace {

class TaskPlannerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::vector<learning::Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(10, 5)) demos.push_back(d.trajectory);
    skill_ = new learning::SkillModel(learning::LearnSkill(demos));
    rollouts_ = new learning::TaskRollouts(learning::PrepareTaskRollouts(*skill_, kDt));
  }
  static void TearDownTestSuite() {
    delete rollouts_;
    delete skill_;
  }
  PlanInputs Inputs() const {
    PlanInputs in;
    in.skill = skill_;
    in.rollouts = rollouts_;
    in.task = &homes_;
    in.robot = &robot_;
    in.dt = kDt;
    in.max_points = 1000000;
    return in;
  }
  // Four operations within the arm's reach (x 0.2-0.3 m, |y| <= 0.15 m).
  static std::vector<GivenOperation> Four() {
    std::vector<GivenOperation> ops;
    for (int i = 0; i < 4; ++i) {
      GivenOperation op;
      op.pick = Eigen::Vector3d(0.22 + 0.02 * i, -0.15 + 0.05 * i, 0.05);
      op.place = Eigen::Vector3d(0.28 - 0.02 * i, 0.15 - 0.05 * i, 0.055);
      op.pick_yaw_rad = 0.1 * i;
      op.gripper_rotation_rad = 0.05;
      ops.push_back(op);
    }
    return ops;
  }
  static constexpr double kDt = 0.02;
  static learning::SkillModel* skill_;
  static learning::TaskRollouts* rollouts_;
  learning::GoalLearningParams homes_;
  learning::RobotProfile robot_;
};
learning::SkillModel* TaskPlannerTest::skill_ = nullptr;
learning::TaskRollouts* TaskPlannerTest::rollouts_ = nullptr;

TEST_F(TaskPlannerTest, VerifiesThatAPlanIsTheLibrarysPartsComposedWithTheGivenYawsKept) {
  PlanGoals goals;
  goals.given = Four();
  const TaskPlan plan = PlanTask(Inputs(), goals);
  learning::TaskPoints points;
  points.initial = homes_.initial_point;
  points.final_point = homes_.final_point;
  points.approach_clearance_m = homes_.approach_clearance_m;
  points.chain_operations = homes_.chain_operations;
  std::vector<learning::OperationYaw> yaws;
  for (const GivenOperation& op : goals.given) {
    points.operations.emplace_back(op.pick, op.place);
    yaws.push_back({op.pick_yaw_rad, op.pick_yaw_rad + op.gripper_rotation_rad});
  }
  learning::TaskTrajectory direct = learning::GenerateTask(*skill_, points, *rollouts_);
  const Eigen::VectorXd yaw = learning::ToolYawProfile(direct, yaws);
  const auto checks = learning::PlanTaskOnArm(&direct, yaw, robot_);
  ASSERT_EQ(plan.trajectory.trajectory.size(), direct.trajectory.size());
  EXPECT_EQ((plan.trajectory.trajectory.x - direct.trajectory.x).cwiseAbs().maxCoeff(), 0.0);
  ASSERT_EQ(plan.trajectory.yaw.size(), yaw.size());
  EXPECT_EQ((plan.trajectory.yaw - yaw).cwiseAbs().maxCoeff(), 0.0);
  // The gripper events by row: each at its phase's last row (close: the approach-pick's, open: the
  // arrive-place's), whose time is the event's, bit for bit.
  ASSERT_EQ(plan.trajectory.gripper.size(), 8u);
  for (std::size_t k = 0; k < plan.trajectory.gripper.size(); ++k) {
    const learning::GripperEvent& e = plan.trajectory.gripper[k];
    const learning::TaskSegment& s = plan.trajectory.segments[3 * (k / 2) + k % 2];
    EXPECT_EQ(e.row, s.last_row) << "event " << k;
    EXPECT_EQ(e.operation, s.operation) << "event " << k;
    ASSERT_GE(e.row, 0);
    EXPECT_EQ(plan.trajectory.trajectory.t(e.row), e.t) << "event " << k;
    EXPECT_EQ(e.action, k % 2 == 0 ? learning::GripperAction::kClose : learning::GripperAction::kOpen);
  }
  ASSERT_EQ(plan.arm_checks.size(), checks.size());
  for (std::size_t i = 0; i < checks.size(); ++i) {
    EXPECT_EQ(plan.arm_checks[i].operation, static_cast<int>(i + 1));
    EXPECT_EQ(plan.arm_checks[i].feasible, checks[i].feasible);
  }
  EXPECT_EQ(plan.operation_numbers, (std::vector<std::uint32_t>{1, 2, 3, 4}));
  ASSERT_EQ(plan.goals.size(), 4u);
  EXPECT_DOUBLE_EQ(plan.goals[2].pick_yaw_rad, 0.2);
  EXPECT_DOUBLE_EQ(plan.goals[2].place_yaw_rad, 0.25);
}

TEST_F(TaskPlannerTest, VerifiesThatTheOperationsFilterPlansOnlyThoseNumberedAsTheTasks) {
  PlanGoals all;
  all.given = Four();
  PlanGoals some = all;
  some.operations = {2, 4};
  const TaskPlan plan = PlanTask(Inputs(), some);
  EXPECT_EQ(plan.operation_numbers, (std::vector<std::uint32_t>{2, 4}));
  ASSERT_EQ(plan.arm_checks.size(), 2u);
  EXPECT_EQ(plan.arm_checks[0].operation, 2);
  EXPECT_EQ(plan.arm_checks[1].operation, 4);
  EXPECT_EQ(plan.goals.size(), 4u) << "every operation's goals are reported, the left-out ones too";
  // The same as a plan of operations 2 and 4 given alone.
  PlanGoals two;
  two.given = {all.given[1], all.given[3]};
  const TaskPlan alone = PlanTask(Inputs(), two);
  ASSERT_EQ(plan.trajectory.trajectory.size(), alone.trajectory.trajectory.size());
  EXPECT_EQ((plan.trajectory.trajectory.x - alone.trajectory.trajectory.x).cwiseAbs().maxCoeff(), 0.0);

  some.operations = {5};
  try {
    PlanTask(Inputs(), some);
    ADD_FAILURE() << "operation 5 of 4 accepted";
  } catch (const learning::LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("operations: 5 is not an operation of the task (1..4)"), std::string::npos)
        << e.what();
  }
}

TEST_F(TaskPlannerTest, VerifiesThatTheReachAndTheSizeLimitAreRefusedWithTheirKinds) {
  PlanGoals goals;
  goals.given = Four();
  goals.given[1].pick = Eigen::Vector3d(0.9, 0.0, 0.05);  // beyond the Z-Arm 2140's reach
  const TaskPlan plan = PlanTask(Inputs(), goals);
  EXPECT_EQ(plan.operation_numbers, (std::vector<std::uint32_t>{1, 3, 4}));
  ASSERT_EQ(plan.arm_checks.size(), 4u);
  EXPECT_EQ(plan.arm_checks[1].operation, 2);
  EXPECT_FALSE(plan.arm_checks[1].feasible);
  ASSERT_FALSE(plan.arm_checks[1].violations.empty());
  EXPECT_EQ(plan.arm_checks[1].violations[0].rfind("pick ", 0), 0u) << plan.arm_checks[1].violations[0];

  PlanGoals far;
  far.given = {goals.given[1]};
  try {
    PlanTask(Inputs(), far);
    ADD_FAILURE() << "a plan with no operation within reach was made";
  } catch (const PlanRefused& e) {
    EXPECT_EQ(e.kind(), PlanRefused::Kind::kPrecondition);
  }

  PlanInputs small = Inputs();
  small.max_points = 100;
  PlanGoals four;
  four.given = Four();
  try {
    PlanTask(small, four);
    ADD_FAILURE() << "a plan over the size limit was made";
  } catch (const PlanRefused& e) {
    EXPECT_EQ(e.kind(), PlanRefused::Kind::kLimit);
    EXPECT_NE(std::string(e.what()).find("max_points_per_request = 100"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace skill::planning
