// The Gaussian mixture model's checks and log-likelihood (paper eq. 1-3), and the choice of K by BIC; the EM fit
// is in gmm_em.cc.
#include "learning/gmm.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/gmm_mixture.h"

namespace skill::learning {

using namespace gmm_internal;  // NOLINT(build/namespaces): the mixture's working form

int Gmm::dimension() const { return components.empty() ? 0 : static_cast<int>(components.front().mean.size()); }

int Gmm::size() const { return static_cast<int>(components.size()); }

void Gmm::CheckInvariants() const {
  SKILL_THROW_UNLESS(!components.empty(), "GMM: the model has no components");
  const Eigen::Index dim = components.front().mean.size();
  SKILL_THROW_UNLESS(dim >= 1, "GMM: component 0 has an empty mean");
  double prior_sum = 0.0;
  for (std::size_t k = 0; k < components.size(); ++k) {
    const GaussianComponent& c = components[k];
    SKILL_THROW_UNLESS(c.mean.size() == dim,
                       "GMM: component " << k << " has a mean of length " << c.mean.size() << ", expected " << dim);
    SKILL_THROW_UNLESS(c.covariance.rows() == dim && c.covariance.cols() == dim,
                       "GMM: component " << k << " has a " << c.covariance.rows() << " x " << c.covariance.cols()
                                         << " covariance, expected " << dim << " x " << dim);
    SKILL_THROW_UNLESS(std::isfinite(c.prior) && c.prior > 0.0 && c.prior <= 1.0,
                       "GMM: component " << k << " has prior " << c.prior << ", expected a value in (0, 1]");
    SKILL_THROW_UNLESS(c.mean.allFinite(), "GMM: component " << k << " has a non-finite mean ("
                                                             << c.mean.transpose() << ")");
    SKILL_THROW_UNLESS(c.covariance.allFinite(), "GMM: component " << k << " has a non-finite covariance");
    const double largest = c.covariance.cwiseAbs().maxCoeff();
    const double asymmetry = (c.covariance - c.covariance.transpose()).cwiseAbs().maxCoeff();
    SKILL_THROW_UNLESS(asymmetry <= 1e-9 * largest, "GMM: component " << k << " has a non-symmetric covariance "
                                                                      << "(largest asymmetry " << asymmetry << ")");
    const Eigen::LLT<Eigen::MatrixXd> llt(c.covariance);
    SKILL_THROW_UNLESS(llt.info() == Eigen::Success && (llt.matrixL().toDenseMatrix().diagonal().array() > 0.0).all(),
                       "GMM: component " << k << " has a covariance that is not positive-definite (diagonal "
                                         << c.covariance.diagonal().transpose() << ")");
    prior_sum += c.prior;
  }
  SKILL_THROW_UNLESS(std::abs(prior_sum - 1.0) <= 1e-9, "GMM: priors sum to " << prior_sum << ", expected 1");
}

double Gmm::LogLikelihood(const Eigen::Ref<const Eigen::MatrixXd>& data) const {
  CheckInvariants();
  SKILL_THROW_UNLESS(data.cols() == dimension(), "GMM log-likelihood: data has " << data.cols()
                                                     << " columns but the model has dimension " << dimension());
  CheckFinite(data, "GMM log-likelihood");
  if (data.rows() == 0) return 0.0;
  const PaddedData x = Pad(data, /*standardise=*/false);
  return WithDimension(dimension(), [&](auto tag) {
    constexpr int D = decltype(tag)::value;
    std::vector<Component<D>> factored;
    factored.reserve(components.size());
    for (int k = 0; k < size(); ++k) {
      const GaussianComponent& in = components[static_cast<std::size_t>(k)];
      Component<D> c(dimension());
      c.prior = in.prior;
      c.mean = in.mean;
      c.covariance = in.covariance;
      SKILL_THROW_UNLESS(c.Factorise(), "GMM log-likelihood: component " << k << " covariance is numerically singular");
      c.UpdateLogConstant();
      factored.push_back(std::move(c));
    }
    MixtureScratch scratch(x.padded_rows(), size());
    return EvaluateMixture<D>(x, factored, /*responsibilities=*/false, scratch);
  });
}

int GmmFreeParameters(int k, int d) {
  SKILL_THROW_UNLESS(k >= 1, "GMM free parameters: k must be >= 1, got " << k);
  SKILL_THROW_UNLESS(d >= 1, "GMM free parameters: dimension must be >= 1, got " << d);
  return k * d * (d + 1) / 2 + k * d + (k - 1);
}

double Bic(double log_likelihood, int free_parameters, Eigen::Index n) {
  SKILL_THROW_UNLESS(n >= 1, "BIC: number of data points must be >= 1, got " << n);
  SKILL_THROW_UNLESS(free_parameters >= 0, "BIC: free_parameters must be >= 0, got " << free_parameters);
  return -2.0 * log_likelihood + static_cast<double>(free_parameters) * std::log(static_cast<double>(n));
}

GmmSelection SelectGmmByBic(const Eigen::Ref<const Eigen::MatrixXd>& data, int k_min, int k_max,
                            const GmmParams& params, const std::function<void()>& checkpoint) {
  CheckData(data, "GMM selection");
  SKILL_THROW_UNLESS(k_min >= 1, "GMM selection: k_min must be >= 1, got " << k_min);
  SKILL_THROW_UNLESS(k_max >= k_min, "GMM selection: k_max = " << k_max << " is below k_min = " << k_min);
  CheckParams(params);
  const Eigen::Index n = data.rows();
  const auto dim = static_cast<int>(data.cols());
  const PaddedData x = Pad(data, /*standardise=*/true);
  GmmSelection selection;
  double best_bic = std::numeric_limits<double>::infinity();
  for (int k = k_min; k <= k_max; ++k) {
    if (k > n || GmmFreeParameters(k, dim) >= n) continue;
    if (checkpoint) checkpoint();
    GmmFit fit = FitPadded(x, k, params, checkpoint ? &checkpoint : nullptr);
    const double bic = Bic(fit.log_likelihood, GmmFreeParameters(fit.model.size(), dim), n);
    selection.ks.push_back(k);
    selection.bic.push_back(bic);
    selection.log_likelihood.push_back(fit.log_likelihood);
    if (bic < best_bic) {
      best_bic = bic;
      selection.k = k;
      selection.best = std::move(fit);
    }
  }
  SKILL_THROW_UNLESS(!selection.ks.empty(), "GMM selection: no K in [" << k_min << ", " << k_max
                                                << "] can be fitted to N = " << n << " rows of dimension " << dim
                                                << " (K needs more rows than its " << GmmFreeParameters(k_min, dim)
                                                << "+ free parameters)");
  return selection;
}

}  // namespace skill::learning
