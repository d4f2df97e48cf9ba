// Gaussian mixture regression: the trajectory a time-position GMM predicts (paper section 2.3, eq. 4-7).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "learning/gmm.h"
#include "core/trajectory.h"

namespace skill::learning {

/// How Gmr combines the per-component conditional covariances.
enum class GmrCovariance {
  /// Paper eq. 7 as printed: sum_k beta_k^2 Sigma_hat_k. This is the covariance of the beta-weighted sum
  /// of independent component estimates; it ignores the spread between the component means and shrinks
  /// where components overlap (beta_k < 1), so it is smaller than the true conditional covariance.
  kPaperEq7,
  /// Beyond the paper: the exact covariance of the conditional mixture p(s | t) (law of total covariance),
  /// sum_k beta_k (Sigma_hat_k + (xi_hat_k - xi_hat)(xi_hat_k - xi_hat)^T).
  kLawOfTotalCovariance,
};

/// The regressed trajectory: for each query time t(i), the conditional mean mean.row(i) (paper eq. 7,
/// xi_hat_s) and covariance covariance[i] (3 x 3) of the position.
struct GmrResult {
  Eigen::VectorXd t;
  Positions mean;
  std::vector<Eigen::Matrix3d> covariance;
};

/// Gaussian mixture regression, paper eq. 4-7: conditions `model` on input dimension 0 (time, in the units
/// the model was fitted in) and returns the expectation and covariance of output dimensions 1..3 at each
/// entry of `t_query`. The mixing weights beta_k (paper eq. 6) are evaluated with log-sum-exp, so a query
/// far from every component follows the nearest one (in standard deviations of time) instead of dividing
/// 0 by 0.
/// @throws LearningError if model.dimension() != 4, the model breaks its invariants, or an entry of
/// `t_query` is not finite.
GmrResult Gmr(const Gmm& model, const Eigen::Ref<const Eigen::VectorXd>& t_query,
              GmrCovariance covariance = GmrCovariance::kPaperEq7);

}  // namespace skill::learning
