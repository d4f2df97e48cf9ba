// Trajectory values: timestamps plus N x 3 positions (seconds, metres), and rigid transforms between frames.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace skill::learning {

/// N x 3 positions, one row a sample, columns x, y, z in metres.
using Positions = Eigen::Matrix<double, Eigen::Dynamic, 3>;

/// A sampled Cartesian trajectory: t(i) is the time of row i of x, seconds, strictly increasing.
struct Trajectory {
  Eigen::VectorXd t;
  Positions x;

  Eigen::Index size() const { return t.size(); }
  double duration() const { return t.size() > 0 ? t(t.size() - 1) - t(0) : 0.0; }
};

/// Throws LearningError unless `trajectory` has at least `min_samples` rows, matching sizes, finite values
/// and strictly increasing times. `what` names the trajectory in the message (e.g. a file name).
void ValidateTrajectory(const Trajectory& trajectory, int min_samples = 2, const char* what = "trajectory");

/// A rigid transform of points from one frame to another (rotation + translation, metres).
struct RigidTransform {
  Eigen::Isometry3d to_from = Eigen::Isometry3d::Identity();  ///< maps points of `from` into `to`

  Eigen::Vector3d Apply(const Eigen::Vector3d& p) const { return to_from * p; }
  RigidTransform Inverse() const { return RigidTransform{to_from.inverse()}; }
};

/// The trajectory with every position mapped through `transform` (camera frame -> robot base frame).
Trajectory Transformed(const Trajectory& trajectory, const RigidTransform& transform);

}  // namespace skill::learning
