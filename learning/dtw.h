// Dynamic time warping of one phase across N demonstrations (paper 2.3).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

struct DtwParams {
  /// Sakoe-Chiba band as a fraction of the longer sequence (at least 2 steps wider than the length
  /// difference so a path always exists); 1 = unconstrained.
  double band_fraction = 0.3;
};

/// The N sequences mapped onto the time axis of one reference, all `length` rows long.
struct DtwAlignment {
  std::vector<Positions> aligned;
  Eigen::Index reference = 0;  ///< index of the reference sequence (the one of median length)
  std::vector<double> costs;   ///< accumulated DTW cost of each sequence against the reference (metres)
  Eigen::Index length() const { return aligned.empty() ? 0 : aligned.front().rows(); }
};

/// Multi-dimensional dependent DTW (one warping path for x, y and z together, Euclidean local cost) of
/// `sequences` against a reference, the sequence of median length. Each sequence is then resampled onto
/// the reference's steps: a step matched to several samples takes their mean, and the first and last steps
/// keep the sequence's own first and last samples (a phase's start and goal). Throws LearningError if
/// there are no sequences or one has fewer than 2 rows.
DtwAlignment AlignDtw(const std::vector<Positions>& sequences, const DtwParams& params = {});

/// The DTW warping path between `a` and `b` as (i, j) pairs from (0, 0) to (rows(a)-1, rows(b)-1), and
/// its accumulated cost. Exposed for tests.
double DtwPath(const Eigen::Ref<const Positions>& a, const Eigen::Ref<const Positions>& b, double band_fraction,
               std::vector<std::pair<Eigen::Index, Eigen::Index>>* path);

}  // namespace skill::learning
