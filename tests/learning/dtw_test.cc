#include "learning/dtw.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

Positions Curve(Eigen::Index n, double (*warp)(double)) {
  Positions x(n, 3);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double s = warp(static_cast<double>(i) / static_cast<double>(n - 1));
    x.row(i) << 0.3 * s, 0.1 * std::sin(core::kPi * s), 0.05 * s * s;
  }
  return x;
}

// Verifies that a sequence aligned with itself gives the diagonal path and zero cost.
TEST(DtwTest, IdentityIsDiagonal) {
  const Positions a = Curve(30, [](double s) { return s; });
  std::vector<std::pair<Eigen::Index, Eigen::Index>> path;
  EXPECT_DOUBLE_EQ(DtwPath(a, a, 0.3, &path), 0.0);
  ASSERT_EQ(path.size(), 30u);
  for (std::size_t k = 0; k < path.size(); ++k) {
    EXPECT_EQ(path[k].first, static_cast<Eigen::Index>(k));
    EXPECT_EQ(path[k].second, static_cast<Eigen::Index>(k));
  }
}

// Verifies that the path is monotone, continuous and joins the two ends.
TEST(DtwTest, PathIsMonotoneAndComplete) {
  const Positions a = Curve(40, [](double s) { return s; });
  const Positions b = Curve(29, [](double s) { return s * s; });
  std::vector<std::pair<Eigen::Index, Eigen::Index>> path;
  DtwPath(a, b, 0.3, &path);
  EXPECT_EQ(path.front(), std::make_pair(Eigen::Index{0}, Eigen::Index{0}));
  EXPECT_EQ(path.back(), std::make_pair(Eigen::Index{39}, Eigen::Index{28}));
  for (std::size_t k = 1; k < path.size(); ++k) {
    const auto di = path[k].first - path[k - 1].first, dj = path[k].second - path[k - 1].second;
    EXPECT_TRUE((di == 0 || di == 1) && (dj == 0 || dj == 1) && di + dj >= 1) << "step " << k;
  }
}

// Verifies that time-warped copies of one curve are aligned onto the reference's timeline closely: the
// warping (not the shape) is what DTW removes.
TEST(DtwTest, AlignsWarpedCopies) {
  std::vector<Positions> seqs = {Curve(35, [](double s) { return s; }),
                                 Curve(31, [](double s) { return std::pow(s, 1.3); }),
                                 Curve(42, [](double s) { return std::pow(s, 0.75); })};
  const DtwAlignment al = AlignDtw(seqs);
  EXPECT_EQ(al.reference, 0);  // median length 35
  ASSERT_EQ(al.length(), 35);
  for (const Positions& a : al.aligned) {
    EXPECT_EQ(a.rows(), 35);
    EXPECT_LT((a - seqs[0]).rowwise().norm().maxCoeff(), 0.02);
    EXPECT_TRUE(MatrixNear(a.row(0), seqs[0].row(0), 1e-12));
  }
}

// Verifies that bad input is refused.
TEST(DtwTest, RejectsBadInput) {
  EXPECT_THROW(AlignDtw({}), LearningError);
  EXPECT_THROW(AlignDtw({Positions::Zero(1, 3)}), LearningError);
}

}  // namespace
}  // namespace skill::learning
