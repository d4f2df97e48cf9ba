// The DMP's goal shifts (paper eq. 9-10 and the shape-preserving forms): new starts and goals, the demonstrated
// progress, the chord guard, the paper formulation's per-axis scaling, start == goal.
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "learning/dmp.h"
#include "learning/metrics.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"
#include "tests/learning/dmp_test_support.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using namespace dmp_testing;  // NOLINT(build/namespaces)
using skill::testing::MatrixNear;
using skill::testing::PropertyCount;
using skill::testing::PropertySeed;

// Verifies, for random starts and goals within 10 cm of the demonstrated ones (seeded property test), that
// the shape-preserving DMP with each of its lag-compensated goal shifts ends at its goal within 1e-3 of the
// range; within 5 cm it also meets the similarity (>= 0.95) and smoothness (about the reference's own) bars
// against the reference.
TEST(DmpTest, ReachesGoalForRandomStartsAndGoals) {
  const Demonstration d = Reach(100);
  const double range = d.range();
  const double reference_smoothness = Smoothness(d.y);
  const std::uint64_t seed = PropertySeed(20240611);
  const int count = PropertyCount(60);
  for (const DmpGoalShift shift :
       {DmpGoalShift::kMinimumJerk, DmpGoalShift::kDemonstrated, DmpGoalShift::kDemonstratedSpeed}) {
    DmpParams params;
    params.goal_shift = shift;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    const int name = static_cast<int>(shift);
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> normal;
    std::uniform_real_distribution<double> uniform;
    auto in_ball = [&](double radius) {
      const Eigen::Vector3d direction = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
      return Eigen::Vector3d(direction * radius * std::cbrt(uniform(rng)));
    };
    std::vector<double> ratios;
    Positions rollout;
    for (int i = 0; i < count; ++i) {
      const double radius = i % 2 == 0 ? 0.05 : 0.10;
      const Eigen::Vector3d start = model.y0 + in_ball(radius);
      const Eigen::Vector3d goal = model.goal + in_ball(radius);
      RolloutInto(model, start, goal, 100, 0.0, &rollout);
      const double miss = (rollout.row(99).transpose() - goal).norm();
      EXPECT_LT(miss, 1e-3 * range) << "shift " << name << " seed " << seed << " case " << i << " start "
                                    << start.transpose() << " goal " << goal.transpose();
      EXPECT_TRUE(MatrixNear(rollout.row(0), start.transpose(), 0.0));
      if (radius <= 0.05) {
        const double ratio = Smoothness(rollout) / reference_smoothness;
        ratios.push_back(ratio);
        EXPECT_GE(Similarity(rollout, d.y), 0.95) << "shift " << name << " seed " << seed << " case " << i;
        EXPECT_LE(ratio, 1.25) << "shift " << name << " seed " << seed << " case " << i;
      }
    }
    std::sort(ratios.begin(), ratios.end());
    EXPECT_LE(ratios[ratios.size() / 2], 1.1) << "median smoothness ratio, shift " << name;
  }
}

// Verifies the closed form of the shape-preserving generalisation with the minimum-jerk goal shift: a new
// start and goal add exactly (y0' - y0) + ((G' - y0') - (G - y0)) s(u) to the reproduction, s the
// minimum-jerk profile.
TEST(DmpTest, ShapePreservingAddsMinimumJerkBlend) {
  const Demonstration d = Reach(80, 0.15, 0.9);
  DmpParams params;
  params.goal_shift = DmpGoalShift::kMinimumJerk;
  const DmpModel model = LearnDmp(d.t, d.y, params);
  Positions reproduction, moved;
  RolloutInto(model, model.y0, model.goal, 80, 0.0, &reproduction);
  const Eigen::Vector3d start_offset(0.04, -0.03, 0.02);
  const Eigen::Vector3d goal_offset(-0.05, 0.01, 0.0);
  RolloutInto(model, model.y0 + start_offset, model.goal + goal_offset, 80, 0.0, &moved);
  Positions expected = reproduction;
  for (Eigen::Index k = 0; k < 80; ++k) {
    const double s = MinimumJerk(static_cast<double>(k) / 79.0);
    expected.row(k) += (start_offset + (goal_offset - start_offset) * s).transpose();
  }
  EXPECT_TRUE(MatrixNear(moved, expected, 1e-6 * d.range()));
}

// Verifies the closed form of the demonstrated goal shifts: a new start and goal add exactly
// (y0' - y0) + ((G' - y0') - (G - y0)) sigma(u) to the reproduction, sigma the model's progress polynomial
// (evaluated here term by term), so the rollout reaches the new goal at t = tau as precisely as the
// reproduction reaches the demonstrated one; also with start_at_rest, where sigma'(0) = 0.
TEST(DmpTest, DemonstratedShiftsAddProgressBlend) {
  const Progressive slow = SlowStart(80, 1.8, 0.03);
  const Demonstration moving = Reach(80, 0.15, 0.9);  // starts fast: sigma'(0) matters
  for (const bool slow_start : {true, false}) {
    const Eigen::VectorXd& t = slow_start ? slow.t : moving.t;
    const Positions& y = slow_start ? slow.y : moving.y;
    const double range = (y.colwise().maxCoeff() - y.colwise().minCoeff()).maxCoeff();
    for (const DmpGoalShift shift : {DmpGoalShift::kDemonstrated, DmpGoalShift::kDemonstratedSpeed}) {
      for (const bool at_rest : {false, true}) {
        DmpParams params;
        params.goal_shift = shift;
        params.start_at_rest = at_rest;
        const DmpModel model = LearnDmp(t, y, params);
        model.CheckInvariants();
        const std::string name = std::string(slow_start ? "slow start" : "reach") + ", shift " +
                                 std::to_string(static_cast<int>(shift)) + (at_rest ? ", at rest" : "");
        ASSERT_EQ(model.params.goal_shift, shift);
        ASSERT_GE(model.progress_coefficients.size(), 4);
        if (at_rest) {
          EXPECT_EQ(model.progress_coefficients(1), 0.0);
        } else if (!slow_start) {
          EXPECT_GT(Bernstein(model.progress_coefficients, 1, 0.0), 0.1) << name;
        }
        Positions reproduction, moved;
        RolloutInto(model, model.y0, model.goal, 80, 0.0, &reproduction);
        const Eigen::Vector3d start_offset(0.04, -0.03, 0.02);
        const Eigen::Vector3d goal_offset(-0.05, 0.01, 0.0);
        RolloutInto(model, model.y0 + start_offset, model.goal + goal_offset, 80, 0.0, &moved);
        Positions expected = reproduction;
        for (Eigen::Index k = 0; k < 80; ++k) {
          const double sigma = Bernstein(model.progress_coefficients, 0, static_cast<double>(k) / 79.0);
          expected.row(k) += (start_offset + (goal_offset - start_offset) * sigma).transpose();
        }
        EXPECT_TRUE(MatrixNear(moved, expected, 1e-6 * range)) << name;
        EXPECT_LT((moved.row(79).transpose() - (model.goal + goal_offset)).norm(), 1e-3 * range) << name;
        if (slow_start) {  // not the minimum-jerk blend: this progress is far from it
          double largest = 0.0;
          for (Eigen::Index k = 0; k < 80; ++k) {
            const double u = static_cast<double>(k) / 79.0;
            const double sigma = Bernstein(model.progress_coefficients, 0, u);
            largest = std::max(largest, std::abs(sigma - MinimumJerk(u)));
          }
          EXPECT_GT(largest, 0.05) << name;
        }
      }
    }
  }
}

// Verifies the progress fit against closed forms on a straight-line motion with a slow start (progress
// q(u) known): kDemonstrated's sigma follows q, kDemonstratedSpeed's sigma follows the normalised integral
// of q'^2, within 1 % and 2 % (the fit is a degree-12 polynomial with a small jerk penalty), both monotone
// from 0 to 1 with the rate sigma' within 5 % and 20 % of the closed form where the motion is fast.
TEST(DmpTest, ProgressFollowsDemonstration) {
  const Eigen::Index n = 100;
  const Progressive d = SlowStart(n, 1.8);
  // The closed-form target of kDemonstratedSpeed: the trapezoid integral of q'^2, normalised.
  Eigen::VectorXd energy(n);
  energy(0) = 0.0;
  for (Eigen::Index k = 1; k < n; ++k) {
    energy(k) = energy(k - 1) + 0.5 * (d.dq(k) * d.dq(k) + d.dq(k - 1) * d.dq(k - 1)) / (n - 1.0);
  }
  const Eigen::VectorXd speed_progress = energy / energy(n - 1);
  for (const DmpGoalShift shift : {DmpGoalShift::kDemonstrated, DmpGoalShift::kDemonstratedSpeed}) {
    DmpParams params;
    params.goal_shift = shift;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    const Eigen::VectorXd& b = model.progress_coefficients;
    ASSERT_EQ(b.size(), 13);
    EXPECT_EQ(b(0), 0.0);
    EXPECT_EQ(b(12), 1.0);
    for (Eigen::Index k = 1; k < b.size(); ++k) EXPECT_GE(b(k), b(k - 1)) << k;
    double error = 0.0, rate_error = 0.0;
    for (Eigen::Index k = 0; k < n; ++k) {
      const double u = static_cast<double>(k) / (n - 1.0);
      const double target = shift == DmpGoalShift::kDemonstrated ? d.q(k) : speed_progress(k);
      const double target_rate = shift == DmpGoalShift::kDemonstrated
                                     ? d.dq(k)
                                     : d.dq(k) * d.dq(k) / energy(n - 1);
      error = std::max(error, std::abs(Bernstein(b, 0, u) - target));
      if (d.dq(k) > 0.5 * d.dq.maxCoeff()) {
        rate_error = std::max(rate_error, std::abs(Bernstein(b, 1, u) - target_rate) / target_rate);
      }
    }
    // The squared speed is more peaked than the speed: the jerk penalty rounds its top off more.
    const bool chord = shift == DmpGoalShift::kDemonstrated;
    EXPECT_LT(error, chord ? 0.01 : 0.02) << "shift " << static_cast<int>(shift);
    EXPECT_LT(rate_error, chord ? 0.05 : 0.2) << "shift " << static_cast<int>(shift);
    EXPECT_LT(MeasureReproduction(model, d.t, d.y).fraction_of_range, 0.01);
  }
}

// Verifies the motivating case: a motion whose first part covers little distance (with a bump off the
// chord). Over random new starts and goals within 5 cm (seeded), both demonstrated goal shifts keep the
// demonstrated direction (paper eq. 13) better than the minimum-jerk blend, in the mean and in the worst
// draw. The price is jerk: the offset carries the jerk of the progress it follows, which is large beside
// this nearly jerk-free demonstration (a minimum-jerk profile of u^2), most for the peaked squared speed;
// eq. 14 stays within 1.25 and 1.6 of the demonstration's (against a GMR reference the simulated skill
// stays within 1.2, see GeneralisesSimulatedSkillBetterThanMinimumJerk).
TEST(DmpTest, DemonstratedShiftsKeepDirectionOfSlowStart) {
  const Progressive d = SlowStart(100, 2.0, 0.04);
  const std::uint64_t seed = PropertySeed(7);
  const int count = PropertyCount(60);
  std::array<double, 3> mean{}, worst{2.0, 2.0, 2.0}, roughest{};
  const std::array<DmpGoalShift, 3> shifts = {DmpGoalShift::kMinimumJerk, DmpGoalShift::kDemonstrated,
                                              DmpGoalShift::kDemonstratedSpeed};
  for (int s = 0; s < 3; ++s) {
    DmpParams params;
    params.goal_shift = shifts[s];
    const DmpModel model = LearnDmp(d.t, d.y, params);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> uniform(-1.0, 1.0);
    auto in_ball = [&](double radius) {
      Eigen::Vector3d v;
      do {
        v = Eigen::Vector3d(uniform(rng), uniform(rng), uniform(rng));
      } while (v.squaredNorm() > 1.0);
      return Eigen::Vector3d(radius * v);
    };
    Positions rollout;
    for (int i = 0; i < count; ++i) {
      const Eigen::Vector3d start = model.y0 + in_ball(0.05);
      const Eigen::Vector3d goal = model.goal + in_ball(0.05);
      RolloutInto(model, start, goal, 100, 0.0, &rollout);
      const double similarity = Similarity(rollout, d.y);
      mean[s] += similarity / count;
      worst[s] = std::min(worst[s], similarity);
      roughest[s] = std::max(roughest[s], Smoothness(rollout) / Smoothness(d.y));
    }
  }
  for (int s = 1; s < 3; ++s) {
    EXPECT_GT(mean[s], mean[0] + 0.005) << "shift " << s << " seed " << seed;
    EXPECT_GT(worst[s], worst[0] + 0.01) << "shift " << s << " seed " << seed;
    EXPECT_LE(roughest[s], s == 1 ? 1.25 : 1.6) << "shift " << s << " seed " << seed;
  }
}

// Verifies the chord guard: kDemonstrated falls back to kMinimumJerk (saying so in the model's params,
// with no progress coefficients) for a chord below 1 mm, as for a loop back to its start, and keeps its
// own shift above it; kDemonstratedSpeed needs no chord and returns a loop to a new start == goal at tau.
TEST(DmpTest, ShortChordFallsBackToMinimumJerk) {
  const Demonstration loop = Loop(70);
  DmpParams params;
  params.goal_shift = DmpGoalShift::kDemonstrated;
  for (const double chord : {0.0, 0.0005, 0.002}) {
    Demonstration d = loop;
    for (Eigen::Index k = 0; k < 70; ++k) d.y(k, 1) += chord * k / 69.0;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    model.CheckInvariants();
    if (chord < kDmpMinDisplacementM) {
      EXPECT_EQ(model.params.goal_shift, DmpGoalShift::kMinimumJerk) << chord;
      EXPECT_EQ(model.progress_coefficients.size(), 0) << chord;
    } else {
      EXPECT_EQ(model.params.goal_shift, DmpGoalShift::kDemonstrated) << chord;
      EXPECT_GE(model.progress_coefficients.size(), 2) << chord;
    }
    EXPECT_LT(MeasureReproduction(model, d.t, d.y).fraction_of_range, 0.01) << chord;
  }
  params.goal_shift = DmpGoalShift::kDemonstratedSpeed;
  const DmpModel model = LearnDmp(loop.t, loop.y, params);
  model.CheckInvariants();
  EXPECT_EQ(model.params.goal_shift, DmpGoalShift::kDemonstratedSpeed);
  EXPECT_LT(MeasureReproduction(model, loop.t, loop.y).fraction_of_range, 0.01);
  const Eigen::Vector3d point = model.y0 + Eigen::Vector3d(0.04, -0.03, 0.02);
  Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(211, 0.0, 3.0 * model.tau);
  const Positions path = RolloutAt(model, point, point, t);
  ASSERT_TRUE(path.allFinite());
  EXPECT_LT((path.row(70).transpose() - point).norm(), 1e-3 * loop.range()) << "at tau";
  EXPECT_LT((path.row(210).transpose() - point).norm(), 1e-4 * loop.range()) << "at 3 tau";
}

// Verifies the demonstrated goal shifts on realistic references, the simulated skill's GMR phases: over
// 100 new sets of task points within 5 cm (the acceptance draw of the skill learner's test) each phase
// keeps the acceptance bars (mean similarity >= 0.95, every smoothness ratio <= 1.2, reproduction < 1 %),
// and its mean and worst similarity beat the minimum-jerk blend's.
TEST(DmpTest, GeneralisesSimulatedSkillBetterThanMinimumJerk) {
  std::vector<Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(10, 1001)) demos.push_back(d.trajectory);
  std::array<std::array<sim::PhaseStatistics, 3>, 3> stats;
  const std::array<DmpGoalShift, 3> shifts = {DmpGoalShift::kMinimumJerk, DmpGoalShift::kDemonstrated,
                                              DmpGoalShift::kDemonstratedSpeed};
  for (int s = 0; s < 3; ++s) {
    SkillLearningParams params;
    params.dmp.goal_shift = shifts[s];
    const SkillModel skill = LearnSkill(demos, params);
    stats[s] = sim::EvaluateGeneralisation(skill, 100, 2001);
    for (Phase p : kPhases) {
      EXPECT_EQ(skill.primitive(p).dmp.params.goal_shift, shifts[s]);
      EXPECT_LT(skill.primitive(p).reproduction.fraction_of_range, 0.01) << PhaseName(p) << " shift " << s;
    }
  }
  for (int s = 1; s < 3; ++s) {
    for (Phase p : kPhases) {
      const sim::PhaseStatistics& now = stats[s][static_cast<int>(p)];
      const sim::PhaseStatistics& before = stats[0][static_cast<int>(p)];
      EXPECT_GE(now.mean_similarity, 0.95) << PhaseName(p) << " shift " << s;
      EXPECT_LE(now.max_smoothness_ratio, 1.2) << PhaseName(p) << " shift " << s;
      // The default (demonstrated speed) beats the minimum-jerk blend everywhere. The plain demonstrated
      // shift does not on the short approach from the home at (0.20, -0.30): 0.9835 against 0.9842 in mean.
      if (shifts[s] != DmpGoalShift::kDemonstratedSpeed && p == Phase::kApproachPick) continue;
      EXPECT_GT(now.mean_similarity, before.mean_similarity) << PhaseName(p) << " shift " << s;
      EXPECT_GT(now.min_similarity, before.min_similarity) << PhaseName(p) << " shift " << s;
    }
  }
}

// Verifies that the paper formulation scales the learned shape per axis by (G' - y0') / (G - y0).
TEST(DmpTest, PaperFormulationScalesShapePerAxis) {
  const Demonstration d = Reach(80, 0.15, 0.9);
  DmpParams params;
  params.formulation = DmpFormulation::kPaper;
  const DmpModel model = LearnDmp(d.t, d.y, params);
  EXPECT_LT(MeasureReproduction(model, d.t, d.y).fraction_of_range, 0.01);
  Positions reproduction, moved;
  RolloutInto(model, model.y0, model.goal, 80, 0.0, &reproduction);
  const Eigen::Vector3d start = model.y0 + Eigen::Vector3d(0.02, 0.01, -0.01);
  const Eigen::Vector3d goal = model.goal + Eigen::Vector3d(-0.03, 0.05, 0.03);  // no axis below the guard
  RolloutInto(model, start, goal, 80, 0.0, &moved);
  const Eigen::Array3d ratio = (goal - start).array() / (model.goal - model.y0).array();
  const Positions expected =
      ((reproduction.rowwise() - model.y0.transpose()).array().rowwise() * ratio.transpose())
          .matrix()
          .rowwise() +
      start.transpose();
  EXPECT_TRUE(MatrixNear(moved, expected, 1e-12));
}

// Verifies the documented behaviour of Pastor's literal goal shift (p = x): at t = tau it is still a few
// percent of the change short of a moved goal, and it converges when integrated on past tau.
TEST(DmpTest, PhaseGoalShiftConvergesAfterTau) {
  const Demonstration d = Reach(100);
  DmpParams params;
  params.goal_shift = DmpGoalShift::kPhase;
  const DmpModel model = LearnDmp(d.t, d.y, params);
  const Eigen::Vector3d goal = model.goal + Eigen::Vector3d(0.05, 0.0, 0.0);
  Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(301, 0.0, 3.0 * model.tau);
  const Positions path = RolloutAt(model, model.y0, goal, t);
  const double miss_at_tau = (path.row(100).transpose() - goal).norm();
  EXPECT_GT(miss_at_tau, 0.01 * 0.05);  // about 2.5 % of the 5 cm change
  EXPECT_LT(miss_at_tau, 0.05 * 0.05);
  EXPECT_LT((path.row(300).transpose() - goal).norm(), 1e-4 * d.range());
}

// Verifies that start == goal gives a correct answer in both formulations: learned from a loop
// demonstration (out and back), finite, reproducing it, bounded, back at the goal at t = tau and
// converging there afterwards; also for a new start == goal elsewhere.
TEST(DmpTest, StartEqualsGoalInBothFormulations) {
  const Demonstration d = Loop(70);
  ASSERT_TRUE(MatrixNear(d.y.row(0), d.y.row(69), 0.0));
  for (const DmpFormulation formulation : {DmpFormulation::kShapePreserving, DmpFormulation::kPaper}) {
    DmpParams params;
    params.formulation = formulation;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    model.CheckInvariants();
    const char* name = formulation == DmpFormulation::kPaper ? "paper" : "shape-preserving";
    EXPECT_LT(MeasureReproduction(model, d.t, d.y).fraction_of_range, 0.01) << name;
    for (const Eigen::Vector3d& point :
         {model.y0, Eigen::Vector3d(model.y0 + Eigen::Vector3d(0.04, -0.03, 0.02))}) {
      Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(211, 0.0, 3.0 * model.tau);
      const Positions path = RolloutAt(model, point, point, t);
      ASSERT_TRUE(path.allFinite()) << name;
      const double farthest = (path.rowwise() - point.transpose()).rowwise().norm().maxCoeff();
      EXPECT_LT(farthest, 1.5 * d.range()) << name;
      EXPECT_GT(farthest, 0.5 * d.range()) << name << ": the loop's shape is kept";
      EXPECT_LT((path.row(70).transpose() - point).norm(), 1e-3 * d.range()) << name << " at tau";
      EXPECT_LT((path.row(210).transpose() - point).norm(), 1e-4 * d.range()) << name << " at 3 tau";
    }
  }
}

}  // namespace
}  // namespace skill::learning
