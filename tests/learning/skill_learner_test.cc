#include "learning/skill_learner.h"

#include <cmath>
#include <functional>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "learning/evaluation.h"
#include "learning/metrics.h"
#include "codec/skill_codec.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

std::vector<Trajectory> Demos(int count, std::uint64_t seed) {
  std::vector<Trajectory> out;
  for (const auto& d : sim::SimulateDemonstrations(count, seed)) out.push_back(d.trajectory);
  return out;
}

const SkillModel& Learned() {
  static const SkillModel skill = LearnSkill(Demos(10, 1001));
  return skill;
}

// Verifies the acceptance figure on DMP reproduction: with the basis count chosen from the data, each
// phase's DMP reproduces its GMR reference within 1% of the motion's range (the paper's fixed 10 is
// learned too and reported, not required).
TEST(SkillLearnerTest, ReproducesGmrWithinOnePercent) {
  for (std::uint64_t seed : {1001u, 7u, 99u}) {
    const SkillModel skill = seed == 1001u ? Learned() : LearnSkill(Demos(10, seed));
    for (Phase p : kPhases) {
      const Primitive& pr = skill.primitive(p);
      EXPECT_LT(pr.reproduction.fraction_of_range, 0.01) << PhaseName(p) << " seed " << seed;
      EXPECT_GT(pr.reproduction_fixed.fraction_of_range, 0.0);
      EXPECT_GE(pr.selection.k, 1);
      EXPECT_LE(pr.selection.k, 10);
      EXPECT_EQ(pr.gmr.mean.rows(), 100);
    }
  }
}

// Verifies the acceptance figure on generalisation: over 100 new initial, pick, place and final points
// within 5 cm of the demonstrated ones, each phase's mean similarity (eq. 13) to its GMR reference is at
// least 0.95 and its smoothness (eq. 14) at most 1.2 times the reference's own, in every draw.
TEST(SkillLearnerTest, GeneralisesSimilarAndSmooth) {
  const auto stats = sim::EvaluateGeneralisation(Learned(), skill::testing::PropertyCount(100),
                                                 skill::testing::PropertySeed(2001));
  for (Phase p : kPhases) {
    const sim::PhaseStatistics& s = stats[static_cast<int>(p)];
    EXPECT_GE(s.mean_similarity, 0.95) << PhaseName(p);
    EXPECT_LE(s.max_smoothness_ratio, 1.2) << PhaseName(p);
    // The DMP keeps the demonstrated shape better than the straight quintic.
    EXPECT_GT(s.mean_similarity, s.mean_quintic_similarity) << PhaseName(p);
  }
}

// Verifies that a rollout to the demonstrated start and goal reproduces the reference, and that every
// phase starts where it is asked to and ends at its goal.
TEST(SkillLearnerTest, PhasesReachTheirPoints) {
  const Eigen::Vector3d a(0.16, -0.29, 0.14), b(0.31, -0.12, 0.03), c(0.27, 0.16, 0.06), d(0.14, 0.31, 0.16);
  for (Phase p : kPhases) {
    const Eigen::Vector3d& from = p == Phase::kApproachPick ? a : p == Phase::kArrivePlace ? b : c;
    const Eigen::Vector3d& to = p == Phase::kApproachPick ? b : p == Phase::kArrivePlace ? c : d;
    const Trajectory tr = GeneratePhase(Learned(), p, from, to, 0.01);
    EXPECT_TRUE(MatrixNear(tr.x.row(0).transpose(), from, 1e-12)) << PhaseName(p);
    EXPECT_LT((tr.x.bottomRows(1).transpose() - to).norm(), 1e-3) << PhaseName(p);
    EXPECT_NEAR(tr.t(tr.size() - 1), Learned().primitive(p).dmp.tau, 0.01);
  }
}

// Verifies the tool yaw: aligned with each object by the end of its approach (the nearest quarter-turn
// representative), with the hole by the end of the transport, held through the withdraw, smooth throughout.
TEST(SkillLearnerTest, ToolYawTurnsToEachPickAndPlaceAndHolds) {
  TaskPoints pts;
  pts.initial = Eigen::Vector3d(0.15, -0.3, 0.15);
  pts.final_point = Eigen::Vector3d(0.15, 0.3, 0.15);
  pts.operations.emplace_back(Eigen::Vector3d(0.30, -0.14, 0.05), Eigen::Vector3d(0.25, 0.0, 0.055));
  pts.operations.emplace_back(Eigen::Vector3d(0.32, -0.10, 0.05), Eigen::Vector3d(0.25, 0.08, 0.055));
  const TaskTrajectory task = GenerateTask(Learned(), pts, 0.02);
  constexpr double kDeg = core::kPi / 180.0;
  // Operation 2's pick yaw 80 deg is the same square as -10 deg: the gripper turns the short way.
  const std::vector<OperationYaw> yaws = {{10 * kDeg, 2 * kDeg}, {80 * kDeg, -3 * kDeg}};
  const Eigen::VectorXd yaw = ToolYawProfile(task, yaws);
  ASSERT_EQ(yaw.size(), task.trajectory.size());
  EXPECT_NEAR(yaw(0), 0.0, 1e-12);
  const double expected_ends[6] = {10 * kDeg, 2 * kDeg, 2 * kDeg, -10 * kDeg, -3 * kDeg, -3 * kDeg};
  for (std::size_t k = 0; k < task.segments.size(); ++k) {
    EXPECT_NEAR(yaw(task.segments[k].last_row), expected_ends[k], 1e-12) << "segment " << k;
  }
  // Aligned well before the gripper closes in: the last 30% of each phase holds the target.
  const TaskSegment& approach = task.segments[0];
  const double t0 = task.trajectory.t(approach.first_row), t1 = task.trajectory.t(approach.last_row);
  for (Eigen::Index row = approach.first_row; row <= approach.last_row; ++row) {
    if (task.trajectory.t(row) >= t0 + 0.7 * (t1 - t0)) {
      EXPECT_NEAR(yaw(row), 10 * kDeg, 1e-12);
    }
  }
  // Smooth: no step larger than a minimum-jerk turn of 45 deg over the shortest phase allows.
  for (Eigen::Index i = 1; i < yaw.size(); ++i) EXPECT_LT(std::abs(yaw(i) - yaw(i - 1)), 2.0 * kDeg) << i;
  EXPECT_THROW(ToolYawProfile(task, {{0.0, 0.0}}), LearningError);
  EXPECT_THROW(ToolYawProfile(task, {{0.0, 0.0}, {std::nan(""), 0.0}}), LearningError);
}

// Verifies the task generator: phases in task order, continuous where they meet, gripper closing at
// each pick point and opening at each place point, times increasing.
TEST(SkillLearnerTest, GeneratesWholeTask) {
  TaskPoints pts;
  pts.initial = Eigen::Vector3d(0.15, -0.3, 0.15);
  pts.final_point = Eigen::Vector3d(0.15, 0.3, 0.15);
  for (int i = 0; i < 4; ++i) {
    pts.operations.emplace_back(Eigen::Vector3d(0.30 + 0.01 * i, -0.14 + 0.03 * i, 0.03),
                                Eigen::Vector3d(0.28 - 0.01 * i, 0.15 + 0.01 * i, 0.05));
  }
  for (double dt : {0.02, 0.0}) {
    const TaskTrajectory task = GenerateTask(Learned(), pts, dt);
    ASSERT_EQ(task.segments.size(), 12u);
    ASSERT_EQ(task.gripper.size(), 8u);
    ValidateTrajectory(task.trajectory, 2, "task");
    for (std::size_t k = 0; k < task.segments.size(); ++k) {
      const TaskSegment& s = task.segments[k];
      EXPECT_EQ(s.operation, static_cast<int>(k / 3) + 1);
      EXPECT_EQ(s.phase, kPhases[k % 3]);
      if (k > 0) {
        EXPECT_EQ(s.first_row, task.segments[k - 1].last_row);
      }
    }
    for (int i = 0; i < 4; ++i) {
      const TaskSegment& approach = task.segments[3 * i];
      const TaskSegment& transport = task.segments[3 * i + 1];
      EXPECT_LT((task.trajectory.x.row(approach.last_row).transpose() - pts.operations[i].first).norm(), 1e-3);
      EXPECT_LT((task.trajectory.x.row(transport.last_row).transpose() - pts.operations[i].second).norm(), 1e-3);
      EXPECT_EQ(task.gripper[2 * i].action, GripperAction::kClose);
      EXPECT_NEAR(task.gripper[2 * i].t, task.trajectory.t(approach.last_row), 1e-9);
      EXPECT_EQ(task.gripper[2 * i + 1].action, GripperAction::kOpen);
      EXPECT_NEAR(task.gripper[2 * i + 1].t, task.trajectory.t(transport.last_row), 1e-9);
      // By row (issue 16): the phase's last row, whose time is the event's to the last bit.
      EXPECT_EQ(task.gripper[2 * i].row, approach.last_row);
      EXPECT_EQ(task.gripper[2 * i + 1].row, transport.last_row);
      EXPECT_EQ(task.trajectory.t(approach.last_row), task.gripper[2 * i].t);
      EXPECT_EQ(task.trajectory.t(transport.last_row), task.gripper[2 * i + 1].t);
    }
    EXPECT_EQ(task.yaw.size(), 0) << "GenerateTask plans positions only";
    // No jump anywhere: consecutive samples are closer than the fastest hand moves in one step.
    const double step = dt > 0 ? dt : 0.05;
    for (Eigen::Index i = 1; i < task.trajectory.size(); ++i) {
      EXPECT_LT((task.trajectory.x.row(i) - task.trajectory.x.row(i - 1)).norm(), 1.5 * step) << "row " << i;
    }
  }
}

// Verifies the assembly written straight into the task's rows: each phase's rollout rows are the phase's own
// rollout (GeneratePhase) bit for bit, the vertical moves meet every pick and place exactly, and a task planned
// with rollouts prepared once equals the one GenerateTask prepares itself, bit for bit; rollouts of another dt
// are refused.
TEST(SkillLearnerTest, PreparedRolloutsGiveTheSameTask) {
  TaskPoints pts;
  pts.initial = Eigen::Vector3d(0.25, -0.25, 0.15);
  pts.final_point = Eigen::Vector3d(0.25, 0.25, 0.15);
  pts.operations.emplace_back(Eigen::Vector3d(0.30, -0.14, 0.03), Eigen::Vector3d(0.28, 0.15, 0.05));
  pts.operations.emplace_back(Eigen::Vector3d(0.33, -0.09, 0.03), Eigen::Vector3d(0.26, 0.17, 0.05));
  pts.approach_clearance_m = 0.06;
  const double dt = 0.02;
  const TaskRollouts prepared = PrepareTaskRollouts(Learned(), dt);
  const TaskTrajectory task = GenerateTask(Learned(), pts, dt);
  const TaskTrajectory again = GenerateTask(Learned(), pts, prepared);
  EXPECT_EQ(task.trajectory.t, again.trajectory.t);
  EXPECT_EQ(task.trajectory.x, again.trajectory.x);
  ASSERT_EQ(task.segments.size(), 6u);
  // The first approach-pick: the rollout to above the pick, then the descent onto it.
  const Eigen::Vector3d up(0.0, 0.0, pts.approach_clearance_m);
  const Trajectory approach = GeneratePhase(Learned(), Phase::kApproachPick, pts.initial, pts.operations[0].first + up, dt);
  EXPECT_EQ(Positions(task.trajectory.x.topRows(approach.size())), approach.x);
  EXPECT_EQ(Eigen::VectorXd(task.trajectory.t.head(approach.size())), approach.t);
  for (std::size_t k = 0; k < task.segments.size(); ++k) {
    const TaskSegment& s = task.segments[k];
    const auto& [pick, place] = pts.operations[k / 3];
    if (s.phase == Phase::kApproachPick) {
      EXPECT_EQ(task.trajectory.x.row(s.last_row).transpose(), pick);
    }
    if (s.phase == Phase::kArrivePlace) {
      EXPECT_EQ(task.trajectory.x.row(s.first_row).transpose(), pick);
      EXPECT_EQ(task.trajectory.x.row(s.last_row).transpose(), place);
    }
    if (s.phase == Phase::kWithdraw) {
      EXPECT_EQ(task.trajectory.x.row(s.first_row).transpose(), place);
    }
  }
  EXPECT_THROW(GenerateTask(Learned(), pts, TaskRollouts{}), LearningError);
  TaskRollouts other = PrepareTaskRollouts(Learned(), 0.01);
  other.dt = dt;
  EXPECT_THROW(GenerateTask(Learned(), pts, other), LearningError);
  EXPECT_THROW(PrepareTaskRollouts(Learned(), 0.0), LearningError);
}

// Verifies that learning is deterministic: the same demonstrations give the same skill, bit for bit.
TEST(SkillLearnerTest, Deterministic) {
  const SkillModel again = LearnSkill(Demos(10, 1001));
  for (Phase p : kPhases) {
    EXPECT_EQ(again.primitive(p).gmr.mean, Learned().primitive(p).gmr.mean);
    EXPECT_EQ(again.primitive(p).dmp.weights, Learned().primitive(p).dmp.weights);
    EXPECT_EQ(again.primitive(p).selection.bic, Learned().primitive(p).selection.bic);
  }
}

// Verifies (issue 19) that learning calls its checkpoint between steps (each demonstration, each phase, each K of
// the BIC sweep and each EM iteration: at least 10 + 3 + 3 * 10 calls for 10 demonstrations) and that what the checkpoint throws stops
// the work there and reaches the caller, and that with a checkpoint that never throws the skill is the same.
TEST(SkillLearnerTest, CheckpointStopsLearning) {
  struct Stop {};
  int calls = 0;
  const SkillModel same = LearnSkill(Demos(10, 1001), {}, {}, [&] { ++calls; });
  EXPECT_GE(calls, 10 + 3 + 3 * 10);
  EXPECT_EQ(same.primitive(Phase::kApproachPick).dmp.weights, Learned().primitive(Phase::kApproachPick).dmp.weights);
  for (const int stop_at : {1, 12, calls}) {
    int seen = 0;
    EXPECT_THROW(LearnSkill(Demos(10, 1001), {}, {},
                            [&] {
                              if (++seen == stop_at) throw Stop{};
                            }),
                 Stop);
    EXPECT_EQ(seen, stop_at) << "learning went on after its checkpoint threw";
  }
}

// Verifies that the skill message round-trips: decoded from its JSON, it generates identical
// trajectories, and a damaged message is refused naming the field.
TEST(SkillLearnerTest, CodecRoundTrip) {
  const v1::Skill message = codec::EncodeSkill(Learned(), "peg", {});
  v1::Skill parsed;
  codec::ParseJson(codec::ToJson(message), &parsed, "test");
  const SkillModel decoded = codec::DecodeSkill(parsed);
  const Eigen::Vector3d s(0.31, -0.12, 0.04), g(0.27, 0.17, 0.05);
  for (Phase p : kPhases) {
    const Trajectory a = GeneratePhase(Learned(), p, s, g, 0.01), b = GeneratePhase(decoded, p, s, g, 0.01);
    EXPECT_EQ(a.x, b.x) << PhaseName(p);
    EXPECT_EQ(decoded.primitive(p).selection.k, Learned().primitive(p).selection.k);
  }
  v1::Skill broken = message;
  broken.mutable_primitives(1)->mutable_dmp()->mutable_weights()->mutable_data()->RemoveLast();
  try {
    codec::DecodeSkill(broken);
    FAIL() << "no throw";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("primitives[1].dmp.weights"), std::string::npos) << e.what();
  }
  v1::Skill two = message;
  two.mutable_primitives()->RemoveLast();
  EXPECT_THROW(codec::DecodeSkill(two), LearningError);
  v1::Skill junk;
  EXPECT_THROW(codec::ParseJson("{\"name\": 3, \"bogus\": 1}", &junk, "x.json"), LearningError);
}

// Verifies issue 15's segmentation parameters in the message (stored and remote learning): each round-trips; a
// message without them (stored, or sent, before they existed) decodes to the defaults, and 0 is kept where it
// means something (windows in samples, the paper's pause rule); a negative or non-finite value is refused naming
// the field.
TEST(SkillLearnerTest, SegmentationParametersOfIssue15RoundTripAndDefaultWhenUnset) {
  SkillLearningParams p;
  p.segmentation.window_rate_hz = 30.0;
  p.segmentation.max_pause_depth = 0.0;
  p.segmentation.max_pause_travel = 0.2;
  p.segmentation.fit_boundaries = false;
  p.segmentation.max_fit_shift_s = 0.25;
  v1::LearningParameters m = codec::EncodeLearningParameters(p);
  v1::LearningParameters parsed;
  codec::ParseJson(codec::ToJson(m), &parsed, "test");
  SkillLearningParams back = codec::DecodeLearningParameters(parsed);
  EXPECT_EQ(back.segmentation.window_rate_hz, 30.0);
  EXPECT_EQ(back.segmentation.max_pause_depth, 0.0);
  EXPECT_EQ(back.segmentation.max_pause_travel, 0.2);
  EXPECT_FALSE(back.segmentation.fit_boundaries);
  EXPECT_EQ(back.segmentation.max_fit_shift_s, 0.25);
  // Unset: the defaults.
  const SegmentationParams defaults;
  v1::LearningParameters none = m;
  none.clear_window_rate_hz();
  none.clear_max_pause_depth();
  none.clear_max_pause_travel();
  none.clear_fit_boundaries();
  none.clear_max_fit_shift_s();
  back = codec::DecodeLearningParameters(none);
  EXPECT_EQ(back.segmentation.window_rate_hz, defaults.window_rate_hz);
  EXPECT_EQ(back.segmentation.max_pause_depth, defaults.max_pause_depth);
  EXPECT_EQ(back.segmentation.max_pause_travel, defaults.max_pause_travel);
  EXPECT_EQ(back.segmentation.fit_boundaries, defaults.fit_boundaries);
  EXPECT_EQ(back.segmentation.max_fit_shift_s, defaults.max_fit_shift_s);
  // A JSON export of the defaults names them (an operator reads what learning ran with).
  const std::string json = codec::ToJson(codec::EncodeLearningParameters(SkillLearningParams{}));
  for (const char* name : {"window_rate_hz", "max_pause_depth", "max_pause_travel", "fit_boundaries", "max_fit_shift_s"}) {
    EXPECT_NE(json.find(name), std::string::npos) << name << " in " << json;
  }
  // Out of range.
  for (const auto& [set, field] : std::vector<std::pair<std::function<void(v1::LearningParameters*)>, std::string>>{
           {[](v1::LearningParameters* q) { q->set_window_rate_hz(-1.0); }, "window_rate_hz"},
           {[](v1::LearningParameters* q) { q->set_max_pause_depth(1.5); }, "max_pause_depth"},
           {[](v1::LearningParameters* q) { q->set_max_pause_travel(std::nan("")); }, "max_pause_travel"},
           {[](v1::LearningParameters* q) { q->set_max_fit_shift_s(-0.1); }, "max_fit_shift_s"}}) {
    v1::LearningParameters bad = m;
    set(&bad);
    try {
      codec::DecodeLearningParameters(bad);
      ADD_FAILURE() << field << " not refused";
    } catch (const LearningError& e) {
      EXPECT_NE(std::string(e.what()).find("parameters." + field), std::string::npos) << e.what();
    }
  }
}

// Verifies the refusals: fewer than two demonstrations is an error; a demonstration that cannot be used is
// left out, named with its reason, and learning goes on with the others.
TEST(SkillLearnerTest, RefusesBadInput) {
  EXPECT_THROW(LearnSkill(Demos(1, 3)), LearningError);
  std::vector<Trajectory> demos = Demos(3, 3);
  Trajectory still;
  still.t = Eigen::VectorXd::LinSpaced(50, 0.0, 49.0 / 15.0);
  still.x = Positions::Constant(50, 3, 0.2);
  demos.push_back(still);
  const SkillModel skill = LearnSkill(demos, {}, {"a.csv", "b.csv", "c.csv", "still.csv"});
  ASSERT_EQ(skill.verdicts.size(), 4u);
  EXPECT_EQ(skill.verdicts[3].name, "still.csv");
  EXPECT_FALSE(skill.verdicts[3].used);
  EXPECT_FALSE(skill.verdicts[3].reason.empty());
  EXPECT_EQ(skill.used, (std::vector<std::size_t>{0, 1, 2}));
}

}  // namespace
}  // namespace skill::learning
