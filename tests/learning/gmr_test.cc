#include "learning/gmr.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <gtest/gtest.h>

#include "core/angles.h"
#include "tests/test_util.h"

#include "core/error.h"
#include "learning/gmm.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;
using skill::testing::ExpectThrowNaming;

using skill::core::kPi;

// Two overlapping components with time-position correlations (a hand-built model, not a fit).
Gmm TwoComponents() {
  Gmm model;
  Eigen::Vector4d mean_a, mean_b;
  mean_a << 0.3, 0.10, -0.20, 0.50;
  mean_b << 0.7, 0.40, 0.10, 0.45;
  Eigen::Matrix4d root_a, root_b;
  root_a << 0.10, 0, 0, 0, 0.05, 0.02, 0, 0, -0.03, 0.01, 0.04, 0, 0.01, 0.00, 0.02, 0.03;
  root_b << 0.15, 0, 0, 0, -0.04, 0.03, 0, 0, 0.02, -0.01, 0.05, 0, 0.00, 0.02, 0.01, 0.02;
  model.components.push_back(GaussianComponent{0.35, mean_a, root_a * root_a.transpose()});
  model.components.push_back(GaussianComponent{0.65, mean_b, root_b * root_b.transpose()});
  return model;
}

// Verifies Gmr against paper eq. 5-7 evaluated independently (densities with std::exp, matrix inverses),
// for the paper's covariance (sum beta_k^2 Sigma_hat_k) and the law-of-total-covariance one (computed as
// E[s s^T | t] - E[s | t] E[s | t]^T).
TEST(GmrTest, MatchesClosedFormEq5To7) {
  const Gmm model = TwoComponents();
  Eigen::VectorXd t(7);
  t << -0.2, 0.0, 0.3, 0.5, 0.62, 0.9, 1.4;
  const GmrResult paper = Gmr(model, t);
  const GmrResult exact = Gmr(model, t, GmrCovariance::kLawOfTotalCovariance);
  ASSERT_EQ(paper.mean.rows(), t.size());
  ASSERT_EQ(paper.covariance.size(), static_cast<std::size_t>(t.size()));
  EXPECT_TRUE(MatrixNear(paper.t, t, 0.0));

  for (Eigen::Index i = 0; i < t.size(); ++i) {
    double weights[2];
    Eigen::Vector3d means[2];
    Eigen::Matrix3d covariances[2];
    for (int k = 0; k < 2; ++k) {
      const GaussianComponent& c = model.components[static_cast<std::size_t>(k)];
      const double variance = c.covariance(0, 0);
      const double u = t(i) - c.mean(0);
      weights[k] = c.prior * std::exp(-0.5 * u * u / variance) / std::sqrt(2.0 * kPi * variance);  // eq. 6 numerator
      const Eigen::Matrix<double, 1, 1> inverse_t = c.covariance.topLeftCorner<1, 1>().inverse();
      means[k] = c.mean.tail<3>() + c.covariance.block<3, 1>(1, 0) * inverse_t * u;  // eq. 5
      covariances[k] = c.covariance.bottomRightCorner<3, 3>() -
                       c.covariance.block<3, 1>(1, 0) * inverse_t * c.covariance.block<1, 3>(0, 1);  // eq. 5
    }
    const double beta[2] = {weights[0] / (weights[0] + weights[1]), weights[1] / (weights[0] + weights[1])};
    const Eigen::Vector3d mean = beta[0] * means[0] + beta[1] * means[1];  // eq. 7
    const Eigen::Matrix3d paper_covariance = beta[0] * beta[0] * covariances[0] + beta[1] * beta[1] * covariances[1];
    Eigen::Matrix3d second_moment = Eigen::Matrix3d::Zero();
    for (int k = 0; k < 2; ++k) second_moment += beta[k] * (covariances[k] + means[k] * means[k].transpose());
    const Eigen::Matrix3d exact_covariance = second_moment - mean * mean.transpose();

    SCOPED_TRACE(::testing::Message() << "t = " << t(i));
    EXPECT_TRUE(MatrixNear(paper.mean.row(i).transpose(), mean, 1e-13));
    EXPECT_TRUE(MatrixNear(exact.mean.row(i).transpose(), mean, 1e-13));
    EXPECT_TRUE(MatrixNear(paper.covariance[static_cast<std::size_t>(i)], paper_covariance, 1e-14));
    EXPECT_TRUE(MatrixNear(exact.covariance[static_cast<std::size_t>(i)], exact_covariance, 1e-14));
  }
}

// Verifies that the exact conditional covariance is never smaller than paper eq. 7's (their difference is
// positive semi-definite), and both are symmetric positive semi-definite.
TEST(GmrTest, ExactCovarianceDominatesPaperEq7) {
  const Gmm model = TwoComponents();
  const Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(41, -0.5, 1.5);
  const GmrResult paper = Gmr(model, t, GmrCovariance::kPaperEq7);
  const GmrResult exact = Gmr(model, t, GmrCovariance::kLawOfTotalCovariance);
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    const Eigen::Matrix3d& p = paper.covariance[static_cast<std::size_t>(i)];
    const Eigen::Matrix3d& e = exact.covariance[static_cast<std::size_t>(i)];
    EXPECT_TRUE(MatrixNear(p, p.transpose(), 1e-15));
    EXPECT_TRUE(MatrixNear(e, e.transpose(), 1e-15));
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(p).eigenvalues().minCoeff(), 0.0) << "t " << t(i);
    EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(e - p).eigenvalues().minCoeff(), -1e-15) << "t " << t(i);
  }
}

// Verifies that GMR of a one-component fit is the least-squares regression line of position on time
// (with eq. 7 then exact: beta = 1), closed form from the data.
TEST(GmrTest, SingleComponentIsLinearRegression) {
  std::mt19937_64 rng(12);
  std::normal_distribution<double> noise(0.0, 0.002);
  const int n = 300;
  Eigen::MatrixXd data(n, 4);
  for (int i = 0; i < n; ++i) {
    const double t = 0.01 * i;
    data.row(i) << t, 0.3 + 0.1 * t + noise(rng), -0.05 * t + noise(rng), 0.2 + noise(rng);
  }
  GmmParams params;
  params.regularization = 0.0;
  const GmmFit fit = FitGmm(data, 1, params);
  Eigen::MatrixXd design(n, 2);
  design.col(0).setOnes();
  design.col(1) = data.col(0);
  const Eigen::MatrixXd coefficients = (design.transpose() * design).inverse() * design.transpose() * data.rightCols(3);
  const Eigen::MatrixXd residual = data.rightCols(3) - design * coefficients;
  const Eigen::Matrix3d residual_covariance = residual.transpose() * residual / n;

  const Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(11, -1.0, 4.0);
  const GmrResult result = Gmr(fit.model, t);
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    const Eigen::RowVector3d expected = coefficients.row(0) + t(i) * coefficients.row(1);
    EXPECT_TRUE(MatrixNear(result.mean.row(i), expected, 1e-9)) << "t " << t(i);
    EXPECT_TRUE(MatrixNear(result.covariance[static_cast<std::size_t>(i)], residual_covariance, 1e-12));
  }
}

// Verifies that far outside every component the weights follow the component nearest in standard
// deviations of time, with no NaN where every density underflows.
TEST(GmrTest, FarQueryFollowsNearestComponent) {
  const Gmm model = TwoComponents();
  Eigen::VectorXd t(2);
  t << -50.0, 60.0;  // hundreds of time standard deviations away: exp underflows for both
  const GmrResult result = Gmr(model, t);
  ASSERT_TRUE(result.mean.allFinite());
  // log-weights: log(p(k)) - log(sigma_k) - (t - mu_k)^2 / (2 sigma_k^2); component b (wider) wins both.
  const GaussianComponent& b = model.components[1];
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    const Eigen::Vector3d expected =
        b.mean.tail<3>() + b.covariance.block<3, 1>(1, 0) / b.covariance(0, 0) * (t(i) - b.mean(0));
    EXPECT_TRUE(MatrixNear(result.mean.row(i).transpose(), expected, 1e-9 * expected.norm()));
  }
}

// Verifies that bad input throws LearningError naming the value.
TEST(GmrTest, RejectsBadInput) {
  Gmm three_d;
  three_d.components.push_back(GaussianComponent{1.0, Eigen::Vector3d::Zero(), Eigen::Matrix3d::Identity()});
  ExpectThrowNaming([&] { Gmr(three_d, Eigen::VectorXd::Zero(2)); }, "dimension 4 (time, x, y, z), got 3");
  ExpectThrowNaming([&] { Gmr(Gmm{}, Eigen::VectorXd::Zero(2)); }, "got 0");
  Gmm bad_priors = TwoComponents();
  bad_priors.components[0].prior = 0.5;
  ExpectThrowNaming([&] { Gmr(bad_priors, Eigen::VectorXd::Zero(2)); }, "priors sum to 1.15");
  Eigen::VectorXd t = Eigen::VectorXd::Zero(4);
  t(2) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { Gmr(TwoComponents(), t); }, "query time 2 is not finite");
  EXPECT_EQ(Gmr(TwoComponents(), Eigen::VectorXd(0)).mean.rows(), 0);
}

}  // namespace
}  // namespace skill::learning
