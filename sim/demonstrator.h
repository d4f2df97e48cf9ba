// The simulated human demonstrator: pick-and-place hand-centroid trajectories as a markerless tracker (Kinect
// FORTH in the paper, section 2.1) would report them, with the physical truth of every phase boundary.
//
// One operation is the paper's three phases (paper section 2.2, Figure 3): approach-pick (initial point -> pick
// point), arrive-place (pick -> place, lifted over the table) and withdraw (place -> final point), separated by
// pauses at grasp and release. Every reach is a minimum-jerk profile, so the hand comes to rest with zero velocity
// and acceleration at the instant the reach ends; that instant, not any sample, is the truth of the boundary.
// While at rest the hand quivers (a smooth sway of about a millimetre that starts and stops smoothly), and the
// tracker adds correlated noise and rare single-sample glitches on top of the clean motion.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "core/trajectory.h"

namespace skill::sim {

/// A quantity drawn uniformly from [min, max], once per reach, pause or demonstration. min == max makes it fixed.
struct UniformRange {
  double min = 0.0;
  double max = 0.0;
};

/// Every knob of the simulated demonstrator. Positions are in the robot base frame (metres) of a SCARA with
/// 400 mm reach; durations in seconds. The defaults give 4.7-9.6 s demonstrations (about 75-145 samples at 15 Hz).
struct DemonstratorParams {
  // --- Sampling ---
  /// Tracker frame rate, Hz (> 0). The paper's Kinect tracker delivers about 15 frames per second.
  double rate_hz = 15.0;
  /// Standard deviation of each sample instant about the uniform grid i / rate_hz, s (>= 0; default 0 = off).
  /// Clamped to +-0.25 / rate_hz so times stay strictly increasing; t(0) is always exactly 0.
  double timestamp_jitter_s = 0.0;

  // --- Nominal points of a demonstration, m (their xy within reach_m of the base) ---
  Eigen::Vector3d initial{0.25, -0.25, 0.15};      ///< where the hand starts, m
  Eigen::Vector3d pick{0.30, -0.14, 0.03};         ///< where the hand grasps the object, m
  Eigen::Vector3d place{0.28, 0.15, 0.05};         ///< where the hand releases it, m
  Eigen::Vector3d final_point{0.25, 0.25, 0.15};   ///< where the hand ends, m
  /// Per-demonstration displacement of each of the four points, standard deviation per horizontal axis, m (>= 0).
  double point_xy_std_m = 0.01;
  /// Per-demonstration displacement of each of the four points, standard deviation along z, m (>= 0).
  double point_z_std_m = 0.005;

  // --- Timing, s ---
  UniformRange approach_duration_s{1.2, 1.8};   ///< approach-pick reach (>= 0.1 s)
  UniformRange grasp_pause_s{0.4, 0.9};         ///< rest at the pick point (>= 0)
  UniformRange transport_duration_s{1.5, 2.2};  ///< arrive-place reach (>= 0.1 s)
  UniformRange release_pause_s{0.4, 0.9};       ///< rest at the place point (>= 0)
  UniformRange withdraw_duration_s{1.2, 1.8};   ///< withdraw reach (>= 0.1 s)
  double initial_rest_probability = 0.5;        ///< chance that the recording starts with the hand at rest, [0, 1]
  UniformRange initial_rest_s{0.3, 1.0};        ///< length of that rest (>= 0)
  double final_rest_probability = 0.5;          ///< chance that the recording ends with the hand at rest, [0, 1]
  UniformRange final_rest_s{0.3, 1.0};          ///< length of that rest (>= 0)

  // --- Path shape: each reach is minimum-jerk from point to point, plus a smooth vertical bump ---
  // The bump is lift * tau^p (1 - tau)^q, normalised to peak 1 at the apex fraction of the reach time tau, with
  // p, q >= 3 so that it too starts and ends with zero velocity and acceleration.
  UniformRange transport_lift_m{0.06, 0.10};       ///< bump height over the straight pick-place line, m (>= 0)
  UniformRange transport_apex_fraction{0.4, 0.6};  ///< when the bump peaks, fraction of the reach, [0.1, 0.9]
  /// Bump of the approach, m (>= 0): with an early apex the hand stays high and arrives at the pick from above.
  UniformRange approach_lift_m{0.0, 0.03};
  UniformRange approach_apex_fraction{0.25, 0.45};  ///< [0.1, 0.9]
  /// Bump of the withdraw, m (>= 0): with a late apex the hand first rises off the place point.
  UniformRange withdraw_lift_m{0.0, 0.03};
  UniformRange withdraw_apex_fraction{0.55, 0.75};  ///< [0.1, 0.9]

  // --- Hand quiver while at rest (part of the clean, physical motion) ---
  /// RMS of the quiver per axis, m (>= 0): a sum of three sinusoids per axis with random phases.
  double quiver_std_m = 0.001;
  /// Frequency of each sinusoid, Hz (>= 0): a slow sway; physiological tremor (8-12 Hz) is above the tracker's
  /// Nyquist frequency and averaged away by it.
  UniformRange quiver_frequency_hz{0.3, 1.5};
  /// Raised-cosine fade of the quiver at the ends of a rest, s (>= 0; at most half a pause), so that the hand is
  /// exactly at the rest point, with zero velocity, at the instants it arrives and leaves.
  double quiver_ramp_s = 0.25;

  // --- Tracker ---
  /// Stationary standard deviation of the tracker noise per axis, m (>= 0).
  double tracker_noise_std_m = 0.002;
  /// Lag-one correlation of the noise between consecutive samples (AR(1)), [0, 1).
  double tracker_noise_correlation = 0.3;
  /// Chance per sample of a glitch, [0, 1]: that one sample jumps off in a uniformly random direction.
  double glitch_probability = 0.01;
  UniformRange glitch_magnitude_m{0.03, 0.10};  ///< length of a glitch jump, m (>= 0)

  // --- Workspace and multi-operation recordings (SimulateRecording) ---
  double reach_m = 0.40;  ///< SCARA reach, m (> 0): nominal points and the drawing region must lie within it
  /// Radius from the base axis of the pick, place and retreat points of a recording, m (0 <= min, max <= reach_m).
  UniformRange workspace_radius_m{0.18, 0.36};
  /// Bearing about the base axis of those points, rad (within [-pi, pi]); 0 is the base x axis.
  UniformRange workspace_angle_rad{-0.9, 0.9};
  /// Least horizontal distance between the pick and the place point of one operation, m (>= 0).
  double min_pick_place_distance_m = 0.08;
  /// Height of the retreat point where an operation's withdraw ends when another operation follows, m.
  UniformRange retreat_height_m{0.12, 0.18};
  double between_rest_probability = 0.5;  ///< chance of a rest before each operation but the first, [0, 1]
  UniformRange between_rest_s{0.3, 1.0};  ///< length of that rest (>= 0)

  /// Throws learning::LearningError naming the first field out of its documented range.
  void Validate() const;
};

/// The physical truth of one pick-and-place operation.
struct DemoTruth {
  static constexpr int kApproachPickEnd = 0;   ///< the hand comes to rest at the pick point
  static constexpr int kArrivePlaceStart = 1;  ///< the hand leaves the pick point
  static constexpr int kArrivePlaceEnd = 2;    ///< the hand comes to rest at the place point
  static constexpr int kWithdrawStart = 3;     ///< the hand leaves the place point

  /// The phase boundaries, seconds on the recording's clock (t = 0 at the first sample), indexed by the k* above.
  std::array<double, 4> boundaries_s{};
  double motion_start_s = 0.0;  ///< the hand leaves the initial point (start of the approach), s
  double motion_end_s = 0.0;    ///< the hand comes to rest at the final point (end of the withdraw), s

  /// The true points of this operation, after the per-demonstration variability, m.
  Eigen::Vector3d initial = Eigen::Vector3d::Zero();
  Eigen::Vector3d pick = Eigen::Vector3d::Zero();
  Eigen::Vector3d place = Eigen::Vector3d::Zero();
  Eigen::Vector3d final_point = Eigen::Vector3d::Zero();

  /// The stretch of the recording the normalised timeline spans, s. For a single demonstration: its first and last
  /// sample times. In a recording: operation k spans from the end of operation k - 1's withdraw (0 for the first)
  /// to the end of its own withdraw (the last sample time for the last), so a rest between operations belongs to
  /// the operation that follows.
  double span_start_s = 0.0;
  double span_end_s = 0.0;

  /// `t_s` on the `steps`-step normalised timeline of the span: (t_s - span_start_s) / (span_end_s - span_start_s)
  /// * (steps - 1). Throws LearningError unless steps >= 2 and the span is not empty.
  double NormalisedTime(double t_s, int steps = 100) const;
  /// NormalisedTime(boundaries_s[i], steps), the boundary as the paper's 100-step timeline would place it.
  /// Throws LearningError unless 0 <= i < 4 and steps >= 2.
  double NormalisedBoundary(int i, int steps = 100) const;
};

/// One simulated demonstration.
struct SimulatedDemo {
  learning::Trajectory trajectory;     ///< what the tracker reports: clean motion + noise + glitches
  learning::Trajectory clean;          ///< the physical hand motion at the same instants (quiver included)
  std::vector<Eigen::Index> glitch_samples;  ///< rows of `trajectory` carrying a glitch, increasing
  DemoTruth truth;
};

/// A long recording of several operations, one after another.
struct SimulatedRecording {
  learning::Trajectory trajectory;
  learning::Trajectory clean;
  std::vector<Eigen::Index> glitch_samples;
  std::vector<DemoTruth> operations;  ///< in order; operation k + 1 starts where operation k ended
};

/// One demonstration about the nominal points of `params`, drawing from `rng`. The result depends only on `params`
/// and the state of `rng` (the draws use fixed algorithms, not the implementation-defined std distributions).
/// Throws LearningError if `params` is invalid.
SimulatedDemo SimulateDemonstration(const DemonstratorParams& params, std::mt19937_64& rng);

/// `count` (>= 0) demonstrations drawn in turn from one generator seeded with `seed`; demonstration i does not
/// depend on `count`. Throws LearningError if `params` is invalid or count < 0.
std::vector<SimulatedDemo> SimulateDemonstrations(int count, std::uint64_t seed, const DemonstratorParams& params = {});

/// A recording of `operations` (>= 1) pick-and-place operations, like a human assembling several parts. The hand
/// starts at params.initial and ends at params.final_point (both with variability); each operation's pick and place
/// points are drawn in the workspace region (at the nominal pick and place heights, with z variability), and each
/// operation but the last withdraws to a retreat point drawn in the region, where the next approach begins.
/// Throws LearningError if `params` is invalid, operations < 1, or the region cannot hold pick and place points
/// min_pick_place_distance_m apart.
SimulatedRecording SimulateRecording(int operations, std::uint64_t seed, const DemonstratorParams& params = {});

}  // namespace skill::sim
