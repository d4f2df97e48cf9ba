// The DMP fit (paper eq. 9-11, the automatic basis count) and the rollouts (the exact integration against RK4,
// temporal scaling, the sampling grid, no allocation), and the refusals of bad input and broken models. The goal
// shifts are in dmp_goal_shift_test.cc.
#include "learning/dmp.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "learning/metrics.h"
#include "tests/learning/dmp_test_support.h"
#include "tests/test_util.h"

// Allocation counting for the allocation-free rollout: the test program's malloc forwards to glibc's and
// counts while enabled. Eigen allocates through malloc (and so does operator new), so this sees every heap
// allocation of the library code, which EIGEN_RUNTIME_NO_MALLOC cannot (it would have to be defined when
// the library is compiled). Not under sanitizers, which interpose malloc themselves.
#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define SKILL_NO_MALLOC_COUNTING 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__) || !defined(__GLIBC__)
#define SKILL_NO_MALLOC_COUNTING 1
#endif

#ifndef SKILL_NO_MALLOC_COUNTING
namespace {
std::atomic<bool> g_count_mallocs{false};
std::atomic<long> g_mallocs{0};
}  // namespace
extern "C" void* __libc_malloc(std::size_t size);
extern "C" void* malloc(std::size_t size) noexcept {
  if (g_count_mallocs.load(std::memory_order_relaxed)) g_mallocs.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
#endif

namespace skill::learning {
namespace {

using namespace dmp_testing;  // NOLINT(build/namespaces)
using skill::testing::ExpectThrowNaming;
using skill::testing::MatrixNear;

// Verifies that with the automatic basis count the rollout to the demonstration's own start and goal
// reproduces it within 1 % of the motion range (here far better), and is as smooth (paper eq. 14) within
// the automatic count's 5 % allowance, for demonstrations of 35, 60 and 100 steps with t(0) != 0.
TEST(DmpTest, ReproducesSmoothDemonstrationWithAutomaticCount) {
  for (const Eigen::Index n : {35, 60, 100}) {
    const Demonstration d = Reach(n);
    const DmpModel model = LearnDmp(d.t, d.y);
    model.CheckInvariants();
    EXPECT_GE(model.basis_count(), 1);
    EXPECT_LE(model.basis_count(), 60);
    EXPECT_DOUBLE_EQ(model.tau, 3.0);
    EXPECT_EQ(model.samples, n);
    const ReproductionError error = MeasureReproduction(model, d.t, d.y);
    EXPECT_LT(error.fraction_of_range, 0.01) << "n = " << n << ", K = " << model.basis_count();
    EXPECT_LT(error.fraction_of_range, 0.003) << "n = " << n << ", K = " << model.basis_count();
    EXPECT_LE(error.rms_m, error.max_abs_m * std::sqrt(3.0));
    EXPECT_NEAR(error.fraction_of_range, error.max_abs_m / d.range(), 1e-15);
    Positions rollout;
    RolloutInto(model, model.y0, model.goal, n, 0.0, &rollout);
    EXPECT_LE(Smoothness(rollout), 1.05 * Smoothness(d.y) + 1e-7 * d.range()) << "n = " << n;
    EXPECT_GT(Similarity(rollout, d.y), 0.99);
  }
}

// Verifies that the automatic count is the smallest passing one: one basis function fewer misses the
// position or the smoothness criterion.
TEST(DmpTest, AutomaticCountIsSmallestPassing) {
  const Demonstration d = Reach(100, 0.15, 0.9);
  const DmpModel model = LearnDmp(d.t, d.y);
  const int chosen = model.basis_count();
  ASSERT_GT(chosen, 1);
  auto passes = [&](int count) {
    DmpParams params;
    params.basis_count = count;
    const DmpModel fixed = LearnDmp(d.t, d.y, params);
    Positions rollout;
    RolloutInto(fixed, fixed.y0, fixed.goal, d.t.size(), 0.0, &rollout);
    const bool smooth = Smoothness(rollout) - Smoothness(d.y) <= 0.05 * Smoothness(d.y) + 1e-7 * d.range();
    return MeasureReproduction(fixed, d.t, d.y).fraction_of_range < 0.01 && smooth;
  };
  EXPECT_TRUE(passes(chosen));
  EXPECT_FALSE(passes(chosen - 1)) << "chosen " << chosen;
  // The fixed count reproduces the same model.
  DmpParams params;
  params.basis_count = chosen;
  EXPECT_TRUE(MatrixNear(LearnDmp(d.t, d.y, params).weights, model.weights, 0.0));
}

// Verifies that the paper's configuration (eq. 9-10 formulation, 10 basis functions equally spaced along
// the phase with equal widths, LWR) is selectable, and that it underfits where the automatic count does not.
TEST(DmpTest, PaperFixedTenIsSelectable) {
  const Demonstration d = Reach(100);
  DmpParams paper;
  paper.formulation = DmpFormulation::kPaper;
  paper.spacing = DmpBasisSpacing::kPhase;
  paper.regression = DmpRegression::kLocallyWeighted;
  paper.basis_count = 10;
  const DmpModel model = LearnDmp(d.t, d.y, paper);
  model.CheckInvariants();
  ASSERT_EQ(model.basis_count(), 10);
  ASSERT_EQ(model.weights.rows(), 10);
  const double x_end = std::exp(-paper.alpha_x);
  EXPECT_NEAR(x_end, 0.01, 1e-12);  // alpha_x = ln 100
  for (int i = 0; i < 10; ++i) {
    EXPECT_NEAR(model.centers(i), 1.0 - i * (1.0 - x_end) / 9.0, 1e-15) << i;
    EXPECT_NEAR(model.widths(i), paper.width_scale * (1.0 - x_end) / 9.0, 1e-15) << i;
  }
  const ReproductionError error = MeasureReproduction(model, d.t, d.y);
  EXPECT_TRUE(std::isfinite(error.max_abs_m));
  EXPECT_LT(error.fraction_of_range, 0.2);
  const ReproductionError automatic = MeasureReproduction(LearnDmp(d.t, d.y), d.t, d.y);
  EXPECT_LT(automatic.fraction_of_range, error.fraction_of_range / 10.0);
}

// Verifies that the exact-discretisation rollout matches an independent RK4 integration of the DMP
// equations (200 RK4 steps per sample) for every formulation, goal shift and start option, with a new
// start and goal: the integration error is below 1e-5 of the motion range.
TEST(DmpTest, MatchesIndependentRk4Integration) {
  const Demonstration d = Reach(60, 0.15, 0.9);
  struct Case {
    const char* name;
    DmpParams params;
  };
  std::vector<Case> cases;
  DmpParams p;
  p.goal_shift = DmpGoalShift::kMinimumJerk;
  cases.push_back({"minimum jerk", p});
  p = DmpParams{};
  p.formulation = DmpFormulation::kPaper;
  cases.push_back({"paper", p});
  p = DmpParams{};
  p.goal_shift = DmpGoalShift::kPhase;
  cases.push_back({"phase shift", p});
  p = DmpParams{};
  p.start_at_rest = true;
  p.basis_count = 25;
  cases.push_back({"at rest, 25", p});
  p = DmpParams{};
  p.spacing = DmpBasisSpacing::kPhase;
  p.regression = DmpRegression::kLocallyWeighted;
  p.basis_count = 10;
  cases.push_back({"phase spacing, LWR", p});
  // The demonstrated goal shifts leave a simpler forcing term, which the automatic count meets with 9
  // basis functions: their wider knots put the mixture's Hermite interpolation at 1e-5 of the range, so
  // these cases ask for 3 knots per width (the goal shift itself is evaluated exactly).
  p = DmpParams{};
  p.goal_shift = DmpGoalShift::kDemonstrated;
  p.knots_per_width = 3;
  cases.push_back({"demonstrated", p});
  p.start_at_rest = true;
  cases.push_back({"demonstrated, at rest", p});
  p = DmpParams{};
  p.goal_shift = DmpGoalShift::kDemonstratedSpeed;
  p.knots_per_width = 3;
  cases.push_back({"demonstrated speed", p});
  const Eigen::Vector3d start = d.y.row(0).transpose() + Eigen::Vector3d(0.03, -0.02, 0.01);
  const Eigen::Vector3d goal = d.y.row(59).transpose() + Eigen::Vector3d(-0.02, 0.04, 0.03);
  for (const Case& c : cases) {
    const DmpModel model = LearnDmp(d.t, d.y, c.params);
    for (const double duration : {3.0, 1.7}) {
      Positions fast;
      RolloutInto(model, start, goal, 60, duration, &fast);
      const Positions reference = ReferenceRollout(model, start, goal, 60, duration, 200);
      EXPECT_TRUE(MatrixNear(fast, reference, 1e-5 * d.range())) << c.name << ", duration " << duration;
    }
  }
}

// Verifies temporal scaling: duration 2 tau traces the same path at half the speed (for each goal shift:
// the demonstrated ones add a start velocity in normalised time).
TEST(DmpTest, TemporalScalingHalvesSpeed) {
  const Demonstration d = Reach(100, 0.15, 0.9);
  for (const DmpGoalShift shift : {DmpGoalShift::kMinimumJerk, DmpGoalShift::kDemonstrated,
                                   DmpGoalShift::kDemonstratedSpeed, DmpGoalShift::kPhase}) {
    DmpParams params;
    params.goal_shift = shift;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    const int name = static_cast<int>(shift);
    const Eigen::Vector3d start = model.y0 + Eigen::Vector3d(0.01, 0.02, 0.0);
    const Eigen::Vector3d goal = model.goal + Eigen::Vector3d(0.0, -0.02, 0.01);
    const double dt = 0.03;
    const Trajectory normal = Rollout(model, start, goal, dt);
    const Trajectory slow = Rollout(model, start, goal, dt, 2.0 * model.tau);
    ASSERT_EQ(normal.size(), 101);
    ASSERT_EQ(slow.size(), 201);
    EXPECT_NEAR(normal.t(100), model.tau, 1e-12);
    EXPECT_NEAR(slow.t(200), 2.0 * model.tau, 1e-12);
    for (Eigen::Index k = 0; k <= 100; ++k) {
      EXPECT_TRUE(MatrixNear(slow.x.row(2 * k), normal.x.row(k), 1e-6 * d.range()))
          << "shift " << name << " sample " << k;
    }
    // Same path in twice the time: the mean speed over each pair of samples halves.
    const double normal_length = (normal.x.bottomRows(100) - normal.x.topRows(100)).rowwise().norm().sum();
    const double slow_length = (slow.x.bottomRows(200) - slow.x.topRows(200)).rowwise().norm().sum();
    EXPECT_NEAR(slow_length / (2.0 * model.tau), 0.5 * normal_length / model.tau,
                1e-3 * normal_length / model.tau)
        << "shift " << name;
  }
}

// Verifies that the goal shift's end at t = tau (where the demonstrated shifts' p jumps) is integrated
// as such: instants after tau do not depend on whether tau itself is one of the instants.
TEST(DmpTest, RolloutAtIsExactAcrossTheEndOfTheShift) {
  const Demonstration d = Reach(60, 0.15, 0.9);
  for (const DmpGoalShift shift :
       {DmpGoalShift::kMinimumJerk, DmpGoalShift::kDemonstrated, DmpGoalShift::kDemonstratedSpeed}) {
    DmpParams params;
    params.goal_shift = shift;
    const DmpModel model = LearnDmp(d.t, d.y, params);
    const Eigen::Vector3d start = model.y0 + Eigen::Vector3d(0.03, 0.0, -0.02);
    const Eigen::Vector3d goal = model.goal + Eigen::Vector3d(-0.04, 0.05, 0.01);
    Eigen::VectorXd with(4), without(3);
    with << 0.0, 0.9 * model.tau, model.tau, 1.1 * model.tau;
    without << 0.0, 0.9 * model.tau, 1.1 * model.tau;
    const Positions a = RolloutAt(model, start, goal, with);
    const Positions b = RolloutAt(model, start, goal, without);
    EXPECT_TRUE(MatrixNear(a.row(3), b.row(2), 1e-9 * d.range())) << "shift " << static_cast<int>(shift);
  }
}

// Verifies the time grid of Rollout: every dt from 0, and a last sample at the duration when it is not a
// multiple of dt; RolloutInto gives the same positions on the same instants.
TEST(DmpTest, RolloutSamplingGrid) {
  const Demonstration d = Reach(50);
  const DmpModel model = LearnDmp(d.t, d.y);
  const Trajectory r = Rollout(model, model.y0, model.goal, 0.07);  // 3.0 / 0.07 = 42.86
  ASSERT_EQ(r.size(), 44);
  for (Eigen::Index k = 0; k < 43; ++k) EXPECT_NEAR(r.t(k), 0.07 * k, 1e-12);
  EXPECT_DOUBLE_EQ(r.t(43), 3.0);
  EXPECT_TRUE(MatrixNear(r.x.row(0), model.y0.transpose(), 0.0));
  const Trajectory exact = Rollout(model, model.y0, model.goal, 0.03);
  ASSERT_EQ(exact.size(), 101);
  Positions into;
  RolloutInto(model, model.y0, model.goal, 101, 0.0, &into);
  EXPECT_TRUE(MatrixNear(into, exact.x, 1e-9 * d.range()));
  // dt longer than the duration: just the two ends.
  EXPECT_EQ(Rollout(model, model.y0, model.goal, 10.0).size(), 2);
}

// Verifies that RolloutInto does not allocate when the output already has the right size (and that the
// check can see allocations: resizing the output is one).
TEST(DmpTest, RolloutIntoDoesNotAllocate) {
#ifdef SKILL_NO_MALLOC_COUNTING
  GTEST_SKIP() << "malloc counting is unavailable under sanitizers";
#else
  const Demonstration d = Reach(100);
  std::vector<DmpParams> cases(4);
  cases[1].formulation = DmpFormulation::kPaper;
  cases[2].goal_shift = DmpGoalShift::kDemonstrated;
  cases[3].goal_shift = DmpGoalShift::kDemonstratedSpeed;
  for (const DmpParams& params : cases) {
    const DmpModel model = LearnDmp(d.t, d.y, params);
    Positions out(100, 3);
    const Eigen::Vector3d start = model.y0 + Eigen::Vector3d(0.01, 0.0, 0.0);
    g_mallocs = 0;
    g_count_mallocs = true;
    RolloutInto(model, start, model.goal, 100, 0.0, &out);
    RolloutInto(model, start, model.goal, 100, 5.0, &out);
    g_count_mallocs = false;
    EXPECT_EQ(g_mallocs.load(), 0);
    Positions wrong(7, 3);
    g_mallocs = 0;
    g_count_mallocs = true;
    RolloutInto(model, start, model.goal, 100, 0.0, &wrong);
    g_count_mallocs = false;
    EXPECT_GE(g_mallocs.load(), 1) << "the counter must see the resize";
    EXPECT_TRUE(MatrixNear(wrong, out, 0.0));
  }
#endif
}

// Verifies the regression against closed forms with one basis function, where the normalised mixture is
// the constant w: least squares gives w = sum x f / sum x^2 and LWR w = sum Psi x f / sum Psi x^2, with f
// the forcing target of paper eq. 9 (shape-preserving: f = (y'' + D y') / K - (G - y) + (G - y0) p(u);
// paper: f = (y'' + D y' - K (G - y)) / (G - y0)). The demonstration is a cubic in t, for which the finite
// differences are exact, so the target is known in closed form; so is the start velocity.
TEST(DmpTest, SingleBasisWeightsMatchClosedForm) {
  const Eigen::Index n = 30;
  const double t0 = 0.5, tau = 2.0;
  const Eigen::Array3d c1(0.1, -0.2, 0.05), c2(-0.05, 0.08, 0.02), c3(0.01, 0.02, -0.015);
  Eigen::VectorXd t(n);
  Positions y(n, 3), dy(n, 3), ddy(n, 3);  // derivatives with respect to u = (t - t0) / tau
  for (Eigen::Index k = 0; k < n; ++k) {
    t(k) = t0 + tau * k / (n - 1.0);
    const double s = t(k) - t0;
    y.row(k) = (Eigen::Array3d(0.3, 0.0, 0.1) + c1 * s + c2 * s * s + c3 * s * s * s).matrix().transpose();
    dy.row(k) = (tau * (c1 + 2 * c2 * s + 3 * c3 * s * s)).matrix().transpose();
    ddy.row(k) = (tau * tau * (2 * c2 + 6 * c3 * s)).matrix().transpose();
  }
  const Eigen::RowVector3d y0 = y.row(0), goal = y.row(n - 1);
  struct Case {
    DmpFormulation formulation;
    DmpGoalShift shift;
  };
  for (const Case c : {Case{DmpFormulation::kShapePreserving, DmpGoalShift::kMinimumJerk},
                       Case{DmpFormulation::kShapePreserving, DmpGoalShift::kDemonstrated},
                       Case{DmpFormulation::kPaper, DmpGoalShift::kMinimumJerk}}) {
    const DmpFormulation formulation = c.formulation;
    for (const DmpRegression regression : {DmpRegression::kLeastSquares, DmpRegression::kLocallyWeighted}) {
      DmpParams params;
      params.formulation = formulation;
      params.goal_shift = c.shift;
      params.regression = regression;
      params.basis_count = 1;
      const DmpModel model = LearnDmp(t, y, params);
      const double stiffness = params.alpha_z * params.beta_z;
      Eigen::RowVector3d numerator = Eigen::RowVector3d::Zero();
      double denominator = 0.0;
      for (Eigen::Index k = 0; k < n; ++k) {
        const double u = (t(k) - t0) / tau;
        const double x = std::exp(-params.alpha_x * u);
        const double psi =
            regression == DmpRegression::kLocallyWeighted
                ? std::exp(-std::pow(x - model.centers(0), 2) / (2 * std::pow(model.widths(0), 2)))
                : 1.0;
        const Eigen::RowVector3d spring =
            ddy.row(k) + params.alpha_z * dy.row(k) - stiffness * (goal - y.row(k));
        Eigen::RowVector3d target;
        if (formulation == DmpFormulation::kPaper) {
          target = spring.array() / (goal - y0).array();
        } else if (c.shift == DmpGoalShift::kDemonstrated) {
          target = spring / stiffness + (goal - y0) * DemonstratedShift(model, u);
        } else {
          const double s = MinimumJerk(u);
          const double s1 = 30 * u * u - 60 * u * u * u + 30 * u * u * u * u;
          const double s2 = 60 * u - 180 * u * u + 120 * u * u * u;
          target = spring / stiffness + (goal - y0) * (1.0 - s - (s2 + params.alpha_z * s1) / stiffness);
        }
        numerator += psi * x * target;
        denominator += psi * x * x;
      }
      const Eigen::RowVector3d expected = numerator / denominator;
      EXPECT_TRUE(MatrixNear(model.weights, expected, 1e-7 * expected.norm()))
          << (formulation == DmpFormulation::kPaper ? "paper" : "shape") << ", shift "
          << static_cast<int>(c.shift) << ", "
          << (regression == DmpRegression::kLeastSquares ? "least squares" : "LWR");
      EXPECT_TRUE(MatrixNear(model.start_velocity.transpose(), c1.matrix().transpose(), 1e-12));
    }
  }
}

// Verifies that bad input throws LearningError naming the value.
TEST(DmpTest, RejectsBadInput) {
  const Demonstration d = Reach(30);
  ExpectThrowNaming([&] { LearnDmp(d.t.head(29), d.y); }, "29 timestamps but 30 positions");
  ExpectThrowNaming([&] { LearnDmp(d.t.head(3), d.y.topRows(3)); }, "3 samples, at least 4 needed");
  Positions nan = d.y;
  nan(7, 1) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { LearnDmp(d.t, nan); }, "sample 7: y is not finite");
  Eigen::VectorXd stalled = d.t;
  stalled(5) = stalled(4);
  ExpectThrowNaming([&] { LearnDmp(stalled, d.y); }, "sample 5: time");
  DmpParams params;
  params.beta_z = 5.0;
  ExpectThrowNaming([&] { LearnDmp(d.t, d.y, params); }, "beta_z must be alpha_z / 4 = 6.25");
  params = DmpParams{};
  params.basis_count = 500;
  ExpectThrowNaming([&] { LearnDmp(d.t, d.y, params); }, "basis_count must be in [0, 200], got 500");
  params = DmpParams{};
  params.goal_shift = static_cast<DmpGoalShift>(7);
  ExpectThrowNaming([&] { LearnDmp(d.t, d.y, params); }, "unknown goal_shift 7");
  params = DmpParams{};
  params.alpha_x = -1.0;
  ExpectThrowNaming([&] { LearnDmp(d.t, d.y, params); }, "alpha_x must be in (0, 50], got -1");

  const DmpModel model = LearnDmp(d.t, d.y);
  const Eigen::Vector3d p = model.goal;
  ExpectThrowNaming([&] { Rollout(model, p, p, 0.0); }, "dt must be > 0 s, got 0");
  ExpectThrowNaming([&] { Rollout(model, p, p, -0.1); }, "dt must be > 0 s, got -0.1");
  ExpectThrowNaming([&] { Rollout(model, p, p, 1e-9, 100.0); }, "more than 10^7 samples");
  const Eigen::Vector3d bad(std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0);
  ExpectThrowNaming([&] { Rollout(model, bad, p, 0.1); }, "start is not finite");
  ExpectThrowNaming([&] { Rollout(model, p, bad, 0.1); }, "goal is not finite");
  ExpectThrowNaming([&] { Rollout(model, p, p, 0.1, std::numeric_limits<double>::infinity()); },
                    "duration is not finite");
  Positions out;
  ExpectThrowNaming([&] { RolloutInto(model, p, p, 1, 0.0, &out); }, "steps must be >= 2, got 1");
  ExpectThrowNaming([&] { RolloutInto(model, p, p, 10, 0.0, nullptr); }, "out is null");
  Eigen::VectorXd late(2);
  late << 0.5, 1.0;
  ExpectThrowNaming([&] { RolloutAt(model, p, p, late); }, "t(0) must be 0 s, got 0.5");
  ExpectThrowNaming([&] { MeasureReproduction(model, d.t.head(29), d.y); }, "29 timestamps but 30 positions");
}

// Verifies that CheckInvariants names what is wrong with a broken model, and that rollouts refuse it.
TEST(DmpTest, CheckInvariantsNamesProblem) {
  const Demonstration d = Reach(30);
  const DmpModel good = LearnDmp(d.t, d.y);
  good.CheckInvariants();
  DmpModel m = good;
  m.weights(1, 2) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "weight 1 of z is not finite");
  Positions out(10, 3);
  ExpectThrowNaming([&] { RolloutInto(m, m.y0, m.goal, 10, 0.0, &out); }, "weight 1 of z");
  m = good;
  m.widths.conservativeResize(m.widths.size() - 1);
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "widths for");
  m = good;
  m.tau = 0.0;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "tau must be > 0 s, got 0");
  m = good;
  m.centers(0) = 1.5;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "centre 0 must be in (0, 1], got 1.5");
  m = good;
  m.widths(0) = -1.0;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "width 0 must be > 0, got -1");
  m = good;
  m.start_velocity.x() = std::numeric_limits<double>::infinity();
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "start_velocity is not finite");
  ExpectThrowNaming([] { DmpModel().CheckInvariants(); }, "tau must be > 0 s");
  DmpParams params;
  params.goal_shift = DmpGoalShift::kMinimumJerk;
  m = LearnDmp(d.t, d.y, params);
  m.progress_coefficients = Eigen::VectorXd::LinSpaced(5, 0.0, 1.0);
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "5 progress_coefficients, but only");

  // The progress polynomial of the demonstrated goal shift.
  params.goal_shift = DmpGoalShift::kDemonstrated;
  const DmpModel demonstrated = LearnDmp(d.t, d.y, params);
  demonstrated.CheckInvariants();
  m = demonstrated;
  m.progress_coefficients.resize(0);
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "needs 2 to 33 progress_coefficients, got 0");
  m.progress_coefficients = Eigen::VectorXd::LinSpaced(40, 0.0, 1.0);
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "got 40");
  m = demonstrated;
  m.progress_coefficients(3) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "progress coefficient 3 is not finite");
  m = demonstrated;
  m.progress_coefficients(m.progress_coefficients.size() - 1) = 0.9;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "must run from 0 to 1");
  m = demonstrated;
  m.progress_coefficients(0) = -0.1;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "must run from 0 to 1");
  m = demonstrated;
  m.progress_coefficients(2) = m.progress_coefficients(3) + 0.01;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "progress coefficient 3");
  ExpectThrowNaming([&] { RolloutInto(m, m.y0, m.goal, 10, 0.0, &out); }, "not monotone");
  m = demonstrated;
  m.params.start_at_rest = true;
  ExpectThrowNaming([&] { m.CheckInvariants(); }, "with start_at_rest progress coefficient 1 must be 0");
}

}  // namespace
}  // namespace skill::learning
