// The simulated cell as a MuJoCo model (internal to sim/physics): the MJCF text of a scene with the arm and
// its gripper, compiled from memory, and the owning pointers of MuJoCo's model and data.
#pragma once

#include <mujoco/mujoco.h>

#include <memory>
#include <string>

#include "robot/scara.h"
#include "sim/cell.h"
#include "sim/physics/physics_world.h"

namespace skill::sim::physics_model {

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};
using ModelPtr = std::unique_ptr<mjModel, ModelDeleter>;
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

/// GripperParams::CheckInvariants, and what the physics model needs beyond it (finger_length_m > 0).
void CheckGripper(const GripperParams& g);

/// The cell as MJCF: the table plane, the base (a floor slab and walls around and between the square holes,
/// welded to the world), the four pegs as free boxes, and the arm with its gripper. The arm's links carry mass
/// but no collision geometry (they move high above the cell); the palm, the fingers and their pads collide.
std::string CellMjcf(const CellScene& scene, const learning::ScaraLimits& limits, const GripperParams& gripper,
                     const PhysicsParams& params);

/// Compiles MJCF text from memory (a virtual file); throws LearningError with MuJoCo's message if it refuses.
ModelPtr CompileMjcf(const std::string& xml);

}  // namespace skill::sim::physics_model
