// Gaussian mixture model of the aligned demonstrations, fitted by EM with the number of components chosen
// by BIC (paper section 2.3, eq. 1-3).
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

namespace skill::learning {

/// One Gaussian of a mixture: p(k) = prior (paper eq. 2), p(xi | k) = N(xi; mean, covariance) (paper eq. 3).
struct GaussianComponent {
  double prior = 0.0;
  Eigen::VectorXd mean;        ///< D
  Eigen::MatrixXd covariance;  ///< D x D, symmetric positive-definite
};

/// A Gaussian mixture p(xi) = sum_k p(k) p(xi | k), paper eq. 1.
struct Gmm {
  std::vector<GaussianComponent> components;

  /// D, the length of each mean (0 for an empty model).
  int dimension() const;
  /// K, the number of components.
  int size() const;

  /// Total log-likelihood sum_i log p(xi_i) of the rows of `data` (N x D), paper eq. 1-3, evaluated with
  /// Cholesky factors and log-sum-exp so that it stays finite far from every component (terms more than
  /// e^40 below the largest of their row, which cannot change it in double precision, are skipped).
  /// @throws LearningError if the model breaks its invariants, data.cols() != dimension() or data has a
  /// non-finite entry.
  double LogLikelihood(const Eigen::Ref<const Eigen::MatrixXd>& data) const;

  /// Throws LearningError naming the component and the problem unless: there is at least one component;
  /// every mean has the same length D >= 1 and every covariance is D x D; all values are finite; every
  /// prior is in (0, 1] and the priors sum to 1 within 1e-9; every covariance is symmetric (within 1e-9 of
  /// its largest entry) and positive-definite (its Cholesky factorisation succeeds).
  void CheckInvariants() const;
};

/// Settings of the EM fit.
struct GmmParams {
  /// Upper bound on EM iterations (M-steps); 0 returns the k-means initialisation.
  int max_iterations = 200;
  /// EM stops when |L_t - L_{t-1}| <= tolerance * max(|L_{t-1}|, N), with L the total log-likelihood of
  /// the internally standardised data (so the test does not depend on the units of the columns; the floor
  /// of one nat per row keeps it meaningful when L is near 0).
  double tolerance = 1e-6;
  /// Added to each covariance diagonal entry d after every M-step, as a fraction of the data's variance in
  /// dimension d (EM runs on standardised data, where this is a plain ridge). A dimension with zero
  /// variance gets the absolute value instead. Keeps covariances positive-definite; 0 disables it.
  double regularization = 1e-6;
  /// Seed of the (greedy) k-means++ initialisation.
  std::uint64_t seed = 1;
  /// SQUAREM acceleration (Varadhan and Roland 2008, scheme S3; beyond the paper): after two EM steps,
  /// extrapolate along them and take one EM step from there, kept only if its likelihood beats the second
  /// EM step. Same fixed points as EM and the likelihood history still never decreases, in several times
  /// fewer iterations where EM is slow (overlapping components). false gives plain EM.
  bool accelerate = true;
  /// A component whose total responsibility falls below 1e-3 rows (or whose covariance is not
  /// positive-definite) is re-seeded at the worst-explained row, at most this many times per fit; after
  /// that, collapsed components are dropped, so the model may end with fewer components than asked for.
  int max_reseeds = 10;
};

/// The outcome of an EM fit.
struct GmmFit {
  Gmm model;
  double log_likelihood = 0.0;  ///< total log-likelihood of the data under `model`
  int iterations = 0;           ///< EM iterations (M-steps, SQUAREM's stabilising ones included) performed
  bool converged = false;       ///< whether the tolerance test passed before max_iterations
  int reseeds = 0;              ///< collapsed components re-seeded
  int dropped = 0;              ///< collapsed components dropped (model.size() = k - dropped)
  /// Total log-likelihood of the initial model and of every model accepted after it (at most
  /// iterations + 1 entries, the last equal to log_likelihood). EM and the accepted SQUAREM steps never
  /// lower it in exact arithmetic without a regulariser; the regulariser can lower it by a negligible
  /// amount, a re-seed by more.
  std::vector<double> log_likelihood_history;
};

/// Fits a K-component full-covariance GMM to the rows of `data` (N x D) by EM (paper section 2.3):
/// the columns are standardised, k-means (KMeans, seeded with params.seed, stopped at a 1e-4 relative
/// inertia gain) gives the initial clusters, the E-step uses Cholesky factors and log-sum-exp, the M-step
/// adds the covariance regulariser, SQUAREM accelerates unless params.accelerate is false; the model is
/// transformed back to the units of `data`. Deterministic. Rows are processed in the order of the first
/// column (time, for the paper's data), which lets the E-step skip components far away in time; the result
/// depends on the order of rows only through ties in that column. D = 4 runs on fixed-size types without
/// allocating in the iterations; other D use dynamic-size Eigen types.
/// @throws LearningError if k < 1, k > N, data has no column or a non-finite entry, or params are out of
/// range (max_iterations < 0, tolerance or regularization negative or not finite, max_reseeds < 0).
GmmFit FitGmm(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, const GmmParams& params = {});

/// EM as in FitGmm but started from `initial` instead of k-means (params.seed is unused). The initial
/// covariances are used as given, without the regulariser.
/// @throws LearningError as FitGmm, or if `initial` breaks its invariants or its dimension is not
/// data.cols().
GmmFit RefineGmm(const Eigen::Ref<const Eigen::MatrixXd>& data, const Gmm& initial, const GmmParams& params = {});

/// Free parameters of a K-component full-covariance GMM in D dimensions:
/// K*D*(D+1)/2 (covariances) + K*D (means) + (K-1) (priors), i.e. 15K-1 for D = 4.
/// @throws LearningError if k < 1 or d < 1.
int GmmFreeParameters(int k, int d);

/// Bayesian information criterion, BIC = -2 * log_likelihood + free_parameters * ln(n) (paper ref. [35]).
/// @throws LearningError if n < 1 or free_parameters < 0.
double Bic(double log_likelihood, int free_parameters, Eigen::Index n);

/// The outcome of SelectGmmByBic.
struct GmmSelection {
  GmmFit best;                          ///< the fit with the smallest BIC
  int k = 0;                            ///< the K asked for in that fit (best.model.size() if nothing dropped)
  std::vector<int> ks;                  ///< every K fitted, increasing
  std::vector<double> bic;              ///< BIC of each fit in ks
  std::vector<double> log_likelihood;   ///< total log-likelihood of each fit in ks

  /// The BIC of the chosen K (the smallest in `bic`).
  double chosen_bic() const {
    for (std::size_t i = 0; i < ks.size(); ++i) {
      if (ks[i] == k) return bic[i];
    }
    return 0.0;
  }
};

/// Fits K = k_min..k_max with FitGmm (same params for all) and returns the fit with the smallest BIC
/// (paper section 2.3), the smaller K on a tie. K is skipped when K > N or its free-parameter count is
/// >= N. BIC counts the parameters of the components actually kept.
/// `checkpoint`, if set, is called before each K is fitted and before each EM iteration; whatever it throws stops
/// the sweep (a server's cancelled call: the work between two calls is one EM iteration).
/// @throws LearningError if k_min < 1, k_max < k_min, no K in the range can be fitted, or as FitGmm.
GmmSelection SelectGmmByBic(const Eigen::Ref<const Eigen::MatrixXd>& data, int k_min = 1, int k_max = 10,
                            const GmmParams& params = {}, const std::function<void()>& checkpoint = {});

}  // namespace skill::learning
