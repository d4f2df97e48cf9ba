#include "learning/kmeans.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "learning/error.h"

namespace skill::learning {
namespace {

// Uniform double in [0, 1) from the raw engine output, so that results do not depend on how a standard
// library implements std::uniform_real_distribution.
double UniformUnit(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

Eigen::Index UniformIndex(std::mt19937_64& rng, Eigen::Index n) {
  const auto i = static_cast<Eigen::Index>(UniformUnit(rng) * static_cast<double>(n));
  return i < n ? i : n - 1;
}

// Squared distances of every row to `center`, written into `out` (N).
void SquaredDistances(const Eigen::Ref<const Eigen::MatrixXd>& data, const Eigen::Ref<const Eigen::RowVectorXd>& center,
                      Eigen::Ref<Eigen::VectorXd> out) {
  out.setZero();
  for (Eigen::Index d = 0; d < data.cols(); ++d) out.array() += (data.col(d).array() - center(d)).square();
}

// k-means++ (Arthur and Vassilvitskii 2007): each next centre is a row drawn with probability proportional
// to its squared distance to the nearest centre chosen so far.
void SeedCenters(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, std::mt19937_64& rng, Eigen::MatrixXd& centers) {
  const Eigen::Index n = data.rows();
  Eigen::VectorXd nearest(n);
  Eigen::VectorXd distance(n);
  centers.row(0) = data.row(UniformIndex(rng, n));
  SquaredDistances(data, centers.row(0), nearest);
  for (int j = 1; j < k; ++j) {
    const double total = nearest.sum();
    Eigen::Index chosen = n - 1;
    if (total > 0.0) {
      const double target = UniformUnit(rng) * total;
      double cumulative = 0.0;
      for (Eigen::Index i = 0; i < n; ++i) {
        cumulative += nearest(i);
        if (cumulative > target && nearest(i) > 0.0) {
          chosen = i;
          break;
        }
      }
    } else {
      // Every row coincides with a centre already: duplicates are all that is left.
      chosen = UniformIndex(rng, n);
    }
    centers.row(j) = data.row(chosen);
    SquaredDistances(data, centers.row(j), distance);
    nearest = nearest.cwiseMin(distance);
  }
}

// Labels each row with its nearest centre (lowest index on ties); returns whether any label changed.
bool Assign(const Eigen::Ref<const Eigen::MatrixXd>& data, const Eigen::MatrixXd& centers, Eigen::MatrixXd& distances,
            std::vector<int>& labels, Eigen::VectorXd& nearest) {
  const Eigen::Index n = data.rows();
  const auto k = static_cast<int>(centers.rows());
  for (int j = 0; j < k; ++j) SquaredDistances(data, centers.row(j), distances.col(j));
  bool changed = false;
  for (Eigen::Index i = 0; i < n; ++i) {
    int best = 0;
    double best_distance = distances(i, 0);
    for (int j = 1; j < k; ++j) {
      if (distances(i, j) < best_distance) {
        best_distance = distances(i, j);
        best = j;
      }
    }
    if (labels[static_cast<std::size_t>(i)] != best) changed = true;
    labels[static_cast<std::size_t>(i)] = best;
    nearest(i) = best_distance;
  }
  return changed;
}

// Centres as the means of their rows. An empty cluster takes the row farthest from its centre among
// clusters with more than one row, which exists whenever k <= N.
void UpdateCenters(const Eigen::Ref<const Eigen::MatrixXd>& data, std::vector<int>& labels, Eigen::VectorXd& nearest,
                   std::vector<int>& counts, Eigen::MatrixXd& centers) {
  const Eigen::Index n = data.rows();
  const auto k = static_cast<int>(centers.rows());
  std::fill(counts.begin(), counts.end(), 0);
  for (int label : labels) ++counts[static_cast<std::size_t>(label)];
  for (int j = 0; j < k; ++j) {
    if (counts[static_cast<std::size_t>(j)] > 0) continue;
    Eigen::Index farthest = -1;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (counts[static_cast<std::size_t>(labels[static_cast<std::size_t>(i)])] > 1 &&
          (farthest < 0 || nearest(i) > nearest(farthest))) {
        farthest = i;
      }
    }
    SKILL_DEMAND(farthest >= 0);
    --counts[static_cast<std::size_t>(labels[static_cast<std::size_t>(farthest)])];
    labels[static_cast<std::size_t>(farthest)] = j;
    counts[static_cast<std::size_t>(j)] = 1;
    nearest(farthest) = -1.0;  // not taken twice
  }
  centers.setZero();
  for (Eigen::Index i = 0; i < n; ++i) centers.row(labels[static_cast<std::size_t>(i)]) += data.row(i);
  for (int j = 0; j < k; ++j) centers.row(j) /= static_cast<double>(counts[static_cast<std::size_t>(j)]);
}

}  // namespace

KMeansResult KMeans(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, std::uint64_t seed, int max_iterations) {
  const Eigen::Index n = data.rows();
  SKILL_THROW_UNLESS(data.cols() >= 1, "k-means: data has " << data.cols() << " columns, at least 1 needed");
  SKILL_THROW_UNLESS(k >= 1, "k-means: number of clusters k must be >= 1, got " << k);
  SKILL_THROW_UNLESS(k <= n, "k-means: number of clusters k = " << k << " exceeds the number of rows N = " << n);
  SKILL_THROW_UNLESS(max_iterations >= 0, "k-means: max_iterations must be >= 0, got " << max_iterations);
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    for (Eigen::Index i = 0; i < n; ++i) {
      SKILL_THROW_UNLESS(std::isfinite(data(i, d)),
                         "k-means: data row " << i << " column " << d << " is not finite (" << data(i, d) << ")");
    }
  }

  std::mt19937_64 rng(seed);
  KMeansResult result;
  result.centers.resize(k, data.cols());
  SeedCenters(data, k, rng, result.centers);

  Eigen::MatrixXd distances(n, k);
  Eigen::VectorXd nearest(n);
  std::vector<int> counts(static_cast<std::size_t>(k));
  result.labels.assign(static_cast<std::size_t>(n), -1);
  Assign(data, result.centers, distances, result.labels, nearest);
  for (int iteration = 1; iteration <= max_iterations; ++iteration) {
    UpdateCenters(data, result.labels, nearest, counts, result.centers);
    result.iterations = iteration;
    if (!Assign(data, result.centers, distances, result.labels, nearest)) break;
  }
  result.inertia = nearest.sum();
  return result;
}

}  // namespace skill::learning
