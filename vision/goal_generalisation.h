// Generalising learned goal configurations to a new image: the generalisation half of the improved VSL
// algorithm (paper 2.5, Algorithm 2: FindBestMatch, FindPickPoint, FindPlacePoint, Transform). Scene features
// are computed once per image, inside the region the robot can reach, and every stored observation is matched
// against them; each goal centre is mapped through its homography and back-projected into the base frame.
#pragma once

#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "vision/camera.h"
#include "vision/colour_matching.h"
#include "vision/goal_matching.h"
#include "vision/vsl.h"

namespace skill::learning {

struct GeneralisationParams {
  /// Scene features at full resolution (FeatureParams' default): the pegs' tops are ~55 px across, and at half
  /// size too few of their features survive (6-17 matches measured, against min_inliers 8); the workspace
  /// region keeps that affordable.
  FeatureParams features;
  MatchParams match;
  /// Only the part of the image that shows what the robot can reach is searched: the table disc of this
  /// radius around the base origin (the Z-Arm 2140 reaches 0.40 m) in front of x = workspace_min_x_m (J1 turns
  /// +-90 deg), from the table up to the highest surface seen, grown by workspace_margin_px. A goal outside
  /// cannot be reached anyway; searching a third of a 1080p frame keeps SIFT at full resolution affordable.
  /// workspace_radius_m <= 0 searches the whole image.
  double workspace_radius_m = 0.42;
  double workspace_min_x_m = -0.10;
  int workspace_margin_px = 24;
  /// The appearance check of a feature match (beyond the paper): the new image warped back into the
  /// observation's frame by the homography must agree with the observation where its mask is set, by a zero-mean
  /// normalised cross-correlation of at least this (1 = identical up to brightness and contrast). It catches a
  /// homography fitted to a few coincidental matches on another object (a distractor). 0 disables it.
  double min_pick_ncc = 0.5;
  double min_place_ncc = 0.3;
  /// For picks: the correlation is the worst of the whole mask's and of each textured quadrant's (cut at the
  /// goal centre), so that a distractor sharing one side's print with the object fails on the others (a whole-
  /// mask correlation of 0.56 was measured for one sharing 35% of it). The place's mask holds table as well as
  /// base, which does not move with it, so places keep the whole-mask correlation.
  bool pick_ncc_by_quadrant = true;
  /// Plain objects (beyond the paper): when an object's pre-pick observation has too little texture for its
  /// feature match to succeed and its colour is plain (see ColourParams), it is found by colour and silhouette.
  bool colour_fallback = true;
  ColourParams colour;
};

/// One goal (a pick or a place) found, or not, in the new image.
struct GoalResult {
  bool found = false;
  std::string rejection;         ///< why not found
  cv::Point2d pixel;             ///< the goal's pixel in the new image
  Eigen::Vector3d point = Eigen::Vector3d::Zero();  ///< base frame, offset added, m
  int matches = 0;
  int inliers = 0;
  /// How it was found: "features" (SIFT + MSAC homography), "features+ecc" (a weak feature match refined by
  /// aligning the object's appearance) or "colour" (a plain object's colour and silhouette).
  std::string method = "features";
  /// The appearance check's correlation (GeneralisationParams::min_pick_ncc); NaN when not computed.
  double appearance_ncc = std::numeric_limits<double>::quiet_NaN();
  double quality = 0.0;
  double inlier_rms_px = 0.0;
  double rotation_rad = 0.0;     ///< turn against the demonstration about base z (beyond the paper)
  /// For pictures (DrawGeneralisation): the observation patch's outline mapped into the image and the inliers'
  /// image positions, when a homography was estimated (also for some rejections).
  std::vector<cv::Point2f> outline;
  std::vector<cv::Point2f> inlier_points;
};

struct OperationGoals {
  int operation = 0;
  GoalResult pick;
  GoalResult place;
  /// The R-axis turn while carrying: the demonstration's transport rotation plus the place's turn minus the
  /// pick's, wrapped to (-pi, pi].
  double gripper_rotation_rad = 0.0;
  /// The object's yaw in the new scene, base frame, folded into [-pi/4, pi/4): at its pick (the demonstration's
  /// yaw plus the pick's turn) and the yaw it must have seated (the demonstration's seated yaw plus the place's
  /// turn). NaN when the task does not know the demonstration's yaw or the goal was not found.
  double pick_yaw_rad = std::numeric_limits<double>::quiet_NaN();
  double place_yaw_rad = std::numeric_limits<double>::quiet_NaN();
};

/// The rectangle of `calibration`'s image that shows the part of the table disc of `radius_m` around the base
/// origin with x >= min_x_m, at the table and up to `height_m` above it, grown by `margin_px` and clipped to
/// the image; the whole image if radius_m <= 0.
cv::Rect WorkspaceRegion(const CameraCalibration& calibration, double radius_m, double min_x_m, double height_m,
                         int margin_px);

/// A task ready to be generalised: its observations' features are computed once, at construction.
class GoalGeneraliser {
 public:
  /// Throws LearningError if the task or the parameters are invalid.
  explicit GoalGeneraliser(TaskModel task, GeneralisationParams params = {});

  /// The goals of every operation in task order in `image` (8-bit BGR of the calibration's size). A goal that
  /// cannot be found reliably is returned with found = false and its reason; throws LearningError only on
  /// invalid arguments (an empty image, a size that is not the calibration's).
  std::vector<OperationGoals> Generalise(const cv::Mat& image, const CameraCalibration& calibration) const;

  const TaskModel& task() const { return task_; }

  /// The heap bytes this generaliser holds, estimated (what a cache charges for it): the observation patches and
  /// masks, their SIFT keypoints and descriptors, and the pick templates; what else it holds is a few hundred bytes.
  std::size_t MemoryBytes() const;

 private:
  TaskModel task_;
  GeneralisationParams params_;
  std::vector<ObservationFeatures> pick_features_;
  std::vector<ObservationFeatures> place_features_;
  std::vector<std::optional<ColourModel>> colour_models_;  // per operation: its object's, if plain
  std::vector<cv::Mat> pick_templates_;  // per operation: the object's inscribed square (CV_32F), if textured
};

}  // namespace skill::learning
