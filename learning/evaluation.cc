#include "learning/evaluation.h"

#include "learning/metrics.h"
#include "learning/quintic.h"

namespace skill::learning {

PhaseEvaluation EvaluatePhase(const SkillModel& skill, Phase phase, const Eigen::Vector3d& start,
                              const Eigen::Vector3d& goal) {
  const Primitive& p = skill.primitive(phase);
  const Eigen::Index steps = p.gmr.mean.rows();
  Positions rollout;
  RolloutInto(p.dmp, start, goal, steps, p.dmp.tau, &rollout);
  const Positions quintic = QuinticRestToRest(start, goal, steps);
  PhaseEvaluation e;
  e.similarity = Similarity(rollout, p.gmr.mean);
  e.smoothness = Smoothness(rollout);
  e.reference_smoothness = Smoothness(p.gmr.mean);
  e.quintic_similarity = Similarity(quintic, p.gmr.mean);
  e.quintic_smoothness = Smoothness(quintic);
  return e;
}

}  // namespace skill::learning
