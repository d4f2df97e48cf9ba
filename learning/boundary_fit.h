// Beyond the paper: where a reach comes to rest, or sets off, estimated from the positions (issue 15).
//
// Algorithm 1 finds each phase switch on the smoothed speed, and the refinement of SegmentationParams puts it
// where that speed enters the rest band. But a hand that comes to rest slows down smoothly: the speed creeps to
// zero, tracker noise holds it above zero during the pause, and the moving averages spread it, so the band's edge
// lies some way inside the movement (early for an arrival, late for a departure), by an amount that depends on the
// reach's length and duration. The positions say more: a human reach follows the minimum-jerk profile closely
// (Flash and Hogan 1985; the paper's DMPs are fitted to such movements), so the distance still to go falls as
// x(sigma) = 10 sigma^3 - 15 sigma^4 + 6 sigma^5 of the time to go sigma = (t_rest - t) / T. Fitting that
// profile to the flank between the movement's fastest point and the rest (a few dozen samples, each with a
// millimetre or two of noise against a reach of centimetres) gives the instant the speed reaches zero to a few
// hundredths of a second, with no threshold in it.
#pragma once

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// The fitted flank of one reach: its boundary instant and how well the profile fitted.
struct FlankFit {
  bool ok = false;            ///< converged to a plausible flank (see FitFlank)
  double boundary_s = 0.0;    ///< where the hand comes to rest (arrival) or sets off (departure), recording clock
  double duration_s = 0.0;    ///< T, the whole reach's duration in the profile
  double amplitude_m = 0.0;   ///< the reach's length along the flank's direction, m
  double rms_m = 0.0;         ///< residual of the fit, m
};

/// Fits the minimum-jerk profile to the samples of `x` (times `t`, cleaned of glitches) between `from_s` and
/// `to_s`: a movement and the rest it arrives at (arrival: `rest_end_s` > the guess) or sets off from (departure:
/// `rest_end_s` < the guess), the window reaching from the rest's far end `rest_end_s` to the other end of the
/// movement (where the flank may start from another rest: the profile is 1 before the reach began). The rest
/// position is the mean of the samples between `guess_s` (the speed-based boundary) and `rest_end_s`; the positions
/// are projected on the direction from it to the sample of the window farthest from it, and the profile
/// E x(sigma) + c fitted by Levenberg-Marquardt over (boundary, T, E, c), started from `guess_s` and T =
/// `duration_guess_s`. `ok` is false, and the guess should stand, when the window holds too few samples, the fit
/// does not converge, or it ends outside the window or more than `max_shift_s` from the guess.
FlankFit FitFlank(const Eigen::VectorXd& t, const Positions& x, double from_s, double to_s, double guess_s,
                  double rest_end_s, double duration_guess_s, double max_shift_s);

}  // namespace skill::learning
