// Discrete dynamic movement primitives, one per Cartesian axis (paper 2.4, eq. 8-11).
//
// Canonical system (paper eq. 8), solved in closed form: x(t) = exp(-alpha_x t / tau).
// Transformation system (paper eq. 9) with z = tau dy/dt, K = alpha_z beta_z, D = alpha_z:
//   kPaper:           tau z' = K (G - y) - D z + phi(x) x (G - y0)                       (paper eq. 9-10)
//   kShapePreserving: tau z' = K (G - y) - D z - K (G - y0) p + K phi(x) x      (Pastor 2009, Hoffmann 2009)
// where phi(x) = sum_i Psi_i(x) w_i / sum_i Psi_i(x) with Gaussian Psi_i (paper eq. 11). In the
// shape-preserving form p is the goal shift: p = x literally (kPhase), or a lag-compensated progress
// profile, minimum jerk (kMinimumJerk) or the demonstration's own (kDemonstrated,
// kDemonstratedSpeed), see DmpGoalShift.
#pragma once

#include <memory>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// Basis counts above this are refused; it bounds the stack buffers of the allocation-free rollout.
constexpr int kMaxDmpBasisCount = 200;

/// Fewest demonstration samples LearnDmp accepts (below it the finite differences are too coarse).
constexpr int kMinDmpSamples = 4;

/// kPaper scales the forcing term of each axis by (G - y0), so a new start and goal scale the learned
/// shape per axis by (G' - y0') / (G - y0). An axis whose |G - y0| is below this (metres) uses
/// +-kDmpMinDisplacementM instead, in learning and rollout alike (sign of the demonstration), so that
/// start == goal keeps finite weights and reproduces the demonstration instead of dividing by zero.
constexpr double kDmpMinDisplacementM = 1e-3;

/// Highest degree of the progress polynomial (DmpGoalShift::kDemonstrated, kDemonstratedSpeed) a model may
/// carry; it bounds the stack buffers of the allocation-free rollout. LearnDmp fits degree
/// min(12, samples - 1).
constexpr int kMaxDmpProgressDegree = 32;

enum class DmpFormulation {
  kPaper,            ///< paper eq. 9-10: forcing term scaled by x (G - y0)
  kShapePreserving,  ///< Pastor 2009 / Hoffmann 2009: forcing not scaled by (G - y0); start == goal is fine
};

/// How the shape-preserving form moves its attractor from y0 to G (the term -K (G - y0) p).
enum class DmpGoalShift {
  /// p = x, Pastor 2009 literally. A new start or goal then adds the spring-damper's lagged response to an
  /// exponential, which has a jerk step K alpha_x / tau^3 at t = 0 and, at t = tau, is still about
  /// 2.5 % (alpha_x = ln 100) of the change (G' - y0') - (G - y0) short of the new goal.
  kPhase,
  /// p(u) = 1 - s(u) - (s''(u) + D s'(u)) / K with u = t / tau and s the quintic minimum-jerk profile
  /// 10u^3 - 15u^4 + 6u^5 (p = 0 for u >= 1). The second term cancels the spring-damper lag, so a new start
  /// and goal add exactly (y0' - y0) + ((G' - y0') - (G - y0)) s(u) to the reproduced demonstration: the
  /// rollout keeps the demonstrated shape, reaches the new goal at t = tau as precisely as it reproduces
  /// the demonstration's, and the added jerk is that of a minimum-jerk move.
  kMinimumJerk,
  /// kMinimumJerk's lag compensation with s replaced by the demonstration's own progress along its chord,
  /// sigma(u) ~ (y(u) - y0) . (G - y0) / |G - y0|^2: a new start and goal add exactly
  /// (y0' - y0) + ((G' - y0') - (G - y0)) sigma(u) to the reproduction (the rollout's z(0) gains that
  /// offset's start velocity, ((G' - y0') - (G - y0)) sigma'(0) in normalised time) and reach the new goal
  /// at t = tau as precisely as the reproduction reaches the demonstrated one. The offset moves when the
  /// demonstration moves along its chord, so where the hand is slow the generalised path keeps the
  /// demonstrated direction (paper eq. 13) instead of being overtaken by a minimum-jerk offset; an offset
  /// along the chord stretches the path exactly. The price is jerk: the offset carries the jerk of sigma.
  /// sigma is a Bernstein polynomial with non-decreasing coefficients (DmpModel::progress_coefficients:
  /// sigma(0) = 0, sigma(1) = 1, monotone) fitted to the demonstrated rate sigma' relative to the
  /// demonstrated speed, with a small jerk penalty (start_at_rest: sigma'(0) = 0, so the rollout starts at
  /// rest). The forcing term is then left with the motion off the chord, which the automatic count usually
  /// meets with fewer basis functions. Below a chord of kDmpMinDisplacementM sigma is undefined: LearnDmp
  /// falls back to kMinimumJerk for that model (and its params say so).
  kDemonstrated,
  /// As kDemonstrated with sigma' proportional to the demonstrated squared speed |y'(u)|^2. The direction
  /// error that an offset c sigma' adds to y' at a step grows like |c| sigma' / |y'|; for offsets of any
  /// direction, sum sigma'^2 / |y'|^2 under sum sigma' = 1 is least for sigma' ~ |y'|^2, so the offset moves
  /// where the demonstration is fast. On the simulated skill (20 seeds, 3 phases, 100 new point sets
  /// within 5 cm) it beat kMinimumJerk's mean and worst similarity in all 60 cases (kDemonstrated: 48 and
  /// 51 of 60), smoothness ratio to the GMR reference at most 1.12. Its sigma is more peaked, hence more
  /// jerk beside a nearly jerk-free demonstration. Needs motion, not a chord: falls back to kMinimumJerk
  /// below a path length of kDmpMinDisplacementM, and so handles start == goal.
  kDemonstratedSpeed,
};

/// Where the basis centres lie (paper eq. 11 says "equal spacing along the phase").
enum class DmpBasisSpacing {
  /// Equal spacing in x, the paper literally. With x(tau) = 0.01 half of the basis functions sit in the
  /// first 15 % of the motion and the second half of the motion gets one or two: late detail underfits.
  kPhase,
  /// Equal spacing in time, c_i = exp(-alpha_x i / (K - 1)): every part of the motion gets the same
  /// resolution, so fewer basis functions reach a given reproduction error.
  kTime,
};

/// How LearnDmp fits the weights of paper eq. 10 to the forcing term the demonstration needs.
enum class DmpRegression {
  /// Locally weighted regression, the paper's (and Schaal's / Ijspeert's) choice: each w_i independently
  /// minimises sum_n Psi_i(x_n) (f_n - w_i s_n)^2. It is a local average, so it smooths the forcing term
  /// and needs many basis functions (50-60 for a reach with a lift) before the reproduction is as smooth
  /// (paper eq. 14) and ends as close to the goal as the automatic count asks.
  kLocallyWeighted,
  /// Least squares over all weights of the normalised mixture at once (ridge 1e-8 of the mean diagonal, for
  /// counts near or above the sample count): the best fit of eq. 10 itself, 11-19 basis functions for the
  /// same criteria.
  kLeastSquares,
};

struct DmpParams {
  DmpFormulation formulation = DmpFormulation::kShapePreserving;
  DmpGoalShift goal_shift = DmpGoalShift::kDemonstratedSpeed;  ///< kShapePreserving only
  DmpBasisSpacing spacing = DmpBasisSpacing::kTime;
  DmpRegression regression = DmpRegression::kLeastSquares;
  /// Number of basis functions K'; 0 = the smallest count in [1, max_basis_count] whose reproduction of
  /// the demonstration (rollout to its own start and goal at its own times) has
  ///  - a max abs error per axis over the trajectory below auto_tolerance times the motion's range (max
  ///    over axes of max - min): MeasureReproduction's fraction_of_range, and
  ///  - a paper eq. 14 smoothness at most (1 + auto_smoothness_tolerance) times the demonstration's own
  ///    (plus 1e-7 of the range, so that a jerk-free demonstration can be met): a fit can be within 1 % in
  ///    position yet wiggle at the basis spacing, which eq. 14 (third differences) magnifies, and
  ///  - a last sample within auto_goal_tolerance times the range of the goal: the goal (a pick or place
  ///    point) matters more than the path, and the rollout to a new goal misses it by as much (kMinimumJerk);
  /// else the count with the smallest max of the three excesses, each as a ratio to its allowance. The
  /// search gallops (1, 2, 4, ...) to the first passing count and bisects below it. The paper uses a
  /// fixed 10.
  int basis_count = 0;
  int max_basis_count = 60;
  double auto_tolerance = 0.01;
  double auto_smoothness_tolerance = 0.05;
  double auto_goal_tolerance = 1e-3;
  double alpha_z = 25.0;               ///< paper eq. 9
  double beta_z = 6.25;                ///< must be alpha_z / 4 (critically damped, as the paper sets it)
  double alpha_x = 4.605170185988091;  ///< ln 100: x(tau) = 0.01 (paper eq. 8)
  /// sigma_i of paper eq. 11 = width_scale * (mean distance in x from centre i to its neighbours), in
  /// [0.1, 10]. Narrower bases fit with fewer functions but make the forcing term ripple (eq. 14 suffers);
  /// 1.0 measured best with least squares.
  double width_scale = 1.0;
  /// Integration resolution. The basis mixture is evaluated on a uniform grid of knots in t / tau, fine
  /// enough that the narrowest basis function's width in time (sigma_i / (alpha_x c_i), normalised by
  /// tau) spans this many knots, and is a cubic Hermite polynomial between them (exact values and time
  /// derivatives at the knots; O(h^4) error). Between output samples the critically damped spring-damper
  /// is integrated exactly over sub-steps no longer than the knot spacing (and 1/16 of the motion, for the
  /// goal shift): no 1 ms Euler sub-steps, and the cost is about (knots x K) exponentials plus a few dozen
  /// flops per sample. The error falls 16-fold per doubling: against RK4 at 0.1 ms steps the simulated skill's
  /// phases (15-17 basis functions) are within 1.7-4.8e-6 m at 2, 1.1-3.8e-7 m at 4 and 0.8-2.5e-8 m at 8
  /// (tests/learning/dmp_rollout_test.cc); 4 keeps a rollout within 1e-6 m.
  int knots_per_width = 4;
  /// true: z(0) = 0, the classic DMP starting at rest. false (default): z(0) = tau times the demonstrated
  /// start velocity (scaled per axis like the shape in kPaper). A GMR reference starts at a segmentation
  /// boundary with non-zero speed; starting at rest there makes the DMP catch up with a transient whose
  /// jerk counts in paper eq. 14.
  bool start_at_rest = false;
};

/// One 3-axis discrete DMP: one weight vector per Cartesian axis over shared basis functions.
struct DmpModel {
  /// As learned: params.basis_count stays 0 if the count was chosen from the data, and goal_shift is
  /// kMinimumJerk where a demonstrated shift was asked for but is undefined (see DmpGoalShift).
  DmpParams params;
  double tau = 0.0;         ///< demonstrated duration, s
  Eigen::VectorXd centers;  ///< c_i in phase x, in (0, 1]
  Eigen::VectorXd widths;   ///< sigma_i in phase x, > 0
  Eigen::Matrix<double, Eigen::Dynamic, 3> weights;          ///< w_i per axis
  Eigen::Vector3d y0 = Eigen::Vector3d::Zero();              ///< demonstrated start, m
  Eigen::Vector3d goal = Eigen::Vector3d::Zero();            ///< demonstrated goal G, m
  Eigen::Vector3d start_velocity = Eigen::Vector3d::Zero();  ///< demonstrated dy/dt at t = 0, m/s
  Eigen::Index samples = 0;                                  ///< steps of the demonstration
  /// kShapePreserving with goal_shift kDemonstrated or kDemonstratedSpeed only, empty otherwise: the
  /// Bernstein coefficients b_0..b_N of the progress sigma(u) = sum_k b_k C(N, k) u^k (1 - u)^(N - k),
  /// N = size - 1 in [1, kMaxDmpProgressDegree], b_0 = 0, b_N = 1, b_k non-decreasing (sigma monotone from
  /// 0 to 1), and b_1 = 0 with start_at_rest.
  Eigen::VectorXd progress_coefficients;

  int basis_count() const { return static_cast<int>(centers.size()); }
  /// Throws LearningError naming the problem (parameters, sizes, finiteness, tau > 0, centre range,
  /// progress coefficients...).
  void CheckInvariants() const;
};

/// Throws LearningError naming the offending parameter unless `params` is usable.
void ValidateDmpParams(const DmpParams& params);

/// Learns the weights of paper eq. 10 (see DmpRegression; s_n = x_n, x_n (G - y0) in kPaper) from the
/// forcing term f_n the demonstration needs, paper eq. 9 solved for f at every sample (after fitting the
/// progress polynomial of a demonstrated goal shift, which enters f through p). Velocities and
/// accelerations are fourth-order finite differences of the samples on their (possibly non-uniform) time
/// grid: five-point stencils, centred inside, one-sided near the ends (six points for the acceleration
/// there). The demonstrated start velocity is stored for the rollout's z(0).
/// Preconditions: t strictly increasing (t(0) may be != 0), t.size() == y.rows() >= kMinDmpSamples, all
/// values finite; otherwise throws LearningError naming the value.
DmpModel LearnDmp(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& y,
                  const DmpParams& params = {});

/// Rollout from `start` to `goal` sampled every dt seconds from 0 to duration inclusive (the last sample is
/// at `duration` even when it is not a multiple of dt). duration <= 0 means model.tau; any other duration
/// is temporal scaling (tau = duration). Throws LearningError if dt <= 0, a value is not finite, more
/// than 10^7 samples would be produced, or the model is invalid.
Trajectory Rollout(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal, double dt,
                   double duration = 0.0);

/// Rollout at fixed instants, prepared once for any number of starts and goals (GenerateTask rolls each phase out
/// once per operation). The transformation system is linear, so a rollout is the free response to its start plus
/// the responses to the parts of the forcing that depend on the model only (the basis mixture of paper eq. 10-11,
/// and the goal shift), each scaled by a coefficient of the start and goal. The constructor integrates those
/// responses at the instants (what Rollout costs); each Rollout() afterwards costs a few flops and one exp per
/// sample, and equals learning::Rollout (which makes the same decomposition) to rounding.
class PreparedRollout {
 public:
  /// The instants of learning::Rollout(model, start, goal, dt, duration). Throws LearningError as it does.
  PreparedRollout(const DmpModel& model, double dt, double duration = 0.0);

  /// learning::Rollout(model, start, goal, dt, duration) with the constructor's model, dt and duration. Throws
  /// LearningError if start or goal is not finite.
  Trajectory Rollout(const Eigen::Vector3d& start, const Eigen::Vector3d& goal) const;

  /// The positions of Rollout(start, goal) at instants first..size()-1, written into `out` (which must have
  /// size() - first rows), without allocating. Throws LearningError if start or goal is not finite, or the sizes
  /// do not fit.
  void RolloutInto(const Eigen::Vector3d& start, const Eigen::Vector3d& goal, Eigen::Index first,
                   Eigen::Ref<Positions> out) const;

  /// The instants, s.
  const Eigen::VectorXd& t() const { return t_; }
  /// The model it was prepared for (a copy).
  const DmpModel& model() const { return model_; }
  /// The dt and duration it was prepared with (duration as given: <= 0 means the model's tau).
  double dt() const { return dt_; }
  double duration() const { return duration_; }

 private:
  double dt_;
  double duration_;
  DmpModel model_;
  Eigen::VectorXd t_;
  Eigen::VectorXd u_;      // t / tau
  Eigen::VectorXd decay_;  // exp(-alpha_z u / 2): the free response's
  Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor> response_;  // R_g x, y, z and R_p at each instant
};

/// The rollout sampled at `steps` equally spaced instants over [0, duration] (duration <= 0 means
/// model.tau) into `out`. Temporal scaling only rescales the clock (z = tau dy/dt keeps its value), so the
/// positions at the k-th instant do not depend on the duration. Allocation-free when out already has
/// `steps` rows (it is resized otherwise). Throws LearningError if steps < 2, out is null, a value is not
/// finite or the model is invalid.
void RolloutInto(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                 Eigen::Index steps, double duration, Positions* out);

/// The rollout at arbitrary instants `t` (seconds from the start, strictly increasing, t(0) = 0; instants
/// after the duration continue the integration, the attractor converging to the goal) with tau = duration
/// (<= 0: model.tau). Used to compare with a demonstration on its own time grid.
Positions RolloutAt(const DmpModel& model, const Eigen::Vector3d& start, const Eigen::Vector3d& goal,
                    const Eigen::Ref<const Eigen::VectorXd>& t, double duration = 0.0);

struct ReproductionError {
  double max_abs_m = 0.0;          ///< max over samples and axes of |rollout - demonstration|
  double rms_m = 0.0;              ///< root mean square over samples of the Euclidean error
  double fraction_of_range = 0.0;  ///< max_abs_m / (max over axes of max - min of the demonstration)
};

/// Error of the rollout from the demonstration's own start y.row(0) to its own goal y.row(last), over its
/// duration and at its times, against the demonstration. A motionless demonstration (range 0) gives
/// fraction_of_range 0 when reproduced exactly, +inf otherwise. Same preconditions as LearnDmp.
ReproductionError MeasureReproduction(const DmpModel& model, const Eigen::Ref<const Eigen::VectorXd>& t,
                                      const Eigen::Ref<const Positions>& y);

}  // namespace skill::learning
