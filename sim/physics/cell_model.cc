// The simulated cell as MJCF text, and its compilation by MuJoCo (cell_model.h).
#include "sim/physics/cell_model.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <locale>
#include <sstream>

#include "core/angles.h"
#include "core/error.h"

namespace skill::sim::physics_model {
namespace {

using learning::Joint;
using skill::core::kPi;

// The arm's moving masses (kg) and rotor inertias reflected through the drives (kg m^2; kg for Z), ASSUMED for
// a ~2 kg desktop SCARA with harmonic drives and a ball-screw quill. Only the loops' gains depend on them.
constexpr double kLink1Mass = 1.0;
constexpr double kLink2Mass = 0.8;
constexpr double kQuillMass = 0.3;
constexpr double kToolMass = 0.15;   // the R flange and the gripper's palm
constexpr double kFingerMass = 0.03;
constexpr std::array<double, learning::kScaraJoints> kArmature{0.05, 0.03, 0.5, 0.002};
constexpr double kFingerArmature = 0.02;  // the gripper's servo and rack, per finger
constexpr double kPegMass = 0.1;

// The gripper's shape, m. The pads are the fingers' inner faces: they reach from the tool point down to
// finger_length below it; the palm's underside sits kPalmClearance above the tool point, so that a grasp at a
// peg's top centre leaves the palm just clear of the peg.
constexpr double kPadThickness = 0.002;
constexpr double kPadWidth = 0.030;        // along the tool's y
constexpr double kFingerThickness = 0.005;  // behind the pad, along the tool's x
constexpr double kPalmClearance = 0.002;
constexpr double kPalmHalfY = 0.020;
constexpr double kPalmHalfZ = 0.006;

// A fixed-format number for the MJCF text (the classic locale, so that a decimal comma never appears).
class Mjcf {
 public:
  Mjcf() {
    out_.imbue(std::locale::classic());
    out_ << std::setprecision(12);
  }
  template <typename T>
  Mjcf& operator<<(const T& value) {
    out_ << value;
    return *this;
  }
  // "a b c" for a vector attribute.
  Mjcf& Vec(double a, double b, double c) {
    out_ << a << ' ' << b << ' ' << c;
    return *this;
  }
  std::string str() const { return out_.str(); }

 private:
  std::ostringstream out_;
};

// A box geom "name" at `pos` with half sizes `half` in its body's frame.
void Box(Mjcf& x, const std::string& name, const Eigen::Vector3d& pos, const Eigen::Vector3d& half,
         const std::string& extra = "") {
  x << "<geom name=\"" << name << "\" type=\"box\" pos=\"";
  x.Vec(pos.x(), pos.y(), pos.z()) << "\" size=\"";
  x.Vec(half.x(), half.y(), half.z()) << "\" " << extra << "/>\n";
}

std::string YawQuat(double yaw) {
  Mjcf q;
  q << std::cos(yaw / 2.0) << " 0 0 " << std::sin(yaw / 2.0);
  return q.str();
}

}  // namespace

void CheckGripper(const GripperParams& g) {
  g.CheckInvariants();
  SKILL_THROW_UNLESS(g.finger_length_m > 0.0,
                     "GripperParams.finger_length_m must be > 0 in the physics world, got " << g.finger_length_m);
}

// The cell as MJCF: the table plane, the base (a floor slab and walls around and between the square holes,
// welded to the world), the four pegs as free boxes, and the arm with its gripper. The arm's links carry mass
// but no collision geometry (they move high above the cell); the palm, the fingers and their pads collide.
std::string CellMjcf(const CellScene& scene, const learning::ScaraLimits& limits, const GripperParams& gripper,
                     const PhysicsParams& params) {
  const CellGeometry& g = scene.geometry;
  const double s = g.hole_side_m();
  const double floor_z = g.hole_floor_z();
  const double half_w = g.base_width_m / 2.0, half_l = g.base_length_m / 2.0;
  const double open_half = gripper.open_width_m / 2.0, closed_half = gripper.closed_width_m / 2.0;
  const double palm_half_x = open_half + kPadThickness + kFingerThickness + 0.003;
  const double fl = gripper.finger_length_m;

  Mjcf x;
  x << "<mujoco model=\"scara_cell\">\n"
    << "<compiler angle=\"radian\" autolimits=\"true\"/>\n"
    << "<option timestep=\"" << params.timestep_s << "\" integrator=\"Euler\" cone=\"elliptic\" impratio=\"10\"/>\n"
    << "<default><geom solref=\"" << params.contact_time_constant_s << " 1\" solimp=\"0.95 0.99 0.001\" friction=\""
    << params.peg_friction << " 0.005 0.0001\"/></default>\n"
    << "<worldbody>\n"
    << "<geom name=\"table\" type=\"plane\" size=\"1 1 0.01\"/>\n";

  // The base: walls of the holes' depth on a floor slab.
  x << "<body name=\"base\" pos=\"";
  x.Vec(scene.base.x, scene.base.y, 0.0) << "\" quat=\"" << YawQuat(scene.base.yaw) << "\">\n";
  Box(x, "base_floor", {0.0, 0.0, floor_z / 2.0}, {half_w, half_l, floor_z / 2.0});
  const double wall_z = floor_z + g.hole_depth_m / 2.0, wall_half_z = g.hole_depth_m / 2.0;
  const double side_half_x = (half_w - s / 2.0) / 2.0;
  Box(x, "base_side_minus_x", {-(s / 2.0 + side_half_x), 0.0, wall_z}, {side_half_x, half_l, wall_half_z});
  Box(x, "base_side_plus_x", {s / 2.0 + side_half_x, 0.0, wall_z}, {side_half_x, half_l, wall_half_z});
  std::array<double, kHoleCount> ys = g.hole_local_y_m;
  std::sort(ys.begin(), ys.end());
  double from = -half_l;
  for (int i = 0; i <= kHoleCount; ++i) {
    const double to = i < kHoleCount ? ys[i] - s / 2.0 : half_l;
    if (to > from) {
      Box(x, "base_wall_" + std::to_string(i), {0.0, (from + to) / 2.0, wall_z}, {s / 2.0, (to - from) / 2.0, wall_half_z});
    }
    if (i < kHoleCount) from = ys[i] + s / 2.0;
  }
  x << "</body>\n";

  // The pegs.
  for (int p = 0; p < kPegCount; ++p) {
    const PegState& peg = scene.pegs[p];
    Eigen::Vector3d centre;
    double yaw = 0.0;
    if (peg.placement == PegPlacement::kInHole) {
      const Eigen::Vector3d hole = HoleCentre(scene, peg.hole);
      centre = Eigen::Vector3d(hole.x(), hole.y(), floor_z + g.peg_height_m / 2.0);
      yaw = scene.base.yaw;
    } else {
      centre = Eigen::Vector3d(peg.pose.x, peg.pose.y, g.peg_height_m / 2.0);
      yaw = peg.pose.yaw;
    }
    x << "<body name=\"peg" << p << "\" pos=\"";
    x.Vec(centre.x(), centre.y(), centre.z()) << "\" quat=\"" << YawQuat(yaw) << "\">\n"
                                              << "<freejoint name=\"peg" << p << "\"/>\n";
    Box(x, "peg" + std::to_string(p), Eigen::Vector3d::Zero(),
        {g.peg_side_m / 2.0, g.peg_side_m / 2.0, g.peg_height_m / 2.0},
        "mass=\"" + std::to_string(kPegMass) + "\"");
    x << "</body>\n";
  }

  // The arm. Link frames sit at table height so that the Z joint's value is the tool point's height.
  const double l1 = limits.link1_m, l2 = limits.link2_m;
  const char* no_collision = "contype=\"0\" conaffinity=\"0\" group=\"1\"";
  x << "<body name=\"link1\">\n"
    << "<joint name=\"j1\" type=\"hinge\" axis=\"0 0 1\" range=\"" << -limits.j1_max_rad << ' ' << limits.j1_max_rad
    << "\" armature=\"" << kArmature[0] << "\"/>\n"
    << "<inertial pos=\"" << l1 / 2.0 << " 0 0.30\" mass=\"" << kLink1Mass << "\" diaginertia=\"0.0005 "
    << kLink1Mass * l1 * l1 / 12.0 << ' ' << kLink1Mass * l1 * l1 / 12.0 << "\"/>\n";
  Box(x, "link1", {l1 / 2.0, 0.0, 0.30}, {l1 / 2.0 + 0.03, 0.03, 0.02}, no_collision);
  x << "<body name=\"link2\" pos=\"" << l1 << " 0 0\">\n"
    << "<joint name=\"j2\" type=\"hinge\" axis=\"0 0 1\" range=\"" << -limits.j2_max_rad << ' ' << limits.j2_max_rad
    << "\" armature=\"" << kArmature[1] << "\"/>\n"
    << "<inertial pos=\"" << l2 / 2.0 << " 0 0.27\" mass=\"" << kLink2Mass << "\" diaginertia=\"0.0004 "
    << kLink2Mass * l2 * l2 / 12.0 << ' ' << kLink2Mass * l2 * l2 / 12.0 << "\"/>\n";
  Box(x, "link2", {l2 / 2.0, 0.0, 0.27}, {l2 / 2.0 + 0.025, 0.025, 0.02}, no_collision);
  x << "<body name=\"quill\" pos=\"" << l2 << " 0 0\">\n"
    << "<joint name=\"z\" type=\"slide\" axis=\"0 0 1\" range=\"" << limits.z_min_m << ' ' << limits.z_max_m()
    << "\" armature=\"" << kArmature[2] << "\"/>\n"
    << "<inertial pos=\"0 0 0.12\" mass=\"" << kQuillMass << "\" diaginertia=\"0.002 0.002 0.00002\"/>\n";
  Box(x, "quill", {0.0, 0.0, 0.12}, {0.008, 0.008, 0.10}, no_collision);
  x << "<body name=\"tool\">\n"
    << "<joint name=\"r\" type=\"hinge\" axis=\"0 0 1\" range=\"" << -limits.r_max_rad << ' ' << limits.r_max_rad
    << "\" armature=\"" << kArmature[3] << "\"/>\n"
    << "<inertial pos=\"0 0 " << kPalmClearance + kPalmHalfZ << "\" mass=\"" << kToolMass << "\" diaginertia=\""
    << kToolMass * (kPalmHalfY * kPalmHalfY + kPalmHalfZ * kPalmHalfZ) / 3.0 << ' '
    << kToolMass * (palm_half_x * palm_half_x + kPalmHalfZ * kPalmHalfZ) / 3.0 << ' '
    << kToolMass * (palm_half_x * palm_half_x + kPalmHalfY * kPalmHalfY) / 3.0 << "\"/>\n";
  Box(x, "palm", {0.0, 0.0, kPalmClearance + kPalmHalfZ}, {palm_half_x, kPalmHalfY, kPalmHalfZ});
  // The fingers: each slides along the tool's x, its joint value the distance of its pad's face from the axis.
  for (int side = 0; side < 2; ++side) {
    const char* name = side == 0 ? "left" : "right";
    const double sign = side == 0 ? 1.0 : -1.0;
    x << "<body name=\"finger_" << name << "\">\n"
      << "<joint name=\"finger_" << name << "\" type=\"slide\" axis=\"" << sign << " 0 0\" range=\"" << closed_half
      << ' ' << open_half << "\" armature=\"" << kFingerArmature << "\"/>\n"
      << "<inertial pos=\"" << sign * (kPadThickness + kFingerThickness / 2.0) << " 0 " << -fl / 2.0
      << "\" mass=\"" << kFingerMass << "\" diaginertia=\"0.00001 0.00001 0.000005\"/>\n";
    Mjcf pad;
    pad << "condim=\"4\" friction=\"" << params.pad_friction << " 0.005 0.0001\"";
    Box(x, std::string("pad_") + name, {sign * kPadThickness / 2.0, 0.0, -fl / 2.0},
        {kPadThickness / 2.0, kPadWidth / 2.0, fl / 2.0}, pad.str());
    Box(x, std::string("finger_") + name, {sign * (kPadThickness + kFingerThickness / 2.0), 0.0, -(fl - kPalmClearance) / 2.0},
        {kFingerThickness / 2.0, kPadWidth / 2.0, (fl + kPalmClearance) / 2.0});
    x << "</body>\n";
  }
  x << "</body>\n</body>\n</body>\n</body>\n</worldbody>\n";

  x << "<contact><exclude body1=\"finger_left\" body2=\"finger_right\"/></contact>\n"
    << "<equality><joint joint1=\"finger_left\" joint2=\"finger_right\" polycoef=\"0 1 0 0 0\" solref=\""
    << params.contact_time_constant_s << " 1\"/></equality>\n"
    << "<actuator>\n";
  // Unbounded motors: the controller clamps the loops' net efforts itself (ApplyControl).
  for (const char* name : {"j1", "j2", "z", "r", "finger_left", "finger_right"}) {
    x << "<motor name=\"" << name << "\" joint=\"" << name << "\"/>\n";
  }
  x << "</actuator>\n</mujoco>\n";
  return x.str();
}

ModelPtr CompileMjcf(const std::string& xml) {
  static constexpr const char* kName = "scara_cell.xml";
  auto vfs = std::make_unique<mjVFS>();  // ~2 MB: not on the stack
  mj_defaultVFS(vfs.get());
  SKILL_DEMAND(mj_makeEmptyFileVFS(vfs.get(), kName, static_cast<int>(xml.size())) == 0);
  const int file = mj_findFileVFS(vfs.get(), kName);
  SKILL_DEMAND(file >= 0);
  std::memcpy(vfs->filedata[file], xml.data(), xml.size());
  char error[1000] = "";
  ModelPtr model(mj_loadXML(kName, vfs.get(), error, sizeof error));
  mj_deleteVFS(vfs.get());
  SKILL_THROW_UNLESS(model != nullptr, "physics world: MuJoCo rejected the generated cell model: " << error);
  return model;
}

}  // namespace skill::sim::physics_model
