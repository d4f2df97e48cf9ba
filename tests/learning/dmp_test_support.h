// Demonstrations with known closed forms and an independent RK4 integration of the DMP equations, shared by the
// DMP tests (dmp_test.cc, dmp_goal_shift_test.cc).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/Core>

#include "core/angles.h"
#include "learning/dmp.h"

namespace skill::learning::dmp_testing {

inline double MinimumJerk(double v) { return v * v * v * (10.0 + v * (-15.0 + 6.0 * v)); }

// The r-th derivative at u of the Bernstein polynomial with coefficients b, summed term by term (not the
// library's Horner scheme): the derivative's coefficients are differences of b.
inline double Bernstein(const Eigen::VectorXd& b, int r, double u) {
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

inline bool UsesProgress(const DmpParams& p) {
  return p.formulation == DmpFormulation::kShapePreserving &&
         (p.goal_shift == DmpGoalShift::kDemonstrated || p.goal_shift == DmpGoalShift::kDemonstratedSpeed);
}

// p(u) = 1 - sigma - (sigma'' + D sigma') / K of the demonstrated goal shifts (0 after u = 1).
inline double DemonstratedShift(const DmpModel& m, double u) {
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
inline Progressive SlowStart(Eigen::Index n, double power, double bump = 0.0,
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

inline Demonstration Reach(Eigen::Index n, double a = 0.04, double b = 0.97, double t0 = 1.2, double duration = 3.0,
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
inline Demonstration Loop(Eigen::Index n) {
  Demonstration d;
  d.t.resize(n);
  d.y.resize(n, 3);
  const Eigen::RowVector3d origin(0.25, 0.0, 0.05);
  for (Eigen::Index k = 0; k < n; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(n - 1);
    const double bump = 64.0 * std::pow(u * (1.0 - u), 3);
    d.t(k) = 2.0 * u;
    d.y.row(k) = origin + Eigen::RowVector3d(0.15 * bump, 0.05 * std::sin(2.0 * core::kPi * u) * bump, 0.1 * bump);
  }
  return d;
}

// An independent reference integration of paper eq. 8-11 (and the shape-preserving form with its goal
// shift) in physical time: classic RK4 with `per_interval` steps between output samples, the forcing term
// evaluated directly from the model's centres, widths and weights.
inline Positions ReferenceRollout(const DmpModel& m, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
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

}  // namespace skill::learning::dmp_testing
