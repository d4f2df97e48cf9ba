#include "learning/gmm.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <gtest/gtest.h>

#include "core/angles.h"
#include "tests/test_util.h"

#include "core/error.h"

namespace skill::learning {
namespace {

using skill::testing::PropertyCount;
using skill::testing::PropertySeed;
using skill::testing::MatrixNear;
using skill::testing::ExpectThrowNaming;

using skill::core::kPi;

GaussianComponent MakeComponent(double prior, const Eigen::VectorXd& mean, const Eigen::MatrixXd& covariance) {
  return GaussianComponent{prior, mean, covariance};
}

// n rows drawn from `truth`: a component by its prior, then mean + L z with covariance = L L^T.
Eigen::MatrixXd Sample(const Gmm& truth, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const int dim = truth.dimension();
  Eigen::MatrixXd data(n, dim);
  for (int i = 0; i < n; ++i) {
    double u = uniform(rng);
    std::size_t k = 0;
    while (k + 1 < truth.components.size() && u >= truth.components[k].prior) u -= truth.components[k++].prior;
    const GaussianComponent& c = truth.components[k];
    Eigen::VectorXd z(dim);
    for (int d = 0; d < dim; ++d) z(d) = normal(rng);
    data.row(i) = (c.mean + Eigen::LLT<Eigen::MatrixXd>(c.covariance).matrixL() * z).transpose();
  }
  return data;
}

// Index of the component of `model` whose mean is nearest to `mean` in the metric of `covariance`.
int Nearest(const Gmm& model, const Eigen::VectorXd& mean, const Eigen::MatrixXd& covariance) {
  const Eigen::LLT<Eigen::MatrixXd> llt(covariance);
  int best = 0;
  double best_distance = std::numeric_limits<double>::infinity();
  for (int k = 0; k < model.size(); ++k) {
    const double distance = llt.matrixL().solve(model.components[static_cast<std::size_t>(k)].mean - mean).norm();
    if (distance < best_distance) {
      best_distance = distance;
      best = k;
    }
  }
  return best;
}

// Log-density of a mixture straight from paper eq. 1-3 (inverse and determinant, no log-sum-exp).
double DirectLogDensity(const Gmm& model, const Eigen::VectorXd& x) {
  double density = 0.0;
  const auto dim = static_cast<double>(x.size());
  for (const GaussianComponent& c : model.components) {
    const Eigen::VectorXd u = x - c.mean;
    const double quadratic = u.dot(c.covariance.inverse() * u);
    density += c.prior * std::exp(-0.5 * quadratic) / std::sqrt(std::pow(2.0 * kPi, dim) * c.covariance.determinant());
  }
  return std::log(density);
}

// A 3-component mixture in 2-D with correlated, differently shaped covariances.
Gmm ThreeComponents2d() {
  Gmm truth;
  Eigen::Matrix2d a, b, c;
  a << 1.0, 0.6, 0.6, 0.8;
  b << 0.3, -0.1, -0.1, 0.2;
  c << 0.5, 0.0, 0.0, 2.0;
  truth.components.push_back(MakeComponent(0.5, Eigen::Vector2d(0.0, 0.0), a));
  truth.components.push_back(MakeComponent(0.3, Eigen::Vector2d(6.0, 1.0), b));
  truth.components.push_back(MakeComponent(0.2, Eigen::Vector2d(-2.0, 7.0), c));
  return truth;
}

// A 3-component time-position mixture in D = 4 with the paper's scale mismatch: time in steps (0..100),
// positions in metres with millimetre-scale spreads.
Gmm ThreeComponents4d() {
  Gmm truth;
  const auto component = [](double prior, double t, const Eigen::Vector3d& s, double time_sd, double slope) {
    Eigen::Vector4d mean;
    mean << t, s;
    Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();
    covariance(0, 0) = time_sd * time_sd;
    covariance.block<3, 3>(1, 1) = Eigen::Vector3d(4e-6, 9e-6, 1e-6).asDiagonal();
    covariance.block<3, 1>(1, 0) = Eigen::Vector3d(slope, -0.5 * slope, 0.2 * slope) * time_sd * time_sd;
    covariance.block<1, 3>(0, 1) = covariance.block<3, 1>(1, 0).transpose();
    covariance.block<3, 3>(1, 1) += covariance.block<3, 1>(1, 0) * covariance.block<1, 3>(0, 1) / covariance(0, 0);
    return MakeComponent(prior, mean, covariance);
  };
  truth.components.push_back(component(0.3, 15.0, Eigen::Vector3d(0.40, 0.10, 0.20), 5.0, 1e-3));
  truth.components.push_back(component(0.4, 50.0, Eigen::Vector3d(0.45, 0.05, 0.30), 8.0, -2e-3));
  truth.components.push_back(component(0.3, 85.0, Eigen::Vector3d(0.50, 0.12, 0.22), 5.0, 5e-4));
  return truth;
}

// Checks that `fit` recovers every component of `truth`: priors within prior_tolerance, means within
// mean_tolerance standard deviations, covariances within covariance_tolerance relative (Frobenius).
void ExpectRecovers(const Gmm& truth, const Gmm& fit, double prior_tolerance, double mean_tolerance,
                    double covariance_tolerance) {
  ASSERT_EQ(fit.size(), truth.size());
  std::vector<int> matched;
  for (const GaussianComponent& t : truth.components) {
    const int k = Nearest(fit, t.mean, t.covariance);
    matched.push_back(k);
    const GaussianComponent& f = fit.components[static_cast<std::size_t>(k)];
    EXPECT_NEAR(f.prior, t.prior, prior_tolerance);
    const Eigen::VectorXd standardised = Eigen::LLT<Eigen::MatrixXd>(t.covariance).matrixL().solve(f.mean - t.mean);
    EXPECT_LT(standardised.norm(), mean_tolerance) << "fitted mean " << f.mean.transpose() << " true "
                                                   << t.mean.transpose();
    // Relative error in the metric of the true covariance, so that tiny position variances count as much
    // as large time variances.
    const Eigen::LLT<Eigen::MatrixXd> llt(t.covariance);
    const Eigen::MatrixXd whitened = llt.matrixL().solve(llt.matrixL().solve(f.covariance).transpose());
    const Eigen::MatrixXd identity = Eigen::MatrixXd::Identity(t.mean.size(), t.mean.size());
    EXPECT_LT((whitened - identity).norm(), covariance_tolerance) << "fitted covariance\n"
                                                                  << f.covariance << "\ntrue\n"
                                                                  << t.covariance;
  }
  std::sort(matched.begin(), matched.end());
  EXPECT_TRUE(std::adjacent_find(matched.begin(), matched.end()) == matched.end()) << "two true components "
                                                                                      "matched one fitted";
}

// Verifies the free-parameter count K D (D + 1) / 2 + K D + K - 1, which is 15 K - 1 for D = 4.
TEST(GmmTest, FreeParameterCount) {
  for (int k = 1; k <= 10; ++k) {
    EXPECT_EQ(GmmFreeParameters(k, 4), 15 * k - 1) << "k " << k;
    EXPECT_EQ(GmmFreeParameters(k, 2), 6 * k - 1) << "k " << k;
    EXPECT_EQ(GmmFreeParameters(k, 1), 3 * k - 1) << "k " << k;
  }
  ExpectThrowNaming([] { GmmFreeParameters(0, 4); }, "got 0");
  ExpectThrowNaming([] { GmmFreeParameters(2, 0); }, "got 0");
}

// Verifies BIC = -2 log-likelihood + free parameters * ln(N).
TEST(GmmTest, BicFormula) {
  EXPECT_DOUBLE_EQ(Bic(-100.0, 29, 500), 200.0 + 29.0 * std::log(500.0));
  EXPECT_DOUBLE_EQ(Bic(12.5, 0, 1), -25.0);
  ExpectThrowNaming([] { Bic(0.0, 3, 0); }, "got 0");
  ExpectThrowNaming([] { Bic(0.0, -1, 10); }, "got -1");
}

// Verifies Gmm::LogLikelihood against paper eq. 1-3 evaluated directly, and that it stays finite far from
// every component where the direct formula underflows.
TEST(GmmTest, LogLikelihoodMatchesDirectFormula) {
  const Gmm model = ThreeComponents2d();
  const Eigen::MatrixXd data = Sample(model, 50, 3);
  double direct = 0.0;
  for (Eigen::Index i = 0; i < data.rows(); ++i) direct += DirectLogDensity(model, data.row(i).transpose());
  EXPECT_NEAR(model.LogLikelihood(data), direct, 1e-10 * std::abs(direct));

  // Hundreds of standard deviations from every component: exp underflows, log-sum-exp does not.
  Eigen::MatrixXd far(1, 2);
  far << 300.0, -300.0;
  EXPECT_FALSE(std::isfinite(DirectLogDensity(model, far.row(0).transpose())));
  const double value = model.LogLikelihood(far);
  ASSERT_TRUE(std::isfinite(value));
  // The largest term dominates completely: log(max_k p(k) N(x; k)).
  double largest = -std::numeric_limits<double>::infinity();
  for (const GaussianComponent& c : model.components) {
    const Eigen::VectorXd u = far.row(0).transpose() - c.mean;
    largest = std::max(largest, std::log(c.prior) - 0.5 * u.dot(c.covariance.inverse() * u) - std::log(2.0 * kPi) -
                                    0.5 * std::log(c.covariance.determinant()));
  }
  EXPECT_NEAR(value, largest, 1e-9 * std::abs(largest));
  EXPECT_EQ(model.LogLikelihood(Eigen::MatrixXd(0, 2)), 0.0);
}

// Verifies that EM recovers the priors, means and covariances of a known 2-D mixture (dynamic-size path).
TEST(GmmTest, RecoversKnownMixture2d) {
  const Gmm truth = ThreeComponents2d();
  const Eigen::MatrixXd data = Sample(truth, 3000, 17);
  const GmmFit fit = FitGmm(data, 3);
  fit.model.CheckInvariants();
  EXPECT_TRUE(fit.converged);
  ExpectRecovers(truth, fit.model, 0.03, 0.15, 0.2);
  EXPECT_NEAR(fit.log_likelihood, fit.model.LogLikelihood(data), 1e-9 * std::abs(fit.log_likelihood));
}

// Verifies recovery of a known 4-D time-position mixture whose dimensions differ in scale by 10^4 (the
// fixed-size D = 4 path and the internal standardisation).
TEST(GmmTest, RecoversKnownMixture4dWithScaleMismatch) {
  const Gmm truth = ThreeComponents4d();
  const Eigen::MatrixXd data = Sample(truth, 3000, 23);
  const GmmFit fit = FitGmm(data, 3);
  fit.model.CheckInvariants();
  EXPECT_TRUE(fit.converged);
  ExpectRecovers(truth, fit.model, 0.03, 0.15, 0.2);
  EXPECT_NEAR(fit.log_likelihood, fit.model.LogLikelihood(data), 1e-9 * std::abs(fit.log_likelihood));
}

// Verifies that one component is the maximum-likelihood Gaussian: sample mean and (population) sample
// covariance, plus the regulariser times each dimension's variance, in the data's own units.
TEST(GmmTest, SingleComponentIsSampleMeanAndCovariance) {
  const Eigen::MatrixXd data = Sample(ThreeComponents4d(), 400, 5);
  GmmParams params;
  params.regularization = 1e-4;
  const GmmFit fit = FitGmm(data, 1, params);
  ASSERT_EQ(fit.model.size(), 1);
  const Eigen::VectorXd mean = data.colwise().mean().transpose();
  const Eigen::MatrixXd centred = data.rowwise() - mean.transpose();
  Eigen::MatrixXd covariance = centred.transpose() * centred / static_cast<double>(data.rows());
  covariance.diagonal() *= 1.0 + params.regularization;
  const GaussianComponent& c = fit.model.components[0];
  EXPECT_DOUBLE_EQ(c.prior, 1.0);
  // Compared in units of each dimension's standard deviation, which differ by 10^4.
  const Eigen::VectorXd scale = covariance.diagonal().cwiseSqrt().cwiseInverse();
  EXPECT_TRUE(MatrixNear(scale.cwiseProduct(c.mean - mean), Eigen::VectorXd::Zero(4), 1e-10));
  EXPECT_TRUE(MatrixNear(scale.asDiagonal() * c.covariance * scale.asDiagonal(),
                           scale.asDiagonal() * covariance * scale.asDiagonal(), 1e-10));
  EXPECT_TRUE(fit.converged);
}

// Verifies that the log-likelihood never decreases across EM iterations, for plain EM and for
// SQUAREM-accelerated EM, on seeded data sets. Without the regulariser, which EM's guarantee does not cover
// (with it, decreases of ~1e-7 relative occur near convergence).
TEST(GmmTest, LogLikelihoodNonDecreasing) {
  const std::uint64_t seed = PropertySeed(20240611u);
  std::mt19937_64 rng(seed);
  for (int trial = 0; trial < PropertyCount(4); ++trial) {
    const bool four_d = trial % 2 == 0;
    const Eigen::MatrixXd data = Sample(four_d ? ThreeComponents4d() : ThreeComponents2d(), 500, rng());
    const int k = 2 + trial % 4;
    for (const bool plain : {true, false}) {
      GmmParams params;
      params.seed = rng();
      params.accelerate = !plain;
      params.regularization = 0.0;
      const GmmFit fit = FitGmm(data, k, params);
      SCOPED_TRACE(::testing::Message() << "seed " << seed << " trial " << trial << " k " << k << " plain " << plain);
      ASSERT_GE(fit.log_likelihood_history.size(), 2u);
      EXPECT_LE(fit.log_likelihood_history.size(), static_cast<std::size_t>(fit.iterations) + 1);
      EXPECT_EQ(fit.log_likelihood_history.back(), fit.log_likelihood);
      for (std::size_t i = 1; i < fit.log_likelihood_history.size(); ++i) {
        const double before = fit.log_likelihood_history[i - 1];
        EXPECT_GE(fit.log_likelihood_history[i], before - 1e-9 * std::abs(before))
            << "step " << i << " changes the log-likelihood by " << fit.log_likelihood_history[i] - before;
      }
      EXPECT_EQ(fit.reseeds, 0);
    }
  }
}

// Verifies that the same seed gives a bit-identical fit, and that the order of rows does not matter when
// the first column (time) has no ties.
TEST(GmmTest, DeterministicAndIndependentOfRowOrder) {
  const Eigen::MatrixXd data = Sample(ThreeComponents4d(), 600, 31);
  const GmmFit a = FitGmm(data, 3);
  const GmmFit b = FitGmm(data, 3);
  ASSERT_EQ(a.model.size(), b.model.size());
  EXPECT_EQ(a.log_likelihood, b.log_likelihood);
  EXPECT_EQ(a.iterations, b.iterations);
  for (int k = 0; k < a.model.size(); ++k) {
    const GaussianComponent& ca = a.model.components[static_cast<std::size_t>(k)];
    const GaussianComponent& cb = b.model.components[static_cast<std::size_t>(k)];
    EXPECT_TRUE(ca.mean == cb.mean);
    EXPECT_TRUE(ca.covariance == cb.covariance);
    EXPECT_EQ(ca.prior, cb.prior);
  }
  std::vector<Eigen::Index> order(static_cast<std::size_t>(data.rows()));
  std::iota(order.begin(), order.end(), Eigen::Index{0});
  std::shuffle(order.begin(), order.end(), std::mt19937_64(4));
  Eigen::MatrixXd shuffled(data.rows(), data.cols());
  for (Eigen::Index i = 0; i < data.rows(); ++i) shuffled.row(i) = data.row(order[static_cast<std::size_t>(i)]);
  const GmmFit c = FitGmm(shuffled, 3);
  EXPECT_EQ(c.iterations, a.iterations);
  EXPECT_NEAR(c.log_likelihood, a.log_likelihood, 1e-9 * std::abs(a.log_likelihood));
}

// Verifies that a component that receives no responsibility is re-seeded (or, without a re-seed budget,
// dropped) deterministically, with a valid model and no NaN.
TEST(GmmTest, CollapsedComponentIsReseededOrDropped) {
  const Eigen::MatrixXd data = Sample(ThreeComponents2d(), 600, 8);
  Gmm initial;
  initial.components.push_back(MakeComponent(0.4, Eigen::Vector2d(0.0, 0.0), Eigen::Matrix2d::Identity()));
  initial.components.push_back(MakeComponent(0.4, Eigen::Vector2d(5.0, 3.0), Eigen::Matrix2d::Identity()));
  // Thousands of standard deviations from every row: its responsibilities underflow to exactly 0.
  initial.components.push_back(MakeComponent(0.2, Eigen::Vector2d(1e4, -1e4), 0.01 * Eigen::Matrix2d::Identity()));

  const GmmFit reseeded = RefineGmm(data, initial);
  EXPECT_GE(reseeded.reseeds, 1);
  EXPECT_EQ(reseeded.dropped, 0);
  ASSERT_EQ(reseeded.model.size(), 3);
  reseeded.model.CheckInvariants();
  EXPECT_TRUE(std::isfinite(reseeded.log_likelihood));
  for (const GaussianComponent& c : reseeded.model.components) EXPECT_LT(c.mean.norm(), 20.0);
  const GmmFit again = RefineGmm(data, initial);
  EXPECT_EQ(again.log_likelihood, reseeded.log_likelihood);

  GmmParams no_reseeds;
  no_reseeds.max_reseeds = 0;
  const GmmFit dropped = RefineGmm(data, initial, no_reseeds);
  EXPECT_EQ(dropped.reseeds, 0);
  EXPECT_EQ(dropped.dropped, 1);
  ASSERT_EQ(dropped.model.size(), 2);
  dropped.model.CheckInvariants();
  EXPECT_TRUE(std::isfinite(dropped.log_likelihood));
}

// Verifies that a column with zero variance does not break the fit (its regulariser is absolute).
TEST(GmmTest, ConstantColumnIsHandled) {
  Eigen::MatrixXd data = Sample(ThreeComponents2d(), 300, 2);
  data.conservativeResize(Eigen::NoChange, 3);
  data.col(2).setConstant(0.25);
  const GmmFit fit = FitGmm(data, 3);
  fit.model.CheckInvariants();
  for (const GaussianComponent& c : fit.model.components) {
    EXPECT_NEAR(c.mean(2), 0.25, 1e-12);
    EXPECT_GT(c.covariance(2, 2), 0.0);
  }
}

// Verifies that BIC selects the true number of components of a known 4-D mixture, over several seeds.
TEST(GmmTest, BicSelectsTrueK) {
  const std::uint64_t seed = PropertySeed(20240611u);
  std::mt19937_64 rng(seed);
  for (int trial = 0; trial < PropertyCount(3); ++trial) {
    const std::uint64_t data_seed = rng();
    const Eigen::MatrixXd data = Sample(ThreeComponents4d(), 600, data_seed);
    GmmParams params;
    params.seed = rng();
    const GmmSelection selection = SelectGmmByBic(data, 1, 6, params);
    SCOPED_TRACE(::testing::Message() << "seed " << seed << " trial " << trial << " data seed " << data_seed);
    EXPECT_EQ(selection.k, 3);
    ASSERT_EQ(selection.ks.size(), 6u);
    ASSERT_EQ(selection.bic.size(), 6u);
    const auto best = std::min_element(selection.bic.begin(), selection.bic.end());
    EXPECT_EQ(selection.ks[static_cast<std::size_t>(best - selection.bic.begin())], selection.k);
    EXPECT_DOUBLE_EQ(*best, Bic(selection.best.log_likelihood, GmmFreeParameters(3, 4), 600));
    EXPECT_EQ(selection.best.model.size(), 3);
  }
}

// Verifies that K with at least as many free parameters as rows is skipped, and that an empty range
// throws.
TEST(GmmTest, SelectionSkipsOverparameterisedK) {
  const Eigen::MatrixXd data = Sample(ThreeComponents4d(), 40, 6);  // 15 K - 1 < 40 only for K <= 2
  const GmmSelection selection = SelectGmmByBic(data, 1, 10);
  EXPECT_EQ(selection.ks, (std::vector<int>{1, 2}));
  ExpectThrowNaming([&] { SelectGmmByBic(data.topRows(10), 1, 10); }, "N = 10");
  ExpectThrowNaming([&] { SelectGmmByBic(data, 0, 3); }, "k_min must be >= 1, got 0");
  ExpectThrowNaming([&] { SelectGmmByBic(data, 3, 2); }, "k_max = 2 is below k_min = 3");
}

// Verifies that invalid input to the fit throws LearningError naming the offending value.
TEST(GmmTest, FitRejectsBadInput) {
  const Eigen::MatrixXd data = Sample(ThreeComponents2d(), 20, 1);
  ExpectThrowNaming([&] { FitGmm(data, 0); }, "k must be >= 1, got 0");
  ExpectThrowNaming([&] { FitGmm(data, 21); }, "k = 21 exceeds the number of rows N = 20");
  Eigen::MatrixXd bad = data;
  bad(7, 0) = std::numeric_limits<double>::infinity();
  ExpectThrowNaming([&] { FitGmm(bad, 2); }, "row 7 column 0 is not finite (inf)");
  GmmParams params;
  params.tolerance = -1.0;
  ExpectThrowNaming([&] { FitGmm(data, 2, params); }, "tolerance must be finite and >= 0, got -1");
  params = GmmParams{};
  params.regularization = std::nan("");
  ExpectThrowNaming([&] { FitGmm(data, 2, params); }, "regularization must be finite and >= 0, got nan");
  params = GmmParams{};
  params.max_iterations = -3;
  ExpectThrowNaming([&] { FitGmm(data, 2, params); }, "max_iterations must be >= 0, got -3");
  ExpectThrowNaming([&] { ThreeComponents2d().LogLikelihood(Eigen::MatrixXd::Zero(3, 4)); },
                      "4 columns but the model has dimension 2");
  ExpectThrowNaming([&] { RefineGmm(data, ThreeComponents4d()); }, "initial model has dimension 4");
}

// Verifies that CheckInvariants names the component and the problem.
TEST(GmmTest, CheckInvariantsNamesProblem) {
  Gmm model = ThreeComponents2d();
  model.CheckInvariants();
  ExpectThrowNaming([] { Gmm{}.CheckInvariants(); }, "no components");

  Gmm priors = model;
  priors.components[1].prior = 0.4;
  ExpectThrowNaming([&] { priors.CheckInvariants(); }, "priors sum to 1.1");
  priors.components[1].prior = -0.1;
  ExpectThrowNaming([&] { priors.CheckInvariants(); }, "component 1 has prior -0.1");

  Gmm asymmetric = model;
  asymmetric.components[2].covariance(0, 1) += 0.1;
  ExpectThrowNaming([&] { asymmetric.CheckInvariants(); }, "component 2 has a non-symmetric covariance");

  Gmm indefinite = model;
  indefinite.components[0].covariance << 1.0, 2.0, 2.0, 1.0;
  ExpectThrowNaming([&] { indefinite.CheckInvariants(); }, "component 0 has a covariance that is not positive");

  Gmm sizes = model;
  sizes.components[1].mean = Eigen::Vector3d::Zero();
  ExpectThrowNaming([&] { sizes.CheckInvariants(); }, "component 1 has a mean of length 3, expected 2");

  Gmm nan = model;
  nan.components[2].mean(1) = std::nan("");
  ExpectThrowNaming([&] { nan.CheckInvariants(); }, "component 2 has a non-finite mean");
}

}  // namespace
}  // namespace skill::learning
