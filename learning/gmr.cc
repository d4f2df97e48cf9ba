#include "learning/gmr.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace skill::learning {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;

// Component k of paper eq. 4-5, with the time block inverted once: xi_hat_s,k(t) = mean_s + slope (t - mean_t).
struct Conditional {
  double mean_t = 0.0;
  double variance_t = 0.0;
  double log_weight = 0.0;  // log(p(k)) - log(sqrt(2 pi variance_t)), the t-independent part of eq. 6
  Eigen::Vector3d mean_s;
  Eigen::Vector3d slope;          // Sigma_st,k Sigma_t,k^-1
  Eigen::Matrix3d covariance_s;   // Sigma_hat_s,k, paper eq. 5 (independent of t)
};

}  // namespace

GmrResult Gmr(const Gmm& model, const Eigen::Ref<const Eigen::VectorXd>& t_query, GmrCovariance covariance) {
  SKILL_THROW_UNLESS(model.dimension() == 4, "GMR: the model must have dimension 4 (time, x, y, z), got "
                                                 << model.dimension());
  model.CheckInvariants();
  for (Eigen::Index i = 0; i < t_query.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(t_query(i)), "GMR: query time " << i << " is not finite (" << t_query(i) << ")");
  }

  const int k_count = model.size();
  std::vector<Conditional> parts(static_cast<std::size_t>(k_count));
  for (int k = 0; k < k_count; ++k) {
    const GaussianComponent& c = model.components[static_cast<std::size_t>(k)];
    Conditional& p = parts[static_cast<std::size_t>(k)];
    p.mean_t = c.mean(0);
    p.variance_t = c.covariance(0, 0);  // > 0: the covariance is positive-definite
    p.mean_s = c.mean.tail<3>();
    const Eigen::Vector3d cross = c.covariance.block<3, 1>(1, 0);  // Sigma_st,k
    p.slope = cross / p.variance_t;
    p.covariance_s = c.covariance.block<3, 3>(1, 1) - p.slope * cross.transpose();
    p.covariance_s = 0.5 * (p.covariance_s + p.covariance_s.transpose()).eval();
    p.log_weight = std::log(c.prior) - 0.5 * (kLog2Pi + std::log(p.variance_t));
  }

  GmrResult result;
  result.t = t_query;
  result.mean.resize(t_query.size(), 3);
  result.covariance.resize(static_cast<std::size_t>(t_query.size()));
  Eigen::VectorXd beta(k_count);
  std::vector<Eigen::Vector3d> means(static_cast<std::size_t>(k_count));
  for (Eigen::Index i = 0; i < t_query.size(); ++i) {
    const double t = t_query(i);
    // Paper eq. 6 in log space: log(p(k) N(t; mean_t,k, Sigma_t,k)), normalised with log-sum-exp.
    double peak = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < k_count; ++k) {
      const Conditional& p = parts[static_cast<std::size_t>(k)];
      const double u = t - p.mean_t;
      beta(k) = p.log_weight - 0.5 * u * u / p.variance_t;
      peak = std::max(peak, beta(k));
    }
    beta = (beta.array() - peak).exp();
    beta /= beta.sum();

    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (int k = 0; k < k_count; ++k) {
      const Conditional& p = parts[static_cast<std::size_t>(k)];
      means[static_cast<std::size_t>(k)] = p.mean_s + p.slope * (t - p.mean_t);  // paper eq. 5
      mean += beta(k) * means[static_cast<std::size_t>(k)];                      // paper eq. 7
    }
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (int k = 0; k < k_count; ++k) {
      const Conditional& p = parts[static_cast<std::size_t>(k)];
      if (covariance == GmrCovariance::kPaperEq7) {
        cov += beta(k) * beta(k) * p.covariance_s;
      } else {
        const Eigen::Vector3d spread = means[static_cast<std::size_t>(k)] - mean;
        cov += beta(k) * (p.covariance_s + spread * spread.transpose());
      }
    }
    result.mean.row(i) = mean.transpose();
    result.covariance[static_cast<std::size_t>(i)] = cov;
  }
  return result;
}

}  // namespace skill::learning
