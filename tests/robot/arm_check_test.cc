// Issue 14: the robot profile, the reach of goals, local re-timing, and the planner's joint-space check and
// feasibility shaping of each operation (robot/arm_check.h, robot/scara.h RetimeLocally).
#include <cmath>
#include <cstdio>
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

// Issue 14: an operation whose pick only the right branch reaches (J1 beyond +90 deg on the left) and whose place
// only the left one reaches would need a branch switch while holding the peg. Each goal alone is reachable, so it
// is no reach refusal; the operation is refused with both branches' reasons and the switch named.
TEST(CheckTaskOnArmTest, VerifiesThatAnOperationNeedingAnElbowSwitchWhileHoldingIsRefusedWithBothBranchesReasons) {
  const RobotProfile profile;
  const Eigen::Vector3d pick(0.10, 0.30, 0.05), place(0.10, -0.30, 0.055);
  ASSERT_EQ(PointOutOfReach(pick, profile), "");
  ASSERT_EQ(PointOutOfReach(place, profile), "");
  ASSERT_FALSE(InverseKinematics({pick.x(), pick.y(), pick.z(), 0.0}, Elbow::kLeft, profile.limits).ok());
  ASSERT_FALSE(InverseKinematics({place.x(), place.y(), place.z(), 0.0}, Elbow::kRight, profile.limits).ok());
  TaskTrajectory task = OneOperation({0.30, 0.0, 0.15}, pick, place);
  const Eigen::VectorXd yaw = Eigen::VectorXd::Zero(task.trajectory.size());
  for (const std::vector<OperationArmCheck>& c :
       {CheckTaskOnArm(task, yaw, profile), CheckTaskOnArmReference(task, yaw, profile), PlanTaskOnArm(&task, yaw, profile)}) {
    ASSERT_EQ(c.size(), 1u);
    EXPECT_FALSE(c[0].feasible);
    EXPECT_NE(c[0].reason().find("reachable only on the right elbow and the place (0.1, -0.3, 0.055) m only on the "
                                 "left one: the operation would need an elbow switch while holding the object"),
              std::string::npos)
        << c[0].reason();
    std::string right, left;
    for (const std::string& v : c[0].violations) {
      if (v.rfind("right elbow: ", 0) == 0 && right.empty()) right = v;
      if (v.rfind("left elbow: ", 0) == 0 && left.empty()) left = v;
    }
    // The right branch fails toward the place, the left one at the pick: J1 beyond its range on each.
    EXPECT_NE(right.find("J1 = "), std::string::npos) << right;
    EXPECT_NE(left.find("J1 = "), std::string::npos) << left;
  }
  // A plain J1 refusal (beyond the range on both branches all along) names no switch.
  TaskTrajectory back = OneOperation({0.0, 0.3, 0.15}, {-0.2, 0.1, 0.05}, {0.0, -0.3, 0.055});
  const std::vector<OperationArmCheck> b =
      CheckTaskOnArm(back, Eigen::VectorXd::Zero(back.trajectory.size()), profile);
  ASSERT_EQ(b.size(), 1u);
  for (const std::string& v : b[0].violations) EXPECT_EQ(v.find("elbow switch"), std::string::npos) << v;
}

// Issue 14: the task's home points checked against the arm at learning time: unreachable ones refused with the
// reason, ones near a limit on every branch reaching them warned, the cell's defaults silent.
TEST(HomePointTest, VerifiesThatUnreachableHomesAreRefusedAndHomesNearALimitWarned) {
  const RobotProfile profile;
  const GoalLearningParams defaults;
  for (const Eigen::Vector3d& home : {defaults.initial_point, defaults.final_point}) {
    const HomePointCheck c = CheckHomePoint("parameters.initial_point", home, profile);
    EXPECT_EQ(c.error, "");
    EXPECT_TRUE(c.warnings.empty()) << c.warnings.front();
  }
  // Unreachable: beyond the reach; behind the base (J1 on both branches); above the stroke.
  HomePointCheck c = CheckHomePoint("parameters.final_point", {0.405, 0.0, 0.15}, profile);
  EXPECT_EQ(c.error.rfind("parameters.final_point (0.405, 0, 0.15) m: ", 0), 0u) << c.error;
  EXPECT_NE(c.error.find("beyond the arm's reach 0.4 m"), std::string::npos) << c.error;
  c = CheckHomePoint("parameters.initial_point", {-0.25, -0.05, 0.15}, profile);
  EXPECT_NE(c.error.find("no elbow branch reaches it"), std::string::npos) << c.error;
  EXPECT_NE(CheckHomePoint("P", {0.25, 0.0, 0.25}, profile).error.find("stroke"), std::string::npos);
  // Near a limit: J1 at 87 deg on the right branch, the only one reaching it (the left needs J1 = 147 deg).
  const JointState q{87.0 * kScaraRadPerDeg, 60.0 * kScaraRadPerDeg, 0.15, 0.0};
  const ToolPose pose = ForwardKinematics(q, profile.limits);
  c = CheckHomePoint("parameters.initial_point", {pose.x, pose.y, pose.z}, profile);
  EXPECT_EQ(c.error, "");
  ASSERT_EQ(c.warnings.size(), 1u);
  EXPECT_NE(c.warnings[0].find("within 5 deg of a joint limit on every elbow branch"), std::string::npos) << c.warnings[0];
  EXPECT_NE(c.warnings[0].find("right elbow: J1 = 87 deg, 3 deg inside its range +-90 deg"), std::string::npos)
      << c.warnings[0];
  EXPECT_NE(c.warnings[0].find("left elbow: "), std::string::npos) << c.warnings[0];
  // The same J1 with the other branch comfortable: no warning.
  EXPECT_TRUE(CheckHomePoint("P", {0.3, -0.1, 0.15}, profile).warnings.empty());
  // Near Z's stroke end, and 5 mm from the reach (near the stretched arm).
  c = CheckHomePoint("P", {0.25, -0.25, 0.205}, profile);
  ASSERT_EQ(c.warnings.size(), 1u);
  EXPECT_NE(c.warnings[0].find("of the stroke's end"), std::string::npos) << c.warnings[0];
  c = CheckHomePoint("P", {0.395, 0.0, 0.15}, profile);
  ASSERT_EQ(c.warnings.size(), 1u);
  EXPECT_NE(c.warnings[0].find("near the singular stretched arm"), std::string::npos) << c.warnings[0];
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

// CheckTaskOnArm decides each branch by one pass over the rows and falls back to the reference (the agent's own
// conversion on every quarter turn) only where it is not sure: its results must be the reference's, for plans
// that pass and plans that fail in every way (beyond the reach, J1 and R out of range on some turns, continuity,
// speeds near and past the slow-down allowance), on every profile.
TEST(CheckTaskOnArmTest, VerifiesThatTheOnePassCheckDecidesAsTheReferenceOnRandomPlans) {
  std::vector<Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(10, 77)) demos.push_back(d.trajectory);
  const SkillModel skill = LearnSkill(demos);
  const GoalLearningParams homes;
  std::vector<RobotProfile> profiles(7);
  profiles[1].limit_fraction = 0.5;
  profiles[2].allow_right = false;
  profiles[3].allow_left = false;
  profiles[3].limit_fraction = 0.35;
  profiles[4].max_slowdown = 1.6;  // near the allowance: the local re-timing decides, often refusing
  profiles[4].limit_fraction = 0.5;
  profiles[5].limits.r_max_rad = 100.0 * kScaraRadPerDeg;  // R out of range on some quarter turns
  profiles[6].limits.j1_max_rad = 150.0 * kScaraRadPerDeg;  // J1 past a quarter turn: its +-pi wrap
  std::mt19937_64 rng(1414);
  std::uniform_real_distribution<double> radius(0.08, 0.43), angle(-kPi, kPi), turn(-kPi, kPi), unit(0.0, 1.0);
  int operations = 0, feasible = 0, refused = 0, turned = 0, left = 0, slowed = 0;
  ArmCheckCounts counts;
  for (int k = 0; k < 40; ++k) {
    TaskPoints points;
    points.initial = homes.initial_point;
    points.final_point = homes.final_point;
    points.approach_clearance_m = homes.approach_clearance_m;
    std::vector<OperationYaw> yaws;
    // Mostly goals in front of the base (plans that pass, on either branch), some anywhere in and past the reach.
    const auto draw = [&](double z) {
      const bool front = unit(rng) < 0.85;
      const double r = front ? 0.15 + 0.22 * unit(rng) : radius(rng), a = (front ? 0.35 : 1.0) * angle(rng);
      return Eigen::Vector3d(r * std::cos(a), r * std::sin(a), z);
    };
    for (int i = 0; i < 2; ++i) {
      points.operations.emplace_back(draw(0.05), draw(0.055));
      yaws.push_back({turn(rng), turn(rng)});
    }
    // Some sparse plans too: steps large enough for the continuity check to matter.
    TaskTrajectory task = GenerateTask(skill, points, k % 4 == 3 ? 0.15 : k % 4 == 0 ? 0.01 : 0.02);
    const Eigen::VectorXd yaw = ToolYawProfile(task, yaws, 0.5 * turn(rng));
    for (std::size_t p = 0; p < profiles.size(); ++p) {
      // The adversarial profiles (4: the allowance, 6: J1's wrap) are the reference's by design: not counted.
      ArmCheckCounts ignored;
      const std::vector<OperationArmCheck> fast =
          CheckTaskOnArm(task, yaw, profiles[p], p == 4 || p == 6 ? &ignored : &counts);
      const std::vector<OperationArmCheck> ref = CheckTaskOnArmReference(task, yaw, profiles[p]);
      ASSERT_EQ(fast.size(), ref.size());
      for (std::size_t o = 0; o < fast.size(); ++o) {
        const std::string where = "plan " + std::to_string(k) + " profile " + std::to_string(p) + " operation " +
                                  std::to_string(o + 1) + ": " + ref[o].reason();
        ++operations;
        EXPECT_EQ(fast[o].operation, ref[o].operation) << where;
        EXPECT_EQ(fast[o].feasible, ref[o].feasible) << where;
        EXPECT_EQ(fast[o].violations, ref[o].violations) << where;
        if (!ref[o].feasible || !fast[o].feasible) {
          ++refused;
          continue;
        }
        ++feasible;
        EXPECT_EQ(fast[o].elbow, ref[o].elbow) << where;
        EXPECT_EQ(fast[o].quarter_turns, ref[o].quarter_turns) << where;
        EXPECT_NEAR(fast[o].slowdown, ref[o].slowdown, 1e-9 * ref[o].slowdown) << where;
        turned += ref[o].quarter_turns != 0;
        left += ref[o].elbow == Elbow::kLeft;
        slowed += ref[o].slowdown > 1.0;
      }
    }
  }
  // Every kind of outcome met, and the one pass decided nearly every branch itself.
  EXPECT_GT(feasible, operations / 4);
  EXPECT_GT(refused, operations / 10);
  EXPECT_GT(turned, 10);
  EXPECT_GT(left, 10);
  EXPECT_GT(slowed, 10);
  const int branches = counts.fast_pass + counts.fast_fail + counts.reference;
  EXPECT_GT(counts.fast_pass, branches / 4);
  EXPECT_GT(counts.fast_fail, branches / 10);
  // (Random goals far apart make fast legs: the branches near the slow-down allowance are the reference's.)
  EXPECT_LT(counts.reference, branches / 5) << counts.reference << " of " << branches;
  std::printf("%d operations: %d feasible (%d turned, %d left, %d slowed), %d refused; branches: %d passed, %d failed "
              "in one pass, %d by the reference\n",
              operations, feasible, turned, left, slowed, refused, counts.fast_pass, counts.fast_fail,
              counts.reference);
}

}  // namespace
}  // namespace skill::learning
