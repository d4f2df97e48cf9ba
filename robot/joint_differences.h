// Finite differences of a joint (or tool) trajectory shared by the checks (scara.cc) and the time scaling
// (joint_timing.cc). Internal to robot/: not part of its interface.
#pragma once

#include <algorithm>

#include <Eigen/Core>

namespace skill::learning::detail {

// Interval velocities: row k is (q(k + 1) - q(k)) / (t(k + 1) - t(k)), k = 0 .. n - 2.
inline Eigen::MatrixXd IntervalVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& q) {
  const Eigen::Index n = t.size();
  Eigen::MatrixXd v(std::max<Eigen::Index>(n - 1, 0), q.cols());
  for (Eigen::Index k = 0; k + 1 < n; ++k) v.row(k) = (q.row(k + 1) - q.row(k)) / (t(k + 1) - t(k));
  return v;
}

// Point accelerations (n rows, n >= 2): the difference of the adjacent interval velocities over the distance
// of the intervals' midpoints; at the ends from or to rest over half an interval when `rest_at_ends`, else 0.
inline Eigen::MatrixXd PointAccelerations(const Eigen::VectorXd& t, const Eigen::MatrixXd& v, bool rest_at_ends) {
  const Eigen::Index n = t.size();
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, v.cols());
  if (n < 2) return a;
  for (Eigen::Index i = 1; i + 1 < n; ++i) a.row(i) = (v.row(i) - v.row(i - 1)) / (0.5 * (t(i + 1) - t(i - 1)));
  if (rest_at_ends) {
    a.row(0) = v.row(0) / (0.5 * (t(1) - t(0)));
    a.row(n - 1) = -v.row(n - 2) / (0.5 * (t(n - 1) - t(n - 2)));
  }
  return a;
}


}  // namespace skill::learning::detail
