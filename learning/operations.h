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
  /// The speed is normalised by this quantile of the recording's squared speed rather than its maximum,
  /// so that one tracking glitch cannot flatten a whole recording.
  double peak_quantile = 0.98;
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
  Eigen::VectorXd speed;  ///< squared speed on the samples, normalised (see peak_quantile)
  std::vector<std::pair<Eigen::Index, Eigen::Index>> pauses;  ///< [first, last] sample of each pause
  std::vector<Operation> operations;
};

/// Finds the pauses of the hand, pairs them as pick and place in order, and cuts the recording between
/// operations halfway along the movement from one operation's place point to the next one's pick point.
/// A recording with fewer than two pauses yields no operation. Throws LearningError on invalid input.
OperationSplit SplitOperations(const Trajectory& recording, const OperationSplitParams& params = {});

}  // namespace skill::learning
