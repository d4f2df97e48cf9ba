// The simulated peg-in-hole cell (paper section 3.1, Figures 4 and 9): its fixed geometry, the state of a scene
// (where the base and the four pegs are, and the lighting the camera sees them under), the demonstration's
// sequence of states, the paper's six experiments, seeded random layouts, and the ground truth of each.
//
// Frame and units: the robot base frame, metres and radians; the table is the plane z = 0; x forward (away from
// the robot), y to the robot's left, z up. A SCARA (links 0.2 + 0.2 m, J1 +-90 deg) stands at the origin.
// Peg i (0 blue, 1 orange, 2 green, 3 red) belongs to hole i; indices are 0-based throughout.
//
// Everything here is a plain value, so that the camera renderer (sim/top_camera.h) and a physics model of the
// same cell read the same numbers.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/angles.h"
#include "vision/camera.h"

namespace skill::sim {

inline constexpr int kPegCount = 4;
inline constexpr int kHoleCount = 4;

/// The name of peg `peg` (0..3): "blue", "orange", "green", "red" (the paper's objects, in its task order).
/// Throws LearningError for another index.
const char* PegName(int peg);

/// A pose on the table: a centre in the base frame and a turn about +z.
struct PlanarPose {
  double x = 0.0;    ///< m
  double y = 0.0;    ///< m
  double yaw = 0.0;  ///< rad, counter-clockwise seen from above; the object's local axes are base x, y turned by it
};

/// The fixed dimensions of the cell's objects, m. The base is a box whose long axis is its local y; its holes
/// are square, centred on its local x = 0, and open at its top. A peg is a square prism standing upright.
struct CellGeometry {
  double base_width_m = 0.11;   ///< along the base's local x
  double base_length_m = 0.32;  ///< along the base's local y
  double base_height_m = 0.030;
  /// Hole centres along the base's local y (local x = 0), hole i for peg i.
  std::array<double, kHoleCount> hole_local_y_m{-0.1125, -0.0375, 0.0375, 0.1125};
  double hole_depth_m = 0.025;   ///< from the base top to the hole floor
  double clearance_m = 0.002;    ///< hole side minus peg side
  double peg_side_m = 0.050;
  double peg_height_m = 0.050;

  double hole_side_m() const { return peg_side_m + clearance_m; }
  double base_top_z() const { return base_height_m; }
  double hole_floor_z() const { return base_height_m - hole_depth_m; }
  /// Height of the top face of a peg standing on the table.
  double table_peg_top_z() const { return peg_height_m; }
  /// Height of the top face of a peg seated on a hole floor (0.055 m by default).
  double seated_peg_top_z() const { return hole_floor_z() + peg_height_m; }

  /// Throws LearningError naming the field unless: every length is finite and > 0; clearance >= 0; the holes
  /// lie inside the base with walls between them and at the ends; the depth is below the base height; and a
  /// seated peg stands out of its hole (peg height > hole depth).
  void CheckInvariants() const;
};

/// Where a peg is.
enum class PegPlacement {
  kOnTable,  ///< standing on the table at `pose`; its top at geometry.table_peg_top_z()
  kInHole,   ///< seated in hole `hole`, centred, at the base's yaw; its top at geometry.seated_peg_top_z()
  kHeld,     ///< carried by the hand at `pose` with its top at `top_z` (the video's carried peg)
  kRemoved,  ///< lifted out of the camera's view (the keyframe after a pick)
};

/// The state of one peg.
struct PegState {
  PegPlacement placement = PegPlacement::kOnTable;
  PlanarPose pose;     ///< kOnTable and kHeld; ignored otherwise
  int hole = -1;       ///< kInHole: the hole, 0..3
  double top_z = 0.0;  ///< kHeld: height of its top face, m
};

PegState PegOnTable(const PlanarPose& pose);
PegState PegInHole(int hole);
PegState PegHeld(const PlanarPose& pose, double top_z);
PegState PegRemoved();

/// What the camera's exposure and sensor add to a scene: a brightness gain, a linear brightness gradient over
/// the table, and Gaussian sensor noise. The image value of a surface of albedo a (0..1) at table point p is
/// 255 a gain (1 + gradient . (p - (0.25, 0))) + N(0, noise_sigma^2), rounded and clamped to 0..255.
struct Lighting {
  double gain = 1.0;
  Eigen::Vector2d gradient_per_m = Eigen::Vector2d::Zero();  ///< relative change per metre along base x, y
  double noise_sigma = 2.0;                                  ///< grey levels (>= 0)
  std::uint64_t noise_seed = 0;                              ///< the noise draw
};

/// A random lighting: gain uniform in [1 - gain_spread, 1 + gain_spread], gradient of magnitude uniform in
/// [0, gradient_max_per_m] in a uniform direction, noise_sigma 2 and a noise seed, all drawn from `seed`.
Lighting RandomLighting(std::uint64_t seed, double gain_spread = 0.12, double gradient_max_per_m = 0.25);

/// `lighting` perturbed a little (another exposure of the same scene a moment later): gain times
/// 1 + U(-gain_spread, gain_spread), each gradient component plus U(-gradient_spread, gradient_spread), a new
/// noise seed; all drawn from `seed`.
Lighting JitterLighting(const Lighting& lighting, std::uint64_t seed, double gain_spread = 0.015,
                        double gradient_spread_per_m = 0.02);

/// The whole state the camera sees.
struct CellScene {
  CellGeometry geometry;
  PlanarPose base{0.25, 0.12, 0.0};  ///< base centre (footprint centre) and yaw
  std::array<PegState, kPegCount> pegs;
  Lighting lighting;

  /// Throws LearningError unless the geometry is valid, every pose is finite, hole indices are 0..3 and no two
  /// pegs share a hole, and a held peg's top is no lower than the lower of
  /// its table and seated heights. Says nothing about reachability or
  /// overlaps: see LayoutViolations.
  void CheckInvariants() const;
};

/// The demonstration's layout (the paper's Figure 8 scene): base at (0.25, 0.12), yaw 0; the pegs in a 2 x 2
/// block 0.08 m apart around (0.27, -0.14) with small, different yaws; default lighting (gain 1, no gradient).
CellScene NominalScene();

/// The reach and spacing rules every generated layout obeys.
struct Workspace {
  double min_radius_m = 0.15;  ///< every peg (on the table) and hole centre at least this far from the origin
  double max_radius_m = 0.37;  ///< ... and at most this far (the arm reaches 0.40 m)
  double min_x_m = 0.08;       ///< ... and at least this far forward (J1 +-90 deg)
  double min_gap_m = 0.02;     ///< between the footprints of pegs on the table and of the base
  /// ... and reachable with the arm's J1 at least this far inside its +-90 deg range on the left elbow branch
  /// (J2 <= 0, links 0.2 + 0.2 m), rad. A Z-Arm 2140 keeps one branch through a task, and with J1 limited to
  /// +-90 deg no branch reaches both far sides of the table: the cell's layouts stay on the left branch's side.
  /// Whether the skill's paths between the points fit the arm is
  /// the planner's business (issue 14), never a rule of the layout.
  double j1_margin_rad = 10.0 * 3.14159265358979323846 / 180.0;
  /// The task's homes (the goal learner's P_initial and P_final, GoalLearningParams), table xy, m.
  Eigen::Vector2d initial_home{0.25, -0.25};
  Eigen::Vector2d final_home{0.25, 0.25};
};

/// J1 (rad) that puts a 0.2 + 0.2 m SCARA's tool over table point `centre` on the left elbow branch (J2 <= 0);
/// NaN if the point is out of the arm's reach.
double LeftElbowJ1(const Eigen::Vector2d& centre);

/// Every broken rule of `workspace` in `scene`, one readable line each ("peg 1 (orange) centre at radius 0.381 m,
/// outside [0.15, 0.37]"); empty if the layout is valid. Pegs in holes, held or removed are not checked for
/// reach or gaps (the hole is). Valid means reachable and not overlapping, nothing about any skill's paths. Precondition: scene.CheckInvariants() holds (checked).
std::vector<std::string> LayoutViolations(const CellScene& scene, const Workspace& workspace = {});

/// The corners of a footprint, counter-clockwise seen from above.
using Footprint = std::array<Eigen::Vector2d, 4>;
/// The base's footprint on the table.
Footprint BaseFootprint(const CellScene& scene);
/// Peg `peg`'s footprint (kOnTable, kHeld: its pose; kInHole: the hole's centre and the base yaw). Throws
/// LearningError for a removed peg.
Footprint PegFootprint(const CellScene& scene, int peg);
/// The distance between two convex footprints, m; negative (minus the smallest separating translation along
/// an edge normal) when they overlap.
double FootprintGap(const Footprint& a, const Footprint& b);

/// Centre of hole `hole` at the height of a seated peg's top: (x, y, geometry.seated_peg_top_z()).
Eigen::Vector3d HoleCentre(const CellScene& scene, int hole);
/// Centre of peg `peg`'s top face. Throws LearningError for a removed peg.
Eigen::Vector3d PegTopCentre(const CellScene& scene, int peg);
/// Yaw of peg `peg` (the base's yaw when seated). Throws LearningError for a removed peg.
double PegYaw(const CellScene& scene, int peg);

/// One pick-and-place: peg `peg` from the table into hole `hole`.
struct Operation {
  int peg = 0;
  int hole = 0;
};

/// Peg i into hole i for i = 0..3, in that order (the paper's blue, orange, green, red).
std::vector<Operation> DefaultTask();

/// Throws LearningError unless every operation's peg is on the table in `scene` when its turn comes, every
/// hole is free, no peg or hole is used twice, and indices are 0..3.
void CheckTask(const CellScene& scene, const std::vector<Operation>& task);

/// The demonstration's states in the goal learner's keyframe convention: [0] = `initial`; for operation
/// i = 0..n-1 of `task`, [2i + 1] = after its peg was lifted out of view and [2i + 2] = after it was seated.
/// 2n + 1 states; every state keeps initial's lighting. Throws as CheckTask.
std::vector<CellScene> DemonstrationStates(const CellScene& initial, const std::vector<Operation>& task);

/// Ground truth of one peg.
struct PegTruth {
  PegPlacement placement = PegPlacement::kOnTable;
  bool visible = false;                  ///< false when removed (then the fields below are NaN)
  PlanarPose pose;                       ///< centre and yaw (hole centre and base yaw when seated)
  Eigen::Vector3d top_centre;            ///< centre of the top face, m
  Eigen::Vector2d pixel;                 ///< learning::ProjectToPixel(top_centre)
};

/// Ground truth of one hole.
struct HoleTruth {
  Eigen::Vector3d centre;  ///< HoleCentre: at the seated peg's top height
  Eigen::Vector2d pixel;   ///< learning::ProjectToPixel(centre)
};

/// Ground truth of one operation of a task in a scene.
struct OperationTruth {
  Operation operation;
  Eigen::Vector3d pick_point;   ///< the peg's top centre
  Eigen::Vector2d pick_pixel;
  Eigen::Vector3d place_point;  ///< the hole's centre at the seated top height
  Eigen::Vector2d place_pixel;
  double pick_yaw = 0.0;   ///< the peg's yaw on the table, rad
  double place_yaw = 0.0;  ///< the base's yaw (a seated peg's), rad
};

/// Ground truth of a scene under a calibration.
struct SceneTruth {
  PlanarPose base;
  std::array<PegTruth, kPegCount> pegs;
  std::array<HoleTruth, kHoleCount> holes;
  std::vector<OperationTruth> operations;  ///< one per operation of the task, in task order
};

/// The truth of `scene` seen through `calibration` for `task`. Throws LearningError as CheckTask, or if a
/// point is behind the camera. Precondition: `calibration` satisfies CheckInvariants() (checked).
SceneTruth ComputeTruth(const CellScene& scene, const learning::CameraCalibration& calibration,
                        const std::vector<Operation>& task = DefaultTask());

/// The demonstration's initial scene: NominalScene() with RandomLighting drawn from `seed`.
CellScene DemonstrationScene(std::uint64_t seed);

/// The initial scene of the paper's experiment `experiment` (1..6, Figure 9), each with its own RandomLighting:
///  1 reproduction: the demonstration's layout (seed changes only the lighting and noise);
///  2 every peg nudged 1-3 cm in a random direction and turned by 2-8 deg;
///  3 the base nudged 1-3 cm and turned by 2-5 deg;
///  4 the pegs moved far: each at least 6 cm from where it was, still on the pegs' side of the base, any yaw;
///  5 the pegs moved far: each at least 10 cm from where it was, anywhere on the reachable table, any yaw;
///  6 the base moved 2-6 cm and turned by 10-30 deg, and the pegs moved as in 5.
/// Every layout satisfies LayoutViolations(scene).empty() with the default Workspace. Deterministic in
/// (experiment, seed). Throws LearningError for another experiment number.
CellScene ExperimentScene(int experiment, std::uint64_t seed);

/// One line describing experiment `experiment` (1..6).
const char* ExperimentDescription(int experiment);

/// A random valid layout: the base anywhere its holes are reachable with any yaw, the pegs on the table
/// anywhere reachable with any yaw, a RandomLighting; deterministic in `seed`.
CellScene RandomScene(std::uint64_t seed);

/// Wraps an angle to (-pi, pi] (core/angles.h).
using core::WrapAngle;

/// A default calibration of a Kinect v2 colour camera (1920 x 1080, fx = fy = 1060, principal point at the
/// image centre ((width - 1) / 2, (height - 1) / 2) in OpenCV's pixel-centre convention, no distortion)
/// looking straight down from `height_m` above the table point (x0, y0, table_z) of the base frame: the
/// simulated camera's. The image right is base -y and the image top is base +x, so the robot at the base
/// origin sits below the image's bottom edge. Precondition: height_m > 0 and finite inputs (throws otherwise).
learning::CameraCalibration TopDownKinectCalibration(double x0 = 0.25, double y0 = 0.0, double height_m = 1.0,
                                                     double table_z = 0.0);

/// The simulated top camera's calibration: TopDownKinectCalibration() with the small lens distortion (k1 = 0.02,
/// k2 = -0.01) that scara-sim and `skillctl simulate scenes` render with, so that a consumer that skips
/// undistortion is off by a few pixels at the image edges and the calibration stored for the simulated cell
/// matches the images it captures.
learning::CameraCalibration SimulatedCameraCalibration();

}  // namespace skill::sim
