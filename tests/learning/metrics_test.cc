#include "learning/metrics.h"

#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "tests/test_util.h"

#include "core/error.h"

namespace skill::learning {
namespace {

using skill::testing::ExpectThrowNaming;

Positions Curve(Eigen::Index n) {
  Positions x(n, 3);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double s = static_cast<double>(i) / static_cast<double>(n - 1);
    x.row(i) << 0.3 * s, 0.1 * std::sin(core::kPi * s), 0.05 * s * s;
  }
  return x;
}

// Verifies that a trajectory is perfectly similar (eq. 13 = 1) to itself and to a scaled, shifted copy.
TEST(SimilarityTest, IdenticalAndScaledCopiesGiveOne) {
  const Positions x = Curve(50);
  EXPECT_NEAR(Similarity(x, x), 1.0, 1e-14);
  const Positions scaled = (2.5 * x).rowwise() + Eigen::RowVector3d(1.0, -2.0, 0.5);
  EXPECT_NEAR(Similarity(scaled, x), 1.0, 1e-14);
}

// Verifies that negating every displacement (the path mirrored through its start, or a straight line
// traversed backwards) gives -1: eq. 13 is the raw mean of cosines, not rescaled to [0, 1].
TEST(SimilarityTest, ReversedGivesMinusOne) {
  const Positions x = Curve(50);
  const Positions mirrored = (-x).rowwise() + 2.0 * x.row(0);
  EXPECT_NEAR(Similarity(mirrored, x), -1.0, 1e-14);
  Positions line(10, 3), backwards(10, 3);
  for (int i = 0; i < 10; ++i) line.row(i) << 0.1 * i, 0.2 * i, -0.05 * i;
  for (int i = 0; i < 10; ++i) backwards.row(i) = line.row(9 - i);
  EXPECT_NEAR(Similarity(backwards, line), -1.0, 1e-14);
}

// Verifies the cosine of known angles: perpendicular steps give 0, 60 degrees give 0.5.
TEST(SimilarityTest, KnownAngles) {
  Positions a(2, 3), b(2, 3), c(2, 3);
  a << 0, 0, 0, 1, 0, 0;
  b << 0, 0, 0, 0, 3, 0;
  c << 0, 0, 0, 0.5, std::sqrt(3.0) / 2.0, 0;
  EXPECT_NEAR(Similarity(a, b), 0.0, 1e-15);
  EXPECT_NEAR(Similarity(a, c), 0.5, 1e-15);
  // Mean over the T - 1 = 2 steps: one aligned (1), one perpendicular (0).
  Positions d(3, 3), e(3, 3);
  d << 0, 0, 0, 1, 0, 0, 2, 0, 0;
  e << 0, 0, 0, 1, 0, 0, 1, 1, 0;
  EXPECT_NEAR(Similarity(d, e), 0.5, 1e-15);
}

// Verifies the epsilon rule: a step at rest in both counts 1, at rest in exactly one counts 0.
TEST(SimilarityTest, ZeroDisplacementRule) {
  Positions moving(3, 3), pausing(3, 3), other(3, 3);
  moving << 0, 0, 0, 1, 0, 0, 2, 0, 0;
  pausing << 0, 0, 0, 1, 0, 0, 1, 0, 0;                  // second step at rest
  other << 5, 5, 5, 7, 5, 5, 7, 5, 5;                    // second step at rest too
  EXPECT_NEAR(Similarity(pausing, other), 1.0, 1e-15);   // (1 + 1) / 2
  EXPECT_NEAR(Similarity(pausing, moving), 0.5, 1e-15);  // (1 + 0) / 2
  EXPECT_NEAR(Similarity(moving, pausing), 0.5, 1e-15);
  // Below epsilon counts as rest: a 1e-6 m jitter against a pause, with epsilon 1e-5.
  Positions jitter = pausing;
  jitter(2, 1) += 1e-6;
  EXPECT_NEAR(Similarity(jitter, other, 1e-5), 1.0, 1e-15);
  EXPECT_NEAR(Similarity(jitter, other, 1e-7), 0.5, 1e-15);
  // epsilon = 0: only exact zeros rest.
  EXPECT_NEAR(Similarity(pausing, other, 0.0), 1.0, 1e-15);
}

// Verifies that Similarity rejects mismatched, too short or non-finite input and a negative epsilon.
TEST(SimilarityTest, RejectsBadInput) {
  const Positions x = Curve(10);
  ExpectThrowNaming([&] { Similarity(x, Curve(11)); }, "10 samples but reference has 11");
  ExpectThrowNaming([&] { Similarity(x.topRows(1), x.topRows(1)); }, "1 samples, at least 2");
  Positions bad = x;
  bad(3, 2) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { Similarity(bad, x); }, "generated sample 3: z is not finite");
  ExpectThrowNaming([&] { Similarity(x, bad); }, "reference sample 3: z is not finite");
  ExpectThrowNaming([&] { Similarity(x, x, -1.0); }, "epsilon must be >= 0 m, got -1");
}

// Verifies that a straight line at constant speed and a quadratic have zero third differences (eq. 14).
TEST(SmoothnessTest, LineAndQuadraticAreZero) {
  Positions line(40, 3), quadratic(40, 3);
  for (int i = 0; i < 40; ++i) {
    const double s = 0.01 * i;
    line.row(i) << 0.2 + s, -0.1 + 2.0 * s, 0.05 - 0.5 * s;
    quadratic.row(i) << s * s, -3.0 * s * s + s, 0.5 * s * s;
  }
  EXPECT_NEAR(Smoothness(line), 0.0, 1e-15);
  EXPECT_NEAR(Smoothness(quadratic), 0.0, 1e-15);
}

// Verifies the known value for a cubic x_k = a (k h)^3: every third difference is 6 a h^3.
TEST(SmoothnessTest, CubicHasKnownValue) {
  const Eigen::RowVector3d a(1.0, -2.0, 0.5);
  const double h = 0.1;
  Positions cubic(25, 3);
  for (int k = 0; k < 25; ++k) cubic.row(k) = a * std::pow(k * h, 3) + Eigen::RowVector3d(0.1 * k, 0.0, 1.0);
  EXPECT_NEAR(Smoothness(cubic), 6.0 * a.norm() * h * h * h, 1e-13);
  // Exactly four samples: one triple.
  EXPECT_NEAR(Smoothness(cubic.topRows(4)), 6.0 * a.norm() * h * h * h, 1e-13);
}

// Verifies that Smoothness rejects fewer than 4 samples and non-finite values.
TEST(SmoothnessTest, RejectsBadInput) {
  ExpectThrowNaming([] { Smoothness(Positions::Zero(3, 3)); }, "3 samples, at least 4");
  Positions bad = Positions::Zero(6, 3);
  bad(4, 0) = std::numeric_limits<double>::infinity();
  ExpectThrowNaming([&] { Smoothness(bad); }, "sample 4: x is not finite");
}

// Verifies the RMSE against hand-computed values.
TEST(RmseTest, KnownValues) {
  const Positions x = Curve(20);
  EXPECT_DOUBLE_EQ(Rmse(x, x), 0.0);
  const Positions shifted = x.rowwise() + Eigen::RowVector3d(0.03, 0.04, 0.0);
  EXPECT_NEAR(Rmse(shifted, x), 0.05, 1e-15);
  Positions a = Positions::Zero(2, 3), b = Positions::Zero(2, 3);
  b(0, 0) = 3.0;  // distances 3 and 1: sqrt((9 + 1) / 2)
  b(1, 2) = 1.0;
  EXPECT_NEAR(Rmse(a, b), std::sqrt(5.0), 1e-15);
  ExpectThrowNaming([&] { Rmse(a, x); }, "a has 2 samples but b has 20");
  ExpectThrowNaming([] { Rmse(Positions(0, 3), Positions(0, 3)); }, "0 samples, at least 1");
}

}  // namespace
}  // namespace skill::learning
