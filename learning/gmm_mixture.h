// The working form of a Gaussian mixture shared by the EM fit (gmm_em.cc) and the model's log-likelihood
// (gmm.cc): the data standardised and padded to whole chunks of rows, components with their Cholesky factors,
// and the vectorised kernels of log(p(k) N(x; k)) and log-sum-exp (paper eq. 1-3). Internal to learning/gmm*.cc.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <numeric>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/gmm.h"

namespace skill::learning::gmm_internal {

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

inline void CheckFinite(const Eigen::Ref<const Eigen::MatrixXd>& data, const char* what) {
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    for (Eigen::Index i = 0; i < data.rows(); ++i) {
      SKILL_THROW_UNLESS(std::isfinite(data(i, d)),
                         what << ": data row " << i << " column " << d << " is not finite (" << data(i, d) << ")");
    }
  }
}

inline void CheckParams(const GmmParams& params) {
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

inline PaddedData Pad(const Eigen::Ref<const Eigen::MatrixXd>& data, bool standardise) {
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
inline Chunk ExpNonPositive(const Chunk& x) {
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
inline Chunk LogPositive(const Chunk& x) {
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

// Calls fn with std::integral_constant<int, D>: the fixed size for D = 4 (the paper's time + xyz),
// Eigen::Dynamic otherwise.
template <typename Fn>
decltype(auto) WithDimension(int dim, Fn&& fn) {
  if (dim == 4) return fn(std::integral_constant<int, 4>{});
  return fn(std::integral_constant<int, Eigen::Dynamic>{});
}

inline void CheckData(const Eigen::Ref<const Eigen::MatrixXd>& data, const char* what) {
  SKILL_THROW_UNLESS(data.cols() >= 1, what << ": data has " << data.cols() << " columns, at least 1 needed");
  SKILL_THROW_UNLESS(data.rows() >= 1, what << ": data has no rows");
  CheckFinite(data, what);
}

// EM from k-means (paper section 2.3) on data already padded (gmm_em.cc).
// `checkpoint`, if set, is called before each EM iteration; whatever it throws stops the fit.
GmmFit FitPadded(const PaddedData& x, int k, const GmmParams& params,
                 const std::function<void()>* checkpoint = nullptr);

}  // namespace skill::learning::gmm_internal
