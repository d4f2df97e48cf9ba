#include "learning/gmm.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>
#include <utility>

#include <Eigen/Cholesky>

#include "learning/error.h"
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
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    out.values.col(d).head(out.n) = (data.col(d).array() - out.center(d)) / out.scale(d);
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
  }
};

// log(p(k) N(x_i; k)) for every padded row i, paper eq. 2-3, written to out[0, padded_rows).
template <int D>
void LogDensities(const PaddedData& x, const Component<D>& c, double* out) {
  const int dim = D == Eigen::Dynamic ? x.dim() : D;
  const Eigen::Index rows = x.padded_rows();
  const double* base = x.values.data();
  for (Eigen::Index i0 = 0; i0 < rows; i0 += kChunk) {
    Chunk squared_norm = Chunk::Zero();
    for (int d = 0; d < dim; ++d) {
      Chunk y = Chunk::Constant(-c.whitened_mean(d));
      for (int j = 0; j <= d; ++j) y += c.inverse_cholesky(d, j) * ConstChunkMap(base + j * rows + i0);
      squared_norm += y.square();
    }
    ChunkMap(out + i0) = c.log_constant - 0.5 * squared_norm;
  }
}

// Turns the first k columns of `buffer` from log(p(k) p(x_i | k)) into responsibilities p(k | x_i), with
// log-sum-exp per row, and stores log p(x_i) in `row_log_likelihood`. Padded rows get zero
// responsibility. Returns the total log-likelihood of the n real rows.
double Normalise(Eigen::Index n, int k, bool responsibilities, Eigen::MatrixXd& buffer,
                 Eigen::VectorXd& row_log_likelihood) {
  const Eigen::Index rows = buffer.rows();
  const Chunk lowest = Chunk::Constant(std::numeric_limits<double>::lowest());
  for (Eigen::Index i0 = 0; i0 < rows; i0 += kChunk) {
    Chunk peak = lowest;  // keeps exp(-inf - peak) at 0 rather than NaN when every density underflows
    for (int j = 0; j < k; ++j) peak = peak.max(ConstChunkMap(buffer.col(j).data() + i0));
    Chunk sum = Chunk::Zero();
    for (int j = 0; j < k; ++j) {
      ChunkMap column(buffer.col(j).data() + i0);
      const Chunk e = (column - peak).exp();
      if (responsibilities) column = e;
      sum += e;
    }
    ChunkMap(row_log_likelihood.data() + i0) = peak + sum.log();
    if (responsibilities) {
      const Chunk inverse = sum.inverse();
      for (int j = 0; j < k; ++j) ChunkMap(buffer.col(j).data() + i0) *= inverse;
    }
  }
  if (responsibilities) buffer.block(n, 0, rows - n, k).setZero();
  return row_log_likelihood.head(n).sum();
}

// EM on padded (standardised) data, paper section 2.3. All buffers are allocated by the constructor;
// an iteration allocates nothing.
template <int D>
class EmSolver {
 public:
  using Vec = typename Component<D>::Vec;
  using Mat = typename Component<D>::Mat;

  EmSolver(const PaddedData& x, const GmmParams& params, std::vector<Component<D>> components)
      : x_(x),
        params_(params),
        dim_(D == Eigen::Dynamic ? x.dim() : D),
        components_(std::move(components)),
        buffer_(x.padded_rows(), static_cast<Eigen::Index>(components_.size())),
        row_log_likelihood_(x.padded_rows()),
        first_moments_(kAccumulateChunk, dim_),
        second_moments_(kAccumulateChunk, dim_ * (dim_ + 1) / 2),
        centred_(kAccumulateChunk, dim_),
        pooled_(Mat::Zero(dim_, dim_)) {
    collapsed_.reserve(components_.size());
    reseed_rows_.reserve(components_.size());
  }

  GmmFit Run() {
    GmmFit fit;
    fit.log_likelihood_history.reserve(static_cast<std::size_t>(params_.max_iterations) + 1);
    // Initial covariances that are not positive-definite (only possible without a regulariser) are
    // handled as collapsed components, exactly as after an M-step.
    collapsed_.clear();
    for (int j = 0; j < size(); ++j) {
      if (!components_[static_cast<std::size_t>(j)].Factorise()) collapsed_.push_back(j);
    }
    bool disrupted = !collapsed_.empty() && HandleCollapsed(fit);
    double previous = 0.0;
    for (int iteration = 0;; ++iteration) {
      const double log_likelihood = EStep();
      fit.log_likelihood_history.push_back(log_likelihood + x_.log_likelihood_offset());
      const double change = std::abs(log_likelihood - previous);
      if (iteration > 0 && !disrupted &&
          change <= params_.tolerance * std::max(std::abs(previous), static_cast<double>(x_.n))) {
        fit.converged = true;
        break;
      }
      if (iteration == params_.max_iterations) break;
      disrupted = MStep(fit);
      previous = log_likelihood;
      fit.iterations = iteration + 1;
    }
    fit.log_likelihood = fit.log_likelihood_history.back();
    fit.model = ToModel();
    return fit;
  }

 private:
  int size() const { return static_cast<int>(components_.size()); }

  double EStep() {
    for (int j = 0; j < size(); ++j) {
      Component<D>& c = components_[static_cast<std::size_t>(j)];
      c.UpdateLogConstant();
      LogDensities<D>(x_, c, buffer_.col(j).data());
    }
    return Normalise(x_.n, size(), /*responsibilities=*/true, buffer_, row_log_likelihood_);
  }

  // Weighted moments of the rows about `shift` (the previous mean, close to the new one, which keeps the
  // one-pass second moment accurate): returns the total weight.
  double Accumulate(const double* weights, const Vec& shift, Vec& first, Mat& second) {
    using Small = Eigen::Array<double, kAccumulateChunk, 1>;
    using SmallMap = Eigen::Map<const Small>;
    const Eigen::Index rows = x_.padded_rows();
    const double* base = x_.values.data();
    Small weight = Small::Zero();
    first_moments_.setZero();
    second_moments_.setZero();
    for (Eigen::Index i0 = 0; i0 < rows; i0 += kAccumulateChunk) {
      const SmallMap r(weights + i0);
      weight += r;
      int pair = 0;
      for (int d = 0; d < dim_; ++d) {
        centred_.col(d) = SmallMap(base + d * rows + i0) - shift(d);
        const Small weighted = r * centred_.col(d);
        first_moments_.col(d) += weighted;
        for (int e = 0; e <= d; ++e) second_moments_.col(pair++) += weighted * centred_.col(e);
      }
    }
    int pair = 0;
    for (int d = 0; d < dim_; ++d) {
      first(d) = first_moments_.col(d).sum();
      for (int e = 0; e <= d; ++e) second(d, e) = second(e, d) = second_moments_.col(pair++).sum();
    }
    return weight.sum();
  }

  // M-step of EM with the covariance regulariser; returns whether a component was re-seeded or dropped.
  bool MStep(GmmFit& fit) {
    Vec first = Vec::Zero(dim_);
    Mat second = Mat::Zero(dim_, dim_);
    collapsed_.clear();
    const auto n = static_cast<double>(x_.n);
    for (int j = 0; j < size(); ++j) {
      Component<D>& c = components_[static_cast<std::size_t>(j)];
      const double weight = Accumulate(buffer_.col(j).data(), c.mean, first, second);
      if (!(weight >= kCollapsedWeight)) {
        collapsed_.push_back(j);
        continue;
      }
      const Vec offset = first / weight;
      c.mean += offset;
      c.covariance = second / weight - offset * offset.transpose();
      c.covariance.diagonal().array() += params_.regularization;
      c.prior = weight / n;
      if (!c.mean.allFinite() || !c.Factorise()) collapsed_.push_back(j);
    }
    if (collapsed_.empty()) return false;
    return HandleCollapsed(fit);
  }

  // Re-seeds (while the budget lasts) or drops the components listed in collapsed_, then renormalises the
  // priors. A re-seeded component sits on the row the mixture explains worst, with the pooled covariance
  // of the healthy components and the weight of one row. Returns true.
  bool HandleCollapsed(GmmFit& fit) {
    pooled_.setZero();
    double pooled_weight = 0.0;
    for (int j = 0, next = 0; j < size(); ++j) {
      if (next < static_cast<int>(collapsed_.size()) && collapsed_[static_cast<std::size_t>(next)] == j) {
        ++next;
        continue;
      }
      const Component<D>& c = components_[static_cast<std::size_t>(j)];
      pooled_ += c.prior * c.covariance;
      pooled_weight += c.prior;
    }
    SKILL_THROW_UNLESS(pooled_weight > 0.0, "GMM: no component has a positive-definite covariance (regularization = "
                                                << params_.regularization << "; the data may be degenerate)");
    pooled_ /= pooled_weight;
    const bool have_likelihoods = !fit.log_likelihood_history.empty();
    reseed_rows_.clear();
    for (auto it = collapsed_.rbegin(); it != collapsed_.rend(); ++it) {
      Component<D>& c = components_[static_cast<std::size_t>(*it)];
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
        components_.erase(components_.begin() + *it);
        ++fit.dropped;
      }
    }
    double total = 0.0;
    for (const Component<D>& c : components_) total += c.prior;
    for (Component<D>& c : components_) c.prior /= total;
    return true;
  }

  // The row with the smallest log-likelihood under the mixture (the first row before any E-step), not
  // already used for a re-seed in this step.
  Eigen::Index WorstExplainedRow(bool have_likelihoods) const {
    Eigen::Index worst = -1;
    for (Eigen::Index i = 0; i < x_.n; ++i) {
      if (std::find(reseed_rows_.begin(), reseed_rows_.end(), i) != reseed_rows_.end()) continue;
      if (worst < 0 || (have_likelihoods && row_log_likelihood_(i) < row_log_likelihood_(worst))) worst = i;
    }
    return worst >= 0 ? worst : 0;
  }

  Gmm ToModel() const {
    Gmm model;
    model.components.reserve(components_.size());
    const Eigen::MatrixXd scale_outer = x_.scale * x_.scale.transpose();
    for (const Component<D>& c : components_) {
      GaussianComponent out;
      out.prior = c.prior;
      out.mean = x_.scale.cwiseProduct(Eigen::VectorXd(c.mean)) + x_.center;
      out.covariance = Eigen::MatrixXd(c.covariance).cwiseProduct(scale_outer);
      out.covariance = 0.5 * (out.covariance + out.covariance.transpose()).eval();
      model.components.push_back(std::move(out));
    }
    return model;
  }

  const PaddedData& x_;
  const GmmParams& params_;
  const int dim_;
  std::vector<Component<D>> components_;
  Eigen::MatrixXd buffer_;  // log densities, then responsibilities, one column per component
  Eigen::VectorXd row_log_likelihood_;
  Eigen::Array<double, kAccumulateChunk, D> first_moments_;
  Eigen::Array<double, kAccumulateChunk, D == Eigen::Dynamic ? Eigen::Dynamic : D * (D + 1) / 2> second_moments_;
  Eigen::Array<double, kAccumulateChunk, D> centred_;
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
  const KMeansResult clusters = KMeans(view, k, params.seed, kKMeansIterations);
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

GmmFit FitPadded(const PaddedData& x, int k, const GmmParams& params) {
  return WithDimension(x.dim(), [&](auto tag) {
    constexpr int D = decltype(tag)::value;
    return EmSolver<D>(x, params, InitialComponents<D>(x, k, params)).Run();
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
    Eigen::MatrixXd buffer(x.padded_rows(), size());
    Eigen::VectorXd row_log_likelihood(x.padded_rows());
    for (int k = 0; k < size(); ++k) {
      const GaussianComponent& in = components[static_cast<std::size_t>(k)];
      Component<D> c(dimension());
      c.prior = in.prior;
      c.mean = in.mean;
      c.covariance = in.covariance;
      SKILL_THROW_UNLESS(c.Factorise(), "GMM log-likelihood: component " << k << " covariance is numerically singular");
      c.UpdateLogConstant();
      LogDensities<D>(x, c, buffer.col(k).data());
    }
    return Normalise(x.n, size(), /*responsibilities=*/false, buffer, row_log_likelihood);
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
                            const GmmParams& params) {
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
    GmmFit fit = FitPadded(x, k, params);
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
