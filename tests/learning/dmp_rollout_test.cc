// The DMP rollout's accuracy on learned skills against an independent fine integration, and the prepared rollout
// (PreparedRollout, which GenerateTask uses) against learning::Rollout.
#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "learning/dmp.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

const SkillModel& SimulatedSkill() {
  static const SkillModel skill = [] {
    std::vector<Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(10, 1001)) demos.push_back(d.trajectory);
    return LearnSkill(demos);
  }();
  return skill;
}

double Choose(int n, int k) {
  double c = 1.0;
  for (int i = 1; i <= k; ++i) c = c * (n - k + i) / i;
  return c;
}

// d^r/du^r of the Bernstein polynomial sum_k b_k C(n, k) u^k (1 - u)^(n - k), r = 0..3, by its r-th forward
// differences: n! / (n - r)! sum_k (Delta^r b)_k C(n - r, k) u^k (1 - u)^(n - r - k).
double BernsteinDerivative(const Eigen::VectorXd& b, int r, double u) {
  const int n = static_cast<int>(b.size()) - 1;
  if (r > n) return 0.0;
  std::vector<double> d(b.data(), b.data() + b.size());
  for (int j = 0; j < r; ++j) {
    for (int k = 0; k + 1 < static_cast<int>(d.size()); ++k) d[k] = d[k + 1] - d[k];
    d.pop_back();
  }
  const int m = n - r;
  double sum = 0.0;
  for (int k = 0; k <= m; ++k) sum += d[k] * Choose(m, k) * std::pow(u, k) * std::pow(1.0 - u, m - k);
  double factor = 1.0;
  for (int j = 0; j < r; ++j) factor *= n - j;
  return factor * sum;
}

// Paper eq. 8-11 with the shape-preserving goal shift, integrated in physical time by classic RK4 with steps of
// `h` seconds (the last step to each output instant shorter), the forcing evaluated from the model's centres,
// widths and weights at every stage. Positions at `t` (t(0) = 0, within [0, tau]).
Positions FineReference(const DmpModel& m, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                        const Eigen::VectorXd& t, double h) {
  const DmpParams& p = m.params;
  const double tau = m.tau;
  const double K = p.alpha_z * p.beta_z, D = p.alpha_z;
  const bool progress = p.formulation == DmpFormulation::kShapePreserving &&
                        (p.goal_shift == DmpGoalShift::kDemonstrated || p.goal_shift == DmpGoalShift::kDemonstratedSpeed);
  auto guard = [](double d, double demonstrated) {
    return std::abs(d) >= kDmpMinDisplacementM ? d : (demonstrated < 0.0 ? -kDmpMinDisplacementM : kDmpMinDisplacementM);
  };
  Eigen::Array3d scale, ratio;
  for (int j = 0; j < 3; ++j) {
    const double demonstrated = m.goal(j) - m.y0(j);
    scale(j) = guard(goal(j) - start(j), demonstrated);
    ratio(j) = scale(j) / guard(demonstrated, demonstrated);
  }
  // Goal shift p(u) of the shape-preserving form (eq. 9 with -K (G - y0) p).
  auto shift = [&](double u) {
    switch (p.goal_shift) {
      case DmpGoalShift::kPhase: return std::exp(-p.alpha_x * u);
      case DmpGoalShift::kMinimumJerk: {
        if (u >= 1.0) return 0.0;
        const double s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
        const double s1 = 30.0 * u * u * (1.0 - u) * (1.0 - u);
        const double s2 = 60.0 * u - 180.0 * u * u + 120.0 * u * u * u;
        return 1.0 - s - (s2 + D * s1) / K;
      }
      default: {
        if (u > 1.0) return 0.0;
        const Eigen::VectorXd& b = m.progress_coefficients;
        return 1.0 - BernsteinDerivative(b, 0, u) - (BernsteinDerivative(b, 2, u) + D * BernsteinDerivative(b, 1, u)) / K;
      }
    }
  };
  auto forcing = [&](double time) -> Eigen::Array3d {
    const double u = time / tau;
    const double x = std::exp(-p.alpha_x * u);  // eq. 8
    double sum = 0.0;
    Eigen::Array3d weighted = Eigen::Array3d::Zero();
    for (int i = 0; i < m.basis_count(); ++i) {  // eq. 11
      const double psi = std::exp(-(x - m.centers(i)) * (x - m.centers(i)) / (2.0 * m.widths(i) * m.widths(i)));
      sum += psi;
      weighted += psi * m.weights.row(i).transpose().array();
    }
    const Eigen::Array3d phi_x = weighted / sum * x;  // eq. 10 without its scale
    if (p.formulation == DmpFormulation::kPaper) return phi_x * scale;
    return K * (phi_x - (goal - start).array() * shift(u));
  };
  // tau z' = K (G - y) - D z + F, tau y' = z (eq. 9).
  auto rates = [&](double time, const Eigen::Array3d& y, const Eigen::Array3d& z, Eigen::Array3d* dy,
                   Eigen::Array3d* dz) {
    *dz = (K * (goal.array() - y) - D * z + forcing(time)) / tau;
    *dy = z / tau;
  };
  Eigen::Array3d y = start.array(), z = Eigen::Array3d::Zero();
  if (!p.start_at_rest) {
    z = tau * m.start_velocity.array();
    if (p.formulation == DmpFormulation::kPaper) z *= ratio;
  }
  if (progress) z += BernsteinDerivative(m.progress_coefficients, 1, 0.0) * ((goal - start) - (m.goal - m.y0)).array();
  Positions out(t.size(), 3);
  out.row(0) = start.transpose();
  double now = 0.0;
  for (Eigen::Index k = 1; k < t.size(); ++k) {
    while (now < t(k) - 1e-12) {
      const double step = std::min(h, t(k) - now);
      Eigen::Array3d k1y, k1z, k2y, k2z, k3y, k3z, k4y, k4z;
      rates(now, y, z, &k1y, &k1z);
      rates(now + step / 2, y + step / 2 * k1y, z + step / 2 * k1z, &k2y, &k2z);
      rates(now + step / 2, y + step / 2 * k2y, z + step / 2 * k2z, &k3y, &k3z);
      rates(now + step, y + step * k3y, z + step * k3z, &k4y, &k4z);
      y += step / 6 * (k1y + 2 * k2y + 2 * k3y + k4y);
      z += step / 6 * (k1z + 2 * k2z + 2 * k3z + k4z);
      now += step;
    }
    out.row(k) = y.matrix().transpose();
  }
  return out;
}

// Seeded starts and goals within 5 cm of the demonstrated ones, per axis.
std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> NearbyLegs(const DmpModel& m, int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> offset(-0.05, 0.05);
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> legs;
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector3d a(offset(rng), offset(rng), offset(rng)), b(offset(rng), offset(rng), offset(rng));
    legs.emplace_back(m.y0 + a, m.goal + b);
  }
  return legs;
}

// Verifies that the rollout of the simulated skill's three phases at the server's 50 Hz (dt = 0.02 s), from and to
// seeded starts and goals within 5 cm of the demonstrated ones, stays within 1e-6 m of an independent RK4
// integration of paper eq. 8-11 at 0.1 ms steps.
TEST(DmpRolloutTest, LearnedSkillMatchesFineReferenceIntegration) {
  const SkillModel& skill = SimulatedSkill();
  for (Phase phase : kPhases) {
    const DmpModel& m = skill.primitive(phase).dmp;
    double worst = 0.0;
    for (const auto& [start, goal] : NearbyLegs(m, 4, 7u + static_cast<unsigned>(phase))) {
      const Trajectory fast = Rollout(m, start, goal, 0.02);
      const Positions reference = FineReference(m, start, goal, fast.t, 1e-4);
      const double error = (fast.x - reference).cwiseAbs().maxCoeff();
      worst = std::max(worst, error);
      EXPECT_LE(error, 1e-6) << PhaseName(phase) << " from " << start.transpose() << " to " << goal.transpose();
    }
    RecordProperty(std::string("worst_error_m_") + PhaseName(phase), std::to_string(worst));
    std::printf("  %s: %d basis functions, worst |rollout - RK4 0.1 ms| = %.2e m\n", PhaseName(phase),
                m.basis_count(), worst);
  }
}

// Verifies that a prepared rollout gives learning::Rollout's instants and positions (to rounding) for many starts
// and goals, with the demonstrated duration and with temporal scaling.
TEST(DmpRolloutTest, PreparedRolloutEqualsRollout) {
  const SkillModel& skill = SimulatedSkill();
  for (Phase phase : kPhases) {
    const DmpModel& m = skill.primitive(phase).dmp;
    for (double duration : {0.0, 1.7 * m.tau}) {
      const PreparedRollout prepared(m, 0.02, duration);
      for (const auto& [start, goal] : NearbyLegs(m, 6, 100u + static_cast<unsigned>(phase))) {
        const Trajectory direct = Rollout(m, start, goal, 0.02, duration);
        const Trajectory reused = prepared.Rollout(start, goal);
        ASSERT_EQ(reused.t.size(), direct.t.size());
        EXPECT_TRUE(MatrixNear(reused.t, direct.t, 0.0)) << PhaseName(phase);
        EXPECT_TRUE(MatrixNear(reused.x, direct.x, 1e-12)) << PhaseName(phase) << ", duration " << duration;
        EXPECT_EQ(reused.x.row(0), start.transpose()) << "the first sample is the start exactly";
      }
    }
  }
  EXPECT_THROW(PreparedRollout(skill.primitive(Phase::kWithdraw).dmp, 0.0), LearningError);
  const PreparedRollout prepared(skill.primitive(Phase::kWithdraw).dmp, 0.02);
  EXPECT_THROW(prepared.Rollout(Eigen::Vector3d(NAN, 0, 0), Eigen::Vector3d::Zero()), LearningError);
}

// Verifies that GenerateTask, which prepares each phase's rollout once for all operations, equals the phases
// rolled out one by one with learning::Rollout and concatenated (operations chained: each from P_final).
TEST(DmpRolloutTest, TaskEqualsPhaseByPhaseRollouts) {
  const SkillModel& skill = SimulatedSkill();
  TaskPoints points;
  points.chain_operations = true;
  points.initial = Eigen::Vector3d(0.25, -0.22, 0.15);
  points.final_point = Eigen::Vector3d(0.22, 0.22, 0.15);
  for (int i = 0; i < 4; ++i) {
    points.operations.emplace_back(Eigen::Vector3d(0.30 + 0.01 * i, -0.14 + 0.02 * i, 0.05),
                                   Eigen::Vector3d(0.28 - 0.01 * i, 0.15 + 0.01 * i, 0.055));
  }
  const double dt = 0.02;
  const TaskTrajectory task = GenerateTask(skill, points, dt);
  Eigen::Index row = 0;
  Eigen::Vector3d current = points.initial;
  for (const auto& [pick, place] : points.operations) {
    const auto legs = PhaseLegs(current, pick, place, points.final_point);
    for (Phase phase : kPhases) {
      const auto& [from, to] = legs[static_cast<int>(phase)];
      const Trajectory piece = Rollout(skill.primitive(phase).dmp, from, to, dt);
      const Eigen::Index skip = row == 0 ? 0 : 1;
      const Eigen::Index keep = piece.size() - skip;
      EXPECT_TRUE(MatrixNear(task.trajectory.x.middleRows(row, keep), piece.x.bottomRows(keep), 1e-12))
          << PhaseName(phase) << " at row " << row;
      row += keep;
    }
    current = points.final_point;
  }
  EXPECT_EQ(row, task.trajectory.size());
}

}  // namespace
}  // namespace skill::learning
