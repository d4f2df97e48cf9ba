#include "vision/goal_generalisation.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/angles.h"
#include "core/error.h"
#include "vision/ecc_alignment.h"

namespace skill::learning {
namespace {

using skill::core::kPi;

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
  goal.inlier_points = match.inlier_points;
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

// Zero-mean normalised cross-correlation of `a` and `b` (CV_8U) over `mask`; NaN when fewer than 50 pixels are
// set or `a` varies by less than `min_sd` grey levels there (too plain to say anything), 0 when `b` is flat.
double MaskedNcc(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double min_sd) {
  const int n = cv::countNonZero(mask);
  if (n < 50) return std::numeric_limits<double>::quiet_NaN();
  cv::Scalar ma, sa, mb, sb;
  cv::meanStdDev(a, ma, sa, mask);
  cv::meanStdDev(b, mb, sb, mask);
  if (sa[0] < std::max(min_sd, 1e-6)) return min_sd > 0.0 ? std::numeric_limits<double>::quiet_NaN() : 0.0;
  if (sb[0] < 1e-6) return 0.0;
  double sum = 0.0;
  for (int v = 0; v < a.rows; ++v) {
    const uchar* pa = a.ptr<uchar>(v);
    const uchar* pb = b.ptr<uchar>(v);
    const uchar* m = mask.ptr<uchar>(v);
    for (int u = 0; u < a.cols; ++u) {
      if (m[u]) sum += (pa[u] - ma[0]) * (pb[u] - mb[0]);
    }
  }
  return sum / (n * sa[0] * sb[0]);
}

// Grey levels of spread below which a quadrant of an observation is too plain for its own correlation.
constexpr double kMinQuadrantSd = 8.0;

// The appearance correlation of the observation and the new image warped back into its frame by the match's
// homography, over the observation's mask where the warp lands inside the image. With `by_quadrant`, the
// smallest of that and of each textured quadrant's own (the mask cut at the goal centre): an object must look
// like the observation all over, so that a distractor sharing part of its print (one label, one side) fails in
// the quadrants it does not share, even when the whole correlates above the bar.
double AppearanceNcc(const cv::Mat& scene_grey, const ObservationPatch& patch, const cv::Matx33d& homography,
                     bool by_quadrant) {
  cv::Mat grey;
  if (patch.image.channels() == 3) {
    cv::cvtColor(patch.image, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = patch.image;
  }
  cv::Mat warped, valid;
  cv::warpPerspective(scene_grey, warped, cv::Mat(homography), grey.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                      cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::warpPerspective(cv::Mat(scene_grey.size(), CV_8U, cv::Scalar(255)), valid, cv::Mat(homography), grey.size(),
                      cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::Mat mask = valid.clone();
  if (!patch.mask.empty()) mask &= patch.mask;
  const double whole = MaskedNcc(grey, warped, mask, 0.0);
  if (!std::isfinite(whole)) return 0.0;
  if (!by_quadrant) return whole;
  double worst = whole;
  const int cu = std::clamp(static_cast<int>(std::lround(patch.centre.x)), 1, grey.cols - 1);
  const int cv_ = std::clamp(static_cast<int>(std::lround(patch.centre.y)), 1, grey.rows - 1);
  for (const cv::Rect& q : {cv::Rect(0, 0, cu, cv_), cv::Rect(cu, 0, grey.cols - cu, cv_),
                            cv::Rect(0, cv_, cu, grey.rows - cv_), cv::Rect(cu, cv_, grey.cols - cu, grey.rows - cv_)}) {
    const double r = MaskedNcc(grey(q), warped(q), mask(q), kMinQuadrantSd);
    if (std::isfinite(r)) worst = std::min(worst, r);
  }
  return worst;
}

void CheckAppearance(const cv::Mat& scene_grey, const ObservationPatch& patch, const ObservationMatch& match,
                     double min_ncc, bool by_quadrant, GoalResult* goal) {
  if (!goal->found || min_ncc <= 0.0) return;
  goal->appearance_ncc = AppearanceNcc(scene_grey, patch, match.homography, by_quadrant);
  if (goal->appearance_ncc < min_ncc) {
    std::ostringstream r;
    r.precision(3);
    r << "appearance check failed: the matched region correlates " << goal->appearance_ncc << " < " << min_ncc
      << (by_quadrant ? " (the worst of the whole and its quadrants)" : "")
      << " with the observation (another object?)";
    goal->found = false;
    goal->rejection = r.str();
  }
}

// Coarse to fine for objects with few features (beyond the paper): a feature match with too few inliers still
// says roughly where the object is and how it turned; the square inscribed in its top (at any turn: 0.6 of its
// side), cut from the observation centred exactly on the goal, is then aligned there by ECC (an intensity-based
// sub-pixel Euclidean fit of every pixel). Accepted when it correlates strongly and stays near the start.
constexpr double kMinRefineCorrelation = 0.9;
constexpr double kMaxRefineShiftPx = 6.0;
constexpr int kMinRefineInliers = 5;

cv::Mat InscribedTemplate(const ObservationPatch& patch, double area_px) {
  const int n = static_cast<int>(0.6 * std::sqrt(std::max(0.0, area_px)));
  if (n < 16 || patch.image.empty()) return {};
  cv::Mat grey = patch.image;
  if (grey.channels() == 3) cv::cvtColor(patch.image, grey, cv::COLOR_BGR2GRAY);
  cv::Mat t;
  cv::getRectSubPix(grey, cv::Size(n, n), cv::Point2f(static_cast<float>(patch.centre.x), static_cast<float>(patch.centre.y)),
                    t, CV_32F);
  cv::Scalar mean, sd;
  cv::meanStdDev(t, mean, sd);
  return sd[0] >= 10.0 ? t : cv::Mat();
}

// The refined match (patch -> scene homography, found) or nothing. From any turn (AlignEuclidean): a weak match
// turned 130 deg (photo seed 2, experiment 6: 7 inliers, the right place and turn) was refused while ECC was
// started from it directly.
std::optional<ObservationMatch> RefineWeakMatch(const cv::Mat& scene_grey, const cv::Mat& templ,
                                                const ObservationPatch& patch, const ObservationMatch& weak) {
  if (templ.empty() || weak.found || weak.inliers < kMinRefineInliers) return std::nullopt;
  const std::optional<LocalGeometry> g = LocalHomographyGeometry(weak.homography, patch.centre);
  if (!g || g->scale < 0.7 || g->scale > 1.4) return std::nullopt;
  const cv::Point2d start = ApplyHomography(weak.homography, patch.centre);
  const int n = templ.cols;
  const double c = (n - 1) / 2.0;
  const cv::Rect window = cv::Rect(static_cast<int>(start.x) - 2 * n, static_cast<int>(start.y) - 2 * n, 4 * n, 4 * n) &
                          cv::Rect(0, 0, scene_grey.cols, scene_grey.rows);
  if (window.width < 2 * n || window.height < 2 * n) return std::nullopt;
  cv::Mat input;
  scene_grey(window).convertTo(input, CV_32F);
  // The template at the weak match's scale (the camera's height changes it by up to +-10%, which a Euclidean
  // ECC cannot absorb): resizing maps x to (x + 0.5) k - 0.5, so its centre stays at (m - 1) / 2.
  const int ms = std::max(8, static_cast<int>(std::lround(n * g->scale)));
  const double k = static_cast<double>(ms) / n;
  cv::Mat scaled;
  cv::resize(templ, scaled, cv::Size(ms, ms), 0, 0, k < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
  const cv::Point2d t = start - cv::Point2d(window.tl());
  // Image angle from +x towards +y: the on-screen counter-clockwise rotation negated.
  const std::optional<EuclideanAlignment> aligned = AlignEuclidean(scaled, input, -g->rotation_rad, t);
  if (!aligned || aligned->rho < kMinRefineCorrelation) return std::nullopt;
  const double rho = aligned->rho;
  // Patch -> template (shift by the centre, then the scale) -> window (the alignment) -> scene.
  const cv::Matx33d patch_to_template(k, 0, (c - patch.centre.x + 0.5) * k - 0.5, 0, k, (c - patch.centre.y + 0.5) * k - 0.5,
                                      0, 0, 1);
  const cv::Matx33d window_to_scene(1, 0, window.x, 0, 1, window.y, 0, 0, 1);
  ObservationMatch m = weak;
  m.homography = window_to_scene * aligned->template_to_input * patch_to_template;
  m.centre = ApplyHomography(m.homography, patch.centre);
  if (cv::norm(m.centre - start) > kMaxRefineShiftPx) return std::nullopt;
  m.found = true;
  m.rejection.clear();
  m.quality = rho;
  const double w = patch.image.cols - 1.0, h = patch.image.rows - 1.0;
  m.outline.clear();
  for (const cv::Point2d& corner : {cv::Point2d(0, 0), cv::Point2d(w, 0), cv::Point2d(w, h), cv::Point2d(0, h)}) {
    m.outline.emplace_back(ApplyHomography(m.homography, corner));
  }
  return m;
}

// The base-frame yaw of a square region's sides (its minimum-area rectangle), seen on the plane surface_m.
double BoxBaseYaw(const CameraCalibration& calibration, const cv::RotatedRect& box, double surface_m) {
  cv::Point2f corners[4];
  box.points(corners);
  const Eigen::Vector3d a = PixelToTable(calibration, Eigen::Vector2d(corners[0].x, corners[0].y), surface_m);
  const Eigen::Vector3d b = PixelToTable(calibration, Eigen::Vector2d(corners[1].x, corners[1].y), surface_m);
  return FoldQuarterTurn(std::atan2(b.y() - a.y(), b.x() - a.x()));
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
    pick_templates_.push_back(InscribedTemplate(op.pre_pick, op.pick_area_px));
    colour_models_.push_back(
        params_.colour_fallback && op.pre_pick.image.type() == CV_8UC3
            ? LearnColourModel(op.pre_pick.image, op.pre_pick.mask, task_.params.mask_margin_px, op.pick_area_px,
                               params_.colour)
            : std::nullopt);
  }
}

std::size_t GoalGeneraliser::MemoryBytes() const {
  const auto mat = [](const cv::Mat& m) { return m.total() * m.elemSize(); };
  std::size_t bytes = sizeof(*this);
  for (const LearnedOperation& op : task_.operations) {
    bytes += sizeof(op) + mat(op.pre_pick.image) + mat(op.pre_pick.mask) + mat(op.peg_in_hole.image) +
             mat(op.peg_in_hole.mask);
  }
  for (const auto* features : {&pick_features_, &place_features_}) {
    for (const ObservationFeatures& f : *features) {
      bytes += sizeof(f) + f.keypoints.capacity() * sizeof(cv::KeyPoint) + mat(f.descriptors);
    }
  }
  for (const cv::Mat& t : pick_templates_) bytes += sizeof(t) + mat(t);
  bytes += colour_models_.capacity() * sizeof(std::optional<ColourModel>);
  return bytes;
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
  cv::Mat grey;
  if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = image;
  }

  std::vector<OperationGoals> goals;
  for (std::size_t i = 0; i < task_.operations.size(); ++i) {
    const LearnedOperation& op = task_.operations[i];
    OperationGoals g;
    g.operation = op.operation;
    ObservationMatch pick_match = MatchObservation(pick_features_[i], scene, params_.match);
    std::string method = "features";
    if (const std::optional<ObservationMatch> refined = RefineWeakMatch(grey, pick_templates_[i], op.pre_pick, pick_match)) {
      pick_match = *refined;
      method = "features+ecc";
    }
    g.pick = Resolve(pick_match, op.pre_pick, op.pick_px, calibration, p.pick_surface_m, p.pick_surface_m,
                     p.pick_offset);
    g.pick.method = method;
    CheckAppearance(grey, op.pre_pick, pick_match, params_.min_pick_ncc, params_.pick_ncc_by_quadrant, &g.pick);
    if (!g.pick.found && colour_models_[i] && image.channels() == 3) {
      const ColourMatch c = FindColourRegion(image, roi, *colour_models_[i], params_.colour);
      if (c.found) {
        GoalResult r;
        r.found = true;
        r.method = "colour";
        r.pixel = c.centre;
        r.point = PixelToTable(calibration, Eigen::Vector2d(c.centre.x, c.centre.y), p.pick_surface_m) + p.pick_offset;
        r.quality = c.fill;
        const double yaw = BoxBaseYaw(calibration, c.box, p.pick_surface_m);
        r.rotation_rad = std::isfinite(op.pick_yaw_rad) ? FoldQuarterTurn(yaw - op.pick_yaw_rad) : 0.0;
        cv::Point2f corners[4];
        c.box.points(corners);
        r.outline.assign(corners, corners + 4);
        g.pick = r;
      } else {
        g.pick.rejection += "; " + c.rejection;
      }
    }
    const ObservationMatch place_match = MatchObservation(place_features_[i], scene, params_.match);
    g.place = Resolve(place_match, op.peg_in_hole, op.place_px, calibration, p.base_surface_m, p.place_surface_m,
                      p.peg_offset);
    CheckAppearance(grey, op.peg_in_hole, place_match, params_.min_place_ncc, false, &g.place);
    g.gripper_rotation_rad = WrapAngle(op.transport_rotation_rad + g.place.rotation_rad - g.pick.rotation_rad);
    if (g.pick.found) g.pick_yaw_rad = FoldQuarterTurn(op.pick_yaw_rad + g.pick.rotation_rad);
    if (g.place.found) g.place_yaw_rad = FoldQuarterTurn(op.place_yaw_rad + g.place.rotation_rad);
    goals.push_back(std::move(g));
  }
  return goals;
}

}  // namespace skill::learning
