// Heuristic movement segmentation, paper section 2.2, Algorithm 1, and the ZCV-like baseline of section 4.1.
#pragma once

#include <array>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::learning {

/// The three movement primitives of a pick-and-place operation (paper 2.2).
enum class Phase { kApproachPick = 0, kArrivePlace = 1, kWithdraw = 2 };
inline constexpr std::array<Phase, 3> kPhases = {Phase::kApproachPick, Phase::kArrivePlace, Phase::kWithdraw};
/// "approach-pick", "arrive-place", "withdraw".
const char* PhaseName(Phase phase);
/// Parses a phase name; throws LearningError naming the text and the valid names.
Phase ParsePhase(const std::string& name);

/// Every parameter of Algorithm 1, defaulting to the paper's values (section 3.2).
struct SegmentationParams {
  /// Paper: velocities by Euler differences at 15 Hz. Velocities here are divided by the recorded time
  /// steps, which equals the paper's differences for a recording sampled at rate_hz; since the squared
  /// speed is then normalised to [0, 1] a constant rate cancels. The readers of recordings without
  /// timestamps use this rate to make them.
  double rate_hz = 15.0;
  int first_window = 5;       ///< first moving average over the velocities, samples at window_rate_hz
  int second_window = 2;      ///< second moving average over the velocities, samples at window_rate_hz
  /// The paper's windows (n = 5, then n = 2, section 3.2) count samples of its 15 Hz tracker: 0.33 s and
  /// 0.13 s. Beyond the paper: a recording sampled at another rate (one over its median time step) gets
  /// windows of the same duration, round(window * rate / window_rate_hz) samples (at least 1), so that a
  /// 30 Hz tracker's speed is smoothed like a 15 Hz one's (counted in samples, 30 Hz data is smoothed half as
  /// long and its phase switches come out early; see SegmentationWindows). At 15 Hz the windows are the
  /// paper's exactly. 0 counts the windows in samples whatever the rate.
  double window_rate_hz = 15.0;
  Eigen::Index steps = 100;   ///< normalised time steps (cubic-spline resampling)
  double threshold = 0.1;     ///< theta, on the squared speed normalised to [0, 1]
  /// Beyond the paper: single-frame tracking glitches are removed from the positions before
  /// differencing (see RemoveGlitches), and an excursion above the threshold shorter than this many
  /// normalised steps is not a movement (a glitch the filter missed, or a twitch during a pause).
  bool remove_glitches = true;
  Eigen::Index min_motion_steps = 3;
  /// Beyond the paper: samples that repeat the one before exactly (a tracker that froze for a frame or a few) are
  /// replaced by the straight line in time between the samples measured around them (see FillFrozen in segment.cc).
  bool fill_frozen = true;
  /// Beyond the paper: a hand that lifts an object, carries it a short way and lowers it slows down at the
  /// top of the arc (its vertical speed passes through zero), and when the carry is slow against the
  /// recording's fastest reach that slow-down dips below theta like a pause. A stretch below theta counts as
  /// a pause only when its lowest squared speed falls below `max_pause_depth` times the lower peak of the two
  /// movements around it (at a real pause the hand rests, a few percent at most); a shallower dip is part of
  /// one movement. 0 turns it off (the paper: every dip below theta is a switch).
  double max_pause_depth = 0.25;
  /// Beyond the paper: ... nor when the hand moves on across it: its net speed from one end of the stretch to the
  /// other (from the positions, smoothed like the first window) above `max_pause_travel` times the slower
  /// neighbouring movement's peak speed. A hand at rest stays within millimetres; at the top of a carry's arc it
  /// slows only vertically. 0 turns it off, the default: on the real human-assembly recordings (tests/data) a
  /// tracked hand drifts across its pauses, and 0.15 left 99 of 280 operations segmented instead of 258; on the
  /// simulated recordings it gains 1.6 points (93.4% -> 95.0% at 30 Hz, recording-report --count 200).
  double max_pause_travel = 0.0;
  /// Beyond the paper: Algorithm 1 puts each boundary on a local speed minimum, but during a pause the
  /// speed is hand quiver and tracker noise, so where its minima fall is chance (a pause may hold one
  /// minimum, which then ends one phase and starts the next). With refinement each boundary moves to
  /// where the speed enters (or leaves) the rest band: below `rest_fraction` of the adjacent movement's
  /// peak squared speed, searched between the intersection and the far end of the pause. A rest before
  /// the approach or after the withdraw is trimmed the same way (the approach starts where the hand sets
  /// off, the withdraw ends where it comes to rest). Off reproduces the paper's Algorithm 1 exactly.
  bool refine_boundaries = true;
  double rest_fraction = 0.006;
  /// Beyond the paper, with refine_boundaries: the rest band's edge still lies inside the movement (the speed
  /// creeps to zero, and noise holds it above zero during the pause). Each internal boundary then moves to the
  /// instant its movement's minimum-jerk flank, fitted to the positions, comes to rest or sets off
  /// (learning/boundary_fit.h), by at most `max_fit_shift_s`; where the fit fails, the band's edge stands.
  bool fit_boundaries = true;
  double max_fit_shift_s = 0.4;
  /// Beyond the paper: when Algorithm 1 finds fewer than three phases because one movement is much faster
  /// than another (normalised to the fastest, a slow transport never reaches theta: an operation cut from a
  /// long recording holds half of the fast reach to the next part), Segment tries once more with the squared
  /// speed normalised to its local peak, the largest within `local_window_s` either side, but never by less
  /// than `local_floor` (of the global peak), so that noise during a rest is not a movement. 0 turns it off.
  double local_window_s = 1.0;
  double local_floor = 0.03;
  /// ... and never by less than this speed squared (m/s). A recording whose hand never moves faster than this
  /// is at rest: Segment does not cut its noise into phases.
  double min_motion_speed_mps = 0.05;
  /// Beyond the paper: steps faster than this are tracking jumps, stitched out before differencing (see
  /// StitchJumps; a hand moves at up to ~1.5 m/s). 0 turns it off.
  double max_speed_mps = 3.0;
};

/// A phase as an inclusive range of normalised steps and of seconds from the recording's first sample.
struct PhaseSpan {
  Phase phase;
  Eigen::Index start_index;
  Eigen::Index end_index;
  double start_s;
  double end_s;
};

/// The result of Algorithm 1 with its intermediate sets, enough to draw the paper's Figure 6.
struct Segmentation {
  Eigen::VectorXd speed;                   ///< normalised squared speed v on the `steps` timeline (line 6)
  Eigen::VectorXd timeline_s;              ///< seconds from the first sample of every normalised step
  std::vector<Eigen::Index> local_minima;  ///< FindLocalMins (line 8)
  std::vector<Eigen::Index> eliminated_minima;  ///< minima removed by ThresholdElimination (line 9)
  std::vector<Eigen::Index> minima;        ///< S_min after elimination
  std::vector<Eigen::Index> intersections; ///< FindIntersection, rounded (line 10), before line 11
  bool first_intersection_deleted = false; ///< lines 11-12
  std::vector<Eigen::Index> chosen;        ///< S_distmin-index (line 14)
  std::array<double, 4> refined{};         ///< the four internal boundaries after refinement (fractional)
  std::array<PhaseSpan, 3> phases{};       ///< lines 15-25
  bool ok = false;                         ///< false when the recording does not hold three phases
  std::string problem;                     ///< why not, when !ok
  bool locally_normalised = false;         ///< the speed was normalised to its local peak (local_window_s)
  bool boundaries_fitted = false;          ///< the internal boundaries come from the fitted flanks (fit_boundaries)
};

/// Algorithm 1 on one demonstration. Never throws on a recording that cannot be segmented: `ok` is false
/// and `problem` says why. Throws LearningError on invalid input (see ValidateTrajectory).
Segmentation Segment(const Trajectory& demonstration, const SegmentationParams& params = {});

/// Lines 7-25 of Algorithm 1 on a squared-speed profile already normalised to [0, 1] on its timeline of
/// `duration_s` seconds (Segment computes it with NormalisedSquaredSpeed, and retries with a locally normalised
/// one). `positions` (optional, one row a step of the same timeline) serve max_pause_travel.
Segmentation SegmentSpeed(const Eigen::VectorXd& speed, double duration_s, const SegmentationParams& params = {},
                          const Positions* positions = nullptr);

/// Throws LearningError naming `what` and the problem unless `Segment` succeeded.
Segmentation SegmentOrThrow(const Trajectory& demonstration, const SegmentationParams& params = {},
                            const char* what = "demonstration");

/// The ZCV-like baseline of section 4.1: the normalised speed binarised at theta; rising edges (v(i) = 0,
/// v(i+1) = 1) and falling edges (v(i) = 1, v(i+1) = 0); the timesteps between a falling and the next
/// rising edge delimit the phases: approach-pick ends at the first falling edge, arrive-place spans the
/// first rising edge after it to the next falling edge, withdraw starts at the next rising edge.
struct ZcvSegmentation {
  Eigen::VectorXd speed;
  std::vector<Eigen::Index> rising_edges;
  std::vector<Eigen::Index> falling_edges;
  std::array<PhaseSpan, 3> phases{};
  bool ok = false;
  std::string problem;
};
ZcvSegmentation SegmentZcv(const Trajectory& demonstration, const SegmentationParams& params = {});

/// The two moving-average windows, in samples, that `NormalisedSquaredSpeed` applies to `demonstration`
/// (see SegmentationParams::window_rate_hz).
std::pair<int, int> SegmentationWindows(const Trajectory& demonstration, const SegmentationParams& params);

/// Lines 1-6 of Algorithm 1: velocities by differences, moving averages, spline to `steps`, squared-speed
/// sum normalised to [0, 1]. Exposed for the baseline, the operation splitter and tests.
Eigen::VectorXd NormalisedSquaredSpeed(const Trajectory& demonstration, const SegmentationParams& params,
                                       double* peak_squared_speed = nullptr);

/// Rows `span.start_index`..`span.end_index` of a recording preprocessed to the same normalised timeline
/// (paper 2.2: the segmentation points index the whole trajectory). Throws if the span does not fit.
Trajectory ExtractPhase(const Trajectory& preprocessed, const PhaseSpan& span);

}  // namespace skill::learning
