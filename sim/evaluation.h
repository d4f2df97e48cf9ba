// Accuracy of the learning core measured on the simulated demonstrator, as the acceptance asks:
// segmentation boundaries against the physical truth, and generalisation to new points against the GMR
// reference (paper section 4.2, Tables 2-6). Shared by the tests and the `skill-report` program.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include "learning/evaluation.h"
#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"

namespace skill::sim {

struct SegmentationAccuracy {
  int demonstrations = 0;
  int boundaries = 0;         ///< 4 internal boundaries per segmented demonstration
  int within = 0;             ///< boundaries within `tolerance_steps` of the truth
  int failed = 0;             ///< demonstrations the method could not segment (their 4 boundaries count as missed)
  double mean_abs_error = 0;  ///< normalised steps, over the segmented demonstrations
  double max_abs_error = 0;
  double fraction() const { return boundaries > 0 ? static_cast<double>(within) / boundaries : 0.0; }
};

/// The four internal boundaries (approach-pick end, arrive-place start and end, withdraw start) of
/// Algorithm 1 and of the ZCV baseline on `count` demonstrations drawn with `seed`, against the truth on
/// the 100-step timeline.
struct SegmentationComparison {
  SegmentationAccuracy algorithm1;
  SegmentationAccuracy zcv;
};
SegmentationComparison EvaluateSegmentation(int count, std::uint64_t seed, double tolerance_steps = 2.0,
                                            const DemonstratorParams& params = {},
                                            const learning::SegmentationParams& segmentation = {});

/// A point drawn uniformly in the ball of `radius_m` around `centre` (new task points for generalisation).
Eigen::Vector3d DrawNear(const Eigen::Vector3d& centre, double radius_m, std::mt19937_64& rng);

struct PhaseStatistics {
  double min_similarity = 1.0, mean_similarity = 0.0;
  double max_smoothness_ratio = 0.0, mean_smoothness_ratio = 0.0;  ///< rollout vs the reference's own
  double mean_smoothness = 0.0, reference_smoothness = 0.0;
  double mean_quintic_similarity = 0.0, mean_quintic_smoothness = 0.0;
};

/// `count` generalisations of `skill` to initial, pick, place and final points each drawn uniformly within
/// `radius_m` of the nominal points of `params` (seeded), every phase measured with EvaluatePhase.
std::array<PhaseStatistics, 3> EvaluateGeneralisation(const learning::SkillModel& skill, int count,
                                                      std::uint64_t seed, double radius_m = 0.05,
                                                      const DemonstratorParams& params = {});

}  // namespace skill::sim
