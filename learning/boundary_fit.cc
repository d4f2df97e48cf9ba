#include "learning/boundary_fit.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace skill::learning {
namespace {

// The minimum-jerk fraction of a reach still to go at the time to go sigma (of the reach's duration): 1 - s(1 -
// sigma) with s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, which is the same polynomial in sigma; 0 at rest, 1 before
// the reach began.
double StillToGo(double sigma) {
  if (sigma <= 0.0) return 0.0;
  if (sigma >= 1.0) return 1.0;
  return sigma * sigma * sigma * (10.0 + sigma * (-15.0 + 6.0 * sigma));
}

double StillToGoSlope(double sigma) {
  if (sigma <= 0.0 || sigma >= 1.0) return 0.0;
  const double u = sigma * (1.0 - sigma);
  return 30.0 * u * u;
}

}  // namespace

FlankFit FitFlank(const Eigen::VectorXd& t, const Positions& x, double from_s, double to_s, double guess_s,
                  double rest_end_s, double duration_guess_s, double max_shift_s) {
  FlankFit out;
  const Eigen::Index n = t.size();
  if (n < 8 || x.rows() != n || !(std::isfinite(from_s) && std::isfinite(to_s) && std::isfinite(guess_s) &&
                                  std::isfinite(rest_end_s) && std::isfinite(duration_guess_s))) {
    return out;
  }
  const double dir = rest_end_s > guess_s ? 1.0 : -1.0;  // +1: an arrival, the rest after the movement
  const double lo = std::min(from_s, to_s), hi = std::max(from_s, to_s);
  const double* tb = t.data();
  const auto first = static_cast<Eigen::Index>(std::lower_bound(tb, tb + n, lo) - tb);
  const auto end = static_cast<Eigen::Index>(std::upper_bound(tb, tb + n, hi) - tb);
  const Eigen::Index m = end - first;
  if (m < 8) return out;
  // The rest position: the mean of the samples in the rest (between the guess and the rest's far end).
  const double rest_lo = std::min(guess_s, rest_end_s), rest_hi = std::max(guess_s, rest_end_s);
  Eigen::Vector3d rest = Eigen::Vector3d::Zero();
  int in_rest = 0;
  Eigen::Index nearest = first;
  for (Eigen::Index i = first; i < end; ++i) {
    if (std::abs(t(i) - guess_s) < std::abs(t(nearest) - guess_s)) nearest = i;
    if (t(i) >= rest_lo && t(i) <= rest_hi) {
      rest += x.row(i).transpose();
      ++in_rest;
    }
  }
  rest = in_rest > 0 ? Eigen::Vector3d(rest / in_rest) : Eigen::Vector3d(x.row(nearest).transpose());
  // The positions along the direction from the rest to the window's farthest sample.
  Eigen::Index farthest = first;
  for (Eigen::Index i = first; i < end; ++i) {
    if ((x.row(i).transpose() - rest).squaredNorm() > (x.row(farthest).transpose() - rest).squaredNorm()) farthest = i;
  }
  Eigen::Vector3d u = x.row(farthest).transpose() - rest;
  const double reach = u.norm();
  if (!(reach > 1e-3)) return out;
  u /= reach;
  Eigen::VectorXd e(m), ts(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    e(i) = (x.row(first + i).transpose() - rest).dot(u);
    ts(i) = t(first + i);
  }
  // Levenberg-Marquardt over p = (boundary, T, E, c): residual e_i - E StillToGo(dir (boundary - t_i) / T) - c.
  Eigen::Vector4d p(guess_s, std::max(duration_guess_s, 0.2), reach, 0.0);
  const auto cost_at = [&](const Eigen::Vector4d& q, Eigen::VectorXd* r, Eigen::Matrix<double, Eigen::Dynamic, 4>* jac) {
    double cost = 0.0;
    for (Eigen::Index i = 0; i < m; ++i) {
      const double sigma = dir * (q(0) - ts(i)) / q(1);
      const double g = StillToGo(sigma);
      const double ri = e(i) - q(2) * g - q(3);
      cost += ri * ri;
      if (r != nullptr) (*r)(i) = ri;
      if (jac != nullptr) {
        const double slope = StillToGoSlope(sigma);
        jac->row(i) << -q(2) * slope * dir / q(1), q(2) * slope * sigma / q(1), -g, -1.0;
      }
    }
    return cost;
  };
  Eigen::VectorXd r(m);
  Eigen::Matrix<double, Eigen::Dynamic, 4> jac(m, 4);
  double cost = cost_at(p, &r, &jac);
  double lambda = 1e-3;
  bool converged = false;
  for (int iteration = 0; iteration < 50 && !converged; ++iteration) {
    const Eigen::Matrix4d jtj = jac.transpose() * jac;
    const Eigen::Vector4d jtr = jac.transpose() * r;
    bool improved = false;
    for (int attempt = 0; attempt < 10 && !improved; ++attempt) {
      Eigen::Matrix4d a = jtj;
      a.diagonal() += lambda * (jtj.diagonal().array() + 1e-12).matrix();
      const Eigen::Vector4d step = a.ldlt().solve(-jtr);
      Eigen::Vector4d q = p + step;
      if (!step.allFinite() || !(q(1) > 0.05)) {
        lambda *= 10.0;
        continue;
      }
      const double c = cost_at(q, nullptr, nullptr);
      if (c < cost) {
        improved = true;
        converged = cost - c <= 1e-12 * cost + 1e-18 || std::abs(step(0)) < 1e-6;
        p = q;
        cost = cost_at(p, &r, &jac);
        lambda = std::max(lambda * 0.3, 1e-9);
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) converged = true;  // no step lowers the cost: a minimum
  }
  out.boundary_s = p(0);
  out.duration_s = p(1);
  out.amplitude_m = p(2);
  out.rms_m = std::sqrt(cost / static_cast<double>(m));
  // A plausible flank: it ends inside the window, near the guess, with the hand moving towards the rest (E > 0
  // along the direction to the farthest point) over a reach of at least 0.1 s, and a fit better than a quarter of
  // the reach.
  out.ok = converged && p.allFinite() && p(0) > lo && p(0) < hi && std::abs(p(0) - guess_s) <= max_shift_s &&
           p(1) >= 0.1 && p(1) <= 10.0 && p(2) > 0.0 && out.rms_m < 0.25 * p(2);
  return out;
}

}  // namespace skill::learning
