#include "learning/evaluation.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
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

SubtaskEvaluation EvaluateSubtask(const SkillModel& skill, const Eigen::Vector3d& from, const Eigen::Vector3d& pick,
                                  const Eigen::Vector3d& place, const Eigen::Vector3d& to) {
  SKILL_THROW_UNLESS(from.allFinite() && pick.allFinite() && place.allFinite() && to.allFinite(),
                     "EvaluateSubtask: a point is not finite (from " << from.transpose() << ", pick "
                                                                      << pick.transpose() << ", place "
                                                                      << place.transpose() << ", to "
                                                                      << to.transpose() << ")");
  const auto legs = PhaseLegs(from, pick, place, to);
  Eigen::Index rows = 0;
  for (Phase phase : kPhases) rows += skill.primitive(phase).gmr.mean.rows();
  rows -= 2;  // each phase after the first drops its first sample
  SubtaskEvaluation e;
  e.steps = rows;
  e.dmp.resize(rows, 3);
  e.quintic.resize(rows, 3);
  e.reference.resize(rows, 3);
  Eigen::Index row = 0;
  Positions rollout;
  double within_sum = 0.0;
  Eigen::Index within_count = 0;
  for (Phase phase : kPhases) {
    const Primitive& p = skill.primitive(phase);
    const auto& [start, goal] = legs[static_cast<int>(phase)];
    const Eigen::Index steps = p.gmr.mean.rows();
    e.displacement_m = std::max({e.displacement_m, (p.gmr.mean.row(0).transpose() - start).norm(),
                                 (p.gmr.mean.bottomRows(1).transpose() - goal).norm()});
    if (steps >= 4) {
      within_sum += Smoothness(p.gmr.mean) * static_cast<double>(steps - 3);
      within_count += steps - 3;
    }
    RolloutInto(p.dmp, start, goal, steps, p.dmp.tau, &rollout);
    const Positions quintic = QuinticRestToRest(start, goal, steps);
    const Eigen::Index skip = row == 0 ? 0 : 1;
    const Eigen::Index keep = steps - skip;
    e.dmp.middleRows(row, keep) = rollout.bottomRows(keep);
    e.quintic.middleRows(row, keep) = quintic.bottomRows(keep);
    e.reference.middleRows(row, keep) = p.gmr.mean.bottomRows(keep);
    row += keep;
  }
  e.similarity = Similarity(e.dmp, e.reference);
  e.quintic_similarity = Similarity(e.quintic, e.reference);
  e.smoothness = Smoothness(e.dmp);
  e.quintic_smoothness = Smoothness(e.quintic);
  e.reference_smoothness = Smoothness(e.reference);
  e.reference_phase_smoothness = within_count > 0 ? within_sum / static_cast<double>(within_count) : 0.0;
  return e;
}

MeanSd MeanAndSd(const std::vector<double>& values) {
  MeanSd r;
  r.count = static_cast<int>(values.size());
  if (values.empty()) return r;
  for (double v : values) r.mean += v;
  r.mean /= static_cast<double>(values.size());
  if (values.size() < 2) return r;
  double ss = 0.0;
  for (double v : values) ss += (v - r.mean) * (v - r.mean);
  r.sd = std::sqrt(ss / static_cast<double>(values.size() - 1));
  return r;
}

}  // namespace skill::learning
