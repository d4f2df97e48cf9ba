// The joint trajectory's timing (split from scara.cc by responsibility): knot velocities, uniform and local
// time scaling to the joint limits, and resampling to the controller's rate (see scara.h).
#include "robot/scara.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "robot/joint_differences.h"

namespace skill::learning {
namespace {

using detail::IntervalVelocities;
using detail::PointAccelerations;

// Uniform time scaling overshoots by this relative margin so that round-off in the stretched times cannot
// leave a speed a hair above its limit.
constexpr double kScaleMargin = 1e-9;

constexpr Joint kJoints[kScaraJoints] = {Joint::kJ1, Joint::kJ2, Joint::kZ, Joint::kR};

void RequireWellFormed(const Eigen::VectorXd& t, const Eigen::MatrixXd& values, const char* what) {
  SKILL_THROW_UNLESS(t.size() >= 1, what << " has no points");
  SKILL_THROW_UNLESS(values.rows() == t.size(),
                     what << " has " << t.size() << " times but " << values.rows() << " rows of values");
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(t(i)) && values.row(i).allFinite(),
                       what << " point " << i << " is not finite (t = " << t(i) << ")");
    SKILL_THROW_UNLESS(i == 0 || t(i) > t(i - 1), what << " times not strictly increasing at point " << i << ": "
                                                       << t(i - 1) << " then " << t(i) << " s");
  }
}

// Cubic Hermite interpolation of `p` with knot derivatives `m` on the grid t(0) + k / rate_hz (see ResampleToRate).
void HermiteResample(const Eigen::VectorXd& t, const Eigen::MatrixXd& p, const Eigen::MatrixXd& m, double rate_hz,
                     Eigen::VectorXd* t_out, Eigen::MatrixXd* p_out, Eigen::MatrixXd* m_out) {
  SKILL_THROW_UNLESS(std::isfinite(rate_hz) && rate_hz > 0.0, "resampling rate must be positive, got " << rate_hz);
  const Eigen::Index n = t.size();
  const double period = 1.0 / rate_hz;
  const double span = t(n - 1) - t(0);
  // The grid's last point not past the end (the epsilon keeps an end on the grid from being lost to round-off).
  const auto last_k = static_cast<Eigen::Index>(std::floor(span * rate_hz + 1e-9));
  const bool extra = t(0) + static_cast<double>(last_k) * period < t(n - 1) - 1e-9 * std::max(1.0, span);
  const Eigen::Index count = last_k + 1 + (extra ? 1 : 0);
  t_out->resize(count);
  p_out->resize(count, p.cols());
  m_out->resize(count, p.cols());
  Eigen::Index seg = 0;
  for (Eigen::Index k = 0; k <= last_k; ++k) {
    const double tau = t(0) + static_cast<double>(k) * period;
    (*t_out)(k) = tau;
    if (n == 1) {
      p_out->row(k) = p.row(0);
      m_out->row(k) = m.row(0);
      continue;
    }
    while (seg + 2 < n && tau >= t(seg + 1)) ++seg;
    const double h = t(seg + 1) - t(seg);
    const double s = std::clamp((tau - t(seg)) / h, 0.0, 1.0);
    const double s2 = s * s;
    const double s3 = s2 * s;
    const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
    const double d00 = 6 * s2 - 6 * s, d10 = 3 * s2 - 4 * s + 1, d01 = -6 * s2 + 6 * s, d11 = 3 * s2 - 2 * s;
    p_out->row(k) = h00 * p.row(seg) + h10 * h * m.row(seg) + h01 * p.row(seg + 1) + h11 * h * m.row(seg + 1);
    m_out->row(k) = (d00 * p.row(seg) + d01 * p.row(seg + 1)) / h + d10 * m.row(seg) + d11 * m.row(seg + 1);
  }
  if (extra) {
    (*t_out)(count - 1) = t(0) + static_cast<double>(last_k + 1) * period;
    p_out->row(count - 1) = p.row(n - 1);
    m_out->row(count - 1) = m.row(n - 1);
  }
}

// The largest |velocity| and |acceleration| of the Hermite interpolant of (q, qd) on each column: on a cubic
// piece the acceleration is linear (extremes at the ends) and the velocity quadratic (extremes at the ends or
// at its vertex).
void HermitePeaks(const Eigen::VectorXd& t, const Eigen::MatrixXd& q, const Eigen::MatrixXd& qd,
                  Eigen::VectorXd* peak_v, Eigen::VectorXd* peak_a) {
  *peak_v = qd.cwiseAbs().colwise().maxCoeff().transpose();
  *peak_a = Eigen::VectorXd::Zero(q.cols());
  for (Eigen::Index i = 0; i + 1 < t.size(); ++i) {
    const double h = t(i + 1) - t(i);
    for (Eigen::Index c = 0; c < q.cols(); ++c) {
      const double slope = (q(i + 1, c) - q(i, c)) / h, m0 = qd(i, c), m1 = qd(i + 1, c);
      const double a0 = (6.0 * slope - 4.0 * m0 - 2.0 * m1) / h, a1 = (-6.0 * slope + 2.0 * m0 + 4.0 * m1) / h;
      (*peak_a)(c) = std::max({(*peak_a)(c), std::abs(a0), std::abs(a1)});
      // v(s) = A s^2 + B s + m0 on s in [0, 1].
      const double A = -6.0 * slope + 3.0 * m0 + 3.0 * m1, B = 6.0 * slope - 4.0 * m0 - 2.0 * m1;
      if (A != 0.0) {
        const double vertex = -B / (2.0 * A);
        if (vertex > 0.0 && vertex < 1.0) {
          (*peak_v)(c) = std::max((*peak_v)(c), std::abs((A * vertex + B) * vertex + m0));
        }
      }
    }
  }
}

// The ramp's fraction x in [0, 1] at which EaseToRest's ramp of duration l has covered plan time tau (0 <= tau
// <= l / 2): the root of g(x) = x^3 - x^4 / 2 - tau / l (the pace 3x^2 - 2x^3 integrated). g increases and is
// convex on [0, 1], so from any start Newton's first step lands right of the root (the tangent lies below g) and
// the next ones descend to it monotonically, quadratically: once a step is below 1e-8 x, the error left is
// below ~(step / x)^2 = 1e-16 relative. The start, y (1 + y / 6 + y^2 / 12) with y = cbrt(tau / l), is the
// root's series in y: about two steps (where bisection took 60).
double RampFraction(double tau, double l) {
  const double c = tau / l;
  if (!(c > 0.0)) return 0.0;
  if (c >= 0.5) return 1.0;
  const double y = std::cbrt(c);
  double x = std::min(1.0, y * (1.0 + y * (1.0 / 6.0 + y / 12.0)));
  for (int k = 0; k < 8; ++k) {
    const double step = (x * x * x * (1.0 - 0.5 * x) - c) / (x * x * (3.0 - 2.0 * x));
    x = std::min(1.0, x - step);
    if (std::abs(step) <= 1e-8 * x) break;
  }
  return x;
}

}  // namespace

Eigen::MatrixXd KnotVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& values, bool rest_at_ends) {
  RequireWellFormed(t, values, "trajectory");
  const Eigen::Index n = t.size();
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(n, values.cols());
  if (n < 2) return m;
  const Eigen::MatrixXd v = IntervalVelocities(t, values);
  if (!rest_at_ends) {
    // One-sided three-point estimates (the derivative of the parabola through the end points).
    if (n == 2) {
      m.row(0) = m.row(1) = v.row(0);
      return m;
    }
    const double h0 = t(1) - t(0), h1 = t(2) - t(1);
    m.row(0) = v.row(0) - h0 * (v.row(1) - v.row(0)) / (h0 + h1);
    const double ha = t(n - 2) - t(n - 3), hb = t(n - 1) - t(n - 2);
    m.row(n - 1) = v.row(n - 2) + hb * (v.row(n - 2) - v.row(n - 3)) / (ha + hb);
  }
  if (n == 2) return m;
  // Continuity of the Hermite pieces' second derivatives at each interior knot i (a tridiagonal system,
  // strictly diagonally dominant, solved by the Thomas algorithm):
  //   m(i-1) / h(i-1) + 2 (1 / h(i-1) + 1 / h(i)) m(i) + m(i+1) / h(i) = 3 (v(i-1) / h(i-1) + v(i) / h(i)).
  const Eigen::Index k = n - 2;  // unknowns m(1) .. m(n-2)
  Eigen::VectorXd c_prime(k);
  Eigen::MatrixXd d_prime(k, values.cols());
  for (Eigen::Index j = 0; j < k; ++j) {
    const Eigen::Index i = j + 1;
    const double h_before = t(i) - t(i - 1), h_after = t(i + 1) - t(i);
    const double a = 1.0 / h_before, b = 2.0 * (1.0 / h_before + 1.0 / h_after), c = 1.0 / h_after;
    Eigen::RowVectorXd d = 3.0 * (v.row(i - 1) / h_before + v.row(i) / h_after);
    if (i == 1) d -= a * m.row(0);
    if (i == n - 2) d -= c * m.row(n - 1);
    const double denom = j == 0 ? b : b - a * c_prime(j - 1);
    c_prime(j) = c / denom;
    d_prime.row(j) = j == 0 ? Eigen::RowVectorXd(d / denom) : Eigen::RowVectorXd((d - a * d_prime.row(j - 1)) / denom);
  }
  m.row(k) = d_prime.row(k - 1);
  for (Eigen::Index j = k - 2; j >= 0; --j) m.row(j + 1) = d_prime.row(j) - c_prime(j) * m.row(j + 2);
  return m;
}

TimeScaling ScaleTimeToLimits(const JointTrajectory& joints, const ScaraLimits& limits, double fraction,
                              bool rest_at_ends) {
  limits.CheckInvariants();
  SKILL_THROW_UNLESS(std::isfinite(fraction) && fraction > 0.0 && fraction <= 1.0,
                     "time scaling fraction of the limits must be in (0, 1], got " << fraction);
  const Eigen::MatrixXd q = joints.q;
  RequireWellFormed(joints.t, q, "joint trajectory");
  SKILL_THROW_UNLESS(joints.qd.rows() == 0 || joints.qd.rows() == joints.t.size(),
                     "joint trajectory has " << joints.t.size() << " times but " << joints.qd.rows()
                                             << " rows of velocities");
  TimeScaling result;
  result.trajectory = joints;
  const Eigen::Index n = joints.t.size();
  if (n < 2) return result;

  const Eigen::MatrixXd v = IntervalVelocities(joints.t, q);
  const Eigen::MatrixXd a = PointAccelerations(joints.t, v, rest_at_ends);
  Eigen::VectorXd peak_v = v.cwiseAbs().colwise().maxCoeff().transpose();
  Eigen::VectorXd peak_a = a.cwiseAbs().colwise().maxCoeff().transpose();
  if (joints.qd.rows() == n) {
    // The stream is resampled from the interpolant, whose peaks between the knots the knots' finite
    // differences miss (~1% for a minimum-jerk profile at 100 Hz).
    const Eigen::MatrixXd qd = joints.qd;
    Eigen::VectorXd hermite_v, hermite_a;
    HermitePeaks(joints.t, q, qd, &hermite_v, &hermite_a);
    peak_v = peak_v.cwiseMax(hermite_v);
    peak_a = peak_a.cwiseMax(hermite_a);
  }
  double scale = 1.0;
  for (Joint j : kJoints) {
    const int c = static_cast<int>(j);
    // Speeds scale with 1 / s and accelerations with 1 / s^2 under t -> t0 + s (t - t0).
    scale = std::max(scale, peak_v(c) / (fraction * limits.max_velocity[j]));
    scale = std::max(scale, std::sqrt(peak_a(c) / (fraction * limits.max_acceleration[j])));
  }
  if (scale <= 1.0) return result;
  scale *= 1.0 + kScaleMargin;
  result.scale = scale;
  const double t0 = joints.t(0);
  result.trajectory.t = (joints.t.array() - t0) * scale + t0;
  if (joints.qd.rows() > 0) result.trajectory.qd = joints.qd / scale;
  return result;
}

LocalTimeScaling RetimeLocally(const JointTrajectory& joints, const ScaraLimits& limits, double fraction,
                               bool rest_at_ends, double window_s, int iterations) {
  SKILL_THROW_UNLESS(std::isfinite(window_s) && window_s > 0.0, "local re-timing window " << window_s << " s is not > 0");
  LocalTimeScaling out;
  const TimeScaling uniform = ScaleTimeToLimits(joints, limits, fraction, rest_at_ends);  // validates too
  out.uniform_scale = uniform.scale;
  out.trajectory = joints;
  const Eigen::Index n = joints.t.size();
  if (n < 3 || uniform.scale <= 1.0) {
    out.trajectory = uniform.trajectory;
    return out;
  }
  const Eigen::MatrixXd q = joints.q;
  Eigen::VectorXd t = joints.t;
  const double duration = t(n - 1) - t(0);
  Eigen::VectorXd need(n), widened(n), smooth(n);
  for (int it = 0; it < iterations; ++it) {
    const Eigen::MatrixXd qd = KnotVelocities(t, q, rest_at_ends);
    const Eigen::MatrixXd v = IntervalVelocities(t, q);
    const Eigen::MatrixXd a = PointAccelerations(t, v, rest_at_ends);
    // The factor each knot needs: its acceleration's square root, and the speeds of the intervals beside it
    // (the finite differences and the interpolant's peak inside each).
    need.setOnes();
    for (Eigen::Index i = 0; i < n; ++i) {
      for (Joint j : kJoints) {
        const int c = static_cast<int>(j);
        const double vmax = fraction * limits.max_velocity[j], amax = fraction * limits.max_acceleration[j];
        double r = std::sqrt(std::abs(a(i, c)) / amax);
        r = std::max(r, std::abs(qd(i, c)) / vmax);
        if (i + 1 < n) r = std::max(r, std::abs(v(i, c)) / vmax);
        if (i > 0) r = std::max(r, std::abs(v(i - 1, c)) / vmax);
        need(i) = std::max(need(i), r);
      }
    }
    if (need.maxCoeff() <= 1.0) break;
    // Slightly more than asked, so that the iteration converges from above rather than creeping up to it.
    need = (need.array() > 1.0).select(need.array() * 1.02, need.array());
    // Widen over the window (a running maximum), then smooth (a running mean): the pace changes gradually,
    // so that the warp itself adds little acceleration.
    Eigen::Index lo = 0, hi = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      while (t(i) - t(lo) > window_s) ++lo;
      while (hi + 1 < n && t(hi + 1) - t(i) <= window_s) ++hi;
      widened(i) = need.segment(lo, hi - lo + 1).maxCoeff();
    }
    lo = hi = 0;
    double sum = widened(0);
    for (Eigen::Index i = 0; i < n; ++i) {
      while (hi + 1 < n && t(hi + 1) - t(i) <= window_s) sum += widened(++hi);
      while (t(i) - t(lo) > window_s) sum -= widened(lo++);
      smooth(i) = std::max(1.0, sum / static_cast<double>(hi - lo + 1));
    }
    Eigen::VectorXd stretched(n);
    stretched(0) = t(0);
    for (Eigen::Index k = 0; k + 1 < n; ++k) {
      const double f = 0.5 * (smooth(k) + smooth(k + 1));
      stretched(k + 1) = stretched(k) + (t(k + 1) - t(k)) * f;
    }
    t = stretched;
  }
  JointTrajectory retimed;
  retimed.t = t;
  retimed.q = joints.q;
  retimed.qd = KnotVelocities(t, q, rest_at_ends);
  const TimeScaling rest = ScaleTimeToLimits(retimed, limits, fraction, rest_at_ends);
  out.trajectory = rest.trajectory;
  const Eigen::VectorXd& final_t = out.trajectory.t;
  out.duration_ratio = (final_t(n - 1) - final_t(0)) / duration;
  double peak = 1.0;
  for (Eigen::Index k = 0; k + 1 < n; ++k) {
    peak = std::max(peak, (final_t(k + 1) - final_t(k)) / (joints.t(k + 1) - joints.t(k)));
  }
  out.peak_factor = peak;
  if (out.duration_ratio >= uniform.scale) {  // the warp did no better than one factor: take that
    out.trajectory = uniform.trajectory;
    out.duration_ratio = out.peak_factor = uniform.scale;
  }
  return out;
}

Eigen::VectorXd EaseToRest(const Eigen::VectorXd& t, double ease_s) {
  const Eigen::Index n = t.size();
  if (n < 2 || !(ease_s > 0.0)) return t;
  const double t0 = t(0), duration = t(n - 1) - t0;
  const double w = std::min(ease_s, duration / 4.0);  // plan time taken by each end's ramp
  if (!(w > 0.0)) return t;
  const double l = 2.0 * w;  // the ramp's own duration: the pace 3x^2 - 2x^3 averages 1/2
  Eigen::VectorXd u(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const double tau = t(i) - t0;
    if (tau <= w) {
      u(i) = RampFraction(tau, l) * l;
    } else if (tau >= duration - w) {
      u(i) = (duration + 2.0 * w) - RampFraction(duration - tau, l) * l;
    } else {
      u(i) = tau + w;
    }
    u(i) += t0;
  }
  u(0) = t0;
  for (Eigen::Index i = 1; i < n; ++i) u(i) = std::max(u(i), u(i - 1) + 1e-9);  // strictly increasing
  return u;
}

JointTrajectory ResampleToRate(const JointTrajectory& joints, double rate_hz) {
  const Eigen::MatrixXd q = joints.q;
  RequireWellFormed(joints.t, q, "joint trajectory");
  const Eigen::MatrixXd qd = joints.qd;
  SKILL_THROW_UNLESS(qd.rows() == joints.t.size() && qd.allFinite(),
                     "joint trajectory needs finite knot velocities for every point, has "
                         << qd.rows() << " rows for " << joints.t.size() << " points");
  Eigen::VectorXd t;
  Eigen::MatrixXd p, m;
  HermiteResample(joints.t, q, qd, rate_hz, &t, &p, &m);
  JointTrajectory out;
  out.t = std::move(t);
  out.q = p;
  out.qd = m;
  return out;
}

ToolTrajectory ResampleToRate(const ToolTrajectory& plan, double rate_hz, bool rest_at_ends) {
  const Eigen::MatrixXd pose = plan.pose;
  const Eigen::MatrixXd m = KnotVelocities(plan.t, pose, rest_at_ends);
  Eigen::VectorXd t;
  Eigen::MatrixXd p, md;
  HermiteResample(plan.t, pose, m, rate_hz, &t, &p, &md);
  ToolTrajectory out;
  out.t = std::move(t);
  out.pose = p;
  return out;
}

}  // namespace skill::learning
