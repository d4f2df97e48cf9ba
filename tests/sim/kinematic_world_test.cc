#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "sim/cell.h"
#include "sim/cell_world.h"
#include "tests/test_util.h"

namespace skill::sim {
namespace {

using learning::Elbow;
using learning::JointState;
using learning::ToolPose;
using ::skill::testing::ExpectThrowNaming;

constexpr double kDt = 0.002;

// The joints that put the tool at `pose` (the right elbow, J2 >= 0, reaches the nominal pegs and holes).
JointState At(double x, double y, double z, double yaw) {
  const learning::IkSolution ik = learning::InverseKinematics(ToolPose{x, y, z, yaw}, Elbow::kRight, {});
  EXPECT_TRUE(ik.ok()) << ik.reason;
  return ik.joints;
}

// Steps the world `seconds` with the arm at `joints`.
void Hold(CellWorld& world, const JointState& joints, bool close, double seconds) {
  for (int i = 0; i < static_cast<int>(std::lround(seconds / kDt)); ++i) world.Step(joints, {}, close, kDt);
}

class KinematicWorldTest : public ::testing::Test {
 protected:
  void SetUp() override {
    world_ = MakeKinematicWorld();
    scene_ = NominalScene();
    world_->Load(scene_, JointState{0.0, 0.0, 0.15, 0.0});
  }
  // Puts the tool over peg `peg`'s top centre (offset by dx, dy, dz and dyaw), closes the gripper and waits.
  void GraspPeg(int peg, double dx = 0, double dy = 0, double dz = 0, double dyaw = 0) {
    const Eigen::Vector3d top = PegTopCentre(scene_, peg);
    const double yaw = PegYaw(scene_, peg) + dyaw;
    Hold(*world_, At(top.x() + dx, top.y() + dy, top.z() + 0.05, yaw), false, 0.01);
    at_ = At(top.x() + dx, top.y() + dy, top.z() + dz, yaw);
    Hold(*world_, at_, false, 0.01);
    Hold(*world_, at_, true, 0.6);
  }
  std::unique_ptr<CellWorld> world_;
  CellScene scene_;
  JointState at_;
};

TEST(GripperParamsTest, VerifiesThatInvalidValuesAreRefusedByName) {
  EXPECT_NO_THROW(GripperParams{}.CheckInvariants());
  GripperParams p;
  p.speed_m_per_s = 0.0;
  ExpectThrowNaming([&] { p.CheckInvariants(); }, "speed_m_per_s");
  p = {};
  p.closed_width_m = 0.08;
  ExpectThrowNaming([&] { p.CheckInvariants(); }, "open_width_m");
  p = {};
  p.dead_time_s = std::nan("");
  ExpectThrowNaming([&] { p.CheckInvariants(); }, "dead_time_s");
  p = {};
  p.grasp_tolerance_m = -0.001;
  ExpectThrowNaming([&] { p.CheckInvariants(); }, "grasp_tolerance_m");
  ExpectThrowNaming([&] { MakeKinematicWorld({}, p); }, "grasp_tolerance_m");
}

TEST_F(KinematicWorldTest, VerifiesThatTheArmIsWhereItIsCommanded) {
  EXPECT_STREQ(world_->mode(), "kinematic");
  const JointState q{0.3, 0.7, 0.12, -0.4};
  const JointState qd{0.1, 0.2, 0.0, 0.3};
  world_->Step(q, qd, false, kDt);
  EXPECT_EQ(world_->measured_position().j2, 0.7);
  EXPECT_EQ(world_->measured_position().r, -0.4);
  EXPECT_EQ(world_->measured_velocity().r, 0.3);
  EXPECT_NEAR(world_->time(), kDt, 1e-15);
  EXPECT_EQ(world_->collisions(), 0u);
}

TEST_F(KinematicWorldTest, VerifiesTheServoDelayAndSpeed) {
  const GripperParams g;
  EXPECT_DOUBLE_EQ(world_->gripper_opening(), g.open_width_m);
  EXPECT_TRUE(world_->gripper_settled());
  const JointState home{0.0, 0.0, 0.15, 0.0};
  Hold(*world_, home, true, 0.036);  // inside the 40 ms dead time
  EXPECT_DOUBLE_EQ(world_->gripper_opening(), g.open_width_m);
  EXPECT_FALSE(world_->gripper_settled());
  Hold(*world_, home, true, 0.104);  // 0.1 s of motion at 0.15 m/s
  EXPECT_NEAR(world_->gripper_opening(), g.open_width_m - 0.015, 1e-9);
  Hold(*world_, home, true, 0.5);
  EXPECT_DOUBLE_EQ(world_->gripper_opening(), g.closed_width_m);
  EXPECT_TRUE(world_->gripper_settled());
  EXPECT_FALSE(world_->gripper_holding());  // closed on nothing
}

TEST_F(KinematicWorldTest, VerifiesThatAnAlignedCloseGraspsThePegAndCarriesIt) {
  const Eigen::Vector3d top = PegTopCentre(scene_, 1);
  const double yaw = PegYaw(scene_, 1) + 0.08;
  GraspPeg(1, 0.003, -0.002, 0.003, 0.08);  // within 4 mm and 0.1 rad
  EXPECT_TRUE(world_->gripper_holding());
  EXPECT_TRUE(world_->gripper_settled());
  EXPECT_NEAR(world_->gripper_opening(), 0.05 * (std::cos(0.08) + std::sin(0.08)), 1e-9);
  EXPECT_TRUE(world_->pegs()[1].held);
  EXPECT_EQ(world_->collisions(), 0u) << world_->last_collision();
  // The fingers pushed the peg to their middle: no offset along the tool's x, the one across it kept.
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double across = -s * (-0.003) + c * 0.002;  // the peg relative to the tool, along the tool's y
  const Eigen::Vector3d grasped = world_->pegs()[1].top_centre;
  const Eigen::Vector2d rel = grasped.head<2>() - Eigen::Vector2d(top.x() + 0.003, top.y() - 0.002);
  EXPECT_NEAR(c * rel.x() + s * rel.y(), 0.0, 1e-9);
  EXPECT_NEAR(-s * rel.x() + c * rel.y(), across, 1e-9);
  // Lift by 0.1 m and turn the tool by 0.5 rad: the peg keeps its pose relative to the tool.
  const JointState lifted = At(top.x() + 0.003, top.y() - 0.002, top.z() + 0.103, yaw + 0.5);
  Hold(*world_, lifted, true, 0.01);
  const PegStatus p = world_->pegs()[1];
  const double c2 = std::cos(yaw + 0.5), s2 = std::sin(yaw + 0.5);
  EXPECT_NEAR(p.top_centre.x(), top.x() + 0.003 - s2 * across, 1e-9);
  EXPECT_NEAR(p.top_centre.y(), top.y() - 0.002 + c2 * across, 1e-9);
  EXPECT_NEAR(p.top_centre.z(), top.z() + 0.1, 1e-9);
  EXPECT_NEAR(p.yaw, PegYaw(scene_, 1) + 0.5, 1e-9);
  const CellScene seen = world_->scene();
  EXPECT_EQ(seen.pegs[1].placement, PegPlacement::kHeld);
  EXPECT_NEAR(seen.pegs[1].top_z, top.z() + 0.1, 1e-9);
  EXPECT_EQ(seen.pegs[0].placement, PegPlacement::kOnTable);
  EXPECT_NO_THROW(seen.CheckInvariants());
}

TEST_F(KinematicWorldTest, VerifiesThatACloseOutsideTheTolerancesGraspsNothing) {
  // Yaw 0.2 rad off, or 6 mm too high: no grasp, and the closing fingers run into the peg's body.
  GraspPeg(2, 0.0, 0.0, 0.0, 0.2);
  EXPECT_FALSE(world_->gripper_holding());
  EXPECT_FALSE(world_->pegs()[2].held);
  EXPECT_DOUBLE_EQ(world_->gripper_opening(), GripperParams{}.closed_width_m);
  EXPECT_EQ(world_->collisions(), 1u);
  SetUp();
  GraspPeg(2, 0.0, 0.0, 0.006);
  EXPECT_FALSE(world_->gripper_holding());
  EXPECT_EQ(world_->collisions(), 1u);
  // 30 mm above the top the fingers close over nothing.
  SetUp();
  GraspPeg(2, 0.0, 0.0, 0.03);
  EXPECT_FALSE(world_->gripper_holding());
  EXPECT_EQ(world_->collisions(), 0u) << world_->last_collision();
}

TEST_F(KinematicWorldTest, VerifiesThatAFingerClosingIntoAMissedPegIsACollision) {
  // 6 mm off across the fingers' closing direction: no grasp, and the fingers close into the peg's body.
  const double yaw = PegYaw(scene_, 3);
  GraspPeg(3, -0.006 * std::sin(yaw), 0.006 * std::cos(yaw));
  EXPECT_FALSE(world_->gripper_holding());
  EXPECT_EQ(world_->collisions(), 1u);
  EXPECT_NE(world_->last_collision().find("finger hit peg 3 (red)"), std::string::npos) << world_->last_collision();
}

TEST_F(KinematicWorldTest, VerifiesThatAReleaseOverTheHoleSeatsThePeg) {
  GraspPeg(0);
  ASSERT_TRUE(world_->gripper_holding());
  const Eigen::Vector3d hole = HoleCentre(scene_, 0);
  const double yaw = scene_.base.yaw + 3.14159265358979 / 2;  // a quarter turn fits the square too
  Hold(*world_, At(hole.x(), hole.y(), hole.z() + 0.05, yaw), true, 0.01);
  // Off by 0.9 mm along the base's x: inside clearance / 2.
  const JointState seated = At(hole.x() + 0.0009, hole.y(), hole.z(), yaw);
  Hold(*world_, seated, true, 0.01);
  EXPECT_EQ(world_->collisions(), 0u) << world_->last_collision();
  Hold(*world_, seated, false, 0.3);
  const PegStatus p = world_->pegs()[0];
  EXPECT_EQ(p.in_hole, 0);
  EXPECT_FALSE(p.held);
  EXPECT_TRUE((p.top_centre - hole).norm() < 1e-12);
  EXPECT_EQ(world_->scene().pegs[0].placement, PegPlacement::kInHole);
  EXPECT_EQ(world_->scene().pegs[0].hole, 0);
  EXPECT_FALSE(world_->gripper_holding());
  // Withdrawing upwards is free.
  Hold(*world_, At(hole.x(), hole.y(), 0.15, yaw), false, 0.01);
  EXPECT_EQ(world_->collisions(), 0u) << world_->last_collision();
}

TEST_F(KinematicWorldTest, VerifiesThatAMisalignedPegIsPutDownOnTheBaseOrHitsIt) {
  GraspPeg(1);
  const Eigen::Vector3d hole = HoleCentre(scene_, 1);
  // 1.5 mm off (over clearance / 2), released 3 cm above the seat: it lands on the base top, not seated.
  const JointState above = At(hole.x() + 0.0015, hole.y(), hole.z() + 0.03, scene_.base.yaw);
  Hold(*world_, above, true, 0.01);
  EXPECT_EQ(world_->collisions(), 0u) << world_->last_collision();
  Hold(*world_, above, false, 0.3);
  PegStatus p = world_->pegs()[1];
  EXPECT_EQ(p.in_hole, -1);
  EXPECT_NEAR(p.top_centre.z(), scene_.geometry.base_top_z() + scene_.geometry.peg_height_m, 1e-12);
  EXPECT_EQ(world_->scene().pegs[1].placement, PegPlacement::kHeld);  // lifted above the table
  // The same offset pushed down into the hole: the peg's bottom hits the base top.
  SetUp();
  GraspPeg(1);
  Hold(*world_, At(hole.x() + 0.0015, hole.y(), hole.z(), scene_.base.yaw), true, 0.01);
  EXPECT_EQ(world_->collisions(), 1u);
  EXPECT_NE(world_->last_collision().find("held peg 1 hit the base"), std::string::npos) << world_->last_collision();
  // Turned by 3 deg the square no longer fits a 2 mm clearance (50 (cos + sin) = 52.5 mm > 52 mm).
  SetUp();
  GraspPeg(1);
  Hold(*world_, At(hole.x(), hole.y(), hole.z(), scene_.base.yaw + 0.0524), true, 0.01);
  EXPECT_EQ(world_->collisions(), 1u);
}

TEST_F(KinematicWorldTest, VerifiesThatAPegReleasedOverTheTableStandsWhereItIs) {
  GraspPeg(2);
  const Eigen::Vector3d top = PegTopCentre(scene_, 2);
  const JointState moved = At(top.x() + 0.02, top.y() - 0.05, top.z() + 0.01, PegYaw(scene_, 2));
  Hold(*world_, moved, true, 0.01);
  Hold(*world_, moved, false, 0.3);
  const PegStatus p = world_->pegs()[2];
  EXPECT_NEAR(p.top_centre.x(), top.x() + 0.02, 1e-9);
  EXPECT_NEAR(p.top_centre.y(), top.y() - 0.05, 1e-9);
  EXPECT_NEAR(p.top_centre.z(), scene_.geometry.table_peg_top_z(), 1e-12);
  EXPECT_EQ(world_->scene().pegs[2].placement, PegPlacement::kOnTable);
}

TEST_F(KinematicWorldTest, VerifiesThatEachContactCountsOnce) {
  const JointState clear = At(0.38, 0.0, 0.10, 0.0);
  const JointState low = At(0.38, 0.0, 0.015, 0.0);  // finger tips 7 mm into the table
  Hold(*world_, clear, false, 0.01);
  Hold(*world_, low, false, 0.1);
  EXPECT_EQ(world_->collisions(), 1u);
  EXPECT_NE(world_->last_collision().find("finger hit the table"), std::string::npos) << world_->last_collision();
  Hold(*world_, clear, false, 0.01);
  Hold(*world_, low, false, 0.01);
  EXPECT_EQ(world_->collisions(), 2u);
  // Onto the base top outside the holes.
  const Eigen::Vector3d hole = HoleCentre(scene_, 2);
  const Eigen::Vector3d between = 0.5 * (HoleCentre(scene_, 1) + hole);
  Hold(*world_, At(between.x(), between.y(), 0.10, 0.3), false, 0.01);
  Hold(*world_, At(between.x(), between.y(), 0.045, 0.3), false, 0.01);
  EXPECT_EQ(world_->collisions(), 3u);
  EXPECT_NE(world_->last_collision().find("the base"), std::string::npos) << world_->last_collision();
}

TEST_F(KinematicWorldTest, VerifiesThatLoadRefusesAnInvalidStart) {
  CellScene held = scene_;
  held.pegs[0] = PegHeld({0.3, 0.0, 0.0}, 0.1);
  ExpectThrowNaming([&] { world_->Load(held, JointState{0.0, 0.0, 0.15, 0.0}); }, "peg 0 (blue)");
  ExpectThrowNaming([&] { world_->Load(scene_, JointState{0.0, 0.0, 0.01, 0.0}); }, "inside an object");
  // A refused Load leaves the world as it was.
  EXPECT_EQ(world_->pegs()[0].top_centre, PegTopCentre(scene_, 0));
  CellScene seated = scene_;
  seated.pegs[2] = PegInHole(2);
  world_->Load(seated, JointState{0.0, 0.0, 0.15, 0.0});
  EXPECT_EQ(world_->pegs()[2].in_hole, 2);
  EXPECT_EQ(world_->scene().pegs[2].placement, PegPlacement::kInHole);
}

}  // namespace
}  // namespace skill::sim
