// The skill learner: N pick-and-place demonstrations -> three phase primitives (paper 2.1-2.4), and the
// task generator that composes them into a whole trajectory (paper 2.5, step 9 of DESIGN.md's pipeline).
#pragma once

#include <array>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "learning/dmp.h"
#include "learning/dtw.h"
#include "learning/gmm.h"
#include "learning/gmr.h"
#include "learning/preprocess.h"
#include "learning/segment.h"
#include "core/trajectory.h"

namespace skill::learning {

/// Beyond the paper: the gates each demonstration passes before it is learned from, and the checks that flag a
/// degenerate phase of the learned skill. A refused demonstration is left out with its reason; learning goes on
/// with the rest when at least `min_demonstrations` remain.
struct QualityParams {
  int min_demonstrations = 2;   ///< learning needs at least this many accepted demonstrations (>= 2)
  double min_duration_s = 1.0;  ///< a demonstration shorter than this is too short
  double min_phase_s = 0.2;     ///< a phase shorter than this is too short (a glitch, not a movement)
  double max_phase_s = 20.0;    ///< a phase longer than this is too slow (the hand wandered off)
  /// A step between consecutive samples longer than this, left after single-frame glitch removal, is a
  /// tracking jump (a hand moves < 1.5 m/s: 5 cm a frame at 30 Hz, 10 cm at 15 Hz).
  double max_jump_m = 0.15;
  /// The tracker repeating exactly the same position for longer than this has frozen (a resting hand still
  /// quivers by tenths of a millimetre).
  double max_frozen_s = 0.5;
  /// After DTW (paper 2.3), a demonstration whose mean distance per step to the reference, in some phase,
  /// exceeds `outlier_ratio` times the median demonstration's and `outlier_min_m` is an outlier (tested
  /// with 4 or more demonstrations).
  double outlier_ratio = 3.0;
  double outlier_min_m = 0.03;
  /// Warnings: a phase demonstrated by fewer raw samples than this (mean over demonstrations) ...
  double min_phase_samples = 6.0;
  /// ... K = 1 although the reference departs from the straight line between its ends by more than this
  /// fraction of that line's length (and 1 cm) ...
  double curved_fraction = 0.1;
  /// ... a reproduction error below this fraction of the motion range (suspiciously zero).
  double zero_error_fraction = 1e-6;
};

/// Why one demonstration was or was not learned from.
struct DemonstrationVerdict {
  std::string name;
  bool used = false;
  std::string reason;  ///< empty when used
};

struct SkillLearningParams {
  QualityParams quality;
  PreprocessParams preprocess;
  SegmentationParams segmentation;
  DtwParams dtw;
  GmmParams gmm;
  int k_min = 1;   ///< paper 2.3: K from 1 to 10 by BIC
  int k_max = 10;
  DmpParams dmp;
  int fixed_basis_count = 10;  ///< the paper's fixed count, learned too for the report
  /// Steps at which the GMR reference of each phase is evaluated (paper eq. 5-7 give it as a function of
  /// time, so its resolution is free). 0 keeps the length after DTW, as the paper does; the default gives
  /// the DMP a reference fine enough to learn a short phase (a 1.4 s withdraw is ~20 steps after DTW).
  Eigen::Index reference_steps = 100;
};

/// One learned phase: its GMM, the GMR reference and the DMP learned on it.
struct Primitive {
  Phase phase = Phase::kApproachPick;
  GmmSelection selection;  ///< the chosen mixture and the BIC of every candidate K
  GmrResult gmr;           ///< reference trajectory, t in seconds from the phase start
  DmpModel dmp;
  ReproductionError reproduction;        ///< DMP vs GMR with the chosen basis count
  ReproductionError reproduction_fixed;  ///< DMP vs GMR with fixed_basis_count
  double duration_s = 0.0;               ///< mean demonstrated duration of the phase
  Eigen::Index aligned_steps = 0;

  const Gmm& gmm() const { return selection.best.model; }
};

struct StageTiming {
  std::string stage;
  double seconds;
};

struct SkillModel {
  std::array<Primitive, 3> primitives;  ///< indexed by Phase
  SkillLearningParams params;
  std::vector<Segmentation> segmentations;  ///< one per used demonstration, in input order
  std::vector<double> durations_s;          ///< recording durations (used demonstrations)
  std::vector<Eigen::Index> samples;        ///< sample counts (used demonstrations)
  std::vector<std::size_t> used;            ///< input index of each used demonstration
  std::vector<DemonstrationVerdict> verdicts;  ///< one per input demonstration, in input order
  std::vector<std::string> warnings;        ///< degenerate phases and other doubts about the learned skill
  std::vector<StageTiming> timings;

  const Primitive& primitive(Phase phase) const { return primitives[static_cast<int>(phase)]; }
  /// Throws LearningError naming the phase and the problem if a primitive is inconsistent.
  void CheckInvariants() const;
};

/// Learns the three-phase skill. `names` (optional, same size) name the demonstrations in messages.
/// Each demonstration passes the quality gates (params.quality) or is left out with its reason (see
/// SkillModel::verdicts); throws LearningError, listing every refusal with its reason, if fewer than
/// params.quality.min_demonstrations (at least 2) remain, and on invalid input.
/// `checkpoint`, if set, is called between the steps of the work (each demonstration's gates, each phase, each K
/// of the BIC sweep); whatever it throws stops learning there and propagates (the server's cancelled call).
SkillModel LearnSkill(const std::vector<Trajectory>& demonstrations, const SkillLearningParams& params = {},
                      const std::vector<std::string>& names = {}, const std::function<void()>& checkpoint = {});

/// The reason (empty if none) a demonstration fails the gates that need no other demonstration: too short,
/// tracking frozen, tracking jumps, cannot be segmented, a phase too short or too slow. Fills *segmentation.
std::string CheckDemonstration(const Trajectory& demonstration, const SkillLearningParams& params,
                               Segmentation* segmentation);

/// Rollout of one phase from `start` to `goal` sampled every dt seconds (temporal scaling: duration <= 0
/// keeps the demonstrated duration).
Trajectory GeneratePhase(const SkillModel& skill, Phase phase, const Eigen::Vector3d& start,
                         const Eigen::Vector3d& goal, double dt, double duration = 0.0);

/// The pick and place points of every operation, with the initial and final points of the whole task.
struct TaskPoints {
  Eigen::Vector3d initial = Eigen::Vector3d::Zero();
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> operations;  ///< (pick, place) in task order
  Eigen::Vector3d final_point = Eigen::Vector3d::Zero();
  /// Beyond the paper: when > 0, the gripper meets every pick and place from this far straight above it, m.
  /// The approach-pick rolls out to pick + (0, 0, c) and descends vertically; the arrive-place lifts
  /// vertically, rolls out to place + (0, 0, c) and descends (the insertion); the withdraw lifts vertically and
  /// rolls out from place + (0, 0, c). A human's diagonal swoop would drag a robot's fingers through the
  /// neighbouring objects and jam a peg on the hole's rim. 0: the paper's phases exactly.
  double approach_clearance_m = 0.0;
  /// Duration of each vertical move (minimum jerk), s.
  double vertical_move_s = 0.6;
  /// Paper Algorithm 2, line 12: every operation's approach-pick starts at P_initial ("the initial points and
  /// the final points are set the same for each peg-in-hole operation"). Between operations a transfer move
  /// takes the tool from P_final back to P_initial: a straight minimum-jerk move of `transfer_move_s`, appended
  /// to the previous operation's withdraw (its segment, so the task keeps three segments per operation).
  /// true: beyond the paper, operation i + 1 starts where operation i's withdraw ended (P_final), no transfer.
  bool chain_operations = false;
  double transfer_move_s = 2.5;
};

/// The start and goal of each phase of one operation, indexed by Phase (paper 2.5): approach-pick from
/// `from` to `pick`, arrive-place from `pick` to `place`, withdraw from `place` to `to`.
std::array<std::pair<Eigen::Vector3d, Eigen::Vector3d>, 3> PhaseLegs(const Eigen::Vector3d& from,
                                                                     const Eigen::Vector3d& pick,
                                                                     const Eigen::Vector3d& place,
                                                                     const Eigen::Vector3d& to);

enum class GripperAction { kClose, kOpen };

/// A gripper event of a task, by row: it happens at row `row` of the task's trajectory (its last sample of the
/// approach-pick, closing, or of the arrive-place, opening), whose time is `t` (the very double t(row)).
struct GripperEvent {
  double t;  ///< seconds from the task start: trajectory.t(row)
  GripperAction action;
  int operation;  ///< 1-based
  Eigen::Index row = -1;  ///< the row it happens at (GenerateTask sets it; -1: not known, go by `t`)
};

/// One phase of one operation inside the concatenated task trajectory.
struct TaskSegment {
  int operation;  ///< 1-based
  Phase phase;
  Eigen::Index first_row;
  Eigen::Index last_row;  ///< inclusive
};

/// A task's trajectory from the planner to the arm (issue 16): per row its time and position, and once planned
/// (planning::PlanTask) the tool yaw; its phases by rows, and its gripper events by row.
struct TaskTrajectory {
  Trajectory trajectory;
  /// The tool yaw (the SCARA's j1 + j2 + r, base frame, rad) of each row (ToolYawProfile), or empty: GenerateTask
  /// plans positions only.
  Eigen::VectorXd yaw;
  std::vector<TaskSegment> segments;
  std::vector<GripperEvent> gripper;
};

/// Paper 2.5: for operation i, approach-pick from the initial point to pick(i), arrive-place from pick(i)
/// to place(i), withdraw from place(i) to the final point (then the transfer back to the initial point unless
/// points.chain_operations, when operation i + 1 starts at the final point); concatenated in task order (the first sample of
/// each phase after the first is dropped, it repeats the previous phase's last), gripper closing at each
/// pick and opening at each place. Sampled every dt seconds, or at each phase's demonstrated step count
/// when dt <= 0 (the resolution of the GMR reference, as the paper's metrics use).
TaskTrajectory GenerateTask(const SkillModel& skill, const TaskPoints& points, double dt);

/// GenerateTask's set-up for one skill at one dt > 0: each phase's prepared rollout (PreparedRollout), which
/// depends on the model and the instants only. A caller that plans many tasks with one skill at one dt (the
/// server) prepares it once and passes it to every call. Throws LearningError unless dt > 0.
struct TaskRollouts {
  double dt = 0.0;
  std::array<std::shared_ptr<const PreparedRollout>, 3> phases;  ///< indexed by Phase
};
TaskRollouts PrepareTaskRollouts(const SkillModel& skill, double dt);

/// GenerateTask(skill, points, rollouts.dt) with rollouts prepared for this skill (PrepareTaskRollouts; the
/// same values, bit for bit). Throws LearningError as GenerateTask does, or if `rollouts` is incomplete or its
/// phases' durations differ from the skill's (the cheap part of "prepared for this skill"; the caller keeps the
/// rest of that promise).
TaskTrajectory GenerateTask(const SkillModel& skill, const TaskPoints& points, const TaskRollouts& rollouts);

/// The yaw the gripper must have at one operation's pick (aligned with the object's faces) and at its place
/// (the object aligned with the hole), base frame, rad. Square objects and holes: any quarter turn will do.
struct OperationYaw {
  double pick = 0.0;
  double place = 0.0;
};

/// The tool yaw (the SCARA's j1 + j2 + r, base frame, rad) at every row of `task` (beyond the paper, whose
/// gripper does not turn): from `initial_yaw` it turns to operation i's pick yaw during the approach-pick and
/// to its place yaw during the arrive-place, each by a minimum-jerk blend over the first `turn_fraction` of
/// the phase's duration (so the gripper is aligned before it closes in), and holds it through the withdraw.
/// Each target is the quarter-turn representative nearest the yaw before it, so the R axis turns at most 45
/// deg per phase. Throws LearningError unless `yaws` has one entry per operation of `task`, every value is
/// finite and turn_fraction is in (0, 1].
Eigen::VectorXd ToolYawProfile(const TaskTrajectory& task, const std::vector<OperationYaw>& yaws,
                               double initial_yaw = 0.0, double turn_fraction = 0.7);

}  // namespace skill::learning
