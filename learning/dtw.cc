#include "learning/dtw.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "core/error.h"

namespace skill::learning {

double DtwPath(const Eigen::Ref<const Positions>& a, const Eigen::Ref<const Positions>& b, double band_fraction,
               std::vector<std::pair<Eigen::Index, Eigen::Index>>* path) {
  const Eigen::Index n = a.rows(), m = b.rows();
  SKILL_THROW_UNLESS(n >= 2 && m >= 2, "DTW: sequences of " << n << " and " << m << " steps, at least 2 each needed");
  SKILL_THROW_UNLESS(band_fraction > 0.0, "DTW: band fraction " << band_fraction << ", must be > 0");
  // The band is taken around the diagonal scaled to the two lengths.
  const double band = std::max<double>(band_fraction * static_cast<double>(std::max(n, m)), 2.0);
  constexpr double kInf = std::numeric_limits<double>::infinity();
  Eigen::MatrixXd cost = Eigen::MatrixXd::Constant(n, m, kInf);
  const double slope = static_cast<double>(m - 1) / static_cast<double>(n - 1);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double centre = slope * static_cast<double>(i);
    const Eigen::Index lo = std::max<Eigen::Index>(0, static_cast<Eigen::Index>(std::floor(centre - band)));
    const Eigen::Index hi = std::min<Eigen::Index>(m - 1, static_cast<Eigen::Index>(std::ceil(centre + band)));
    for (Eigen::Index j = lo; j <= hi; ++j) {
      const double local = (a.row(i) - b.row(j)).norm();
      double best;
      if (i == 0 && j == 0) {
        best = 0.0;
      } else {
        best = kInf;
        if (i > 0) best = std::min(best, cost(i - 1, j));
        if (j > 0) best = std::min(best, cost(i, j - 1));
        if (i > 0 && j > 0) best = std::min(best, cost(i - 1, j - 1));
      }
      cost(i, j) = local + best;
    }
  }
  SKILL_DEMAND(std::isfinite(cost(n - 1, m - 1)));
  if (path != nullptr) {
    path->clear();
    Eigen::Index i = n - 1, j = m - 1;
    path->emplace_back(i, j);
    while (i > 0 || j > 0) {
      if (i == 0) {
        --j;
      } else if (j == 0) {
        --i;
      } else {
        const double diag = cost(i - 1, j - 1), up = cost(i - 1, j), left = cost(i, j - 1);
        if (diag <= up && diag <= left) {
          --i;
          --j;
        } else if (up < left) {
          --i;
        } else {
          --j;
        }
      }
      path->emplace_back(i, j);
    }
    std::reverse(path->begin(), path->end());
  }
  return cost(n - 1, m - 1);
}

DtwAlignment AlignDtw(const std::vector<Positions>& sequences, const DtwParams& params) {
  SKILL_THROW_UNLESS(!sequences.empty(), "DTW: no sequences to align");
  DtwAlignment out;
  std::vector<std::size_t> order(sequences.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t l, std::size_t r) { return sequences[l].rows() < sequences[r].rows(); });
  out.reference = static_cast<Eigen::Index>(order[order.size() / 2]);
  const Positions& reference = sequences[static_cast<std::size_t>(out.reference)];
  const Eigen::Index length = reference.rows();
  std::vector<std::pair<Eigen::Index, Eigen::Index>> path;
  for (const Positions& s : sequences) {
    Positions mapped = Positions::Zero(length, 3);
    Eigen::VectorXd count = Eigen::VectorXd::Zero(length);
    out.costs.push_back(DtwPath(reference, s, params.band_fraction, &path));
    for (const auto& [i, j] : path) {
      mapped.row(i) += s.row(j);
      count(i) += 1.0;
    }
    for (Eigen::Index i = 0; i < length; ++i) mapped.row(i) /= count(i);  // every step is on the path
    // The ends are the phase's start and goal: keep them exact rather than averaged with their neighbours.
    mapped.row(0) = s.row(0);
    mapped.row(length - 1) = s.row(s.rows() - 1);
    out.aligned.push_back(std::move(mapped));
  }
  return out;
}

}  // namespace skill::learning
