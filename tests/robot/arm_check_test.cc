// Issue 14: the robot profile, the reach of goals, local re-timing, and the planner's joint-space check and
// feasibility shaping of each operation (robot/arm_check.h, robot/scara.h RetimeLocally).
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "robot/arm_check.h"
#include "core/angles.h"
#include "core/error.h"
#include "learning/metrics.h"
#include "learning/quintic.h"
#include "robot/scara.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "sim/demonstrator.h"

namespace skill::learning {
namespace {

using skill::core::kPi;

TEST(RobotProfileTest, VerifiesThatTheZArm2140IsKnownAndOtherModelsAreRefusedByName) {
  const RobotProfile p = RobotProfileForModel("zarm-2140");
  EXPECT_EQ(p.model, "zarm-2140");
  EXPECT_DOUBLE_EQ(p.limits.j1_max_rad, 90.0 * kScaraRadPerDeg);
  try {
    RobotProfileForModel("ur5");
    ADD_FAILURE() << "not refused";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("'ur5'"), std::string::npos) << e.what();
  }
  RobotProfile bad = p;
  bad.limit_fraction = 0.0;
  EXPECT_THROW(bad.CheckInvariants(), LearningError);
}

TEST(PointOutOfReachTest, VerifiesThatEachUnreachableGoalGetsItsReasonAndReachableOnesNone) {
  const RobotProfile p;
  EXPECT_EQ(PointOutOfReach({0.30, -0.14, 0.05}, p), "");
  EXPECT_EQ(PointOutOfReach({0.02, 0.32, 0.05}, p), "");  // only the right branch keeps J1 in range: enough
  // Just outside the reach.
  const std::string far = PointOutOfReach({0.405, 0.0, 0.05}, p);
  EXPECT_NE(far.find("beyond the arm's reach 0.4 m"), std::string::npos) << far;
  // Inside the reach, behind the base: J1 beyond +-90 deg on both branches.
  const std::string behind = PointOutOfReach({-0.25, -0.05, 0.05}, p);
  EXPECT_NE(behind.find("no elbow branch"), std::string::npos) << behind;
  EXPECT_NE(behind.find("J1 = "), std::string::npos) << behind;
  EXPECT_NE(behind.find("right elbow"), std::string::npos) << behind;
  EXPECT_NE(behind.find("left elbow"), std::string::npos) << behind;
  // At the singular pose (the arm stretched).
  const std::string singular = PointOutOfReach({0.3995, 0.0, 0.05}, p);
  EXPECT_NE(singular.find("singular"), std::string::npos) << singular;
  // Above the stroke.
  EXPECT_NE(PointOutOfReach({0.3, 0.0, 0.25}, p).find("stroke"), std::string::npos);
}

// A joint trajectory that is slow everywhere but for one quick swing of J2 in its middle.
JointTrajectory SpikyTrajectory() {
  const Eigen::Index n = 301;
  JointTrajectory j;
  j.t = Eigen::VectorXd::LinSpaced(n, 0.0, 3.0);
  j.q = Eigen::MatrixXd::Zero(n, kScaraJoints);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double t = j.t(i);
    j.q(i, 0) = 0.1 * (1.0 - std::cos(2.0 * kPi * t / 3.0));  // slow, and at rest at both ends
    j.q(i, 1) = 0.5 + 0.6 * std::exp(-std::pow((t - 1.5) / 0.06, 2));  // a bump of 0.6 rad in ~0.1 s
    j.q(i, 2) = 0.1;
  }
  j.qd = KnotVelocities(j.t, j.q, true);
  return j;
}

TEST(RetimeLocallyTest, VerifiesThatOnlyTheSlowSpotIsStretchedAndTheResultPassesTheChecks) {
  const ScaraLimits limits;
  const JointTrajectory j = SpikyTrajectory();
  const LocalTimeScaling local = RetimeLocally(j, limits, 1.0, true);
  const TimeScaling uniform = ScaleTimeToLimits(j, limits, 1.0, true);
  EXPECT_GT(uniform.scale, 2.0);
  EXPECT_DOUBLE_EQ(local.uniform_scale, uniform.scale);
  EXPECT_LT(local.duration_ratio, 0.6 * uniform.scale) << "the whole trajectory was slowed, not the spot";
  EXPECT_GE(local.peak_factor, local.duration_ratio);
  // Far from the spot the pace is the planned one.
  const JointTrajectory& r = local.trajectory;
  EXPECT_NEAR(r.t(20) - r.t(10), j.t(20) - j.t(10), 1e-9);
  std::vector<Violation> v = CheckJointTrajectory(r, Elbow::kRight, limits, r.at(0));
  EXPECT_TRUE(v.empty()) << v.front().message;
  // The resampled stream too.
  const JointTrajectory streamed = ResampleToRate(r, 500.0);
  v = CheckJointTrajectory(streamed, Elbow::kRight, limits, streamed.at(0));
  EXPECT_TRUE(v.empty()) << v.front().message;
  // Never speeds up: a slow trajectory is returned unchanged.
  JointTrajectory slow = j;
  slow.q.col(1).setConstant(0.5);
  slow.qd = KnotVelocities(slow.t, slow.q, true);
  const LocalTimeScaling same = RetimeLocally(slow, limits, 1.0, true);
  EXPECT_EQ(same.duration_ratio, 1.0);
  EXPECT_EQ(same.trajectory.t, slow.t);
  EXPECT_THROW(RetimeLocally(j, limits, 1.0, true, 0.0), LearningError);
}

// A one-operation task of minimum-jerk phases (as GenerateTask lays it out) from `home` to pick, place, home.
TaskTrajectory OneOperation(const Eigen::Vector3d& home, const Eigen::Vector3d& pick, const Eigen::Vector3d& place,
                            double phase_s = 1.5, double dt = 0.02) {
  const auto steps = static_cast<Eigen::Index>(std::llround(phase_s / dt)) + 1;
  const Eigen::Vector3d ends[4] = {home, pick, place, home};
  TaskTrajectory task;
  task.trajectory.t.resize(3 * (steps - 1) + 1);
  task.trajectory.x.resize(3 * (steps - 1) + 1, 3);
  Eigen::Index row = 0;
  for (int ph = 0; ph < 3; ++ph) {
    const Positions x = QuinticRestToRest(ends[ph], ends[ph + 1], steps);
    const Eigen::Index first = row == 0 ? 0 : row - 1;
    for (Eigen::Index k = row == 0 ? 0 : 1; k < steps; ++k, ++row) {
      task.trajectory.t(row) = static_cast<double>(row) * dt;
      task.trajectory.x.row(row) = x.row(k);
    }
    task.segments.push_back({1, static_cast<Phase>(ph), first, row - 1});
    if (ph < 2) {
      task.gripper.push_back({task.trajectory.t(row - 1), ph == 0 ? GripperAction::kClose : GripperAction::kOpen, 1});
    }
  }
  return task;
}

TEST(CheckTaskOnArmTest, VerifiesThatAFeasibleOperationPassesAndOneBeyondJ1IsNamedOnEveryBranch) {
  RobotProfile profile;
  TaskTrajectory ok = OneOperation({0.25, 0.0, 0.15}, {0.28, 0.08, 0.05}, {0.25, -0.08, 0.055});
  std::vector<OperationArmCheck> c = CheckTaskOnArm(ok, Eigen::VectorXd::Zero(ok.trajectory.size()), profile);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_TRUE(c[0].feasible) << c[0].reason();
  EXPECT_GE(c[0].slowdown, 1.0);
  // A path through the back of the base: J1 out of range on both branches.
  TaskTrajectory back = OneOperation({0.0, 0.3, 0.15}, {-0.2, 0.1, 0.05}, {0.0, -0.3, 0.055});
  c = CheckTaskOnArm(back, Eigen::VectorXd::Zero(back.trajectory.size()), profile);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_FALSE(c[0].feasible);
  bool right = false, left = false;
  for (const std::string& v : c[0].violations) {
    right = right || v.rfind("right elbow: ", 0) == 0;
    left = left || v.rfind("left elbow: ", 0) == 0;
  }
  EXPECT_TRUE(right && left) << c[0].reason();
  EXPECT_THROW(CheckTaskOnArm(ok, Eigen::VectorXd::Zero(3), profile), LearningError);
}

TEST(ShapeOperationTest, VerifiesThatALegBulgingPastTheReachIsPulledInsideWithItsEndsKept) {
  // Pick and place near the edge of the reach, the leg between them an arc that bulges past 0.4 m.
  TaskTrajectory task = OneOperation({0.25, 0.0, 0.15}, {0.36, -0.10, 0.05}, {0.36, 0.10, 0.05});
  const TaskSegment& leg = task.segments[1];
  for (Eigen::Index i = leg.first_row; i <= leg.last_row; ++i) {
    const double s = static_cast<double>(i - leg.first_row) / static_cast<double>(leg.last_row - leg.first_row);
    const double bulge = 0.06 * std::sin(kPi * s);
    const Eigen::Vector2d p = task.trajectory.x.row(i).head<2>().transpose();
    task.trajectory.x.row(i).head<2>() = (p + bulge * p.normalized()).transpose();
  }
  const Positions raw = task.trajectory.x;
  const RobotProfile profile;
  const Eigen::VectorXd yaw = Eigen::VectorXd::Zero(task.trajectory.size());
  ASSERT_FALSE(CheckTaskOnArm(task, yaw, profile)[0].feasible);
  const std::vector<OperationArmCheck> c = PlanTaskOnArm(&task, yaw, profile);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_TRUE(c[0].feasible) << c[0].reason();
  EXPECT_TRUE(c[0].shaped);
  const ShapingParams params;
  for (Eigen::Index i = 0; i < task.trajectory.size(); ++i) {
    EXPECT_LT(task.trajectory.x.row(i).head<2>().norm(), profile.limits.max_reach_m() - params.outer_margin_m + 1e-12)
        << "row " << i;
  }
  // The goals and the vertical parts are exact; the phases that needed nothing are untouched.
  EXPECT_EQ(task.trajectory.x.row(leg.first_row), raw.row(leg.first_row));
  EXPECT_EQ(task.trajectory.x.row(leg.last_row), raw.row(leg.last_row));
  EXPECT_GT(c[0].similarity[static_cast<int>(Phase::kApproachPick)], 0.9999);  // its end nears the reach
  const double sim = c[0].similarity[static_cast<int>(Phase::kArrivePlace)];
  EXPECT_LT(sim, 1.0);
  EXPECT_GT(sim, 0.8);  // a 6 cm bulge past the reach is a large change
  EXPECT_GT(c[0].max_shift_m, 0.01);
}

TEST(PlanTaskOnArmTest, VerifiesThatLearnedSkillsPlansOverRandomGoalsAreFeasibleOrNamed) {
  // A small version of bench/arm-report's acceptance run: the skill of seed 77 (the issue's), 20 random goal
  // sets in the cell's reach, every operation feasible after the planner's step.
  std::vector<Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(10, 77)) demos.push_back(d.trajectory);
  const SkillModel skill = LearnSkill(demos);
  const GoalLearningParams homes;
  RobotProfile profile;
  profile.limit_fraction = 0.5;
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> radius(0.15, 0.37), angle(-60.0 * kScaraRadPerDeg, 60.0 * kScaraRadPerDeg);
  int feasible = 0, total = 0;
  for (int k = 0; k < 20; ++k) {
    TaskPoints points;
    points.initial = homes.initial_point;
    points.final_point = homes.final_point;
    points.approach_clearance_m = homes.approach_clearance_m;
    std::vector<OperationYaw> yaws;
    // Goals as the cell's layouts draw them (sim::Workspace): reachable on the left branch with J1 10 deg inside
    // its range. (A pick and place that only different branches reach would need a switch inside the operation,
    // holding the peg: not done; such an operation is refused with both branches' reasons.)
    const auto draw = [&](double z) {
      for (;;) {
        const double r = radius(rng), a = angle(rng);
        const Eigen::Vector3d p(r * std::cos(a), r * std::sin(a), z);
        const IkSolution ik = InverseKinematics({p.x(), p.y(), p.z(), 0.0}, Elbow::kLeft, ScaraLimits{});
        if (p.x() >= 0.08 && std::abs(ik.joints.j1) <= 80.0 * kScaraRadPerDeg) return p;
      }
    };
    for (int i = 0; i < 4; ++i) {
      const Eigen::Vector3d pick = draw(0.05), place = draw(0.055);
      points.operations.emplace_back(pick, place);
      yaws.push_back({0.0, 0.0});
    }
    TaskTrajectory task = GenerateTask(skill, points, 0.02);
    const Eigen::VectorXd yaw = ToolYawProfile(task, yaws);
    for (const OperationArmCheck& c : PlanTaskOnArm(&task, yaw, profile)) {
      ++total;
      feasible += c.feasible;
      std::string all;
      for (const std::string& v : c.violations) all += "\n  " + v;
      EXPECT_TRUE(c.feasible) << "goal set " << k << " operation " << c.operation << ":" << all;
    }
  }
  EXPECT_EQ(feasible, total);
}

}  // namespace
}  // namespace skill::learning
