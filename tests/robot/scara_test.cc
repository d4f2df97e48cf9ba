#include "robot/scara.h"

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::core::kPi;
constexpr double kDeg = kPi / 180.0;

JointState Solve(const ToolPose& pose, Elbow elbow, const ScaraLimits& limits = {}) {
  const IkSolution ik = InverseKinematics(pose, elbow, limits);
  EXPECT_TRUE(ik.ok()) << ik.reason;
  return ik.joints;
}

// A rest-to-rest minimum-jerk line from a to b over `duration` seconds sampled at `rate_hz`, constant yaw.
ToolTrajectory MinimumJerkLine(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double duration, double rate_hz,
                               double yaw = 0.0) {
  const auto n = static_cast<Eigen::Index>(std::lround(duration * rate_hz)) + 1;
  ToolTrajectory plan;
  plan.t.resize(n);
  plan.pose.resize(n, 4);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double u = static_cast<double>(i) / static_cast<double>(n - 1);
    const double s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
    plan.t(i) = duration * u;
    const Eigen::Vector3d p = a + s * (b - a);
    plan.pose.row(i) << p.x(), p.y(), p.z(), yaw;
  }
  return plan;
}

const Eigen::Vector3d kA(0.30, -0.10, 0.15);
const Eigen::Vector3d kB(0.25, 0.15, 0.05);

JointState StartOf(const ToolTrajectory& plan, Elbow elbow) {
  return Solve(ToolPose{plan.pose(0, 0), plan.pose(0, 1), plan.pose(0, 2), plan.pose(0, 3)}, elbow);
}

// The violations of `kind`, and expects at least one.
std::vector<Violation> OfKind(const std::vector<Violation>& all, ViolationKind kind) {
  std::vector<Violation> out;
  for (const Violation& v : all) {
    if (v.kind == kind) out.push_back(v);
  }
  std::string listing;
  for (const Violation& v : all) listing += std::string(ViolationKindName(v.kind)) + ": " + v.message + "\n";
  EXPECT_FALSE(out.empty()) << "no " << ViolationKindName(kind) << " violation among:\n" << listing;
  return out;
}

bool Contains(const std::string& text, const std::string& needle) { return text.find(needle) != std::string::npos; }

TEST(ScaraLimitsTest, VerifiesThatTheDefaultsAreTheZArm2140sAndInvalidLimitsAreNamed) {
  const ScaraLimits limits;
  EXPECT_NO_THROW(limits.CheckInvariants());
  EXPECT_DOUBLE_EQ(limits.max_reach_m(), 0.4);
  EXPECT_DOUBLE_EQ(limits.min_reach_m(), 0.0);
  EXPECT_NEAR(limits.upper(Joint::kJ1), 90 * kDeg, 1e-15);
  EXPECT_NEAR(limits.lower(Joint::kJ2), -164 * kDeg, 1e-15);
  EXPECT_NEAR(limits.upper(Joint::kZ) - limits.lower(Joint::kZ), 0.210, 1e-15);
  // The cell's heights: the table, the pegs' tops and the approach heights lie inside the stroke.
  for (double z : {0.0, 0.05, 0.15, 0.20}) {
    EXPECT_GE(z, limits.lower(Joint::kZ));
    EXPECT_LE(z, limits.upper(Joint::kZ));
  }
  ScaraLimits bad = limits;
  bad.link2_m = 0.0;
  testing::ExpectThrowNaming([&] { bad.CheckInvariants(); }, "link2_m");
  bad = limits;
  bad.max_velocity.z = -1.0;
  testing::ExpectThrowNaming([&] { bad.CheckInvariants(); }, "max_velocity.Z");
  bad = limits;
  bad.j1_max_rad = 4.0;
  testing::ExpectThrowNaming([&] { bad.CheckInvariants(); }, "j1_max_rad");
}

TEST(ScaraKinematicsTest, VerifiesThatForwardKinematicsMatchesTheArmsGeometry) {
  const ScaraLimits limits;
  const ToolPose stretched = ForwardKinematics(JointState{0, 0, 0.1, 0.3}, limits);
  EXPECT_NEAR(stretched.x, 0.4, 1e-15);
  EXPECT_NEAR(stretched.y, 0.0, 1e-15);
  EXPECT_NEAR(stretched.z, 0.1, 1e-15);
  EXPECT_NEAR(stretched.yaw, 0.3, 1e-15);
  const ToolPose bent = ForwardKinematics(JointState{kPi / 2, -kPi / 2, 0.0, 0.0}, limits);
  EXPECT_NEAR(bent.x, 0.2, 1e-15);
  EXPECT_NEAR(bent.y, 0.2, 1e-15);
  // A right arm reaching along +x has its elbow at -y (to the right, seen from above).
  const JointState right = Solve(ToolPose{0.3, 0.0, 0.1, 0.0}, Elbow::kRight);
  EXPECT_GT(right.j2, 0.0);
  EXPECT_LT(std::sin(right.j1), 0.0);
  EXPECT_LT(Solve(ToolPose{0.3, 0.0, 0.1, 0.0}, Elbow::kLeft).j2, 0.0);
}

TEST(ScaraKinematicsTest, VerifiesThatInverseKinematicsInvertsForwardOnRandomReachablePointsForBothElbows) {
  const ScaraLimits limits;
  std::mt19937_64 rng(testing::PropertySeed(5));
  std::uniform_real_distribution<double> j1(-limits.j1_max_rad, limits.j1_max_rad);
  // Away from J2 = 0, where cos J2 -> J2 loses half the digits (the stretched arm is singular).
  std::uniform_real_distribution<double> j2(0.01, limits.j2_max_rad);
  std::uniform_real_distribution<double> z(limits.lower(Joint::kZ), limits.upper(Joint::kZ));
  std::uniform_real_distribution<double> r(-kPi + 1e-6, kPi - 1e-6);
  const int count = testing::PropertyCount(2000);
  for (int k = 0; k < count; ++k) {
    for (Elbow elbow : {Elbow::kLeft, Elbow::kRight}) {
      const JointState q{j1(rng), (elbow == Elbow::kRight ? 1.0 : -1.0) * j2(rng), z(rng), r(rng)};
      const ToolPose pose = ForwardKinematics(q, limits);
      const IkSolution ik = InverseKinematics(pose, elbow, limits);
      ASSERT_TRUE(ik.ok()) << ik.reason << " for joints " << q.j1 << " " << q.j2 << " " << q.z << " " << q.r;
      EXPECT_NEAR(ik.joints.j1, q.j1, 1e-9) << "case " << k;
      EXPECT_NEAR(ik.joints.j2, q.j2, 1e-9) << "case " << k;
      EXPECT_NEAR(ik.joints.z, q.z, 1e-9) << "case " << k;
      EXPECT_NEAR(ik.joints.r, q.r, 1e-9) << "case " << k;
      const ToolPose back = ForwardKinematics(ik.joints, limits);
      EXPECT_NEAR(back.x, pose.x, 1e-9);
      EXPECT_NEAR(back.y, pose.y, 1e-9);
      EXPECT_NEAR(std::remainder(back.yaw - pose.yaw, 2 * kPi), 0.0, 1e-9);
    }
  }
}

TEST(ScaraKinematicsTest, VerifiesThatRTurnsContinuouslyFromTheReferenceInsteadOfWrapping) {
  const ScaraLimits limits;
  const JointState q = Solve(ToolPose{0.3, 0.0, 0.1, 0.0}, Elbow::kRight);
  const double yaw = q.j1 + q.j2 + 3.0;  // R = 3.0 rad
  const IkSolution near_pi = InverseKinematics(ToolPose{0.3, 0.0, 0.1, yaw + 0.3}, Elbow::kRight, limits, 3.0);
  // R = 3.3 rad: beyond +-180 deg; the equivalent -2.98 rad would be a near-full turn, so it is not chosen.
  ASSERT_EQ(near_pi.failure, IkFailure::kJointLimit);
  EXPECT_EQ(near_pi.joint, Joint::kR);
  EXPECT_NEAR(near_pi.value, 3.3, 1e-12);
  EXPECT_TRUE(Contains(near_pi.reason, "R = 189.076 deg outside [-180, 180] deg")) << near_pi.reason;
  EXPECT_NEAR(InverseKinematics(ToolPose{0.3, 0.0, 0.1, yaw + 0.3}, Elbow::kRight, limits).joints.r, 3.3 - 2 * kPi,
              1e-12);
}

TEST(ScaraKinematicsTest, VerifiesThatPointsTooFarTooCloseOrBehindJ1sRangeAreRejectedWithTheReason) {
  const ScaraLimits limits;
  const IkSolution far = InverseKinematics(ToolPose{0.45, 0.1, 0.1, 0.0}, Elbow::kRight, limits);
  EXPECT_EQ(far.failure, IkFailure::kUnreachable);
  EXPECT_NEAR(far.value, std::hypot(0.45, 0.1), 1e-15);
  EXPECT_TRUE(Contains(far.reason, "0.460977 m from the base, beyond the reach 0.4 m")) << far.reason;

  // Equal links reach the base itself geometrically; J2's +-164 deg keeps the tool ~56 mm away.
  const IkSolution close = InverseKinematics(ToolPose{0.02, 0.0, 0.1, 0.0}, Elbow::kLeft, limits);
  EXPECT_EQ(close.failure, IkFailure::kJointLimit);
  EXPECT_EQ(close.joint, Joint::kJ2);
  EXPECT_TRUE(Contains(close.reason, "J2 = -174.26")) << close.reason;
  EXPECT_TRUE(Contains(close.reason, "outside [-164, 164] deg on the left elbow branch")) << close.reason;

  ScaraLimits unequal = limits;
  unequal.link1_m = 0.25;
  unequal.link2_m = 0.15;
  const IkSolution inner = InverseKinematics(ToolPose{0.05, 0.0, 0.1, 0.0}, Elbow::kRight, unequal);
  EXPECT_EQ(inner.failure, IkFailure::kUnreachable);
  EXPECT_TRUE(Contains(inner.reason, "inside the inner circle 0.1 m")) << inner.reason;

  for (Elbow elbow : {Elbow::kLeft, Elbow::kRight}) {
    const IkSolution behind = InverseKinematics(ToolPose{-0.3, 0.0, 0.1, 0.0}, elbow, limits);
    EXPECT_EQ(behind.failure, IkFailure::kJointLimit);
    EXPECT_EQ(behind.joint, Joint::kJ1);
    EXPECT_TRUE(Contains(behind.reason, "J1 = ")) << behind.reason;
    EXPECT_TRUE(Contains(behind.reason, "outside [-90, 90] deg")) << behind.reason;
  }
  const IkSolution high = InverseKinematics(ToolPose{0.3, 0.0, 0.25, 0.0}, Elbow::kRight, limits);
  EXPECT_EQ(high.failure, IkFailure::kJointLimit);
  EXPECT_TRUE(Contains(high.reason, "Z = 0.25 m outside [0, 0.21] m")) << high.reason;
  const IkSolution nan = InverseKinematics(ToolPose{0.3, NAN, 0.1, 0.0}, Elbow::kRight, limits);
  EXPECT_EQ(nan.failure, IkFailure::kNonFinite);
  EXPECT_TRUE(Contains(nan.reason, "y = nan")) << nan.reason;
}

TEST(ScaraTrajectoryTest, VerifiesThatASmoothPlanConvertsToContinuousJointsStartingAtTheMeasuredState) {
  const ScaraLimits limits;
  for (Elbow elbow : {Elbow::kLeft, Elbow::kRight}) {
    const ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0, 0.4);
    const JointConversion c = ConvertToJoints(plan, elbow, limits, StartOf(plan, elbow));
    ASSERT_TRUE(c.ok()) << c.violations.front().message;
    ASSERT_EQ(c.joints.size(), plan.size());
    ASSERT_EQ(c.joints.qd.rows(), plan.size());
    EXPECT_TRUE(c.joints.qd.row(0).isZero());
    EXPECT_TRUE(c.joints.qd.row(plan.size() - 1).isZero());
    for (Eigen::Index i = 0; i < plan.size(); ++i) {
      const ToolPose p = ForwardKinematics(c.joints.at(i), limits);
      ASSERT_NEAR(p.x, plan.pose(i, 0), 1e-9);
      ASSERT_NEAR(p.y, plan.pose(i, 1), 1e-9);
      ASSERT_NEAR(p.z, plan.pose(i, 2), 1e-9);
      ASSERT_NEAR(p.yaw, plan.pose(i, 3), 1e-9);
      EXPECT_EQ(c.joints.q(i, 1) >= 0.0, elbow == Elbow::kRight);
    }
  }
}

TEST(ScaraTrajectoryTest, VerifiesThatMalformedNonFiniteAndNonIncreasingPlansAreRefusedNamingThePoint) {
  const ScaraLimits limits;
  const ToolTrajectory good = MinimumJerkLine(kA, kB, 2.0, 100.0);
  const JointState start = StartOf(good, Elbow::kRight);

  const JointConversion empty = ConvertToJoints(ToolTrajectory{}, Elbow::kRight, limits, start);
  EXPECT_TRUE(Contains(OfKind(empty.violations, ViolationKind::kMalformed).at(0).message, "no points"));
  ToolTrajectory mismatched = good;
  mismatched.pose.conservativeResize(10, 4);
  EXPECT_FALSE(OfKind(ConvertToJoints(mismatched, Elbow::kRight, limits, start).violations,
                      ViolationKind::kMalformed)
                   .empty());

  ToolTrajectory nan = good;
  nan.pose(4, 1) = NAN;
  nan.pose(4, 3) = INFINITY;
  const JointConversion n = ConvertToJoints(nan, Elbow::kRight, limits, start);
  EXPECT_TRUE(n.joints.size() == 0) << "nothing executable is returned";
  const Violation v = OfKind(n.violations, ViolationKind::kNonFinite).at(0);
  EXPECT_EQ(v.index, 4);
  EXPECT_DOUBLE_EQ(v.t, 0.04);
  EXPECT_EQ(v.message, "point 4 (t = 0.04 s): y = nan, yaw = inf not finite");

  ToolTrajectory stalled = good;
  stalled.t(6) = stalled.t(5);
  const Violation s = OfKind(ConvertToJoints(stalled, Elbow::kRight, limits, start).violations,
                              ViolationKind::kTimeNotIncreasing)
                           .at(0);
  EXPECT_EQ(s.index, 6);
  EXPECT_EQ(s.message, "point 6 (t = 0.05 s): time 0.05 s is not after point 5's 0.05 s");

  const JointConversion bad_start =
      ConvertToJoints(good, Elbow::kRight, limits, JointState{NAN, 0.5, 0.1, 0.0});
  EXPECT_EQ(OfKind(bad_start.violations, ViolationKind::kNonFinite).at(0).message,
            "measured start state: J1 = nan is not finite");
}

TEST(ScaraTrajectoryTest, VerifiesThatUnreachableAndOutOfRangePointsAreRejectedNamingThePointNeverClamped) {
  const ScaraLimits limits;
  ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0);
  const JointState start = StartOf(plan, Elbow::kRight);
  plan.pose.row(50) << 0.45, 0.1, 0.1, 0.0;  // too far
  plan.pose.row(60) << 0.02, 0.0, 0.1, 0.0;  // too close for J2's range
  plan.pose.row(70) << -0.3, 0.0, 0.1, 0.0;  // behind J1's range
  plan.pose(80, 2) = 0.25;                   // above Z's stroke
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, start);
  EXPECT_EQ(c.joints.size(), 0);
  const Violation far = OfKind(c.violations, ViolationKind::kUnreachable).at(0);
  EXPECT_EQ(far.index, 50);
  EXPECT_EQ(far.message,
            "point 50 (t = 0.5 s): unreachable: (x, y) = (0.45, 0.1) m is 0.460977 m from the base, beyond the reach "
            "0.4 m");
  const std::vector<Violation> limit = OfKind(c.violations, ViolationKind::kJointLimit);
  ASSERT_EQ(limit.size(), 3u);
  EXPECT_EQ(limit[0].index, 60);
  EXPECT_EQ(limit[0].joint, static_cast<int>(Joint::kJ2));
  EXPECT_TRUE(Contains(limit[0].message, "point 60 (t = 0.6 s): J2 = 174.26")) << limit[0].message;
  EXPECT_EQ(limit[1].index, 70);
  EXPECT_EQ(limit[1].joint, static_cast<int>(Joint::kJ1));
  EXPECT_TRUE(Contains(limit[1].message, "point 70 (t = 0.7 s): J1 = ")) << limit[1].message;
  EXPECT_TRUE(Contains(limit[1].message, "outside [-90, 90] deg on the right elbow branch")) << limit[1].message;
  EXPECT_EQ(limit[2].message, "point 80 (t = 0.8 s): Z = 0.25 m outside [0, 0.21] m on the right elbow branch");
  EXPECT_DOUBLE_EQ(limit[2].value, 0.25);
  EXPECT_DOUBLE_EQ(limit[2].limit, 0.21);
}

TEST(ScaraTrajectoryTest, VerifiesThatAnElbowFlipIsRefusedAtTheStartAndInsideAJointTrajectory) {
  const ScaraLimits limits;
  const ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0);
  // The arm stands on the left branch; the plan is for the right one.
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, StartOf(plan, Elbow::kLeft));
  EXPECT_TRUE(Contains(OfKind(c.violations, ViolationKind::kElbowFlip).at(0).message,
                       "measured start state: J2 = -"))
      << c.violations.front().message;
  EXPECT_TRUE(Contains(OfKind(c.violations, ViolationKind::kElbowFlip).at(0).message,
                       "puts the arm on the left elbow branch, but the trajectory is planned for the right one"));
  EXPECT_FALSE(OfKind(c.violations, ViolationKind::kStartMismatch).empty());

  // A joint trajectory that swaps branches at point 3 with the tool standing still.
  const JointState right = StartOf(plan, Elbow::kRight), left = StartOf(plan, Elbow::kLeft);
  JointTrajectory flip;
  flip.t = Eigen::VectorXd::LinSpaced(6, 0.0, 5.0);
  flip.q.resize(6, 4);
  for (int i = 0; i < 6; ++i) {
    const JointState& q = i < 3 ? right : left;
    flip.q.row(i) << q.j1, q.j2, q.z, q.r;
  }
  const std::vector<Violation> v = CheckJointTrajectory(flip, Elbow::kRight, limits, right);
  const Violation e = OfKind(v, ViolationKind::kElbowFlip).at(0);
  EXPECT_EQ(e.index, 3);
  EXPECT_EQ(e.first_index, 3);
  EXPECT_EQ(e.last_index, 5);
  EXPECT_TRUE(Contains(e.message, "point 3 (t = 3 s): J2 = -")) << e.message;
  EXPECT_TRUE(Contains(e.message, "is on the left elbow branch, the trajectory's is right (an elbow flip) [points 3-5]"))
      << e.message;
  // The arm would sweep through the stretched configuration while the tool should stand still.
  const Violation d = OfKind(v, ViolationKind::kDiscontinuity).at(0);
  EXPECT_EQ(d.index, 3);
  EXPECT_GT(d.value, 0.05);
}

TEST(ScaraTrajectoryTest, VerifiesThatAWristSweepingPastTheInnerCircleIsADiscontinuity) {
  const ScaraLimits limits;
  // Two points 60 mm from the base, 120 deg apart around it: J1 swings 120 deg for a 104 mm chord, and
  // between them the arm's tool stays on the 60 mm circle while the chord passes 30 mm from the base.
  ToolTrajectory plan;
  plan.t = Eigen::Vector2d(0.0, 2.0);
  plan.pose.resize(2, 4);
  // (At 60 mm the right arm's J1 is the point's bearing minus ~81 deg: bearings 20 and 140 deg keep J1 in range.)
  // The tool's yaw follows the bearing, so that R stands still.
  plan.pose.row(0) << 0.06 * std::cos(20 * kDeg), 0.06 * std::sin(20 * kDeg), 0.1, 20 * kDeg;
  plan.pose.row(1) << 0.06 * std::cos(140 * kDeg), 0.06 * std::sin(140 * kDeg), 0.1, 140 * kDeg;
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, StartOf(plan, Elbow::kRight));
  const Violation d = OfKind(c.violations, ViolationKind::kDiscontinuity).at(0);
  EXPECT_EQ(d.index, 1);
  EXPECT_NEAR(d.value, 0.03, 1e-9);
  EXPECT_TRUE(Contains(d.message, "point 1 (t = 2 s): from point 0 the joint motion leaves the planned path by 30 mm "
                                  "(tolerance 5 mm): J1 moves 120 deg and J2 "))
      << d.message;
  EXPECT_TRUE(Contains(d.message, " while the tool moves 103.923 mm"))
      << d.message;
  EXPECT_EQ(c.joints.size(), 0);
}

TEST(ScaraTrajectoryTest, VerifiesThatSpeedAndAccelerationLimitsAreDetectedAtTheWorstPoint) {
  const ScaraLimits limits;
  // 0.43 m in 0.25 s: the peak tool speed is ~3.2 m/s, over the joints' limits.
  const ToolTrajectory fast = MinimumJerkLine(kA, kB, 0.25, 100.0);
  const JointConversion c = ConvertToJoints(fast, Elbow::kRight, limits, StartOf(fast, Elbow::kRight));
  ASSERT_FALSE(c.ok());
  EXPECT_TRUE(c.TimingOnly());
  EXPECT_EQ(c.joints.size(), fast.size()) << "an over-fast plan keeps its joints for ScaleTimeToLimits";
  const std::vector<Violation> speed = OfKind(c.violations, ViolationKind::kSpeedLimit);
  for (const Violation& v : speed) {
    EXPECT_GT(v.value, v.limit);
    EXPECT_GT(v.last_index, v.first_index) << "consecutive points merge into one violation";
    EXPECT_TRUE(Contains(v.message, "speed")) << v.message;
    EXPECT_TRUE(Contains(v.message, "exceeds the limit")) << v.message;
    EXPECT_TRUE(Contains(v.message, "[points ")) << v.message;
  }
  Violation j1;
  for (const Violation& v : speed) {
    if (v.joint == static_cast<int>(Joint::kJ1)) j1 = v;
  }
  EXPECT_EQ(j1.joint, static_cast<int>(Joint::kJ1));
  EXPECT_TRUE(Contains(j1.message, "J1 speed ")) << j1.message;
  EXPECT_TRUE(Contains(j1.message, "exceeds the limit 180 deg/s")) << j1.message;
  // The named point is the worst of its run.
  const double worst = std::abs(c.joints.q(j1.index, 0) - c.joints.q(j1.index - 1, 0)) /
                       (c.joints.t(j1.index) - c.joints.t(j1.index - 1));
  EXPECT_NEAR(j1.value, worst, 1e-9);
  for (Eigen::Index i = 1; i < c.joints.size(); ++i) {
    EXPECT_LE(std::abs(c.joints.q(i, 0) - c.joints.q(i - 1, 0)) / (c.joints.t(i) - c.joints.t(i - 1)),
              worst + 1e-12);
  }
  EXPECT_FALSE(OfKind(c.violations, ViolationKind::kAccelerationLimit).empty());

  // Z only, at a constant 0.4 m/s (under its 0.5 m/s limit) straight from rest: the start and stop need
  // 80 m/s^2.
  ToolTrajectory lift;
  lift.t = Eigen::VectorXd::LinSpaced(11, 0.0, 0.1);
  lift.pose.resize(11, 4);
  for (int i = 0; i < 11; ++i) lift.pose.row(i) << 0.3, 0.0, 0.1 + 0.04 * i / 10.0, 0.0;
  const JointConversion l = ConvertToJoints(lift, Elbow::kRight, limits, StartOf(lift, Elbow::kRight));
  EXPECT_TRUE(l.TimingOnly());
  const std::vector<Violation> acc = OfKind(l.violations, ViolationKind::kAccelerationLimit);
  ASSERT_EQ(acc.size(), 2u);
  EXPECT_EQ(acc[0].index, 0);
  EXPECT_NEAR(acc[0].value, 80.0, 1e-6);
  EXPECT_EQ(acc[0].message, "point 0 (t = 0 s): Z acceleration 80 m/s^2 (from or to rest) exceeds the limit 2 m/s^2");
  EXPECT_EQ(acc[1].index, 10);
  // Without the rest assumption the constant speed needs no acceleration.
  MotionTolerances moving;
  moving.rest_at_ends = false;
  EXPECT_TRUE(ConvertToJoints(lift, Elbow::kRight, limits, StartOf(lift, Elbow::kRight), moving).ok());
}

TEST(ScaraTrajectoryTest, VerifiesThatTheFirstPointMustMatchTheMeasuredState) {
  const ScaraLimits limits;
  const ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0);
  JointState measured = StartOf(plan, Elbow::kRight);
  measured.j1 += 0.4 * kDeg;  // inside the 0.5 deg tolerance
  EXPECT_TRUE(ConvertToJoints(plan, Elbow::kRight, limits, measured).ok());
  measured.j1 += 1.6 * kDeg;
  measured.z += 0.002;
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, measured);
  EXPECT_EQ(c.joints.size(), 0);
  const std::vector<Violation> v = OfKind(c.violations, ViolationKind::kStartMismatch);
  ASSERT_EQ(v.size(), 2u);
  EXPECT_EQ(v[0].index, 0);
  EXPECT_EQ(v[0].joint, static_cast<int>(Joint::kJ1));
  EXPECT_TRUE(Contains(v[0].message, "point 0 (t = 0 s): J1 = ")) << v[0].message;
  EXPECT_TRUE(Contains(v[0].message, "(off by 2 deg, tolerance 0.5 deg)")) << v[0].message;
  EXPECT_TRUE(Contains(v[1].message, "(off by 0.002 m, tolerance 0.001 m)")) << v[1].message;
}

TEST(ScaraTrajectoryTest, VerifiesThatTheNumberOfReportedViolationsIsCapped) {
  const ScaraLimits limits;
  ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0);
  for (Eigen::Index i = 1; i < plan.size(); i += 2) plan.pose(i, 2) = 0.5;  // every other point too high
  MotionTolerances tolerances;
  tolerances.max_violations = 5;
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, StartOf(plan, Elbow::kRight), tolerances);
  ASSERT_EQ(c.violations.size(), 5u);
  EXPECT_TRUE(Contains(c.violations.back().message, "; 95 more violations not shown")) << c.violations.back().message;
}

TEST(ScaraTimeScalingTest, VerifiesThatTheSmallestUniformSlowDownMeetsTheLimits) {
  const ScaraLimits limits;
  const ToolTrajectory fast = MinimumJerkLine(kA, kB, 0.25, 100.0);
  const JointState start = StartOf(fast, Elbow::kRight);
  const JointConversion c = ConvertToJoints(fast, Elbow::kRight, limits, start);
  ASSERT_TRUE(c.TimingOnly());
  for (double fraction : {1.0, 0.8}) {
    const TimeScaling scaled = ScaleTimeToLimits(c.joints, limits, fraction);
    EXPECT_GT(scaled.scale, 1.0);
    EXPECT_NEAR(scaled.trajectory.t(scaled.trajectory.size() - 1), 0.25 * scaled.scale, 1e-12);
    EXPECT_TRUE(testing::MatrixNear(scaled.trajectory.q, c.joints.q, 0.0));
    EXPECT_TRUE(testing::MatrixNear(scaled.trajectory.qd, c.joints.qd / scaled.scale, 1e-12));
    ScaraLimits reduced = limits;
    for (Joint j : {Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR}) {
      reduced.max_velocity[j] *= fraction;
      reduced.max_acceleration[j] *= fraction;
    }
    const std::vector<Violation> after = CheckJointTrajectory(scaled.trajectory, Elbow::kRight, reduced, start);
    EXPECT_TRUE(after.empty()) << after.front().message;
    // The stream resampled from it, whose peaks lie between the plan's knots, meets them too.
    for (double rate : {500.0, 1000.0}) {
      const std::vector<Violation> stream =
          CheckJointTrajectory(ResampleToRate(scaled.trajectory, rate), Elbow::kRight, reduced, start);
      EXPECT_TRUE(stream.empty()) << rate << " Hz: " << stream.front().message;
    }
    EXPECT_EQ(ScaleTimeToLimits(scaled.trajectory, limits, fraction).scale, 1.0);
    // Just enough: a slightly smaller stretch needs slowing again, and 1% less breaks a limit in the stream.
    auto stretched = [&](double k) {
      JointTrajectory out = c.joints;
      out.t *= k;
      out.qd /= k;
      return out;
    };
    EXPECT_GT(ScaleTimeToLimits(stretched(scaled.scale * (1.0 - 1e-6)), limits, fraction).scale, 1.0);
    EXPECT_FALSE(
        CheckJointTrajectory(ResampleToRate(stretched(scaled.scale * 0.99), 1000.0), Elbow::kRight, reduced, start).empty());
  }
  // A plan within the limits is left alone.
  const JointConversion slow = ConvertToJoints(MinimumJerkLine(kA, kB, 2.0, 100.0), Elbow::kRight, limits, start);
  ASSERT_TRUE(slow.ok());
  const TimeScaling same = ScaleTimeToLimits(slow.joints, limits);
  EXPECT_EQ(same.scale, 1.0);
  EXPECT_TRUE(testing::MatrixNear(same.trajectory.t, slow.joints.t, 0.0));
  testing::ExpectThrowNaming([&] { ScaleTimeToLimits(slow.joints, limits, 1.5); }, "fraction");
}

TEST(ScaraResampleTest, VerifiesThatResamplingReproducesTheOriginalPointsAtTheirTimes) {
  const ScaraLimits limits;
  const ToolTrajectory plan = MinimumJerkLine(kA, kB, 2.0, 100.0, 0.3);
  const JointState start = StartOf(plan, Elbow::kRight);
  const JointConversion c = ConvertToJoints(plan, Elbow::kRight, limits, start);
  ASSERT_TRUE(c.ok());
  const JointTrajectory fine = ResampleToRate(c.joints, 500.0);
  ASSERT_EQ(fine.size(), 1001);
  for (Eigen::Index i = 0; i < c.joints.size(); ++i) {
    ASSERT_NEAR(fine.t(5 * i), c.joints.t(i), 1e-12);
    ASSERT_TRUE(testing::MatrixNear(fine.q.row(5 * i), c.joints.q.row(i), 1e-12)) << "point " << i;
    ASSERT_TRUE(testing::MatrixNear(fine.qd.row(5 * i), c.joints.qd.row(i), 1e-9)) << "point " << i;
  }
  // The controller-rate stream of a smooth plan passes the same checks.
  const std::vector<Violation> v = CheckJointTrajectory(fine, Elbow::kRight, limits, start);
  EXPECT_TRUE(v.empty()) << v.front().message;

  // The Cartesian plan, likewise.
  const ToolTrajectory fine_plan = ResampleToRate(plan, 500.0);
  ASSERT_EQ(fine_plan.size(), 1001);
  for (Eigen::Index i = 0; i < plan.size(); ++i) {
    ASSERT_TRUE(testing::MatrixNear(fine_plan.pose.row(5 * i), plan.pose.row(i), 1e-12)) << "point " << i;
  }
}

TEST(ScaraResampleTest, VerifiesThatHermiteInterpolationIsExactForACubicAndEndsOnTheLastPoint) {
  // q(t) = t^3 - t on knots that are not on the grid, with exact knot velocities: the cubic is reproduced.
  JointTrajectory cubic;
  cubic.t = Eigen::Vector4d(0.0, 0.013, 0.021, 0.0305);
  cubic.q.resize(4, 4);
  cubic.qd.resize(4, 4);
  for (int i = 0; i < 4; ++i) {
    const double t = cubic.t(i);
    cubic.q.row(i).setConstant(t * t * t - t);
    cubic.qd.row(i).setConstant(3 * t * t - 1);
  }
  const JointTrajectory fine = ResampleToRate(cubic, 500.0);
  // Grid 0, 2, ..., 30 ms, then one more sample at 32 ms carrying the last point.
  ASSERT_EQ(fine.size(), 17);
  for (Eigen::Index k = 0; k + 1 < fine.size(); ++k) {
    const double t = fine.t(k);
    EXPECT_NEAR(fine.t(k), 0.002 * k, 1e-15);
    EXPECT_NEAR(fine.q(k, 2), t * t * t - t, 1e-15);
    EXPECT_NEAR(fine.qd(k, 2), 3 * t * t - 1, 1e-12);
  }
  EXPECT_NEAR(fine.t(16), 0.032, 1e-15);
  EXPECT_TRUE(testing::MatrixNear(fine.q.row(16), cubic.q.row(3), 0.0));

  JointTrajectory no_velocity = cubic;
  no_velocity.qd.resize(0, 4);
  testing::ExpectThrowNaming([&] { ResampleToRate(no_velocity, 500.0); }, "knot velocities");
  testing::ExpectThrowNaming([&] { ResampleToRate(cubic, 0.0); }, "rate");
}

TEST(ScaraResampleTest, VerifiesThatKnotVelocitiesAreExactForAQuadraticOnUnevenTimes) {
  const Eigen::VectorXd t = (Eigen::VectorXd(5) << 0.0, 0.1, 0.25, 0.3, 0.5).finished();
  const Eigen::MatrixXd q = t.array().square().matrix();
  const Eigen::MatrixXd m = KnotVelocities(t, q, /*rest_at_ends=*/false);
  for (int i = 1; i < 4; ++i) EXPECT_NEAR(m(i, 0), 2 * t(i), 1e-12);
  const Eigen::MatrixXd rest = KnotVelocities(t, q, /*rest_at_ends=*/true);
  EXPECT_EQ(rest(0, 0), 0.0);
  EXPECT_EQ(rest(4, 0), 0.0);
}

}  // namespace
}  // namespace skill::learning
