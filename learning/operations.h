// Beyond the paper: a long recording holding many pick-and-place operations (a human assembling several
// parts) split into single operations, each of which Algorithm 1 then segments into its three phases.
#pragma once

#include <string>
#include <vector>

#include "learning/segment.h"
#include "core/trajectory.h"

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
  /// Algorithm 1 on this operation's samples exactly as `Segment` gives it for the operation on its own (the
  /// samples first_sample..last_sample, e.g. a file `split --out` wrote): split and segment agree by
  /// construction. Its spans' seconds count from the operation's first sample (add start_s for the
  /// recording's clock). Check `ok`.
  Segmentation segmentation;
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

/// The samples first_sample..last_sample of `recording`, timestamps unchanged.
Trajectory OperationSamples(const Trajectory& recording, const Operation& operation);

/// "A recording is a recording": the operations of a recording of any number of them. When the splitter finds
/// two or more, those; otherwise the whole recording is one operation, segmented by Algorithm 1 as it stands
/// (so a single demonstration gives what `Segment` gives). Never throws on a recording that cannot be
/// segmented (see each operation's segmentation.ok); throws LearningError on invalid input.
struct RecordingOperations {
  std::vector<Operation> operations;  ///< at least one
  bool split = false;                 ///< true when the splitter found two or more operations
  OperationSplit details;             ///< the splitter's pauses and rests
};
RecordingOperations FindOperations(const Trajectory& recording, const OperationSplitParams& params = {});

/// The data's own gravity axis, estimated from the shape of its movements (beyond the paper): a hand lifts an
/// object off the table and sets it down, so between two pauses it bulges upwards, never down; along a
/// horizontal axis a reach runs from one pause to the other without a systematic bulge. `up` is the unit
/// mean bulge direction over the movements between pauses; `confidence` is the mean bulge length (m) over
/// its spread; `movements` how many were measured. With fewer than 2 movements `up` is zero.
struct GravityEstimate {
  Eigen::Vector3d up = Eigen::Vector3d::Zero();
  double bulge_m = 0.0;  ///< mean bulge along `up`, m
  int movements = 0;
};
GravityEstimate EstimateUp(const Trajectory& recording, const OperationSplitParams& params = {});

/// A warning (empty when none) when the up direction `given` (non-zero) and the data's estimated one
/// disagree by more than `max_angle_deg`, naming both and the axis the data suggests.
std::string CheckUp(const Trajectory& recording, const Eigen::Vector3d& given, const OperationSplitParams& params = {},
                    double max_angle_deg = 45.0);

/// The up direction to split a recording by. `given` non-zero: that, with CheckUp's warning when the data's
/// gravity axis disagrees. `given` zero, the caller does not know it (a camera of unknown pose): the data's own
/// estimate (EstimateUp, from at least 2 movements that lift at least 2 cm on average), with a warning naming
/// it; when the data cannot tell, zero (every pause counts as pick or place) with a warning saying so.
struct ResolvedUp {
  Eigen::Vector3d up = Eigen::Vector3d::Zero();
  bool estimated = false;
  std::string warning;
};
ResolvedUp ResolveUp(const Trajectory& recording, const Eigen::Vector3d& given, const OperationSplitParams& params = {});

}  // namespace skill::learning
