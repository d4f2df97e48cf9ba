// Learning goal configurations from one demonstration under the top camera: the demonstration half of the
// improved VSL algorithm (paper 2.5, Algorithm 2: RecordPrePickObs, RecordPegInHoleObs). Adjacent keyframes are
// subtracted, thresholded and cleaned by erosion and dilation to one connected change region; its centre is
// the pick (object lifted away) or the place (object seated) pixel, and observation patches are cut around it.
#pragma once

#include <array>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/angles.h"
#include "vision/camera.h"

namespace skill::learning {

/// Goal-learning parameters. Frame sizes are the paper's; the rest are set for a Kinect-like camera about 1 m
/// over the table (paper 2.5: "set experimentally").
struct GoalLearningParams {
  int pick_frame_px = 120;   ///< F_pick: side of the pre-pick observation (paper: 120 x 120)
  int place_frame_px = 300;  ///< F_peg: side of the peg-in-hole observation (paper: 300 x 300)
  Eigen::Vector3d initial_point{0.25, -0.25, 0.15};  ///< P_initial, the same for every operation, base frame, m
  Eigen::Vector3d final_point{0.25, 0.25, 0.15};     ///< P_final
  /// D_pick, added to the seen top face's centre: zero, because the cell's tool point is the gripper's palm,
  /// which meets the object's top face when the fingers (22 mm long) hold it.
  Eigen::Vector3d pick_offset{0.0, 0.0, 0.0};
  Eigen::Vector3d peg_offset{0.0, 0.0, 0.0};         ///< D_peg: likewise, at the seated top face
  /// Heights above the table of the surfaces seen at the pick (the standing object's top) and at the place (the
  /// seated object's top). Pixels are back-projected onto these planes rather than the table, so that parallax
  /// (3% of the distance from the principal point per 3 cm of height at 1 m) does not bias the 3D point.
  double pick_surface_m = 0.050;
  double place_surface_m = 0.055;
  /// Height above the table of the surface the peg-in-hole observation's features lie on (the base's top). The
  /// homography found for that observation maps this plane, not the seated top's: the place is carried over
  /// through it, so that moving the base does not shift the place by parallax.
  double base_surface_m = 0.030;
  /// How far straight above every pick and place the gripper aligns before a vertical move onto it, m (beyond
  /// the paper; learning::TaskPoints::approach_clearance_m). 0.06 lets a carried 50 mm peg pass over the pegs
  /// standing and seated, and the 22 mm fingers over the neighbours of the peg they reach for.
  double approach_clearance_m = 0.06;
  /// Beyond the paper when true: operation i + 1 starts at P_final, where operation i ended. false (the
  /// default): paper Algorithm 2 line 12, every operation from P_initial, with a transfer move P_final ->
  /// P_initial between operations (learning::TaskPoints::chain_operations).
  bool chain_operations = false;
  /// Grey levels of |after - before| (after photometric matching) that change; 0 (the default): automatic, for
  /// each pair of images from its own difference distribution (AutomaticChangeThreshold), so one default suits
  /// cameras of different noise and contrast. A fixed threshold must suit the camera: on the photographic scenes
  /// 30 loses the parts of a photographed top close to the table's colour (a pick centre 2.4 px off at 30,
  /// 0.3 px at 22), and 12.5 takes in its blurred edge.
  double change_threshold = 0.0;
  int min_change_area_px = 150;    ///< change regions smaller than this are noise
  int close_radius_px = 4;         ///< dilation then erosion that joins the parts of one object's change
  int mask_margin_px = 6;          ///< the feature masks' margin around change regions

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// One connected change between two keyframes.
struct ChangeRegion {
  cv::Point2d centre;          ///< the region's centre, sub-pixel (see FindChanges)
  cv::Point2d naive_centroid;  ///< the centroid of the thresholded pixels, for comparison: biased where the
                               ///< object has parts of low contrast against what it covered
  double area_px = 0.0;        ///< area of the filled region
  cv::Rect bounds;             ///< bounding box of the filled region
  cv::Mat mask;                ///< CV_8U, frame-sized, 255 inside the filled region
  /// Image direction of the fitted rectangle's sides (atan2 of image y over image x), folded into
  /// [-pi/4, pi/4); NaN when the region is not rectangular.
  double orientation_rad = std::numeric_limits<double>::quiet_NaN();
  /// The outline points the four side lines were fitted to (empty when the region is not rectangular).
  std::array<std::vector<cv::Point2f>, 4> sides;
};

/// The automatic change threshold (GoalLearningParams::change_threshold = 0), grey levels, from the difference
/// |after * gain - before| of a pair of images (as FindChanges computes it: blurred, the largest over the
/// channels): kAutoThresholdNoiseFactor times its 99th percentile, clamped to [kAutoThresholdMin,
/// kAutoThresholdMax]. An object covers well under 1% of a frame, so the 99th percentile is the unchanged
/// pixels' noise tail (sensor noise, compression, a residual lighting change); 4 times it (about 10 sigma of
/// Gaussian noise) leaves no noise blob. Measured on both simulated styles' keyframes: a tail of 3-8 grey levels.
/// The floor is set by what the threshold must not take in: at 12.5 a photographed object's change region grew
/// into its blurred edge and table, and its pick observation kept too few features (photo seed 2, experiment 6:
/// 5 matches of the orange slice, against 8 needed; 48 of 48 at 22), while at 30 part of a photographed top
/// close to the table's colour was lost (a pick centre 2.4 px off, seed 1). The rendered style's centres are
/// within 0.5 px anywhere from 12 to 30; the ceiling is the old fixed default.
constexpr double kAutoThresholdNoiseFactor = 4.0;
constexpr double kAutoThresholdMin = 22.0;
constexpr double kAutoThresholdMax = 30.0;

/// The threshold FindChanges uses for this pair: params.change_threshold, or the automatic one when it is 0.
/// Throws LearningError like FindChanges.
double ChangeThresholdFor(const cv::Mat& before, const cv::Mat& after, const GoalLearningParams& params);

/// Every significant change between `before` and `after` (8-bit BGR or grey, the same size), largest first.
/// The after image is first matched to the before image photometrically (a robust per-channel gain), so a
/// lighting drift is not a change. The thresholded difference is opened (noise), closed (joins an object's
/// parts) and split into connected regions of at least min_change_area_px; each region is filled to its convex
/// hull. Its centre is the centre of the rectangle fitted to the hull's sides (line fits, sub-pixel) when the
/// region is rectangular (the hull fills >= 85% of its minimum-area rectangle), otherwise the hull's centroid:
/// a low-contrast corner that the threshold misses then does not pull the centre. Throws LearningError on
/// empty, mismatched or non-8-bit images.
std::vector<ChangeRegion> FindChanges(const cv::Mat& before, const cv::Mat& after, const GoalLearningParams& params);

/// An observation frame cut from a keyframe, with its feature mask and the goal centre in patch coordinates.
struct ObservationPatch {
  cv::Mat image;        ///< BGR, at most frame x frame pixels (smaller where the keyframe's edge cuts it)
  cv::Mat mask;         ///< CV_8U, 255 where features may be used
  cv::Point2d centre;   ///< goal centre, patch coordinates
  cv::Point origin;     ///< the patch's top-left corner in the keyframe
  int keyframe = 0;     ///< index of the keyframe it was cut from
};

/// The goal configuration of one operation as learned from the demonstration.
struct LearnedOperation {
  int operation = 0;                 ///< 1-based, task order
  ObservationPatch pre_pick;         ///< O_pick(i): from k(2i-2), around the pick centre; mask: the object only
  ObservationPatch peg_in_hole;      ///< O_peg(i): from k(2i), around the place centre; mask: everything that
                                     ///< did not change during the demonstration (the base, not the pegs)
  cv::Point2d pick_px;               ///< centre of the change k(2i-2) -> k(2i-1)
  cv::Point2d place_px;              ///< centre of the change k(2i-1) -> k(2i)
  double pick_area_px = 0.0;
  double place_area_px = 0.0;
  double transport_rotation_rad = 0.0;  ///< the object's turn between pick and place, base frame (beyond the paper)
  /// The object's yaw about base z, folded into [-pi/4, pi/4) (a square looks the same every quarter turn),
  /// where it stood before the pick and where it was seated (its faces' directions, from the change regions'
  /// sides, back-projected onto the surfaces seen). What the gripper must align with. NaN if the region was
  /// not rectangular (beyond the paper).
  double pick_yaw_rad = std::numeric_limits<double>::quiet_NaN();
  double place_yaw_rad = std::numeric_limits<double>::quiet_NaN();
};

/// `angle` wrapped to (-pi, pi], and folded into [-pi/4, pi/4) by whole quarter turns (core/angles.h).
using core::WrapAngle;
using core::FoldQuarterTurn;

/// The base-frame yaw (about +z, folded into [-pi/4, pi/4)) of a rectangular region's sides: each side's
/// outline points are undistorted and back-projected onto the plane z = surface_m, a line is fitted to them
/// there, and the four directions are averaged modulo a quarter turn (weighted by their point counts). NaN if
/// `region` has no sides. Metric fits, because lens distortion bends the image's side lines.
double RegionBaseYaw(const CameraCalibration& calibration, const ChangeRegion& region, double surface_m);

/// A learned task: goal configurations of every operation in task order, with the parameters.
struct TaskModel {
  std::vector<LearnedOperation> operations;
  GoalLearningParams params;
  cv::Size image_size;

  /// Throws LearningError naming the field unless the model is usable: at least one operation, numbered 1..n,
  /// non-empty 8-bit BGR patches within the frame sizes, masks of their patch's size, centres inside patches.
  void CheckInvariants() const;
};

/// Learns the goal configurations from 2 * eta + 1 keyframes of one demonstration (k0 the initial scene, then
/// per operation i k(2i-1) after object i was lifted away and k(2i) after it was seated). `names` label the
/// keyframes in error messages (e.g. file names; empty means "k0", "k1", ...). The calibration turns the
/// object's in-image turn between pick and place into a base-frame rotation. Throws LearningError naming the
/// keyframes at fault: a count that is not 2 * eta + 1 >= 3, sizes that differ or differ from the
/// calibration's, a pair with no change or with several.
TaskModel LearnGoals(const std::vector<cv::Mat>& keyframes, const std::vector<std::string>& names,
                     const CameraCalibration& calibration, const GoalLearningParams& params = {});

/// The rotation about the base z axis, radians, that the image-space map `homography` (demonstration frame ->
/// new frame, local around `demo_px`) turns a small table-plane direction through, seen by `calibration` at
/// `surface_m` above the table. Beyond the paper: it drives the SCARA R axis.
double BaseFrameRotation(const cv::Matx33d& homography, const cv::Point2d& demo_px,
                         const CameraCalibration& calibration, double surface_m);

}  // namespace skill::learning
