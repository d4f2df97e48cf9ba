// Beyond the paper: a long recording holding many pick-and-place operations (a human assembling several
// parts) split into single operations, each of which Algorithm 1 then segments into its three phases.
#pragma once

#include <vector>

#include "learning/segment.h"
#include "learning/trajectory.h"

namespace skill::learning {

struct OperationSplitParams {
  SegmentationParams segmentation;  ///< velocity filtering and threshold, and Algorithm 1 on each operation
  /// The hand rests at a pick or place point for at least this long; shorter slow-downs are part of a
  /// movement.
  double min_pause_s = 0.25;
  /// A movement between two pauses lasts at least this long; shorter excursions are tracking glitches.
  double min_motion_s = 0.2;
  /// The threshold applies to the squared speed normalised by its local peak (the largest within
  /// `peak_window_s` either side), since one operation's reaches may be much slower than another's; but
  /// never by less than `floor_fraction` of the recording's `peak_quantile` quantile, so that noise during
  /// a long rest does not become a movement, and no single glitch flattens the recording.
  double peak_window_s = 2.0;
  double peak_quantile = 0.98;
  double floor_fraction = 0.05;
  /// Pick and place pauses happen at the work surface; a pause higher up (a rest at a retreat point between
  /// operations) is no operation's. A pause counts as pick or place when its height along `up` lies within
  /// `contact_band_m` of the lowest pause's. A zero `up` vector turns the test off (every pause counts).
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  double contact_band_m = 0.05;
};

struct Operation {
  Eigen::Index first_sample;  ///< inclusive, in the recording
  Eigen::Index last_sample;   ///< inclusive
  double start_s;             ///< seconds from the recording's first sample
  double end_s;
  double pick_pause_s[2];     ///< the pause at the pick point: start, end (seconds from the recording start)
  double place_pause_s[2];
  Segmentation segmentation;  ///< Algorithm 1 on this operation's samples (check `ok`)
};

struct OperationSplit {
  Eigen::VectorXd speed;  ///< squared speed on the samples, locally normalised (see peak_window_s)
  std::vector<std::pair<Eigen::Index, Eigen::Index>> pauses;  ///< [first, last] sample of each pick or place pause
  std::vector<std::pair<Eigen::Index, Eigen::Index>> rests;   ///< pauses above the work surface, not paired
  std::vector<Operation> operations;
};

/// Finds the pauses of the hand at the work surface, pairs them as pick and place in order, and cuts the recording between
/// operations halfway along the movement from one operation's place point to the next one's pick point.
/// A recording with fewer than two pauses yields no operation. Throws LearningError on invalid input.
OperationSplit SplitOperations(const Trajectory& recording, const OperationSplitParams& params = {});

}  // namespace skill::learning
