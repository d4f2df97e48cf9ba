#include "vision/calibration.h"

#include <algorithm>
#include <array>
#include <cfloat>
#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "core/angles.h"
#include "core/error.h"

namespace skill::learning {
namespace {

constexpr double kRadToDeg = 180.0 / core::kPi;

// Input rotations are accepted to this orthonormality error: robot controllers and hand-written files print
// poses with ~6 decimals.
constexpr double kRotationTolerance = 1e-5;

// cornerSubPix's half window: OpenCV's samples use 11 (a 23 x 23 window) for 640 x 480 boards; smaller squares
// need a smaller window so that it never reaches a neighbouring corner.
constexpr int kMaxSubPixHalfWindow = 11;
constexpr int kMinSubPixHalfWindow = 2;

// A SCARA pose may turn about an axis this far from the base z (degrees): encoder and print rounding, a slightly
// tilted base.
constexpr double kScaraAxisToleranceDeg = 0.5;
// The SCARA solver's linear system is refused below this ratio of smallest to largest singular value.
constexpr double kScaraConditionFloor = 1e-9;

std::string ViewName(const CameraCalibrationOptions& o, std::size_t i) {
  if (i < o.image_names.size() && !o.image_names[i].empty()) return o.image_names[i];
  return "image #" + std::to_string(i);
}

std::string SizeText(const cv::Size& s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }

std::string PatternText(const ChessboardPattern& p) { return std::to_string(p.columns) + "x" + std::to_string(p.rows); }

void CheckImageFormat(const cv::Mat& image, const std::string& name) {
  SKILL_THROW_UNLESS(
      image.depth() == CV_8U && (image.channels() == 1 || image.channels() == 3 || image.channels() == 4),
      name << ": image must be 8-bit grey, BGR or BGRA, got depth " << image.depth() << " with " << image.channels()
           << " channels");
}

cv::Mat Grey(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, image.channels() == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
  return grey;
}

// The smallest distance between neighbouring corners of the grid, pixels.
double MinCornerSpacing(const std::vector<cv::Point2f>& c, const ChessboardPattern& p) {
  double d = std::numeric_limits<double>::infinity();
  for (int r = 0; r < p.rows; ++r) {
    for (int k = 0; k < p.columns; ++k) {
      const cv::Point2f& here = c[r * p.columns + k];
      if (k + 1 < p.columns) d = std::min(d, static_cast<double>(cv::norm(c[r * p.columns + k + 1] - here)));
      if (r + 1 < p.rows) d = std::min(d, static_cast<double>(cv::norm(c[(r + 1) * p.columns + k] - here)));
    }
  }
  return d;
}

std::vector<cv::Point2f> Detect(const cv::Mat& grey, const ChessboardPattern& p, bool* found) {
  std::vector<cv::Point2f> corners;
  *found =
      cv::findChessboardCorners(grey, cv::Size(p.columns, p.rows), corners,
                                cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
  if (!*found || corners.size() != static_cast<std::size_t>(p.columns * p.rows)) {
    *found = false;
    return {};
  }
  const int half = std::clamp(static_cast<int>(std::floor(0.4 * MinCornerSpacing(corners, p))), kMinSubPixHalfWindow,
                              kMaxSubPixHalfWindow);
  cv::cornerSubPix(grey, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 40, 1e-3));
  return corners;
}

cv::Matx33d ToCv(const Eigen::Matrix3d& m) {
  cv::Matx33d out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m(r, c);
  return out;
}

Eigen::Isometry3d FromRvecTvec(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat r;
  cv::Rodrigues(rvec, r);
  Eigen::Matrix3d rot;
  Eigen::Vector3d t;
  cv::cv2eigen(r, rot);
  cv::cv2eigen(tvec.reshape(1, 3), t);
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = rot;
  out.translation() = t;
  return out;
}

double RmsError(const std::vector<cv::Point3f>& object, const std::vector<cv::Point2f>& image, const cv::Mat& rvec,
                const cv::Mat& tvec, const cv::Matx33d& k, const cv::Mat& dist) {
  std::vector<cv::Point2f> projected;
  cv::projectPoints(object, rvec, tvec, k, dist, projected);
  double sum = 0.0;
  for (std::size_t i = 0; i < image.size(); ++i) {
    const cv::Point2f d = projected[i] - image[i];
    sum += static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y;
  }
  return std::sqrt(sum / static_cast<double>(image.size()));
}

// Mean grey level of a small square around `p`, or a negative value if it does not fit in the image.
double MeanGreyAround(const cv::Mat& grey, const cv::Point2f& p, int radius) {
  const cv::Rect box(static_cast<int>(std::lround(p.x)) - radius, static_cast<int>(std::lround(p.y)) - radius,
                     2 * radius + 1, 2 * radius + 1);
  if ((box & cv::Rect(0, 0, grey.cols, grey.rows)) != box) return -1.0;
  return cv::mean(grey(box))[0];
}

// The nearest rotation matrix (Frobenius norm) with determinant +1.
Eigen::Matrix3d Orthonormalise(const Eigen::Matrix3d& m) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

double RotationAngleDeg(const Eigen::Matrix3d& r) {
  return Eigen::AngleAxisd(Eigen::Quaterniond(r).normalized()).angle() * kRadToDeg;
}

void CheckTransform(const Eigen::Isometry3d& t, const char* name, std::size_t index) {
  const Eigen::Matrix4d& m = t.matrix();
  SKILL_THROW_UNLESS(m.allFinite(), "poses[" << index << "]." << name << " must be finite, got\n" << m);
  SKILL_THROW_UNLESS(m.row(3) == Eigen::RowVector4d(0, 0, 0, 1),
                     "poses[" << index << "]." << name << " last row must be (0 0 0 1), got " << m.row(3));
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  const double err = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  SKILL_THROW_UNLESS(err <= kRotationTolerance, "poses[" << index << "]." << name
                                                         << " rotation must be orthonormal, max |R^T R - I| = " << err
                                                         << " > " << kRotationTolerance << ", R =\n"
                                                         << r);
  SKILL_THROW_UNLESS(r.determinant() > 0.0, "poses[" << index << "]." << name
                                                     << " rotation must have determinant +1, got " << r.determinant());
}

cv::HandEyeCalibrationMethod ToCv(HandEyeMethod m) {
  switch (m) {
    case HandEyeMethod::kTsai: return cv::CALIB_HAND_EYE_TSAI;
    case HandEyeMethod::kPark: return cv::CALIB_HAND_EYE_PARK;
    case HandEyeMethod::kHoraud: return cv::CALIB_HAND_EYE_HORAUD;
    case HandEyeMethod::kAndreff: return cv::CALIB_HAND_EYE_ANDREFF;
    case HandEyeMethod::kDaniilidis: return cv::CALIB_HAND_EYE_DANIILIDIS;
  }
  SKILL_DEMAND(false);
  return cv::CALIB_HAND_EYE_TSAI;
}

// The per-pose estimates of the constant gripper_T_target under out->base_T_camera, their chordal mean and each
// estimate's distance and angle from it.
void FillResiduals(const std::vector<HandEyePose>& poses, HandEyeResult* out) {
  std::vector<Eigen::Isometry3d> estimates;
  Eigen::Matrix3d rotation_sum = Eigen::Matrix3d::Zero();
  Eigen::Vector3d translation_sum = Eigen::Vector3d::Zero();
  for (const HandEyePose& p : poses) {
    estimates.push_back(p.base_T_gripper.inverse() * out->base_T_camera * p.camera_T_target);
    rotation_sum += estimates.back().linear();
    translation_sum += estimates.back().translation();
  }
  out->gripper_T_target = Eigen::Isometry3d::Identity();
  out->gripper_T_target.linear() = Orthonormalise(rotation_sum);
  out->gripper_T_target.translation() = translation_sum / static_cast<double>(poses.size());
  double position_sq = 0.0, angle_sq = 0.0;
  for (const Eigen::Isometry3d& e : estimates) {
    const double mm = 1000.0 * (e.translation() - out->gripper_T_target.translation()).norm();
    const double deg = RotationAngleDeg(out->gripper_T_target.linear().transpose() * e.linear());
    out->position_error_mm.push_back(mm);
    out->angle_error_deg.push_back(deg);
    position_sq += mm * mm;
    angle_sq += deg * deg;
    out->position_max_mm = std::max(out->position_max_mm, mm);
    out->angle_max_deg = std::max(out->angle_max_deg, deg);
  }
  out->position_rms_mm = std::sqrt(position_sq / static_cast<double>(poses.size()));
  out->angle_rms_deg = std::sqrt(angle_sq / static_cast<double>(poses.size()));
}

void CheckHandEyeInput(const std::vector<HandEyePose>& poses, const HandEyeOptions& options) {
  SKILL_THROW_UNLESS(poses.size() >= 3, "poses: eye-to-hand calibration needs >= 3 poses, got " << poses.size());
  SKILL_THROW_UNLESS(std::isfinite(options.min_motion_deg) && options.min_motion_deg >= 0.0,
                     "min_motion_deg must be finite and >= 0, got " << options.min_motion_deg);
  SKILL_THROW_UNLESS(std::isfinite(options.min_axis_separation_deg) && options.min_axis_separation_deg >= 0.0,
                     "min_axis_separation_deg must be finite and >= 0, got " << options.min_axis_separation_deg);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    CheckTransform(poses[i].base_T_gripper, "base_T_gripper", i);
    CheckTransform(poses[i].camera_T_target, "camera_T_target", i);
  }
}

// The rotation angle of the motion between poses i and j seen by the robot and by the camera (equal for exact
// data, whatever the unknowns), degrees.
double MotionAngleMismatchDeg(const HandEyePose& i, const HandEyePose& j) {
  return std::abs(RotationAngleDeg(j.base_T_gripper.linear() * i.base_T_gripper.linear().transpose()) -
                  RotationAngleDeg(j.camera_T_target.linear() * i.camera_T_target.linear().transpose()));
}

constexpr std::array<HandEyeMethod, 5> kMethods = {HandEyeMethod::kTsai, HandEyeMethod::kPark, HandEyeMethod::kHoraud,
                                                   HandEyeMethod::kAndreff, HandEyeMethod::kDaniilidis};

}  // namespace

void ChessboardPattern::Check() const {
  SKILL_THROW_UNLESS(columns >= 2 && rows >= 2,
                     "pattern must have >= 2 inner corners each way, got " << columns << "x" << rows);
  SKILL_THROW_UNLESS(std::isfinite(square_m) && square_m > 0.0,
                     "pattern square size must be finite and > 0 m, got " << square_m);
}

std::vector<cv::Point3f> ChessboardObjectPoints(const ChessboardPattern& pattern) {
  pattern.Check();
  std::vector<cv::Point3f> points;
  points.reserve(static_cast<std::size_t>(pattern.columns * pattern.rows));
  for (int r = 0; r < pattern.rows; ++r)
    for (int c = 0; c < pattern.columns; ++c)
      points.emplace_back(static_cast<float>(c * pattern.square_m), static_cast<float>(r * pattern.square_m), 0.0f);
  return points;
}

std::optional<std::vector<cv::Point2f>> DetectChessboard(const cv::Mat& image, const ChessboardPattern& pattern) {
  pattern.Check();
  SKILL_THROW_UNLESS(!image.empty(), "image is empty");
  CheckImageFormat(image, "image");
  bool found = false;
  std::vector<cv::Point2f> corners = Detect(Grey(image), pattern, &found);
  if (!found) return std::nullopt;
  return corners;
}

CameraCalibration CameraIntrinsics::ToCalibration() const {
  CameraCalibration c;
  c.camera_matrix = camera_matrix;
  c.distortion = distortion;
  c.width = width;
  c.height = height;
  c.base_T_camera = Eigen::Isometry3d::Identity();
  c.table_z = 0.0;
  return c;
}

CameraIntrinsics CalibrateCameraFromChessboards(const std::vector<cv::Mat>& images, const ChessboardPattern& pattern,
                                                const CameraCalibrationOptions& options) {
  SKILL_THROW_UNLESS(!images.empty(), "images: no images given");
  pattern.Check();
  SKILL_THROW_UNLESS(options.expected_size.width >= 0 && options.expected_size.height >= 0,
                     "expected_size must not be negative, got " << SizeText(options.expected_size));
  const bool size_given = options.expected_size.area() > 0;
  cv::Size size = options.expected_size;
  if (!size_given) {
    for (std::size_t i = 0; i < images.size(); ++i) {
      if (images[i].empty()) continue;
      if (size.area() == 0) {
        size = images[i].size();
      } else {
        SKILL_THROW_UNLESS(images[i].size() == size,
                           "images: differing sizes: " << ViewName(options, i) << " is " << SizeText(images[i].size())
                                                       << ", earlier images are " << SizeText(size));
      }
    }
  }

  const std::vector<cv::Point3f> object = ChessboardObjectPoints(pattern);
  CameraIntrinsics out;
  out.views.resize(images.size());
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> image_points;
  std::vector<std::size_t> used;
  for (std::size_t i = 0; i < images.size(); ++i) {
    CalibrationView& v = out.views[i];
    if (images[i].empty()) {
      v.rejection = "empty image";
      continue;
    }
    CheckImageFormat(images[i], ViewName(options, i));
    if (images[i].size() != size) {
      v.rejection = "wrong size " + SizeText(images[i].size()) + ", expected " + SizeText(size);
      continue;
    }
    bool found = false;
    std::vector<cv::Point2f> corners = Detect(Grey(images[i]), pattern, &found);
    if (!found) {
      v.rejection = "no " + PatternText(pattern) + " chessboard found";
      continue;
    }
    v.corners = std::move(corners);
    object_points.push_back(object);
    image_points.push_back(v.corners);
    used.push_back(i);
  }
  if (used.size() < 3) {
    std::ostringstream why;
    for (std::size_t i = 0; i < images.size(); ++i) {
      if (!out.views[i].rejection.empty()) why << "; " << ViewName(options, i) << ": " << out.views[i].rejection;
    }
    SKILL_THROW_UNLESS(false, "images: only " << used.size() << " of " << images.size() << " images show the whole "
                                              << PatternText(pattern) << " chessboard, need >= 3" << why.str());
  }

  cv::Matx33d k = cv::Matx33d::eye();
  cv::Mat dist;
  std::vector<cv::Mat> rvecs, tvecs;
  out.rms_px = cv::calibrateCamera(object_points, image_points, size, k, dist, rvecs, tvecs, 0,
                                   cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, DBL_EPSILON));
  dist = dist.reshape(1, 1);
  SKILL_DEMAND(dist.cols == 5 && rvecs.size() == used.size());
  dist.convertTo(dist, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.camera_matrix(r, c) = k(r, c);
  for (int i = 0; i < 5; ++i) out.distortion(i) = dist.at<double>(0, i);
  out.width = size.width;
  out.height = size.height;
  out.used_views = static_cast<int>(used.size());
  for (std::size_t u = 0; u < used.size(); ++u) {
    CalibrationView& v = out.views[used[u]];
    v.used = true;
    v.rms_px = RmsError(object, v.corners, rvecs[u], tvecs[u], k, dist);
    v.camera_T_target = FromRvecTvec(rvecs[u], tvecs[u]);
  }
  SKILL_THROW_UNLESS(out.camera_matrix.allFinite() && out.distortion.allFinite() && std::isfinite(out.rms_px),
                     "images: cv::calibrateCamera returned a non-finite model (views too similar?): K =\n"
                         << out.camera_matrix << "\ndistortion " << out.distortion.transpose());
  return out;
}

TargetPose EstimateTargetPose(const cv::Mat& image, const ChessboardPattern& pattern,
                              const CameraCalibration& intrinsics) {
  pattern.Check();
  SKILL_THROW_UNLESS((pattern.columns + pattern.rows) % 2 == 1,
                     "pattern " << PatternText(pattern) << " looks the same after a half-turn, so its pose is "
                                << "ambiguous; use a board with one odd and one even inner-corner count (e.g. 9x6)");
  SKILL_THROW_UNLESS(!image.empty(), "image is empty");
  CheckImageFormat(image, "image");
  SKILL_THROW_UNLESS(image.cols == intrinsics.width && image.rows == intrinsics.height,
                     "image is " << image.cols << "x" << image.rows << " but the calibration is for "
                                 << intrinsics.width << "x" << intrinsics.height);
  const cv::Mat grey = Grey(image);
  bool found = false;
  std::vector<cv::Point2f> c = Detect(grey, pattern, &found);
  SKILL_THROW_UNLESS(found, "no " << PatternText(pattern) << " chessboard found in the image");

  const int cols = pattern.columns;
  const int n = cols * pattern.rows;
  // Handedness: seen from its printed side, the board's x (along a row) turns clockwise on screen into its y.
  const cv::Point2f ax = c[1] - c[0], ay = c[cols] - c[0];
  if (ax.x * ay.y - ax.y * ay.x < 0.0f) {
    for (int r = 0; r < pattern.rows; ++r) std::reverse(c.begin() + r * cols, c.begin() + (r + 1) * cols);
  }
  // Half-turn: the outer square diagonally beyond corner 0 is the dark one, the one beyond the last corner light.
  const cv::Point2f first = c[0] - 0.5f * (c[1] - c[0]) - 0.5f * (c[cols] - c[0]);
  const cv::Point2f last = c[n - 1] + 0.5f * (c[n - 1] - c[n - 2]) + 0.5f * (c[n - 1] - c[n - 1 - cols]);
  const int radius = std::max(1, static_cast<int>(0.15 * MinCornerSpacing(c, pattern)));
  const double grey_first = MeanGreyAround(grey, first, radius), grey_last = MeanGreyAround(grey, last, radius);
  SKILL_THROW_UNLESS(grey_first >= 0.0 && grey_last >= 0.0,
                     "the board's corner squares fall outside the image (around pixels ("
                         << first.x << ", " << first.y << ") and (" << last.x << ", " << last.y
                         << ")): its orientation cannot be told");
  if (grey_first > grey_last) std::reverse(c.begin(), c.end());

  const std::vector<cv::Point3f> object = ChessboardObjectPoints(pattern);
  const cv::Matx33d k = ToCv(intrinsics.camera_matrix);
  cv::Mat dist(1, 5, CV_64F);
  for (int i = 0; i < 5; ++i) dist.at<double>(0, i) = intrinsics.distortion(i);
  cv::Mat rvec, tvec;
  SKILL_THROW_UNLESS(cv::solvePnP(object, c, k, dist, rvec, tvec, false, cv::SOLVEPNP_IPPE),
                     "solvePnP found no pose for the " << PatternText(pattern) << " chessboard");
  cv::solvePnPRefineLM(object, c, k, dist, rvec, tvec);
  TargetPose out;
  out.camera_T_target = FromRvecTvec(rvec, tvec);
  out.rms_px = RmsError(object, c, rvec, tvec, k, dist);
  out.corners = std::move(c);
  SKILL_THROW_UNLESS(out.camera_T_target.matrix().allFinite() && out.camera_T_target.translation().z() > 0.0,
                     "solvePnP put the chessboard behind the camera or returned non-finite values:\n"
                         << out.camera_T_target.matrix());
  return out;
}

const char* HandEyeMethodName(HandEyeMethod method) {
  switch (method) {
    case HandEyeMethod::kTsai: return "tsai";
    case HandEyeMethod::kPark: return "park";
    case HandEyeMethod::kHoraud: return "horaud";
    case HandEyeMethod::kAndreff: return "andreff";
    case HandEyeMethod::kDaniilidis: return "daniilidis";
  }
  SKILL_DEMAND(false);
  return "";
}

HandEyeMethod ParseHandEyeMethod(const std::string& name) {
  for (HandEyeMethod m : kMethods)
    if (name == HandEyeMethodName(m)) return m;
  SKILL_THROW_UNLESS(false,
                     "hand-eye method must be one of tsai, park, horaud, andreff, daniilidis, got '" << name << "'");
  return HandEyeMethod::kTsai;
}

HandEyeResult CalibrateEyeToHand(const std::vector<HandEyePose>& poses, const HandEyeOptions& options) {
  CheckHandEyeInput(poses, options);

  // Rotation diversity of the robot's relative motions (base-frame axes, as OpenCV forms them for eye-to-hand:
  // A = gripper_T_base_j^-1 * gripper_T_base_i). The axis spread is measured from the largest motion's axis, which
  // is within a factor 2 of the widest pair and linear in the number of motions.
  HandEyeResult out;
  std::vector<Eigen::AngleAxisd> motions;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    for (std::size_t j = i + 1; j < poses.size(); ++j) {
      const Eigen::Matrix3d ra = poses[j].base_T_gripper.linear() * poses[i].base_T_gripper.linear().transpose();
      const Eigen::AngleAxisd a(Eigen::Quaterniond(ra).normalized());
      const double angle_a = a.angle() * kRadToDeg;
      out.motion_angle_mismatch_max_deg =
          std::max(out.motion_angle_mismatch_max_deg, MotionAngleMismatchDeg(poses[i], poses[j]));
      out.largest_motion_deg = std::max(out.largest_motion_deg, angle_a);
      if (angle_a >= options.min_motion_deg) motions.push_back(a);
    }
  }
  SKILL_THROW_UNLESS(!motions.empty(),
                     "poses: the robot barely rotates the board: the largest rotation between two "
                     "poses is "
                         << out.largest_motion_deg << " deg < min_motion_deg " << options.min_motion_deg
                         << " deg; rotate the gripper between stations");
  const auto largest = std::max_element(motions.begin(), motions.end(),
                                        [](const auto& a, const auto& b) { return a.angle() < b.angle(); });
  for (const Eigen::AngleAxisd& m : motions) {
    const double c = std::min(1.0, std::abs(m.axis().dot(largest->axis())));
    out.axis_separation_deg = std::max(out.axis_separation_deg, std::acos(c) * kRadToDeg);
  }
  SKILL_THROW_UNLESS(out.axis_separation_deg >= options.min_axis_separation_deg,
                     "poses: every rotation between poses is about nearly the same axis (largest separation "
                         << out.axis_separation_deg << " deg < min_axis_separation_deg "
                         << options.min_axis_separation_deg << " deg; axis " << largest->axis().transpose()
                         << " in the base frame): the camera pose is not observable. Turn the board about two "
                            "different axes; for a robot that only turns about the vertical (a SCARA) use the SCARA "
                            "solver");

  std::vector<cv::Mat> r_gripper_base, t_gripper_base, r_target_camera, t_target_camera;
  for (const HandEyePose& p : poses) {
    // Eye-to-hand: gripper_T_base goes where OpenCV's eye-in-hand formulation takes base_T_gripper.
    const Eigen::Isometry3d gripper_T_base = p.base_T_gripper.inverse();
    cv::Mat r, t;
    const Eigen::Matrix3d rg = gripper_T_base.linear();
    const Eigen::Vector3d tg = gripper_T_base.translation();
    cv::eigen2cv(rg, r);
    cv::eigen2cv(tg, t);
    r_gripper_base.push_back(r);
    t_gripper_base.push_back(t);
    const Eigen::Matrix3d rc = p.camera_T_target.linear();
    const Eigen::Vector3d tc = p.camera_T_target.translation();
    cv::Mat r2, t2;
    cv::eigen2cv(rc, r2);
    cv::eigen2cv(tc, t2);
    r_target_camera.push_back(r2);
    t_target_camera.push_back(t2);
  }
  cv::Mat r_out, t_out;
  cv::calibrateHandEye(r_gripper_base, t_gripper_base, r_target_camera, t_target_camera, r_out, t_out,
                       ToCv(options.method));
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  cv::cv2eigen(r_out, r);
  cv::cv2eigen(t_out.reshape(1, 3), t);
  SKILL_THROW_UNLESS(r.allFinite() && t.allFinite(), "cv::calibrateHandEye (" << HandEyeMethodName(options.method)
                                                                              << ") returned non-finite values: R =\n"
                                                                              << r << "\nt = " << t.transpose());
  out.base_T_camera.linear() = Orthonormalise(r);
  out.base_T_camera.translation() = t;

  FillResiduals(poses, &out);
  return out;
}

HandEyeResult CalibrateEyeToHandScara(const std::vector<HandEyePose>& poses, double target_z_offset_m,
                                      const HandEyeOptions& options) {
  CheckHandEyeInput(poses, options);
  SKILL_THROW_UNLESS(std::isfinite(target_z_offset_m), "target_z_offset_m must be finite, got " << target_z_offset_m);
  const std::size_t n = poses.size();

  // The robot: R_Ai = Rz(theta_i) * R_A0 with R_A0 the first pose's rotation.
  const Eigen::Matrix3d r_a0 = poses[0].base_T_gripper.linear();
  std::vector<double> theta(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Matrix3d rel = poses[i].base_T_gripper.linear() * r_a0.transpose();
    theta[i] = std::atan2(rel(1, 0), rel(0, 0));
    const double off_axis =
        RotationAngleDeg(Eigen::AngleAxisd(theta[i], Eigen::Vector3d::UnitZ()).matrix().transpose() * rel);
    SKILL_THROW_UNLESS(off_axis <= kScaraAxisToleranceDeg,
                       "poses[" << i
                                << "].base_T_gripper turns about an axis other than the base z relative to poses[0] ("
                                << off_axis << " deg off, tolerance " << kScaraAxisToleranceDeg
                                << " deg): not a SCARA pose; use the general eye-to-hand solver");
  }

  // The base z axis in the camera frame, u: every camera motion is a turn by the robot's angle about it,
  // R_Bj R_Bi^T = R_X^T Rz(theta_j - theta_i) R_X, so its rotation vector is (theta_j - theta_i) u.
  HandEyeResult out;
  Eigen::Vector3d u_sum = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = i + 1; j < n; ++j) {
      const double dtheta = std::remainder(theta[j] - theta[i], 2.0 * core::kPi);
      out.largest_motion_deg = std::max(out.largest_motion_deg, std::abs(dtheta) * kRadToDeg);
      out.motion_angle_mismatch_max_deg =
          std::max(out.motion_angle_mismatch_max_deg, MotionAngleMismatchDeg(poses[i], poses[j]));
      if (std::abs(dtheta) * kRadToDeg < options.min_motion_deg) continue;
      const Eigen::AngleAxisd b(
          Eigen::Quaterniond(poses[j].camera_T_target.linear() * poses[i].camera_T_target.linear().transpose())
              .normalized());
      u_sum += dtheta * b.angle() * b.axis();
    }
  }
  SKILL_THROW_UNLESS(out.largest_motion_deg >= options.min_motion_deg && u_sum.norm() > 0.0,
                     "poses: the robot barely turns the gripper: the largest turn between two poses is "
                         << out.largest_motion_deg << " deg < min_motion_deg " << options.min_motion_deg
                         << " deg; turn the R axis between stations");
  const Eigen::Vector3d u = u_sum.normalized();
  // R_X = Rz(phi) * R_X0, where R_X0 is any rotation taking u to z.
  const Eigen::Matrix3d r_x0 = Eigen::Quaterniond::FromTwoVectors(u, Eigen::Vector3d::UnitZ()).toRotationMatrix();

  // The horizontal part of A_i Y' = X B_i (Y' = [R_A0 | 0] * gripper_T_target), in complex numbers:
  // e^{i theta_i} y - w b_i - x = -a_i, with y, x the horizontal translations of Y' and X, w = e^{i phi}, and b_i
  // the horizontal part of R_X0 t_Bi. Linear least squares in (y, w, x), then |w| = 1 imposed.
  Eigen::MatrixXd m(2 * n, 6);
  Eigen::VectorXd rhs(2 * n);
  std::vector<Eigen::Vector3d> b(n);
  for (std::size_t i = 0; i < n; ++i) {
    b[i] = r_x0 * poses[i].camera_T_target.translation();
    const Eigen::Vector3d& a = poses[i].base_T_gripper.translation();
    const double c = std::cos(theta[i]), s = std::sin(theta[i]);
    m.row(2 * i) << c, -s, -b[i].x(), b[i].y(), -1.0, 0.0;
    m.row(2 * i + 1) << s, c, -b[i].y(), -b[i].x(), 0.0, -1.0;
    rhs(2 * i) = -a.x();
    rhs(2 * i + 1) = -a.y();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(m, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd sv = svd.singularValues();
  SKILL_THROW_UNLESS(sv(5) > kScaraConditionFloor * sv(0),
                     "poses: the gripper positions and turns do not determine the camera's horizontal position and "
                     "heading (singular values "
                         << sv.transpose() << "); move and turn the gripper to several different places");
  const Eigen::VectorXd z = svd.solve(rhs);
  const double phi = std::atan2(z(3), z(2));
  out.base_T_camera.linear() = Eigen::AngleAxisd(phi, Eigen::Vector3d::UnitZ()).matrix() * r_x0;
  // With the heading fixed: e^{i theta_i} y - x = e^{i phi} b_i - a_i, four unknowns.
  Eigen::MatrixXd m2(2 * n, 4);
  Eigen::VectorXd rhs2(2 * n);
  double z_sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d& a = poses[i].base_T_gripper.translation();
    const Eigen::Vector3d wb = out.base_T_camera.linear() * poses[i].camera_T_target.translation();
    const double c = std::cos(theta[i]), s = std::sin(theta[i]);
    m2.row(2 * i) << c, -s, -1.0, 0.0;
    m2.row(2 * i + 1) << s, c, 0.0, -1.0;
    rhs2(2 * i) = wb.x() - a.x();
    rhs2(2 * i + 1) = wb.y() - a.y();
    // Vertical part: target_z_offset + a_i.z = (R_X t_Bi).z + t_X.z.
    z_sum += target_z_offset_m + a.z() - wb.z();
  }
  const Eigen::Vector4d z2 = m2.colPivHouseholderQr().solve(rhs2);
  out.base_T_camera.translation() = Eigen::Vector3d(z2(2), z2(3), z_sum / static_cast<double>(n));
  SKILL_THROW_UNLESS(out.base_T_camera.matrix().allFinite(), "the SCARA hand-eye solution is not finite:\n"
                                                                 << out.base_T_camera.matrix());
  FillResiduals(poses, &out);
  return out;
}

TablePlane EstimateTablePlane(const cv::Mat& image, const ChessboardPattern& pattern,
                              const CameraCalibration& calibration, double board_thickness_m) {
  SKILL_THROW_UNLESS(std::isfinite(board_thickness_m) && board_thickness_m >= 0.0,
                     "board_thickness_m must be finite and >= 0, got " << board_thickness_m);
  const TargetPose pose = EstimateTargetPose(image, pattern, calibration);
  const Eigen::Isometry3d base_T_target = calibration.base_T_camera * pose.camera_T_target;
  const Eigen::Vector3d centre_target(0.5 * (pattern.columns - 1) * pattern.square_m,
                                      0.5 * (pattern.rows - 1) * pattern.square_m, 0.0);
  TablePlane out;
  out.board_centre_base = base_T_target * centre_target;
  out.table_z = out.board_centre_base.z() - board_thickness_m;
  const double cz = std::min(1.0, std::abs(base_T_target.linear().col(2).z()));
  out.board_tilt_deg = std::acos(cz) * kRadToDeg;
  out.rms_px = pose.rms_px;
  return out;
}

}  // namespace skill::learning
