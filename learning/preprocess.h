// Preprocessing of demonstrations, paper section 2.1: moving-average filter and cubic-spline resampling.
#pragma once

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// A cubic spline through (knots(i), values.row(i)) for every column of `values`, with not-a-knot end
/// conditions (as MATLAB's `spline`), so that it reproduces any cubic polynomial exactly. Two knots give
/// the straight line, three the parabola through them. Outside the knots the end pieces extrapolate.
class CubicSpline {
 public:
  /// Requires at least 2 strictly increasing, finite knots and one row of finite values per knot.
  CubicSpline(const Eigen::Ref<const Eigen::VectorXd>& knots, const Eigen::Ref<const Eigen::MatrixXd>& values);

  /// Values at `query` (any order; sorted queries are fastest), one row per query.
  Eigen::MatrixXd Evaluate(const Eigen::Ref<const Eigen::VectorXd>& query) const;
  /// Same, into `out` (resized only when its shape differs).
  void EvaluateInto(const Eigen::Ref<const Eigen::VectorXd>& query, Eigen::MatrixXd* out) const;

  Eigen::Index columns() const { return values_.cols(); }

 private:
  Eigen::VectorXd knots_;
  Eigen::MatrixXd values_;
  Eigen::MatrixXd second_;  // second derivatives at the knots, one row per knot
};

/// `steps` instants equally spaced over [first, last] (both included).
Eigen::VectorXd UniformTimeline(double first, double last, Eigen::Index steps);

/// Centred moving average of every column over `window` samples (paper 2.1: n = 4 on positions; 2.2: n = 5,
/// then n = 2 on velocities). Alignment: the paper does not say; a trailing window would delay every
/// segmentation point by (n - 1) / 2 samples, so the window is centred. An even window is centred by
/// giving its two end taps half weight over n + 1 samples (the mean of the two n-windows around the sample),
/// so no filter shifts the signal in time. Near the ends, `edges` says what the window does.
enum class FilterEdges {
  kShrink,    ///< shrinks symmetrically: the first and last samples are kept (positions: start and goal)
  kTruncate,  ///< keeps the samples it still covers: the ends are smoothed too (velocities: no noisy spike)
};
Eigen::MatrixXd MovingAverage(const Eigen::Ref<const Eigen::MatrixXd>& values, int window,
                              FilterEdges edges = FilterEdges::kShrink);

/// Replaces single-sample outliers (tracking glitches) by the mean of their two neighbours, then pairs of
/// consecutive outliers (during a pause) by the straight line between the samples around them. A sample is a
/// glitch when it lies more than `threshold_m` from the midpoint of its neighbours and further from it than
/// either neighbour from theirs (a smooth hand movement at 15 Hz stays within a few millimetres of that
/// midpoint; a glitch sits alone far off it). The end samples are tested against the straight-line
/// extrapolation of the next two. Beyond the paper: markerless trackers jump by several centimetres for a
/// frame, which a moving average would smear into a false movement.
Positions RemoveGlitches(const Eigen::Ref<const Positions>& x, double threshold_m = 0.025);

/// Beyond the paper: a step between consecutive samples faster than `max_speed_mps` is a tracking jump (the
/// tracker lost the hand and found it again somewhere else, or recordings were joined), not a movement: every
/// later sample is shifted back by the step, so that a speed computed from the result sees no spike. Returns
/// the positions unchanged when there is no such step.
Positions StitchJumps(const Eigen::Ref<const Eigen::VectorXd>& t, const Eigen::Ref<const Positions>& x,
                      double max_speed_mps);

struct PreprocessParams {
  int moving_average_window = 4;  ///< paper 2.1: n = 4
  Eigen::Index steps = 100;       ///< paper 2.1: M = 100 normalised time steps
  bool remove_glitches = true;    ///< beyond the paper, see RemoveGlitches
};

/// Paper 2.1: (glitch removal), moving average, cubic-spline resampling to `steps` instants uniformly
/// spanning the recording's time.
Trajectory Preprocess(const Trajectory& trajectory, const PreprocessParams& params = {});

/// The trajectory resampled by cubic spline at `steps` instants uniformly spanning [t.front(), t.back()].
Trajectory Resample(const Trajectory& trajectory, Eigen::Index steps);

}  // namespace skill::learning
