// The world a SCARA controller drives (issue 5): the arm, its gripper and the cell's objects, in one of two
// modes behind one interface. The kinematic world moves the arm exactly as commanded and judges grasps and
// placements geometrically; the physics world (sim/physics/physics_world.h) is a MuJoCo model in which the arm is
// PD-controlled and pegs really have to go into holes. The controller (sim/controller.h) calls Step once per
// control period; the camera renders Scene().
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "robot/scara.h"
#include "sim/cell.h"

namespace skill::sim {

/// The 1-DOF servo gripper: two parallel fingers closing along the tool's local x.
struct GripperParams {
  double open_width_m = 0.070;     ///< finger gap when open (a 0.05 m peg plus room to aim)
  double closed_width_m = 0.0;     ///< finger gap when fully closed on nothing
  double finger_length_m = 0.022;  ///< how far the fingers reach below the tool point
  double dead_time_s = 0.040;      ///< the servo's delay before the fingers start to move
  double speed_m_per_s = 0.15;     ///< finger gap change rate once moving
  /// Kinematic grasp tolerance: the tool point within this of a peg's top centre in x and y, and in z.
  double grasp_tolerance_m = 0.004;
  /// Kinematic grasp tolerance on yaw (tool yaw against the peg's, modulo 90 deg), rad.
  double grasp_yaw_tolerance_rad = 0.10;
  /// Throws LearningError naming the field unless every value is finite, widths and times >= 0,
  /// open > closed, speed > 0.
  void CheckInvariants() const;
};

/// The truth about one peg, as a judge (not the robot) sees it.
struct PegStatus {
  int peg = 0;
  Eigen::Vector3d top_centre = Eigen::Vector3d::Zero();  ///< m, base frame
  double yaw = 0.0;                                       ///< rad
  int in_hole = -1;   ///< the hole it is seated in (resting on the hole floor, inside the hole), or -1
  bool held = false;  ///< between the gripper's closed fingers
  double tilt_rad = 0.0;  ///< the angle between its axis and the vertical, rad (0: upright)
};

/// The world under the controller.
class CellWorld {
 public:
  virtual ~CellWorld() = default;

  /// "kinematic" or "physics".
  virtual const char* mode() const = 0;

  /// Replaces the world by `scene` (its pegs must be on the table or in holes) with the arm at rest at
  /// `joints` and the gripper open. Throws LearningError if the scene is invalid or the arm would start
  /// inside an object.
  virtual void Load(const CellScene& scene, const learning::JointState& joints) = 0;

  /// Advances the world by `dt` seconds (one control period) towards the commanded joint positions and
  /// velocities, with the gripper commanded closed or open.
  virtual void Step(const learning::JointState& position, const learning::JointState& velocity, bool close_gripper,
                    double dt) = 0;

  /// Seconds simulated since Load.
  virtual double time() const = 0;
  virtual learning::JointState measured_position() const = 0;
  virtual learning::JointState measured_velocity() const = 0;
  /// The finger gap, m.
  virtual double gripper_opening() const = 0;
  /// True once the fingers stopped after a close command short of closed_width_m (something between them).
  virtual bool gripper_holding() const = 0;
  /// True when the fingers have reached the commanded state (fully open, or stopped closing).
  virtual bool gripper_settled() const = 0;

  /// Every peg's truth.
  virtual std::vector<PegStatus> pegs() const = 0;
  /// The scene as the camera sees it now: seated pegs kInHole, held or lifted pegs kHeld, the rest kOnTable.
  /// The arm itself is not rendered.
  virtual CellScene scene() const = 0;

  /// Collisions of the arm or the gripper with the cell (the table, the base, a peg it neither holds nor is
  /// letting go of while the fingers open) since Load, and a description of the last one ("finger hit the base
  /// at (0.251, 0.118, 0.029)"); a controller faults on a new one.
  virtual std::uint64_t collisions() const = 0;
  virtual std::string last_collision() const = 0;
};

/// The kinematic world: the arm is where it is commanded (no lag), the gripper follows its servo model, a
/// close grasps a peg whose top centre is within the grasp tolerances of the tool point (the peg then moves
/// with the tool), an open releases it: seated if its centre lies within the clearance of a free hole's
/// centre with its yaw inside the hole (the square fits), otherwise put down where it is (on the base: not
/// seated). A finger below the surface under it (table, base top outside a hole, a peg) is a collision.
std::unique_ptr<CellWorld> MakeKinematicWorld(const learning::ScaraLimits& limits = {},
                                              const GripperParams& gripper = {});

}  // namespace skill::sim
