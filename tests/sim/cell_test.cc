#include "sim/cell.h"

#include <gtest/gtest.h>

#include <cmath>
#include <sstream>
#include <cstdint>
#include <string>
#include <vector>

#include "core/angles.h"
#include "vision/camera.h"
#include "tests/test_util.h"

namespace skill::sim {
namespace {

using ::skill::testing::ExpectThrowNaming;
using ::skill::testing::MatrixNear;

using skill::core::kPi;
constexpr double kDeg = kPi / 180.0;

std::string Describe(const CellScene& s) {
  std::ostringstream out;
  out << "base (" << s.base.x << ", " << s.base.y << ", " << s.base.yaw << ")";
  for (int i = 0; i < kPegCount; ++i) {
    out << "; peg " << i << " (" << s.pegs[i].pose.x << ", " << s.pegs[i].pose.y << ", " << s.pegs[i].pose.yaw << ")";
  }
  return out.str();
}

// The workspace rules, checked from first principles (not through LayoutViolations): every hole and table peg
// within reach, table pegs clear of each other and of the base.
void ExpectReachableAndClear(const CellScene& s) {
  const Workspace w;
  for (int h = 0; h < kHoleCount; ++h) {
    const Eigen::Vector3d c = HoleCentre(s, h);
    EXPECT_GE(c.head<2>().norm(), w.min_radius_m - 1e-12) << "hole " << h << ": " << Describe(s);
    EXPECT_LE(c.head<2>().norm(), w.max_radius_m + 1e-12) << "hole " << h << ": " << Describe(s);
    EXPECT_GE(c.x(), w.min_x_m) << "hole " << h << ": " << Describe(s);
  }
  for (int i = 0; i < kPegCount; ++i) {
    ASSERT_EQ(s.pegs[i].placement, PegPlacement::kOnTable);
    const Eigen::Vector2d c(s.pegs[i].pose.x, s.pegs[i].pose.y);
    EXPECT_GE(c.norm(), w.min_radius_m) << "peg " << i << ": " << Describe(s);
    EXPECT_LE(c.norm(), w.max_radius_m) << "peg " << i << ": " << Describe(s);
    EXPECT_GE(c.x(), w.min_x_m) << "peg " << i << ": " << Describe(s);
    EXPECT_GE(FootprintGap(PegFootprint(s, i), BaseFootprint(s)), w.min_gap_m) << "peg " << i << ": " << Describe(s);
    for (int j = 0; j < i; ++j) {
      EXPECT_GE(FootprintGap(PegFootprint(s, i), PegFootprint(s, j)), w.min_gap_m)
          << "pegs " << j << ", " << i << ": " << Describe(s);
    }
  }
}

bool Contains(const std::vector<std::string>& lines, const std::string& needle) {
  for (const std::string& line : lines) {
    if (line.find(needle) != std::string::npos) return true;
  }
  return false;
}

bool SameLayout(const CellScene& a, const CellScene& b) {
  if (a.base.x != b.base.x || a.base.y != b.base.y || a.base.yaw != b.base.yaw) return false;
  for (int i = 0; i < kPegCount; ++i) {
    if (a.pegs[i].placement != b.pegs[i].placement || a.pegs[i].pose.x != b.pegs[i].pose.x ||
        a.pegs[i].pose.y != b.pegs[i].pose.y || a.pegs[i].pose.yaw != b.pegs[i].pose.yaw) {
      return false;
    }
  }
  return true;
}

TEST(CellGeometryTest, DerivedHeightsFollowTheBrief) {
  // Verifies the cell's dimensions: 0.052 m holes (0.002 clearance), floor at 0.005 m, seated top at 0.055 m.
  const CellGeometry g;
  EXPECT_DOUBLE_EQ(g.hole_side_m(), 0.052);
  EXPECT_NEAR(g.hole_floor_z(), 0.005, 1e-15);
  EXPECT_NEAR(g.seated_peg_top_z(), 0.055, 1e-15);
  EXPECT_DOUBLE_EQ(g.table_peg_top_z(), 0.050);
  EXPECT_DOUBLE_EQ(g.base_top_z(), 0.030);
  g.CheckInvariants();
}

TEST(CellGeometryTest, RejectsImpossibleGeometryNamingTheField) {
  // Verifies that CheckInvariants names the field of a geometry that cannot be built.
  CellGeometry g;
  g.hole_depth_m = 0.04;
  ExpectThrowNaming([&] { g.CheckInvariants(); }, "hole_depth_m");
  g = CellGeometry();
  g.hole_local_y_m[1] = -0.09;
  ExpectThrowNaming([&] { g.CheckInvariants(); }, "overlap");
  g = CellGeometry();
  g.hole_local_y_m[3] = 0.15;
  ExpectThrowNaming([&] { g.CheckInvariants(); }, "hole_local_y_m[3]");
  g = CellGeometry();
  g.peg_side_m = -0.05;
  ExpectThrowNaming([&] { g.CheckInvariants(); }, "peg_side_m");
}

TEST(CellSceneTest, NominalLayoutIsTheDemonstrationsAndValid) {
  // Verifies the nominal layout: base at (0.25, 0.12) yaw 0, pegs in a 2 x 2 block 0.08 apart with distinct
  // small yaws, and every reach and gap rule kept.
  const CellScene s = NominalScene();
  EXPECT_EQ(s.base.x, 0.25);
  EXPECT_EQ(s.base.y, 0.12);
  EXPECT_EQ(s.base.yaw, 0.0);
  EXPECT_TRUE(LayoutViolations(s).empty());
  ExpectReachableAndClear(s);
  EXPECT_NEAR(s.pegs[0].pose.x - s.pegs[2].pose.x, 0.08, 1e-12);
  EXPECT_NEAR(s.pegs[0].pose.y - s.pegs[1].pose.y, 0.08, 1e-12);
  for (int i = 0; i < kPegCount; ++i) {
    EXPECT_LT(std::abs(s.pegs[i].pose.yaw), 10.0 * kDeg);
    for (int j = 0; j < i; ++j) EXPECT_NE(s.pegs[i].pose.yaw, s.pegs[j].pose.yaw);
  }
}

TEST(CellSceneTest, HoleCentresTurnWithTheBase) {
  // Verifies hole centres in the base frame at yaw 0 and after a quarter turn, at the seated top's height.
  CellScene s = NominalScene();
  EXPECT_TRUE(MatrixNear(HoleCentre(s, 0), Eigen::Vector3d(0.25, 0.12 - 0.1125, 0.055), 1e-12));
  EXPECT_TRUE(MatrixNear(HoleCentre(s, 3), Eigen::Vector3d(0.25, 0.12 + 0.1125, 0.055), 1e-12));
  s.base.yaw = kPi / 2.0;  // local +y now points along base -x
  EXPECT_TRUE(MatrixNear(HoleCentre(s, 0), Eigen::Vector3d(0.25 + 0.1125, 0.12, 0.055), 1e-12));
  EXPECT_TRUE(MatrixNear(HoleCentre(s, 2), Eigen::Vector3d(0.25 - 0.0375, 0.12, 0.055), 1e-12));
  s.pegs[1] = PegInHole(2);
  EXPECT_TRUE(MatrixNear(PegTopCentre(s, 1), HoleCentre(s, 2), 0.0));
  EXPECT_EQ(PegYaw(s, 1), s.base.yaw);
  s.pegs[2] = PegRemoved();
  ExpectThrowNaming([&] { PegTopCentre(s, 2); }, "removed");
  ExpectThrowNaming([&] { HoleCentre(s, 4); }, "hole index");
}

TEST(CellSceneTest, FootprintGapIsTheDistanceOrMinusThePenetration) {
  // Verifies FootprintGap on squares side by side, diagonal from each other, and overlapping.
  CellScene s = NominalScene();
  s.pegs[0] = PegOnTable(PlanarPose{0.30, 0.00, 0.0});
  s.pegs[1] = PegOnTable(PlanarPose{0.30, 0.08, 0.0});   // 0.03 apart along y
  s.pegs[2] = PegOnTable(PlanarPose{0.38, 0.08, 0.0});   // corner to corner: 0.03 along x and y from peg 0
  s.pegs[3] = PegOnTable(PlanarPose{0.30, 0.04, 0.0});   // overlaps peg 0 by 0.01 along y
  EXPECT_NEAR(FootprintGap(PegFootprint(s, 0), PegFootprint(s, 1)), 0.03, 1e-12);
  EXPECT_NEAR(FootprintGap(PegFootprint(s, 0), PegFootprint(s, 2)), std::hypot(0.03, 0.03), 1e-12);
  EXPECT_NEAR(FootprintGap(PegFootprint(s, 0), PegFootprint(s, 3)), -0.01, 1e-12);
  // A 45-degree turn brings a corner 0.025 (sqrt 2 - 1) closer.
  s.pegs[1].pose.yaw = kPi / 4.0;
  EXPECT_NEAR(FootprintGap(PegFootprint(s, 0), PegFootprint(s, 1)), 0.03 - 0.025 * (std::sqrt(2.0) - 1.0), 1e-12);
}

TEST(CellSceneTest, LayoutViolationsNameTheRuleBroken) {
  // Verifies that LayoutViolations reports unreachable pegs, pegs too close to each other and to the base.
  CellScene s = NominalScene();
  s.pegs[1].pose = PlanarPose{0.35, -0.20, 0.0};  // radius 0.403
  std::vector<std::string> v = LayoutViolations(s);
  ASSERT_EQ(v.size(), 1u);
  EXPECT_NE(v[0].find("peg 1 (orange)"), std::string::npos) << v[0];
  EXPECT_NE(v[0].find("radius"), std::string::npos) << v[0];
  s = NominalScene();
  s.pegs[3].pose = PlanarPose{0.24, -0.145, 0.0};  // overlaps peg 2
  v = LayoutViolations(s);
  EXPECT_TRUE(Contains(v, "peg 2 (green) and peg 3 (red) are -")) << ::testing::PrintToString(v);
  s = NominalScene();
  s.pegs[0].pose = PlanarPose{0.31, -0.075, 0.0};  // its edge at y = -0.05, the base's at -0.04: gap 0.01
  v = LayoutViolations(s);
  ASSERT_EQ(v.size(), 1u);
  EXPECT_NE(v[0].find("from the base"), std::string::npos) << v[0];
  s = NominalScene();
  s.pegs[1].pose = PlanarPose{0.10, 0.25, 0.0};  // within reach, but only on the right elbow branch
  v = LayoutViolations(s);
  ASSERT_EQ(v.size(), 1u) << ::testing::PrintToString(v);
  EXPECT_NE(v[0].find("on the left elbow branch"), std::string::npos) << v[0];
  EXPECT_NEAR(LeftElbowJ1(Eigen::Vector2d(0.4, 0.0)), 0.0, 1e-12);
  // Valid means reachable and not overlapping (issue 14): no rule about the paths between the task's points, so
  // a nominal layout stays valid however narrow a J1 margin the legs would have needed.
  s = NominalScene();
  Workspace no_centre_margin;
  no_centre_margin.j1_margin_rad = 0.0;
  EXPECT_TRUE(LayoutViolations(s, no_centre_margin).empty());
  s = NominalScene();
  s.base = PlanarPose{0.10, 0.12, 0.0};  // holes at x = 0.10 but radius down to 0.10
  v = LayoutViolations(s);
  EXPECT_FALSE(v.empty());
}

TEST(CellSceneTest, DemonstrationStatesFollowTheKeyframeConvention) {
  // Verifies the 2n + 1 states: [2i + 1] without operation i's peg, [2i + 2] with it seated in its hole.
  const CellScene initial = NominalScene();
  const std::vector<Operation> task = DefaultTask();
  const std::vector<CellScene> states = DemonstrationStates(initial, task);
  ASSERT_EQ(states.size(), 9u);
  EXPECT_TRUE(SameLayout(states[0], initial));
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(states[2 * i + 1].pegs[i].placement, PegPlacement::kRemoved);
    EXPECT_EQ(states[2 * i + 2].pegs[i].placement, PegPlacement::kInHole);
    EXPECT_EQ(states[2 * i + 2].pegs[i].hole, i);
    for (int j = i + 1; j < 4; ++j) EXPECT_EQ(states[2 * i + 2].pegs[j].placement, PegPlacement::kOnTable);
  }
  // Another order and another assignment of holes.
  const std::vector<CellScene> swapped = DemonstrationStates(initial, {{2, 0}, {0, 2}});
  ASSERT_EQ(swapped.size(), 5u);
  EXPECT_EQ(swapped[2].pegs[2].hole, 0);
  EXPECT_EQ(swapped[4].pegs[0].hole, 2);
  ExpectThrowNaming([&] { DemonstrationStates(initial, {{0, 0}, {0, 1}}); }, "not on the table");
  ExpectThrowNaming([&] { DemonstrationStates(initial, {{0, 1}, {2, 1}}); }, "already taken");
  ExpectThrowNaming([&] { DemonstrationStates(initial, {{4, 1}}); }, "peg index");
}

TEST(CellSceneTest, TruthProjectsTheTopCentres) {
  // Verifies the truth of the nominal scene through the undistorted top-down camera, against the pinhole
  // model worked by hand: u = cx + f (-y) / (1 - z), v = cy - f (x - 0.25) / (1 - z).
  const learning::CameraCalibration c = sim::TopDownKinectCalibration();
  const CellScene s = NominalScene();
  const SceneTruth t = ComputeTruth(s, c);
  auto expected = [](const Eigen::Vector3d& p) {
    return Eigen::Vector2d(959.5 + 1060.0 * (-p.y()) / (1.0 - p.z()), 539.5 - 1060.0 * (p.x() - 0.25) / (1.0 - p.z()));
  };
  for (int i = 0; i < kPegCount; ++i) {
    EXPECT_TRUE(t.pegs[i].visible);
    EXPECT_TRUE(MatrixNear(t.pegs[i].top_centre, Eigen::Vector3d(s.pegs[i].pose.x, s.pegs[i].pose.y, 0.05), 0.0));
    EXPECT_TRUE(MatrixNear(t.pegs[i].pixel, expected(t.pegs[i].top_centre), 1e-9));
  }
  EXPECT_TRUE(MatrixNear(t.pegs[0].pixel, Eigen::Vector2d(959.5 + 106.0 / 0.95, 539.5 - 63.6 / 0.95), 1e-9));
  ASSERT_EQ(t.operations.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const OperationTruth& o = t.operations[i];
    EXPECT_EQ(o.operation.peg, i);
    EXPECT_EQ(o.operation.hole, i);
    EXPECT_TRUE(MatrixNear(o.pick_point, t.pegs[i].top_centre, 0.0));
    EXPECT_TRUE(MatrixNear(o.place_point, HoleCentre(s, i), 0.0));
    EXPECT_TRUE(MatrixNear(o.place_pixel, expected(o.place_point), 1e-9));
    EXPECT_EQ(o.pick_yaw, s.pegs[i].pose.yaw);
    EXPECT_EQ(o.place_yaw, 0.0);
  }
  // A removed peg has no pixel, and cannot be picked.
  CellScene lifted = s;
  lifted.pegs[2] = PegRemoved();
  const SceneTruth tl = ComputeTruth(lifted, c, {{0, 0}});
  EXPECT_FALSE(tl.pegs[2].visible);
  EXPECT_TRUE(std::isnan(tl.pegs[2].pixel.x()));
  ExpectThrowNaming([&] { ComputeTruth(lifted, c); }, "not on the table");
}

TEST(CellSceneTest, ExperimentsChangeWhatThePaperChanged) {
  // Verifies each experiment's kind and size of change from the demonstration's layout, the workspace rules,
  // and determinism in the seed, over several seeds.
  const CellScene nominal = NominalScene();
  const int seeds = ::skill::testing::PropertyCount(20);
  const std::uint64_t first = ::skill::testing::PropertySeed(1);
  for (std::uint64_t seed = first; seed < first + static_cast<std::uint64_t>(seeds); ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    for (int e = 1; e <= 6; ++e) {
      SCOPED_TRACE("experiment " + std::to_string(e));
      const CellScene s = ExperimentScene(e, seed);
      EXPECT_TRUE(LayoutViolations(s).empty());
      ExpectReachableAndClear(s);
      EXPECT_TRUE(SameLayout(s, ExperimentScene(e, seed)));
      const double base_move = std::hypot(s.base.x - nominal.base.x, s.base.y - nominal.base.y);
      const double base_turn = std::abs(WrapAngle(s.base.yaw - nominal.base.yaw));
      for (int i = 0; i < kPegCount; ++i) {
        const PlanarPose& p = s.pegs[i].pose;
        const PlanarPose& was = nominal.pegs[i].pose;
        const double move = std::hypot(p.x - was.x, p.y - was.y);
        const double turn = std::abs(WrapAngle(p.yaw - was.yaw));
        switch (e) {
          case 1:
          case 3:
            EXPECT_EQ(move, 0.0);
            EXPECT_EQ(turn, 0.0);
            break;
          case 2:
            EXPECT_GE(move, 0.01 - 1e-12);
            EXPECT_LE(move, 0.03 + 1e-12);
            EXPECT_GE(turn, 2.0 * kDeg - 1e-12);
            EXPECT_LE(turn, 8.0 * kDeg + 1e-12);
            break;
          case 4:
            EXPECT_GE(move, 0.06);
            EXPECT_LT(p.y, nominal.base.y - 0.16);  // on the pegs' side of the base
            break;
          default:
            EXPECT_GE(move, 0.10);
            break;
        }
      }
      switch (e) {
        case 3:
          EXPECT_GE(base_move, 0.01 - 1e-12);
          EXPECT_LE(base_move, 0.03 + 1e-12);
          EXPECT_GE(base_turn, 2.0 * kDeg - 1e-12);
          EXPECT_LE(base_turn, 5.0 * kDeg + 1e-12);
          break;
        case 6:
          EXPECT_GE(base_move, 0.02 - 1e-12);
          EXPECT_LE(base_move, 0.06 + 1e-12);
          EXPECT_GE(base_turn, 10.0 * kDeg - 1e-12);
          EXPECT_LE(base_turn, 30.0 * kDeg + 1e-12);
          break;
        default:
          EXPECT_EQ(base_move, 0.0);
          EXPECT_EQ(base_turn, 0.0);
          break;
      }
    }
    // Experiment 1 is the demonstration's layout under another lighting draw.
    EXPECT_NE(ExperimentScene(1, seed).lighting.noise_seed, DemonstrationScene(seed).lighting.noise_seed);
  }
  EXPECT_FALSE(SameLayout(ExperimentScene(5, 1), ExperimentScene(5, 2)));
  ExpectThrowNaming([] { ExperimentScene(7, 1); }, "experiment number");
}

TEST(CellSceneTest, RandomScenesAreValidVariedAndDeterministic) {
  // Verifies the workspace rules on random scenes, that they are deterministic in the seed, and that they use
  // the whole range of base yaws.
  const int count = ::skill::testing::PropertyCount(100);
  const std::uint64_t first = ::skill::testing::PropertySeed(1);
  int turned_over = 0;  // bases turned by more than 90 degrees
  for (int k = 0; k < count; ++k) {
    const std::uint64_t seed = first + static_cast<std::uint64_t>(k);
    SCOPED_TRACE("seed " + std::to_string(seed));
    const CellScene s = RandomScene(seed);
    ExpectReachableAndClear(s);
    EXPECT_TRUE(LayoutViolations(s).empty());
    EXPECT_TRUE(SameLayout(s, RandomScene(seed)));
    if (std::abs(s.base.yaw) > kPi / 2.0) ++turned_over;
  }
  if (count >= 50) {
    EXPECT_GT(turned_over, count / 10);
  }
  EXPECT_FALSE(SameLayout(RandomScene(first), RandomScene(first + 1)));
}

TEST(CellSceneTest, LightingDrawsStayInTheirRanges) {
  // Verifies RandomLighting's and JitterLighting's ranges and their determinism.
  for (std::uint64_t seed = 0; seed < 50; ++seed) {
    const Lighting l = RandomLighting(seed, 0.12, 0.25);
    EXPECT_GE(l.gain, 0.88);
    EXPECT_LE(l.gain, 1.12);
    EXPECT_LE(l.gradient_per_m.norm(), 0.25);
    EXPECT_EQ(l.noise_sigma, 2.0);
    EXPECT_EQ(l.noise_seed, RandomLighting(seed, 0.12, 0.25).noise_seed);
    const Lighting j = JitterLighting(l, seed, 0.015, 0.02);
    EXPECT_LE(std::abs(j.gain / l.gain - 1.0), 0.015 + 1e-12);
    EXPECT_LE((j.gradient_per_m - l.gradient_per_m).cwiseAbs().maxCoeff(), 0.02 + 1e-12);
    EXPECT_NE(j.noise_seed, l.noise_seed);
  }
  EXPECT_NE(RandomLighting(1).noise_seed, RandomLighting(2).noise_seed);
}

TEST(CellSceneTest, WrapAngleMapsIntoHalfOpenInterval) {
  // Verifies WrapAngle's range (-pi, pi].
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), kPi);
  EXPECT_NEAR(WrapAngle(3.0 * kPi / 2.0), -kPi / 2.0, 1e-15);
  EXPECT_NEAR(WrapAngle(-7.0), -7.0 + 2.0 * kPi, 1e-15);
  EXPECT_EQ(WrapAngle(0.25), 0.25);
}

}  // namespace
}  // namespace skill::sim
