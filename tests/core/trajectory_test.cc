#include "core/trajectory.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

Trajectory Line(int n) {
  Trajectory tr;
  tr.t = Eigen::VectorXd::LinSpaced(n, 0.0, (n - 1) / 15.0);
  tr.x.resize(n, 3);
  for (int i = 0; i < n; ++i) tr.x.row(i) << 0.01 * i, -0.02 * i, 0.1;
  return tr;
}

// Verifies that a camera-frame trajectory maps into the base frame through the rigid transform, and back
// through its inverse.
TEST(TrajectoryTest, TransformsBetweenFrames) {
  RigidTransform base_camera;
  base_camera.to_from = Eigen::Translation3d(0.3, -0.1, 0.9) * Eigen::AngleAxisd(core::kPi, Eigen::Vector3d::UnitX());
  const Trajectory camera = Line(5);
  const Trajectory base = Transformed(camera, base_camera);
  for (int i = 0; i < 5; ++i) {
    const Eigen::Vector3d p = camera.x.row(i).transpose();
    EXPECT_TRUE(skill::testing::MatrixNear(base.x.row(i).transpose(), Eigen::Vector3d(0.3 + p.x(), -0.1 - p.y(), 0.9 - p.z()), 1e-12));
  }
  EXPECT_TRUE(skill::testing::MatrixNear(Transformed(base, base_camera.Inverse()).x, camera.x, 1e-12));
  EXPECT_EQ(base.t, camera.t);
}

// Verifies that invalid trajectories are refused with the sample and value named.
TEST(TrajectoryTest, ValidationNamesSampleAndValue) {
  Trajectory tr = Line(5);
  EXPECT_NO_THROW(ValidateTrajectory(tr, 2, "ok"));
  tr.x(3, 1) = std::numeric_limits<double>::quiet_NaN();
  try {
    ValidateTrajectory(tr, 2, "demo.csv");
    FAIL();
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("demo.csv: sample 3: y"), std::string::npos) << e.what();
  }
  tr = Line(5);
  tr.t(2) = tr.t(1);
  EXPECT_THROW(ValidateTrajectory(tr), LearningError);
  EXPECT_THROW(ValidateTrajectory(Line(1), 2), LearningError);
  tr = Line(5);
  tr.t.conservativeResize(4);
  EXPECT_THROW(ValidateTrajectory(tr), LearningError);
}

}  // namespace
}  // namespace skill::learning
