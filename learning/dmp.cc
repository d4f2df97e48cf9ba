#include "learning/dmp.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "learning/metrics.h"

namespace skill::learning {
namespace {

// The integrator works in normalised time u = t / tau, where the transformation system (paper eq. 9) reads
//   e'' = -omega^2 e - 2 omega e' + F(u),   e = y - G, ' = d/du, omega = alpha_z / 2,
// because critical damping means K = alpha_z beta_z = omega^2 and D = alpha_z = 2 omega. The path in u is
// then the same for every duration: temporal scaling only rescales the clock.
//
// The three axes are packed into 4-wide arrays (last lane unused) so that Eigen vectorises them.
using Lanes = Eigen::Array4d;

Lanes ToLanes(const Eigen::Vector3d& v) { return Lanes(v(0), v(1), v(2), 0.0); }

// Goal shift p(u) and dp/du of the shape-preserving form (see DmpGoalShift::kMinimumJerk).
void MinimumJerkShift(double u, double inverse_stiffness, double damping, double* p, double* dp) {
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

// Degree of the progress polynomial LearnDmp fits for the demonstrated goal shifts, at most samples - 1.
// A global polynomial resolves features about 1/degree of the motion long; 12 measured as good as 16 in
// generalisation similarity (8 and 10 a little worse) and is cheaper to evaluate.
constexpr int kProgressDegree = 12;
// Where the demonstration is nearly at rest the fit of the progress rate is weighted by
// 1 / (speed + kProgressSpeedFloor * mean speed)^2 instead of 1 / speed^2.
constexpr double kProgressSpeedFloor = 0.1;
// Weight of the integral of the squared third derivative of sigma against the mean squared relative rate
// error. It keeps the offset's jerk near that of a smooth progress (the kinks of a GMR mean are not copied).
constexpr double kProgressJerkWeight = 1e-6;

// Binomial coefficient C(n, k) as a double (exact for the degrees used here).
double Binomial(int n, int k) {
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
double GuardedDisplacement(double displacement, double demonstrated) {
  if (std::abs(displacement) >= kDmpMinDisplacementM) return displacement;
  return demonstrated < 0.0 ? -kDmpMinDisplacementM : kDmpMinDisplacementM;
}

Eigen::Array3d PaperScale(const Eigen::Vector3d& displacement, const Eigen::Vector3d& demonstrated) {
  Eigen::Array3d d;
  for (int j = 0; j < 3; ++j) d(j) = GuardedDisplacement(displacement(j), demonstrated(j));
  return d;
}

// Centres and widths of the basis functions (paper eq. 11).
void MakeBasis(int count, const DmpParams& params, Eigen::VectorXd* centers, Eigen::VectorXd* widths) {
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
bool UsesProgress(const DmpParams& params) {
  return params.formulation == DmpFormulation::kShapePreserving &&
         (params.goal_shift == DmpGoalShift::kDemonstrated ||
          params.goal_shift == DmpGoalShift::kDemonstratedSpeed);
}

// The goal shift p(u) and dp/du of the shape-preserving form. The minimum-jerk and demonstrated shifts end
// at u = 1 (p = 0 after it; p itself may jump there for the demonstrated ones); after_end asks for the
// limit from the right there.
void GoalShift(const DmpParams& params, const ProgressShift& progress, double u, bool after_end, double* p,
               double* dp) {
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

StartAndGoal MakeStartAndGoal(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal) {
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

SubStep MakeSubStep(double h, double omega) {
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

void CheckFinite(const Eigen::Vector3d& p, const char* what) {
  SKILL_THROW_UNLESS(p.allFinite(), "DMP rollout: " << what << " is not finite (" << p.transpose() << ")");
}

double ResolveDuration(const DmpModel& model, double duration) {
  SKILL_THROW_UNLESS(std::isfinite(duration), "DMP rollout: duration is not finite (" << duration << ")");
  return duration > 0.0 ? duration : model.tau;
}

void ValidateDemonstration(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& y,
                           const char* what) {
  SKILL_THROW_UNLESS(t.size() == y.rows(),
                     what << ": " << t.size() << " timestamps but " << y.rows() << " positions");
  SKILL_THROW_UNLESS(t.size() >= kMinDmpSamples,
                     what << ": " << t.size() << " samples, at least " << kMinDmpSamples << " needed");
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(t(i)),
                       what << ": sample " << i << ": time is not finite (" << t(i) << ")");
    for (int j = 0; j < 3; ++j) {
      SKILL_THROW_UNLESS(std::isfinite(y(i, j)), what << ": sample " << i << ": "
                                                      << "xyz"[j] << " is not finite (" << y(i, j) << ")");
    }
    if (i > 0) {
      SKILL_THROW_UNLESS(t(i) > t(i - 1), what << ": sample " << i << ": time " << t(i)
                                               << " s does not increase (previous " << t(i - 1) << " s)");
    }
  }
}

// Fornberg's recursion for finite-difference weights: c(j, d) weights sample j of the stencil `nodes`
// (n <= 6 of them) for the d-th derivative at z, d = 0..2.
using StencilWeights = Eigen::Matrix<double, 6, 3>;
void FiniteDifferenceWeights(double z, const double* nodes, int n, StencilWeights* c) {
  c->setZero();
  (*c)(0, 0) = 1.0;
  double c1 = 1.0;
  double c4 = nodes[0] - z;
  for (int i = 1; i < n; ++i) {
    const int top = std::min(i, 2);
    double c2 = 1.0;
    const double c5 = c4;
    c4 = nodes[i] - z;
    for (int j = 0; j < i; ++j) {
      const double c3 = nodes[i] - nodes[j];
      c2 *= c3;
      if (j == i - 1) {
        for (int d = top; d >= 1; --d) {
          (*c)(i, d) = c1 * (d * (*c)(i - 1, d - 1) - c5 * (*c)(i - 1, d)) / c2;
        }
        (*c)(i, 0) = -c1 * c5 * (*c)(i - 1, 0) / c2;
      }
      for (int d = top; d >= 1; --d) (*c)(j, d) = (c4 * (*c)(j, d) - d * (*c)(j, d - 1)) / c3;
      (*c)(j, 0) = c4 * (*c)(j, 0) / c3;
    }
    c1 = c2;
  }
}

// First and second derivatives of y with respect to u by fourth-order finite differences: five-point
// stencils, centred inside and shifted to one side near the ends, where the second derivative takes six
// points to stay fourth order (fewer when the demonstration is shorter). The ends matter: the forcing term
// there decides how precisely the rollout reaches the goal, and a low-order one-sided stencil is an order
// of magnitude less accurate than a centred one.
void Differentiate(const Eigen::VectorXd& u, const Eigen::Ref<const Positions>& y, Positions* dy,
                   Positions* ddy) {
  const Eigen::Index n = u.size();
  dy->resize(n, 3);
  ddy->resize(n, 3);
  StencilWeights c;
  auto apply = [&](Eigen::Index at, int width, int order, Positions* out) {
    width = static_cast<int>(std::min<Eigen::Index>(width, n));
    const Eigen::Index first = std::clamp<Eigen::Index>(at - (width - 1) / 2, 0, n - width);
    FiniteDifferenceWeights(u(at), u.data() + first, width, &c);
    Eigen::RowVector3d sum = Eigen::RowVector3d::Zero();
    for (int j = 0; j < width; ++j) sum += c(j, order) * y.row(first + j);
    out->row(at) = sum;
  };
  for (Eigen::Index i = 0; i < n; ++i) {
    const bool centred = i >= 2 && i + 2 < n;
    apply(i, 5, 1, dy);
    apply(i, centred ? 5 : 6, 2, ddy);
  }
}

// Bernstein basis polynomials B_{k,m}(u), k = 0..m, into basis[0..m] (de Casteljau's recurrence).
void BernsteinBasis(int m, double u, double* basis) {
  basis[0] = 1.0;
  for (int j = 1; j <= m; ++j) {
    basis[j] = u * basis[j - 1];
    for (int k = j - 1; k >= 1; --k) basis[k] = (1.0 - u) * basis[k] + u * basis[k - 1];
    basis[0] *= 1.0 - u;
  }
}

// Minimises d' H d / 2 - f' d over the simplex d >= 0, sum d = 1 (H positive definite), by a primal
// active-set method from the centre: each pass solves the equality-constrained problem on the free
// variables, steps back to the boundary if that leaves the simplex, or frees the variable with the most
// negative multiplier. Finite; the iteration cap only guards against cycling by rounding.
Eigen::VectorXd MinimiseOnSimplex(const Eigen::MatrixXd& h, const Eigen::VectorXd& f) {
  const Eigen::Index m = h.rows();
  Eigen::VectorXd d = Eigen::VectorXd::Constant(m, 1.0 / static_cast<double>(m));
  std::vector<bool> is_free(static_cast<std::size_t>(m), true);
  const double tolerance = 1e-13 * (h.cwiseAbs().maxCoeff() + f.cwiseAbs().maxCoeff());
  for (int iteration = 0; iteration < 50 * m; ++iteration) {
    std::vector<Eigen::Index> index;
    for (Eigen::Index i = 0; i < m; ++i) {
      if (is_free[static_cast<std::size_t>(i)]) index.push_back(i);
    }
    const Eigen::Index count = static_cast<Eigen::Index>(index.size());
    Eigen::MatrixXd h_free(count, count);
    Eigen::VectorXd f_free(count);
    for (Eigen::Index a = 0; a < count; ++a) {
      f_free(a) = f(index[a]);
      for (Eigen::Index b = 0; b < count; ++b) h_free(a, b) = h(index[a], index[b]);
    }
    // Stationarity H d = f + lambda 1 on the free set, with sum d = 1 fixing lambda.
    const Eigen::LLT<Eigen::MatrixXd> llt(h_free);
    if (llt.info() != Eigen::Success) break;  // not expected (H is positive definite); d stays feasible
    const Eigen::VectorXd x = llt.solve(f_free);
    const Eigen::VectorXd y = llt.solve(Eigen::VectorXd::Ones(count));
    const double lambda = (1.0 - x.sum()) / y.sum();
    const Eigen::VectorXd target = x + lambda * y;
    if (target.minCoeff() > 0.0) {
      for (Eigen::Index a = 0; a < count; ++a) d(index[a]) = target(a);
      const Eigen::VectorXd multiplier = (h * d - f).array() - lambda;
      Eigen::Index entering = -1;
      double most_negative = -tolerance;
      for (Eigen::Index i = 0; i < m; ++i) {
        if (!is_free[static_cast<std::size_t>(i)] && multiplier(i) < most_negative) {
          most_negative = multiplier(i);
          entering = i;
        }
      }
      if (entering < 0) break;  // KKT conditions hold
      is_free[static_cast<std::size_t>(entering)] = true;
      continue;
    }
    // Step from d towards the target until the first free variable reaches zero, and fix it there.
    double alpha = 1.0;
    Eigen::Index leaving = -1;
    for (Eigen::Index a = 0; a < count; ++a) {
      if (target(a) <= 0.0) {
        const double to_zero = d(index[a]) / (d(index[a]) - target(a));
        if (leaving < 0 || to_zero < alpha) {
          alpha = to_zero;
          leaving = index[a];
        }
      }
    }
    for (Eigen::Index a = 0; a < count; ++a) d(index[a]) += alpha * (target(a) - d(index[a]));
    d(leaving) = 0.0;
    is_free[static_cast<std::size_t>(leaving)] = false;
  }
  return d.cwiseMax(0.0) / d.cwiseMax(0.0).sum();
}

// The progress polynomial of DmpGoalShift::kDemonstrated or kDemonstratedSpeed (see there) from the
// demonstration's derivative dy (d/du) at the normalised times u; empty where that progress is undefined
// (a chord, or for kDemonstratedSpeed a path, shorter than kDmpMinDisplacementM). The unknowns are the
// increments d_k = b_{k+1} - b_k >= 0 (sum 1), so sigma is monotone from 0 to 1 by construction and
// sigma_u = n sum_k d_k B_{k,n-1}. They minimise, over the samples (trapezoid weights),
//   mean of ((sigma_u - rate) / (speed + floor))^2 + kProgressJerkWeight * integral of sigma_uuu^2,
// with rate the demonstrated progress rate and speed = |dy| / (path length): the direction of
// y' + (dG - dy0) sigma_u suffers in proportion to the rate error relative to the speed, most where the
// hand is slow. start_at_rest pins sigma_u(0) = 0 (d_0 = 0), so the rollout still starts at rest.
Eigen::VectorXd FitProgress(const Eigen::VectorXd& u, const Positions& dy, const Eigen::Vector3d& chord,
                            DmpGoalShift shift, bool start_at_rest) {
  const Eigen::Index samples = u.size();
  const int n = static_cast<int>(std::min<Eigen::Index>(kProgressDegree, samples - 1));
  Eigen::VectorXd rate(samples), speed(samples), weight(samples);
  for (Eigen::Index k = 0; k < samples; ++k) {
    speed(k) = dy.row(k).norm();
    const double left = k > 0 ? u(k) - u(k - 1) : 0.0;
    const double right = k + 1 < samples ? u(k + 1) - u(k) : 0.0;
    weight(k) = 0.5 * (left + right);
  }
  const double path = weight.dot(speed);
  const double length = chord.norm();
  if (shift == DmpGoalShift::kDemonstrated) {
    if (!(length >= kDmpMinDisplacementM)) return Eigen::VectorXd();
    rate = dy * (chord / (length * length));  // (y - y0) . chord / |chord|^2, differentiated
  } else {
    if (!(path >= kDmpMinDisplacementM)) return Eigen::VectorXd();
    rate = speed.array().square();
    rate /= weight.dot(rate);
  }
  speed /= path;
  const double floor = kProgressSpeedFloor;  // of the mean speed, which is now 1
  // Rate design matrix, one row per sample, weighted: n B_{k,n-1}(u) / (speed + floor).
  Eigen::MatrixXd design(samples, n);
  Eigen::VectorXd observed(samples);
  std::array<double, kMaxDmpProgressDegree + 1> basis{};
  for (Eigen::Index k = 0; k < samples; ++k) {
    BernsteinBasis(n - 1, u(k), basis.data());
    const double scale = std::sqrt(weight(k)) / (speed(k) + floor);
    for (int i = 0; i < n; ++i) design(k, i) = scale * n * basis[static_cast<std::size_t>(i)];
    observed(k) = scale * rate(k);
  }
  Eigen::MatrixXd normal = design.transpose() * design;
  Eigen::VectorXd rhs = design.transpose() * observed;
  if (n >= 3) {
    // sigma_uuu = n (n-1) (n-2) sum_i (d_{i+2} - 2 d_{i+1} + d_i) B_{i,n-3}; the integral of a product of
    // two Bernstein polynomials of degree m is a' G b with G_ij = C(m,i) C(m,j) / ((2m+1) C(2m,i+j)).
    const int m = n - 3;
    Eigen::MatrixXd second(m + 1, n);
    second.setZero();
    for (int i = 0; i <= m; ++i) {
      second(i, i) = 1.0;
      second(i, i + 1) = -2.0;
      second(i, i + 2) = 1.0;
    }
    Eigen::MatrixXd gram(m + 1, m + 1);
    for (int i = 0; i <= m; ++i) {
      for (int j = 0; j <= m; ++j) {
        gram(i, j) = Binomial(m, i) * Binomial(m, j) / ((2.0 * m + 1.0) * Binomial(2 * m, i + j));
      }
    }
    const double factor = static_cast<double>(n) * (n - 1) * (n - 2);
    normal += kProgressJerkWeight * factor * factor * second.transpose() * gram * second;
  }
  normal.diagonal().array() += 1e-12 * normal.trace() / n + std::numeric_limits<double>::min();
  Eigen::VectorXd increments(n);
  if (start_at_rest) {
    increments(0) = 0.0;
    increments.tail(n - 1) = MinimiseOnSimplex(normal.bottomRightCorner(n - 1, n - 1), rhs.tail(n - 1));
  } else {
    increments = MinimiseOnSimplex(normal, rhs);
  }
  Eigen::VectorXd coefficients(n + 1);
  coefficients(0) = 0.0;
  for (int k = 1; k <= n; ++k) coefficients(k) = std::min(1.0, coefficients(k - 1) + increments(k - 1));
  coefficients(n) = 1.0;
  return coefficients;
}

// What LearnDmp fits: target(n, j) ~ x_n phi_j(x_n), paper eq. 10 without its (G - y0).
struct RegressionData {
  Eigen::VectorXd u;      // normalised sample times
  Eigen::VectorXd phase;  // x(u)
  Positions target;       // x phi(x) the demonstration needs (kPaper: divided by its displacement scale)
};

// Normalised basis activations Psi_i(x) / sum_k Psi_k(x) (paper eq. 10), one row per sample.
Eigen::MatrixXd NormalisedActivations(const Eigen::VectorXd& phase, const DmpModel& model) {
  const Eigen::Index n = phase.size();
  const int count = model.basis_count();
  const Eigen::ArrayXd inverse_two_sigma2 = 0.5 / model.widths.array().square();
  Eigen::MatrixXd activations(n, count);
  Eigen::ArrayXd exponent(count);
  for (Eigen::Index k = 0; k < n; ++k) {
    exponent = -(phase(k) - model.centers.array()).square() * inverse_two_sigma2;
    const Eigen::ArrayXd psi = (exponent - exponent.maxCoeff()).exp();
    activations.row(k) = (psi / psi.sum()).matrix().transpose();
  }
  return activations;
}

void FitWeights(const RegressionData& data, DmpModel* model) {
  const int count = model->basis_count();
  const Eigen::ArrayXd x = data.phase.array();
  if (model->params.regression == DmpRegression::kLeastSquares) {
    // Features x Psi_i / sum Psi of the target x phi(x); a tiny ridge keeps the normal equations solvable
    // when the count approaches the sample count.
    const Eigen::MatrixXd features = NormalisedActivations(data.phase, *model).array().colwise() * x;
    Eigen::MatrixXd normal = features.transpose() * features;
    normal.diagonal().array() += 1e-8 * normal.trace() / count + std::numeric_limits<double>::min();
    model->weights = normal.ldlt().solve(features.transpose() * data.target);
    return;
  }
  // LWR: each weight a local regression through the origin of the target on s = x, weighted by Psi_i.
  model->weights.setZero(count, 3);
  const Eigen::ArrayXd x2 = x.square();
  for (int i = 0; i < count; ++i) {
    const double sigma = model->widths(i);
    const Eigen::ArrayXd psi = (-(x - model->centers(i)).square() / (2.0 * sigma * sigma)).exp();
    const double denominator = (psi * x2).sum();
    if (!(denominator > 1e-300)) continue;  // no sample near this basis function: leave it at zero
    const Eigen::ArrayXd psi_x = psi * x;
    for (int j = 0; j < 3; ++j) model->weights(i, j) = (psi_x * data.target.col(j).array()).sum() / denominator;
  }
}

double MotionRange(const Eigen::Ref<const Positions>& y) {
  return (y.colwise().maxCoeff() - y.colwise().minCoeff()).maxCoeff();
}

ReproductionError CompareWithDemonstration(const DmpModel& model, const Eigen::VectorXd& u,
                                           const Eigen::Ref<const Positions>& y, Positions* rollout) {
  rollout->resize(y.rows(), 3);
  const Eigen::Vector3d start = y.row(0).transpose();
  const Eigen::Vector3d goal = y.row(y.rows() - 1).transpose();
  Integrate(
      model, start, goal, y.rows(), [&u](Eigen::Index k) { return u(k); }, rollout);
  ReproductionError result;
  result.max_abs_m = (*rollout - y).cwiseAbs().maxCoeff();
  result.rms_m = std::sqrt((*rollout - y).rowwise().squaredNorm().mean());
  const double range = MotionRange(y);
  if (range > 1e-12) {
    result.fraction_of_range = result.max_abs_m / range;
  } else {
    result.fraction_of_range = result.max_abs_m == 0.0 ? 0.0 : std::numeric_limits<double>::infinity();
  }
  return result;
}

Eigen::VectorXd NormalisedTimes(const Eigen::Ref<const Eigen::VectorXd>& t) {
  const double duration = t(t.size() - 1) - t(0);
  return (t.array() - t(0)) / duration;
}

}  // namespace

void ValidateDmpParams(const DmpParams& params) {
  const int formulation = static_cast<int>(params.formulation);
  SKILL_THROW_UNLESS(formulation == 0 || formulation == 1, "DmpParams: unknown formulation " << formulation);
  const int shift = static_cast<int>(params.goal_shift);
  SKILL_THROW_UNLESS(shift >= 0 && shift <= 3, "DmpParams: unknown goal_shift " << shift);
  const int regression = static_cast<int>(params.regression);
  SKILL_THROW_UNLESS(regression == 0 || regression == 1, "DmpParams: unknown regression " << regression);
  const int spacing = static_cast<int>(params.spacing);
  SKILL_THROW_UNLESS(spacing == 0 || spacing == 1, "DmpParams: unknown spacing " << spacing);
  SKILL_THROW_UNLESS(
      params.basis_count >= 0 && params.basis_count <= kMaxDmpBasisCount,
      "DmpParams: basis_count must be in [0, " << kMaxDmpBasisCount << "], got " << params.basis_count);
  SKILL_THROW_UNLESS(
      params.max_basis_count >= 1 && params.max_basis_count <= kMaxDmpBasisCount,
      "DmpParams: max_basis_count must be in [1, " << kMaxDmpBasisCount << "], got " << params.max_basis_count);
  SKILL_THROW_UNLESS(std::isfinite(params.auto_tolerance) && params.auto_tolerance > 0.0,
                     "DmpParams: auto_tolerance must be > 0, got " << params.auto_tolerance);
  SKILL_THROW_UNLESS(
      std::isfinite(params.auto_smoothness_tolerance) && params.auto_smoothness_tolerance > 0.0,
      "DmpParams: auto_smoothness_tolerance must be > 0, got " << params.auto_smoothness_tolerance);
  SKILL_THROW_UNLESS(std::isfinite(params.auto_goal_tolerance) && params.auto_goal_tolerance > 0.0,
                     "DmpParams: auto_goal_tolerance must be > 0, got " << params.auto_goal_tolerance);
  SKILL_THROW_UNLESS(std::isfinite(params.alpha_z) && params.alpha_z > 0.0,
                     "DmpParams: alpha_z must be > 0, got " << params.alpha_z);
  SKILL_THROW_UNLESS(
      std::isfinite(params.beta_z) && std::abs(params.beta_z - 0.25 * params.alpha_z) <= 1e-9 * params.alpha_z,
      "DmpParams: beta_z must be alpha_z / 4 = " << 0.25 * params.alpha_z << " (critically damped), got "
                                                 << params.beta_z);
  SKILL_THROW_UNLESS(std::isfinite(params.alpha_x) && params.alpha_x > 0.0 && params.alpha_x <= 50.0,
                     "DmpParams: alpha_x must be in (0, 50], got " << params.alpha_x);
  SKILL_THROW_UNLESS(std::isfinite(params.width_scale) && params.width_scale >= 0.1 && params.width_scale <= 10.0,
                     "DmpParams: width_scale must be in [0.1, 10], got " << params.width_scale);
  SKILL_THROW_UNLESS(params.knots_per_width >= 1 && params.knots_per_width <= 64,
                     "DmpParams: knots_per_width must be in [1, 64], got " << params.knots_per_width);
}

void DmpModel::CheckInvariants() const {
  ValidateDmpParams(params);
  SKILL_THROW_UNLESS(std::isfinite(tau) && tau > 0.0, "DmpModel: tau must be > 0 s, got " << tau);
  const Eigen::Index count = centers.size();
  SKILL_THROW_UNLESS(count >= 1 && count <= kMaxDmpBasisCount,
                     "DmpModel: basis count must be in [1, " << kMaxDmpBasisCount << "], got " << count);
  SKILL_THROW_UNLESS(widths.size() == count,
                     "DmpModel: " << widths.size() << " widths for " << count << " centres");
  SKILL_THROW_UNLESS(weights.rows() == count,
                     "DmpModel: " << weights.rows() << " weight rows for " << count << " centres");
  for (Eigen::Index i = 0; i < count; ++i) {
    SKILL_THROW_UNLESS(std::isfinite(centers(i)) && centers(i) > 0.0 && centers(i) <= 1.0,
                       "DmpModel: centre " << i << " must be in (0, 1], got " << centers(i));
    SKILL_THROW_UNLESS(std::isfinite(widths(i)) && widths(i) > 0.0,
                       "DmpModel: width " << i << " must be > 0, got " << widths(i));
    for (int j = 0; j < 3; ++j) {
      SKILL_THROW_UNLESS(std::isfinite(weights(i, j)), "DmpModel: weight " << i << " of "
                                                                           << "xyz"[j] << " is not finite ("
                                                                           << weights(i, j) << ")");
    }
  }
  SKILL_THROW_UNLESS(y0.allFinite(), "DmpModel: y0 is not finite (" << y0.transpose() << ")");
  SKILL_THROW_UNLESS(goal.allFinite(), "DmpModel: goal is not finite (" << goal.transpose() << ")");
  SKILL_THROW_UNLESS(start_velocity.allFinite(),
                     "DmpModel: start_velocity is not finite (" << start_velocity.transpose() << ")");
  SKILL_THROW_UNLESS(samples >= kMinDmpSamples,
                     "DmpModel: samples must be >= " << kMinDmpSamples << ", got " << samples);
  const Eigen::Index progress = progress_coefficients.size();
  if (!UsesProgress(params)) {
    SKILL_THROW_UNLESS(progress == 0,
                       "DmpModel: " << progress
                                    << " progress_coefficients, but only the shape-preserving form with "
                                       "goal_shift kDemonstrated or kDemonstratedSpeed uses them");
    return;
  }
  SKILL_THROW_UNLESS(progress >= 2 && progress <= kMaxDmpProgressDegree + 1,
                     "DmpModel: goal_shift " << static_cast<int>(params.goal_shift) << " needs 2 to "
                                             << kMaxDmpProgressDegree + 1 << " progress_coefficients, got "
                                             << progress);
  for (Eigen::Index k = 0; k < progress; ++k) {
    SKILL_THROW_UNLESS(std::isfinite(progress_coefficients(k)), "DmpModel: progress coefficient "
                                                                    << k << " is not finite ("
                                                                    << progress_coefficients(k) << ")");
  }
  SKILL_THROW_UNLESS(progress_coefficients(0) == 0.0 && progress_coefficients(progress - 1) == 1.0,
                     "DmpModel: progress coefficients must run from 0 to 1 (sigma(0) = 0, sigma(1) = 1), got "
                         << progress_coefficients(0) << " ... " << progress_coefficients(progress - 1));
  for (Eigen::Index k = 1; k < progress; ++k) {
    SKILL_THROW_UNLESS(progress_coefficients(k) >= progress_coefficients(k - 1),
                       "DmpModel: progress coefficient " << k << " (" << progress_coefficients(k)
                           << ") is below the previous one (" << progress_coefficients(k - 1) << "): not monotone");
  }
  SKILL_THROW_UNLESS(!params.start_at_rest || progress_coefficients(1) == 0.0,
                     "DmpModel: with start_at_rest progress coefficient 1 must be 0 (sigma'(0) = 0), got "
                         << progress_coefficients(1));
}

DmpModel LearnDmp(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& y,
                  const DmpParams& params) {
  ValidateDmpParams(params);
  ValidateDemonstration(t, y, "LearnDmp");
  const Eigen::Index n = t.size();

  DmpModel model;
  model.params = params;
  model.tau = t(n - 1) - t(0);
  model.y0 = y.row(0).transpose();
  model.goal = y.row(n - 1).transpose();
  model.samples = n;

  RegressionData data;
  data.u = NormalisedTimes(t);
  data.phase = (-params.alpha_x * data.u.array()).exp();
  Positions dy, ddy;  // d/du and d^2/du^2: tau dy/dt and tau^2 d^2y/dt^2
  Differentiate(data.u, y, &dy, &ddy);
  model.start_velocity = dy.row(0).transpose() / model.tau;

  // The forcing term the demonstration needs, from paper eq. 9 solved for f at every sample (in u).
  const double stiffness = params.alpha_z * params.beta_z;
  const Eigen::RowVector3d goal_row = model.goal.transpose();
  const Eigen::RowVector3d shift = (model.goal - model.y0).transpose();
  const Positions spring = ddy + params.alpha_z * dy - stiffness * (goal_row.replicate(n, 1) - y);  // = F
  if (params.formulation == DmpFormulation::kPaper) {
    // F = x phi d: regress F / d on x (the same weights as regressing F on x d).
    const Eigen::Array3d scale = PaperScale(model.goal - model.y0, model.goal - model.y0);
    data.target = (spring.array().rowwise() / scale.transpose()).matrix();
  } else {
    if (UsesProgress(params)) {
      model.progress_coefficients =
          FitProgress(data.u, dy, model.goal - model.y0, params.goal_shift, params.start_at_rest);
      // No chord (or no path), no progress along it: the minimum-jerk blend is the documented fallback.
      if (model.progress_coefficients.size() == 0) model.params.goal_shift = DmpGoalShift::kMinimumJerk;
    }
    const ProgressShift progress(model.progress_coefficients, 1.0 / stiffness, params.alpha_z);
    // F = K (x phi - (G - y0) p): regress F / K + (G - y0) p on x.
    data.target = spring / stiffness;
    for (Eigen::Index k = 0; k < n; ++k) {
      double p, dp;
      GoalShift(model.params, progress, data.u(k), /*after_end=*/false, &p, &dp);
      data.target.row(k) += shift * p;
    }
  }

  if (params.basis_count > 0) {
    MakeBasis(params.basis_count, params, &model.centers, &model.widths);
    FitWeights(data, &model);
    return model;
  }
  // The smallest count that reproduces the demonstration within the tolerances (the paper's fixed 10
  // underfits its withdraw phase). The criteria as ratios to their allowance, passing at <= 1.
  const double demonstrated_smoothness = Smoothness(y);
  const double smoothness_allowance =
      params.auto_smoothness_tolerance * demonstrated_smoothness + 1e-7 * MotionRange(y);
  const double goal_allowance = std::max(params.auto_goal_tolerance * MotionRange(y), 1e-12);
  Positions rollout;
  DmpModel best;
  double best_score = std::numeric_limits<double>::infinity();
  auto passes = [&](int count) {
    MakeBasis(count, params, &model.centers, &model.widths);
    FitWeights(data, &model);
    const double error = CompareWithDemonstration(model, data.u, y, &rollout).fraction_of_range;
    const double roughness = (Smoothness(rollout) - demonstrated_smoothness) / smoothness_allowance;
    const double miss = (rollout.row(n - 1) - y.row(n - 1)).norm() / goal_allowance;
    const double score = std::max({error / params.auto_tolerance, roughness, miss});
    const bool ok = error < params.auto_tolerance && roughness <= 1.0 && miss <= 1.0;
    // Keep the smallest passing count, or else the best-scoring one.
    const bool best_passes = best.basis_count() > 0 && best_score <= 1.0;
    if (best.basis_count() == 0 || (ok && (!best_passes || count < best.basis_count())) ||
        (!ok && !best_passes && score < best_score)) {
      best_score = ok ? std::min(score, 1.0) : score;
      best = model;
    }
    return ok;
  };
  // Galloping (1, 2, 4, ...) to the first passing count, then bisection below it: O(log K) fits of cost
  // O(n K^2) each instead of K of them; it relies on the error falling with the count, which least squares
  // does up to the finite-difference floor (an exception only costs a slightly larger count).
  int failed = 0;
  int count = 1;
  while (true) {
    if (passes(count)) break;
    failed = count;
    if (count == params.max_basis_count) return best;
    count = std::min(2 * count, params.max_basis_count);
  }
  int passed = count;
  while (passed - failed > 1) {
    const int middle = failed + (passed - failed) / 2;
    if (passes(middle)) {
      passed = middle;
    } else {
      failed = middle;
    }
  }
  return best;
}

void RolloutInto(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                 Eigen::Index steps, double duration, Positions* out) {
  SKILL_THROW_UNLESS(out != nullptr, "RolloutInto: out is null");
  SKILL_THROW_UNLESS(steps >= 2, "RolloutInto: steps must be >= 2, got " << steps);
  SKILL_THROW_UNLESS(steps <= 10'000'000, "RolloutInto: steps must be <= 10^7, got " << steps);
  model.CheckInvariants();
  CheckFinite(start, "start");
  CheckFinite(goal, "goal");
  ResolveDuration(model, duration);  // the path in normalised time does not depend on it
  if (out->rows() != steps) out->resize(steps, 3);
  const double du = 1.0 / static_cast<double>(steps - 1);
  Integrate(
      model, start, goal, steps,
      [du, steps](Eigen::Index k) { return k == steps - 1 ? 1.0 : static_cast<double>(k) * du; }, out);
}

namespace {

// The instants of Rollout: every dt from 0, and `total` (the duration) last.
Eigen::VectorXd RolloutTimes(const DmpModel& model, double dt, double duration, double* total) {
  SKILL_THROW_UNLESS(std::isfinite(dt) && dt > 0.0, "Rollout: dt must be > 0 s, got " << dt);
  model.CheckInvariants();
  *total = ResolveDuration(model, duration);
  const double ratio = *total / dt;
  SKILL_THROW_UNLESS(ratio < 1e7,
                     "Rollout: duration " << *total << " s / dt " << dt << " s gives more than 10^7 samples");
  Eigen::Index intervals = static_cast<Eigen::Index>(std::floor(ratio + 1e-9));
  const bool remainder = *total - static_cast<double>(intervals) * dt > 1e-9 * *total;
  const Eigen::Index count = std::max<Eigen::Index>(intervals + 1 + (remainder ? 1 : 0), 2);
  Eigen::VectorXd t(count);
  for (Eigen::Index k = 0; k < count; ++k) t(k) = std::min(static_cast<double>(k) * dt, *total);
  t(count - 1) = *total;
  return t;
}

}  // namespace

Trajectory Rollout(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal, double dt,
                   double duration) {
  double total = 0.0;
  Trajectory result;
  result.t = RolloutTimes(model, dt, duration, &total);
  CheckFinite(start, "start");
  CheckFinite(goal, "goal");
  result.x.resize(result.t.size(), 3);
  const Eigen::VectorXd& times = result.t;
  Integrate(
      model, start, goal, times.size(), [&times, total](Eigen::Index k) { return times(k) / total; }, &result.x);
  return result;
}

PreparedRollout::PreparedRollout(const DmpModel& model, double dt, double duration)
    : dt_(dt), duration_(duration), model_(model) {
  double total = 0.0;
  t_ = RolloutTimes(model, dt, duration, &total);
  u_ = t_ / total;
  response_.resize(t_.size(), 4);
  decay_.resize(t_.size());
  const double omega = 0.5 * model.params.alpha_z;
  IntegrateUnit(model, t_.size(), [this](Eigen::Index k) { return u_(k); },
                [this, omega](Eigen::Index k, double u, const Lanes& r) {
                  response_.row(k) = r.matrix().transpose();
                  decay_(k) = FreeDecay(omega, u);
                });
}

Trajectory PreparedRollout::Rollout(const Eigen::Vector3d& start, const Eigen::Vector3d& goal) const {
  Trajectory result;
  result.t = t_;
  result.x.resize(t_.size(), 3);
  RolloutInto(start, goal, 0, result.x);
  return result;
}

void PreparedRollout::RolloutInto(const Eigen::Vector3d& start, const Eigen::Vector3d& goal, Eigen::Index first,
                                  Eigen::Ref<Positions> out) const {
  CheckFinite(start, "start");
  CheckFinite(goal, "goal");
  SKILL_THROW_UNLESS(first >= 0 && first < t_.size() && out.rows() == t_.size() - first,
                     "PreparedRollout::RolloutInto: instants " << first << ".." << t_.size() - 1 << " into "
                                                               << out.rows() << " rows");
  const StartAndGoal c = MakeStartAndGoal(model_, start, goal);
  for (Eigen::Index k = first; k < t_.size(); ++k) {
    double position[3];
    const Lanes r = response_.row(k).transpose().array();
    Combine(c, u_(k), decay_(k), r, position);
    for (int axis = 0; axis < 3; ++axis) out(k - first, axis) = position[axis];
  }
  if (first == 0) out.row(0) = start.transpose();  // exactly the start, as the integration begins
}

Positions RolloutAt(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                    const Eigen::Ref<const Eigen::VectorXd>& t, double duration) {
  model.CheckInvariants();
  CheckFinite(start, "start");
  CheckFinite(goal, "goal");
  const double total = ResolveDuration(model, duration);
  SKILL_THROW_UNLESS(t.size() >= 1, "RolloutAt: no instants given");
  SKILL_THROW_UNLESS(t(0) == 0.0, "RolloutAt: t(0) must be 0 s, got " << t(0));
  for (Eigen::Index k = 1; k < t.size(); ++k) {
    SKILL_THROW_UNLESS(
        std::isfinite(t(k)) && t(k) > t(k - 1),
        "RolloutAt: t(" << k << ") = " << t(k) << " s does not increase (previous " << t(k - 1) << " s)");
  }
  Positions out(t.size(), 3);
  auto u_at = [&t, total](Eigen::Index k) { return t(k) / total; };
  if (t(t.size() - 1) > total) {
    Integrate<true>(model, start, goal, t.size(), u_at, &out);
  } else {
    Integrate(model, start, goal, t.size(), u_at, &out);
  }
  return out;
}

ReproductionError MeasureReproduction(const DmpModel& model, const Eigen::Ref<const Eigen::VectorXd>& t,
                                      const Eigen::Ref<const Positions>& y) {
  model.CheckInvariants();
  ValidateDemonstration(t, y, "MeasureReproduction");
  Positions buffer;
  return CompareWithDemonstration(model, NormalisedTimes(t), y, &buffer);
}

}  // namespace skill::learning
