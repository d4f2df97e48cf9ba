#include "learning/quintic.h"

#include "core/error.h"

namespace skill::learning {

double QuinticProfile(double u) { return u * u * u * (10.0 + u * (-15.0 + 6.0 * u)); }

Positions QuinticRestToRest(const Eigen::Vector3d& start, const Eigen::Vector3d& goal, Eigen::Index steps) {
  SKILL_THROW_UNLESS(steps >= 2, "QuinticRestToRest: steps must be >= 2, got " << steps);
  SKILL_THROW_UNLESS(start.allFinite(), "QuinticRestToRest: start is not finite (" << start.transpose() << ")");
  SKILL_THROW_UNLESS(goal.allFinite(), "QuinticRestToRest: goal is not finite (" << goal.transpose() << ")");
  Positions x(steps, 3);
  const Eigen::RowVector3d delta = (goal - start).transpose();
  for (Eigen::Index k = 0; k < steps; ++k) {
    const double u = static_cast<double>(k) / static_cast<double>(steps - 1);
    x.row(k) = start.transpose() + QuinticProfile(u) * delta;
  }
  x.row(steps - 1) = goal.transpose();  // exactly, whatever the rounding of s(1)
  return x;
}

}  // namespace skill::learning
