// Evaluation of generalised trajectories as the paper's section 4.2 does (Tables 2-6): each phase's
// rollout to new points against the GMR reference, with the quintic-polynomial baseline beside it.
#pragma once

#include "learning/skill_learner.h"

namespace skill::learning {

struct PhaseEvaluation {
  double similarity = 0.0;            ///< eq. 13, DMP rollout vs GMR reference
  double smoothness = 0.0;            ///< eq. 14 of the DMP rollout
  double reference_smoothness = 0.0;  ///< eq. 14 of the GMR reference itself
  double quintic_similarity = 0.0;    ///< eq. 13, quintic rest-to-rest vs GMR reference
  double quintic_smoothness = 0.0;    ///< eq. 14 of the quintic
};

/// The phase rolled out from `start` to `goal` at the reference's own step count and duration, and the
/// quintic between the same points, each measured against the phase's GMR reference.
PhaseEvaluation EvaluatePhase(const SkillModel& skill, Phase phase, const Eigen::Vector3d& start,
                              const Eigen::Vector3d& goal);

}  // namespace skill::learning
