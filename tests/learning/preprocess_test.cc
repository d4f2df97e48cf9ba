#include "learning/preprocess.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

// Verifies that the not-a-knot spline reproduces a cubic polynomial exactly, also on uneven knots and
// when extrapolating a little.
TEST(CubicSplineTest, ReproducesCubic) {
  Eigen::VectorXd knots(7);
  knots << 0.0, 0.3, 0.5, 1.1, 1.2, 2.0, 2.6;
  auto f = [](double x) { return 2.0 - 1.5 * x + 0.7 * x * x - 0.4 * x * x * x; };
  Eigen::MatrixXd values(7, 2);
  for (int i = 0; i < 7; ++i) values.row(i) << f(knots(i)), 3.0 * f(knots(i));
  const CubicSpline spline(knots, values);
  const Eigen::VectorXd query = Eigen::VectorXd::LinSpaced(53, -0.1, 2.7);
  Eigen::MatrixXd expected(53, 2);
  for (int i = 0; i < 53; ++i) expected.row(i) << f(query(i)), 3.0 * f(query(i));
  EXPECT_TRUE(MatrixNear(spline.Evaluate(query), expected, 1e-10));
}

// Verifies that four knots give the interpolating cubic, three the parabola, two the line.
TEST(CubicSplineTest, FewKnots) {
  for (int n : {2, 3, 4}) {
    Eigen::VectorXd knots = Eigen::VectorXd::LinSpaced(n, 0.0, 1.0);
    knots(n - 1) = 1.3;
    auto f = [n](double x) { return n == 2 ? 1 + x : (n == 3 ? 1 + x - 2 * x * x : 1 + x - 2 * x * x + x * x * x); };
    Eigen::MatrixXd values(n, 1);
    for (int i = 0; i < n; ++i) values(i, 0) = f(knots(i));
    const CubicSpline spline(knots, values);
    for (double x : {0.1, 0.45, 0.77, 1.2}) {
      EXPECT_NEAR(spline.Evaluate(Eigen::VectorXd::Constant(1, x))(0, 0), f(x), 1e-12) << n << " knots at " << x;
    }
  }
}

// Verifies that queries in any order give the same values as sorted ones.
TEST(CubicSplineTest, UnsortedQueries) {
  const Eigen::VectorXd knots = Eigen::VectorXd::LinSpaced(9, 0.0, 4.0);
  const Eigen::MatrixXd values = knots.array().sin().matrix();
  const CubicSpline spline(knots, values);
  Eigen::VectorXd q(4);
  q << 3.9, 0.2, 2.5, 0.1;
  const Eigen::MatrixXd a = spline.Evaluate(q);
  for (int i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(a(i, 0), spline.Evaluate(q.segment(i, 1))(0, 0));
}

// Verifies that bad knots are refused with the offending knot named.
TEST(CubicSplineTest, RejectsBadKnots) {
  Eigen::VectorXd knots(3);
  knots << 0.0, 1.0, 1.0;
  try {
    CubicSpline spline(knots, Eigen::MatrixXd::Zero(3, 1));
    FAIL() << "no throw";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("knot 2"), std::string::npos) << e.what();
  }
  EXPECT_THROW(CubicSpline(Eigen::VectorXd::Zero(1), Eigen::MatrixXd::Zero(1, 1)), LearningError);
}

// Verifies that the moving average is centred: a linear ramp passes unchanged (no lag) for odd and even
// windows, and a constant stays constant, ends included.
TEST(MovingAverageTest, CentredWithoutLag) {
  const Eigen::MatrixXd ramp = Eigen::VectorXd::LinSpaced(20, 0.0, 19.0);
  for (int w : {1, 2, 3, 4, 5}) {
    EXPECT_TRUE(MatrixNear(MovingAverage(ramp, w), ramp, 1e-12)) << "window " << w;
  }
  const Eigen::MatrixXd flat = Eigen::MatrixXd::Constant(10, 3, 2.5);
  EXPECT_TRUE(MatrixNear(MovingAverage(flat, 4), flat, 1e-12));
}

// Verifies the even window's weights on an impulse: n = 2 is [1/4, 1/2, 1/4], n = 4 is [1,2,2,2,1] / 8.
TEST(MovingAverageTest, EvenWindowWeights) {
  Eigen::MatrixXd impulse = Eigen::MatrixXd::Zero(11, 1);
  impulse(5, 0) = 1.0;
  const Eigen::MatrixXd two = MovingAverage(impulse, 2);
  EXPECT_DOUBLE_EQ(two(4, 0), 0.25);
  EXPECT_DOUBLE_EQ(two(5, 0), 0.5);
  EXPECT_DOUBLE_EQ(two(6, 0), 0.25);
  const Eigen::MatrixXd four = MovingAverage(impulse, 4);
  EXPECT_DOUBLE_EQ(four(3, 0), 1.0 / 8.0);
  EXPECT_DOUBLE_EQ(four(4, 0), 2.0 / 8.0);
  EXPECT_DOUBLE_EQ(four(5, 0), 2.0 / 8.0);
  EXPECT_DOUBLE_EQ(four(7, 0), 1.0 / 8.0);
  EXPECT_THROW(MovingAverage(impulse, 0), LearningError);
}

// Verifies that a single-frame glitch is removed and that a fast clean movement is left untouched.
TEST(RemoveGlitchesTest, RemovesSpikeKeepsMotion) {
  Positions x(30, 3);
  for (int i = 0; i < 30; ++i) x.row(i) << 0.02 * i, 0.1 * std::sin(0.2 * i), 0.05;
  const Positions clean = x;
  EXPECT_TRUE(MatrixNear(RemoveGlitches(x), clean, 0.0));
  x(12, 1) += 0.08;
  const Positions fixed = RemoveGlitches(x);
  EXPECT_LT((fixed.row(12) - clean.row(12)).norm(), 0.03);
  for (int i = 0; i < 30; ++i) {
    if (i != 12) {
      EXPECT_EQ(fixed.row(i), clean.row(i)) << "sample " << i;
    }
  }
}

// Verifies that Preprocess resamples to M uniform steps spanning the recording and keeps its ends.
TEST(PreprocessTest, UniformStepsSpanningRecording) {
  Trajectory tr;
  tr.t = Eigen::VectorXd::LinSpaced(73, 0.0, 72.0 / 15.0);
  tr.x.resize(73, 3);
  for (int i = 0; i < 73; ++i) tr.x.row(i) << std::cos(tr.t(i)), std::sin(tr.t(i)), 0.1 * tr.t(i);
  const Trajectory out = Preprocess(tr);
  ASSERT_EQ(out.size(), 100);
  EXPECT_DOUBLE_EQ(out.t(0), 0.0);
  EXPECT_DOUBLE_EQ(out.t(99), tr.t(72));
  EXPECT_TRUE(MatrixNear(out.x.row(0), tr.x.row(0), 1e-12));
  // A smooth curve passes the filter nearly unchanged.
  for (int i = 0; i < 100; ++i) EXPECT_NEAR(out.x(i, 2), 0.1 * out.t(i), 1e-9);
}

}  // namespace
}  // namespace skill::learning
