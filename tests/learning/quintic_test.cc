#include "learning/quintic.h"

#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

const Eigen::Vector3d kStart(0.30, -0.10, 0.05);
const Eigen::Vector3d kGoal(0.15, 0.20, 0.02);

// Verifies the profile against hand-computed values of 10u^3 - 15u^4 + 6u^5.
TEST(QuinticTest, ProfileValues) {
  EXPECT_DOUBLE_EQ(QuinticProfile(0.0), 0.0);
  EXPECT_DOUBLE_EQ(QuinticProfile(1.0), 1.0);
  EXPECT_DOUBLE_EQ(QuinticProfile(0.5), 0.5);
  EXPECT_NEAR(QuinticProfile(0.25), 0.103515625, 1e-15);
  EXPECT_NEAR(QuinticProfile(0.75), 1.0 - 0.103515625, 1e-15);  // symmetric about the midpoint
}

// Verifies that the samples hit start and goal exactly and lie on the straight segment between them.
TEST(QuinticTest, EndpointsAndPath) {
  const Positions x = QuinticRestToRest(kStart, kGoal, 100);
  ASSERT_EQ(x.rows(), 100);
  EXPECT_TRUE(MatrixNear(x.row(0), kStart.transpose(), 0.0));
  EXPECT_TRUE(MatrixNear(x.row(99), kGoal.transpose(), 0.0));
  const Eigen::RowVector3d direction = (kGoal - kStart).normalized().transpose();
  for (Eigen::Index k = 0; k < x.rows(); ++k) {
    const Eigen::RowVector3d offset = x.row(k) - kStart.transpose();
    EXPECT_NEAR((offset - offset.dot(direction) * direction).norm(), 0.0, 1e-15) << "sample " << k;
  }
}

// Verifies the rest-to-rest boundary conditions by finite differences on a fine grid (h = 1e-3 of the
// motion): velocity (second-order one-sided) and acceleration (four-point one-sided) vanish at both ends,
// and the midpoint speed is the closed form 15/8 of the displacement per unit time.
TEST(QuinticTest, BoundaryVelocityAndAccelerationAreZero) {
  const Eigen::Index steps = 1001;
  const double h = 1.0 / (steps - 1);
  const Positions x = QuinticRestToRest(kStart, kGoal, steps);
  const double delta = (kGoal - kStart).norm();
  auto velocity_start = (-3.0 * x.row(0) + 4.0 * x.row(1) - x.row(2)) / (2.0 * h);
  auto velocity_end = (3.0 * x.row(steps - 1) - 4.0 * x.row(steps - 2) + x.row(steps - 3)) / (2.0 * h);
  auto acceleration_start = (2.0 * x.row(0) - 5.0 * x.row(1) + 4.0 * x.row(2) - x.row(3)) / (h * h);
  auto acceleration_end =
      (2.0 * x.row(steps - 1) - 5.0 * x.row(steps - 2) + 4.0 * x.row(steps - 3) - x.row(steps - 4)) / (h * h);
  // Truncation errors: 20 h^2 delta for the velocity, O(h^2) for the acceleration; rounding of x ~ 1e-16 / h^2.
  EXPECT_LT(velocity_start.norm(), 1e-4 * delta);
  EXPECT_LT(velocity_end.norm(), 1e-4 * delta);
  EXPECT_LT(acceleration_start.norm(), 1e-3 * delta);
  EXPECT_LT(acceleration_end.norm(), 1e-3 * delta);
  const Eigen::Index mid = steps / 2;
  const Eigen::RowVector3d velocity_mid = (x.row(mid + 1) - x.row(mid - 1)) / (2.0 * h);
  EXPECT_NEAR(velocity_mid.norm(), 1.875 * delta, 1e-5 * delta);
  // The velocity is zero only at the ends: a sample inside moves.
  EXPECT_GT((x.row(2) - x.row(1)).norm(), 0.0);
}

// Verifies that the profile is a closed-form fifth-order polynomial in the step index: its fifth
// differences are the constant 5! * 6 * h^5 * (goal - start) and its sixth differences vanish.
TEST(QuinticTest, IsFifthOrderPolynomial) {
  const Eigen::Index steps = 21;
  const double h = 1.0 / (steps - 1);
  const Positions x = QuinticRestToRest(kStart, kGoal, steps);
  const Eigen::RowVector3d expected = 720.0 * std::pow(h, 5) * (kGoal - kStart).transpose();
  for (Eigen::Index k = 0; k + 5 < steps; ++k) {
    const Eigen::RowVector3d fifth =
        x.row(k + 5) - 5 * x.row(k + 4) + 10 * x.row(k + 3) - 10 * x.row(k + 2) + 5 * x.row(k + 1) - x.row(k);
    EXPECT_TRUE(MatrixNear(fifth, expected, 1e-13)) << "at " << k;
    if (k + 6 < steps) {
      const Eigen::RowVector3d sixth = x.row(k + 6) - 6 * x.row(k + 5) + 15 * x.row(k + 4) - 20 * x.row(k + 3) +
                                       15 * x.row(k + 2) - 6 * x.row(k + 1) + x.row(k);
      EXPECT_LT(sixth.cwiseAbs().maxCoeff(), 1e-13) << "at " << k;
    }
  }
}

// Verifies that two steps give just the endpoints and start == goal stays put.
TEST(QuinticTest, DegenerateCases) {
  const Positions two = QuinticRestToRest(kStart, kGoal, 2);
  EXPECT_TRUE(MatrixNear(two.row(0), kStart.transpose(), 0.0));
  EXPECT_TRUE(MatrixNear(two.row(1), kGoal.transpose(), 0.0));
  const Positions still = QuinticRestToRest(kStart, kStart, 10);
  EXPECT_TRUE(MatrixNear(still, kStart.transpose().replicate(10, 1), 0.0));
}

// Verifies that too few steps and non-finite points throw LearningError naming the value.
TEST(QuinticTest, RejectsBadInput) {
  try {
    QuinticRestToRest(kStart, kGoal, 1);
    ADD_FAILURE() << "no throw";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("steps must be >= 2, got 1"), std::string::npos) << e.what();
  }
  const Eigen::Vector3d bad(0.0, std::numeric_limits<double>::quiet_NaN(), 0.0);
  EXPECT_THROW(QuinticRestToRest(bad, kGoal, 10), LearningError);
  EXPECT_THROW(QuinticRestToRest(kStart, bad, 10), LearningError);
}

}  // namespace
}  // namespace skill::learning
