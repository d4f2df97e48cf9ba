#include "learning/goal_generalisation.h"

#include <algorithm>
#include <cmath>

#include "learning/error.h"

namespace skill::learning {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Paper 2.5, FindPickPoint / FindPlacePoint and Transform. The homography maps the plane the observation's
// features lie on (feature_surface_m above the table); the goal itself is seen at goal_surface_m. The goal is
// therefore carried through the feature plane: its demonstration point dropped vertically onto that plane, mapped,
// and raised again. Mapping the goal's own pixel would shift it by the parallax between the two heights (about
// 2.7% of the displacement for the seated top 2.5 cm above the base's top, seen from 1 m).
GoalResult Resolve(const ObservationMatch& match, const ObservationPatch& patch, const cv::Point2d& demo_px,
                   const CameraCalibration& calibration, double feature_surface_m, double goal_surface_m,
                   const Eigen::Vector3d& offset) {
  GoalResult goal;
  goal.matches = match.matches;
  goal.inliers = match.inliers;
  goal.quality = match.quality;
  goal.inlier_rms_px = match.inlier_rms_px;
  goal.outline = match.outline;
  if (!match.found) {
    goal.rejection = match.rejection;
    return goal;
  }
  const cv::Point2d o(patch.origin);
  const cv::Matx33d demo_to_new = match.homography * cv::Matx33d(1, 0, -o.x, 0, 1, -o.y, 0, 0, 1);
  const double feature_z = calibration.table_z + feature_surface_m;
  const double goal_z = calibration.table_z + goal_surface_m;
  const Eigen::Vector3d demo_goal = PixelToTable(calibration, Eigen::Vector2d(demo_px.x, demo_px.y), goal_surface_m);
  const Eigen::Vector2d demo_feature = ProjectToPixel(calibration, {demo_goal.x(), demo_goal.y(), feature_z});
  const cv::Point2d new_feature = ApplyHomography(demo_to_new, {demo_feature.x(), demo_feature.y()});
  if (!(new_feature.x >= 0.0 && new_feature.y >= 0.0 && new_feature.x <= calibration.width - 1 &&
        new_feature.y <= calibration.height - 1)) {
    goal.rejection = "the goal maps outside the image, to (" + std::to_string(new_feature.x) + ", " +
                     std::to_string(new_feature.y) + ")";
    return goal;
  }
  const Eigen::Vector3d on_feature_plane =
      PixelToTable(calibration, Eigen::Vector2d(new_feature.x, new_feature.y), feature_surface_m);
  const Eigen::Vector3d seen(on_feature_plane.x(), on_feature_plane.y(), goal_z);
  const Eigen::Vector2d pixel = ProjectToPixel(calibration, seen);
  goal.pixel = cv::Point2d(pixel.x(), pixel.y());
  goal.point = seen + offset;
  goal.rotation_rad = BaseFrameRotation(demo_to_new, demo_px, calibration, feature_surface_m);
  goal.found = true;
  return goal;
}

}  // namespace

cv::Rect WorkspaceRegion(const CameraCalibration& calibration, double radius_m, double min_x_m, double height_m,
                         int margin_px) {
  const cv::Rect image(0, 0, calibration.width, calibration.height);
  if (radius_m <= 0.0) return image;
  double u0 = 1e18, v0 = 1e18, u1 = -1e18, v1 = -1e18;
  constexpr int kSteps = 72;
  for (int k = 0; k < kSteps; ++k) {
    const double a = 2.0 * kPi * k / kSteps;
    for (double h : {0.0, height_m}) {
      for (double r : {0.0, radius_m}) {
        const Eigen::Vector3d p(std::max(min_x_m, r * std::cos(a)), r * std::sin(a), calibration.table_z + h);
        Eigen::Vector2d px;
        try {
          px = ProjectToPixel(calibration, p);
        } catch (const LearningError&) {
          return image;  // part of the disc is behind the camera: search everything
        }
        u0 = std::min(u0, px.x());
        v0 = std::min(v0, px.y());
        u1 = std::max(u1, px.x());
        v1 = std::max(v1, px.y());
      }
    }
  }
  const cv::Rect region(static_cast<int>(std::floor(u0)) - margin_px, static_cast<int>(std::floor(v0)) - margin_px,
                        static_cast<int>(std::ceil(u1 - u0)) + 2 * margin_px + 1,
                        static_cast<int>(std::ceil(v1 - v0)) + 2 * margin_px + 1);
  const cv::Rect clipped = region & image;
  return clipped.empty() ? image : clipped;
}

GoalGeneraliser::GoalGeneraliser(TaskModel task, GeneralisationParams params)
    : task_(std::move(task)), params_(std::move(params)) {
  task_.CheckInvariants();
  for (const LearnedOperation& op : task_.operations) {
    pick_features_.push_back(DetectObservationFeatures(
        {op.pre_pick.image, op.pre_pick.mask, op.pre_pick.centre}, params_.features));
    place_features_.push_back(DetectObservationFeatures(
        {op.peg_in_hole.image, op.peg_in_hole.mask, op.peg_in_hole.centre}, params_.features));
  }
}

std::vector<OperationGoals> GoalGeneraliser::Generalise(const cv::Mat& image,
                                                        const CameraCalibration& calibration) const {
  calibration.CheckInvariants();
  SKILL_THROW_UNLESS(!image.empty(), "image is empty");
  SKILL_THROW_UNLESS(image.cols == calibration.width && image.rows == calibration.height,
                     "image is " << image.cols << "x" << image.rows << ", the calibration's size is "
                                 << calibration.width << "x" << calibration.height);
  const GoalLearningParams& p = task_.params;
  const cv::Rect roi = WorkspaceRegion(calibration, params_.workspace_radius_m, params_.workspace_min_x_m,
                                       std::max(p.pick_surface_m, p.place_surface_m), params_.workspace_margin_px);
  const SceneFeatures scene = DetectSceneFeatures(image, roi, params_.features);

  std::vector<OperationGoals> goals;
  for (std::size_t i = 0; i < task_.operations.size(); ++i) {
    const LearnedOperation& op = task_.operations[i];
    OperationGoals g;
    g.operation = op.operation;
    g.pick = Resolve(MatchObservation(pick_features_[i], scene, params_.match), op.pre_pick, op.pick_px, calibration,
                     p.pick_surface_m, p.pick_surface_m, p.pick_offset);
    g.place = Resolve(MatchObservation(place_features_[i], scene, params_.match), op.peg_in_hole, op.place_px,
                      calibration, p.base_surface_m, p.place_surface_m, p.peg_offset);
    g.gripper_rotation_rad = WrapAngle(op.transport_rotation_rad + g.place.rotation_rad - g.pick.rotation_rad);
    if (g.pick.found) g.pick_yaw_rad = FoldQuarterTurn(op.pick_yaw_rad + g.pick.rotation_rad);
    if (g.place.found) g.place_yaw_rad = FoldQuarterTurn(op.place_yaw_rad + g.place.rotation_rad);
    goals.push_back(std::move(g));
  }
  return goals;
}

}  // namespace skill::learning
