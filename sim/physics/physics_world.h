// The physics world of the SCARA cell (issue 5): a MuJoCo 2.2.2 model of the Z-Arm 2140, its two-finger
// friction gripper, the four pegs as free bodies and the base with its square holes, generated from the
// cell's numbers (sim/cell.h) whenever a scene is loaded.
//
// The arm is driven as a real one would be: every joint has a PD loop with velocity and inertial feed-forward
// and gravity compensation, run at the physics rate (2 kHz by default). Within Step's period the position
// target ramps from the previous setpoint to the new one (a servo drive's fine interpolation) while the
// commanded velocity, and the acceleration estimated from consecutive velocities, are held. The gripper is a position servo on the finger gap with a dead time and
// a bounded squeeze, so a peg is carried by friction alone (no welds, no attachment) and falls out when the
// fingers open. A peg counts as seated only if it physically ends up on its hole's floor, upright and inside
// the hole's footprint.
#pragma once

#include <memory>

#include "robot/scara.h"
#include "sim/cell.h"
#include "sim/cell_world.h"

namespace skill::sim {

/// The physics world's numerical choices. The arm's masses and rotor inertias are fixed assumptions of a
/// ~2 kg desktop SCARA (see physics_world.cc); the gains follow from them and the bandwidth asked for here.
struct PhysicsParams {
  /// The MuJoCo step, s. Step(dt) runs round(dt / timestep_s) of them (at least one); the PD loops run at
  /// this rate (2 kHz).
  double timestep_s = 0.0005;
  /// Natural frequency of every arm joint's PD loop, Hz, at the arm's stretched pose (where J1's inertia is
  /// largest; elsewhere the loops are stiffer relative to the inertia and more damped).
  double arm_bandwidth_hz = 25.0;
  /// Damping ratio of the arm's loops (the damping is a joint damping, integrated implicitly).
  double arm_damping_ratio = 1.0;
  /// Actuator effort bounds: N m (J1, J2), N (Z), N m (R).
  learning::JointState max_effort{60.0, 40.0, 80.0, 4.0};
  /// Natural frequency of each finger's position loop, Hz.
  double finger_bandwidth_hz = 40.0;
  /// The largest force each finger exerts, N: the squeeze on a grasped peg.
  double grip_force_n = 15.0;
  /// Coulomb friction of the finger pads (against a peg).
  double pad_friction = 1.0;
  /// Coulomb friction of the pegs, the table and the base among each other.
  double peg_friction = 0.5;
  /// Contact stiffness as MuJoCo's solref time constant, s (critically damped); >= 2 timestep_s. Soft contacts
  /// let a carried peg walk along the pads while the arm swings (~0.9 mm over a long transport at 0.004 s,
  /// ~0.1 mm at 0.001 s with the 0.5 ms step, measured on random scene 1001); half the 2 mm clearance is all a
  /// place can spare.
  double contact_time_constant_s = 0.001;

  /// Throws LearningError naming the field unless every value is finite and positive, the damping ratio and
  /// the efforts included, and contact_time_constant_s >= 2 timestep_s.
  void CheckInvariants() const;
};

/// The MuJoCo world. mode() is "physics". Load rebuilds the model from the scene (a few milliseconds); Step
/// costs what bench/bench_physics.cc measures. Deterministic: the same Load and Step calls give bit-identical
/// states. Not thread-safe (one controller drives it).
///
/// Step throws LearningError if dt or a command is not finite (dt must be > 0), or if the simulation becomes
/// unstable (MuJoCo's bad-acceleration warning), which would otherwise silently reset the state.
/// Load throws LearningError as CellWorld::Load says: an invalid scene, a peg that is neither on the table
/// nor in a hole, joints outside the limits, or the gripper starting inside an object (named with the
/// contact's position).
///
/// What the judge sees (pegs()): a peg is in hole h when its centre lies within clearance / 2 + 0.5 mm of the
/// hole's centre along both of the hole's axes, its bottom within 3 mm of the hole floor and it is tilted by
/// less than 3 deg; it is held when it touches both finger pads. A collision is the onset of a contact between
/// the palm or a finger and the table, the base, or a peg that is not held; contacts of the pads with a peg
/// while the gripper closes on it are the grasp, not a collision.
std::unique_ptr<CellWorld> MakePhysicsWorld(const learning::ScaraLimits& limits = {},
                                            const GripperParams& gripper = {}, const PhysicsParams& params = {});

}  // namespace skill::sim
