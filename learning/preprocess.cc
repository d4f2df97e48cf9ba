#include "learning/preprocess.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "core/error.h"

namespace skill::learning {

CubicSpline::CubicSpline(const Eigen::Ref<const Eigen::VectorXd>& knots,
                         const Eigen::Ref<const Eigen::MatrixXd>& values)
    : knots_(knots), values_(values) {
  const Eigen::Index n = knots_.size();
  SKILL_THROW_UNLESS(n >= 2, "cubic spline: " << n << " knots, at least 2 needed");
  SKILL_THROW_UNLESS(values_.rows() == n,
                     "cubic spline: " << n << " knots but " << values_.rows() << " rows of values");
  SKILL_THROW_UNLESS(knots_.allFinite() && values_.allFinite(), "cubic spline: knots or values not finite");
  for (Eigen::Index i = 1; i < n; ++i) {
    SKILL_THROW_UNLESS(knots_(i) > knots_(i - 1), "cubic spline: knot " << i << " (" << knots_(i)
                                                                        << ") does not increase");
  }
  const Eigen::Index c = values_.cols();
  second_.setZero(n, c);
  if (n == 2) return;  // the straight line
  if (n == 3) {        // not-a-knot with three knots: the parabola, constant second derivative
    const double h0 = knots_(1) - knots_(0), h1 = knots_(2) - knots_(1);
    for (Eigen::Index j = 0; j < c; ++j) {
      const double d0 = (values_(1, j) - values_(0, j)) / h0, d1 = (values_(2, j) - values_(1, j)) / h1;
      second_.col(j).setConstant(2.0 * (d1 - d0) / (h0 + h1));
    }
    return;
  }
  // Unknowns M_1..M_{n-2}; the not-a-knot conditions (third derivative continuous at knots 1 and n-2) give
  // M_0 and M_{n-1} in terms of their neighbours, which keeps the system tridiagonal.
  const Eigen::Index m = n - 2;
  Eigen::VectorXd h(n - 1);
  for (Eigen::Index i = 0; i + 1 < n; ++i) h(i) = knots_(i + 1) - knots_(i);
  Eigen::VectorXd lower(m), diag(m), upper(m);
  for (Eigen::Index k = 0; k < m; ++k) {
    const Eigen::Index i = k + 1;
    lower(k) = h(i - 1);
    diag(k) = 2.0 * (h(i - 1) + h(i));
    upper(k) = h(i);
  }
  const double r0 = h(0) / h(1);  // M_0 = (1 + r0) M_1 - r0 M_2
  const double re = h(n - 2) / h(n - 3);  // M_{n-1} = (1 + re) M_{n-2} - re M_{n-3}
  diag(0) += lower(0) * (1.0 + r0);
  upper(0) -= lower(0) * r0;
  diag(m - 1) += upper(m - 1) * (1.0 + re);
  lower(m - 1) -= upper(m - 1) * re;
  Eigen::MatrixXd rhs(m, c);
  for (Eigen::Index k = 0; k < m; ++k) {
    const Eigen::Index i = k + 1;
    rhs.row(k) = 6.0 * ((values_.row(i + 1) - values_.row(i)) / h(i) - (values_.row(i) - values_.row(i - 1)) / h(i - 1));
  }
  // Thomas algorithm (the system is diagonally dominant for reasonable knot spacing).
  Eigen::VectorXd cprime(m);
  cprime(0) = upper(0) / diag(0);
  rhs.row(0) /= diag(0);
  for (Eigen::Index k = 1; k < m; ++k) {
    const double denom = diag(k) - lower(k) * cprime(k - 1);
    cprime(k) = upper(k) / denom;
    rhs.row(k) = (rhs.row(k) - lower(k) * rhs.row(k - 1)) / denom;
  }
  for (Eigen::Index k = m - 2; k >= 0; --k) rhs.row(k) -= cprime(k) * rhs.row(k + 1);
  second_.middleRows(1, m) = rhs;
  second_.row(0) = (1.0 + r0) * second_.row(1) - r0 * second_.row(2);
  second_.row(n - 1) = (1.0 + re) * second_.row(n - 2) - re * second_.row(n - 3);
}

void CubicSpline::EvaluateInto(const Eigen::Ref<const Eigen::VectorXd>& query, Eigen::MatrixXd* out) const {
  const Eigen::Index n = knots_.size();
  const Eigen::Index c = values_.cols();
  if (out->rows() != query.size() || out->cols() != c) out->resize(query.size(), c);
  Eigen::Index i = 0;  // interval [knots_(i), knots_(i + 1)], found by walking (sorted queries are O(1) each)
  for (Eigen::Index q = 0; q < query.size(); ++q) {
    const double x = query(q);
    while (i > 0 && x < knots_(i)) --i;
    while (i + 2 < n && x > knots_(i + 1)) ++i;
    const double hi = knots_(i + 1) - knots_(i);
    const double a = knots_(i + 1) - x, b = x - knots_(i);
    const double a3 = a * a * a / (6.0 * hi), b3 = b * b * b / (6.0 * hi);
    for (Eigen::Index j = 0; j < c; ++j) {
      const double mi = second_(i, j), mj = second_(i + 1, j);
      (*out)(q, j) = mi * a3 + mj * b3 + (values_(i, j) / hi - mi * hi / 6.0) * a +
                     (values_(i + 1, j) / hi - mj * hi / 6.0) * b;
    }
  }
}

Eigen::MatrixXd CubicSpline::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& query) const {
  Eigen::MatrixXd out;
  EvaluateInto(query, &out);
  return out;
}

Eigen::VectorXd UniformTimeline(double first, double last, Eigen::Index steps) {
  SKILL_THROW_UNLESS(steps >= 2, "timeline: " << steps << " steps, at least 2 needed");
  return Eigen::VectorXd::LinSpaced(steps, first, last);
}

Eigen::MatrixXd MovingAverage(const Eigen::Ref<const Eigen::MatrixXd>& values, int window, FilterEdges edges) {
  SKILL_THROW_UNLESS(window >= 1, "moving average: window " << window << ", must be >= 1");
  const Eigen::Index n = values.rows();
  Eigen::MatrixXd out(n, values.cols());
  if (window == 1 || n == 0) {
    out = values;
    return out;
  }
  const Eigen::Index half = window / 2;  // odd window: 2 half + 1 taps; even: 2 half + 1 taps, end taps halved
  const bool even = window % 2 == 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    Eigen::Index lo = i - half, hi = i + half;
    if (edges == FilterEdges::kShrink) {
      const Eigen::Index reach = std::min<Eigen::Index>({half, i, n - 1 - i});
      lo = i - reach;
      hi = i + reach;
    }
    double weight_sum = 0.0;
    out.row(i).setZero();
    for (Eigen::Index k = std::max<Eigen::Index>(lo, 0); k <= std::min<Eigen::Index>(hi, n - 1); ++k) {
      const double w = (even && (k == i - half || k == i + half)) ? 0.5 : 1.0;
      out.row(i) += w * values.row(k);
      weight_sum += w;
    }
    out.row(i) /= weight_sum;
  }
  return out;
}

Positions RemoveGlitches(const Eigen::Ref<const Positions>& x, double threshold_m) {
  SKILL_THROW_UNLESS(threshold_m > 0.0, "glitch removal: threshold " << threshold_m << " m, must be > 0");
  const Eigen::Index n = x.rows();
  Positions out = x;
  if (n < 4) return out;
  // Interior samples first: deviation from the midpoint of the two neighbours. A glitch at i also
  // displaces the midpoints of i - 1 and i + 1, by half as much, so the glitch is the local peak.
  Eigen::VectorXd deviation = Eigen::VectorXd::Zero(n);
  for (Eigen::Index i = 1; i + 1 < n; ++i) deviation(i) = (x.row(i) - 0.5 * (x.row(i - 1) + x.row(i + 1))).norm();
  // A glitch also jumps away from both neighbours (a neighbour of a glitch at the end of the recording is
  // off its own midpoint too, but close to its other neighbour).
  auto jumps = [&](Eigen::Index i, Eigen::Index j) { return (x.row(i) - x.row(j)).norm() > threshold_m; };
  for (Eigen::Index i = 1; i + 1 < n; ++i) {
    if (deviation(i) <= threshold_m || deviation(i - 1) >= deviation(i) || deviation(i + 1) > deviation(i)) continue;
    if (!jumps(i, i - 1) || !jumps(i, i + 1)) continue;
    out.row(i) = 0.5 * (x.row(i - 1) + x.row(i + 1));
  }
  // Then pairs of consecutive glitches: both samples far off the straight line between the samples
  // around them, and jumping away from those.
  for (Eigen::Index i = 1; i + 2 < n; ++i) {
    const Eigen::RowVector3d a = out.row(i - 1), b = out.row(i + 2);
    const Eigen::RowVector3d p = (2.0 * a + b) / 3.0, q = (a + 2.0 * b) / 3.0;
    if ((out.row(i) - p).norm() > threshold_m && (out.row(i + 1) - q).norm() > threshold_m &&
        (out.row(i) - a).norm() > threshold_m && (out.row(i + 1) - b).norm() > threshold_m &&
        (a - b).norm() < threshold_m) {
      out.row(i) = p;
      out.row(i + 1) = q;
    }
  }
  // Then the two ends, against the straight-line extrapolation of the cleaned next two samples.
  const Eigen::RowVector3d first = 2.0 * out.row(1) - out.row(2);
  const Eigen::RowVector3d last = 2.0 * out.row(n - 2) - out.row(n - 3);
  if ((out.row(0) - first).norm() > threshold_m && jumps(0, 1)) out.row(0) = first;
  if ((out.row(n - 1) - last).norm() > threshold_m && jumps(n - 1, n - 2)) out.row(n - 1) = last;
  return out;
}

Positions StitchJumps(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& x,
                      double max_speed_mps) {
  SKILL_THROW_UNLESS(max_speed_mps > 0.0, "jump stitching: speed " << max_speed_mps << " m/s, must be > 0");
  Positions out = x;
  Eigen::RowVector3d shift = Eigen::RowVector3d::Zero();
  for (Eigen::Index i = 1; i < x.rows(); ++i) {
    const Eigen::RowVector3d step = x.row(i) - x.row(i - 1);
    if (step.norm() > max_speed_mps * (t(i) - t(i - 1))) shift += step;
    out.row(i) = x.row(i) - shift;
  }
  return out;
}

Trajectory Resample(const Trajectory& trajectory, Eigen::Index steps) {
  ValidateTrajectory(trajectory, 2, "resample");
  const Eigen::VectorXd timeline = UniformTimeline(trajectory.t(0), trajectory.t(trajectory.size() - 1), steps);
  const CubicSpline spline(trajectory.t, trajectory.x);
  Eigen::MatrixXd values;
  spline.EvaluateInto(timeline, &values);
  return Trajectory{timeline, values};
}

Trajectory Preprocess(const Trajectory& trajectory, const PreprocessParams& params) {
  ValidateTrajectory(trajectory, 2, "preprocess");
  Trajectory filtered;
  filtered.t = trajectory.t;
  filtered.x = params.remove_glitches ? RemoveGlitches(trajectory.x) : trajectory.x;
  filtered.x = MovingAverage(filtered.x, params.moving_average_window);
  return Resample(filtered, params.steps);
}

}  // namespace skill::learning
