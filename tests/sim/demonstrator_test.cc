#include "sim/demonstrator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "core/error.h"

namespace skill::sim {
namespace {

using learning::LearningError;
using learning::Trajectory;

int PropertyCount(int fallback) {
  const char* value = std::getenv("SKILL_PROPERTY_COUNT");
  return value != nullptr ? std::max(1, std::atoi(value)) : fallback;
}

std::uint64_t PropertySeed(std::uint64_t fallback) {
  const char* value = std::getenv("SKILL_PROPERTY_SEED");
  return value != nullptr ? std::strtoull(value, nullptr, 10) : fallback;
}

// Speed between samples i and i + 1, m/s.
double Speed(const Trajectory& trajectory, Eigen::Index i) {
  return (trajectory.x.row(i + 1) - trajectory.x.row(i)).norm() / (trajectory.t(i + 1) - trajectory.t(i));
}

// The trajectory linearly interpolated at time t (clamped to its ends).
Eigen::Vector3d InterpolateAt(const Trajectory& trajectory, double t) {
  const Eigen::Index n = trajectory.size();
  if (t <= trajectory.t(0)) return trajectory.x.row(0).transpose();
  if (t >= trajectory.t(n - 1)) return trajectory.x.row(n - 1).transpose();
  const Eigen::Index hi = std::upper_bound(trajectory.t.data(), trajectory.t.data() + n, t) - trajectory.t.data();
  const Eigen::Index lo = hi - 1;
  const double w = (t - trajectory.t(lo)) / (trajectory.t(hi) - trajectory.t(lo));
  return ((1.0 - w) * trajectory.x.row(lo) + w * trajectory.x.row(hi)).transpose();
}

std::string Describe(const DemoTruth& truth) {
  std::string s = "motion [" + std::to_string(truth.motion_start_s) + ", " + std::to_string(truth.motion_end_s) +
                  "] boundaries";
  for (double b : truth.boundaries_s) s += " " + std::to_string(b);
  return s;
}

// Verifies that the same seed gives bit-identical demonstrations and truths.
TEST(Demonstrator, SameSeedGivesIdenticalDemonstrations) {
  const auto a = SimulateDemonstrations(5, 42);
  const auto b = SimulateDemonstrations(5, 42);
  ASSERT_EQ(a.size(), 5u);
  ASSERT_EQ(b.size(), 5u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].trajectory.t, b[i].trajectory.t);
    EXPECT_EQ(a[i].trajectory.x, b[i].trajectory.x);
    EXPECT_EQ(a[i].clean.x, b[i].clean.x);
    EXPECT_EQ(a[i].glitch_samples, b[i].glitch_samples);
    EXPECT_EQ(a[i].truth.boundaries_s, b[i].truth.boundaries_s);
    EXPECT_EQ(a[i].truth.pick, b[i].truth.pick);
  }
  // Demonstration i does not depend on how many are drawn.
  const auto prefix = SimulateDemonstrations(2, 42);
  EXPECT_EQ(prefix[1].trajectory.x, a[1].trajectory.x);
}

// Verifies that different seeds, and successive draws from one generator, give different demonstrations.
TEST(Demonstrator, DifferentSeedsGiveDifferentDemonstrations) {
  const auto a = SimulateDemonstrations(2, 1);
  const auto b = SimulateDemonstrations(2, 2);
  EXPECT_NE(a[0].truth.boundaries_s, b[0].truth.boundaries_s);
  EXPECT_NE(a[0].truth.pick, b[0].truth.pick);
  EXPECT_NE(a[0].truth.boundaries_s, a[1].truth.boundaries_s);
}

// Verifies uniform sampling at the configured rate from t = 0, matching clean and noisy timestamps, and a length
// that covers the whole motion.
TEST(Demonstrator, SamplesUniformlyAtTheConfiguredRate) {
  for (double rate : {15.0, 30.0}) {
    DemonstratorParams params;
    params.rate_hz = rate;
    for (const SimulatedDemo& demo : SimulateDemonstrations(20, 7, params)) {
      learning::ValidateTrajectory(demo.trajectory, 2, "noisy");
      learning::ValidateTrajectory(demo.clean, 2, "clean");
      ASSERT_EQ(demo.trajectory.t, demo.clean.t);
      EXPECT_EQ(demo.trajectory.t(0), 0.0);
      for (Eigen::Index i = 1; i < demo.trajectory.size(); ++i) {
        EXPECT_NEAR(demo.trajectory.t(i) - demo.trajectory.t(i - 1), 1.0 / rate, 1e-12);
      }
      const double last = demo.trajectory.t(demo.trajectory.size() - 1);
      EXPECT_GE(last, demo.truth.motion_end_s - 1e-9);
      EXPECT_EQ(demo.truth.span_start_s, 0.0);
      EXPECT_EQ(demo.truth.span_end_s, last);
      if (rate == 15.0) {  // 4.7-9.6 s with the defaults
        EXPECT_GE(demo.trajectory.size(), 70);
        EXPECT_LE(demo.trajectory.size(), 150);
      }
    }
  }
}

// Verifies that timestamp jitter keeps times strictly increasing, within a quarter period of the grid, from 0.
TEST(Demonstrator, TimestampJitterKeepsTimesIncreasingNearTheGrid) {
  DemonstratorParams params;
  params.timestamp_jitter_s = 0.01;
  const double period = 1.0 / params.rate_hz;
  double largest_deviation = 0.0;
  for (const SimulatedDemo& demo : SimulateDemonstrations(10, 3, params)) {
    learning::ValidateTrajectory(demo.trajectory);
    EXPECT_EQ(demo.trajectory.t(0), 0.0);
    for (Eigen::Index i = 0; i < demo.trajectory.size(); ++i) {
      const double deviation = std::abs(demo.trajectory.t(i) - static_cast<double>(i) * period);
      EXPECT_LE(deviation, 0.25 * period + 1e-12);
      largest_deviation = std::max(largest_deviation, deviation);
    }
    EXPECT_GE(demo.trajectory.t(demo.trajectory.size() - 1), demo.truth.motion_end_s);
  }
  EXPECT_GT(largest_deviation, 0.005);
}

// Verifies that the truth boundaries are ordered and each phase lasts as long as its configured range allows.
TEST(Demonstrator, TruthBoundariesAreOrderedWithinTheConfiguredDurations) {
  const DemonstratorParams params;
  const auto demos = SimulateDemonstrations(PropertyCount(50), PropertySeed(11), params);
  const auto within = [](double value, const UniformRange& range) {
    return value >= range.min - 1e-9 && value <= range.max + 1e-9;
  };
  for (const SimulatedDemo& demo : demos) {
    const DemoTruth& truth = demo.truth;
    const auto& b = truth.boundaries_s;
    SCOPED_TRACE(Describe(truth));
    EXPECT_GE(truth.motion_start_s, 0.0);
    EXPECT_LT(truth.motion_start_s, b[0]);
    EXPECT_LT(b[0], b[1]);
    EXPECT_LT(b[1], b[2]);
    EXPECT_LT(b[2], b[3]);
    EXPECT_LT(b[3], truth.motion_end_s);
    EXPECT_TRUE(within(b[0] - truth.motion_start_s, params.approach_duration_s));
    EXPECT_TRUE(within(b[1] - b[0], params.grasp_pause_s));
    EXPECT_TRUE(within(b[2] - b[1], params.transport_duration_s));
    EXPECT_TRUE(within(b[3] - b[2], params.release_pause_s));
    EXPECT_TRUE(within(truth.motion_end_s - b[3], params.withdraw_duration_s));
  }
}

// Verifies that the clean motion is at the true points at the true instants: at 1000 Hz the nearest sample is
// within 10 um; at 15 Hz interpolation between samples is within 3 mm (the quiver's first fade-in sample).
TEST(Demonstrator, CleanTrajectoryIsAtTheTruePointsAtTheTrueInstants) {
  const auto check = [](const SimulatedDemo& demo, double tolerance, bool interpolate) {
    const DemoTruth& truth = demo.truth;
    SCOPED_TRACE(Describe(truth));
    const auto at = [&](double t) -> Eigen::Vector3d {
      if (interpolate) return InterpolateAt(demo.clean, t);
      const Eigen::Index i = static_cast<Eigen::Index>(std::lround(t * (demo.clean.size() - 1) /
                                                                   demo.clean.t(demo.clean.size() - 1)));
      return demo.clean.x.row(i).transpose();
    };
    EXPECT_LT((at(truth.motion_start_s) - truth.initial).norm(), tolerance);
    EXPECT_LT((at(truth.boundaries_s[DemoTruth::kApproachPickEnd]) - truth.pick).norm(), tolerance);
    EXPECT_LT((at(truth.boundaries_s[DemoTruth::kArrivePlaceStart]) - truth.pick).norm(), tolerance);
    EXPECT_LT((at(truth.boundaries_s[DemoTruth::kArrivePlaceEnd]) - truth.place).norm(), tolerance);
    EXPECT_LT((at(truth.boundaries_s[DemoTruth::kWithdrawStart]) - truth.place).norm(), tolerance);
    EXPECT_LT((at(truth.motion_end_s) - truth.final_point).norm(), tolerance);
  };
  DemonstratorParams fast;
  fast.rate_hz = 1000.0;
  for (const SimulatedDemo& demo : SimulateDemonstrations(4, PropertySeed(5), fast)) check(demo, 1e-5, false);
  for (const SimulatedDemo& demo : SimulateDemonstrations(PropertyCount(30), PropertySeed(5))) {
    check(demo, 3e-3, true);
  }
}

// Verifies that a reach follows the closed-form minimum-jerk profile x0 + (x1 - x0)(10 s^3 - 15 s^4 + 6 s^5) when
// lift and quiver are off, with the peak speed 1.875 |x1 - x0| / T.
TEST(Demonstrator, ReachFollowsTheMinimumJerkProfile) {
  DemonstratorParams params;
  params.rate_hz = 200.0;
  params.approach_lift_m = {0.0, 0.0};
  params.quiver_std_m = 0.0;
  std::mt19937_64 rng(PropertySeed(9));
  const SimulatedDemo demo = SimulateDemonstration(params, rng);
  const DemoTruth& truth = demo.truth;
  const double begin = truth.motion_start_s;
  const double duration = truth.boundaries_s[DemoTruth::kApproachPickEnd] - begin;
  const Eigen::Vector3d delta = truth.pick - truth.initial;
  double peak_speed = 0.0;
  int checked = 0;
  for (Eigen::Index i = 0; i + 1 < demo.clean.size(); ++i) {
    const double t = demo.clean.t(i);
    if (t < begin || t > begin + duration) continue;
    const double s = (t - begin) / duration;
    const Eigen::Vector3d expected = truth.initial + delta * (s * s * s * (10.0 - 15.0 * s + 6.0 * s * s));
    EXPECT_LT((demo.clean.x.row(i).transpose() - expected).norm(), 1e-12) << "t = " << t;
    if (demo.clean.t(i + 1) <= begin + duration) peak_speed = std::max(peak_speed, Speed(demo.clean, i));
    ++checked;
  }
  EXPECT_GT(checked, 200);
  EXPECT_NEAR(peak_speed, 1.875 * delta.norm() / duration, 0.01 * peak_speed);
}

// Verifies that the hand is genuinely at rest during the pauses (exactly still without quiver, slow with it) and
// moves fast in the middle of every reach, several times faster than it ever moves in the pauses.
TEST(Demonstrator, HandRestsDuringPausesAndMovesFastMidReach) {
  DemonstratorParams still;
  still.quiver_std_m = 0.0;
  DemonstratorParams quivering;
  for (DemonstratorParams* params : {&still, &quivering}) {
    double pause_max = 0.0, pause_sum = 0.0, reach_peak_min = 1e9;
    int pause_count = 0;
    for (const SimulatedDemo& demo : SimulateDemonstrations(PropertyCount(30), PropertySeed(13), *params)) {
      const auto& b = demo.truth.boundaries_s;
      const Trajectory& clean = demo.clean;
      const auto inside = [&](Eigen::Index i, double from, double to) {
        return clean.t(i) >= from && clean.t(i + 1) <= to;
      };
      const double reach_starts[3] = {demo.truth.motion_start_s, b[1], b[3]};
      const double reach_ends[3] = {b[0], b[2], demo.truth.motion_end_s};
      double reach_peak[3] = {0.0, 0.0, 0.0};
      double demo_pause_max = 0.0;
      for (Eigen::Index i = 0; i + 1 < clean.size(); ++i) {
        if (inside(i, b[0], b[1]) || inside(i, b[2], b[3])) {
          demo_pause_max = std::max(demo_pause_max, Speed(clean, i));
          pause_sum += Speed(clean, i);
          ++pause_count;
        }
        for (int r = 0; r < 3; ++r) {
          if (inside(i, reach_starts[r], reach_ends[r])) reach_peak[r] = std::max(reach_peak[r], Speed(clean, i));
        }
      }
      for (double peak : reach_peak) {
        EXPECT_GT(peak, 3.0 * demo_pause_max) << Describe(demo.truth);
        reach_peak_min = std::min(reach_peak_min, peak);
      }
      pause_max = std::max(pause_max, demo_pause_max);
    }
    ASSERT_GT(pause_count, 0);
    if (params == &still) {
      EXPECT_EQ(pause_max, 0.0);
    } else {
      EXPECT_GT(pause_max, 0.0);
      EXPECT_LT(pause_max, 0.04);
      EXPECT_LT(pause_sum / pause_count, 0.015);
    }
    EXPECT_GT(reach_peak_min, 0.1);
  }
}

// Verifies that the transport lifts the hand at least 5 cm above the pick height, with the apex near mid-way.
TEST(Demonstrator, TransportLiftsTheHandAboutMidWay) {
  for (const SimulatedDemo& demo : SimulateDemonstrations(PropertyCount(30), PropertySeed(17))) {
    const auto& b = demo.truth.boundaries_s;
    double z_max = -1e9, t_max = 0.0;
    for (Eigen::Index i = 0; i < demo.clean.size(); ++i) {
      const double t = demo.clean.t(i);
      if (t >= b[1] && t <= b[2] && demo.clean.x(i, 2) > z_max) {
        z_max = demo.clean.x(i, 2);
        t_max = t;
      }
    }
    EXPECT_GE(z_max, demo.truth.pick.z() + 0.05);
    const double apex_fraction = (t_max - b[1]) / (b[2] - b[1]);
    EXPECT_GT(apex_fraction, 0.3);
    EXPECT_LT(apex_fraction, 0.7);
  }
}

// Verifies that the per-demonstration points scatter about the nominal ones with the configured deviations.
TEST(Demonstrator, PointsVaryWithTheConfiguredDeviation) {
  const DemonstratorParams params;
  const auto demos = SimulateDemonstrations(400, PropertySeed(19), params);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero(), sum_sq = Eigen::Vector3d::Zero();
  for (const SimulatedDemo& demo : demos) {
    const Eigen::Vector3d d = demo.truth.place - params.place;
    sum += d;
    sum_sq += d.cwiseProduct(d);
  }
  const double n = static_cast<double>(demos.size());
  const Eigen::Vector3d std_dev = (sum_sq / n - (sum / n).cwiseProduct(sum / n)).cwiseSqrt();
  EXPECT_NEAR(std_dev.x(), params.point_xy_std_m, 0.15 * params.point_xy_std_m);
  EXPECT_NEAR(std_dev.y(), params.point_xy_std_m, 0.15 * params.point_xy_std_m);
  EXPECT_NEAR(std_dev.z(), params.point_z_std_m, 0.15 * params.point_z_std_m);
}

// Verifies that the tracker noise (noisy minus clean, glitches off) has the configured standard deviation and
// lag-one correlation and no bias.
TEST(Demonstrator, TrackerNoiseHasTheConfiguredStatistics) {
  struct Case {
    double std_m, correlation;
  };
  for (const Case c : {Case{0.002, 0.3}, Case{0.005, 0.0}, Case{0.003, 0.6}}) {
    DemonstratorParams params;
    params.glitch_probability = 0.0;
    params.tracker_noise_std_m = c.std_m;
    params.tracker_noise_correlation = c.correlation;
    double sum = 0.0, sum_sq = 0.0, lag_product = 0.0;
    double count = 0.0, lag_count = 0.0;
    for (const SimulatedDemo& demo : SimulateDemonstrations(60, PropertySeed(23), params)) {
      const learning::Positions residual = demo.trajectory.x - demo.clean.x;
      for (Eigen::Index i = 0; i < residual.rows(); ++i) {
        for (int axis = 0; axis < 3; ++axis) {
          sum += residual(i, axis);
          sum_sq += residual(i, axis) * residual(i, axis);
          ++count;
          if (i > 0) {
            lag_product += residual(i, axis) * residual(i - 1, axis);
            ++lag_count;
          }
        }
      }
    }
    const double mean = sum / count;
    const double variance = sum_sq / count - mean * mean;
    EXPECT_NEAR(std::sqrt(variance), c.std_m, 0.04 * c.std_m);
    EXPECT_LT(std::abs(mean), 0.1 * c.std_m);
    EXPECT_NEAR(lag_product / lag_count / variance, c.correlation, 0.05);
  }
  DemonstratorParams silent;
  silent.tracker_noise_std_m = 0.0;
  silent.glitch_probability = 0.0;
  for (const SimulatedDemo& demo : SimulateDemonstrations(3, 1, silent)) {
    EXPECT_EQ(demo.trajectory.x, demo.clean.x);
    EXPECT_TRUE(demo.glitch_samples.empty());
  }
}

// Verifies that glitches hit samples at about the configured rate, each displacing one sample by the configured
// magnitude while its neighbours carry only the few-millimetre noise.
TEST(Demonstrator, GlitchesOccurAtTheConfiguredRateAndMagnitude) {
  for (double probability : {0.01, 0.2}) {
    DemonstratorParams params;
    params.glitch_probability = probability;
    double samples = 0.0, glitches = 0.0;
    for (const SimulatedDemo& demo : SimulateDemonstrations(300, PropertySeed(29), params)) {
      samples += static_cast<double>(demo.trajectory.size());
      glitches += static_cast<double>(demo.glitch_samples.size());
      EXPECT_TRUE(std::is_sorted(demo.glitch_samples.begin(), demo.glitch_samples.end()));
      std::vector<bool> is_glitch(static_cast<std::size_t>(demo.trajectory.size()), false);
      for (Eigen::Index i : demo.glitch_samples) is_glitch[static_cast<std::size_t>(i)] = true;
      for (Eigen::Index i = 0; i < demo.trajectory.size(); ++i) {
        const double jump = (demo.trajectory.x.row(i) - demo.clean.x.row(i)).norm();
        if (is_glitch[static_cast<std::size_t>(i)]) {
          EXPECT_GT(jump, params.glitch_magnitude_m.min - 0.015);
          EXPECT_LT(jump, params.glitch_magnitude_m.max + 0.015);
        } else {
          EXPECT_LT(jump, 0.015);
        }
      }
    }
    const double rate = glitches / samples;
    // 300 demonstrations hold about 30 000 samples: the binomial standard error is well under 15 %.
    EXPECT_NEAR(rate, probability, 0.25 * probability) << glitches << " glitches in " << samples << " samples";
  }
}

// Verifies that the initial and final rests appear with their configured probabilities and lengths.
TEST(Demonstrator, RestsAppearWithTheConfiguredProbability) {
  DemonstratorParams always;
  always.initial_rest_probability = 1.0;
  always.final_rest_probability = 1.0;
  for (const SimulatedDemo& demo : SimulateDemonstrations(10, 31, always)) {
    EXPECT_GE(demo.truth.motion_start_s, always.initial_rest_s.min);
    EXPECT_LE(demo.truth.motion_start_s, always.initial_rest_s.max);
    EXPECT_GE(demo.truth.span_end_s - demo.truth.motion_end_s, always.final_rest_s.min);
  }
  DemonstratorParams never;
  never.initial_rest_probability = 0.0;
  never.final_rest_probability = 0.0;
  for (const SimulatedDemo& demo : SimulateDemonstrations(10, 31, never)) {
    EXPECT_EQ(demo.truth.motion_start_s, 0.0);
    EXPECT_LE(demo.truth.span_end_s - demo.truth.motion_end_s, 1.0 / never.rate_hz + 1e-9);
  }
  int with_initial = 0, with_final = 0;
  const int count = 200;
  for (const SimulatedDemo& demo : SimulateDemonstrations(count, 37)) {
    with_initial += demo.truth.motion_start_s > 0.0;
    with_final += demo.truth.span_end_s - demo.truth.motion_end_s > 0.3 - 1e-9;
  }
  EXPECT_NEAR(with_initial / static_cast<double>(count), 0.5, 0.12);
  EXPECT_NEAR(with_final / static_cast<double>(count), 0.5, 0.12);
}

// Verifies the normalised timeline against its closed form and its preconditions.
TEST(Demonstrator, NormalisedBoundaryMatchesItsClosedForm) {
  DemoTruth truth;
  truth.span_start_s = 1.0;
  truth.span_end_s = 10.0;
  truth.boundaries_s = {1.0, 4.0, 5.5, 10.0};
  EXPECT_DOUBLE_EQ(truth.NormalisedBoundary(0), 0.0);
  EXPECT_DOUBLE_EQ(truth.NormalisedBoundary(1), 3.0 / 9.0 * 99.0);
  EXPECT_DOUBLE_EQ(truth.NormalisedBoundary(2, 10), 4.5 / 9.0 * 9.0);
  EXPECT_DOUBLE_EQ(truth.NormalisedBoundary(3), 99.0);
  EXPECT_THROW(truth.NormalisedBoundary(4), LearningError);
  EXPECT_THROW(truth.NormalisedBoundary(-1), LearningError);
  EXPECT_THROW(truth.NormalisedBoundary(0, 1), LearningError);
  truth.span_end_s = truth.span_start_s;
  EXPECT_THROW(truth.NormalisedTime(2.0), LearningError);

  const SimulatedDemo demo = SimulateDemonstrations(1, 41).front();
  const double t0 = demo.trajectory.t(0), t_end = demo.trajectory.t(demo.trajectory.size() - 1);
  for (int i = 0; i < 4; ++i) {
    EXPECT_DOUBLE_EQ(demo.truth.NormalisedBoundary(i), (demo.truth.boundaries_s[i] - t0) / (t_end - t0) * 99.0);
  }
}

// Verifies that a recording of N operations has N truths, each ordered, chained (one operation starts where the
// previous ended), with contiguous spans, points in the workspace region, and the clean motion at the points.
TEST(Demonstrator, RecordingHasOneOrderedTruthPerOperation) {
  DemonstratorParams params;
  params.rate_hz = 1000.0;
  const int n = 6;
  const SimulatedRecording recording = SimulateRecording(n, PropertySeed(43), params);
  ASSERT_EQ(static_cast<int>(recording.operations.size()), n);
  learning::ValidateTrajectory(recording.trajectory);
  ASSERT_EQ(recording.trajectory.t, recording.clean.t);
  const double t_end = recording.trajectory.t(recording.trajectory.size() - 1);
  const auto clean_at = [&](double t) {
    const Eigen::Index i = static_cast<Eigen::Index>(std::lround(t * params.rate_hz));
    return Eigen::Vector3d(recording.clean.x.row(i).transpose());
  };
  for (int k = 0; k < n; ++k) {
    const DemoTruth& op = recording.operations[static_cast<std::size_t>(k)];
    SCOPED_TRACE("operation " + std::to_string(k) + ": " + Describe(op));
    EXPECT_LT(op.motion_start_s, op.boundaries_s[0]);
    for (int i = 0; i + 1 < 4; ++i) EXPECT_LT(op.boundaries_s[i], op.boundaries_s[i + 1]);
    EXPECT_LT(op.boundaries_s[3], op.motion_end_s);
    EXPECT_LE(op.span_start_s, op.motion_start_s);
    EXPECT_LE(op.motion_end_s, op.span_end_s);
    if (k == 0) {
      EXPECT_EQ(op.span_start_s, 0.0);
    } else {
      const DemoTruth& previous = recording.operations[static_cast<std::size_t>(k - 1)];
      EXPECT_EQ(op.span_start_s, previous.span_end_s);
      EXPECT_EQ(op.initial, previous.final_point);
      EXPECT_LE(previous.motion_end_s, op.motion_start_s);
    }
    if (k == n - 1) {
      EXPECT_EQ(op.span_end_s, t_end);
    }
    for (const Eigen::Vector3d* point : {&op.pick, &op.place}) {
      const double radius = point->head<2>().norm();
      const double angle = std::atan2(point->y(), point->x());
      EXPECT_GE(radius, params.workspace_radius_m.min - 1e-12);
      EXPECT_LE(radius, params.workspace_radius_m.max + 1e-12);
      EXPECT_GE(angle, params.workspace_angle_rad.min - 1e-12);
      EXPECT_LE(angle, params.workspace_angle_rad.max + 1e-12);
    }
    EXPECT_GE((op.pick - op.place).head<2>().norm(), params.min_pick_place_distance_m);
    EXPECT_LT((clean_at(op.boundaries_s[0]) - op.pick).norm(), 1e-5);
    EXPECT_LT((clean_at(op.boundaries_s[1]) - op.pick).norm(), 1e-5);
    EXPECT_LT((clean_at(op.boundaries_s[2]) - op.place).norm(), 1e-5);
    EXPECT_LT((clean_at(op.boundaries_s[3]) - op.place).norm(), 1e-5);
    EXPECT_LT((clean_at(op.motion_end_s) - op.final_point).norm(), 1e-5);
  }
  // The same seed reproduces the recording; another seed does not.
  const SimulatedRecording again = SimulateRecording(n, PropertySeed(43), params);
  EXPECT_EQ(again.trajectory.x, recording.trajectory.x);
  const SimulatedRecording other = SimulateRecording(n, PropertySeed(43) + 1, params);
  EXPECT_NE(other.operations.front().pick, recording.operations.front().pick);
}

// Verifies that parameters outside their documented ranges are refused with LearningError.
TEST(Demonstrator, InvalidParametersAreRefused) {
  std::mt19937_64 rng(1);
  const auto refuses = [&](auto change) {
    DemonstratorParams params;
    change(params);
    EXPECT_THROW(params.Validate(), LearningError);
    EXPECT_THROW(SimulateDemonstration(params, rng), LearningError);
  };
  refuses([](DemonstratorParams& p) { p.rate_hz = 0.0; });
  refuses([](DemonstratorParams& p) { p.approach_duration_s = {1.8, 1.2}; });
  refuses([](DemonstratorParams& p) { p.grasp_pause_s = {-0.1, 0.5}; });
  refuses([](DemonstratorParams& p) { p.initial_rest_probability = 1.5; });
  refuses([](DemonstratorParams& p) { p.tracker_noise_correlation = 1.0; });
  refuses([](DemonstratorParams& p) { p.tracker_noise_std_m = -0.001; });
  refuses([](DemonstratorParams& p) { p.transport_apex_fraction = {0.5, 0.95}; });
  refuses([](DemonstratorParams& p) { p.pick = Eigen::Vector3d(0.5, 0.0, 0.03); });
  refuses([](DemonstratorParams& p) { p.workspace_radius_m = {0.2, 0.45}; });
  refuses([](DemonstratorParams& p) { p.quiver_std_m = std::nan(""); });
  EXPECT_NO_THROW(DemonstratorParams{}.Validate());
  EXPECT_THROW(SimulateDemonstrations(-1, 1), LearningError);
  EXPECT_TRUE(SimulateDemonstrations(0, 1).empty());
  EXPECT_THROW(SimulateRecording(0, 1), LearningError);
  DemonstratorParams crowded;
  crowded.min_pick_place_distance_m = 1.0;
  EXPECT_THROW(SimulateRecording(2, 1, crowded), LearningError);
}

}  // namespace
}  // namespace skill::sim
