// Issue 14: the planner's arm check (robot/arm_check.h) times each stretch between gripper events as the robot
// agent runs it (client/robot_agent/execution.h): eased to rest at its ends by the one learning::EaseToRest. The
// case that showed the two apart: skill 1003's withdraw reaches P_final still moving over a last interval of a
// few ms; stopped over that interval (the plan's own timing) it "would have to be slowed down" more than 5x,
// while the agent eases it to rest over 0.3 s and runs it.
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "client/robot_agent/execution.h"
#include "client/robot_agent/plan.h"
#include "learning/skill_learner.h"
#include "robot/arm_check.h"
#include "robot/scara.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "vision/camera.h"
#include "vision/vsl.h"

namespace skill::robot_agent {
namespace {

using learning::Elbow;

struct Scene {
  learning::TaskTrajectory task;
  Eigen::VectorXd yaw;
};

// The whole task of random layout `scene` (its true goals, the cell's homes) planned with `skill`, as
// bench/arm-report plans it.
Scene PlanScene(const learning::SkillModel& skill, const learning::TaskRollouts& rollouts, std::uint64_t scene) {
  const sim::SceneTruth truth = sim::ComputeTruth(sim::RandomScene(scene), sim::TopDownKinectCalibration());
  const learning::GoalLearningParams homes;
  learning::TaskPoints points;
  points.initial = homes.initial_point;
  points.final_point = homes.final_point;
  points.approach_clearance_m = homes.approach_clearance_m;
  std::vector<learning::OperationYaw> yaws;
  for (const sim::OperationTruth& op : truth.operations) {
    points.operations.emplace_back(op.pick_point, op.place_point);
    yaws.push_back({op.pick_yaw, op.place_yaw});
  }
  Scene out;
  out.task = learning::GenerateTask(skill, points, rollouts);
  out.yaw = learning::ToolYawProfile(out.task, yaws);
  out.task.yaw = out.yaw;  // the trajectory carries its tool yaw by row (issue 16)
  return out;
}

TEST(PlanTimingTest, VerifiesThatThePlannersCheckAndTheAgentAgreeOnAWithdrawEndingInMotion) {
  std::vector<learning::Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(10, 1003)) demos.push_back(d.trajectory);
  const learning::SkillModel skill = learning::LearnSkill(demos);
  const learning::TaskRollouts rollouts = learning::PrepareTaskRollouts(skill, 0.02);
  // Physics mode's figures: half the limits, at most 5x slower.
  learning::RobotProfile profile = learning::RobotProfileForModel("zarm-2140");
  profile.limit_fraction = 0.5;
  learning::RobotProfile stopped = profile;  // the plan's own timing, stopped over its last interval
  stopped.ease_s = 0.0;
  ExecutionOptions eo;
  eo.limit_fraction = 0.5;
  ASSERT_EQ(eo.ease_s, profile.ease_s);  // the agent's default ease is the planner's
  // Scenes whose last operation the plan's own timing refused (arm-report --seeds 1003 before the fix).
  for (std::uint64_t scene : {5064u, 5066u, 5068u}) {
    const Scene s = PlanScene(skill, rollouts, scene);
    const std::string where = "scene " + std::to_string(scene);
    // The last interval of the plan is short: the withdraw ends off the plan's dt grid.
    const Eigen::Index n = s.task.trajectory.size();
    const double last = s.task.trajectory.t(n - 1) - s.task.trajectory.t(n - 2);
    EXPECT_LT(last, 0.01) << where;

    // The cause: stopped over that interval, the withdraw needs more than the allowed slow-down.
    const std::vector<learning::OperationArmCheck> old = learning::CheckTaskOnArm(s.task, s.yaw, stopped);
    ASSERT_FALSE(old.empty());
    EXPECT_FALSE(old.back().feasible) << where;
    EXPECT_NE(old.back().reason().find("slowed down"), std::string::npos) << where << ": " << old.back().reason();

    // Eased as the agent runs it: every operation feasible, each decided by the one pass (no reference).
    learning::ArmCheckCounts counts;
    const std::vector<learning::OperationArmCheck> checks = learning::CheckTaskOnArm(s.task, s.yaw, profile, &counts);
    for (const learning::OperationArmCheck& c : checks) {
      EXPECT_TRUE(c.feasible) << where << " operation " << c.operation << ": " << c.reason();
      EXPECT_LE(c.slowdown, profile.max_slowdown) << where;
    }
    EXPECT_EQ(counts.fast_pass, static_cast<int>(checks.size())) << where << ": " << counts.reference << " by the reference";
    // The reference (the agent's own conversion per branch and turn) decides the same.
    const std::vector<learning::OperationArmCheck> ref = learning::CheckTaskOnArmReference(s.task, s.yaw, profile);
    ASSERT_EQ(ref.size(), checks.size());
    for (std::size_t k = 0; k < ref.size(); ++k) {
      EXPECT_TRUE(ref[k].feasible) << where << " operation " << ref[k].operation << ": " << ref[k].reason();
      EXPECT_NEAR(ref[k].slowdown, checks[k].slowdown, 1e-9 * checks[k].slowdown) << where;
    }

    // And the agent prepares every operation of the plan (from the controller's home, as robot-agent does).
    const TaskPlan plan = TaskPlanFromTask(s.task, "scene-" + std::to_string(scene));
    const std::vector<OperationExecution> prepared = PrepareOperations(
        plan, learning::JointState{0.0, 0.0, 0.15, 0.0}, eo, {Elbow::kRight, Elbow::kLeft});
    ASSERT_EQ(prepared.size(), checks.size());
    for (const OperationExecution& p : prepared) {
      EXPECT_TRUE(p.feasible) << where << " operation " << p.operation << ": " << p.refusal;
    }
  }
}

// The agent's jump check on the plan's own points (FindJumps) took a kink of 0.3 mm for a teleport: skill 3's and
// 4's arrive-place DMP leg ends (16 ms after its last grid point) 0.3 mm from the point above the place that the
// vertical descent starts from, and J2's acceleration there is over its limit and over 4 times its neighbours'.
// It is within the path tolerance (5 mm), and the stretch's re-timing takes it, so the operations the planner
// found feasible are run (arm-report --seeds 3,4 --scenes 2000 --agent-every 10 found 7 such refusals).
TEST(PlanTimingTest, VerifiesThatAKinkWithinThePathToleranceIsNoJumpForTheAgent) {
  struct Case {
    std::uint64_t skill_seed, scene;
    int operation;  // the one refused before
  };
  for (const Case c : {Case{3, 6290, 1}, Case{4, 6830, 1}, Case{4, 5880, 3}}) {
    std::vector<learning::Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(10, c.skill_seed)) demos.push_back(d.trajectory);
    const learning::SkillModel skill = learning::LearnSkill(demos);
    Scene s = PlanScene(skill, learning::PrepareTaskRollouts(skill, 0.02), c.scene);
    const std::string where = "skill " + std::to_string(c.skill_seed) + " scene " + std::to_string(c.scene);
    learning::RobotProfile profile = learning::RobotProfileForModel("zarm-2140");
    profile.limit_fraction = 0.5;
    const std::vector<learning::OperationArmCheck> checks = learning::PlanTaskOnArm(&s.task, s.yaw, profile);
    ExecutionOptions eo;
    eo.limit_fraction = 0.5;
    const TaskPlan plan = TaskPlanFromTask(s.task, "scene");
    const std::vector<OperationExecution> prepared = PrepareOperations(
        plan, learning::JointState{0.0, 0.0, 0.15, 0.0}, eo, {Elbow::kRight, Elbow::kLeft});
    ASSERT_EQ(prepared.size(), checks.size());
    for (std::size_t k = 0; k < prepared.size(); ++k) {
      EXPECT_TRUE(checks[k].feasible) << where << " operation " << checks[k].operation << ": " << checks[k].reason();
      EXPECT_TRUE(prepared[k].feasible) << where << " operation " << prepared[k].operation << ": "
                                        << prepared[k].refusal;
    }
    // Without the tolerance the same kink is refused as a jump (the case is the one the report found).
    const OperationExecution& op = prepared[static_cast<std::size_t>(c.operation - 1)];
    const learning::JointConversion raw = learning::ConvertToJoints(OperationPlan(plan, c.operation).tool, op.elbow,
                                                                    eo.limits, op.ex.start, eo.tolerances);
    ASSERT_FALSE(raw.joints.t.size() == 0) << where << ": " << (raw.ok() ? "" : raw.violations.front().message);
    EXPECT_FALSE(FindJumps(raw.joints, eo.limits).empty()) << where;
  }
}

TEST(PlanTimingTest, VerifiesThatEasingSolvesTheRampExactlyAndKeepsTheStretchsEnds) {
  // The eased time u of plan time tau in the first ramp (w = 0.3 s of plan time, lasting l = 0.6 s) covers
  // tau = l ((u / l)^3 - (u / l)^4 / 2); in the middle u = tau + w; the last ramp mirrors the first.
  const Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(2001, 1.0, 3.0);
  const double w = 0.3, l = 0.6;
  const Eigen::VectorXd u = learning::EaseToRest(t, w);
  for (Eigen::Index i = 1; i < t.size(); ++i) {
    ASSERT_GT(u(i), u(i - 1)) << i;
    const double tau = t(i) - 1.0;
    if (tau <= w) {
      const double x = (u(i) - 1.0) / l;
      EXPECT_NEAR(l * (x * x * x - 0.5 * x * x * x * x), tau, 1e-14) << i;
    } else if (tau < 2.0 - w) {
      EXPECT_NEAR(u(i) - 1.0, tau + w, 1e-12) << i;
    } else {
      const double x = (2.0 + 2.0 * w - (u(i) - 1.0)) / l;
      EXPECT_NEAR(l * (x * x * x - 0.5 * x * x * x * x), 2.0 - tau, 1e-14) << i;
    }
  }
  EXPECT_EQ(u(0), 1.0);
  EXPECT_NEAR(u(t.size() - 1), 3.0 + 2.0 * w, 1e-12);
  // A short last interval (1 ms of plan time) takes far longer eased: the stop is no longer over 1 ms.
  Eigen::VectorXd ends = Eigen::VectorXd::LinSpaced(101, 0.0, 2.0);
  ends(100) = ends(99) + 0.001;
  const Eigen::VectorXd e = learning::EaseToRest(ends, w);
  EXPECT_GT(e(100) - e(99), 0.05);
}

}  // namespace
}  // namespace skill::robot_agent
