// The DMP's parameters and model checks, and its rollouts (paper eq. 8-11 integrated exactly in normalised
// time, see dmp_system.h); the fit is in dmp_fit.cc.
#include "learning/dmp.h"

#include <cmath>

#include "core/error.h"
#include "learning/dmp_system.h"

namespace skill::learning {

using namespace dmp_internal;  // NOLINT(build/namespaces): the system this file integrates

namespace {

void CheckFinite(const Eigen::Vector3d& p, const char* what) {
  SKILL_THROW_UNLESS(p.allFinite(), "DMP rollout: " << what << " is not finite (" << p.transpose() << ")");
}

double ResolveDuration(const DmpModel& model, double duration) {
  SKILL_THROW_UNLESS(std::isfinite(duration), "DMP rollout: duration is not finite (" << duration << ")");
  return duration > 0.0 ? duration : model.tau;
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

}  // namespace skill::learning
