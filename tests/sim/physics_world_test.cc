#include "sim/physics/physics_world.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/angles.h"
#include "robot/scara.h"
#include "sim/cell.h"
#include "tests/test_util.h"

namespace skill::sim {
namespace {

using learning::Elbow;
using learning::JointState;
using learning::ScaraLimits;
using learning::ToolPose;
using ::skill::testing::ExpectThrowNaming;

using skill::core::kPi;
constexpr double kDeg = kPi / 180.0;
constexpr double kControlPeriod = 0.002;  // 500 Hz, as the controller steps the world
constexpr double kApproachZ = 0.12;
// How far a carried peg may creep along the pads over a transport at the arm's full joint speeds: up to 0.36 mm
// over these scripts with the default stiff contacts (PhysicsParams::contact_time_constant_s; ~1.5-2 mm with
// the softer 0.004 s contacts of before, as much as the 2 mm clearance). Half the clearance would be the bar
// for a place that aligns the tool, not the peg, within the clearance.
constexpr double kMaxSlip = 0.0005;
// The transport runs at the joints' full speed and acceleration limits.
constexpr double kTransportSlowdown = 1.0;

double MinimumJerk(double s) { return s * s * s * (10.0 + s * (-15.0 + 6.0 * s)); }
double MinimumJerkRate(double s) { return 30.0 * s * s * (1.0 - s) * (1.0 - s); }

JointState Lerp(const JointState& a, const JointState& b, double f) {
  return JointState{a.j1 + f * (b.j1 - a.j1), a.j2 + f * (b.j2 - a.j2), a.z + f * (b.z - a.z), a.r + f * (b.r - a.r)};
}

double ToolDistance(const JointState& a, const JointState& b, const ScaraLimits& limits) {
  const ToolPose pa = learning::ForwardKinematics(a, limits), pb = learning::ForwardKinematics(b, limits);
  return std::sqrt((pa.x - pb.x) * (pa.x - pb.x) + (pa.y - pb.y) * (pa.y - pb.y) + (pa.z - pb.z) * (pa.z - pb.z));
}

// Streams joint motions to a world at 500 Hz, as a controller would: minimum-jerk moves in joint space with
// their velocities, holds, and the gripper command. `observe` runs after every control period.
class Streamer {
 public:
  Streamer(CellWorld* world, const JointState& start) : world_(world), q_(start) {}

  std::function<void()> observe = [] {};

  void MoveTo(const JointState& target, double duration_s) {
    const JointState from = q_;
    const int steps = static_cast<int>(std::lround(duration_s / kControlPeriod));
    for (int k = 1; k <= steps; ++k) {
      const double s = static_cast<double>(k) / steps;
      const JointState q = Lerp(from, target, MinimumJerk(s));
      const double rate = MinimumJerkRate(s) / duration_s;
      const JointState v{rate * (target.j1 - from.j1), rate * (target.j2 - from.j2), rate * (target.z - from.z),
                         rate * (target.r - from.r)};
      world_->Step(q, v, close_, kControlPeriod);
      observe();
    }
    q_ = target;
  }

  void Hold(double duration_s) {
    const int steps = static_cast<int>(std::lround(duration_s / kControlPeriod));
    for (int k = 0; k < steps; ++k) {
      world_->Step(q_, JointState{}, close_, kControlPeriod);
      observe();
    }
  }

  // Commands the gripper and holds until it has settled (or `timeout_s`); returns whether it settled.
  bool SetGripper(bool close, double timeout_s = 1.5) {
    close_ = close;
    for (double t = 0.0; t < timeout_s; t += kControlPeriod) {
      world_->Step(q_, JointState{}, close_, kControlPeriod);
      observe();
      if (t > 0.05 && world_->gripper_settled()) return true;
    }
    return false;
  }

  const JointState& commanded() const { return q_; }

 private:
  CellWorld* world_;
  JointState q_;
  bool close_ = false;
};

// Inverse kinematics on one elbow branch, R kept near `r_near`; fails the test if unreachable.
JointState Ik(double x, double y, double z, double yaw, Elbow elbow, const ScaraLimits& limits, double r_near) {
  const learning::IkSolution ik = learning::InverseKinematics(ToolPose{x, y, z, yaw}, elbow, limits, r_near);
  EXPECT_TRUE(ik.ok()) << "IK of (" << x << ", " << y << ", " << z << ", " << yaw << "): " << ik.reason;
  return ik.joints;
}

// Of the yaws `yaw` + k 90 deg (a square is the same every quarter turn), the one whose R lies nearest `r_near`
// at the tool point (x, y) and that also reaches `also` (when given) within R's range.
double NearestSquareYaw(double x, double y, double yaw, Elbow elbow, const ScaraLimits& limits, double r_near,
                        const Eigen::Vector2d* also = nullptr) {
  double best = yaw, best_cost = 1e9;
  for (int k = -4; k <= 4; ++k) {
    const double candidate = yaw + k * kPi / 2.0;
    const learning::IkSolution ik = learning::InverseKinematics(ToolPose{x, y, 0.1, candidate}, elbow, limits, r_near);
    if (!ik.ok()) continue;
    if (also != nullptr &&
        !learning::InverseKinematics(ToolPose{also->x(), also->y(), 0.1, candidate}, elbow, limits, ik.joints.r).ok()) {
      continue;
    }
    const double cost = std::abs(ik.joints.r - r_near);
    if (cost < best_cost) best = candidate, best_cost = cost;
  }
  return best;
}

// The elbow branch that reaches operation `op`'s pick and place points at the approach height (right if both
// do): one branch for the whole pick and place, as a controller's motion has.
Elbow ElbowFor(const CellScene& scene, const Operation& op, const ScaraLimits& limits) {
  for (Elbow elbow : {Elbow::kRight, Elbow::kLeft}) {
    bool ok = true;
    for (const Eigen::Vector3d& p : {PegTopCentre(scene, op.peg), HoleCentre(scene, op.hole)}) {
      ok = ok && learning::InverseKinematics(ToolPose{p.x(), p.y(), kApproachZ, 0.0}, elbow, limits).ok();
    }
    if (ok) return elbow;
  }
  ADD_FAILURE() << "no elbow branch reaches peg " << op.peg << " and hole " << op.hole;
  return Elbow::kRight;
}

// The shortest duration of a minimum-jerk joint move from `a` to `b` within the arm's speed and acceleration
// limits (its peaks: 1.875 |dq| / T and 5.77 |dq| / T^2): the fastest move a controller would accept.
double FastestDuration(const JointState& a, const JointState& b, const ScaraLimits& limits) {
  double t = 0.1;
  for (learning::Joint j : {learning::Joint::kJ1, learning::Joint::kJ2, learning::Joint::kZ, learning::Joint::kR}) {
    const double dq = std::abs(b[j] - a[j]);
    t = std::max({t, 1.875 * dq / limits.max_velocity[j], std::sqrt(5.7735 * dq / limits.max_acceleration[j])});
  }
  return t;
}

// What one scripted pick and place observed.
struct PickPlaceResult {
  bool grasp_settled = false;
  bool holding_after_grasp = false;
  int transport_steps = 0;  // control periods over the move from above the peg to above the hole
  int transport_steps_held = 0;
  int descent_steps = 0;  // ... down into the hole
  int descent_steps_held = 0;
  double max_slip_m = 0.0;  // the peg's top against the tool point during the transport, beyond its grasp offset
  int in_hole = -2;
  bool released_open = false;
};

// The brief's script: above the peg (z 0.12), down to its top centre at the peg's yaw, close until settled,
// lift, over the hole (its centre from sim/cell.h, plus `place_offset` in the base's frame), turn to the base's
// yaw, down to the seated height, open, retreat up. Joint-space minimum-jerk moves; the transport and the turn
// as fast as the joint speed and acceleration limits allow (J1 at 180 deg/s: ~1 m/s at the tool).
PickPlaceResult PickAndPlace(CellWorld* world, Streamer* arm, const CellScene& scene, int peg, int hole, Elbow elbow,
                             const ScaraLimits& limits, const Eigen::Vector2d& place_offset = Eigen::Vector2d::Zero()) {
  PickPlaceResult result;
  const Eigen::Vector3d pick = PegTopCentre(scene, peg);
  const Eigen::Vector3d hole_centre = HoleCentre(scene, hole);
  const double c = std::cos(scene.base.yaw), s = std::sin(scene.base.yaw);
  const Eigen::Vector2d place = hole_centre.head<2>() +
                                Eigen::Vector2d(c * place_offset.x() - s * place_offset.y(),
                                                s * place_offset.x() + c * place_offset.y());
  const double r_now = arm->commanded().r;
  const double pick_yaw = NearestSquareYaw(pick.x(), pick.y(), PegYaw(scene, peg), elbow, limits, r_now, &place);
  const JointState above_peg = Ik(pick.x(), pick.y(), kApproachZ, pick_yaw, elbow, limits, r_now);
  const JointState at_peg = Ik(pick.x(), pick.y(), pick.z(), pick_yaw, elbow, limits, above_peg.r);

  // Carried at the pick's yaw, then turned over the hole: a carried peg creeps outwards along the pads when
  // the tool turns during a fast swing of J1 (~0.5 mm per rad turned at full speed), not when it keeps its yaw.
  const JointState over_hole = Ik(place.x(), place.y(), kApproachZ, pick_yaw, elbow, limits, at_peg.r);
  const double place_yaw = NearestSquareYaw(place.x(), place.y(), scene.base.yaw, elbow, limits, over_hole.r);
  const JointState above_hole = Ik(place.x(), place.y(), kApproachZ, place_yaw, elbow, limits, over_hole.r);
  const JointState at_hole = Ik(place.x(), place.y(), hole_centre.z(), place_yaw, elbow, limits, above_hole.r);

  arm->MoveTo(above_peg, 0.8);
  arm->MoveTo(at_peg, 0.6);
  result.grasp_settled = arm->SetGripper(true);
  result.holding_after_grasp = world->gripper_holding();
  arm->MoveTo(above_peg, 0.5);

  // The peg's offset from the tool point when lifted is its grasp; the transport must keep it.
  const auto offset = [&] {  // in the tool's frame
    const Eigen::Vector3d top = world->pegs()[peg].top_centre;
    const ToolPose tool = learning::ForwardKinematics(world->measured_position(), limits);
    const double c = std::cos(tool.yaw), s = std::sin(tool.yaw);
    const double dx = top.x() - tool.x, dy = top.y() - tool.y;
    return Eigen::Vector3d(c * dx + s * dy, -s * dx + c * dy, top.z() - tool.z);
  };
  const Eigen::Vector3d grasp = offset();
  arm->observe = [&] {
    ++result.transport_steps;
    if (world->pegs()[peg].held) ++result.transport_steps_held;
    result.max_slip_m = std::max(result.max_slip_m, (offset() - grasp).norm());
  };
  arm->MoveTo(over_hole, kTransportSlowdown * FastestDuration(above_peg, over_hole, limits));
  arm->MoveTo(above_hole, FastestDuration(over_hole, above_hole, limits));
  arm->observe = [&] {
    ++result.descent_steps;
    if (world->pegs()[peg].held) ++result.descent_steps_held;
  };
  arm->MoveTo(at_hole, 0.6);
  arm->observe = [] {};
  result.released_open = arm->SetGripper(false);
  arm->MoveTo(above_hole, 0.5);
  arm->Hold(0.3);
  result.in_hole = world->pegs()[peg].in_hole;
  return result;
}

// A start pose over the middle of the cell, clear of everything.
JointState Home(Elbow elbow, const ScaraLimits& limits) { return Ik(0.28, 0.0, 0.15, 0.0, elbow, limits, 0.0); }

TEST(PhysicsWorld, LoadsTheNominalAndEveryExperimentSceneAsGiven) {
  // Verifies that the model builds for every scene, the pegs start where the scene puts them, and stay there.
  const ScaraLimits limits;
  auto world = MakePhysicsWorld(limits);
  EXPECT_STREQ(world->mode(), "physics");
  std::vector<CellScene> scenes{NominalScene()};
  for (int e = 1; e <= 6; ++e) scenes.push_back(ExperimentScene(e, 1));
  for (std::size_t i = 0; i < scenes.size(); ++i) {
    SCOPED_TRACE("scene " + std::to_string(i) + " (0: nominal, else the experiment)");
    const CellScene& scene = scenes[i];
    const JointState home = Home(Elbow::kRight, limits);
    world->Load(scene, home);
    EXPECT_EQ(world->time(), 0.0);
    Streamer arm(world.get(), home);
    arm.Hold(0.2);
    const std::vector<PegStatus> pegs = world->pegs();
    ASSERT_EQ(pegs.size(), static_cast<std::size_t>(kPegCount));
    for (int p = 0; p < kPegCount; ++p) {
      const Eigen::Vector3d expected = PegTopCentre(scene, p);
      EXPECT_LT((pegs[p].top_centre - expected).norm(), 0.0005) << "peg " << p;
      EXPECT_NEAR(WrapAngle(pegs[p].yaw - PegYaw(scene, p)), 0.0, 0.002) << "peg " << p;
      EXPECT_EQ(pegs[p].in_hole, -1) << "peg " << p;
      EXPECT_FALSE(pegs[p].held) << "peg " << p;
    }
    EXPECT_NEAR(world->time(), 0.2, 1e-9);
    EXPECT_EQ(world->collisions(), 0u) << world->last_collision();
    EXPECT_NEAR(world->gripper_opening(), GripperParams{}.open_width_m, 0.0005);
    EXPECT_TRUE(world->gripper_settled());
    EXPECT_FALSE(world->gripper_holding());
    const CellScene seen = world->scene();
    for (int p = 0; p < kPegCount; ++p) EXPECT_EQ(seen.pegs[p].placement, PegPlacement::kOnTable) << "peg " << p;
  }
}

TEST(PhysicsWorld, SeatedPegsLoadInTheirHoles) {
  // Verifies that a scene with pegs in holes loads them seated, judged and seen so.
  CellScene scene = NominalScene();
  scene.pegs[1] = PegInHole(1);
  scene.pegs[3] = PegInHole(2);
  const ScaraLimits limits;
  auto world = MakePhysicsWorld(limits);
  world->Load(scene, Home(Elbow::kRight, limits));
  Streamer(world.get(), Home(Elbow::kRight, limits)).Hold(0.3);
  const std::vector<PegStatus> pegs = world->pegs();
  EXPECT_EQ(pegs[0].in_hole, -1);
  EXPECT_EQ(pegs[1].in_hole, 1);
  EXPECT_EQ(pegs[2].in_hole, -1);
  EXPECT_EQ(pegs[3].in_hole, 2);
  EXPECT_LT((pegs[3].top_centre - HoleCentre(scene, 2)).norm(), 0.001);
  const CellScene seen = world->scene();
  EXPECT_EQ(seen.pegs[1].placement, PegPlacement::kInHole);
  EXPECT_EQ(seen.pegs[1].hole, 1);
  EXPECT_EQ(seen.pegs[3].hole, 2);
  EXPECT_NO_THROW(seen.CheckInvariants());
}

TEST(PhysicsWorld, RefusesWhatItCannotLoad) {
  // Verifies that Load, Step and the parameters reject what they must, naming the culprit.
  const ScaraLimits limits;
  auto world = MakePhysicsWorld(limits);
  CellScene held = NominalScene();
  held.pegs[2] = PegHeld(PlanarPose{0.3, 0.0, 0.0}, 0.1);
  ExpectThrowNaming([&] { world->Load(held, Home(Elbow::kRight, limits)); }, "peg 2 (green) is held");
  JointState beyond = Home(Elbow::kRight, limits);
  beyond.z = 0.3;
  ExpectThrowNaming([&] { world->Load(NominalScene(), beyond); }, "start joint Z = 0.3");
  // The fingers reach below the table at Z = 0.01 m.
  JointState low = Home(Elbow::kRight, limits);
  low.z = 0.01;
  ExpectThrowNaming([&] { world->Load(NominalScene(), low); }, "touches the table");
  // Straight down into peg 0.
  const Eigen::Vector3d top = PegTopCentre(NominalScene(), 0);
  ExpectThrowNaming([&] { world->Load(NominalScene(), Ik(top.x(), top.y(), 0.04, 0.1, Elbow::kRight, limits, 0)); },
                    "touches peg 0 (blue)");
  // After a refused Load the world is still the one loaded before.
  world->Load(NominalScene(), Home(Elbow::kRight, limits));
  ExpectThrowNaming([&] { world->Step(Home(Elbow::kRight, limits), JointState{}, false, 0.0); }, "dt must be");
  JointState nan = Home(Elbow::kRight, limits);
  nan.r = std::nan("");
  ExpectThrowNaming([&] { world->Step(nan, JointState{}, false, kControlPeriod); }, "commanded R");
  PhysicsParams params;
  params.contact_time_constant_s = 0.0009;  // below 2 steps of 0.5 ms
  ExpectThrowNaming([&] { MakePhysicsWorld(limits, {}, params); }, "contact_time_constant_s");
  params = PhysicsParams{};
  params.grip_force_n = -1.0;
  ExpectThrowNaming([&] { MakePhysicsWorld(limits, {}, params); }, "grip_force_n");
}

TEST(PhysicsWorld, TracksAMinimumJerkMoveInEveryJointWithinAMillimetre) {
  // Verifies the PD loops with velocity feed-forward: a 1 s minimum-jerk move of every joint at once is
  // followed within 1 mm at the tool point (and 0.2 deg in R), and ends within 0.05 mm.
  const ScaraLimits limits;
  auto world = MakePhysicsWorld(limits);
  const JointState start{0.6, 1.2, 0.16, -0.5};
  const JointState goal{-0.3, 1.9, 0.09, 1.2};
  world->Load(NominalScene(), start);
  Streamer arm(world.get(), start);
  double worst_tool = 0.0, worst_r = 0.0;
  JointState streamed = start;
  arm.observe = [&] {
    worst_tool = std::max(worst_tool, ToolDistance(world->measured_position(), streamed, limits));
    worst_r = std::max(worst_r, std::abs(world->measured_position().r - streamed.r));
  };
  const int steps = 500;
  for (int k = 1; k <= steps; ++k) {
    const double s = static_cast<double>(k) / steps;
    streamed = Lerp(start, goal, MinimumJerk(s));
    const double rate = MinimumJerkRate(s) / 1.0;
    world->Step(streamed,
                JointState{rate * (goal.j1 - start.j1), rate * (goal.j2 - start.j2), rate * (goal.z - start.z),
                           rate * (goal.r - start.r)},
                false, kControlPeriod);
    arm.observe();
  }
  EXPECT_LT(worst_tool, 0.001);
  EXPECT_LT(worst_r, 0.2 * kDeg);
  for (int k = 0; k < 100; ++k) world->Step(goal, JointState{}, false, kControlPeriod);
  EXPECT_LT(ToolDistance(world->measured_position(), goal, limits), 0.00005);
  const JointState v = world->measured_velocity();
  EXPECT_LT(std::abs(v.j1) + std::abs(v.j2) + std::abs(v.r), 0.01);
  EXPECT_LT(std::abs(v.z), 0.001);
  EXPECT_EQ(world->collisions(), 0u) << world->last_collision();
}

TEST(PhysicsWorld, TheGripperServoHasItsDeadTimeAndSpeed) {
  // Verifies the servo model: nothing moves within the dead time, the gap then closes at the servo's speed,
  // and closing on nothing ends closed, settled and not holding.
  const ScaraLimits limits;
  const GripperParams gripper;
  auto world = MakePhysicsWorld(limits, gripper);
  const JointState home = Home(Elbow::kRight, limits);
  world->Load(NominalScene(), home);
  const int dead_steps = static_cast<int>(gripper.dead_time_s / kControlPeriod) - 1;
  for (int k = 0; k < dead_steps; ++k) world->Step(home, JointState{}, true, kControlPeriod);
  EXPECT_NEAR(world->gripper_opening(), gripper.open_width_m, 0.0002);
  EXPECT_FALSE(world->gripper_settled());
  for (int k = 0; k < 100; ++k) world->Step(home, JointState{}, true, kControlPeriod);  // 0.2 s more
  EXPECT_NEAR(gripper.open_width_m - world->gripper_opening(), gripper.speed_m_per_s * 0.2, 0.004);
  for (int k = 0; k < 300; ++k) world->Step(home, JointState{}, true, kControlPeriod);
  EXPECT_NEAR(world->gripper_opening(), gripper.closed_width_m, 0.0005);
  EXPECT_TRUE(world->gripper_settled());
  EXPECT_FALSE(world->gripper_holding());
  for (int k = 0; k < 600; ++k) world->Step(home, JointState{}, false, kControlPeriod);
  EXPECT_NEAR(world->gripper_opening(), gripper.open_width_m, 0.0005);
  EXPECT_TRUE(world->gripper_settled());
}

TEST(PhysicsWorld, PicksPegZeroByFrictionAndSeatsItInHoleZero) {
  // Verifies the brief's pick and place of peg 0 of the nominal scene: the peg is carried by the fingers'
  // friction without slipping through a fast transport, and ends seated in hole 0 with no collision.
  const ScaraLimits limits;
  const CellScene scene = NominalScene();
  auto world = MakePhysicsWorld(limits);
  const Elbow elbow = ElbowFor(scene, Operation{0, 0}, limits);
  world->Load(scene, Home(elbow, limits));
  Streamer arm(world.get(), Home(elbow, limits));
  const PickPlaceResult r = PickAndPlace(world.get(), &arm, scene, 0, 0, elbow, limits);
  EXPECT_TRUE(r.grasp_settled);
  EXPECT_TRUE(r.holding_after_grasp);
  ASSERT_GT(r.transport_steps, 0);
  EXPECT_EQ(r.transport_steps_held, r.transport_steps);
  EXPECT_EQ(r.descent_steps_held, r.descent_steps);
  EXPECT_LT(r.max_slip_m, kMaxSlip);
  EXPECT_TRUE(r.released_open);
  EXPECT_EQ(r.in_hole, 0);
  EXPECT_EQ(world->collisions(), 0u) << world->last_collision();
  EXPECT_FALSE(world->pegs()[0].held);
  const CellScene seen = world->scene();
  EXPECT_EQ(seen.pegs[0].placement, PegPlacement::kInHole);
  EXPECT_EQ(seen.pegs[0].hole, 0);
  for (int p = 1; p < kPegCount; ++p) EXPECT_EQ(seen.pegs[p].placement, PegPlacement::kOnTable) << "peg " << p;
}

TEST(PhysicsWorld, APlaceThreeMillimetresOffDoesNotSeat) {
  // Verifies that the clearance is physical: 3 mm off the hole's centre (beyond the 2 mm clearance), across
  // the hole or along the base, the peg jams on the hole's edge or sits on the base; nothing breaks.
  const ScaraLimits limits;
  const CellScene scene = NominalScene();
  const Elbow elbow = ElbowFor(scene, Operation{0, 0}, limits);
  for (const Eigen::Vector2d& offset : {Eigen::Vector2d(0.003, 0.0), Eigen::Vector2d(0.0, -0.003)}) {
    SCOPED_TRACE("offset (" + std::to_string(offset.x()) + ", " + std::to_string(offset.y()) + ") m");
    auto world = MakePhysicsWorld(limits);
    world->Load(scene, Home(elbow, limits));
    Streamer arm(world.get(), Home(elbow, limits));
    const PickPlaceResult r = PickAndPlace(world.get(), &arm, scene, 0, 0, elbow, limits, offset);
    EXPECT_EQ(r.transport_steps_held, r.transport_steps);
    EXPECT_EQ(r.in_hole, -1);
    const PegStatus peg = world->pegs()[0];
    EXPECT_GT(peg.top_centre.z(), scene.geometry.seated_peg_top_z() + 0.001) << "the peg went down the hole";
    EXPECT_NO_THROW(world->scene().CheckInvariants());
  }
}

TEST(PhysicsWorld, CountsCollisionsOfTheFingersWithWhatTheyDoNotHold) {
  // Verifies the collision monitor: the open fingers lowered onto a peg's top, onto the table and onto the
  // base each count, named; moving clear of everything counts nothing.
  const ScaraLimits limits;
  const CellScene scene = NominalScene();
  auto world = MakePhysicsWorld(limits);
  const Elbow elbow = ElbowFor(scene, Operation{0, 0}, limits);
  world->Load(scene, Home(elbow, limits));
  Streamer arm(world.get(), Home(elbow, limits));
  // The tool point half the open gap beside peg 2's centre, along the peg's x: the left finger over its top.
  const Eigen::Vector3d top = PegTopCentre(scene, 2);
  const double yaw = PegYaw(scene, 2);
  const double half_open = GripperParams{}.open_width_m / 2.0;
  const double x = top.x() - half_open * std::cos(yaw), y = top.y() - half_open * std::sin(yaw);
  arm.MoveTo(Ik(x, y, kApproachZ, yaw, elbow, limits, 0.0), 0.6);
  arm.MoveTo(Ik(x, y, 0.075, yaw, elbow, limits, 0.0), 0.4);
  EXPECT_EQ(world->collisions(), 0u) << world->last_collision();
  arm.MoveTo(Ik(x, y, 0.06, yaw, elbow, limits, 0.0), 0.3);
  EXPECT_GE(world->collisions(), 1u);
  EXPECT_NE(world->last_collision().find("peg 2 (green)"), std::string::npos) << world->last_collision();
  EXPECT_NE(world->last_collision().find("left finger"), std::string::npos) << world->last_collision();
  arm.MoveTo(Ik(x, y, kApproachZ, yaw, elbow, limits, 0.0), 0.4);
  // Down to the table in front of the pegs and the base, the fingers along y.
  std::uint64_t before = world->collisions();
  arm.MoveTo(Ik(0.36, 0.0, kApproachZ, kPi / 2.0, elbow, limits, 0.0), 0.6);
  arm.MoveTo(Ik(0.36, 0.0, 0.03, kPi / 2.0, elbow, limits, 0.0), 0.4);
  EXPECT_EQ(world->collisions(), before) << world->last_collision();
  arm.MoveTo(Ik(0.36, 0.0, 0.015, kPi / 2.0, elbow, limits, 0.0), 0.3);
  EXPECT_GT(world->collisions(), before);
  EXPECT_NE(world->last_collision().find("the table"), std::string::npos) << world->last_collision();
  arm.MoveTo(Ik(0.36, 0.0, kApproachZ, kPi / 2.0, elbow, limits, 0.0), 0.4);
  // Onto the base's top between holes 1 and 2, both fingers over its side walls.
  before = world->collisions();
  arm.MoveTo(Ik(scene.base.x, scene.base.y, kApproachZ, scene.base.yaw, elbow, limits, 0.0), 0.6);
  arm.MoveTo(Ik(scene.base.x, scene.base.y, 0.04, scene.base.yaw, elbow, limits, 0.0), 0.4);
  EXPECT_GT(world->collisions(), before);
  EXPECT_NE(world->last_collision().find("the base"), std::string::npos) << world->last_collision();
}

TEST(PhysicsWorld, IsDeterministic) {
  // Verifies that the same Load and Step calls give bit-identical states.
  const ScaraLimits limits;
  const CellScene scene = NominalScene();
  const Elbow elbow = ElbowFor(scene, Operation{0, 0}, limits);
  std::vector<double> runs[2];
  for (auto& run : runs) {
    auto world = MakePhysicsWorld(limits);
    world->Load(scene, Home(elbow, limits));
    Streamer arm(world.get(), Home(elbow, limits));
    PickAndPlace(world.get(), &arm, scene, 0, 0, elbow, limits);
    for (const PegStatus& p : world->pegs()) run.insert(run.end(), {p.top_centre.x(), p.top_centre.y(), p.yaw});
    const JointState q = world->measured_position();
    run.insert(run.end(), {q.j1, q.j2, q.z, q.r, world->gripper_opening(), world->time()});
  }
  EXPECT_EQ(runs[0], runs[1]);
}

// Every operation of the default task, in one world, for each experiment's scene (seed 1).
class PhysicsWorldExperiment : public ::testing::TestWithParam<int> {};

TEST_P(PhysicsWorldExperiment, SeatsEveryPegInItsHole) {
  // Verifies pick and place of every peg into every hole of an experiment's scene, one after the other.
  const ScaraLimits limits;
  const CellScene scene = ExperimentScene(GetParam(), 1);
  auto world = MakePhysicsWorld(limits);
  world->Load(scene, Home(Elbow::kRight, limits));
  Streamer arm(world.get(), Home(Elbow::kRight, limits));
  for (const Operation& op : DefaultTask()) {
    SCOPED_TRACE("peg " + std::to_string(op.peg) + " into hole " + std::to_string(op.hole));
    const Elbow elbow = ElbowFor(scene, op, limits);
    if (arm.commanded().j2 * (elbow == Elbow::kRight ? 1.0 : -1.0) < 0.0) {
      arm.MoveTo(Home(elbow, limits), 1.0);  // to the other branch between motions, high above the cell
    }
    const PickPlaceResult r = PickAndPlace(world.get(), &arm, scene, op.peg, op.hole, elbow, limits);
    EXPECT_TRUE(r.holding_after_grasp);
    EXPECT_EQ(r.transport_steps_held, r.transport_steps);
    EXPECT_LT(r.max_slip_m, kMaxSlip);
    EXPECT_EQ(r.in_hole, op.hole);
    EXPECT_EQ(world->collisions(), 0u) << world->last_collision();
  }
  for (const PegStatus& p : world->pegs()) EXPECT_EQ(p.in_hole, p.peg) << "peg " << p.peg;
}

INSTANTIATE_TEST_SUITE_P(Experiments, PhysicsWorldExperiment, ::testing::Range(1, 7));

}  // namespace
}  // namespace skill::sim
