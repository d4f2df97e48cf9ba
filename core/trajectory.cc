#include "core/trajectory.h"

#include <cmath>

#include "core/error.h"

namespace skill::learning {

void ValidateTrajectory(const Trajectory& trajectory, int min_samples, const char* what) {
  SKILL_THROW_UNLESS(trajectory.t.size() == trajectory.x.rows(),
                     what << ": " << trajectory.t.size() << " timestamps but " << trajectory.x.rows()
                          << " positions");
  SKILL_THROW_UNLESS(trajectory.size() >= min_samples,
                     what << ": " << trajectory.size() << " samples, at least " << min_samples << " needed");
  for (Eigen::Index i = 0; i < trajectory.size(); ++i) {
    SKILL_THROW_UNLESS(std::isfinite(trajectory.t(i)),
                       what << ": sample " << i << ": time is not finite (" << trajectory.t(i) << ")");
    for (int j = 0; j < 3; ++j) {
      SKILL_THROW_UNLESS(std::isfinite(trajectory.x(i, j)), what << ": sample " << i << ": "
                                                                 << "xyz"[j] << " is not finite ("
                                                                 << trajectory.x(i, j) << ")");
    }
    if (i > 0) {
      SKILL_THROW_UNLESS(trajectory.t(i) > trajectory.t(i - 1),
                         what << ": sample " << i << ": time " << trajectory.t(i)
                              << " s does not increase (previous " << trajectory.t(i - 1) << " s)");
    }
  }
}

Trajectory Transformed(const Trajectory& trajectory, const RigidTransform& transform) {
  Trajectory out;
  out.t = trajectory.t;
  out.x = (trajectory.x * transform.to_from.rotation().transpose()).rowwise() +
          transform.to_from.translation().transpose();
  return out;
}

}  // namespace skill::learning
