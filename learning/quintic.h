// The quintic-polynomial baseline of paper 4.2: a rest-to-rest fifth-order profile between two points.
#pragma once

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// The minimum-jerk quintic s(u) = 10u^3 - 15u^4 + 6u^5 on u in [0, 1] (s(0) = 0, s(1) = 1, first and
/// second derivatives zero at both ends), the closed form of a quintic with those six boundary conditions.
double QuinticProfile(double u);

/// `steps` samples of start + (goal - start) s(u) at u = k / (steps - 1): paper 4.2's baseline with the
/// boundary velocities and accelerations constrained to zero. Time is implicit (equally spaced samples),
/// as paper eq. 13-14 compare trajectories step by step. Throws LearningError if steps < 2 or a point is
/// not finite.
Positions QuinticRestToRest(const Eigen::Vector3d& start, const Eigen::Vector3d& goal, Eigen::Index steps);

}  // namespace skill::learning
