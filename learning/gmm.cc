#include "learning/gmm.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <numeric>
#include <type_traits>
#include <utility>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/kmeans.h"

namespace skill::learning {
namespace {

// Rows are processed in fixed-size chunks so that Eigen vectorises across rows (the dimension is only 4).
constexpr int kChunk = 8;
// The M-step keeps 1 + D + D(D+1)/2 accumulators live; a smaller chunk keeps them near the registers.
constexpr int kAccumulateChunk = 4;
static_assert(kChunk % kAccumulateChunk == 0, "padding must suit both kernels");
constexpr double kLog2Pi = 1.8378770664093454836;
// A component explaining less than this many rows has collapsed: it carries no information and its
// M-step would divide by (nearly) zero.
constexpr double kCollapsedWeight = 1e-3;
constexpr int kKMeansIterations = 100;
// k-means only initialises EM, which refines the partition anyway: stop once an iteration gains < 0.01 %.
constexpr double kKMeansTolerance = 1e-4;
// SQUAREM halves its step towards the plain EM step at most this many times to find a valid mixture.
constexpr int kExtrapolationAttempts = 4;
// exp(-40) = 4e-18: a mixture term this far below the largest one of its row is below double precision.
constexpr double kNegligibleLog = -40.0;
constexpr double kExpFloor = -100.0;

using Chunk = Eigen::Array<double, kChunk, 1>;
using ConstChunkMap = Eigen::Map<const Chunk>;
using ChunkMap = Eigen::Map<Chunk>;

void CheckFinite(const Eigen::Ref<const Eigen::MatrixXd>& data, const char* what) {
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    for (Eigen::Index i = 0; i < data.rows(); ++i) {
      SKILL_THROW_UNLESS(std::isfinite(data(i, d)),
                         what << ": data row " << i << " column " << d << " is not finite (" << data(i, d) << ")");
    }
  }
}

void CheckParams(const GmmParams& params) {
  SKILL_THROW_UNLESS(params.max_iterations >= 0, "GMM: max_iterations must be >= 0, got " << params.max_iterations);
  SKILL_THROW_UNLESS(std::isfinite(params.tolerance) && params.tolerance >= 0.0,
                     "GMM: tolerance must be finite and >= 0, got " << params.tolerance);
  SKILL_THROW_UNLESS(std::isfinite(params.regularization) && params.regularization >= 0.0,
                     "GMM: regularization must be finite and >= 0, got " << params.regularization);
  SKILL_THROW_UNLESS(params.max_reseeds >= 0, "GMM: max_reseeds must be >= 0, got " << params.max_reseeds);
}

// The rows of a data set, column-major, padded with zero rows to a multiple of kChunk so the kernels need
// no tail loop. original = scale .* values + center, row by row.
struct PaddedData {
  Eigen::MatrixXd values;
  Eigen::Index n = 0;
  Eigen::VectorXd center;
  Eigen::VectorXd scale;

  Eigen::Index padded_rows() const { return values.rows(); }
  int dim() const { return static_cast<int>(values.cols()); }
  // Added to a log-likelihood of `values` to make it one of the original data (the Jacobian of the scaling).
  double log_likelihood_offset() const { return -static_cast<double>(n) * scale.array().log().sum(); }
};

PaddedData Pad(const Eigen::Ref<const Eigen::MatrixXd>& data, bool standardise) {
  PaddedData out;
  out.n = data.rows();
  const Eigen::Index padded = (out.n + kChunk - 1) / kChunk * kChunk;
  out.values = Eigen::MatrixXd::Zero(std::max<Eigen::Index>(padded, kChunk), data.cols());
  out.center = Eigen::VectorXd::Zero(data.cols());
  out.scale = Eigen::VectorXd::Ones(data.cols());
  if (standardise && out.n > 0) {
    out.center = data.colwise().mean().transpose();
    for (Eigen::Index d = 0; d < data.cols(); ++d) {
      const double variance = (data.col(d).array() - out.center(d)).square().mean();
      // A constant column cannot be scaled; it keeps its units, and the regulariser becomes absolute there.
      if (variance > 0.0 && std::isfinite(1.0 / std::sqrt(variance))) out.scale(d) = std::sqrt(variance);
    }
  }
  // Rows sorted by the first column (time, for the paper's data) so that a chunk of rows is local and meets
  // few components; the log-likelihood and EM do not depend on the order of rows.
  std::vector<Eigen::Index> order(static_cast<std::size_t>(out.n));
  std::iota(order.begin(), order.end(), Eigen::Index{0});
  std::stable_sort(order.begin(), order.end(), [&](Eigen::Index a, Eigen::Index b) { return data(a, 0) < data(b, 0); });
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    for (Eigen::Index i = 0; i < out.n; ++i) {
      out.values(i, d) = (data(order[static_cast<std::size_t>(i)], d) - out.center(d)) / out.scale(d);
    }
  }
  return out;
}

// A component in the working frame with its Cholesky-based factors: log(p(k) N(x; mean, covariance)) =
// log_constant - |inverse_cholesky * x - whitened_mean|^2 / 2.
template <int D>
struct Component {
  using Vec = Eigen::Matrix<double, D, 1>;
  using Mat = Eigen::Matrix<double, D, D>;

  double prior = 0.0;
  Vec mean;
  Mat covariance;
  Mat inverse_cholesky;  // L^-1 with covariance = L L^T, lower triangular
  Vec whitened_mean;     // L^-1 mean
  double half_log_det = 0.0;
  double log_constant = 0.0;

  explicit Component(int dim)
      : mean(Vec::Zero(dim)),
        covariance(Mat::Zero(dim, dim)),
        inverse_cholesky(Mat::Zero(dim, dim)),
        whitened_mean(Vec::Zero(dim)) {}

  // Returns false unless the covariance is numerically positive-definite.
  bool Factorise() {
    const Eigen::LLT<Mat> llt(covariance);
    if (llt.info() != Eigen::Success) return false;
    const auto dim = covariance.rows();
    const Mat lower = llt.matrixL();
    half_log_det = 0.0;
    for (Eigen::Index d = 0; d < dim; ++d) {
      if (!(lower(d, d) > 0.0) || !std::isfinite(lower(d, d))) return false;
      half_log_det += std::log(lower(d, d));
    }
    inverse_cholesky = lower.template triangularView<Eigen::Lower>().solve(Mat::Identity(dim, dim));
    whitened_mean = inverse_cholesky.template triangularView<Eigen::Lower>() * mean;
    return inverse_cholesky.allFinite() && whitened_mean.allFinite();
  }

  void UpdateLogConstant() {
    log_constant = std::log(prior) - 0.5 * static_cast<double>(mean.size()) * kLog2Pi - half_log_det;
    half_inverse_variance_0 = 0.5 / covariance(0, 0);
  }

  double half_inverse_variance_0 = 0.0;  // for the bound in EvaluateMixture
};

// exp(x) for x in [-708, 0]. Eigen's generic exp is the largest single cost of EM on SSE2; this one has
// no division, table or branch, so the compiler vectorises the loop. Cody-Waite reduction x = n ln2 + r
// with |r| <= ln2 / 2, degree-12 Taylor polynomial (truncation error 2e-16), 2^n assembled in the
// exponent bits: accurate to a few ulp.
Chunk ExpNonPositive(const Chunk& x) {
  constexpr double kLog2e = 1.4426950408889634074;
  constexpr double kLn2Hi = 6.93145751953125e-1;  // few mantissa bits: n * kLn2Hi is exact
  constexpr double kLn2Lo = 1.42860682030941723212e-6;
  constexpr double kShifter = 0x1.8p52;            // adding it rounds to an integer, kept in the low bits
  Chunk out;
  const double* in = x.data();
  double* result = out.data();
  for (int i = 0; i < kChunk; ++i) {
    const double shifted = in[i] * kLog2e + kShifter;
    const double n = shifted - kShifter;
    const double r = (in[i] - n * kLn2Hi) - n * kLn2Lo;
    double p = 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    std::uint64_t bits;
    std::memcpy(&bits, &shifted, sizeof bits);
    bits = (bits + 1023) << 52;  // the low bits of `shifted` hold n; n + 1023 in [1, 1023] is the exponent
    double scale;
    std::memcpy(&scale, &bits, sizeof scale);
    result[i] = p * scale;
  }
  return out;
}

// log(x) for positive normal x, the per-row log of log-sum-exp, in the same vectorisable style as
// ExpNonPositive (twice as fast as Eigen's on SSE2): x = 2^e m with m in [sqrt(1/2), sqrt(2)) from the bits,
// log m = 2 atanh(s) with s = (m - 1) / (m + 1), |s| <= 0.172, as its odd series to s^19: within 2 ulp.
Chunk LogPositive(const Chunk& x) {
  constexpr std::uint64_t kSqrtHalfBits = 0x3fe6a09e667f3bcdULL;
  constexpr std::uint64_t kOneBits = 0x3ff0000000000000ULL;
  constexpr std::uint64_t kMantissa = 0x000fffffffffffffULL;
  constexpr std::uint64_t kTwo52Bits = 0x4330000000000000ULL;  // 2^52: an integer u < 2^52 ORed in is 2^52 + u
  constexpr double kLn2Hi = 6.93147180369123816490e-01;
  constexpr double kLn2Lo = 1.90821492927058770002e-10;
  Chunk out;
  const double* in = x.data();
  double* result = out.data();
  for (int i = 0; i < kChunk; ++i) {
    std::uint64_t bits;
    std::memcpy(&bits, &in[i], sizeof bits);
    bits += kOneBits - kSqrtHalfBits;  // moves the exponent boundary from 1 to sqrt(1/2)
    const std::uint64_t mantissa_bits = (bits & kMantissa) + kSqrtHalfBits;
    const std::uint64_t exponent_bits = kTwo52Bits | (bits >> 52);
    double m;
    double e;
    std::memcpy(&m, &mantissa_bits, sizeof m);
    std::memcpy(&e, &exponent_bits, sizeof e);
    e -= 0x1p52 + 1023.0;
    const double s = (m - 1.0) / (m + 1.0);
    const double z = s * s;
    double p = 1.0 / 19.0;
    p = p * z + 1.0 / 17.0;
    p = p * z + 1.0 / 15.0;
    p = p * z + 1.0 / 13.0;
    p = p * z + 1.0 / 11.0;
    p = p * z + 1.0 / 9.0;
    p = p * z + 1.0 / 7.0;
    p = p * z + 1.0 / 5.0;
    p = p * z + 1.0 / 3.0;
    result[i] = e * kLn2Hi + (e * kLn2Lo + 2.0 * s * z * p + 2.0 * s);
  }
  return out;
}

// log(p(k) N(x_i; k)) (paper eq. 2-3) for the kChunk padded rows from i0, into `out`. The squared
// Mahalanobis distance is a sum over the rows of L^-1 (x - mu), so each partial sum bounds the term from
// above: with kPrune, returns false (leaving `out` unspecified) as soon as every row of the chunk is below
// `floor`.
template <int D, bool kPrune>
bool ChunkLogTerm(const PaddedData& x, Eigen::Index i0, const Component<D>& c, double floor, Chunk& out) {
  const int dim = D == Eigen::Dynamic ? x.dim() : D;
  const Eigen::Index rows = x.padded_rows();
  const double* base = x.values.data() + i0;
  const double limit = 2.0 * (c.log_constant - floor);  // squared distances beyond it are negligible
  Chunk squared_norm = Chunk::Zero();
  for (int d = 0; d < dim; ++d) {
    Chunk y = Chunk::Constant(-c.whitened_mean(d));
    for (int j = 0; j <= d; ++j) y += c.inverse_cholesky(d, j) * ConstChunkMap(base + j * rows);
    squared_norm += y.square();
    if (kPrune && squared_norm.minCoeff() > limit) return false;
  }
  out = c.log_constant - 0.5 * squared_norm;
  return true;
}

// Buffers of EvaluateMixture, allocated once per fit.
struct MixtureScratch {
  MixtureScratch(Eigen::Index rows, int k)
      : terms(rows, k), row_log_likelihood(rows), upper_bound(static_cast<std::size_t>(k)),
        active(static_cast<std::size_t>(k)) {}

  Eigen::MatrixXd terms;               // one column per component: responsibilities p(k | x_i) after an E-step
  Eigen::VectorXd row_log_likelihood;  // log p(x_i)
  std::vector<double> upper_bound;
  std::vector<int> active;
};

// The E-step: log p(x_i) for every row with log-sum-exp (paper eq. 1), and, if `responsibilities`, the
// responsibilities p(k | x_i) in scratch.terms (zero on padded rows). Returns the total log-likelihood.
//
// A term more than e^40 below the largest of its row cannot change the sum in double precision, so when
// that holds for a whole chunk of rows the component gets exactly 0 there, without an exp and, where a
// bound shows it early, without the full quadratic form. The first bound is from the first column alone,
// (x - mu)^T Sigma^-1 (x - mu) >= (x_0 - mu_0)^2 / Sigma_00, evaluated first so that the component nearest
// in time sets the floor; rows are sorted by that column (time), so a chunk is local. Exact zeros also
// let the M-step skip chunks.
template <int D>
double EvaluateMixture(const PaddedData& x, const std::vector<Component<D>>& components, bool responsibilities,
                       MixtureScratch& s) {
  const auto k = static_cast<int>(components.size());
  const Eigen::Index rows = x.padded_rows();
  const Chunk lowest = Chunk::Constant(std::numeric_limits<double>::lowest());
  for (Eigen::Index i0 = 0; i0 < rows; i0 += kChunk) {
    const ConstChunkMap first(x.values.data() + i0);
    const double lo = first.minCoeff();
    const double hi = first.maxCoeff();
    int best = 0;
    for (int j = 0; j < k; ++j) {
      const Component<D>& c = components[static_cast<std::size_t>(j)];
      const double gap = std::max({0.0, lo - c.mean(0), c.mean(0) - hi});
      s.upper_bound[static_cast<std::size_t>(j)] = c.log_constant - gap * gap * c.half_inverse_variance_0;
      if (s.upper_bound[static_cast<std::size_t>(j)] > s.upper_bound[static_cast<std::size_t>(best)]) best = j;
    }
    Chunk best_terms;
    ChunkLogTerm<D, false>(x, i0, components[static_cast<std::size_t>(best)], 0.0, best_terms);
    ChunkMap(s.terms.col(best).data() + i0) = best_terms;
    Chunk peak = best_terms.max(lowest);  // keeps exp(-inf - peak) at 0 rather than NaN
    const double negligible = best_terms.minCoeff() + kNegligibleLog;
    int active_count = 0;
    s.active[static_cast<std::size_t>(active_count++)] = best;
    for (int j = 0; j < k; ++j) {
      if (j == best) continue;
      ChunkMap terms(s.terms.col(j).data() + i0);
      Chunk value;
      if (s.upper_bound[static_cast<std::size_t>(j)] < negligible ||
          !ChunkLogTerm<D, true>(x, i0, components[static_cast<std::size_t>(j)], negligible, value)) {
        if (responsibilities) terms.setZero();
        continue;
      }
      terms = value;
      peak = peak.max(value);
      s.active[static_cast<std::size_t>(active_count++)] = j;
    }
    Chunk sum = Chunk::Zero();
    for (int a = 0; a < active_count; ++a) {
      ChunkMap terms(s.terms.col(s.active[static_cast<std::size_t>(a)]).data() + i0);
      const Chunk shifted = terms - peak;
      // Terms below kExpFloor are raised to it: a relative change below e^-100 that keeps slow subnormal
      // numbers out of the M-step. A component that is the largest term of every row needs no exp.
      Chunk e;
      if (shifted.maxCoeff() < kNegligibleLog) {
        e.setZero();
      } else if (shifted.minCoeff() == 0.0) {
        e.setOnes();
      } else {
        e = ExpNonPositive(shifted.max(kExpFloor));
      }
      if (responsibilities) terms = e;
      sum += e;
    }
    // sum >= 1 (the largest term is exp(0)) unless every term underflowed, which only a far-off model
    // evaluated by Gmm::LogLikelihood can do.
    ChunkMap(s.row_log_likelihood.data() + i0) = peak + (sum.minCoeff() > 0.0 ? LogPositive(sum) : sum.log());
    if (responsibilities) {
      const Chunk inverse = sum.inverse();
      for (int a = 0; a < active_count; ++a) {
        ChunkMap(s.terms.col(s.active[static_cast<std::size_t>(a)]).data() + i0) *= inverse;
      }
    }
  }
  if (responsibilities) s.terms.block(x.n, 0, rows - x.n, k).setZero();
  return s.row_log_likelihood.head(x.n).sum();
}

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

// Calls fn with std::integral_constant<int, D>: the fixed size for D = 4 (the paper's time + xyz),
// Eigen::Dynamic otherwise.
template <typename Fn>
decltype(auto) WithDimension(int dim, Fn&& fn) {
  if (dim == 4) return fn(std::integral_constant<int, 4>{});
  return fn(std::integral_constant<int, Eigen::Dynamic>{});
}

GmmFit FitPadded(const PaddedData& x, int k, const GmmParams& params,
                 const std::function<void()>* checkpoint = nullptr) {
  return WithDimension(x.dim(), [&](auto tag) {
    constexpr int D = decltype(tag)::value;
    return EmSolver<D>(x, params, InitialComponents<D>(x, k, params), checkpoint).Run();
  });
}

void CheckData(const Eigen::Ref<const Eigen::MatrixXd>& data, const char* what) {
  SKILL_THROW_UNLESS(data.cols() >= 1, what << ": data has " << data.cols() << " columns, at least 1 needed");
  SKILL_THROW_UNLESS(data.rows() >= 1, what << ": data has no rows");
  CheckFinite(data, what);
}

}  // namespace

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
