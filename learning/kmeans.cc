#include "learning/kmeans.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "core/error.h"

namespace skill::learning {
namespace {

// Uniform double in [0, 1) from the raw engine output, so that results do not depend on how a standard
// library implements std::uniform_real_distribution.
double UniformUnit(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

Eigen::Index UniformIndex(std::mt19937_64& rng, Eigen::Index n) {
  const auto i = static_cast<Eigen::Index>(UniformUnit(rng) * static_cast<double>(n));
  return i < n ? i : n - 1;
}

// Squared distances of every row to row j of `centers`, written into `out` (N).
void SquaredDistances(const Eigen::Ref<const Eigen::MatrixXd>& data, const Eigen::MatrixXd& centers, int j,
                      double* out) {
  const Eigen::Index n = data.rows();
  std::fill(out, out + n, 0.0);
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    const double* column = data.col(d).data();
    const double c = centers(j, d);
    for (Eigen::Index i = 0; i < n; ++i) out[i] += (column[i] - c) * (column[i] - c);
  }
}

// Row drawn with probability proportional to `weight` (uniformly if every weight is 0).
Eigen::Index DrawProportional(const Eigen::VectorXd& weight, double total, std::mt19937_64& rng) {
  const Eigen::Index n = weight.size();
  if (!(total > 0.0)) return UniformIndex(rng, n);  // every row coincides with a centre already
  const double target = UniformUnit(rng) * total;
  double cumulative = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    cumulative += weight(i);
    if (cumulative > target && weight(i) > 0.0) return i;
  }
  for (Eigen::Index i = n - 1; i > 0; --i) {
    if (weight(i) > 0.0) return i;  // rounding left target beyond the last cumulative sum
  }
  return 0;
}

// Greedy k-means++ (Arthur and Vassilvitskii 2007): each next centre is the best, by the resulting sum of
// squared distances, of 2 + ln(k) rows drawn with probability proportional to their squared distance to the
// nearest centre so far. The extra draws make a bad seeding (two centres in one cluster) much rarer than
// with a single draw.
void SeedCenters(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, std::mt19937_64& rng, Eigen::MatrixXd& centers,
                 Eigen::VectorXd& nearest, Eigen::VectorXd& distance, Eigen::VectorXd& candidate_nearest) {
  const Eigen::Index n = data.rows();
  const int trials = 2 + static_cast<int>(std::log(static_cast<double>(k)));
  centers.row(0) = data.row(UniformIndex(rng, n));
  SquaredDistances(data, centers, 0, nearest.data());
  for (int j = 1; j < k; ++j) {
    const double total = nearest.sum();
    double best_potential = std::numeric_limits<double>::infinity();
    Eigen::Index best_row = 0;
    for (int trial = 0; trial < trials; ++trial) {
      const Eigen::Index row = DrawProportional(nearest, total, rng);
      centers.row(j) = data.row(row);
      SquaredDistances(data, centers, j, distance.data());
      const double potential = nearest.cwiseMin(distance).sum();
      if (potential < best_potential) {
        best_potential = potential;
        best_row = row;
        candidate_nearest = nearest.cwiseMin(distance);
      }
    }
    centers.row(j) = data.row(best_row);
    nearest.swap(candidate_nearest);
  }
}

// Labels each row with its nearest centre and stores that squared distance in `nearest`; returns whether
// any label changed. On a tie a row keeps its label (so duplicated rows cannot make clusters trade rows
// forever), else takes the lowest index. `best` and `distance` are scratch (N).
bool Assign(const Eigen::Ref<const Eigen::MatrixXd>& data, const Eigen::MatrixXd& centers, Eigen::VectorXd& distance,
            std::vector<int>& best, std::vector<int>& labels, Eigen::VectorXd& nearest) {
  const Eigen::Index n = data.rows();
  const auto k = static_cast<int>(centers.rows());
  nearest.setConstant(std::numeric_limits<double>::infinity());
  std::fill(best.begin(), best.end(), -1);
  for (int j = 0; j < k; ++j) {
    SquaredDistances(data, centers, j, distance.data());
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto row = static_cast<std::size_t>(i);
      if (distance(i) < nearest(i) || (distance(i) == nearest(i) && labels[row] == j)) {
        nearest(i) = distance(i);
        best[row] = j;
      }
    }
  }
  const bool changed = best != labels;
  labels.swap(best);
  return changed;
}

// Gives every empty cluster the row farthest from its centre among clusters with more than one row (one
// exists whenever k <= N) and puts the centre on it. Returns whether a cluster was empty.
bool FillEmptyClusters(const Eigen::Ref<const Eigen::MatrixXd>& data, std::vector<int>& labels,
                       Eigen::VectorXd& nearest, std::vector<int>& counts, Eigen::MatrixXd& centers) {
  const Eigen::Index n = data.rows();
  std::fill(counts.begin(), counts.end(), 0);
  for (int label : labels) ++counts[static_cast<std::size_t>(label)];
  bool filled = false;
  for (std::size_t j = 0; j < counts.size(); ++j) {
    if (counts[j] > 0) continue;
    Eigen::Index farthest = -1;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (counts[static_cast<std::size_t>(labels[static_cast<std::size_t>(i)])] > 1 &&
          (farthest < 0 || nearest(i) > nearest(farthest))) {
        farthest = i;
      }
    }
    SKILL_DEMAND(farthest >= 0);
    --counts[static_cast<std::size_t>(labels[static_cast<std::size_t>(farthest)])];
    labels[static_cast<std::size_t>(farthest)] = static_cast<int>(j);
    counts[j] = 1;
    nearest(farthest) = 0.0;
    centers.row(static_cast<Eigen::Index>(j)) = data.row(farthest);
    filled = true;
  }
  return filled;
}

// Centres as the means of their rows (no cluster is empty).
void UpdateCenters(const Eigen::Ref<const Eigen::MatrixXd>& data, const std::vector<int>& labels,
                   std::vector<int>& counts, Eigen::MatrixXd& centers) {
  const Eigen::Index n = data.rows();
  std::fill(counts.begin(), counts.end(), 0);
  for (int label : labels) ++counts[static_cast<std::size_t>(label)];
  // Sums over runs of equal labels first: rows usually come in such runs (FitGmm sorts them by time), and
  // adding straight into centers would chain every addition through memory.
  centers.setZero();
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    const double* column = data.col(d).data();
    double* sums = centers.col(d).data();
    int run_label = labels.front();
    double run_sum = 0.0;
    for (Eigen::Index i = 0; i < n; ++i) {
      const int label = labels[static_cast<std::size_t>(i)];
      if (label != run_label) {
        sums[run_label] += run_sum;
        run_label = label;
        run_sum = 0.0;
      }
      run_sum += column[i];
    }
    sums[run_label] += run_sum;
  }
  for (std::size_t j = 0; j < counts.size(); ++j) {
    SKILL_DEMAND(counts[j] > 0);
    centers.row(static_cast<Eigen::Index>(j)) /= static_cast<double>(counts[j]);
  }
}

}  // namespace

KMeansResult KMeans(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, std::uint64_t seed, int max_iterations,
                    double tolerance) {
  const Eigen::Index n = data.rows();
  SKILL_THROW_UNLESS(data.cols() >= 1, "k-means: data has " << data.cols() << " columns, at least 1 needed");
  SKILL_THROW_UNLESS(k >= 1, "k-means: number of clusters k must be >= 1, got " << k);
  SKILL_THROW_UNLESS(k <= n, "k-means: number of clusters k = " << k << " exceeds the number of rows N = " << n);
  SKILL_THROW_UNLESS(max_iterations >= 0, "k-means: max_iterations must be >= 0, got " << max_iterations);
  SKILL_THROW_UNLESS(std::isfinite(tolerance) && tolerance >= 0.0,
                     "k-means: tolerance must be finite and >= 0, got " << tolerance);
  for (Eigen::Index d = 0; d < data.cols(); ++d) {
    for (Eigen::Index i = 0; i < n; ++i) {
      SKILL_THROW_UNLESS(std::isfinite(data(i, d)),
                         "k-means: data row " << i << " column " << d << " is not finite (" << data(i, d) << ")");
    }
  }

  std::mt19937_64 rng(seed);
  KMeansResult result;
  result.centers.resize(k, data.cols());
  Eigen::VectorXd nearest(n);
  Eigen::VectorXd distance(n);
  Eigen::VectorXd scratch(n);
  SeedCenters(data, k, rng, result.centers, nearest, distance, scratch);

  std::vector<int> counts(static_cast<std::size_t>(k));
  std::vector<int> best(static_cast<std::size_t>(n));
  result.labels.assign(static_cast<std::size_t>(n), -1);
  Assign(data, result.centers, distance, best, result.labels, nearest);
  FillEmptyClusters(data, result.labels, nearest, counts, result.centers);
  double inertia = nearest.sum();
  for (int iteration = 1; iteration <= max_iterations; ++iteration) {
    UpdateCenters(data, result.labels, counts, result.centers);
    result.iterations = iteration;
    bool changed = Assign(data, result.centers, distance, best, result.labels, nearest);
    changed = FillEmptyClusters(data, result.labels, nearest, counts, result.centers) || changed;
    const double previous = inertia;
    inertia = nearest.sum();
    if (!changed || previous - inertia <= tolerance * previous) break;
  }
  result.inertia = inertia;
  return result;
}

}  // namespace skill::learning
