// k-means clustering, used to initialise EM for the GMM of paper section 2.3.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace skill::learning {

/// The outcome of KMeans.
struct KMeansResult {
  Eigen::MatrixXd centers;  ///< k x D, row j is the centre of cluster j
  std::vector<int> labels;  ///< N entries in [0, k): the cluster of each data row
  double inertia = 0.0;     ///< sum over rows of the squared distance to the centre of its cluster
  int iterations = 0;       ///< Lloyd iterations performed (0 when max_iterations is 0)
};

/// Seeded greedy k-means++ initialisation (each centre the best of 2 + ln k draws) followed by Lloyd
/// iterations on the rows of `data` (N x D), Euclidean distance. Stops when no label changes, when an
/// iteration lowers the inertia by at most `tolerance` times its previous value (0: only the first), or
/// after `max_iterations`. A cluster that empties takes the row farthest from its centre, so every cluster
/// keeps at least one row. A row equally near several centres keeps its cluster, else joins the lowest
/// index. All randomness comes from a std::mt19937_64 seeded with `seed`: the same input gives the same
/// result. Scale the columns first if they have different units (FitGmm clusters standardised data).
/// @throws LearningError if k < 1, k > N, D < 1, max_iterations < 0, tolerance is negative or not finite, or
/// an entry of `data` is not finite.
KMeansResult KMeans(const Eigen::Ref<const Eigen::MatrixXd>& data, int k, std::uint64_t seed,
                    int max_iterations = 100, double tolerance = 0.0);

}  // namespace skill::learning
