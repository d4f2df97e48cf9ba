#include "learning/operations.h"

#include <algorithm>
#include <cmath>

#include "learning/error.h"
#include "learning/preprocess.h"

namespace skill::learning {
namespace {

Trajectory Slice(const Trajectory& r, Eigen::Index first, Eigen::Index last) {
  const Eigen::Index n = last - first + 1;
  return Trajectory{r.t.segment(first, n), r.x.middleRows(first, n)};
}

}  // namespace

OperationSplit SplitOperations(const Trajectory& recording, const OperationSplitParams& params) {
  ValidateTrajectory(recording, 4, "recording");
  SKILL_THROW_UNLESS(params.peak_quantile > 0.5 && params.peak_quantile <= 1.0,
                     "operation split: peak quantile " << params.peak_quantile << ", must be in (0.5, 1]");
  OperationSplit out;
  const Eigen::Index n = recording.size();
  // The speed at the recording's own resolution (one step a sample).
  SegmentationParams speed_params = params.segmentation;
  speed_params.steps = std::max<Eigen::Index>(n, 10);
  Eigen::VectorXd v = NormalisedSquaredSpeed(recording, speed_params);
  std::vector<double> sorted(v.data(), v.data() + v.size());
  const auto q = static_cast<std::size_t>(params.peak_quantile * static_cast<double>(sorted.size() - 1));
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(q), sorted.end());
  if (sorted[q] > 0.0) v /= sorted[q];
  const Eigen::VectorXd timeline = UniformTimeline(0.0, recording.duration(), v.size());
  const double step_s = timeline(1) - timeline(0);

  // Intervals below the threshold; short excursions above it are merged into the pause around them.
  std::vector<std::pair<Eigen::Index, Eigen::Index>> low;
  for (Eigen::Index i = 0; i < v.size();) {
    if (v(i) >= speed_params.threshold) {
      ++i;
      continue;
    }
    Eigen::Index j = i;
    while (j + 1 < v.size() && v(j + 1) < speed_params.threshold) ++j;
    if (!low.empty() && static_cast<double>(i - low.back().second - 1) * step_s < params.min_motion_s) {
      low.back().second = j;
    } else {
      low.emplace_back(i, j);
    }
    i = j + 1;
  }
  // Pauses: long enough, and not the rest before the first or after the last movement.
  for (const auto& [a, b] : low) {
    if (a == 0 || b == v.size() - 1) continue;
    if (static_cast<double>(b - a + 1) * step_s >= params.min_pause_s) out.pauses.emplace_back(a, b);
  }
  out.speed = v;
  const std::size_t count = out.pauses.size() / 2;
  for (std::size_t k = 0; k < count; ++k) {
    const auto& pick = out.pauses[2 * k];
    const auto& place = out.pauses[2 * k + 1];
    Operation op{};
    op.first_sample = k == 0 ? 0 : (out.pauses[2 * k - 1].second + pick.first) / 2;
    op.last_sample = k + 1 == count ? n - 1 : (place.second + out.pauses[2 * k + 2].first) / 2;
    op.start_s = recording.t(op.first_sample) - recording.t(0);
    op.end_s = recording.t(op.last_sample) - recording.t(0);
    op.pick_pause_s[0] = timeline(pick.first);
    op.pick_pause_s[1] = timeline(pick.second);
    op.place_pause_s[0] = timeline(place.first);
    op.place_pause_s[1] = timeline(place.second);
    const Trajectory piece = Slice(recording, op.first_sample, op.last_sample);
    if (piece.size() >= 4) {
      op.segmentation = Segment(piece, params.segmentation);
    } else {
      op.segmentation.problem = "operation has fewer than 4 samples";
    }
    out.operations.push_back(std::move(op));
  }
  return out;
}

}  // namespace skill::learning
