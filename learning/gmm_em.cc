// The EM fit of a Gaussian mixture (paper section 2.3): k-means initialisation, E- and M-steps with SQUAREM
// acceleration, collapsed components re-seeded or dropped; FitGmm and RefineGmm.
#include "learning/gmm.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/gmm_mixture.h"
#include "learning/kmeans.h"

namespace skill::learning {

using namespace gmm_internal;  // NOLINT(build/namespaces): the mixture's working form this file fits

namespace {

// EM on padded (standardised) data, paper section 2.3. All buffers are allocated by the constructor;
// an iteration allocates nothing.
template <int D>
class EmSolver {
 public:
  using Vec = typename Component<D>::Vec;
  using Mat = typename Component<D>::Mat;
  using FirstMoments = Eigen::Array<double, kAccumulateChunk, D>;
  using SecondMoments = Eigen::Array<double, kAccumulateChunk, D == Eigen::Dynamic ? Eigen::Dynamic : D * (D + 1) / 2>;

  EmSolver(const PaddedData& x, const GmmParams& params, std::vector<Component<D>> components,
           const std::function<void()>* checkpoint = nullptr)
      : checkpoint_(checkpoint),
        x_(x),
        params_(params),
        dim_(D == Eigen::Dynamic ? x.dim() : D),
        current_(std::move(components)),
        previous_(current_),
        middle_(current_),
        trial_(current_),
        scratch_(x.padded_rows(), static_cast<int>(current_.size())),
        first_moments_(kAccumulateChunk, dim_),
        second_moments_(kAccumulateChunk, dim_ * (dim_ + 1) / 2),
        centred_(kAccumulateChunk, dim_),
        first_(Vec::Zero(dim_)),
        second_(Mat::Zero(dim_, dim_)),
        pooled_(Mat::Zero(dim_, dim_)) {
    collapsed_.reserve(current_.size());
    reseed_rows_.reserve(current_.size());
  }

  GmmFit Run() {
    GmmFit fit;
    fit.log_likelihood_history.reserve(static_cast<std::size_t>(params_.max_iterations) + 1);
    // Initial covariances that are not positive-definite (only possible without a regulariser) are
    // handled as collapsed components, exactly as after an M-step.
    collapsed_.clear();
    for (int j = 0; j < static_cast<int>(current_.size()); ++j) {
      if (!current_[static_cast<std::size_t>(j)].Factorise()) collapsed_.push_back(j);
    }
    if (!collapsed_.empty()) HandleCollapsed(fit, current_);
    double log_likelihood = EStep(current_);
    fit.log_likelihood_history.push_back(log_likelihood + x_.log_likelihood_offset());

    // Takes `candidate` (E-step done, log-likelihood `value`) as the new model; returns true on convergence.
    const auto accept = [&](std::vector<Component<D>>& candidate, double value, bool disrupted) {
      std::swap(current_, candidate);
      fit.log_likelihood_history.push_back(value + x_.log_likelihood_offset());
      const double scale = std::max(std::abs(log_likelihood), static_cast<double>(x_.n));
      const bool converged = !disrupted && std::abs(value - log_likelihood) <= params_.tolerance * scale;
      log_likelihood = value;
      return converged;
    };
    while (fit.iterations < params_.max_iterations) {
      if (checkpoint_ != nullptr && *checkpoint_) (*checkpoint_)();  // may throw: the caller stops the fit
      // Two plain EM steps theta0 -> theta1 -> theta2 (paper section 2.3); theta0 and theta1 are kept in
      // previous_ and middle_ for the extrapolation.
      bool disrupted = MStep(fit, current_, middle_);
      if (accept(middle_, EStep(middle_), disrupted)) {
        fit.converged = true;
        break;
      }
      std::swap(previous_, middle_);  // previous_ = theta0, current_ = theta1
      if (!params_.accelerate || disrupted || fit.iterations >= params_.max_iterations) continue;
      disrupted = MStep(fit, current_, middle_);
      if (accept(middle_, EStep(middle_), disrupted)) {
        fit.converged = true;
        break;
      }
      // middle_ = theta1, current_ = theta2.
      if (disrupted || fit.iterations >= params_.max_iterations) continue;
      // SQUAREM (Varadhan and Roland 2008, scheme S3), beyond the paper: extrapolate along the EM path,
      // then take one EM step from there, and keep the result only if it beats theta2.
      if (!Extrapolate()) continue;
      const double theta2_log_likelihood = log_likelihood;
      const int reseeds = fit.reseeds;
      const int dropped = fit.dropped;
      EStep(trial_);
      disrupted = MStep(fit, trial_, previous_);  // previous_ (theta0) is no longer needed
      const double value = disrupted ? -std::numeric_limits<double>::infinity() : EStep(previous_);
      fit.reseeds = reseeds;  // a discarded candidate's re-seeds and drops do not count
      fit.dropped = dropped;
      if (value >= theta2_log_likelihood) {
        if (accept(previous_, value, false)) {
          fit.converged = true;
          break;
        }
      } else {
        EStep(current_);  // back to theta2's responsibilities
      }
    }
    fit.log_likelihood = fit.log_likelihood_history.back();
    fit.model = ToModel();
    return fit;
  }

 private:
  // Responsibilities and log-likelihood of `components` in scratch_.
  double EStep(std::vector<Component<D>>& components) {
    for (Component<D>& c : components) c.UpdateLogConstant();
    return EvaluateMixture<D>(x_, components, /*responsibilities=*/true, scratch_);
  }

  // SQUAREM S3 step from theta0 = previous_, theta1 = middle_, theta2 = current_ into trial_:
  // theta' = theta0 - 2 alpha r + alpha^2 v with r = theta1 - theta0, v = theta2 - 2 theta1 + theta0 and
  // alpha = -|r| / |v| (all parameters in the standardised frame). alpha = -1 would give theta2; when
  // theta' is not a valid mixture (a prior <= 0 or a covariance not positive-definite) alpha is moved
  // halfway towards -1, a few times. Returns false if no useful valid step was found.
  bool Extrapolate() {
    double r2 = 0.0;
    double v2 = 0.0;
    for (std::size_t j = 0; j < current_.size(); ++j) {
      const Component<D>& a = previous_[j];
      const Component<D>& b = middle_[j];
      const Component<D>& c = current_[j];
      r2 += Square(b.prior - a.prior) + (b.mean - a.mean).squaredNorm() + (b.covariance - a.covariance).squaredNorm();
      v2 += Square(c.prior - 2.0 * b.prior + a.prior) + (c.mean - 2.0 * b.mean + a.mean).squaredNorm() +
            (c.covariance - 2.0 * b.covariance + a.covariance).squaredNorm();
    }
    if (!(v2 > 0.0)) return false;
    double alpha = -std::sqrt(r2 / v2);
    for (int attempt = 0; attempt < kExtrapolationAttempts && alpha < -1.0; ++attempt) {
      if (BuildExtrapolated(alpha)) return true;
      alpha = 0.5 * (alpha - 1.0);
    }
    return false;
  }

  bool BuildExtrapolated(double alpha) {
    trial_ = current_;  // same size: no allocation
    const double cr = -2.0 * alpha;
    const double cv = alpha * alpha;
    double prior_sum = 0.0;
    for (std::size_t j = 0; j < trial_.size(); ++j) {
      const Component<D>& a = previous_[j];
      const Component<D>& b = middle_[j];
      const Component<D>& c = current_[j];
      Component<D>& t = trial_[j];
      t.prior = a.prior + cr * (b.prior - a.prior) + cv * (c.prior - 2.0 * b.prior + a.prior);
      if (!(t.prior > 0.0)) return false;
      prior_sum += t.prior;
      t.mean = a.mean + cr * (b.mean - a.mean) + cv * (c.mean - 2.0 * b.mean + a.mean);
      t.covariance = a.covariance + cr * (b.covariance - a.covariance) +
                     cv * (c.covariance - 2.0 * b.covariance + a.covariance);
      if (!t.Factorise()) return false;
    }
    for (Component<D>& t : trial_) t.prior /= prior_sum;  // 1 up to rounding
    return true;
  }

  static double Square(double v) { return v * v; }

  // Weighted moments of the rows about `shift` (the previous mean, close to the new one, which keeps the
  // one-pass second moment accurate): returns the total weight.
  double Accumulate(const double* weights, const Vec& shift, Vec& first, Mat& second) {
    if constexpr (D == Eigen::Dynamic) {
      return AccumulateWith(weights, shift, first, second, first_moments_, second_moments_, centred_);
    } else {
      // Local accumulators: the compiler knows that nothing else writes them and keeps them in registers.
      FirstMoments first_moments;
      SecondMoments second_moments;
      FirstMoments centred;
      return AccumulateWith(weights, shift, first, second, first_moments, second_moments, centred);
    }
  }

  double AccumulateWith(const double* weights, const Vec& shift, Vec& first, Mat& second, FirstMoments& first_moments,
                        SecondMoments& second_moments, FirstMoments& centred) const {
    using Small = Eigen::Array<double, kAccumulateChunk, 1>;
    using SmallMap = Eigen::Map<const Small>;
    const Eigen::Index rows = x_.padded_rows();
    const double* base = x_.values.data();
    Small weight = Small::Zero();
    first_moments.setZero();
    second_moments.setZero();
    for (Eigen::Index i0 = 0; i0 < rows; i0 += kAccumulateChunk) {
      const SmallMap r(weights + i0);
      if ((r == 0.0).all()) continue;  // rows this component does not explain (see EvaluateMixture)
      weight += r;
      int pair = 0;
      for (int d = 0; d < dim_; ++d) {
        centred.col(d) = SmallMap(base + d * rows + i0) - shift(d);
        const Small weighted = r * centred.col(d);
        first_moments.col(d) += weighted;
        for (int e = 0; e <= d; ++e) second_moments.col(pair++) += weighted * centred.col(e);
      }
    }
    int pair = 0;
    for (int d = 0; d < dim_; ++d) {
      first(d) = first_moments.col(d).sum();
      for (int e = 0; e <= d; ++e) second(d, e) = second(e, d) = second_moments.col(pair++).sum();
    }
    return weight.sum();
  }

  // M-step of EM with the covariance regulariser (paper section 2.3), from the responsibilities of `from`
  // (the latest E-step) into `to`. Returns whether a component was re-seeded or dropped.
  bool MStep(GmmFit& fit, const std::vector<Component<D>>& from, std::vector<Component<D>>& to) {
    ++fit.iterations;
    to = from;  // the vectors keep their capacity: no allocation
    collapsed_.clear();
    const auto n = static_cast<double>(x_.n);
    for (int j = 0; j < static_cast<int>(to.size()); ++j) {
      Component<D>& c = to[static_cast<std::size_t>(j)];
      const double weight = Accumulate(scratch_.terms.col(j).data(), c.mean, first_, second_);
      if (!(weight >= kCollapsedWeight)) {
        collapsed_.push_back(j);
        continue;
      }
      first_ /= weight;  // the shift of the mean
      c.mean += first_;
      c.covariance = second_ / weight;
      c.covariance.noalias() -= first_ * first_.transpose();
      c.covariance.diagonal().array() += params_.regularization;
      c.prior = weight / n;
      if (!c.mean.allFinite() || !c.Factorise()) collapsed_.push_back(j);
    }
    if (collapsed_.empty()) return false;
    HandleCollapsed(fit, to);
    return true;
  }

  // Re-seeds (while the budget lasts) or drops the components listed in collapsed_, then renormalises the
  // priors. A re-seeded component sits on the row the mixture explains worst, with the pooled covariance
  // of the healthy components and the weight of one row.
  void HandleCollapsed(GmmFit& fit, std::vector<Component<D>>& components) {
    pooled_.setZero();
    double pooled_weight = 0.0;
    for (int j = 0, next = 0; j < static_cast<int>(components.size()); ++j) {
      if (next < static_cast<int>(collapsed_.size()) && collapsed_[static_cast<std::size_t>(next)] == j) {
        ++next;
        continue;
      }
      const Component<D>& c = components[static_cast<std::size_t>(j)];
      pooled_ += c.prior * c.covariance;
      pooled_weight += c.prior;
    }
    SKILL_THROW_UNLESS(pooled_weight > 0.0, "GMM: no component has a positive-definite covariance (regularization = "
                                                << params_.regularization << "; the data may be degenerate)");
    pooled_ /= pooled_weight;
    const bool have_likelihoods = !fit.log_likelihood_history.empty();
    reseed_rows_.clear();
    for (auto it = collapsed_.rbegin(); it != collapsed_.rend(); ++it) {
      Component<D>& c = components[static_cast<std::size_t>(*it)];
      bool reseeded = false;
      if (fit.reseeds < params_.max_reseeds) {
        const Eigen::Index row = WorstExplainedRow(have_likelihoods);
        reseed_rows_.push_back(row);
        for (int d = 0; d < dim_; ++d) c.mean(d) = x_.values(row, d);
        c.covariance = pooled_;
        c.prior = 1.0 / static_cast<double>(x_.n);
        reseeded = c.Factorise();
      }
      if (reseeded) {
        ++fit.reseeds;
      } else {
        components.erase(components.begin() + *it);
        ++fit.dropped;
      }
    }
    double total = 0.0;
    for (const Component<D>& c : components) total += c.prior;
    for (Component<D>& c : components) c.prior /= total;
  }

  // The row with the smallest log-likelihood under the mixture (the first row before any E-step), not
  // already used for a re-seed in this step.
  Eigen::Index WorstExplainedRow(bool have_likelihoods) const {
    Eigen::Index worst = -1;
    for (Eigen::Index i = 0; i < x_.n; ++i) {
      if (std::find(reseed_rows_.begin(), reseed_rows_.end(), i) != reseed_rows_.end()) continue;
      if (worst < 0 || (have_likelihoods && scratch_.row_log_likelihood(i) < scratch_.row_log_likelihood(worst))) {
        worst = i;
      }
    }
    return worst >= 0 ? worst : 0;
  }

  Gmm ToModel() const {
    Gmm model;
    model.components.reserve(current_.size());
    const Eigen::MatrixXd scale_outer = x_.scale * x_.scale.transpose();
    for (const Component<D>& c : current_) {
      GaussianComponent out;
      out.prior = c.prior;
      out.mean = x_.scale.cwiseProduct(Eigen::VectorXd(c.mean)) + x_.center;
      out.covariance = Eigen::MatrixXd(c.covariance).cwiseProduct(scale_outer);
      out.covariance = 0.5 * (out.covariance + out.covariance.transpose()).eval();
      model.components.push_back(std::move(out));
    }
    return model;
  }

  const std::function<void()>* checkpoint_;
  const PaddedData& x_;
  const GmmParams& params_;
  const int dim_;
  std::vector<Component<D>> current_;   // the accepted model
  std::vector<Component<D>> previous_;  // SQUAREM's theta0
  std::vector<Component<D>> middle_;    // SQUAREM's theta1, or the EM step being computed
  std::vector<Component<D>> trial_;     // SQUAREM's extrapolated model
  MixtureScratch scratch_;
  FirstMoments first_moments_;  // M-step accumulators of the dynamic-size path
  SecondMoments second_moments_;
  FirstMoments centred_;
  Vec first_;  // M-step moments
  Mat second_;
  Mat pooled_;
  std::vector<int> collapsed_;  // increasing
  std::vector<Eigen::Index> reseed_rows_;
};

// Initial components from k-means on the working (standardised) data, paper section 2.3: cluster means,
// covariances and proportions. A cluster with too few rows for a full covariance gets the pooled
// within-cluster covariance instead.
template <int D>
std::vector<Component<D>> InitialComponents(const PaddedData& x, int k, const GmmParams& params) {
  const int dim = x.dim();
  const auto view = x.values.topRows(x.n);
  const KMeansResult clusters = KMeans(view, k, params.seed, kKMeansIterations, kKMeansTolerance);
  std::vector<Component<D>> components(static_cast<std::size_t>(k), Component<D>(dim));
  std::vector<int> counts(static_cast<std::size_t>(k), 0);
  for (Eigen::Index i = 0; i < x.n; ++i) {
    const auto label = static_cast<std::size_t>(clusters.labels[static_cast<std::size_t>(i)]);
    ++counts[label];
    for (int d = 0; d < dim; ++d) components[label].mean(d) += view(i, d);
  }
  for (std::size_t j = 0; j < components.size(); ++j) components[j].mean /= static_cast<double>(counts[j]);
  typename Component<D>::Mat pooled = Component<D>::Mat::Zero(dim, dim);
  typename Component<D>::Vec row = Component<D>::Vec::Zero(dim);
  for (Eigen::Index i = 0; i < x.n; ++i) {
    Component<D>& c = components[static_cast<std::size_t>(clusters.labels[static_cast<std::size_t>(i)])];
    for (int d = 0; d < dim; ++d) row(d) = view(i, d) - c.mean(d);
    c.covariance += row * row.transpose();
  }
  for (std::size_t j = 0; j < components.size(); ++j) {
    pooled += components[j].covariance;
    components[j].covariance /= static_cast<double>(counts[j]);
  }
  pooled /= static_cast<double>(x.n);
  for (std::size_t j = 0; j < components.size(); ++j) {
    Component<D>& c = components[j];
    if (counts[j] <= dim) c.covariance = pooled;
    c.covariance.diagonal().array() += params.regularization;
    c.prior = static_cast<double>(counts[j]) / static_cast<double>(x.n);
  }
  return components;
}

}  // namespace

namespace gmm_internal {

GmmFit FitPadded(const PaddedData& x, int k, const GmmParams& params, const std::function<void()>* checkpoint) {
  return WithDimension(x.dim(), [&](auto tag) {
    constexpr int D = decltype(tag)::value;
    return EmSolver<D>(x, params, InitialComponents<D>(x, k, params), checkpoint).Run();
  });
}

}  // namespace gmm_internal

GmmFit FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, const GmmParams& params) {
  CheckData(data, "GMM fit");
  SKILL_THROW_UNLESS(k >= 1, "GMM fit: number of components k must be >= 1, got " << k);
  SKILL_THROW_UNLESS(k <= data.rows(),
                     "GMM fit: number of components k = " << k << " exceeds the number of rows N = " << data.rows());
  CheckParams(params);
  return FitPadded(Pad(data, /*standardise=*/true), k, params);
}

GmmFit RefineGmm(const Eigen::Ref<const Eigen::MatrixXd>& data, const Gmm& initial, const GmmParams& params) {
  CheckData(data, "GMM refine");
  initial.CheckInvariants();
  SKILL_THROW_UNLESS(initial.dimension() == data.cols(), "GMM refine: initial model has dimension "
                                                             << initial.dimension() << " but data has " << data.cols()
                                                             << " columns");
  CheckParams(params);
  const PaddedData x = Pad(data, /*standardise=*/true);
  return WithDimension(x.dim(), [&](auto tag) {
    constexpr int D = decltype(tag)::value;
    std::vector<Component<D>> components;
    components.reserve(initial.components.size());
    const Eigen::MatrixXd scale_outer = x.scale * x.scale.transpose();
    for (const GaussianComponent& in : initial.components) {
      Component<D> c(x.dim());
      c.prior = in.prior;
      c.mean = (in.mean - x.center).cwiseQuotient(x.scale);
      c.covariance = in.covariance.cwiseQuotient(scale_outer);
      components.push_back(std::move(c));
    }
    return EmSolver<D>(x, params, std::move(components)).Run();
  });
}

}  // namespace skill::learning
