// The DMP's transformation system in normalised time, shared by the fit (dmp_fit.cc) and the rollouts
// (dmp.cc): the goal shifts, the basis mixture (paper eq. 10-11), the forcing of the transformation system
// (paper eq. 9) and its exact integration. Internal to learning/dmp*.cc; not part of the library's API.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "learning/dmp.h"

namespace skill::learning::dmp_internal {

// The integrator works in normalised time u = t / tau, where the transformation system (paper eq. 9) reads
//   e'' = -omega^2 e - 2 omega e' + F(u),   e = y - G, ' = d/du, omega = alpha_z / 2,
// because critical damping means K = alpha_z beta_z = omega^2 and D = alpha_z = 2 omega. The path in u is
// then the same for every duration: temporal scaling only rescales the clock.
//
// The three axes are packed into 4-wide arrays (last lane unused) so that Eigen vectorises them.
using Lanes = Eigen::Array4d;

inline Lanes ToLanes(const Eigen::Vector3d& v) { return Lanes(v(0), v(1), v(2), 0.0); }

// Goal shift p(u) and dp/du of the shape-preserving form (see DmpGoalShift::kMinimumJerk).
inline void MinimumJerkShift(double u, double inverse_stiffness, double damping, double* p, double* dp) {
  if (u > 1.0) {
    *p = 0.0;
    *dp = 0.0;
    return;
  }
  u = std::max(u, 0.0);
  const double u2 = u * u;
  const double u3 = u2 * u;
  const double s = u3 * (10.0 + u * (-15.0 + 6.0 * u));
  const double s1 = 30.0 * u2 * (1.0 + u * (-2.0 + u));
  const double s2 = 60.0 * u * (1.0 + u * (-3.0 + 2.0 * u));
  const double s3 = 60.0 + u * (-360.0 + 360.0 * u);
  *p = 1.0 - s - (s2 + damping * s1) * inverse_stiffness;
  *dp = -s1 - (s3 + damping * s2) * inverse_stiffness;
}

// Binomial coefficient C(n, k) as a double (exact for the degrees used here).
inline double Binomial(int n, int k) {
  double c = 1.0;
  for (int i = 1; i <= k; ++i) c = c * static_cast<double>(n - k + i) / static_cast<double>(i);
  return c;
}

// The demonstrated goal shifts, p = 1 - sigma - (sigma_uu + D sigma_u) / K and dp/du (as kMinimumJerk's),
// with sigma the Bernstein polynomial of DmpModel::progress_coefficients. Its first three derivatives are
// Bernstein polynomials too; raised to the same degree, all four are evaluated in one Horner pass over
// four lanes.
class ProgressShift {
 public:
  ProgressShift(const Eigen::VectorXd& coefficients, double inverse_stiffness, double damping)
      : degree_(static_cast<int>(coefficients.size()) - 1),
        inverse_stiffness_(inverse_stiffness),
        damping_(damping) {
    if (degree_ < 1) return;
    const int n = degree_;
    // Row r: the coefficients of the r-th derivative (degree n - r), then raised to degree n.
    std::array<std::array<double, kMaxDmpProgressDegree + 1>, 4> c{};
    for (int k = 0; k <= n; ++k) c[0][k] = coefficients(k);
    for (int r = 1; r < 4; ++r) {
      for (int k = 0; k + r <= n; ++k) c[r][k] = (n - r + 1) * (c[r - 1][k + 1] - c[r - 1][k]);
    }
    for (int r = 1; r < 4 && r <= n; ++r) {
      for (int m = n - r; m < n; ++m) {  // degree m -> m + 1: e_k = k/(m+1) a_{k-1} + (1 - k/(m+1)) a_k
        double previous = c[r][0];
        for (int k = 1; k <= m; ++k) {
          const double current = c[r][k];
          const double a = static_cast<double>(k) / (m + 1);
          c[r][k] = a * previous + (1.0 - a) * current;
          previous = current;
        }
        c[r][m + 1] = previous;
      }
    }
    for (int k = 0; k <= n; ++k) scaled_[k] = Binomial(n, k) * Lanes(c[0][k], c[1][k], c[2][k], c[3][k]);
    for (int k = 0; k <= n; ++k) reversed_[k] = scaled_[n - k];
  }

  // For 0 <= u <= 1.
  void Evaluate(double u, Lanes* values) const {
    // sum_k a_k C(n,k) u^k (1-u)^(n-k) = (1-u)^n sum_k a_k C(n,k) t^k with t = u / (1 - u), mirrored above
    // u = 1/2 (t = (1 - u) / u with the coefficients reversed) so that t <= 1: the terms are those of
    // the basis, which keeps it stable. Even and odd powers run as two independent Horner chains.
    const bool mirrored = u > 0.5;
    const double w = mirrored ? u : 1.0 - u;
    const double t = mirrored ? (1.0 - u) / u : u / (1.0 - u);
    const Lanes* c = mirrored ? reversed_.data() : scaled_.data();
    const double t2 = t * t;
    const int top_even = degree_ & ~1;
    const int top_odd = (degree_ & 1) != 0 ? degree_ : degree_ - 1;
    Lanes even = c[top_even];
    Lanes odd = top_odd >= 1 ? c[top_odd] : Lanes::Zero();
    for (int k_even = top_even - 2, k_odd = top_odd - 2; k_even >= 0; k_even -= 2, k_odd -= 2) {
      even = even * t2 + c[k_even];
      if (k_odd >= 1) odd = odd * t2 + c[k_odd];
    }
    *values = even + odd * t;
    double power = 1.0, square = w;
    for (int e = degree_; e > 0; e >>= 1) {
      if (e & 1) power *= square;
      square *= square;
    }
    *values *= power;  // sigma, sigma_u, sigma_uu, sigma_uuu
  }

  void Evaluate(double u, double* p, double* dp) const {
    Lanes s;
    Evaluate(u, &s);
    *p = 1.0 - s(0) - (s(2) + damping_ * s(1)) * inverse_stiffness_;
    *dp = -s(1) - (s(3) + damping_ * s(2)) * inverse_stiffness_;
  }

 private:
  int degree_;
  double inverse_stiffness_;
  double damping_;
  std::array<Lanes, kMaxDmpProgressDegree + 1> scaled_;    // C(n,k) times the raised coefficients
  std::array<Lanes, kMaxDmpProgressDegree + 1> reversed_;  // the same from k = n down
};

// Per-axis scale of paper eq. 10, guarded as kDmpMinDisplacementM describes.
inline double GuardedDisplacement(double displacement, double demonstrated) {
  if (std::abs(displacement) >= kDmpMinDisplacementM) return displacement;
  return demonstrated < 0.0 ? -kDmpMinDisplacementM : kDmpMinDisplacementM;
}

inline Eigen::Array3d PaperScale(const Eigen::Vector3d& displacement, const Eigen::Vector3d& demonstrated) {
  Eigen::Array3d d;
  for (int j = 0; j < 3; ++j) d(j) = GuardedDisplacement(displacement(j), demonstrated(j));
  return d;
}

// Centres and widths of the basis functions (paper eq. 11).
inline void MakeBasis(int count, const DmpParams& params, Eigen::VectorXd* centers, Eigen::VectorXd* widths) {
  centers->resize(count);
  widths->resize(count);
  const double x_end = std::exp(-params.alpha_x);
  for (int i = 0; i < count; ++i) {
    const double f = count == 1 ? 0.0 : static_cast<double>(i) / static_cast<double>(count - 1);
    (*centers)(i) =
        params.spacing == DmpBasisSpacing::kTime ? std::exp(-params.alpha_x * f) : 1.0 - f * (1.0 - x_end);
  }
  for (int i = 0; i < count; ++i) {
    double gap;
    if (count == 1) {
      gap = 1.0 - x_end;
    } else if (i == 0) {
      gap = (*centers)(0) - (*centers)(1);
    } else if (i == count - 1) {
      gap = (*centers)(i - 1) - (*centers)(i);
    } else {
      gap = 0.5 * ((*centers)(i - 1) - (*centers)(i + 1));
    }
    (*widths)(i) = params.width_scale * gap;
  }
}

// The basis mixture g(u) = x phi(x) of paper eq. 10-11 (without the (G - y0) of kPaper) and dg/du, per
// axis; it depends on the model only. One exp per basis function and evaluation.
class BasisMixture {
 public:
  explicit BasisMixture(const DmpModel& model) : count_(model.basis_count()), alpha_x_(model.params.alpha_x) {
    double finest = 1.0;  // narrowest basis width in u: a Gaussian of width sigma in x spans sigma/(alpha_x c)
    for (int i = 0; i < count_; ++i) {
      centers_[i] = model.centers(i);
      inverse_two_sigma2_[i] = 0.5 / (model.widths(i) * model.widths(i));
      weights_[i] = ToLanes(model.weights.row(i).transpose());
      finest = std::min(finest, model.widths(i) / (alpha_x_ * model.centers(i)));
    }
    const double knots = std::ceil(model.params.knots_per_width / finest - 1e-9);
    knot_spacing_ = 1.0 / std::max(1.0, knots);
  }

  double knot_spacing() const { return knot_spacing_; }

  void Evaluate(double u, Lanes* g, Lanes* dg) const {
    const double x = std::exp(-alpha_x_ * u);
    // Shifting every exponent by the largest keeps the normalised mixture exact where all would underflow;
    // terms below exp(-40) of the largest are negligible.
    std::array<double, kMaxDmpBasisCount> exponent;
    double top = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < count_; ++i) {
      const double d = x - centers_[i];
      exponent[i] = -d * d * inverse_two_sigma2_[i];
      top = std::max(top, exponent[i]);
    }
    double s0 = 0.0, ds0 = 0.0;
    Lanes s1 = Lanes::Zero(), ds1 = Lanes::Zero();
    for (int i = 0; i < count_; ++i) {
      const double shifted = exponent[i] - top;
      if (shifted < -40.0) continue;
      const double psi = std::exp(shifted);
      const double dpsi = -2.0 * inverse_two_sigma2_[i] * (x - centers_[i]) * psi;  // d psi / dx
      s0 += psi;
      ds0 += dpsi;
      s1 += weights_[i] * psi;
      ds1 += weights_[i] * dpsi;
    }
    const Lanes phi = s1 / s0;
    const Lanes dphi = (ds1 - phi * ds0) / s0;
    *g = x * phi;
    *dg = (phi + x * dphi) * (-alpha_x_ * x);
  }

 private:
  int count_;
  double alpha_x_;
  std::array<double, kMaxDmpBasisCount> centers_;
  std::array<double, kMaxDmpBasisCount> inverse_two_sigma2_;
  std::array<Lanes, kMaxDmpBasisCount> weights_;
  double knot_spacing_ = 1.0;
};

// The basis mixture as a C1 piecewise cubic (Hermite) through uniform knots j * H; a cursor that moves
// forward, evaluating each knot once.
class MixtureInterpolant {
 public:
  explicit MixtureInterpolant(const BasisMixture& mixture)
      : mixture_(mixture), h_(mixture.knot_spacing()), inverse_h_(1.0 / h_) {}

  void Evaluate(double u, Lanes* g, Lanes* dg) {
    // A knot belongs to the interval on its left, so u = 1 does not need the knot after it.
    const long j = std::max(0L, static_cast<long>(std::ceil(u * inverse_h_)) - 1);
    if (j != interval_) {
      if (j == interval_ + 1) {
        g_a_ = g_b_;
        hdg_a_ = hdg_b_;
      } else {
        mixture_.Evaluate(static_cast<double>(j) * h_, &g_a_, &hdg_a_);
        hdg_a_ *= h_;
      }
      mixture_.Evaluate(static_cast<double>(j + 1) * h_, &g_b_, &hdg_b_);
      hdg_b_ *= h_;
      interval_ = j;
    }
    const double s = u * inverse_h_ - static_cast<double>(j);
    const double s2 = s * s;
    const double s3 = s2 * s;
    *g = (2.0 * s3 - 3.0 * s2 + 1.0) * g_a_ + (s3 - 2.0 * s2 + s) * hdg_a_ + (3.0 * s2 - 2.0 * s3) * g_b_ +
         (s3 - s2) * hdg_b_;
    *dg = ((6.0 * s2 - 6.0 * s) * inverse_h_) * (g_a_ - g_b_) +
          (3.0 * s2 - 4.0 * s + 1.0) * inverse_h_ * hdg_a_ + (3.0 * s2 - 2.0 * s) * inverse_h_ * hdg_b_;
  }

 private:
  const BasisMixture& mixture_;
  double h_;
  double inverse_h_;
  long interval_ = -2;
  Lanes g_a_, hdg_a_, g_b_, hdg_b_;  // values and h * derivatives at the interval's knots
};

// Whether the model's goal shift follows a progress polynomial (DmpModel::progress_coefficients).
inline bool UsesProgress(const DmpParams& params) {
  return params.formulation == DmpFormulation::kShapePreserving &&
         (params.goal_shift == DmpGoalShift::kDemonstrated ||
          params.goal_shift == DmpGoalShift::kDemonstratedSpeed);
}

// The goal shift p(u) and dp/du of the shape-preserving form. The minimum-jerk and demonstrated shifts end
// at u = 1 (p = 0 after it; p itself may jump there for the demonstrated ones); after_end asks for the
// limit from the right there.
inline void GoalShift(const DmpParams& params, const ProgressShift& progress, double u, bool after_end,
                      double* p, double* dp) {
  *p = 0.0;
  *dp = 0.0;
  switch (params.goal_shift) {
    case DmpGoalShift::kPhase:
      *p = std::exp(-params.alpha_x * u);
      *dp = -params.alpha_x * *p;
      break;
    case DmpGoalShift::kMinimumJerk:
      if (!after_end) MinimumJerkShift(u, 1.0 / (params.alpha_z * params.beta_z), params.alpha_z, p, dp);
      break;
    case DmpGoalShift::kDemonstrated:
    case DmpGoalShift::kDemonstratedSpeed:
      if (!after_end && u <= 1.0) progress.Evaluate(std::max(u, 0.0), p, dp);
      break;
  }
}

// The forcing input of the normalised transformation system is a sum of parts that depend on the model only,
// scaled by coefficients that depend on the start y0' and goal G' (paper eq. 9-10):
//   kPaper:           F(u) = d (.) g(u),                   d = the guarded G' - y0' of PaperScale, per axis
//   kShapePreserving: F(u) = K g(u) - K (G' - y0') p(u),
// with g(u) = x phi(x) the basis mixture (one lane per axis) and p(u) the goal shift (a scalar). UnitForcing is
// the model's part: the lanes (g_x, g_y, g_z, p) and their derivatives d/du.
class UnitForcing {
 public:
  UnitForcing(const DmpModel& model, const BasisMixture& mixture)
      : params_(model.params),
        shape_preserving_(model.params.formulation == DmpFormulation::kShapePreserving),
        mixture_(mixture),
        progress_(model.progress_coefficients, 1.0 / (model.params.alpha_z * model.params.beta_z),
                  model.params.alpha_z) {}

  void Evaluate(double u, Lanes* f, Lanes* df, bool after_end = false) {
    mixture_.Evaluate(u, f, df);  // lane 3 is 0: the weights' fourth lane is
    if (!shape_preserving_) return;
    double p, dp;
    GoalShift(params_, progress_, u, after_end, &p, &dp);
    (*f)(3) = p;
    (*df)(3) = dp;
  }

 private:
  const DmpParams& params_;
  bool shape_preserving_;
  MixtureInterpolant mixture_;
  ProgressShift progress_;
};

// What one start and goal add to the model's responses: with R(u) the response of the system at rest to the
// unit forcing (lanes R_g x, y, z and R_p), the system being linear, the error e = y - G' is
//   e(u) = exp(-omega u) ((1 + omega u) e(0) + u e'(0)) + a (.) R_g(u) + b R_p(u),
// the free response (critical damping) plus the forced one.
struct StartAndGoal {
  Lanes e0, v0;  // e(0) = y0' - G' and e'(0) = tau dy/dt at u = 0 (the same for every duration)
  Lanes a, b;    // lane 3 is 0
  double omega;
  Eigen::Vector3d goal;
};

inline StartAndGoal MakeStartAndGoal(const DmpModel& model, const Eigen::Vector3d& start,
                                     const Eigen::Vector3d& goal) {
  StartAndGoal c;
  c.omega = 0.5 * model.params.alpha_z;
  c.goal = goal;
  c.e0 = ToLanes(start - goal);
  c.v0 = Lanes::Zero();
  const double stiffness = model.params.alpha_z * model.params.beta_z;
  if (!model.params.start_at_rest) {
    c.v0 = model.tau * ToLanes(model.start_velocity);
    if (model.params.formulation == DmpFormulation::kPaper) {
      const Eigen::Array3d ratio = PaperScale(goal - start, model.goal - model.y0) /
                                   PaperScale(model.goal - model.y0, model.goal - model.y0);
      c.v0 *= ToLanes(ratio.matrix());
    }
  }
  if (UsesProgress(model.params)) {
    // The added offset (dG - dy0) sigma(u) starts with its own rate sigma_u(0) = N (b_1 - b_0) (zero with
    // start_at_rest).
    const Eigen::VectorXd& b = model.progress_coefficients;
    const double initial_rate = static_cast<double>(b.size() - 1) * (b(1) - b(0));
    c.v0 += initial_rate * ToLanes((goal - start) - (model.goal - model.y0));
  }
  if (model.params.formulation == DmpFormulation::kPaper) {
    c.a = ToLanes(PaperScale(goal - start, model.goal - model.y0).matrix());
    c.b = Lanes::Zero();
  } else {
    c.a = Lanes(stiffness, stiffness, stiffness, 0.0);
    c.b = -stiffness * ToLanes(goal - start);
  }
  return c;
}

// exp(-omega u), the free response's decay at normalised time u.
inline double FreeDecay(double omega, double u) { return std::exp(-omega * u); }

// The position at normalised time u with unit response `r` = R(u) and decay = FreeDecay(c.omega, u).
inline void Combine(const StartAndGoal& c, double u, double decay, const Lanes& r, double* position) {
  const double mu = c.omega * u;
  const Lanes e = decay * ((1.0 + mu) * c.e0 + u * c.v0) + c.a * r + c.b * r(3);
  for (int axis = 0; axis < 3; ++axis) position[axis] = c.goal(axis) + e(axis);
}

// Exact propagation of the critically damped spring-damper over one sub-step of length h (in u) with the
// forcing input a cubic Hermite polynomial: e_B = phi_ee e_A + phi_ev v_A + we . c, v_B likewise, with
// c = (F_A, h F'_A, F_B, h F'_B).
struct SubStep {
  double h = -1.0;
  double phi_ee = 0.0, phi_ev = 0.0, phi_ve = 0.0, phi_vv = 0.0;
  std::array<double, 4> we{}, wv{};
};

inline SubStep MakeSubStep(double h, double omega) {
  SubStep step;
  step.h = h;
  const double mu = omega * h;
  const double decay = std::exp(-mu);
  // m_k = int_0^1 q^k exp(-mu q) dq, k = 0..4: the power series for small mu (the upward recurrence
  // cancels catastrophically there), the recurrence m_k = (k m_{k-1} - exp(-mu)) / mu otherwise.
  std::array<double, 5> m{};
  if (mu < 2.0) {
    double term = 1.0;  // (-mu)^j / j!
    for (int j = 0; j < 60; ++j) {
      for (int k = 0; k < 5; ++k) m[k] += term / (k + j + 1);
      term *= -mu / (j + 1);
      if (std::abs(term) < 1e-18) break;
    }
  } else {
    m[0] = (1.0 - decay) / mu;
    for (int k = 1; k < 5; ++k) m[k] = (k * m[k - 1] - decay) / mu;
  }
  // The response to input a over [0, h] is int_0^h Phi(r) (0, 1)^T a(h - r) dr with r = h q the time left:
  // e gets h^2 int q e^{-mu q} a, v gets h int (1 - mu q) e^{-mu q} a. The Hermite basis polynomials in q
  // (q = 0 at the sub-step's end B, q = 1 at its start A), coefficients of q^0..q^3:
  static constexpr double kHermite[4][4] = {
      {0.0, 0.0, 3.0, -2.0},   // value at A
      {0.0, 0.0, 1.0, -1.0},   // h * derivative at A
      {1.0, 0.0, -3.0, 2.0},   // value at B
      {0.0, -1.0, 2.0, -1.0},  // h * derivative at B
  };
  for (int b = 0; b < 4; ++b) {
    double ie = 0.0, iv = 0.0;
    for (int k = 0; k < 4; ++k) {
      ie += kHermite[b][k] * m[k + 1];
      iv += kHermite[b][k] * (m[k] - mu * m[k + 1]);
    }
    // The derivative coefficients absorb their factor h.
    const double scale = (b == 1 || b == 3) ? h : 1.0;
    step.we[b] = h * h * ie * scale;
    step.wv[b] = h * iv * scale;
  }
  // Phi(h) = exp(-mu) [[1 + mu, h], [-omega^2 h, 1 - mu]] for e'' + 2 omega e' + omega^2 e = 0.
  step.phi_ee = decay * (1.0 + mu);
  step.phi_ev = decay * h;
  step.phi_ve = -decay * omega * omega * h;
  step.phi_vv = decay * (1.0 - mu);
  return step;
}

// Integrates the system at rest under the unit forcing (UnitForcing) and calls sink(k, u_at(k), R(u_at(k))) for
// k = 0..count-1 (u_at(0) = 0, increasing; R(0) = 0). Allocation-free. kPastEnd: some instants lie after u = 1.
template <bool kPastEnd = false, typename TimeAt, typename Sink>
void IntegrateUnit(const DmpModel& model, Eigen::Index count, const TimeAt& u_at, const Sink& sink) {
  const BasisMixture mixture(model);
  UnitForcing forcing(model, mixture);
  const double omega = 0.5 * model.params.alpha_z;
  Lanes e = Lanes::Zero(), v = Lanes::Zero();
  sink(Eigen::Index{0}, u_at(0), e);
  Lanes f_a, df_a, f_b, df_b;
  forcing.Evaluate(u_at(0), &f_a, &df_a);
  SubStep step;
  const double longest = std::min(mixture.knot_spacing(), 1.0 / 16.0);
  double last_span = -1.0;
  int substeps = 1;
  for (Eigen::Index k = 0; k + 1 < count; ++k) {
    // From u_at(k) to u_at(k + 1) in one piece, or in two split at u = 1: the goal shift ends there (with a
    // jump in p or dp/du), so no sub-step's Hermite input may span it, and the steps after it start from
    // the limit on the right. Only RolloutAt asks for instants after the end.
    std::array<double, 3> ends = {u_at(k), u_at(k + 1), 0.0};
    int pieces = 1;
    if (kPastEnd && ends[0] <= 1.0 && ends[1] > 1.0) {
      if (ends[0] < 1.0) {
        ends = {ends[0], 1.0, ends[1]};
        pieces = 2;
      } else {
        forcing.Evaluate(1.0, &f_a, &df_a, /*after_end=*/true);
      }
    }
    for (int piece = 0; piece < pieces; ++piece) {
      if (piece == 1) forcing.Evaluate(1.0, &f_a, &df_a, /*after_end=*/true);
      const double u_a = ends[piece];
      const double u_b = ends[piece + 1];
      const double span = u_b - u_a;
      if (std::abs(span - last_span) > 1e-12 * span) {  // uniform grids: once
        last_span = span;
        substeps = std::max(1, static_cast<int>(std::ceil(span / longest - 1e-9)));
        step = MakeSubStep(span / substeps, omega);
      }
      const double h = step.h;
      for (int j = 1; j <= substeps; ++j) {
        const double u = j == substeps ? u_b : u_a + j * h;
        forcing.Evaluate(u, &f_b, &df_b);
        const Lanes e_next = step.phi_ee * e + step.phi_ev * v + step.we[0] * f_a + step.we[1] * df_a +
                             step.we[2] * f_b + step.we[3] * df_b;
        v = step.phi_ve * e + step.phi_vv * v + step.wv[0] * f_a + step.wv[1] * df_a + step.wv[2] * f_b +
            step.wv[3] * df_b;
        e = e_next;
        f_a = f_b;
        df_a = df_b;
      }
    }
    sink(k + 1, u_at(k + 1), e);
  }
}

// Integrates the DMP from `start` to `goal` and writes the position at normalised times u_at(0..count-1)
// (u_at(0) = 0, increasing) into out->row(k). Allocation-free. kPastEnd: some instants lie after u = 1.
template <bool kPastEnd = false, typename TimeAt>
void Integrate(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
               Eigen::Index count, const TimeAt& u_at, Positions* out) {
  const StartAndGoal c = MakeStartAndGoal(model, start, goal);
  IntegrateUnit<kPastEnd>(model, count, u_at, [&c, out](Eigen::Index k, double u, const Lanes& r) {
    double position[3];
    Combine(c, u, FreeDecay(c.omega, u), r, position);
    for (int axis = 0; axis < 3; ++axis) (*out)(k, axis) = position[axis];
  });
  out->row(0) = start.transpose();  // exactly, as the free response gives it to rounding
}


}  // namespace skill::learning::dmp_internal
