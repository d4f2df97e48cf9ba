#include "sim/evaluation.h"

#include <algorithm>
#include <cmath>
#include <random>

namespace skill::sim {
namespace {

std::array<Eigen::Index, 4> Boundaries(const std::array<learning::PhaseSpan, 3>& phases) {
  return {phases[0].end_index, phases[1].start_index, phases[1].end_index, phases[2].start_index};
}

void Score(const std::array<Eigen::Index, 4>& found, const DemoTruth& truth, double tolerance, int steps,
           SegmentationAccuracy* acc, double* error_sum) {
  for (int b = 0; b < 4; ++b) {
    const double err = std::abs(static_cast<double>(found[b]) - truth.NormalisedBoundary(b, steps));
    acc->within += err <= tolerance ? 1 : 0;
    acc->max_abs_error = std::max(acc->max_abs_error, err);
    *error_sum += err;
  }
}

}  // namespace

Eigen::Vector3d DrawNear(const Eigen::Vector3d& centre, double radius_m, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Vector3d d;
  do {
    d << u(rng), u(rng), u(rng);
  } while (d.squaredNorm() > 1.0);
  return centre + radius_m * d;
}

SegmentationComparison EvaluateSegmentation(int count, std::uint64_t seed, double tolerance_steps,
                                            const DemonstratorParams& params,
                                            const learning::SegmentationParams& segmentation) {
  SegmentationComparison out;
  double sum1 = 0.0, sum_zcv = 0.0;
  const int steps = static_cast<int>(segmentation.steps);
  for (const SimulatedDemo& demo : SimulateDemonstrations(count, seed, params)) {
    for (SegmentationAccuracy* acc : {&out.algorithm1, &out.zcv}) {
      ++acc->demonstrations;
      acc->boundaries += 4;
    }
    const learning::Segmentation s = learning::Segment(demo.trajectory, segmentation);
    if (s.ok) {
      Score(Boundaries(s.phases), demo.truth, tolerance_steps, steps, &out.algorithm1, &sum1);
    } else {
      ++out.algorithm1.failed;
    }
    const learning::ZcvSegmentation z = learning::SegmentZcv(demo.trajectory, segmentation);
    if (z.ok) {
      Score(Boundaries(z.phases), demo.truth, tolerance_steps, steps, &out.zcv, &sum_zcv);
    } else {
      ++out.zcv.failed;
    }
  }
  const auto finish = [](SegmentationAccuracy* acc, double sum) {
    const int segmented = acc->demonstrations - acc->failed;
    acc->mean_abs_error = segmented > 0 ? sum / (4.0 * segmented) : 0.0;
  };
  finish(&out.algorithm1, sum1);
  finish(&out.zcv, sum_zcv);
  return out;
}

std::array<PhaseStatistics, 3> EvaluateGeneralisation(const learning::SkillModel& skill, int count,
                                                      std::uint64_t seed, double radius_m,
                                                      const DemonstratorParams& params) {
  std::array<PhaseStatistics, 3> stats{};
  std::mt19937_64 rng(seed);
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector3d initial = DrawNear(params.initial, radius_m, rng);
    const Eigen::Vector3d pick = DrawNear(params.pick, radius_m, rng);
    const Eigen::Vector3d place = DrawNear(params.place, radius_m, rng);
    const Eigen::Vector3d final_point = DrawNear(params.final_point, radius_m, rng);
    const auto legs = learning::PhaseLegs(initial, pick, place, final_point);
    for (learning::Phase phase : learning::kPhases) {
      const int p = static_cast<int>(phase);
      const learning::PhaseEvaluation e = learning::EvaluatePhase(skill, phase, legs[p].first, legs[p].second);
      PhaseStatistics& s = stats[p];
      const double ratio = e.smoothness / e.reference_smoothness;
      s.min_similarity = std::min(s.min_similarity, e.similarity);
      s.mean_similarity += e.similarity / count;
      s.max_smoothness_ratio = std::max(s.max_smoothness_ratio, ratio);
      s.mean_smoothness_ratio += ratio / count;
      s.mean_smoothness += e.smoothness / count;
      s.reference_smoothness = e.reference_smoothness;
      s.mean_quintic_similarity += e.quintic_similarity / count;
      s.mean_quintic_smoothness += e.quintic_smoothness / count;
    }
  }
  return stats;
}

}  // namespace skill::sim
