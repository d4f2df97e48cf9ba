#include "learning/skill_learner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>

#include "core/angles.h"
#include "core/error.h"

namespace skill::learning {
namespace {

class Stopwatch {
 public:
  double Lap() {
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    return s;
  }

 private:
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

std::string NameOf(const std::vector<std::string>& names, std::size_t i) {
  return i < names.size() ? names[i] : "demonstration " + std::to_string(i + 1);
}

}  // namespace

void SkillModel::CheckInvariants() const {
  for (Phase phase : kPhases) {
    const Primitive& p = primitive(phase);
    SKILL_THROW_UNLESS(p.phase == phase, "skill: primitive " << static_cast<int>(phase) << " holds phase "
                                                             << PhaseName(p.phase) << ", expected "
                                                             << PhaseName(phase));
    try {
      p.gmm().CheckInvariants();
      p.dmp.CheckInvariants();
    } catch (const LearningError& e) {
      SKILL_THROW_UNLESS(false, "skill: phase " << PhaseName(phase) << ": " << e.what());
    }
    SKILL_THROW_UNLESS(p.gmr.t.size() >= 2 && p.gmr.mean.rows() == p.gmr.t.size() &&
                           p.gmr.covariance.size() == static_cast<std::size_t>(p.gmr.t.size()),
                       "skill: phase " << PhaseName(phase) << ": GMR reference of " << p.gmr.t.size()
                                       << " steps with " << p.gmr.mean.rows() << " means and "
                                       << p.gmr.covariance.size() << " covariances");
    SKILL_THROW_UNLESS(p.gmr.mean.allFinite(), "skill: phase " << PhaseName(phase) << ": GMR mean not finite");
    SKILL_THROW_UNLESS(p.duration_s > 0.0 && std::isfinite(p.duration_s),
                       "skill: phase " << PhaseName(phase) << ": duration " << p.duration_s << " s");
  }
}

std::string CheckDemonstration(const Trajectory& demo, const SkillLearningParams& params, Segmentation* segmentation) {
  const QualityParams& q = params.quality;
  std::ostringstream why;
  why.precision(3);
  if (demo.duration() < q.min_duration_s) {
    why << "too short: " << demo.duration() << " s, at least " << q.min_duration_s << " s needed";
    return why.str();
  }
  // The tracker frozen: the same position repeated exactly.
  Eigen::Index run_start = 0;
  for (Eigen::Index i = 1; i <= demo.size(); ++i) {
    if (i < demo.size() && demo.x.row(i) == demo.x.row(i - 1)) continue;
    const double frozen = demo.t(i - 1) - demo.t(run_start);
    if (frozen > q.max_frozen_s) {
      why << "tracking frozen: samples " << run_start << ".." << i - 1 << " repeat one position for " << frozen
          << " s (limit " << q.max_frozen_s << " s)";
      return why.str();
    }
    run_start = i;
  }
  // Tracking jumps the glitch filter does not repair (it repairs one or two samples off and back).
  const Positions x = params.segmentation.remove_glitches ? RemoveGlitches(demo.x) : demo.x;
  for (Eigen::Index i = 1; i < demo.size(); ++i) {
    const double jump = (x.row(i) - x.row(i - 1)).norm();
    if (jump > q.max_jump_m) {
      why << "tracking jump of " << jump << " m between samples " << i - 1 << " and " << i << " (limit "
          << q.max_jump_m << " m)";
      return why.str();
    }
  }
  *segmentation = Segment(demo, params.segmentation);
  if (!segmentation->ok) return "cannot segment into approach-pick, arrive-place and withdraw: " + segmentation->problem;
  for (const PhaseSpan& span : segmentation->phases) {
    const double d = span.end_s - span.start_s;
    if (d < q.min_phase_s) {
      why << "phase " << PhaseName(span.phase) << " too short: " << d << " s (at least " << q.min_phase_s << " s)";
      return why.str();
    }
    if (d > q.max_phase_s) {
      why << "phase " << PhaseName(span.phase) << " too slow: " << d << " s (at most " << q.max_phase_s << " s)";
      return why.str();
    }
  }
  return "";
}

SkillModel LearnSkill(const std::vector<Trajectory>& demonstrations, const SkillLearningParams& params,
                      const std::vector<std::string>& names, const std::function<void()>& checkpoint) {
  const auto check = [&checkpoint] {
    if (checkpoint) checkpoint();
  };
  const QualityParams& quality = params.quality;
  SKILL_THROW_UNLESS(quality.min_demonstrations >= 2,
                     "quality: min_demonstrations " << quality.min_demonstrations << ", must be >= 2");
  SKILL_THROW_UNLESS(demonstrations.size() >= 2,
                     "learning needs at least 2 demonstrations, got " << demonstrations.size());
  SKILL_THROW_UNLESS(params.preprocess.steps == params.segmentation.steps,
                     "preprocessing resamples to " << params.preprocess.steps << " steps but segmentation to "
                                                   << params.segmentation.steps << "; they must agree");
  SkillModel skill;
  skill.params = params;
  Stopwatch watch;

  // Paper 2.1-2.2: segment each recording (the gates first), preprocess it, cut it into its three phases.
  std::vector<Segmentation> segmentation(demonstrations.size());
  for (std::size_t i = 0; i < demonstrations.size(); ++i) {
    check();
    const std::string name = NameOf(names, i);
    ValidateTrajectory(demonstrations[i], 4, name.c_str());
    DemonstrationVerdict verdict;
    verdict.name = name;
    verdict.reason = CheckDemonstration(demonstrations[i], params, &segmentation[i]);
    verdict.used = verdict.reason.empty();
    skill.verdicts.push_back(std::move(verdict));
  }
  skill.timings.push_back({"segment", watch.Lap()});
  std::vector<Trajectory> pre(demonstrations.size());
  for (std::size_t i = 0; i < demonstrations.size(); ++i) {
    if (skill.verdicts[i].used) pre[i] = Preprocess(demonstrations[i], params.preprocess);
  }
  const auto accepted = [&] {
    std::vector<std::size_t> out;
    for (std::size_t i = 0; i < skill.verdicts.size(); ++i) {
      if (skill.verdicts[i].used) out.push_back(i);
    }
    return out;
  };
  // An outlier against the others after DTW (paper 2.3's alignment): its mean distance per step to the
  // reference, in its worst phase, against the median demonstration's.
  if (accepted().size() >= 4) {
    const std::vector<std::size_t> ids = accepted();
    std::vector<double> worst_ratio(ids.size(), 0.0), worst_m(ids.size(), 0.0);
    std::vector<Phase> worst_phase(ids.size(), Phase::kApproachPick);
    for (Phase phase : kPhases) {
      std::vector<Positions> data;
      for (std::size_t i : ids) data.push_back(ExtractPhase(pre[i], segmentation[i].phases[static_cast<int>(phase)]).x);
      const DtwAlignment a = AlignDtw(data, params.dtw);
      std::vector<double> per_step(ids.size());
      for (std::size_t k = 0; k < ids.size(); ++k) {
        per_step[k] = a.costs[k] / static_cast<double>(std::max<Eigen::Index>(1, a.length()));
      }
      std::vector<double> sorted = per_step;
      std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
      const double median = std::max(sorted[sorted.size() / 2], 1e-6);
      for (std::size_t k = 0; k < ids.size(); ++k) {
        if (per_step[k] / median > worst_ratio[k]) {
          worst_ratio[k] = per_step[k] / median;
          worst_m[k] = per_step[k];
          worst_phase[k] = phase;
        }
      }
    }
    for (std::size_t k = 0; k < ids.size(); ++k) {
      if (worst_ratio[k] > quality.outlier_ratio && worst_m[k] > quality.outlier_min_m) {
        std::ostringstream why;
        why.precision(3);
        why << "outlier after DTW: in phase " << PhaseName(worst_phase[k]) << " it lies " << worst_m[k]
            << " m per step from the reference, " << worst_ratio[k] << " times the median demonstration's (limit "
            << quality.outlier_ratio << " times and " << quality.outlier_min_m << " m)";
        skill.verdicts[ids[k]].used = false;
        skill.verdicts[ids[k]].reason = why.str();
      }
    }
  }
  skill.used = accepted();
  if (skill.used.size() < static_cast<std::size_t>(quality.min_demonstrations)) {
    std::ostringstream why;
    why << skill.used.size() << " of " << demonstrations.size() << " demonstrations pass the quality gates, "
        << quality.min_demonstrations << " needed";
    for (const DemonstrationVerdict& v : skill.verdicts) {
      if (!v.used) why << "; " << v.name << ": " << v.reason;
    }
    SKILL_THROW_UNLESS(false, why.str());
  }
  std::array<std::vector<Positions>, 3> phase_data;
  std::array<double, 3> duration_sum{0.0, 0.0, 0.0};
  std::array<double, 3> phase_samples{0.0, 0.0, 0.0};
  for (std::size_t i : skill.used) {
    const Trajectory& demo = demonstrations[i];
    skill.segmentations.push_back(segmentation[i]);
    skill.durations_s.push_back(demo.duration());
    skill.samples.push_back(demo.size());
    for (const PhaseSpan& span : segmentation[i].phases) {
      const int p = static_cast<int>(span.phase);
      phase_data[p].push_back(ExtractPhase(pre[i], span).x);
      duration_sum[p] += span.end_s - span.start_s;
      phase_samples[p] += static_cast<double>(span.end_index - span.start_index) /
                          static_cast<double>(params.segmentation.steps - 1) * static_cast<double>(demo.size() - 1);
    }
  }
  skill.timings.push_back({"preprocess", watch.Lap()});
  const double used_count = static_cast<double>(skill.used.size());

  double align_s = 0.0, gmm_s = 0.0, gmr_s = 0.0, dmp_s = 0.0;
  std::array<double, 3> chord{0.0, 0.0, 0.0}, off_chord{0.0, 0.0, 0.0};
  for (Phase phase : kPhases) {
    const int p = static_cast<int>(phase);
    Primitive& prim = skill.primitives[p];
    prim.phase = phase;
    prim.duration_s = duration_sum[p] / used_count;

    // Paper 2.3: DTW to one length, then a GMM over (t, x, y, z) with K by BIC, and GMR.
    check();
    const DtwAlignment alignment = AlignDtw(phase_data[p], params.dtw);
    const Eigen::Index steps = alignment.length();
    {
      // How far the demonstrated path (the mean of the aligned demonstrations) leaves its chord, for the
      // K = 1 warning: a single Gaussian regresses a straight line.
      Positions mean = Positions::Zero(steps, 3);
      for (const Positions& a : alignment.aligned) mean += a;
      mean /= static_cast<double>(alignment.aligned.size());
      const Eigen::RowVector3d a = mean.row(0), b = mean.row(steps - 1);
      chord[p] = (b - a).norm();
      for (Eigen::Index i = 0; i < steps; ++i) {
        const double f = chord[p] > 0.0 ? std::clamp((mean.row(i) - a).dot(b - a) / (chord[p] * chord[p]), 0.0, 1.0) : 0.0;
        off_chord[p] = std::max(off_chord[p], (mean.row(i) - (a + f * (b - a))).norm());
      }
    }
    prim.aligned_steps = steps;
    const Eigen::VectorXd t = UniformTimeline(0.0, prim.duration_s, steps);
    Eigen::MatrixXd data(steps * static_cast<Eigen::Index>(alignment.aligned.size()), 4);
    for (std::size_t d = 0; d < alignment.aligned.size(); ++d) {
      auto block = data.middleRows(static_cast<Eigen::Index>(d) * steps, steps);
      block.col(0) = t;
      block.rightCols(3) = alignment.aligned[d];
    }
    align_s += watch.Lap();
    prim.selection = SelectGmmByBic(data, params.k_min, params.k_max, params.gmm, checkpoint);
    gmm_s += watch.Lap();
    prim.gmr = Gmr(prim.gmm(), params.reference_steps > 0
                                   ? UniformTimeline(0.0, prim.duration_s, params.reference_steps)
                                   : t);
    gmr_s += watch.Lap();

    // Paper 2.4: DMP on the GMR reference; the paper's fixed basis count learned too, for the report.
    prim.dmp = LearnDmp(prim.gmr.t, prim.gmr.mean, params.dmp);
    prim.reproduction = MeasureReproduction(prim.dmp, prim.gmr.t, prim.gmr.mean);
    DmpParams fixed = params.dmp;
    fixed.basis_count = params.fixed_basis_count;
    prim.reproduction_fixed = MeasureReproduction(LearnDmp(prim.gmr.t, prim.gmr.mean, fixed), prim.gmr.t,
                                                  prim.gmr.mean);
    dmp_s += watch.Lap();
  }
  skill.timings.push_back({"align", align_s});
  skill.timings.push_back({"gmm", gmm_s});
  skill.timings.push_back({"gmr", gmr_s});
  skill.timings.push_back({"dmp", dmp_s});
  // Degenerate phases: the operator sees these beside the skill.
  for (Phase phase : kPhases) {
    const int p = static_cast<int>(phase);
    const Primitive& prim = skill.primitives[p];
    std::ostringstream w;
    w.precision(3);
    const double samples = phase_samples[p] / used_count;
    if (samples < quality.min_phase_samples) {
      w << "phase " << PhaseName(phase) << ": demonstrated by " << samples << " samples on average ("
        << prim.duration_s << " s), fewer than " << quality.min_phase_samples << ": too few to learn its shape";
      skill.warnings.push_back(w.str());
      w.str("");
    }
    if (prim.selection.k == 1 && off_chord[p] > quality.curved_fraction * chord[p] && off_chord[p] > 0.01) {
      w << "phase " << PhaseName(phase) << ": K = 1 (one Gaussian) on a curved path (the demonstrations leave the "
        << "straight line between their ends by " << off_chord[p] << " m over " << chord[p]
        << " m): the GMM regresses a straight line";
      skill.warnings.push_back(w.str());
      w.str("");
    }
    if (prim.reproduction.fraction_of_range < quality.zero_error_fraction) {
      w << "phase " << PhaseName(phase) << ": reproduction error " << 100.0 * prim.reproduction.fraction_of_range
        << "% of the range is suspiciously zero (a reference too short or too simple to test the DMP)";
      skill.warnings.push_back(w.str());
    }
  }
  try {
    skill.CheckInvariants();
  } catch (const LearningError& e) {  // the learner's own output: a bug, not the demonstrations' fault
    throw LearningError(core::ErrorKind::kInternal, std::string("the learnt skill fails its checks: ") + e.what());
  }
  return skill;
}

Trajectory GeneratePhase(const SkillModel& skill, Phase phase, const Eigen::Vector3d& start,
                         const Eigen::Vector3d& goal, double dt, double duration) {
  return Rollout(skill.primitive(phase).dmp, start, goal, dt, duration);
}

std::array<std::pair<Eigen::Vector3d, Eigen::Vector3d>, 3> PhaseLegs(const Eigen::Vector3d& from,
                                                                     const Eigen::Vector3d& pick,
                                                                     const Eigen::Vector3d& place,
                                                                     const Eigen::Vector3d& to) {
  return {std::make_pair(from, pick), std::make_pair(pick, place), std::make_pair(place, to)};
}

namespace {

// Rows of VerticalMove(from, to, duration, step).
Eigen::Index VerticalRows(double duration, double step) {
  return static_cast<Eigen::Index>(std::ceil(duration / step - 1e-9)) + 1;
}

// GenerateTask's assembly: each phase's piece is [a vertical lift], the phase's rollout, [a vertical descent]
// (Concatenate of VerticalMove and the rollout), and the pieces follow one another in time, each after the first
// without its first sample. Written straight into the task's rows (counted first), with the very arithmetic of
// Concatenate and VerticalMove, so the values equal those of concatenating the parts, bit for bit.
TaskTrajectory AssembleTask(const SkillModel& skill, const TaskPoints& points, double dt,
                            const TaskRollouts* rollouts) {
  SKILL_THROW_UNLESS(!points.operations.empty(), "task: no operations");
  SKILL_THROW_UNLESS(points.initial.allFinite() && points.final_point.allFinite(),
                     "task: initial or final point not finite");
  SKILL_THROW_UNLESS(std::isfinite(points.approach_clearance_m) && points.approach_clearance_m >= 0.0 &&
                         points.approach_clearance_m <= 0.2,
                     "task: approach clearance " << points.approach_clearance_m << " m is not in [0, 0.2]");
  SKILL_THROW_UNLESS(std::isfinite(points.vertical_move_s) && points.vertical_move_s > 0.0,
                     "task: vertical move duration " << points.vertical_move_s << " s is not > 0");
  SKILL_THROW_UNLESS(points.chain_operations || (std::isfinite(points.transfer_move_s) && points.transfer_move_s > 0.0),
                     "task: transfer move duration " << points.transfer_move_s << " s is not > 0");
  for (std::size_t i = 0; i < points.operations.size(); ++i) {
    SKILL_THROW_UNLESS(points.operations[i].first.allFinite() && points.operations[i].second.allFinite(),
                       "task: operation " << i + 1 << ": pick or place point not finite");
  }
  const double c = points.approach_clearance_m;
  const double move_s = points.vertical_move_s;
  const Eigen::Vector3d up(0.0, 0.0, c);
  // Per phase (the same in every operation): the rollout's instants, the vertical moves' step and rows.
  std::array<Eigen::VectorXd, 3> uniform;  // dt <= 0: the demonstrated instants
  std::array<const Eigen::VectorXd*, 3> instants{};
  std::array<double, 3> step{};
  std::array<Eigen::Index, 3> move_rows{};
  Eigen::Index operation_rows = 0;  // the three pieces of one operation, each with its first sample
  for (Phase phase : kPhases) {
    const auto p = static_cast<std::size_t>(phase);
    const DmpModel& dmp = skill.primitive(phase).dmp;
    if (rollouts != nullptr) {
      instants[p] = &rollouts->phases[p]->t();
    } else {
      uniform[p] = UniformTimeline(0.0, dmp.tau, dmp.samples);
      instants[p] = &uniform[p];
    }
    step[p] = dt > 0.0 ? dt : dmp.tau / std::max<Eigen::Index>(1, dmp.samples - 1);
    move_rows[p] = c > 0.0 ? VerticalRows(move_s, step[p]) : 0;
    const int moves = c > 0.0 ? (phase == Phase::kArrivePlace ? 2 : 1) : 0;
    operation_rows += instants[p]->size() + moves * (move_rows[p] - 1);
  }
  // Every piece after the first drops its first sample.
  const auto operations = static_cast<Eigen::Index>(points.operations.size());
  // Algorithm 2 line 12: the transfer P_final -> P_initial after every withdraw but the last (its first row
  // repeats the withdraw's last).
  const double transfer_s = points.transfer_move_s;
  const Eigen::Index transfer_rows =
      points.chain_operations ? 0 : VerticalRows(transfer_s, step[static_cast<std::size_t>(Phase::kWithdraw)]);
  const Eigen::Index rows = operations * operation_rows - (3 * operations - 1) +
                            (points.chain_operations ? 0 : (operations - 1) * (transfer_rows - 1));

  TaskTrajectory task;
  task.trajectory.t.resize(rows);
  task.trajectory.x.resize(rows, 3);
  Eigen::VectorXd& t_out = task.trajectory.t;
  Positions& x_out = task.trajectory.x;
  Positions scratch;  // dt <= 0: one rollout at the demonstrated instants
  Eigen::Index row = 0;  // the next row to write
  double clock = 0.0;    // the task's time at the current piece's start
  bool first_piece = true;
  Eigen::Vector3d current = points.initial;
  for (std::size_t i = 0; i < points.operations.size(); ++i) {
    const auto& [pick, place] = points.operations[i];
    const auto legs = PhaseLegs(current, pick + up, place + up, points.final_point);
    const int operation = static_cast<int>(i) + 1;
    for (Phase phase : kPhases) {
      const auto p = static_cast<std::size_t>(phase);
      const auto& [from, to] = legs[p];
      const Eigen::Index skip = first_piece ? 0 : 1;  // the piece's first sample repeats the previous piece's last
      const Eigen::Index first_row = row - skip;
      // Within the piece: `end` is the piece time of the last sample written (Concatenate's a.t(last)).
      double end = 0.0;
      bool first_part = true;
      // A part of the piece with instants part_t: its samples from `from_k` on go to rows row.. (the first
      // part's sample 0 is the piece's sample 0, dropped when skip; a later part's sample 0 repeats the one
      // before it). Returns the first part sample written.
      const auto times = [&](const auto& part_t, Eigen::Index n) {
        const Eigen::Index from_k = first_part ? skip : 1;
        for (Eigen::Index k = from_k; k < n; ++k) {
          const double piece_t = first_part ? part_t(k) : (part_t(k) - part_t(0)) + end;
          t_out(row + k - from_k) = piece_t + clock;
        }
        end = first_part ? part_t(n - 1) : (part_t(n - 1) - part_t(0)) + end;
        first_part = false;
        return from_k;
      };
      // A straight minimum-jerk move of `duration` s in `n` rows (the vertical moves; the transfer).
      const auto straight = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, double duration, Eigen::Index n) {
        const auto move_t = [&](Eigen::Index k) { return std::min(duration, static_cast<double>(k) * step[p]); };
        const Eigen::Index from_k = times(move_t, n);
        for (Eigen::Index k = from_k; k < n; ++k) {
          const double s = move_t(k) / duration;
          x_out.row(row + k - from_k) = (a + (b - a) * (s * s * s * (10.0 - 15.0 * s + 6.0 * s * s))).transpose();
        }
        row += n - from_k;
      };
      const auto vertical = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
        straight(a, b, move_s, move_rows[p]);
      };
      if (c > 0.0 && phase != Phase::kApproachPick) {
        const Eigen::Vector3d& low = phase == Phase::kArrivePlace ? pick : place;
        vertical(low, low + up);
      }
      {
        const Eigen::VectorXd& rollout_t = *instants[p];
        const Eigen::Index n = rollout_t.size();
        const Eigen::Index from_k = times([&rollout_t](Eigen::Index k) { return rollout_t(k); }, n);
        if (rollouts != nullptr) {
          rollouts->phases[p]->RolloutInto(from, to, from_k, x_out.middleRows(row, n - from_k));
        } else {
          const DmpModel& dmp = skill.primitive(phase).dmp;
          RolloutInto(dmp, from, to, dmp.samples, dmp.tau, &scratch);
          x_out.middleRows(row, n - from_k) = scratch.bottomRows(n - from_k);
        }
        row += n - from_k;
      }
      if (c > 0.0 && phase != Phase::kWithdraw) {
        const Eigen::Vector3d& low = phase == Phase::kApproachPick ? pick : place;
        vertical(low + up, low);
      }
      if (phase == Phase::kWithdraw && !points.chain_operations && i + 1 < points.operations.size()) {
        straight(points.final_point, points.initial, transfer_s, transfer_rows);  // Algorithm 2 line 12
      }
      task.segments.push_back({operation, phase, first_row, row - 1});
      clock += end;
      // At the phase's last row, whose time is `clock` (piece_t + clock of its last sample, bit for bit).
      if (phase == Phase::kApproachPick) task.gripper.push_back({clock, GripperAction::kClose, operation, row - 1});
      if (phase == Phase::kArrivePlace) task.gripper.push_back({clock, GripperAction::kOpen, operation, row - 1});
      first_piece = false;
    }
    current = points.chain_operations ? points.final_point : points.initial;
  }
  SKILL_INTERNAL_UNLESS(row == rows, "task: assembled " << row << " rows of " << rows << " counted");
  return task;
}

}  // namespace

TaskRollouts PrepareTaskRollouts(const SkillModel& skill, double dt) {
  SKILL_THROW_UNLESS(std::isfinite(dt) && dt > 0.0, "task rollouts: dt " << dt << " s is not > 0");
  TaskRollouts r;
  r.dt = dt;
  for (Phase phase : kPhases) {
    r.phases[static_cast<std::size_t>(phase)] = std::make_shared<const PreparedRollout>(skill.primitive(phase).dmp, dt);
  }
  return r;
}

TaskTrajectory GenerateTask(const SkillModel& skill, const TaskPoints& points, const TaskRollouts& rollouts) {
  for (Phase phase : kPhases) {
    const auto& prepared = rollouts.phases[static_cast<std::size_t>(phase)];
    SKILL_THROW_UNLESS(prepared != nullptr, "task rollouts: phase " << PhaseName(phase) << " not prepared");
    const DmpModel& dmp = skill.primitive(phase).dmp;
    SKILL_THROW_UNLESS(prepared->dt() == rollouts.dt && prepared->model().tau == dmp.tau &&
                           prepared->model().samples == dmp.samples,
                       "task rollouts: phase " << PhaseName(phase) << " was prepared for another skill or dt");
  }
  return AssembleTask(skill, points, rollouts.dt, &rollouts);
}

TaskTrajectory GenerateTask(const SkillModel& skill, const TaskPoints& points, double dt) {
  if (dt > 0.0) {
    const TaskRollouts rollouts = PrepareTaskRollouts(skill, dt);
    return AssembleTask(skill, points, dt, &rollouts);
  }
  return AssembleTask(skill, points, dt, nullptr);
}

Eigen::VectorXd ToolYawProfile(const TaskTrajectory& task, const std::vector<OperationYaw>& yaws,
                               double initial_yaw, double turn_fraction) {
  SKILL_THROW_UNLESS(std::isfinite(initial_yaw), "initial yaw " << initial_yaw << " is not finite");
  SKILL_THROW_UNLESS(turn_fraction > 0.0 && turn_fraction <= 1.0, "turn fraction " << turn_fraction << " is not in (0, 1]");
  int operations = 0;
  for (const TaskSegment& segment : task.segments) operations = std::max(operations, segment.operation);
  SKILL_THROW_UNLESS(static_cast<int>(yaws.size()) == operations,
                     yaws.size() << " operation yaws for a task of " << operations << " operations");
  for (std::size_t i = 0; i < yaws.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(yaws[i].pick) && std::isfinite(yaws[i].place),
                       "operation " << i + 1 << ": yaw (pick " << yaws[i].pick << ", place " << yaws[i].place
                                    << ") is not finite");
  }
  constexpr double kQuarter = 0.5 * core::kPi;
  const auto nearest = [&](double target, double from) {
    return target + kQuarter * std::round((from - target) / kQuarter);
  };
  const Eigen::VectorXd& t = task.trajectory.t;
  Eigen::VectorXd yaw = Eigen::VectorXd::Constant(t.size(), initial_yaw);
  double current = initial_yaw;
  for (const TaskSegment& segment : task.segments) {
    const OperationYaw& op = yaws[static_cast<std::size_t>(segment.operation - 1)];
    const double from = current;
    double to = current;  // the withdraw holds
    if (segment.phase == Phase::kApproachPick) to = nearest(op.pick, from);
    if (segment.phase == Phase::kArrivePlace) to = nearest(op.place, from);
    const double t0 = t(segment.first_row);
    const double span = turn_fraction * (t(segment.last_row) - t0);
    // Past the turn (s = 1) the blend is from + (to - from) exactly: no division there.
    const double turned = from + (to - from);
    for (Eigen::Index row = segment.first_row; row <= segment.last_row; ++row) {
      const double elapsed = t(row) - t0;
      if (span <= 0.0 || elapsed >= span) {
        yaw(row) = turned;
        continue;
      }
      const double s = std::max(0.0, elapsed / span);
      yaw(row) = from + (to - from) * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    }
    current = to;
  }
  return yaw;
}

}  // namespace skill::learning
