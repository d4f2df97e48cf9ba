// The simulated cell: its geometry and poses, the layout rules (reach, footprints, gaps), the scene generators
// (nominal, demonstration, the paper's experiments, random layouts) and the simulated camera's calibration.
// Why one file of ~630 lines: the generators are rejection samplers over the layout rules, and both use the same
// seeded streams (StreamRng) and footprint geometry; split apart, those helpers would need an internal header
// of their own for a file only slightly over the project's 600-line guide.
#include "sim/cell.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include "core/error.h"

namespace skill::sim {
namespace {

using core::kPi;
constexpr double kDeg = kPi / 180.0;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Rejection sampling gives up after this many whole-layout draws (each draw is cheap; a valid layout is found
// within a few dozen for every generator here, so reaching it means the rules are infeasible: a bug).
constexpr int kMaxLayoutDraws = 20000;
// Draws of one peg's pose before the layout is started afresh.
constexpr int kMaxPegDraws = 200;

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// One independent generator per (seed, stream): the experiments, lighting draws and layouts of one seed must
// not share a sequence, or changing one generator would change all the others.
std::mt19937_64 StreamRng(std::uint64_t seed, std::uint64_t stream) {
  return std::mt19937_64(SplitMix64(SplitMix64(seed) ^ (stream * 0xD1B54A32D192ED03ULL + 1)));
}

double Uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

double SignedUniform(std::mt19937_64& rng, double lo, double hi) {
  const double magnitude = Uniform(rng, lo, hi);
  return Uniform(rng, 0.0, 1.0) < 0.5 ? -magnitude : magnitude;
}

Eigen::Vector2d Rotate(double yaw, const Eigen::Vector2d& v) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return Eigen::Vector2d(c * v.x() - s * v.y(), s * v.x() + c * v.y());
}

Footprint Rectangle(const PlanarPose& pose, double half_x, double half_y) {
  const Eigen::Vector2d centre(pose.x, pose.y);
  return Footprint{centre + Rotate(pose.yaw, Eigen::Vector2d(-half_x, -half_y)),
                   centre + Rotate(pose.yaw, Eigen::Vector2d(half_x, -half_y)),
                   centre + Rotate(pose.yaw, Eigen::Vector2d(half_x, half_y)),
                   centre + Rotate(pose.yaw, Eigen::Vector2d(-half_x, half_y))};
}

double PointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

bool Finite(const PlanarPose& p) { return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.yaw); }

std::string PegLabel(int peg) {
  std::ostringstream s;
  s << "peg " << peg << " (" << PegName(peg) << ")";
  return s.str();
}

}  // namespace

double LeftElbowJ1(const Eigen::Vector2d& centre) {
  constexpr double l1 = 0.2, l2 = 0.2;
  const double r2 = centre.squaredNorm();
  const double c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
  if (!(std::abs(c2) <= 1.0)) return std::numeric_limits<double>::quiet_NaN();
  const double q2 = -std::acos(c2);  // the left branch: J2 <= 0
  return std::atan2(centre.y(), centre.x()) - std::atan2(l2 * std::sin(q2), l1 + l2 * std::cos(q2));
}

namespace {

// Appends a violation unless `centre` is within the workspace's reach.
void CheckReach(const Eigen::Vector2d& centre, const std::string& what, const Workspace& w,
                std::vector<std::string>* out) {
  const double r = centre.norm();
  if (r < w.min_radius_m || r > w.max_radius_m) {
    std::ostringstream s;
    s << what << " centre (" << centre.x() << ", " << centre.y() << ") at radius " << r << " m, outside ["
      << w.min_radius_m << ", " << w.max_radius_m << "]";
    out->push_back(s.str());
  }
  if (centre.x() < w.min_x_m) {
    std::ostringstream s;
    s << what << " centre (" << centre.x() << ", " << centre.y() << ") has x " << centre.x() << " m < "
      << w.min_x_m;
    out->push_back(s.str());
  }
  const double j1 = LeftElbowJ1(centre);
  if (std::isfinite(j1) && std::abs(j1) > 0.5 * kPi - w.j1_margin_rad) {  // (out of reach: said above)
    std::ostringstream s;
    s << what << " centre (" << centre.x() << ", " << centre.y() << ") needs J1 " << j1 * 180.0 / kPi
      << " deg on the left elbow branch, beyond +-" << 90.0 - w.j1_margin_rad * 180.0 / kPi << " deg";
    out->push_back(s.str());
  }
}

// The reachable table as a box to draw from (the radius and x rules are applied by rejection).
PlanarPose DrawTablePose(std::mt19937_64& rng, const Workspace& w) {
  return PlanarPose{Uniform(rng, w.min_x_m, w.max_radius_m), Uniform(rng, -w.max_radius_m, w.max_radius_m),
                    Uniform(rng, -kPi, kPi)};
}

// Whether peg `peg`, on the table, keeps the rules against the base and the pegs before it (lower indices).
bool PegFits(const CellScene& scene, int peg, const Workspace& w) {
  const PegState& p = scene.pegs[peg];
  std::vector<std::string> problems;
  CheckReach(Eigen::Vector2d(p.pose.x, p.pose.y), "", w, &problems);
  if (!problems.empty()) return false;
  const Footprint f = PegFootprint(scene, peg);
  if (FootprintGap(f, BaseFootprint(scene)) < w.min_gap_m) return false;
  for (int other = 0; other < peg; ++other) {
    if (scene.pegs[other].placement != PegPlacement::kOnTable) continue;
    if (FootprintGap(f, PegFootprint(scene, other)) < w.min_gap_m) return false;
  }
  return true;
}

bool HolesReachable(const CellScene& scene, const Workspace& w) {
  for (int h = 0; h < kHoleCount; ++h) {
    std::vector<std::string> problems;
    CheckReach(HoleCentre(scene, h).head<2>(), "", w, &problems);
    if (!problems.empty()) return false;
  }
  return true;
}

// Places every peg with `draw` (a pose proposal for peg i) until each fits; false if one keeps failing.
template <typename Draw>
bool PlacePegs(CellScene* scene, std::mt19937_64& rng, const Workspace& w, Draw draw) {
  for (int peg = 0; peg < kPegCount; ++peg) {
    bool placed = false;
    for (int attempt = 0; attempt < kMaxPegDraws && !placed; ++attempt) {
      scene->pegs[peg] = PegOnTable(draw(peg, rng));
      placed = PegFits(*scene, peg, w);
    }
    if (!placed) return false;
  }
  return true;
}

// Draws whole layouts from `draw_layout` (which fills a scene and says whether it got one) until one is valid.
template <typename DrawLayout>
CellScene DrawValidLayout(std::mt19937_64& rng, DrawLayout draw_layout) {
  const Workspace w;
  for (int attempt = 0; attempt < kMaxLayoutDraws; ++attempt) {
    CellScene scene = NominalScene();
    if (draw_layout(&scene, rng) && LayoutViolations(scene, w).empty()) return scene;
  }
  SKILL_DEMAND(false && "no valid layout found: the layout rules are infeasible");
  return NominalScene();
}

}  // namespace

const char* PegName(int peg) {
  static constexpr const char* kNames[kPegCount] = {"blue", "orange", "green", "red"};
  SKILL_THROW_UNLESS(peg >= 0 && peg < kPegCount, "peg index must be 0..3, got " << peg);
  return kNames[peg];
}

void CellGeometry::CheckInvariants() const {
  const double lengths[] = {base_width_m, base_length_m, base_height_m, hole_depth_m, peg_side_m, peg_height_m};
  const char* names[] = {"base_width_m", "base_length_m", "base_height_m", "hole_depth_m", "peg_side_m",
                         "peg_height_m"};
  for (int i = 0; i < 6; ++i) {
    SKILL_THROW_UNLESS(std::isfinite(lengths[i]) && lengths[i] > 0.0,
                       "geometry " << names[i] << " must be finite and > 0, got " << lengths[i]);
  }
  SKILL_THROW_UNLESS(std::isfinite(clearance_m) && clearance_m >= 0.0,
                     "geometry clearance_m must be finite and >= 0, got " << clearance_m);
  SKILL_THROW_UNLESS(hole_depth_m < base_height_m, "geometry hole_depth_m " << hole_depth_m
                                                                            << " must be below base_height_m "
                                                                            << base_height_m);
  SKILL_THROW_UNLESS(peg_height_m > hole_depth_m, "geometry peg_height_m " << peg_height_m
                                                                           << " must exceed hole_depth_m "
                                                                           << hole_depth_m
                                                                           << " (a seated peg stands out)");
  const double half_side = hole_side_m() / 2.0;
  SKILL_THROW_UNLESS(half_side < base_width_m / 2.0, "geometry hole side " << hole_side_m()
                                                                           << " m must be below base_width_m "
                                                                           << base_width_m);
  for (int i = 0; i < kHoleCount; ++i) {
    const double y = hole_local_y_m[i];
    SKILL_THROW_UNLESS(std::isfinite(y) && std::abs(y) + half_side < base_length_m / 2.0,
                       "geometry hole_local_y_m[" << i << "] = " << y << " puts the hole (side " << hole_side_m()
                                                  << ") outside the base of length " << base_length_m);
    for (int j = 0; j < i; ++j) {
      SKILL_THROW_UNLESS(std::abs(y - hole_local_y_m[j]) > hole_side_m(),
                         "geometry holes " << j << " and " << i << " (local y " << hole_local_y_m[j] << ", " << y
                                           << ") overlap: side " << hole_side_m());
    }
  }
}

PegState PegOnTable(const PlanarPose& pose) {
  PegState s;
  s.placement = PegPlacement::kOnTable;
  s.pose = pose;
  return s;
}

PegState PegInHole(int hole) {
  PegState s;
  s.placement = PegPlacement::kInHole;
  s.hole = hole;
  return s;
}

PegState PegHeld(const PlanarPose& pose, double top_z) {
  PegState s;
  s.placement = PegPlacement::kHeld;
  s.pose = pose;
  s.top_z = top_z;
  return s;
}

PegState PegRemoved() {
  PegState s;
  s.placement = PegPlacement::kRemoved;
  return s;
}

Lighting RandomLighting(std::uint64_t seed, double gain_spread, double gradient_max_per_m) {
  SKILL_THROW_UNLESS(std::isfinite(gain_spread) && gain_spread >= 0.0 && gain_spread < 1.0,
                     "gain_spread must be in [0, 1), got " << gain_spread);
  SKILL_THROW_UNLESS(std::isfinite(gradient_max_per_m) && gradient_max_per_m >= 0.0,
                     "gradient_max_per_m must be >= 0, got " << gradient_max_per_m);
  std::mt19937_64 rng = StreamRng(seed, 0x4C49474854ULL);  // "LIGHT"
  Lighting l;
  l.gain = 1.0 + Uniform(rng, -gain_spread, gain_spread);
  const double magnitude = Uniform(rng, 0.0, gradient_max_per_m);
  const double direction = Uniform(rng, -kPi, kPi);
  l.gradient_per_m = magnitude * Eigen::Vector2d(std::cos(direction), std::sin(direction));
  l.noise_sigma = 2.0;
  l.noise_seed = rng();
  return l;
}

Lighting JitterLighting(const Lighting& lighting, std::uint64_t seed, double gain_spread,
                        double gradient_spread_per_m) {
  SKILL_THROW_UNLESS(std::isfinite(gain_spread) && gain_spread >= 0.0 && gain_spread < 1.0,
                     "gain_spread must be in [0, 1), got " << gain_spread);
  SKILL_THROW_UNLESS(std::isfinite(gradient_spread_per_m) && gradient_spread_per_m >= 0.0,
                     "gradient_spread_per_m must be >= 0, got " << gradient_spread_per_m);
  std::mt19937_64 rng = StreamRng(seed, 0x4A49545445ULL);  // "JITTE"
  Lighting l = lighting;
  l.gain *= 1.0 + Uniform(rng, -gain_spread, gain_spread);
  l.gradient_per_m.x() += Uniform(rng, -gradient_spread_per_m, gradient_spread_per_m);
  l.gradient_per_m.y() += Uniform(rng, -gradient_spread_per_m, gradient_spread_per_m);
  l.noise_seed = rng();
  return l;
}

void CellScene::CheckInvariants() const {
  geometry.CheckInvariants();
  SKILL_THROW_UNLESS(Finite(base), "base pose must be finite, got (" << base.x << ", " << base.y << ", "
                                                                     << base.yaw << ")");
  SKILL_THROW_UNLESS(std::isfinite(lighting.gain) && lighting.gain > 0.0,
                     "lighting gain must be finite and > 0, got " << lighting.gain);
  SKILL_THROW_UNLESS(lighting.gradient_per_m.allFinite(),
                     "lighting gradient_per_m must be finite, got " << lighting.gradient_per_m.transpose());
  SKILL_THROW_UNLESS(std::isfinite(lighting.noise_sigma) && lighting.noise_sigma >= 0.0,
                     "lighting noise_sigma must be finite and >= 0, got " << lighting.noise_sigma);
  std::array<int, kHoleCount> occupant;
  occupant.fill(-1);
  const double lowest_held_top = std::min(geometry.table_peg_top_z(), geometry.seated_peg_top_z());
  for (int i = 0; i < kPegCount; ++i) {
    const PegState& p = pegs[i];
    switch (p.placement) {
      case PegPlacement::kOnTable:
        SKILL_THROW_UNLESS(Finite(p.pose), PegLabel(i) << " pose must be finite");
        break;
      case PegPlacement::kHeld:
        SKILL_THROW_UNLESS(Finite(p.pose), PegLabel(i) << " pose must be finite");
        SKILL_THROW_UNLESS(std::isfinite(p.top_z) && p.top_z >= lowest_held_top,
                           PegLabel(i) << " is held with its top at z = " << p.top_z
                                       << " m, below both its height on the table and its seated height ("
                                       << lowest_held_top << " m)");
        break;
      case PegPlacement::kInHole:
        SKILL_THROW_UNLESS(p.hole >= 0 && p.hole < kHoleCount,
                           PegLabel(i) << " hole index must be 0..3, got " << p.hole);
        SKILL_THROW_UNLESS(occupant[p.hole] < 0, PegLabel(i) << " and " << PegLabel(occupant[p.hole])
                                                             << " are both in hole " << p.hole);
        occupant[p.hole] = i;
        break;
      case PegPlacement::kRemoved:
        break;
    }
  }
}

CellScene NominalScene() {
  CellScene s;
  s.base = PlanarPose{0.25, 0.12, 0.0};
  // A 2 x 2 block 0.08 m apart: gaps of at least 0.024 m between the turned squares, 0.03 m to the base.
  s.pegs[0] = PegOnTable(PlanarPose{0.31, -0.10, 0.10});
  s.pegs[1] = PegOnTable(PlanarPose{0.31, -0.18, -0.14});
  s.pegs[2] = PegOnTable(PlanarPose{0.23, -0.10, 0.05});
  s.pegs[3] = PegOnTable(PlanarPose{0.23, -0.18, -0.08});
  return s;
}

std::vector<std::string> LayoutViolations(const CellScene& scene, const Workspace& workspace) {
  scene.CheckInvariants();
  std::vector<std::string> out;
  for (int h = 0; h < kHoleCount; ++h) {
    CheckReach(HoleCentre(scene, h).head<2>(), "hole " + std::to_string(h), workspace, &out);
  }
  const Footprint base = BaseFootprint(scene);
  for (int i = 0; i < kPegCount; ++i) {
    const PegState& p = scene.pegs[i];
    if (p.placement != PegPlacement::kOnTable) continue;
    CheckReach(Eigen::Vector2d(p.pose.x, p.pose.y), PegLabel(i), workspace, &out);
    const Footprint f = PegFootprint(scene, i);
    const double to_base = FootprintGap(f, base);
    if (to_base < workspace.min_gap_m) {
      std::ostringstream s;
      s << PegLabel(i) << " is " << to_base << " m from the base, less than the gap " << workspace.min_gap_m;
      out.push_back(s.str());
    }
    for (int j = 0; j < i; ++j) {
      if (scene.pegs[j].placement != PegPlacement::kOnTable) continue;
      const double gap = FootprintGap(f, PegFootprint(scene, j));
      if (gap < workspace.min_gap_m) {
        std::ostringstream s;
        s << PegLabel(j) << " and " << PegLabel(i) << " are " << gap << " m apart, less than the gap "
          << workspace.min_gap_m;
        out.push_back(s.str());
      }
    }
  }
  return out;
}

Footprint BaseFootprint(const CellScene& scene) {
  return Rectangle(scene.base, scene.geometry.base_width_m / 2.0, scene.geometry.base_length_m / 2.0);
}

Footprint PegFootprint(const CellScene& scene, int peg) {
  const Eigen::Vector3d c = PegTopCentre(scene, peg);
  const double half = scene.geometry.peg_side_m / 2.0;
  return Rectangle(PlanarPose{c.x(), c.y(), PegYaw(scene, peg)}, half, half);
}

double FootprintGap(const Footprint& a, const Footprint& b) {
  // Separating-axis test over the edge normals of both; the largest separation decides overlap.
  double largest = -std::numeric_limits<double>::infinity();
  for (const Footprint* poly : {&a, &b}) {
    for (int e = 0; e < 4; ++e) {
      const Eigen::Vector2d edge = (*poly)[(e + 1) % 4] - (*poly)[e];
      const Eigen::Vector2d n = Eigen::Vector2d(edge.y(), -edge.x()).normalized();
      double a_min = std::numeric_limits<double>::infinity(), a_max = -a_min;
      double b_min = a_min, b_max = -a_min;
      for (int k = 0; k < 4; ++k) {
        a_min = std::min(a_min, n.dot(a[k]));
        a_max = std::max(a_max, n.dot(a[k]));
        b_min = std::min(b_min, n.dot(b[k]));
        b_max = std::max(b_max, n.dot(b[k]));
      }
      largest = std::max(largest, std::max(b_min - a_max, a_min - b_max));
    }
  }
  if (largest <= 0.0) return largest;
  // Disjoint convex polygons: the distance is attained between a vertex of one and an edge of the other.
  double d = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 4; ++k) {
    for (int e = 0; e < 4; ++e) {
      d = std::min(d, PointSegmentDistance(a[k], b[e], b[(e + 1) % 4]));
      d = std::min(d, PointSegmentDistance(b[k], a[e], a[(e + 1) % 4]));
    }
  }
  return d;
}

Eigen::Vector3d HoleCentre(const CellScene& scene, int hole) {
  SKILL_THROW_UNLESS(hole >= 0 && hole < kHoleCount, "hole index must be 0..3, got " << hole);
  const Eigen::Vector2d c = Eigen::Vector2d(scene.base.x, scene.base.y) +
                            Rotate(scene.base.yaw, Eigen::Vector2d(0.0, scene.geometry.hole_local_y_m[hole]));
  return Eigen::Vector3d(c.x(), c.y(), scene.geometry.seated_peg_top_z());
}

Eigen::Vector3d PegTopCentre(const CellScene& scene, int peg) {
  const char* name = PegName(peg);  // checks the index
  const PegState& p = scene.pegs[peg];
  switch (p.placement) {
    case PegPlacement::kOnTable:
      return Eigen::Vector3d(p.pose.x, p.pose.y, scene.geometry.table_peg_top_z());
    case PegPlacement::kHeld:
      return Eigen::Vector3d(p.pose.x, p.pose.y, p.top_z);
    case PegPlacement::kInHole:
      return HoleCentre(scene, p.hole);
    case PegPlacement::kRemoved:
      break;
  }
  SKILL_THROW_UNLESS(false, "peg " << peg << " (" << name << ") is removed from the scene: it has no top centre");
  return Eigen::Vector3d::Zero();
}

double PegYaw(const CellScene& scene, int peg) {
  const char* name = PegName(peg);
  const PegState& p = scene.pegs[peg];
  SKILL_THROW_UNLESS(p.placement != PegPlacement::kRemoved,
                     "peg " << peg << " (" << name << ") is removed from the scene: it has no yaw");
  return p.placement == PegPlacement::kInHole ? scene.base.yaw : p.pose.yaw;
}

std::vector<Operation> DefaultTask() { return {{0, 0}, {1, 1}, {2, 2}, {3, 3}}; }

void CheckTask(const CellScene& scene, const std::vector<Operation>& task) {
  scene.CheckInvariants();
  DemonstrationStates(scene, task);  // performs every check while building the states
}

std::vector<CellScene> DemonstrationStates(const CellScene& initial, const std::vector<Operation>& task) {
  initial.CheckInvariants();
  std::vector<CellScene> states{initial};
  CellScene s = initial;
  for (std::size_t i = 0; i < task.size(); ++i) {
    const Operation& op = task[i];
    SKILL_THROW_UNLESS(op.peg >= 0 && op.peg < kPegCount, "task operation " << i << " peg index must be 0..3, got "
                                                                            << op.peg);
    SKILL_THROW_UNLESS(op.hole >= 0 && op.hole < kHoleCount,
                       "task operation " << i << " hole index must be 0..3, got " << op.hole);
    SKILL_THROW_UNLESS(s.pegs[op.peg].placement == PegPlacement::kOnTable,
                       "task operation " << i << ": " << PegLabel(op.peg) << " is not on the table when its turn comes");
    for (int j = 0; j < kPegCount; ++j) {
      SKILL_THROW_UNLESS(!(s.pegs[j].placement == PegPlacement::kInHole && s.pegs[j].hole == op.hole),
                         "task operation " << i << ": hole " << op.hole << " is already taken by " << PegLabel(j));
    }
    s.pegs[op.peg] = PegRemoved();
    states.push_back(s);
    s.pegs[op.peg] = PegInHole(op.hole);
    states.push_back(s);
  }
  return states;
}

SceneTruth ComputeTruth(const CellScene& scene, const learning::CameraCalibration& calibration,
                        const std::vector<Operation>& task) {
  calibration.CheckInvariants();
  CheckTask(scene, task);
  SceneTruth t;
  t.base = scene.base;
  for (int i = 0; i < kPegCount; ++i) {
    PegTruth& p = t.pegs[i];
    p.placement = scene.pegs[i].placement;
    p.visible = p.placement != PegPlacement::kRemoved;
    if (!p.visible) {
      p.pose = PlanarPose{kNaN, kNaN, kNaN};
      p.top_centre.setConstant(kNaN);
      p.pixel.setConstant(kNaN);
      continue;
    }
    p.top_centre = PegTopCentre(scene, i);
    p.pose = PlanarPose{p.top_centre.x(), p.top_centre.y(), PegYaw(scene, i)};
    p.pixel = learning::ProjectToPixel(calibration, p.top_centre);
  }
  for (int h = 0; h < kHoleCount; ++h) {
    t.holes[h].centre = HoleCentre(scene, h);
    t.holes[h].pixel = learning::ProjectToPixel(calibration, t.holes[h].centre);
  }
  for (const Operation& op : task) {
    OperationTruth o;
    o.operation = op;
    o.pick_point = t.pegs[op.peg].top_centre;
    o.pick_pixel = t.pegs[op.peg].pixel;
    o.place_point = t.holes[op.hole].centre;
    o.place_pixel = t.holes[op.hole].pixel;
    o.pick_yaw = t.pegs[op.peg].pose.yaw;
    o.place_yaw = scene.base.yaw;
    t.operations.push_back(o);
  }
  return t;
}

CellScene DemonstrationScene(std::uint64_t seed) {
  CellScene s = NominalScene();
  s.lighting = RandomLighting(SplitMix64(seed ^ 0x44454D4FULL));  // "DEMO"
  return s;
}

const char* ExperimentDescription(int experiment) {
  switch (experiment) {
    case 1: return "reproduction: the demonstration's layout";
    case 2: return "pegs nudged 1-3 cm and turned 2-8 deg";
    case 3: return "base nudged 1-3 cm and turned 2-5 deg";
    case 4: return "pegs moved far (>= 6 cm) on their side of the base, any yaw";
    case 5: return "pegs moved far (>= 10 cm) anywhere reachable, any yaw";
    case 6: return "base moved 2-6 cm and turned 10-30 deg, pegs moved far anywhere, any yaw";
    default: break;
  }
  SKILL_THROW_UNLESS(false, "experiment number must be 1..6, got " << experiment);
  return "";
}

CellScene ExperimentScene(int experiment, std::uint64_t seed) {
  ExperimentDescription(experiment);  // checks the number
  std::mt19937_64 rng = StreamRng(seed, 0x455850ULL + static_cast<std::uint64_t>(experiment));  // "EXP"
  const CellScene nominal = NominalScene();
  const Workspace w;
  // Pegs moved far from their nominal places: any yaw, at least `min_move` away, optionally on the pegs' side.
  auto far_pegs = [&nominal, &w](double min_move, bool pegs_side_only) {
    return [&nominal, &w, min_move, pegs_side_only](int peg, std::mt19937_64& r) {
      const PlanarPose& was = nominal.pegs[peg].pose;
      for (int attempt = 0; attempt < kMaxPegDraws; ++attempt) {
        const PlanarPose p = DrawTablePose(r, w);
        const bool moved = std::hypot(p.x - was.x, p.y - was.y) >= min_move;
        // The nominal pegs lie on the base's -y side; keep them there, with room for a peg and the gap.
        const bool side = !pegs_side_only ||
                          p.y < nominal.base.y - nominal.geometry.base_length_m / 2.0 - 0.5 * nominal.geometry.peg_side_m;
        if (moved && side) return p;
      }
      return PlanarPose{-1.0, 0.0, 0.0};  // out of reach: PegFits rejects it and the layout is drawn afresh
    };
  };
  CellScene scene;
  switch (experiment) {
    case 1:
      scene = nominal;
      break;
    case 2:
      scene = DrawValidLayout(rng, [&](CellScene* s, std::mt19937_64& r) {
        return PlacePegs(s, r, w, [&](int peg, std::mt19937_64& rr) {
          const PlanarPose& was = nominal.pegs[peg].pose;
          const double distance = Uniform(rr, 0.01, 0.03);
          const double direction = Uniform(rr, -kPi, kPi);
          return PlanarPose{was.x + distance * std::cos(direction), was.y + distance * std::sin(direction),
                            was.yaw + SignedUniform(rr, 2.0 * kDeg, 8.0 * kDeg)};
        });
      });
      break;
    case 3:
      scene = DrawValidLayout(rng, [&](CellScene* s, std::mt19937_64& r) {
        const double distance = Uniform(r, 0.01, 0.03);
        const double direction = Uniform(r, -kPi, kPi);
        s->base = PlanarPose{nominal.base.x + distance * std::cos(direction),
                             nominal.base.y + distance * std::sin(direction),
                             nominal.base.yaw + SignedUniform(r, 2.0 * kDeg, 5.0 * kDeg)};
        return true;
      });
      break;
    case 4:
      scene = DrawValidLayout(rng, [&](CellScene* s, std::mt19937_64& r) {
        return PlacePegs(s, r, w, far_pegs(0.06, true));
      });
      break;
    case 5:
      scene = DrawValidLayout(rng, [&](CellScene* s, std::mt19937_64& r) {
        return PlacePegs(s, r, w, far_pegs(0.10, false));
      });
      break;
    case 6:
      scene = DrawValidLayout(rng, [&](CellScene* s, std::mt19937_64& r) {
        const double distance = Uniform(r, 0.02, 0.06);
        const double direction = Uniform(r, -kPi, kPi);
        s->base = PlanarPose{nominal.base.x + distance * std::cos(direction),
                             nominal.base.y + distance * std::sin(direction),
                             nominal.base.yaw + SignedUniform(r, 10.0 * kDeg, 30.0 * kDeg)};
        if (!HolesReachable(*s, w)) return false;
        return PlacePegs(s, r, w, far_pegs(0.10, false));
      });
      break;
    default:
      break;
  }
  scene.lighting = RandomLighting(rng());
  return scene;
}

CellScene RandomScene(std::uint64_t seed) {
  std::mt19937_64 rng = StreamRng(seed, 0x52414E444F4DULL);  // "RANDOM"
  const Workspace w;
  CellScene scene = DrawValidLayout(rng, [&w](CellScene* s, std::mt19937_64& r) {
    // The base centre from the reachable box; whether its holes are reachable decides.
    s->base = PlanarPose{Uniform(r, w.min_x_m, w.max_radius_m), Uniform(r, -w.max_radius_m, w.max_radius_m),
                         Uniform(r, -kPi, kPi)};
    if (!HolesReachable(*s, w)) return false;
    return PlacePegs(s, r, w, [&w](int, std::mt19937_64& rr) { return DrawTablePose(rr, w); });
  });
  scene.lighting = RandomLighting(rng());
  return scene;
}

learning::CameraCalibration TopDownKinectCalibration(double x0, double y0, double height_m, double table_z) {
  SKILL_THROW_UNLESS(std::isfinite(x0) && std::isfinite(y0) && std::isfinite(table_z),
                     "table centre and table_z must be finite, got (" << x0 << ", " << y0 << ", " << table_z << ")");
  SKILL_THROW_UNLESS(std::isfinite(height_m) && height_m > 0.0, "height_m must be > 0, got " << height_m);
  constexpr double kFocalPx = 1060.0;  // Kinect v2 colour camera, about 84 deg horizontal field of view
  learning::CameraCalibration c;
  c.width = 1920;
  c.height = 1080;
  c.camera_matrix << kFocalPx, 0.0, (c.width - 1) / 2.0,  //
      0.0, kFocalPx, (c.height - 1) / 2.0,                //
      0.0, 0.0, 1.0;
  c.distortion.setZero();
  // Columns are the camera axes in the base frame: x (image right) = -y, y (image down) = -x, z (optical) = -z.
  Eigen::Matrix3d r;
  r << 0.0, -1.0, 0.0,  //
      -1.0, 0.0, 0.0,   //
      0.0, 0.0, -1.0;
  c.base_T_camera = Eigen::Isometry3d::Identity();
  c.base_T_camera.linear() = r;
  c.base_T_camera.translation() = Eigen::Vector3d(x0, y0, table_z + height_m);
  c.table_z = table_z;
  return c;
}

learning::CameraCalibration SimulatedCameraCalibration() {
  learning::CameraCalibration c = TopDownKinectCalibration();
  c.distortion << 0.02, -0.01, 0.0, 0.0, 0.0;
  return c;
}

}  // namespace skill::sim
