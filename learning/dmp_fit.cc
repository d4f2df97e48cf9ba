// Learning a DMP from one demonstration (paper eq. 9-11): the forcing term the demonstration needs, the
// progress polynomial of the demonstrated goal shifts, the regression of the weights and the automatic basis
// count; and measuring how well a model reproduces a demonstration.
#include "learning/dmp.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/dmp_system.h"
#include "learning/metrics.h"

namespace skill::learning {

using namespace dmp_internal;  // NOLINT(build/namespaces): the system this file fits

namespace {

// Degree of the progress polynomial LearnDmp fits for the demonstrated goal shifts, at most samples - 1.
// A global polynomial resolves features about 1/degree of the motion long; 12 measured as good as 16 in
// generalisation similarity (8 and 10 a little worse) and is cheaper to evaluate.
constexpr int kProgressDegree = 12;
// Where the demonstration is nearly at rest the fit of the progress rate is weighted by
// 1 / (speed + kProgressSpeedFloor * mean speed)^2 instead of 1 / speed^2.
constexpr double kProgressSpeedFloor = 0.1;
// Weight of the integral of the squared third derivative of sigma against the mean squared relative rate
// error. It keeps the offset's jerk near that of a smooth progress (the kinks of a GMR mean are not copied).
constexpr double kProgressJerkWeight = 1e-6;

void ValidateDemonstration(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& y,
                           const char* what) {
  SKILL_THROW_UNLESS(t.size() == y.rows(),
                     what << ": " << t.size() << " timestamps but " << y.rows() << " positions");
  SKILL_THROW_UNLESS(t.size() >= kMinDmpSamples,
                     what << ": " << t.size() << " samples, at least " << kMinDmpSamples << " needed");
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(t(i)),
                       what << ": sample " << i << ": time is not finite (" << t(i) << ")");
    for (int j = 0; j < 3; ++j) {
      SKILL_THROW_UNLESS(std::isfinite(y(i, j)), what << ": sample " << i << ": "
                                                      << "xyz"[j] << " is not finite (" << y(i, j) << ")");
    }
    if (i > 0) {
      SKILL_THROW_UNLESS(t(i) > t(i - 1), what << ": sample " << i << ": time " << t(i)
                                               << " s does not increase (previous " << t(i - 1) << " s)");
    }
  }
}

// Fornberg's recursion for finite-difference weights: c(j, d) weights sample j of the stencil `nodes`
// (n <= 6 of them) for the d-th derivative at z, d = 0..2.
using StencilWeights = Eigen::Matrix<double, 6, 3>;
void FiniteDifferenceWeights(double z, const double* nodes, int n, StencilWeights* c) {
  c->setZero();
  (*c)(0, 0) = 1.0;
  double c1 = 1.0;
  double c4 = nodes[0] - z;
  for (int i = 1; i < n; ++i) {
    const int top = std::min(i, 2);
    double c2 = 1.0;
    const double c5 = c4;
    c4 = nodes[i] - z;
    for (int j = 0; j < i; ++j) {
      const double c3 = nodes[i] - nodes[j];
      c2 *= c3;
      if (j == i - 1) {
        for (int d = top; d >= 1; --d) {
          (*c)(i, d) = c1 * (d * (*c)(i - 1, d - 1) - c5 * (*c)(i - 1, d)) / c2;
        }
        (*c)(i, 0) = -c1 * c5 * (*c)(i - 1, 0) / c2;
      }
      for (int d = top; d >= 1; --d) (*c)(j, d) = (c4 * (*c)(j, d) - d * (*c)(j, d - 1)) / c3;
      (*c)(j, 0) = c4 * (*c)(j, 0) / c3;
    }
    c1 = c2;
  }
}

// First and second derivatives of y with respect to u by fourth-order finite differences: five-point
// stencils, centred inside and shifted to one side near the ends, where the second derivative takes six
// points to stay fourth order (fewer when the demonstration is shorter). The ends matter: the forcing term
// there decides how precisely the rollout reaches the goal, and a low-order one-sided stencil is an order
// of magnitude less accurate than a centred one.
void Differentiate(const Eigen::VectorXd& u, const Eigen::Ref<const Positions>& y, Positions* dy,
                   Positions* ddy) {
  const Eigen::Index n = u.size();
  dy->resize(n, 3);
  ddy->resize(n, 3);
  StencilWeights c;
  auto apply = [&](Eigen::Index at, int width, int order, Positions* out) {
    width = static_cast<int>(std::min<Eigen::Index>(width, n));
    const Eigen::Index first = std::clamp<Eigen::Index>(at - (width - 1) / 2, 0, n - width);
    FiniteDifferenceWeights(u(at), u.data() + first, width, &c);
    Eigen::RowVector3d sum = Eigen::RowVector3d::Zero();
    for (int j = 0; j < width; ++j) sum += c(j, order) * y.row(first + j);
    out->row(at) = sum;
  };
  for (Eigen::Index i = 0; i < n; ++i) {
    const bool centred = i >= 2 && i + 2 < n;
    apply(i, 5, 1, dy);
    apply(i, centred ? 5 : 6, 2, ddy);
  }
}

// Bernstein basis polynomials B_{k,m}(u), k = 0..m, into basis[0..m] (de Casteljau's recurrence).
void BernsteinBasis(int m, double u, double* basis) {
  basis[0] = 1.0;
  for (int j = 1; j <= m; ++j) {
    basis[j] = u * basis[j - 1];
    for (int k = j - 1; k >= 1; --k) basis[k] = (1.0 - u) * basis[k] + u * basis[k - 1];
    basis[0] *= 1.0 - u;
  }
}

// Minimises d' H d / 2 - f' d over the simplex d >= 0, sum d = 1 (H positive definite), by a primal
// active-set method from the centre: each pass solves the equality-constrained problem on the free
// variables, steps back to the boundary if that leaves the simplex, or frees the variable with the most
// negative multiplier. Finite; the iteration cap only guards against cycling by rounding.
Eigen::VectorXd MinimiseOnSimplex(const Eigen::MatrixXd& h, const Eigen::VectorXd& f) {
  const Eigen::Index m = h.rows();
  Eigen::VectorXd d = Eigen::VectorXd::Constant(m, 1.0 / static_cast<double>(m));
  std::vector<bool> is_free(static_cast<std::size_t>(m), true);
  const double tolerance = 1e-13 * (h.cwiseAbs().maxCoeff() + f.cwiseAbs().maxCoeff());
  for (int iteration = 0; iteration < 50 * m; ++iteration) {
    std::vector<Eigen::Index> index;
    for (Eigen::Index i = 0; i < m; ++i) {
      if (is_free[static_cast<std::size_t>(i)]) index.push_back(i);
    }
    const Eigen::Index count = static_cast<Eigen::Index>(index.size());
    Eigen::MatrixXd h_free(count, count);
    Eigen::VectorXd f_free(count);
    for (Eigen::Index a = 0; a < count; ++a) {
      f_free(a) = f(index[a]);
      for (Eigen::Index b = 0; b < count; ++b) h_free(a, b) = h(index[a], index[b]);
    }
    // Stationarity H d = f + lambda 1 on the free set, with sum d = 1 fixing lambda.
    const Eigen::LLT<Eigen::MatrixXd> llt(h_free);
    if (llt.info() != Eigen::Success) break;  // not expected (H is positive definite); d stays feasible
    const Eigen::VectorXd x = llt.solve(f_free);
    const Eigen::VectorXd y = llt.solve(Eigen::VectorXd::Ones(count));
    const double lambda = (1.0 - x.sum()) / y.sum();
    const Eigen::VectorXd target = x + lambda * y;
    if (target.minCoeff() > 0.0) {
      for (Eigen::Index a = 0; a < count; ++a) d(index[a]) = target(a);
      const Eigen::VectorXd multiplier = (h * d - f).array() - lambda;
      Eigen::Index entering = -1;
      double most_negative = -tolerance;
      for (Eigen::Index i = 0; i < m; ++i) {
        if (!is_free[static_cast<std::size_t>(i)] && multiplier(i) < most_negative) {
          most_negative = multiplier(i);
          entering = i;
        }
      }
      if (entering < 0) break;  // KKT conditions hold
      is_free[static_cast<std::size_t>(entering)] = true;
      continue;
    }
    // Step from d towards the target until the first free variable reaches zero, and fix it there.
    double alpha = 1.0;
    Eigen::Index leaving = -1;
    for (Eigen::Index a = 0; a < count; ++a) {
      if (target(a) <= 0.0) {
        const double to_zero = d(index[a]) / (d(index[a]) - target(a));
        if (leaving < 0 || to_zero < alpha) {
          alpha = to_zero;
          leaving = index[a];
        }
      }
    }
    for (Eigen::Index a = 0; a < count; ++a) d(index[a]) += alpha * (target(a) - d(index[a]));
    d(leaving) = 0.0;
    is_free[static_cast<std::size_t>(leaving)] = false;
  }
  return d.cwiseMax(0.0) / d.cwiseMax(0.0).sum();
}

// The progress polynomial of DmpGoalShift::kDemonstrated or kDemonstratedSpeed (see there) from the
// demonstration's derivative dy (d/du) at the normalised times u; empty where that progress is undefined
// (a chord, or for kDemonstratedSpeed a path, shorter than kDmpMinDisplacementM). The unknowns are the
// increments d_k = b_{k+1} - b_k >= 0 (sum 1), so sigma is monotone from 0 to 1 by construction and
// sigma_u = n sum_k d_k B_{k,n-1}. They minimise, over the samples (trapezoid weights),
//   mean of ((sigma_u - rate) / (speed + floor))^2 + kProgressJerkWeight * integral of sigma_uuu^2,
// with rate the demonstrated progress rate and speed = |dy| / (path length): the direction of
// y' + (dG - dy0) sigma_u suffers in proportion to the rate error relative to the speed, most where the
// hand is slow. start_at_rest pins sigma_u(0) = 0 (d_0 = 0), so the rollout still starts at rest.
Eigen::VectorXd FitProgress(const Eigen::VectorXd& u, const Positions& dy, const Eigen::Vector3d& chord,
                            DmpGoalShift shift, bool start_at_rest) {
  const Eigen::Index samples = u.size();
  const int n = static_cast<int>(std::min<Eigen::Index>(kProgressDegree, samples - 1));
  Eigen::VectorXd rate(samples), speed(samples), weight(samples);
  for (Eigen::Index k = 0; k < samples; ++k) {
    speed(k) = dy.row(k).norm();
    const double left = k > 0 ? u(k) - u(k - 1) : 0.0;
    const double right = k + 1 < samples ? u(k + 1) - u(k) : 0.0;
    weight(k) = 0.5 * (left + right);
  }
  const double path = weight.dot(speed);
  const double length = chord.norm();
  if (shift == DmpGoalShift::kDemonstrated) {
    if (!(length >= kDmpMinDisplacementM)) return Eigen::VectorXd();
    rate = dy * (chord / (length * length));  // (y - y0) . chord / |chord|^2, differentiated
  } else {
    if (!(path >= kDmpMinDisplacementM)) return Eigen::VectorXd();
    rate = speed.array().square();
    rate /= weight.dot(rate);
  }
  speed /= path;
  const double floor = kProgressSpeedFloor;  // of the mean speed, which is now 1
  // Rate design matrix, one row per sample, weighted: n B_{k,n-1}(u) / (speed + floor).
  Eigen::MatrixXd design(samples, n);
  Eigen::VectorXd observed(samples);
  std::array<double, kMaxDmpProgressDegree + 1> basis{};
  for (Eigen::Index k = 0; k < samples; ++k) {
    BernsteinBasis(n - 1, u(k), basis.data());
    const double scale = std::sqrt(weight(k)) / (speed(k) + floor);
    for (int i = 0; i < n; ++i) design(k, i) = scale * n * basis[static_cast<std::size_t>(i)];
    observed(k) = scale * rate(k);
  }
  Eigen::MatrixXd normal = design.transpose() * design;
  Eigen::VectorXd rhs = design.transpose() * observed;
  if (n >= 3) {
    // sigma_uuu = n (n-1) (n-2) sum_i (d_{i+2} - 2 d_{i+1} + d_i) B_{i,n-3}; the integral of a product of
    // two Bernstein polynomials of degree m is a' G b with G_ij = C(m,i) C(m,j) / ((2m+1) C(2m,i+j)).
    const int m = n - 3;
    Eigen::MatrixXd second(m + 1, n);
    second.setZero();
    for (int i = 0; i <= m; ++i) {
      second(i, i) = 1.0;
      second(i, i + 1) = -2.0;
      second(i, i + 2) = 1.0;
    }
    Eigen::MatrixXd gram(m + 1, m + 1);
    for (int i = 0; i <= m; ++i) {
      for (int j = 0; j <= m; ++j) {
        gram(i, j) = Binomial(m, i) * Binomial(m, j) / ((2.0 * m + 1.0) * Binomial(2 * m, i + j));
      }
    }
    const double factor = static_cast<double>(n) * (n - 1) * (n - 2);
    normal += kProgressJerkWeight * factor * factor * second.transpose() * gram * second;
  }
  normal.diagonal().array() += 1e-12 * normal.trace() / n + std::numeric_limits<double>::min();
  Eigen::VectorXd increments(n);
  if (start_at_rest) {
    increments(0) = 0.0;
    increments.tail(n - 1) = MinimiseOnSimplex(normal.bottomRightCorner(n - 1, n - 1), rhs.tail(n - 1));
  } else {
    increments = MinimiseOnSimplex(normal, rhs);
  }
  Eigen::VectorXd coefficients(n + 1);
  coefficients(0) = 0.0;
  for (int k = 1; k <= n; ++k) coefficients(k) = std::min(1.0, coefficients(k - 1) + increments(k - 1));
  coefficients(n) = 1.0;
  return coefficients;
}

// What LearnDmp fits: target(n, j) ~ x_n phi_j(x_n), paper eq. 10 without its (G - y0).
struct RegressionData {
  Eigen::VectorXd u;      // normalised sample times
  Eigen::VectorXd phase;  // x(u)
  Positions target;       // x phi(x) the demonstration needs (kPaper: divided by its displacement scale)
};

// Normalised basis activations Psi_i(x) / sum_k Psi_k(x) (paper eq. 10), one row per sample.
Eigen::MatrixXd NormalisedActivations(const Eigen::VectorXd& phase, const DmpModel& model) {
  const Eigen::Index n = phase.size();
  const int count = model.basis_count();
  const Eigen::ArrayXd inverse_two_sigma2 = 0.5 / model.widths.array().square();
  Eigen::MatrixXd activations(n, count);
  Eigen::ArrayXd exponent(count);
  for (Eigen::Index k = 0; k < n; ++k) {
    exponent = -(phase(k) - model.centers.array()).square() * inverse_two_sigma2;
    const Eigen::ArrayXd psi = (exponent - exponent.maxCoeff()).exp();
    activations.row(k) = (psi / psi.sum()).matrix().transpose();
  }
  return activations;
}

void FitWeights(const RegressionData& data, DmpModel* model) {
  const int count = model->basis_count();
  const Eigen::ArrayXd x = data.phase.array();
  if (model->params.regression == DmpRegression::kLeastSquares) {
    // Features x Psi_i / sum Psi of the target x phi(x); a tiny ridge keeps the normal equations solvable
    // when the count approaches the sample count.
    const Eigen::MatrixXd features = NormalisedActivations(data.phase, *model).array().colwise() * x;
    Eigen::MatrixXd normal = features.transpose() * features;
    normal.diagonal().array() += 1e-8 * normal.trace() / count + std::numeric_limits<double>::min();
    model->weights = normal.ldlt().solve(features.transpose() * data.target);
    return;
  }
  // LWR: each weight a local regression through the origin of the target on s = x, weighted by Psi_i.
  model->weights.setZero(count, 3);
  const Eigen::ArrayXd x2 = x.square();
  for (int i = 0; i < count; ++i) {
    const double sigma = model->widths(i);
    const Eigen::ArrayXd psi = (-(x - model->centers(i)).square() / (2.0 * sigma * sigma)).exp();
    const double denominator = (psi * x2).sum();
    if (!(denominator > 1e-300)) continue;  // no sample near this basis function: leave it at zero
    const Eigen::ArrayXd psi_x = psi * x;
    for (int j = 0; j < 3; ++j) model->weights(i, j) = (psi_x * data.target.col(j).array()).sum() / denominator;
  }
}

double MotionRange(const Eigen::Ref<const Positions>& y) {
  return (y.colwise().maxCoeff() - y.colwise().minCoeff()).maxCoeff();
}

ReproductionError CompareWithDemonstration(const DmpModel& model, const Eigen::VectorXd& u,
                                           const Eigen::Ref<const Positions>& y, Positions* rollout) {
  rollout->resize(y.rows(), 3);
  const Eigen::Vector3d start = y.row(0).transpose();
  const Eigen::Vector3d goal = y.row(y.rows() - 1).transpose();
  Integrate(
      model, start, goal, y.rows(), [&u](Eigen::Index k) { return u(k); }, rollout);
  ReproductionError result;
  result.max_abs_m = (*rollout - y).cwiseAbs().maxCoeff();
  result.rms_m = std::sqrt((*rollout - y).rowwise().squaredNorm().mean());
  const double range = MotionRange(y);
  if (range > 1e-12) {
    result.fraction_of_range = result.max_abs_m / range;
  } else {
    result.fraction_of_range = result.max_abs_m == 0.0 ? 0.0 : std::numeric_limits<double>::infinity();
  }
  return result;
}

Eigen::VectorXd NormalisedTimes(const Eigen::Ref<const Eigen::VectorXd>& t) {
  const double duration = t(t.size() - 1) - t(0);
  return (t.array() - t(0)) / duration;
}
}  // namespace

DmpModel LearnDmp(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& y,
                  const DmpParams& params) {
  ValidateDmpParams(params);
  ValidateDemonstration(t, y, "LearnDmp");
  const Eigen::Index n = t.size();

  DmpModel model;
  model.params = params;
  model.tau = t(n - 1) - t(0);
  model.y0 = y.row(0).transpose();
  model.goal = y.row(n - 1).transpose();
  model.samples = n;

  RegressionData data;
  data.u = NormalisedTimes(t);
  data.phase = (-params.alpha_x * data.u.array()).exp();
  Positions dy, ddy;  // d/du and d^2/du^2: tau dy/dt and tau^2 d^2y/dt^2
  Differentiate(data.u, y, &dy, &ddy);
  model.start_velocity = dy.row(0).transpose() / model.tau;

  // The forcing term the demonstration needs, from paper eq. 9 solved for f at every sample (in u).
  const double stiffness = params.alpha_z * params.beta_z;
  const Eigen::RowVector3d goal_row = model.goal.transpose();
  const Eigen::RowVector3d shift = (model.goal - model.y0).transpose();
  const Positions spring = ddy + params.alpha_z * dy - stiffness * (goal_row.replicate(n, 1) - y);  // = F
  if (params.formulation == DmpFormulation::kPaper) {
    // F = x phi d: regress F / d on x (the same weights as regressing F on x d).
    const Eigen::Array3d scale = PaperScale(model.goal - model.y0, model.goal - model.y0);
    data.target = (spring.array().rowwise() / scale.transpose()).matrix();
  } else {
    if (UsesProgress(params)) {
      model.progress_coefficients =
          FitProgress(data.u, dy, model.goal - model.y0, params.goal_shift, params.start_at_rest);
      // No chord (or no path), no progress along it: the minimum-jerk blend is the documented fallback.
      if (model.progress_coefficients.size() == 0) model.params.goal_shift = DmpGoalShift::kMinimumJerk;
    }
    const ProgressShift progress(model.progress_coefficients, 1.0 / stiffness, params.alpha_z);
    // F = K (x phi - (G - y0) p): regress F / K + (G - y0) p on x.
    data.target = spring / stiffness;
    for (Eigen::Index k = 0; k < n; ++k) {
      double p, dp;
      GoalShift(model.params, progress, data.u(k), /*after_end=*/false, &p, &dp);
      data.target.row(k) += shift * p;
    }
  }

  if (params.basis_count > 0) {
    MakeBasis(params.basis_count, params, &model.centers, &model.widths);
    FitWeights(data, &model);
    return model;
  }
  // The smallest count that reproduces the demonstration within the tolerances (the paper's fixed 10
  // underfits its withdraw phase). The criteria as ratios to their allowance, passing at <= 1.
  const double demonstrated_smoothness = Smoothness(y);
  const double smoothness_allowance =
      params.auto_smoothness_tolerance * demonstrated_smoothness + 1e-7 * MotionRange(y);
  const double goal_allowance = std::max(params.auto_goal_tolerance * MotionRange(y), 1e-12);
  Positions rollout;
  DmpModel best;
  double best_score = std::numeric_limits<double>::infinity();
  auto passes = [&](int count) {
    MakeBasis(count, params, &model.centers, &model.widths);
    FitWeights(data, &model);
    const double error = CompareWithDemonstration(model, data.u, y, &rollout).fraction_of_range;
    const double roughness = (Smoothness(rollout) - demonstrated_smoothness) / smoothness_allowance;
    const double miss = (rollout.row(n - 1) - y.row(n - 1)).norm() / goal_allowance;
    const double score = std::max({error / params.auto_tolerance, roughness, miss});
    const bool ok = error < params.auto_tolerance && roughness <= 1.0 && miss <= 1.0;
    // Keep the smallest passing count, or else the best-scoring one.
    const bool best_passes = best.basis_count() > 0 && best_score <= 1.0;
    if (best.basis_count() == 0 || (ok && (!best_passes || count < best.basis_count())) ||
        (!ok && !best_passes && score < best_score)) {
      best_score = ok ? std::min(score, 1.0) : score;
      best = model;
    }
    return ok;
  };
  // Galloping (1, 2, 4, ...) to the first passing count, then bisection below it: O(log K) fits of cost
  // O(n K^2) each instead of K of them; it relies on the error falling with the count, which least squares
  // does up to the finite-difference floor (an exception only costs a slightly larger count).
  int failed = 0;
  int count = 1;
  while (true) {
    if (passes(count)) break;
    failed = count;
    if (count == params.max_basis_count) return best;
    count = std::min(2 * count, params.max_basis_count);
  }
  int passed = count;
  while (passed - failed > 1) {
    const int middle = failed + (passed - failed) / 2;
    if (passes(middle)) {
      passed = middle;
    } else {
      failed = middle;
    }
  }
  return best;
}

ReproductionError MeasureReproduction(const DmpModel& model, const Eigen::Ref<const Eigen::VectorXd>& t,
                                      const Eigen::Ref<const Positions>& y) {
  model.CheckInvariants();
  ValidateDemonstration(t, y, "MeasureReproduction");
  Positions buffer;
  return CompareWithDemonstration(model, NormalisedTimes(t), y, &buffer);
}

}  // namespace skill::learning
