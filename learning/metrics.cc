#include "learning/metrics.h"

#include <cmath>

#include "core/error.h"

namespace skill::learning {
namespace {

void CheckFinite(const Eigen::Ref<const Positions>& x, const char* function, const char* what) {
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    for (int j = 0; j < 3; ++j) {
      SKILL_THROW_UNLESS(std::isfinite(x(i, j)), function << ": " << what << " sample " << i << ": "
                                                          << "xyz"[j] << " is not finite (" << x(i, j) << ")");
    }
  }
}

void CheckPair(const Eigen::Ref<const Positions>& a, const Eigen::Ref<const Positions>& b,
               Eigen::Index min_rows, const char* function, const char* name_a, const char* name_b) {
  SKILL_THROW_UNLESS(a.rows() == b.rows(), function << ": " << name_a << " has " << a.rows() << " samples but "
                                                    << name_b << " has " << b.rows());
  SKILL_THROW_UNLESS(a.rows() >= min_rows,
                     function << ": " << a.rows() << " samples, at least " << min_rows << " needed");
  CheckFinite(a, function, name_a);
  CheckFinite(b, function, name_b);
}

}  // namespace

double Similarity(const Eigen::Ref<const Positions>& generated, const Eigen::Ref<const Positions>& reference,
                  double epsilon) {
  CheckPair(generated, reference, 2, "Similarity", "generated", "reference");
  SKILL_THROW_UNLESS(std::isfinite(epsilon) && epsilon >= 0.0,
                     "Similarity: epsilon must be >= 0 m, got " << epsilon);
  const Eigen::Index steps = generated.rows() - 1;
  double sum = 0.0;
  for (Eigen::Index t = 0; t < steps; ++t) {
    const Eigen::RowVector3d a = generated.row(t + 1) - generated.row(t);
    const Eigen::RowVector3d b = reference.row(t + 1) - reference.row(t);
    const double na = a.norm();
    const double nb = b.norm();
    const bool a_rests = na < epsilon || na == 0.0;
    const bool b_rests = nb < epsilon || nb == 0.0;
    if (a_rests && b_rests) {
      sum += 1.0;
    } else if (!a_rests && !b_rests) {
      sum += a.dot(b) / (na * nb);
    }
  }
  return sum / static_cast<double>(steps);
}

double Smoothness(const Eigen::Ref<const Positions>& x) {
  SKILL_THROW_UNLESS(x.rows() >= 4, "Smoothness: " << x.rows() << " samples, at least 4 needed");
  CheckFinite(x, "Smoothness", "trajectory");
  const Eigen::Index count = x.rows() - 3;
  double sum = 0.0;
  for (Eigen::Index t = 0; t < count; ++t) {
    sum += (x.row(t + 3) - 3.0 * x.row(t + 2) + 3.0 * x.row(t + 1) - x.row(t)).norm();
  }
  return sum / static_cast<double>(count);
}

double Rmse(const Eigen::Ref<const Positions>& a, const Eigen::Ref<const Positions>& b) {
  CheckPair(a, b, 1, "Rmse", "a", "b");
  return std::sqrt((a - b).rowwise().squaredNorm().mean());
}

}  // namespace skill::learning
