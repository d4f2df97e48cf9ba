#include "learning/skill_learner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>

#include "learning/error.h"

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

SkillModel LearnSkill(const std::vector<Trajectory>& demonstrations, const SkillLearningParams& params,
                      const std::vector<std::string>& names) {
  SKILL_THROW_UNLESS(demonstrations.size() >= 2,
                     "learning needs at least 2 demonstrations, got " << demonstrations.size());
  SKILL_THROW_UNLESS(params.preprocess.steps == params.segmentation.steps,
                     "preprocessing resamples to " << params.preprocess.steps << " steps but segmentation to "
                                                   << params.segmentation.steps << "; they must agree");
  SkillModel skill;
  skill.params = params;
  Stopwatch watch;

  // Paper 2.1-2.2: segment each recording, preprocess it, cut it into its three phases.
  std::array<std::vector<Positions>, 3> phase_data;
  std::array<double, 3> duration_sum{0.0, 0.0, 0.0};
  for (std::size_t i = 0; i < demonstrations.size(); ++i) {
    const std::string name = NameOf(names, i);
    const Trajectory& demo = demonstrations[i];
    ValidateTrajectory(demo, 4, name.c_str());
    skill.segmentations.push_back(SegmentOrThrow(demo, params.segmentation, name.c_str()));
    skill.durations_s.push_back(demo.duration());
    skill.samples.push_back(demo.size());
  }
  skill.timings.push_back({"segment", watch.Lap()});
  for (std::size_t i = 0; i < demonstrations.size(); ++i) {
    const Trajectory pre = Preprocess(demonstrations[i], params.preprocess);
    for (const PhaseSpan& span : skill.segmentations[i].phases) {
      const int p = static_cast<int>(span.phase);
      phase_data[p].push_back(ExtractPhase(pre, span).x);
      duration_sum[p] += span.end_s - span.start_s;
    }
  }
  skill.timings.push_back({"preprocess", watch.Lap()});

  double align_s = 0.0, gmm_s = 0.0, gmr_s = 0.0, dmp_s = 0.0;
  for (Phase phase : kPhases) {
    const int p = static_cast<int>(phase);
    Primitive& prim = skill.primitives[p];
    prim.phase = phase;
    prim.duration_s = duration_sum[p] / static_cast<double>(demonstrations.size());

    // Paper 2.3: DTW to one length, then a GMM over (t, x, y, z) with K by BIC, and GMR.
    const DtwAlignment alignment = AlignDtw(phase_data[p], params.dtw);
    const Eigen::Index steps = alignment.length();
    prim.aligned_steps = steps;
    const Eigen::VectorXd t = UniformTimeline(0.0, prim.duration_s, steps);
    Eigen::MatrixXd data(steps * static_cast<Eigen::Index>(alignment.aligned.size()), 4);
    for (std::size_t d = 0; d < alignment.aligned.size(); ++d) {
      auto block = data.middleRows(static_cast<Eigen::Index>(d) * steps, steps);
      block.col(0) = t;
      block.rightCols(3) = alignment.aligned[d];
    }
    align_s += watch.Lap();
    prim.selection = SelectGmmByBic(data, params.k_min, params.k_max, params.gmm);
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
  skill.CheckInvariants();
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

// A straight minimum-jerk move from `from` to `to` over `duration` s, sampled every `step` s (the last sample
// exactly at the end).
Trajectory VerticalMove(const Eigen::Vector3d& from, const Eigen::Vector3d& to, double duration, double step) {
  const auto n = static_cast<Eigen::Index>(std::ceil(duration / step - 1e-9)) + 1;
  Trajectory move;
  move.t.resize(n);
  move.x.resize(n, 3);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double t = std::min(duration, static_cast<double>(k) * step);
    const double s = t / duration;
    move.t(k) = t;
    move.x.row(k) = (from + (to - from) * (s * s * s * (10.0 - 15.0 * s + 6.0 * s * s))).transpose();
  }
  return move;
}

// `b` after `a`, in time; b's first sample (a's last, repeated) dropped.
Trajectory Concatenate(const Trajectory& a, const Trajectory& b) {
  Trajectory out;
  const Eigen::Index n = a.size() + b.size() - 1;
  out.t.resize(n);
  out.x.resize(n, 3);
  out.t.head(a.size()) = a.t;
  out.x.topRows(a.size()) = a.x;
  const double end = a.t(a.size() - 1);
  out.t.tail(b.size() - 1) = (b.t.tail(b.size() - 1).array() - b.t(0) + end).matrix();
  out.x.bottomRows(b.size() - 1) = b.x.bottomRows(b.size() - 1);
  return out;
}

}  // namespace

TaskTrajectory GenerateTask(const SkillModel& skill, const TaskPoints& points, double dt) {
  SKILL_THROW_UNLESS(!points.operations.empty(), "task: no operations");
  SKILL_THROW_UNLESS(points.initial.allFinite() && points.final_point.allFinite(),
                     "task: initial or final point not finite");
  SKILL_THROW_UNLESS(std::isfinite(points.approach_clearance_m) && points.approach_clearance_m >= 0.0 &&
                         points.approach_clearance_m <= 0.2,
                     "task: approach clearance " << points.approach_clearance_m << " m is not in [0, 0.2]");
  SKILL_THROW_UNLESS(std::isfinite(points.vertical_move_s) && points.vertical_move_s > 0.0,
                     "task: vertical move duration " << points.vertical_move_s << " s is not > 0");
  TaskTrajectory task;
  std::vector<Eigen::VectorXd> times;
  std::vector<Positions> pieces;
  Eigen::Index rows = 0;
  double clock = 0.0;
  // Each phase's instants are the same for every operation and every call at this dt: its rollout is prepared
  // once (SharedPreparedRollout).
  std::array<std::shared_ptr<const PreparedRollout>, 3> prepared;
  // The first operation starts at the initial point; each later one where the previous withdraw ended.
  Eigen::Vector3d current = points.initial;
  for (std::size_t i = 0; i < points.operations.size(); ++i) {
    const auto& [pick, place] = points.operations[i];
    SKILL_THROW_UNLESS(pick.allFinite() && place.allFinite(),
                       "task: operation " << i + 1 << ": pick or place point not finite");
    const double c = points.approach_clearance_m;
    const Eigen::Vector3d up(0.0, 0.0, c);
    const auto legs = PhaseLegs(current, pick + up, place + up, points.final_point);
    for (Phase phase : kPhases) {
      const auto& [from, to] = legs[static_cast<int>(phase)];
      const DmpModel& dmp = skill.primitive(phase).dmp;
      Trajectory piece;
      if (dt > 0.0) {
        std::shared_ptr<const PreparedRollout>& rollout = prepared[static_cast<std::size_t>(phase)];
        if (!rollout) rollout = SharedPreparedRollout(dmp, dt);
        piece = rollout->Rollout(from, to);
      } else {
        piece.t = UniformTimeline(0.0, dmp.tau, dmp.samples);
        RolloutInto(dmp, from, to, dmp.samples, dmp.tau, &piece.x);
      }
      if (c > 0.0) {
        const double step = dt > 0.0 ? dt : dmp.tau / std::max<Eigen::Index>(1, dmp.samples - 1);
        if (phase != Phase::kApproachPick) {
          const Eigen::Vector3d& low = phase == Phase::kArrivePlace ? pick : place;
          piece = Concatenate(VerticalMove(low, low + up, points.vertical_move_s, step), piece);
        }
        if (phase != Phase::kWithdraw) {
          const Eigen::Vector3d& low = phase == Phase::kApproachPick ? pick : place;
          piece = Concatenate(piece, VerticalMove(low + up, low, points.vertical_move_s, step));
        }
      }
      const Eigen::Index skip = pieces.empty() ? 0 : 1;  // repeats the previous phase's last sample
      const Eigen::Index keep = piece.size() - skip;
      const int operation = static_cast<int>(i) + 1;
      task.segments.push_back({operation, phase, rows - (skip ? 1 : 0), rows + keep - 1});
      times.push_back((piece.t.tail(keep).array() + clock).matrix());
      pieces.push_back(piece.x.bottomRows(keep));
      rows += keep;
      clock += piece.t(piece.size() - 1);
      if (phase == Phase::kApproachPick) task.gripper.push_back({clock, GripperAction::kClose, operation});
      if (phase == Phase::kArrivePlace) task.gripper.push_back({clock, GripperAction::kOpen, operation});
    }
    current = points.final_point;
  }
  task.trajectory.t.resize(rows);
  task.trajectory.x.resize(rows, 3);
  Eigen::Index at = 0;
  for (std::size_t k = 0; k < pieces.size(); ++k) {
    task.trajectory.t.segment(at, times[k].size()) = times[k];
    task.trajectory.x.middleRows(at, pieces[k].rows()) = pieces[k];
    at += pieces[k].rows();
  }
  return task;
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
  constexpr double kQuarter = 0.5 * 3.14159265358979323846;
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
    for (Eigen::Index row = segment.first_row; row <= segment.last_row; ++row) {
      const double s = span > 0.0 ? std::clamp((t(row) - t0) / span, 0.0, 1.0) : 1.0;
      yaw(row) = from + (to - from) * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    }
    current = to;
  }
  return yaw;
}

}  // namespace skill::learning
