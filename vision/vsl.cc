#include "vision/vsl.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/angles.h"
#include "core/error.h"
#include "vision/ecc_alignment.h"
#include "vision/goal_generalisation.h"
#include "vision/goal_matching.h"

namespace skill::learning {
namespace {

// The object's texture gives the place centre when its match into the frame after the place has this many
// inliers and lands this close to the change region's centre (farther means the match, not the region, is off).
constexpr int kMinPlaceInliers = 8;
constexpr double kMaxPlaceShiftPx = 8.0;
constexpr double kMinPlaceAreaRatio = 0.97;
constexpr double kMinPlaceDisagreementPx = 1.0;

// The object's appearance aligned onto the frame after the place, for objects whose features are too few: the
// square of its top inscribed in the pick region (at any turn), centred exactly on the pick centre, aligned by
// ECC (Evangelidis and Psarakis' enhanced correlation coefficient, a sub-pixel Euclidean fit of all its pixels)
// started from the place region's centre at every quarter turn of the regions' orientations; the best
// correlation wins. Gives the pick centre carried onto the place frame and the map of the frame before the pick
// onto the frame after the place (a rigid motion around the object), or false when the top has too little
// texture to align or no start correlates well.
constexpr double kMinAlignTextureGrey = 12.0;
constexpr double kMinAlignCorrelation = 0.85;

bool AlignObject(const cv::Mat& before, const ChangeRegion& pick, const cv::Mat& after, const ChangeRegion& place,
                 cv::Point2d* centre, cv::Matx33d* before_to_after) {
  const double side = std::sqrt(pick.area_px);
  const double turn = std::isfinite(pick.orientation_rad) ? pick.orientation_rad : 0.0;
  const int n = static_cast<int>(0.85 * side / (std::abs(std::cos(turn)) + std::abs(std::sin(turn))));
  if (n < 16) return false;
  cv::Mat grey_before = before, grey_after = after;
  if (before.channels() == 3) cv::cvtColor(before, grey_before, cv::COLOR_BGR2GRAY);
  if (after.channels() == 3) cv::cvtColor(after, grey_after, cv::COLOR_BGR2GRAY);
  cv::Mat templ;
  cv::getRectSubPix(grey_before, cv::Size(n, n), cv::Point2f(static_cast<float>(pick.centre.x), static_cast<float>(pick.centre.y)),
                    templ, CV_32F);
  cv::Scalar mean, sd;
  cv::meanStdDev(templ, mean, sd);
  if (sd[0] < kMinAlignTextureGrey) return false;
  // The search window: the place region's box grown by the template.
  const cv::Rect window = cv::Rect(place.bounds.x - n, place.bounds.y - n, place.bounds.width + 2 * n,
                                   place.bounds.height + 2 * n) &
                          cv::Rect(0, 0, after.cols, after.rows);
  cv::Mat input;
  grey_after(window).convertTo(input, CV_32F);
  const double c = (n - 1) / 2.0;  // the template's centre, its own pixels
  const double place_turn = std::isfinite(place.orientation_rad) ? place.orientation_rad : 0.0;
  std::optional<EuclideanAlignment> best;
  for (int k = 0; k < 4; ++k) {
    // Image angles turn from +x towards +y (down the screen).
    const double a = place_turn - turn + k * core::kPi / 2.0;
    const std::optional<EuclideanAlignment> aligned =
        AlignEuclidean(templ, input, a, place.centre - cv::Point2d(window.tl()));
    if (aligned && (!best || aligned->rho > best->rho)) best = aligned;
  }
  if (!best || best->rho < kMinAlignCorrelation) return false;
  *centre = best->centre + cv::Point2d(window.tl());
  // Before -> template (the pick centre to the template's) -> window -> after.
  const cv::Matx33d to_template(1, 0, c - pick.centre.x, 0, 1, c - pick.centre.y, 0, 0, 1);
  const cv::Matx33d to_after(1, 0, window.x, 0, 1, window.y, 0, 0, 1);
  *before_to_after = to_after * best->template_to_input * to_template;
  return true;
}

// A region whose convex hull fills at least this share of its minimum-area rectangle is treated as a
// rectangle (a square peg's top, with or without a low-contrast corner the threshold lost).
constexpr double kRectangularity = 0.85;
// Sides of the fitted rectangle are refined from hull-contour points no farther than this from them.
constexpr double kSideBandPx = 2.0;

void CheckImage(const cv::Mat& image, const std::string& what) {
  SKILL_THROW_UNLESS(!image.empty(), what << ": the image is empty");
  SKILL_THROW_UNLESS(image.depth() == CV_8U && (image.channels() == 3 || image.channels() == 1),
                     what << ": expected an 8-bit BGR or grey image, got " << image.channels()
                          << " channel(s) of depth " << image.depth());
}

cv::Mat ToBgr(const cv::Mat& image) {
  if (image.channels() == 3) return image;
  cv::Mat bgr;
  cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

// Robust per-channel gain that maps `after` onto `before`: the median ratio over a grid of bright-enough pixels.
// Most of the scene did not change, so the median ignores the change itself.
cv::Scalar PhotometricGain(const cv::Mat& before, const cv::Mat& after) {
  cv::Scalar gain(1.0, 1.0, 1.0);
  const int step = std::max(1, static_cast<int>(std::sqrt(static_cast<double>(before.total()) / 20000.0)));
  for (int c = 0; c < before.channels(); ++c) {
    std::vector<double> ratios;
    ratios.reserve(before.total() / (step * step) + 1);
    for (int y = 0; y < before.rows; y += step) {
      const std::uint8_t* b = before.ptr<std::uint8_t>(y);
      const std::uint8_t* a = after.ptr<std::uint8_t>(y);
      for (int x = 0; x < before.cols; x += step) {
        const int i = x * before.channels() + c;
        if (b[i] >= 20 && a[i] >= 20 && b[i] <= 250 && a[i] <= 250) ratios.push_back(double(b[i]) / a[i]);
      }
    }
    if (ratios.size() < 100) continue;
    auto mid = ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2);
    std::nth_element(ratios.begin(), mid, ratios.end());
    gain[c] = *mid;
  }
  return gain;
}

// The line (point + unit direction) fitted to the points, by total least squares.
bool FitLine(const std::vector<cv::Point2f>& points, cv::Point2d* p, cv::Point2d* d) {
  if (points.size() < 2) return false;
  cv::Vec4f line;
  cv::fitLine(points, line, cv::DIST_L2, 0, 0.01, 0.01);
  *d = cv::Point2d(line[0], line[1]);
  *p = cv::Point2d(line[2], line[3]);
  return true;
}

bool Intersect(const cv::Point2d& p1, const cv::Point2d& d1, const cv::Point2d& p2, const cv::Point2d& d2,
               cv::Point2d* out) {
  const double det = d1.x * (-d2.y) - d1.y * (-d2.x);
  if (std::abs(det) < 1e-9) return false;
  const cv::Point2d r = p2 - p1;
  const double t = (r.x * (-d2.y) - r.y * (-d2.x)) / det;
  *out = p1 + t * d1;
  return true;
}

// The centre of a rectangular region: fit a line to the boundary points along each side of the minimum-area
// rectangle and intersect the lines; the mean of the four corners. Points on the rectangle's side are the
// object's real outline, so a corner that the threshold cut off (kept off every side's band) does not move it.
// `orientation` gets the sides' mean direction folded into [-pi/4, pi/4) (the mean of 4 * angle, so that the
// four sides of a square vote alike).
bool RectangleCentre(const std::vector<cv::Point>& contour, const cv::RotatedRect& rect, cv::Point2d* centre,
                     double* orientation, std::array<std::vector<cv::Point2f>, 4>* sides) {
  cv::Point2f corners[4];
  rect.points(corners);
  cv::Point2d line_p[4], line_d[4];
  for (int s = 0; s < 4; ++s) {
    const cv::Point2d a = corners[s], b = corners[(s + 1) % 4];
    const cv::Point2d dir = b - a;
    const double length = std::hypot(dir.x, dir.y);
    if (length < 4.0) return false;
    const cv::Point2d u = dir / length;
    std::vector<cv::Point2f> band;
    for (const cv::Point& q : contour) {
      const cv::Point2d r = cv::Point2d(q) - a;
      const double along = r.x * u.x + r.y * u.y;
      const double across = r.x * u.y - r.y * u.x;
      // Stay off the corners, where two sides meet and a cut corner's diagonal begins.
      if (std::abs(across) <= kSideBandPx && along > 0.15 * length && along < 0.85 * length) {
        band.emplace_back(static_cast<float>(q.x), static_cast<float>(q.y));
      }
    }
    if (band.size() < 3 || !FitLine(band, &line_p[s], &line_d[s])) return false;
    (*sides)[s] = std::move(band);
  }
  cv::Point2d sum(0.0, 0.0);
  double c4 = 0.0, s4 = 0.0;
  for (int s = 0; s < 4; ++s) {
    cv::Point2d corner;
    if (!Intersect(line_p[s], line_d[s], line_p[(s + 3) % 4], line_d[(s + 3) % 4], &corner)) return false;
    sum += corner;
    const double angle = std::atan2(line_d[s].y, line_d[s].x);
    c4 += std::cos(4.0 * angle);
    s4 += std::sin(4.0 * angle);
  }
  *centre = sum * 0.25;
  *orientation = FoldQuarterTurn(0.25 * std::atan2(s4, c4));
  return true;
}

std::string Label(const std::vector<std::string>& names, std::size_t i) {
  return i < names.size() && !names[i].empty() ? names[i] : "k" + std::to_string(i);
}

ObservationPatch CutPatch(const cv::Mat& keyframe, int keyframe_index, const cv::Point2d& centre, int side,
                          const cv::Mat& frame_mask) {
  const cv::Point origin(static_cast<int>(std::lround(centre.x - side / 2.0)),
                         static_cast<int>(std::lround(centre.y - side / 2.0)));
  const cv::Rect wanted(origin, cv::Size(side, side));
  const cv::Rect rect = wanted & cv::Rect(0, 0, keyframe.cols, keyframe.rows);
  ObservationPatch patch;
  patch.image = keyframe(rect).clone();
  patch.mask = frame_mask(rect).clone();
  patch.origin = rect.tl();
  patch.centre = centre - cv::Point2d(rect.tl());
  patch.keyframe = keyframe_index;
  return patch;
}

}  // namespace

void GoalLearningParams::CheckInvariants() const {
  SKILL_THROW_UNLESS(pick_frame_px >= 16 && pick_frame_px <= 2000, "pick_frame_px must be in [16, 2000], got " << pick_frame_px);
  SKILL_THROW_UNLESS(place_frame_px >= 16 && place_frame_px <= 2000,
                     "place_frame_px must be in [16, 2000], got " << place_frame_px);
  SKILL_THROW_UNLESS(initial_point.allFinite(), "initial_point must be finite, got " << initial_point.transpose());
  SKILL_THROW_UNLESS(final_point.allFinite(), "final_point must be finite, got " << final_point.transpose());
  SKILL_THROW_UNLESS(pick_offset.allFinite(), "pick_offset must be finite, got " << pick_offset.transpose());
  SKILL_THROW_UNLESS(peg_offset.allFinite(), "peg_offset must be finite, got " << peg_offset.transpose());
  SKILL_THROW_UNLESS(std::isfinite(pick_surface_m) && std::abs(pick_surface_m) < 1.0,
                     "pick_surface_m must be finite and under 1 m, got " << pick_surface_m);
  SKILL_THROW_UNLESS(std::isfinite(place_surface_m) && std::abs(place_surface_m) < 1.0,
                     "place_surface_m must be finite and under 1 m, got " << place_surface_m);
  SKILL_THROW_UNLESS(std::isfinite(base_surface_m) && std::abs(base_surface_m) < 1.0,
                     "base_surface_m must be finite and under 1 m, got " << base_surface_m);
  SKILL_THROW_UNLESS(std::isfinite(approach_clearance_m) && approach_clearance_m >= 0.0 && approach_clearance_m <= 0.2,
                     "approach_clearance_m must be in [0, 0.2] m, got " << approach_clearance_m);
  SKILL_THROW_UNLESS(change_threshold >= 0.0 && change_threshold < 255.0,
                     "change_threshold must be in [0, 255) grey levels (0: automatic), got " << change_threshold);
  SKILL_THROW_UNLESS(min_change_area_px >= 1, "min_change_area_px must be >= 1, got " << min_change_area_px);
  SKILL_THROW_UNLESS(close_radius_px >= 0 && close_radius_px <= 50,
                     "close_radius_px must be in [0, 50], got " << close_radius_px);
  SKILL_THROW_UNLESS(mask_margin_px >= 0 && mask_margin_px <= 100,
                     "mask_margin_px must be in [0, 100], got " << mask_margin_px);
}

namespace {

// |after * gain - before| in quarter grey levels (CV_16S, one channel), the largest over the channels, after a
// light blur against sensor noise. 16-bit integer arithmetic throughout (a fifth of the float pipeline's time on
// a 1080p frame).
cv::Mat ChangeDifference(const cv::Mat& before, const cv::Mat& after, const GoalLearningParams& params) {
  CheckImage(before, "before");
  CheckImage(after, "after");
  SKILL_THROW_UNLESS(before.size() == after.size() && before.channels() == after.channels(),
                     "before and after must have the same size and channels, got " << before.cols << "x" << before.rows
                         << " and " << after.cols << "x" << after.rows);
  params.CheckInvariants();
  const cv::Scalar gain = PhotometricGain(before, after);
  cv::Mat b, a;
  cv::GaussianBlur(before, b, cv::Size(5, 5), 1.0);
  cv::GaussianBlur(after, a, cv::Size(5, 5), 1.0);
  cv::Mat b16, a16;
  b.convertTo(b16, CV_16S, 4.0);  // two fractional bits keep the gain's effect
  cv::multiply(a, gain, a16, 4.0, CV_16S);
  cv::Mat diff16;
  cv::absdiff(a16, b16, diff16);
  if (diff16.channels() > 1) {
    std::vector<cv::Mat> planes;
    cv::split(diff16, planes);
    diff16 = planes[0];
    for (std::size_t c = 1; c < planes.size(); ++c) cv::max(diff16, planes[c], diff16);
  }
  return diff16;
}

// GoalLearningParams::change_threshold, or the automatic threshold of `diff16` (AutomaticChangeThreshold's rule)
// when it is 0: the 99th percentile from a histogram of the quarter grey levels.
double EffectiveThreshold(const cv::Mat& diff16, const GoalLearningParams& params) {
  if (params.change_threshold > 0.0) return params.change_threshold;
  constexpr int kBins = 4 * 256;
  std::vector<std::int64_t> histogram(kBins, 0);
  for (int v = 0; v < diff16.rows; ++v) {
    const short* d = diff16.ptr<short>(v);
    for (int u = 0; u < diff16.cols; ++u) ++histogram[std::clamp<int>(d[u], 0, kBins - 1)];
  }
  const auto target = static_cast<std::int64_t>(std::ceil(0.99 * static_cast<double>(diff16.total())));
  std::int64_t count = 0;
  int p99 = kBins - 1;
  for (int b = 0; b < kBins; ++b) {
    count += histogram[b];
    if (count >= target) {
      p99 = b;
      break;
    }
  }
  return std::clamp(kAutoThresholdNoiseFactor * p99 / 4.0, kAutoThresholdMin, kAutoThresholdMax);
}

}  // namespace

double ChangeThresholdFor(const cv::Mat& before, const cv::Mat& after, const GoalLearningParams& params) {
  return EffectiveThreshold(ChangeDifference(before, after, params), params);
}

std::vector<ChangeRegion> FindChanges(const cv::Mat& before, const cv::Mat& after, const GoalLearningParams& params) {
  const cv::Mat diff16 = ChangeDifference(before, after, params);
  const double threshold = EffectiveThreshold(diff16, params);
  cv::Mat binary;
  cv::compare(diff16, threshold * 4.0, binary, cv::CMP_GT);

  // Erosion then dilation removes isolated noise; dilation then erosion joins one object's parts.
  cv::morphologyEx(binary, binary, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(3, 3)));
  if (params.close_radius_px > 0) {
    const int k = 2 * params.close_radius_px + 1;
    cv::morphologyEx(binary, binary, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k)));
  }

  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(binary, labels, stats, centroids, 8, CV_32S);
  std::vector<ChangeRegion> regions;
  for (int label = 1; label < count; ++label) {
    if (stats.at<int>(label, cv::CC_STAT_AREA) < params.min_change_area_px) continue;
    const cv::Rect box(stats.at<int>(label, cv::CC_STAT_LEFT), stats.at<int>(label, cv::CC_STAT_TOP),
                       stats.at<int>(label, cv::CC_STAT_WIDTH), stats.at<int>(label, cv::CC_STAT_HEIGHT));
    const cv::Mat component = labels(box) == label;
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(component, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE, box.tl());
    std::vector<cv::Point> points;
    for (const auto& c : contours) points.insert(points.end(), c.begin(), c.end());
    std::vector<cv::Point> hull;
    cv::convexHull(points, hull);

    ChangeRegion region;
    region.mask = cv::Mat::zeros(before.size(), CV_8U);
    cv::fillConvexPoly(region.mask, hull, cv::Scalar(255));
    region.area_px = cv::countNonZero(region.mask);
    region.bounds = cv::boundingRect(hull);
    region.naive_centroid = cv::Point2d(centroids.at<double>(label, 0), centroids.at<double>(label, 1));

    const cv::Moments m = cv::moments(hull);
    region.centre = m.m00 > 0.0 ? cv::Point2d(m.m10 / m.m00, m.m01 / m.m00) : region.naive_centroid;
    const cv::RotatedRect rect = cv::minAreaRect(hull);
    const double rect_area = static_cast<double>(rect.size.width) * rect.size.height;
    if (rect_area > 0.0 && m.m00 / rect_area >= kRectangularity) {
      std::vector<cv::Point> outline;
      for (const auto& c : contours) outline.insert(outline.end(), c.begin(), c.end());
      cv::Point2d centre;
      double orientation = 0.0;
      if (RectangleCentre(outline, rect, &centre, &orientation, &region.sides)) {
        region.centre = centre;
        region.orientation_rad = orientation;
      } else {
        region.sides = {};
      }
    }
    regions.push_back(std::move(region));
  }
  std::sort(regions.begin(), regions.end(),
            [](const ChangeRegion& x, const ChangeRegion& y) { return x.area_px > y.area_px; });
  return regions;
}

void TaskModel::CheckInvariants() const {
  params.CheckInvariants();
  SKILL_THROW_UNLESS(!operations.empty(), "task has no operations");
  SKILL_THROW_UNLESS(image_size.width > 0 && image_size.height > 0,
                     "image size must be positive, got " << image_size.width << "x" << image_size.height);
  for (std::size_t i = 0; i < operations.size(); ++i) {
    const LearnedOperation& op = operations[i];
    SKILL_THROW_UNLESS(op.operation == static_cast<int>(i) + 1,
                       "operations[" << i << "].operation must be " << i + 1 << ", got " << op.operation);
    const ObservationPatch* patches[2] = {&op.pre_pick, &op.peg_in_hole};
    const char* names[2] = {"pre_pick", "peg_in_hole"};
    const int limits[2] = {params.pick_frame_px, params.place_frame_px};
    for (int k = 0; k < 2; ++k) {
      const ObservationPatch& p = *patches[k];
      const std::string where = "operations[" + std::to_string(i) + "]." + names[k];
      SKILL_THROW_UNLESS(!p.image.empty() && p.image.type() == CV_8UC3, where << ".image must be 8-bit BGR");
      SKILL_THROW_UNLESS(p.image.cols <= limits[k] && p.image.rows <= limits[k],
                         where << ".image is " << p.image.cols << "x" << p.image.rows << ", larger than the frame "
                               << limits[k]);
      SKILL_THROW_UNLESS(p.mask.size() == p.image.size() && p.mask.type() == CV_8UC1,
                         where << ".mask must be 8-bit single-channel of the image's size");
      SKILL_THROW_UNLESS(std::isfinite(p.centre.x) && std::isfinite(p.centre.y) && p.centre.x >= 0 &&
                             p.centre.y >= 0 && p.centre.x <= p.image.cols && p.centre.y <= p.image.rows,
                         where << ".centre (" << p.centre.x << ", " << p.centre.y << ") lies outside the "
                               << p.image.cols << "x" << p.image.rows << " patch");
    }
    SKILL_THROW_UNLESS(std::isfinite(op.transport_rotation_rad),
                       "operations[" << i << "].transport_rotation_rad must be finite");
  }
}

double RegionBaseYaw(const CameraCalibration& calibration, const ChangeRegion& region, double surface_m) {
  double c4 = 0.0, s4 = 0.0;
  for (const std::vector<cv::Point2f>& side : region.sides) {
    if (side.size() < 3) return std::numeric_limits<double>::quiet_NaN();
    std::vector<cv::Point2f> metric;
    metric.reserve(side.size());
    for (const cv::Point2f& q : side) {
      const Eigen::Vector3d p = PixelToTable(calibration, Eigen::Vector2d(q.x, q.y), surface_m);
      metric.emplace_back(static_cast<float>(p.x() * 1000.0), static_cast<float>(p.y() * 1000.0));  // mm
    }
    cv::Point2d p, d;
    if (!FitLine(metric, &p, &d)) return std::numeric_limits<double>::quiet_NaN();
    const double angle = std::atan2(d.y, d.x);
    const double weight = static_cast<double>(side.size());
    c4 += weight * std::cos(4.0 * angle);
    s4 += weight * std::sin(4.0 * angle);
  }
  return FoldQuarterTurn(0.25 * std::atan2(s4, c4));
}

double BaseFrameRotation(const cv::Matx33d& homography, const cv::Point2d& demo_px,
                         const CameraCalibration& calibration, double surface_m) {
  // A small cross of table directions around the point, through the map, compared in the base frame: the
  // camera need not look straight down, nor need the image axes align with the base's.
  constexpr double kArm = 10.0;
  const cv::Point2d offsets[2] = {{kArm, 0.0}, {0.0, kArm}};
  const auto base = [&](const cv::Point2d& px) {
    return PixelToTable(calibration, Eigen::Vector2d(px.x, px.y), surface_m);
  };
  const Eigen::Vector3d a0 = base(demo_px);
  const Eigen::Vector3d b0 = base(ApplyHomography(homography, demo_px));
  double sin_sum = 0.0, cos_sum = 0.0;
  for (const cv::Point2d& o : offsets) {
    const Eigen::Vector3d da = base(demo_px + o) - a0;
    const Eigen::Vector3d db = base(ApplyHomography(homography, demo_px + o)) - b0;
    const double cross = da.x() * db.y() - da.y() * db.x();
    const double dot = da.x() * db.x() + da.y() * db.y();
    const double norm = std::hypot(cross, dot);
    if (norm <= 0.0) continue;
    sin_sum += cross / norm;
    cos_sum += dot / norm;
  }
  return std::atan2(sin_sum, cos_sum);
}

TaskModel LearnGoals(const std::vector<cv::Mat>& keyframes, const std::vector<std::string>& names,
                     const CameraCalibration& calibration, const GoalLearningParams& params) {
  params.CheckInvariants();
  calibration.CheckInvariants();
  const std::size_t n = keyframes.size();
  SKILL_THROW_UNLESS(n >= 3 && n % 2 == 1,
                     "keyframes: got " << n << ", expected 2 * eta + 1 >= 3 (k0, then for each operation the scene "
                                       << "after the pick and after the place)");
  std::vector<cv::Mat> frames(n);
  for (std::size_t i = 0; i < n; ++i) {
    CheckImage(keyframes[i], Label(names, i));
    SKILL_THROW_UNLESS(keyframes[i].size() == keyframes[0].size(),
                       Label(names, i) << ": size " << keyframes[i].cols << "x" << keyframes[i].rows << " differs from "
                                       << Label(names, 0) << "'s " << keyframes[0].cols << "x" << keyframes[0].rows);
    frames[i] = ToBgr(keyframes[i]);
  }
  SKILL_THROW_UNLESS(keyframes[0].cols == calibration.width && keyframes[0].rows == calibration.height,
                     Label(names, 0) << ": size " << keyframes[0].cols << "x" << keyframes[0].rows
                                     << " differs from the calibration's " << calibration.width << "x"
                                     << calibration.height);

  // One change per adjacent pair, odd pairs the picks, even pairs the places.
  std::vector<ChangeRegion> changes;
  for (std::size_t i = 1; i < n; ++i) {
    std::vector<ChangeRegion> found = FindChanges(frames[i - 1], frames[i], params);
    const std::string pair = Label(names, i - 1) + " -> " + Label(names, i);
    SKILL_THROW_UNLESS(!found.empty(), "keyframes " << pair << ": no change found (no region of at least "
                                                     << params.min_change_area_px << " px differs by more than "
                                                     << ChangeThresholdFor(frames[i - 1], frames[i], params)
                                                     << (params.change_threshold > 0.0 ? "" : " (automatic)")
                                                     << " grey levels); expected the "
                                                     << (i % 2 == 1 ? "pick" : "place") << " of one object");
    if (found.size() > 1) {
      std::ostringstream areas;
      for (std::size_t k = 0; k < found.size(); ++k) {
        areas << (k ? ", " : "") << static_cast<long>(found[k].area_px) << " px at (" << std::lround(found[k].centre.x)
              << ", " << std::lround(found[k].centre.y) << ")";
      }
      SKILL_THROW_UNLESS(false, "keyframes " << pair << ": " << found.size() << " separate changes (" << areas.str()
                                             << "); expected exactly one (one object " << (i % 2 == 1 ? "picked" : "placed")
                                             << ")");
    }
    changes.push_back(std::move(found.front()));
  }

  // Everything that changed at any point of the demonstration: the objects at their picks and their places.
  cv::Mat changed = cv::Mat::zeros(frames[0].size(), CV_8U);
  for (const ChangeRegion& c : changes) changed |= c.mask;
  const int k = 2 * params.mask_margin_px + 1;
  const cv::Mat margin = cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k));
  cv::Mat static_mask;
  cv::dilate(changed, static_mask, margin);
  cv::bitwise_not(static_mask, static_mask);

  TaskModel model;
  model.params = params;
  model.image_size = frames[0].size();
  const GeneralisationParams matching;  // the same features and bounds as generalisation uses
  const FeatureParams& feature_params = matching.features;
  const MatchParams& match_params = matching.match;
  for (std::size_t op = 0; op < (n - 1) / 2; ++op) {
    const ChangeRegion& pick = changes[2 * op];
    const ChangeRegion& place = changes[2 * op + 1];
    LearnedOperation learned;
    learned.operation = static_cast<int>(op) + 1;
    learned.pick_px = pick.centre;
    learned.pick_area_px = pick.area_px;
    learned.place_area_px = place.area_px;
    learned.pick_yaw_rad = RegionBaseYaw(calibration, pick, params.pick_surface_m);
    cv::Mat object_mask;
    cv::dilate(pick.mask, object_mask, margin);
    learned.pre_pick = CutPatch(frames[2 * op], static_cast<int>(2 * op), pick.centre, params.pick_frame_px, object_mask);

    // How the demonstrator turned the object: its pre-pick observation matched into the frame after the place.
    const ObservationFeatures object =
        DetectObservationFeatures({learned.pre_pick.image, learned.pre_pick.mask, learned.pre_pick.centre}, feature_params);
    cv::Mat near_place = cv::Mat::zeros(frames[0].size(), CV_8U);
    cv::dilate(place.mask, near_place, margin);
    // Grown so that the top's larger keypoints near its outline keep their support.
    const cv::Rect near = cv::boundingRect(near_place);
    const cv::Rect roi(near.x - 24, near.y - 24, near.width + 48, near.height + 48);
    const SceneFeatures scene = DetectSceneFeatures(frames[2 * op + 2], roi, feature_params);
    const ObservationMatch match = MatchObservation(object, scene, match_params);
    // The place: the centre of the change region; but when the region is smaller than the object (parts of the
    // top of the colour of what they cover, a dark print over a dark hole, pull it by pixels), where the object's
    // own texture says its top's centre went (the pick centre carried through the homography between its two
    // views, or through its appearance aligned by ECC: a few tenths of a pixel).
    cv::Point2d place_centre = place.centre;
    cv::Point2d aligned;
    cv::Matx33d aligned_map = cv::Matx33d::eye();
    // A seated top is 5 mm higher than one on the table (1% more area from 1 m): a place region with less than
    // that of the pick's area lost part of the top to what it covers.
    const bool partial = place.area_px < kMinPlaceAreaRatio * pick.area_px;
    // Either estimate replaces the region's centre only when it disagrees by more than a pixel (below that the
    // region is the better of the two: its outline is sharp, the texture's own fit a few tenths off).
    auto differs = [&](const cv::Point2d& p) {
      const double d = cv::norm(p - place.centre);
      return d > kMinPlaceDisagreementPx && d < kMaxPlaceShiftPx;
    };
    // Where part of the top is lost, the object's appearance aligned by ECC (all its pixels) also gives the
    // transport turn more precisely than a few feature matches (photo demonstration, the orange slice: 1.8 deg
    // off by its homography, which alone carries the seated yaw there).
    const bool aligned_ok =
        partial && AlignObject(frames[2 * op], pick, frames[2 * op + 2], place, &aligned, &aligned_map) &&
        cv::norm(aligned - place.centre) < kMaxPlaceShiftPx;
    if (!partial) {
      // The region is whole: its centre is the best estimate.
    } else if (match.found && match.inliers >= kMinPlaceInliers) {
      if (differs(match.centre)) place_centre = match.centre;
    } else if (aligned_ok && differs(aligned)) {
      place_centre = aligned;
    }
    learned.place_px = place_centre;
    learned.peg_in_hole =
        CutPatch(frames[2 * op + 2], static_cast<int>(2 * op + 2), place_centre, params.place_frame_px, static_mask);
    const bool transported = aligned_ok || match.found;  // the turn while carrying is known
    if (aligned_ok) {
      learned.transport_rotation_rad = BaseFrameRotation(aligned_map, pick.centre, calibration, params.pick_surface_m);
    } else if (match.found) {
      const cv::Point2d o(learned.pre_pick.origin);
      const cv::Matx33d to_patch(1, 0, -o.x, 0, 1, -o.y, 0, 0, 1);
      learned.transport_rotation_rad =
          BaseFrameRotation(match.homography * to_patch, pick.centre, calibration, params.pick_surface_m);
    }
    // Seated, the object has its pick yaw turned by the transport; the seated region's sides say the same less
    // precisely (their outline mixes the peg's top with the hole's rim): the mean of the two, modulo a quarter
    // turn, halves the error of either (0.5-0.9 deg each on the rendered demonstration). Where one of the two is
    // not there, the other alone: without a feature match or an alignment (a plain object) the transport is unknown, and the mean
    // with the pick yaw halved the turn (2.4 deg off on the photographic demonstration); a seated region that
    // lost part of the top (`partial`) has sides that are not the top's (4.7 deg off there).
    const double carried = FoldQuarterTurn(learned.pick_yaw_rad + learned.transport_rotation_rad);
    const double seen = RegionBaseYaw(calibration, place, params.place_surface_m);
    if (!std::isfinite(seen) || (transported && partial)) {
      learned.place_yaw_rad = carried;
    } else if (!transported) {
      learned.place_yaw_rad = seen;
      // The turn of a square that looks the same every quarter turn: the smallest that agrees with both yaws.
      if (std::isfinite(learned.pick_yaw_rad)) learned.transport_rotation_rad = FoldQuarterTurn(seen - learned.pick_yaw_rad);
    } else {
      learned.place_yaw_rad = FoldQuarterTurn(carried + 0.5 * FoldQuarterTurn(seen - carried));
    }
    model.operations.push_back(std::move(learned));
  }
  return model;
}

}  // namespace skill::learning
