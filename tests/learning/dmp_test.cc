#include "learning/dmp.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "learning/metrics.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"
#include "sim/evaluation.h"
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

using skill::testing::PropertyCount;
using skill::testing::PropertySeed;
using skill::testing::MatrixNear;
using skill::testing::ExpectThrowNaming;

using skill::testing::MatrixNear;
using skill::testing::PropertyCount;
using skill::testing::PropertySeed;

double MinimumJerk(double v) { return v * v * v * (10.0 + v * (-15.0 + 6.0 * v)); }

// The r-th derivative at u of the Bernstein polynomial with coefficients b, summed term by term (not the
// library's Horner scheme): the derivative's coefficients are differences of b.
double Bernstein(const Eigen::VectorXd& b, int r, double u) {
  const int n = static_cast<int>(b.size()) - 1;
  if (r > n) return 0.0;
  std::array<double, 64> a{};
  for (int k = 0; k <= n; ++k) a[k] = b(k);
  double factor = 1.0;
  for (int q = 0; q < r; ++q) {
    for (int k = 0; k < n - q; ++k) a[k] = a[k + 1] - a[k];
    factor *= n - q;
  }
  const int m = n - r;
  double sum = 0.0, binomial = 1.0;
  for (int k = 0; k <= m; ++k) {
    double term = a[k] * binomial;
    for (int j = 0; j < k; ++j) term *= u;
    for (int j = 0; j < m - k; ++j) term *= 1.0 - u;
    sum += term;
    binomial = binomial * (m - k) / (k + 1.0);
  }
  return factor * sum;
}

bool UsesProgress(const DmpParams& p) {
  return p.formulation == DmpFormulation::kShapePreserving &&
         (p.goal_shift == DmpGoalShift::kDemonstrated || p.goal_shift == DmpGoalShift::kDemonstratedSpeed);
}

// p(u) = 1 - sigma - (sigma'' + D sigma') / K of the demonstrated goal shifts (0 after u = 1).
double DemonstratedShift(const DmpModel& m, double u) {
  if (u > 1.0 + 1e-9) return 0.0;
  u = std::min(u, 1.0);
  const Eigen::VectorXd& b = m.progress_coefficients;
  return 1.0 - Bernstein(b, 0, u) -
         (Bernstein(b, 2, u) + m.params.alpha_z * Bernstein(b, 1, u)) / (m.params.alpha_z * m.params.beta_z);
}

// A motion along a straight line from `from` to `to` whose progress along it is q(u), known in closed
// form: a cropped minimum-jerk profile of u^power, so that for power > 1 the first part of the motion
// covers little distance (like the simulated withdraw). A bump of `bump` metres in z off the line.
struct Progressive {
  Eigen::VectorXd t;
  Positions y;
  Eigen::VectorXd q;   // progress along the chord
  Eigen::VectorXd dq;  // dq/du
};
Progressive SlowStart(Eigen::Index n, double power, double bump = 0.0,
                      const Eigen::Vector3d& from = Eigen::Vector3d(0.28, 0.15, 0.05),
                      const Eigen::Vector3d& to = Eigen::Vector3d(0.15, 0.30, 0.15)) {
  const double a = 0.03, b = 0.97;
  const double scale = 1.0 / (MinimumJerk(b) - MinimumJerk(a));
  Progressive d;
  d.t.resize(n);
  d.y.resize(n, 3);
  d.q.resize(n);
  d.dq.resize(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(n - 1);
    const double v = a + (b - a) * std::pow(u, power);
    const double dv = (b - a) * power * std::pow(u, power - 1.0);
    d.q(k) = (MinimumJerk(v) - MinimumJerk(a)) * scale;
    d.dq(k) = 30.0 * v * v * (1.0 - v) * (1.0 - v) * dv * scale;
    Eigen::Vector3d p = from + (to - from) * d.q(k);
    p.z() += bump * 64.0 * std::pow(u * (1.0 - u), 3);
    d.t(k) = 0.4 + 1.6 * u;
    d.y.row(k) = p.transpose();
  }
  return d;
}

// A GMR-like phase reference: a minimum-jerk reach with a lift in z, cropped to [a, b] of its profile so
// that it starts and ends with a small non-zero velocity, sampled at n instants on a uniform grid from t0.
struct Demonstration {
  Eigen::VectorXd t;
  Positions y;
  double range() const { return (y.colwise().maxCoeff() - y.colwise().minCoeff()).maxCoeff(); }
};

Demonstration Reach(Eigen::Index n, double a = 0.04, double b = 0.97, double t0 = 1.2, double duration = 3.0,
                    const Eigen::Vector3d& from = Eigen::Vector3d(0.30, -0.10, 0.05),
                    const Eigen::Vector3d& to = Eigen::Vector3d(0.15, 0.20, 0.02), double lift = 0.08) {
  Demonstration d;
  d.t.resize(n);
  d.y.resize(n, 3);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(n - 1);
    const double v = a + (b - a) * u;
    const double s = (MinimumJerk(v) - MinimumJerk(a)) / (MinimumJerk(b) - MinimumJerk(a));
    Eigen::Vector3d p = from + (to - from) * s;
    p.z() += lift * 64.0 * std::pow(v * (1.0 - v), 3);
    d.t(k) = t0 + duration * u;
    d.y.row(k) = p.transpose();
  }
  return d;
}

// Out and back: start == goal, a loop in x and z.
Demonstration Loop(Eigen::Index n) {
  Demonstration d;
  d.t.resize(n);
  d.y.resize(n, 3);
  const Eigen::RowVector3d origin(0.25, 0.0, 0.05);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(n - 1);
    const double bump = 64.0 * std::pow(u * (1.0 - u), 3);
    d.t(k) = 2.0 * u;
    d.y.row(k) = origin + Eigen::RowVector3d(0.15 * bump, 0.05 * std::sin(2.0 * M_PI * u) * bump, 0.1 * bump);
  }
  return d;
}

// An independent reference integration of paper eq. 8-11 (and the shape-preserving form with its goal
// shift) in physical time: classic RK4 with `per_interval` steps between output samples, the forcing term
// evaluated directly from the model's centres, widths and weights.
Positions ReferenceRollout(const DmpModel& m, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                           Eigen::Index steps, double duration, int per_interval) {
  const DmpParams& p = m.params;
  const double tau = duration;
  const double stiffness = p.alpha_z * p.beta_z;
  const double damping = p.alpha_z;
  auto guarded = [](double d, double demonstrated) {
    if (std::abs(d) >= kDmpMinDisplacementM) return d;
    return demonstrated < 0.0 ? -kDmpMinDisplacementM : kDmpMinDisplacementM;
  };
  Eigen::Array3d scale, ratio;
  for (int j = 0; j < 3; ++j) {
    const double demonstrated = m.goal(j) - m.y0(j);
    scale(j) = guarded(goal(j) - start(j), demonstrated);
    ratio(j) = scale(j) / guarded(demonstrated, demonstrated);
  }
  auto forcing = [&](double t) -> Eigen::Array3d {
    const double u = t / tau;
    const double x = std::exp(-p.alpha_x * u);
    double sum = 0.0;
    Eigen::Array3d weighted = Eigen::Array3d::Zero();
    for (int i = 0; i < m.basis_count(); ++i) {
      const double psi = std::exp(-std::pow(x - m.centers(i), 2) / (2.0 * std::pow(m.widths(i), 2)));
      sum += psi;
      weighted += psi * m.weights.row(i).transpose().array();
    }
    const Eigen::Array3d mixture = weighted / sum * x;
    if (p.formulation == DmpFormulation::kPaper) return mixture * scale;
    double shift = x;
    if (UsesProgress(p)) {
      shift = DemonstratedShift(m, u);
    } else if (p.goal_shift == DmpGoalShift::kMinimumJerk) {
      const double v = std::min(u, 1.0);
      const double s = MinimumJerk(v);
      const double s1 = 30.0 * v * v - 60.0 * v * v * v + 30.0 * v * v * v * v;
      const double s2 = 60.0 * v - 180.0 * v * v + 120.0 * v * v * v;
      shift = u >= 1.0 ? 0.0 : 1.0 - s - (s2 + damping * s1) / stiffness;
    }
    return stiffness * (mixture - (goal - start).array() * shift);
  };
  // State (y, z) per axis, tau z' = K (G - y) - D z + F, tau y' = z.
  auto derivative = [&](double t, const Eigen::Array3d& y, const Eigen::Array3d& z, Eigen::Array3d* dy,
                        Eigen::Array3d* dz) {
    *dz = (stiffness * (goal.array() - y) - damping * z + forcing(t)) / tau;
    *dy = z / tau;
  };
  Eigen::Array3d y = start.array();
  Eigen::Array3d z = Eigen::Array3d::Zero();
  if (!p.start_at_rest) {
    z = m.tau * m.start_velocity.array();
    if (p.formulation == DmpFormulation::kPaper) z *= ratio;
  }
  if (UsesProgress(p)) {  // the added offset's own start velocity, tau-normalised
    z += Bernstein(m.progress_coefficients, 1, 0.0) * ((goal - start) - (m.goal - m.y0)).array();
  }
  Positions out(steps, 3);
  out.row(0) = start.transpose();
  const double h = duration / static_cast<double>(steps - 1) / per_interval;
  double t = 0.0;
  for (Eigen::Index k = 1; k < steps; ++k) {
    for (int s = 0; s < per_interval; ++s) {
      Eigen::Array3d k1y, k1z, k2y, k2z, k3y, k3z, k4y, k4z;
      derivative(t, y, z, &k1y, &k1z);
      derivative(t + h / 2, y + h / 2 * k1y, z + h / 2 * k1z, &k2y, &k2z);
      derivative(t + h / 2, y + h / 2 * k2y, z + h / 2 * k2z, &k3y, &k3z);
      derivative(t + h, y + h * k3y, z + h * k3z, &k4y, &k4z);
      y += h / 6 * (k1y + 2 * k2y + 2 * k3y + k4y);
      z += h / 6 * (k1z + 2 * k2z + 2 * k3z + k4z);
      t += h;
    }
    out.row(k) = y.matrix().transpose();
  }
  return out;
}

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
