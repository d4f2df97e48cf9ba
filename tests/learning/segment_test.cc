#include "learning/segment.h"

#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "learning/operations.h"
#include "sim/demonstrator.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

std::array<Eigen::Index, 4> Boundaries(const Segmentation& s) {
  return {s.phases[0].end_index, s.phases[1].start_index, s.phases[1].end_index, s.phases[2].start_index};
}

sim::DemonstratorParams Quiet() {
  sim::DemonstratorParams p;
  p.tracker_noise_std_m = 0.0;
  p.glitch_probability = 0.0;
  p.quiver_std_m = 0.0;
  return p;
}

// Verifies that a noise-free demonstration is cut within two steps of the physical truth, with the three
// phases in order and their seconds matching their steps.
TEST(SegmentTest, CleanDemonstrationAtTruth) {
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(20, 11, Quiet())) {
    const Segmentation s = Segment(d.trajectory);
    ASSERT_TRUE(s.ok) << s.problem;
    const auto b = Boundaries(s);
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(b[k], d.truth.NormalisedBoundary(k), 2.0) << "boundary " << k;
    EXPECT_NEAR(s.phases[0].start_index, d.truth.NormalisedTime(d.truth.motion_start_s), 3.0);  // not one of the four boundaries the bar is on
    for (const PhaseSpan& p : s.phases) {
      EXPECT_LT(p.start_index, p.end_index);
      EXPECT_NEAR(p.start_s, d.trajectory.duration() * p.start_index / 99.0, 1e-12);
    }
  }
}

// Verifies the acceptance figure: on 200 simulated demonstrations (noise, quiver, glitches, optional
// rests) at least 95% of the four internal boundaries lie within 2 of the 100 steps of the truth.
TEST(SegmentTest, AccuracyOnSimulatedDemonstrations) {
  const int count = std::max(200, skill::testing::PropertyCount(200));
  int within = 0, total = 0;
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(count, skill::testing::PropertySeed(1))) {
    const Segmentation s = Segment(d.trajectory);
    total += 4;
    if (!s.ok) continue;
    const auto b = Boundaries(s);
    for (int k = 0; k < 4; ++k) within += std::abs(b[k] - d.truth.NormalisedBoundary(k)) <= 2.0 ? 1 : 0;
  }
  EXPECT_GE(static_cast<double>(within) / total, 0.95) << within << " of " << total;
}

// Verifies the intermediate sets of Algorithm 1 (what Figure 6 draws): the kept and eliminated minima
// partition the local minima by the threshold, every chosen index is a kept minimum, and a demonstration
// that starts at rest loses its first (rising) intersection.
TEST(SegmentTest, IntermediateSetsAreConsistent) {
  SegmentationParams paper;
  paper.refine_boundaries = false;
  sim::DemonstratorParams rest;
  rest.initial_rest_probability = 1.0;
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(30, 5, rest)) {
    const Segmentation s = Segment(d.trajectory, paper);
    ASSERT_TRUE(s.ok) << s.problem;
    EXPECT_EQ(s.minima.size() + s.eliminated_minima.size(), s.local_minima.size());
    for (Eigen::Index i : s.minima) EXPECT_LT(s.speed(i), paper.threshold);
    for (Eigen::Index i : s.eliminated_minima) EXPECT_GE(s.speed(i), paper.threshold);
    for (Eigen::Index i : s.chosen) {
      EXPECT_NE(std::find(s.minima.begin(), s.minima.end(), i), s.minima.end()) << i;
    }
    EXPECT_TRUE(s.first_intersection_deleted);
    EXPECT_GE(s.chosen.size(), 4u);
    // Without refinement the boundaries are the chosen minima themselves (paper lines 15-16).
    EXPECT_EQ(s.phases[0].end_index, s.chosen[0]);
    EXPECT_EQ(s.phases[1].start_index, s.chosen[1]);
    EXPECT_NEAR(s.speed.maxCoeff(), 1.0, 1e-12);
    EXPECT_GE(s.speed.minCoeff(), 0.0);
  }
}

// Verifies that the same input gives the same segmentation, bit for bit.
TEST(SegmentTest, Deterministic) {
  const auto d = sim::SimulateDemonstrations(3, 9);
  for (const auto& demo : d) {
    const Segmentation a = Segment(demo.trajectory), b = Segment(demo.trajectory);
    EXPECT_EQ(a.speed, b.speed);
    EXPECT_EQ(a.chosen, b.chosen);
    EXPECT_EQ(Boundaries(a), Boundaries(b));
  }
}

// Verifies that the ZCV baseline runs and finds its edges; its accuracy is reported by skill-report.
TEST(SegmentTest, ZcvBaselineFindsEdges) {
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(10, 3, Quiet())) {
    const ZcvSegmentation z = SegmentZcv(d.trajectory);
    ASSERT_TRUE(z.ok) << z.problem;
    EXPECT_GE(z.rising_edges.size(), 3u);
    EXPECT_GE(z.falling_edges.size(), 2u);
    EXPECT_LT(z.phases[0].end_index, z.phases[1].start_index);
    EXPECT_LT(z.phases[1].end_index, z.phases[2].start_index);
  }
}

// Verifies that recordings that hold no complete pick and place are reported, not mis-segmented: a
// hand at rest, a single reach, and a recording of two samples (invalid input).
TEST(SegmentTest, ReportsWhatCannotBeSegmented) {
  Trajectory still;
  still.t = Eigen::VectorXd::LinSpaced(60, 0.0, 59.0 / 15.0);
  still.x = Positions::Constant(60, 3, 0.1);
  EXPECT_FALSE(Segment(still).ok);
  Trajectory reach = still;
  for (int i = 0; i < 60; ++i) {
    const double s = i / 59.0;
    reach.x(i, 0) = 0.1 + 0.3 * (10 * std::pow(s, 3) - 15 * std::pow(s, 4) + 6 * std::pow(s, 5));
  }
  const Segmentation one = Segment(reach);
  EXPECT_FALSE(one.ok);
  EXPECT_FALSE(one.problem.empty());
  try {
    SegmentOrThrow(reach, {}, "reach.csv");
    FAIL() << "no throw";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("reach.csv"), std::string::npos) << e.what();
  }
  Trajectory two;
  two.t = Eigen::Vector2d(0.0, 0.1);
  two.x = Positions::Zero(2, 3);
  EXPECT_THROW(Segment(two), LearningError);
}

// Verifies phase names round-trip and an unknown name is refused with the valid ones listed.
TEST(SegmentTest, PhaseNames) {
  for (Phase p : kPhases) EXPECT_EQ(ParsePhase(PhaseName(p)), p);
  try {
    ParsePhase("grasp");
    FAIL();
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("'grasp'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("arrive-place"), std::string::npos);
  }
}

// Verifies that the paper's windows (5 then 2 samples of its 15 Hz tracker) keep their duration at another
// rate: 10 and 4 samples at 30 Hz, the paper's own at 15 Hz (also with jittered stamps), and the windows as
// given with window_rate_hz = 0; a bad window rate is refused by name.
TEST(SegmentTest, WindowsLastAsLongAtAnyRate) {
  sim::DemonstratorParams p15, p30;
  p30.rate_hz = 30.0;
  p15.timestamp_jitter_s = 0.004;
  const Trajectory at15 = sim::SimulateDemonstrations(1, 3, p15).front().trajectory;
  const Trajectory at30 = sim::SimulateDemonstrations(1, 3, p30).front().trajectory;
  const SegmentationParams paper;
  EXPECT_EQ(SegmentationWindows(at15, paper), std::make_pair(5, 2));
  EXPECT_EQ(SegmentationWindows(at30, paper), std::make_pair(10, 4));
  SegmentationParams samples;
  samples.window_rate_hz = 0.0;
  EXPECT_EQ(SegmentationWindows(at30, samples), std::make_pair(5, 2));
  SegmentationParams bad;
  bad.window_rate_hz = -1.0;
  try {
    NormalisedSquaredSpeed(at30, bad);
    FAIL() << "a negative window rate was accepted";
  } catch (const LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("window rate -1"), std::string::npos) << e.what();
  }
  // The same motion at 15 and 30 Hz segments alike (within a step), as it would not with windows in samples.
  sim::DemonstratorParams quiet15 = Quiet(), quiet30 = Quiet();
  quiet30.rate_hz = 30.0;
  const sim::SimulatedDemo d15 = sim::SimulateDemonstrations(1, 8, quiet15).front();
  const sim::SimulatedDemo d30 = sim::SimulateDemonstrations(1, 8, quiet30).front();
  const Segmentation s15 = Segment(d15.trajectory), s30 = Segment(d30.trajectory);
  ASSERT_TRUE(s15.ok && s30.ok) << s15.problem << s30.problem;
  for (int k = 0; k < 4; ++k) {
    EXPECT_NEAR(Boundaries(s30)[k], d30.truth.NormalisedBoundary(k), 2.0) << "boundary " << k;
    EXPECT_NEAR(d15.truth.NormalisedBoundary(k), d30.truth.NormalisedBoundary(k), 0.5) << "the same motion";
  }
}

// Adds one movement's speed bump to a profile: height * cos^2 over centre +- half (samples), zero outside.
void AddBump(Eigen::VectorXd& v, double centre, double half, double height) {
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    const double u = (static_cast<double>(i) - centre) / half;
    if (std::abs(u) < 1.0) v(i) += height * std::pow(std::cos(0.5 * core::kPi * u), 2);
  }
}

// Verifies max_pause_depth on a speed profile (SegmentSpeed): an approach, a rest, a carry whose speed dips to
// 40% of its peak at the top of its arc (below theta, since a fast withdraw sets the scale), a rest, a withdraw.
// The dip is no pause: the phases are the approach, the whole carry and the withdraw. With the rule off (the
// paper), the dip ends the arrive-place phase halfway.
TEST(SegmentTest, AShallowDipInsideACarryIsNoPause) {
  Eigen::VectorXd v = Eigen::VectorXd::Zero(100);
  const auto bump = [&](double centre, double half, double height) { AddBump(v, centre, half, height); };
  bump(12, 10, 0.5);   // approach, ends at 22
  bump(41, 10, 0.2);   // carry, first half (lift), from 31
  bump(55, 10, 0.2);   // carry, second half (lower), to 65: between them the speed dips to 0.08 (below theta)
  bump(84, 12, 1.0);   // withdraw from 72
  v.array() += 1e-4;   // rest noise floor
  const Segmentation s = SegmentSpeed(v, 10.0);
  ASSERT_TRUE(s.ok) << s.problem;
  // Each boundary where the speed enters the rest band (rest_fraction of the movement's peak): 95% of the
  // way from a bump's centre to its edge.
  EXPECT_NEAR(s.phases[0].end_index, 21.5, 1);
  EXPECT_NEAR(s.phases[1].start_index, 31.5, 1);
  EXPECT_NEAR(s.phases[1].end_index, 64.5, 1);
  EXPECT_NEAR(s.phases[2].start_index, 72.6, 1);
  EXPECT_FALSE(s.eliminated_minima.empty());  // the dip's minimum, eliminated like one above theta
  SegmentationParams paper;
  paper.max_pause_depth = 0.0;
  const Segmentation literal = SegmentSpeed(v, 10.0, paper);
  ASSERT_TRUE(literal.ok) << literal.problem;
  EXPECT_LT(literal.phases[1].end_index, 52);  // the carry cut at its top
}

// Verifies the surplus-pause rule (segment.cc, kExtraPauseDepth): a carry whose arc dips deeper, to 12% of the
// lower neighbouring peak (under max_pause_depth), in an operation that holds a third stretch below theta (a rest
// before the next operation's approach, as an operation cut from a long recording does): the dip, the shallowest of
// the three, is no pause, and the phases end at the place pause. A shallow place pause that is the only stretch
// besides the pick pause (no surplus) stays a switch: the rule never takes an operation's last two.
TEST(SegmentTest, ASurplusShallowDipInsideACarryIsNoPause) {
  const Eigen::Index m = 120;
  const auto profile = [&](bool with_rest_after) {
    Eigen::VectorXd v = Eigen::VectorXd::Zero(m);
    const auto bump = [&](double centre, double half, double height) { AddBump(v, centre, half, height); };
    bump(12, 10, 0.5);   // approach, ends at 22
    if (!with_rest_after) {  // the shallow place: a carry to 51 and a withdraw from 47, dipping to 19% at 49
      bump(41, 10, 0.2);
      bump(57, 10, 0.2);
      v.array() += 1e-4;
      return v;
    }
    bump(39, 8, 0.2);    // carry, lift, from 31
    bump(53, 8, 0.2);    // carry, lower, to 61: between them the speed dips to 0.024, 12% of 0.2
    bump(80, 10, 1.0);   // withdraw from 70 to 90
    bump(110, 8, 0.6);   // the next operation's approach sets off at 102
    v.array() += 1e-4;
    return v;
  };
  const Segmentation s = SegmentSpeed(profile(true), 12.0);
  ASSERT_TRUE(s.ok) << s.problem;
  EXPECT_NEAR(s.phases[0].end_index, 21.5, 1);
  EXPECT_NEAR(s.phases[1].start_index, 31.5, 1);
  EXPECT_NEAR(s.phases[1].end_index, 60.5, 1);
  EXPECT_NEAR(s.phases[2].start_index, 70.5, 1);
  EXPECT_NEAR(s.phases[2].end_index, 89.5, 1);
  // The paper's rule (max_pause_depth 0) keeps the dip as the place pause.
  SegmentationParams paper;
  paper.max_pause_depth = 0.0;
  const Segmentation literal = SegmentSpeed(profile(true), 12.0, paper);
  ASSERT_TRUE(literal.ok) << literal.problem;
  EXPECT_LT(literal.phases[1].end_index, 48);
  // No surplus: besides the pick pause the shallow place is the only stretch below theta, and it stays a switch.
  const Segmentation alone = SegmentSpeed(profile(false), 12.0);
  ASSERT_TRUE(alone.ok) << alone.problem;
  EXPECT_NEAR(alone.phases[1].end_index, 49, 2);
  EXPECT_NEAR(alone.phases[2].start_index, 49, 2);
}

// Verifies the fitted boundaries (fit_boundaries) against the rest band's edge: on noisy simulated demonstrations
// the fit puts the four switches nearer the truth on average, and the paper's rule (refine_boundaries off) and
// fit_boundaries off are unchanged by it.
TEST(SegmentTest, FittedFlanksFindWhereTheReachComesToRest) {
  sim::DemonstratorParams p;
  p.rate_hz = 30.0;
  double fitted_error = 0.0, band_error = 0.0;
  int fitted_count = 0, boundaries = 0;
  SegmentationParams band;
  band.fit_boundaries = false;
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(40, 23, p)) {
    const Segmentation s = Segment(d.trajectory);
    const Segmentation b = Segment(d.trajectory, band);
    ASSERT_TRUE(s.ok && b.ok) << s.problem << b.problem;
    EXPECT_FALSE(b.boundaries_fitted);
    fitted_count += s.boundaries_fitted;
    const double step_s = d.trajectory.duration() / 99.0;
    for (int k = 0; k < 4; ++k) {
      fitted_error += std::abs(s.refined[k] - d.truth.NormalisedBoundary(k));
      band_error += std::abs(b.refined[k] - d.truth.NormalisedBoundary(k));
      ++boundaries;
      EXPECT_NEAR(s.refined[k] * step_s, d.truth.boundaries_s[k] - d.trajectory.t(0), 0.15) << "boundary " << k;
    }
  }
  EXPECT_GE(fitted_count, 38);
  fitted_error /= boundaries;
  band_error /= boundaries;
  EXPECT_LT(fitted_error, 0.6 * band_error) << "fitted " << fitted_error << " band " << band_error << " steps";
  EXPECT_LT(fitted_error, 0.5);
}

// Verifies that a long simulated recording of several operations is split into exactly those
// operations, each segmented into three phases close to its truth.
TEST(OperationsTest, SplitsSimulatedRecording) {
  for (int ops : {1, 3, 6}) {
    const sim::SimulatedRecording rec = sim::SimulateRecording(ops, 100 + ops);
    const OperationSplit split = SplitOperations(rec.trajectory);
    ASSERT_EQ(split.operations.size(), static_cast<std::size_t>(ops)) << "pauses " << split.pauses.size();
    for (int k = 0; k < ops; ++k) {
      const Operation& op = split.operations[k];
      const sim::DemoTruth& truth = rec.operations[k];
      // The pick pause found contains the truth's rest at the pick point (within a sample).
      EXPECT_LE(op.pick_pause_s[0], truth.boundaries_s[0] + 0.2) << "operation " << k + 1;
      EXPECT_GE(op.pick_pause_s[1], truth.boundaries_s[1] - 0.2) << "operation " << k + 1;
      EXPECT_LE(op.place_pause_s[0], truth.boundaries_s[2] + 0.2) << "operation " << k + 1;
      EXPECT_GE(op.place_pause_s[1], truth.boundaries_s[3] - 0.2) << "operation " << k + 1;
      EXPECT_TRUE(op.segmentation.ok) << "operation " << k + 1 << ": " << op.segmentation.problem;
      if (k > 0) {
        EXPECT_EQ(op.first_sample, split.operations[k - 1].last_sample);
      }
    }
  }
}

}  // namespace
}  // namespace skill::learning
