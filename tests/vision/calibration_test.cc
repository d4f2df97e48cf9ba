#include "vision/calibration.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/angles.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::ExpectThrowNaming;
using skill::testing::MatrixNear;

constexpr double kDeg = core::kPi / 180.0;

const std::vector<std::string>& ChessboardFiles() {
  static const std::vector<std::string> files = [] {
    std::vector<std::string> f;
    for (int i : {1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14}) {
      char name[64];
      std::snprintf(name, sizeof name, "/chessboard/left%02d.jpg", i);
      f.push_back(std::string(SKILL_TEST_DATA_DIR) + name);
    }
    return f;
  }();
  return files;
}

std::vector<cv::Mat> ChessboardPhotos() {
  std::vector<cv::Mat> images;
  for (const std::string& f : ChessboardFiles()) {
    images.push_back(cv::imread(f, cv::IMREAD_GRAYSCALE));
    EXPECT_FALSE(images.back().empty()) << f;
  }
  return images;
}

Eigen::Isometry3d Pose(const Eigen::Vector3d& rotation_vector, const Eigen::Vector3d& t) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  if (rotation_vector.norm() > 0.0)
    p.linear() = Eigen::AngleAxisd(rotation_vector.norm(), rotation_vector.normalized()).matrix();
  p.translation() = t;
  return p;
}

// Box-filtered (over one pixel's footprint of width w, in squares) value of the +-1 parity of floor(x): the
// anti-aliased edge without supersampling.
double FilteredParity(double x, double w) {
  const double n = std::floor(x);
  const double parity = (static_cast<long>(n) % 2 == 0) ? 1.0 : -1.0;
  const double d = std::min(x - n, n + 1.0 - x);  // distance to the nearest edge, squares
  return parity * std::min(1.0, 2.0 * d / w);
}

// Box-filtered indicator of lo <= x <= hi.
double FilteredInside(double x, double lo, double hi, double w) {
  const double d = std::min(x - lo, hi - x);
  return std::clamp(0.5 + d / w, 0.0, 1.0);
}

// Renders `pattern` seen from a distortion-free camera `k` at camera_T_target, grey on a white background,
// anti-aliased analytically and blurred slightly like a lens. The outer square beyond the first corner (board
// square (-1, -1)) is dark: the convention EstimateTargetPose settles on.
cv::Mat RenderBoard(const Eigen::Matrix3d& k, const Eigen::Isometry3d& camera_T_target, const ChessboardPattern& p,
                    cv::Size size) {
  Eigen::Matrix3d h;
  h.col(0) = camera_T_target.linear().col(0);
  h.col(1) = camera_T_target.linear().col(1);
  h.col(2) = camera_T_target.translation();
  const Eigen::Matrix3d pixel_to_board = (k * h).inverse();
  auto board = [&](double u, double v) {
    const Eigen::Vector3d b = pixel_to_board * Eigen::Vector3d(u, v, 1.0);
    return Eigen::Vector2d(b.x() / b.z() / p.square_m, b.y() / b.z() / p.square_m);
  };
  cv::Mat image(size, CV_8UC1);
  for (int v = 0; v < size.height; ++v) {
    for (int u = 0; u < size.width; ++u) {
      const Eigen::Vector2d b = board(u, v);
      const Eigen::Vector2d du = board(u + 0.5, v) - board(u - 0.5, v), dv = board(u, v + 0.5) - board(u, v - 0.5);
      const double wx = std::abs(du.x()) + std::abs(dv.x()), wy = std::abs(du.y()) + std::abs(dv.y());
      const double checker = FilteredParity(b.x(), wx) * FilteredParity(b.y(), wy);  // +1 dark, -1 light
      const double inside = FilteredInside(b.x(), -1.0, p.columns, wx) * FilteredInside(b.y(), -1.0, p.rows, wy);
      const double level = inside * (130.0 - 105.0 * checker) + (1.0 - inside) * 235.0;
      image.at<std::uint8_t>(v, u) = cv::saturate_cast<std::uint8_t>(level);
    }
  }
  cv::GaussianBlur(image, image, cv::Size(0, 0), 0.7);
  return image;
}

// A 640 x 480 camera without distortion, for the rendered scenes.
CameraCalibration SyntheticCamera() {
  CameraCalibration c;
  c.width = 640;
  c.height = 480;
  c.camera_matrix << 520.0, 0.0, 319.5, 0.0, 520.0, 239.5, 0.0, 0.0, 1.0;
  return c;
}

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(Eigen::Quaterniond(a.transpose() * b).normalized()).angle() / kDeg;
}

// Verifies that OpenCV's 13 real 9x6 chessboard photos calibrate with a sub-pixel reprojection error and
// plausible intrinsics for a 640 x 480 camera (fx, fy ~ 530 px, principal point near the centre).
TEST(CalibrateCameraFromChessboardsTest, RealPhotosCalibrate) {
  const std::vector<cv::Mat> images = ChessboardPhotos();
  const CameraIntrinsics r = CalibrateCameraFromChessboards(images, ChessboardPattern{9, 6, 0.025});
  EXPECT_EQ(r.width, 640);
  EXPECT_EQ(r.height, 480);
  EXPECT_EQ(r.used_views, 13);
  ASSERT_EQ(r.views.size(), 13u);
  EXPECT_LT(r.rms_px, 1.0);
  EXPECT_GT(r.rms_px, 0.0);
  const Eigen::Matrix3d& k = r.camera_matrix;
  EXPECT_NEAR(k(0, 0), 530.0, 30.0);
  EXPECT_NEAR(k(1, 1), 530.0, 30.0);
  EXPECT_NEAR(k(0, 2), 320.0, 40.0);
  EXPECT_NEAR(k(1, 2), 240.0, 40.0);
  EXPECT_EQ(k(0, 1), 0.0);
  double worst_view = 0.0;
  for (const CalibrationView& v : r.views) {
    EXPECT_TRUE(v.used) << v.rejection;
    EXPECT_EQ(v.corners.size(), 54u);
    EXPECT_GT(v.camera_T_target.translation().z(), 0.0);  // the board is in front of the camera
    worst_view = std::max(worst_view, v.rms_px);
  }
  EXPECT_LT(worst_view, 1.0);
  EXPECT_NO_THROW(r.ToCalibration().CheckInvariants());
  std::printf(
      "[measured] 13 real views: RMS %.4f px, worst view %.4f px, fx %.2f fy %.2f cx %.2f cy %.2f, "
      "k1 %.4f k2 %.4f p1 %.5f p2 %.5f k3 %.4f\n",
      r.rms_px, worst_view, k(0, 0), k(1, 1), k(0, 2), k(1, 2), r.distortion(0), r.distortion(1), r.distortion(2),
      r.distortion(3), r.distortion(4));
}

// Verifies that views without a board, empty views and (with expected_size) views of another size are rejected
// with their reasons and the remaining views still calibrate.
TEST(CalibrateCameraFromChessboardsTest, RejectsViewsWithReasons) {
  std::vector<cv::Mat> images = ChessboardPhotos();
  images.resize(5);
  images.push_back(cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)));  // no board
  images.push_back(cv::Mat());                                    // empty
  cv::Mat small;
  cv::resize(images[0], small, cv::Size(320, 240));
  images.push_back(small);
  CameraCalibrationOptions options;
  options.expected_size = cv::Size(640, 480);
  const CameraIntrinsics r = CalibrateCameraFromChessboards(images, ChessboardPattern{9, 6, 0.025}, options);
  EXPECT_EQ(r.used_views, 5);
  EXPECT_FALSE(r.views[5].used);
  EXPECT_EQ(r.views[5].rejection, "no 9x6 chessboard found");
  EXPECT_EQ(r.views[6].rejection, "empty image");
  EXPECT_EQ(r.views[7].rejection, "wrong size 320x240, expected 640x480");
  EXPECT_LT(r.rms_px, 1.0);

  // A 7x6 pattern is not in these photos (the detector wants exactly the given inner-corner count).
  const std::vector<cv::Mat> three(images.begin(), images.begin() + 3);
  ExpectThrowNaming(
      [&] {
        CalibrateCameraFromChessboards(three, ChessboardPattern{7, 5, 0.025});
      },
      "only 0 of 3 images show the whole 7x5 chessboard, need >= 3; image #0: no 7x5 chessboard found");
}

// Verifies that the calibration's argument errors throw with the argument and value named.
TEST(CalibrateCameraFromChessboardsTest, BadArgumentsThrowNamingThem) {
  const ChessboardPattern p{9, 6, 0.025};
  ExpectThrowNaming([&] { CalibrateCameraFromChessboards({}, p); }, "images: no images given");
  std::vector<cv::Mat> images = ChessboardPhotos();
  ExpectThrowNaming(
      [&] {
        CalibrateCameraFromChessboards(images, ChessboardPattern{1, 6, 0.025});
      },
      "pattern must have >= 2 inner corners each way, got 1x6");
  ExpectThrowNaming(
      [&] {
        CalibrateCameraFromChessboards(images, ChessboardPattern{9, 6, 0.0});
      },
      "pattern square size must be finite and > 0 m, got 0");
  ExpectThrowNaming(
      [&] {
        CalibrateCameraFromChessboards(images, ChessboardPattern{9, 6, std::numeric_limits<double>::quiet_NaN()});
      },
      "square size must be finite");
  std::vector<cv::Mat> mixed = images;
  cv::resize(images[0], mixed[3], cv::Size(320, 240));
  CameraCalibrationOptions named;
  named.image_names = {"a.jpg", "b.jpg", "c.jpg", "d.jpg"};
  ExpectThrowNaming([&] { CalibrateCameraFromChessboards(mixed, p, named); },
                    "images: differing sizes: d.jpg is 320x240, earlier images are 640x480");
  const std::vector<cv::Mat> two(images.begin(), images.begin() + 2);
  ExpectThrowNaming([&] { CalibrateCameraFromChessboards(two, p); }, "only 2 of 2 images");
  std::vector<cv::Mat> floats = images;
  images[0].convertTo(floats[0], CV_32F);
  ExpectThrowNaming([&] { CalibrateCameraFromChessboards(floats, p); }, "image #0: image must be 8-bit");
}

// Verifies that the detector finds all 54 corners of a real photo in object-point order, and reports a blank
// image as no board.
TEST(DetectChessboardTest, FindsCornersOrNothing) {
  const cv::Mat photo = cv::imread(ChessboardFiles()[0], cv::IMREAD_COLOR);
  const auto corners = DetectChessboard(photo, ChessboardPattern{9, 6, 0.025});
  ASSERT_TRUE(corners.has_value());
  EXPECT_EQ(corners->size(), 54u);
  EXPECT_FALSE(
      DetectChessboard(cv::Mat(480, 640, CV_8UC3, cv::Scalar(200, 200, 200)), ChessboardPattern{}).has_value());
  ExpectThrowNaming([] { DetectChessboard(cv::Mat(), ChessboardPattern{}); }, "image is empty");
  const std::vector<cv::Point3f> object = ChessboardObjectPoints(ChessboardPattern{9, 6, 0.03});
  ASSERT_EQ(object.size(), 54u);
  EXPECT_FLOAT_EQ(object[10].x, 0.03f);  // row 1, column 1
  EXPECT_FLOAT_EQ(object[10].y, 0.03f);
  EXPECT_FLOAT_EQ(object[53].x, 0.24f);
  EXPECT_FLOAT_EQ(object[53].y, 0.15f);
}

// Verifies that the board pose recovered from rendered images matches the pose it was rendered at, including a
// board turned by a half-turn in its plane (whose corners the detector may list from the other end).
TEST(EstimateTargetPoseTest, RecoversRenderedPosesWithOneOrientation) {
  const CameraCalibration camera = SyntheticCamera();
  const ChessboardPattern p{9, 6, 0.025};
  // The board centre is at (0.1, 0.0625) in its own frame; place that in front of the camera.
  const Eigen::Vector3d centre(0.1, 0.0625, 0.0);
  double worst_mm = 0.0, worst_deg = 0.0;
  for (double spin : {0.0, 90.0, 180.0, 250.0}) {
    for (const Eigen::Vector3d& tilt : {Eigen::Vector3d(0.0, 0.0, 0.0), Eigen::Vector3d(0.35, -0.2, 0.0)}) {
      Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
      pose.linear() = (Eigen::AngleAxisd(tilt.norm(), tilt.norm() > 0 ? tilt.normalized() : Eigen::Vector3d::UnitX()) *
                       Eigen::AngleAxisd(spin * kDeg, Eigen::Vector3d::UnitZ()))
                          .matrix();
      pose.translation() = Eigen::Vector3d(0.02, -0.01, 0.55) - pose.linear() * centre;
      const cv::Mat image = RenderBoard(camera.camera_matrix, pose, p, cv::Size(640, 480));
      const TargetPose got = EstimateTargetPose(image, p, camera);
      const double mm = 1000.0 * (got.camera_T_target.translation() - pose.translation()).norm();
      const double deg = AngleDeg(got.camera_T_target.linear(), pose.linear());
      EXPECT_LT(mm, 2.0) << "spin " << spin << " tilt " << tilt.transpose();
      EXPECT_LT(deg, 0.3) << "spin " << spin << " tilt " << tilt.transpose();
      EXPECT_LT(got.rms_px, 0.2);
      worst_mm = std::max(worst_mm, mm);
      worst_deg = std::max(worst_deg, deg);
    }
  }
  std::printf("[measured] board poses from 8 rendered 640x480 views at 0.55 m: worst %.3f mm %.3f deg\n", worst_mm,
              worst_deg);
}

// Verifies the pose helper's refusals: a half-turn-symmetric pattern, an image of the wrong size, no board.
TEST(EstimateTargetPoseTest, RefusesAmbiguousOrMismatchedInput) {
  const CameraCalibration camera = SyntheticCamera();
  const cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(200));
  ExpectThrowNaming(
      [&] {
        EstimateTargetPose(blank, ChessboardPattern{8, 6, 0.025}, camera);
      },
      "pattern 8x6 looks the same after a half-turn");
  ExpectThrowNaming(
      [&] { EstimateTargetPose(cv::Mat(240, 320, CV_8UC1, cv::Scalar(200)), ChessboardPattern{}, camera); },
      "image is 320x240 but the calibration is for 640x480");
  ExpectThrowNaming([&] { EstimateTargetPose(blank, ChessboardPattern{}, camera); },
                    "no 9x6 chessboard found in the image");
}

struct HandEyeScene {
  Eigen::Isometry3d base_T_camera;
  Eigen::Isometry3d gripper_T_target;
  std::vector<HandEyePose> poses;
};

// A camera 1 m over the cell looking down (slightly tilted), a board hanging 12 cm under the flange, and `count`
// seeded robot poses with rotations of up to ~35 deg about random axes. camera_T_target is exact, or perturbed by
// Gaussian noise of sigma_mm per axis and sigma_deg about a random axis.
HandEyeScene MakeHandEyeScene(int count, std::uint64_t seed, double sigma_mm, double sigma_deg) {
  HandEyeScene s;
  s.base_T_camera = Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d(0.28, 0.03, 1.0)) *
                    Pose(Eigen::Vector3d(0.05, -0.03, 1.2), Eigen::Vector3d::Zero());
  s.gripper_T_target = Pose(Eigen::Vector3d(0.1, 0.2, -0.4), Eigen::Vector3d(0.01, -0.02, 0.12));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0.15, 0.35), uy(-0.15, 0.15), uz(0.25, 0.45), ur(-0.6, 0.6);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int i = 0; i < count; ++i) {
    HandEyePose p;
    p.base_T_gripper = Pose(Eigen::Vector3d(ur(rng), ur(rng), ur(rng)), Eigen::Vector3d(ux(rng), uy(rng), uz(rng)));
    p.camera_T_target = s.base_T_camera.inverse() * p.base_T_gripper * s.gripper_T_target;
    if (sigma_mm > 0.0 || sigma_deg > 0.0) {
      const Eigen::Vector3d axis = Eigen::Vector3d(noise(rng), noise(rng), noise(rng)).normalized();
      const Eigen::Vector3d dt(noise(rng), noise(rng), noise(rng));
      p.camera_T_target = Pose(axis * sigma_deg * kDeg * noise(rng), dt * sigma_mm * 1e-3) * p.camera_T_target;
    }
    s.poses.push_back(p);
  }
  return s;
}

// Verifies that every solver recovers base_T_camera from exact synthetic poses to ~1e-6, with residuals ~0 and the
// chordal mean of gripper_T_target equal to the truth.
TEST(CalibrateEyeToHandTest, ExactRoundTripEveryMethod) {
  const HandEyeScene s = MakeHandEyeScene(12, 11, 0.0, 0.0);
  for (HandEyeMethod m : {HandEyeMethod::kTsai, HandEyeMethod::kPark, HandEyeMethod::kHoraud, HandEyeMethod::kAndreff,
                          HandEyeMethod::kDaniilidis}) {
    HandEyeOptions o;
    o.method = m;
    const HandEyeResult r = CalibrateEyeToHand(s.poses, o);
    EXPECT_TRUE(MatrixNear(r.base_T_camera.matrix(), s.base_T_camera.matrix(), 1e-6)) << HandEyeMethodName(m);
    EXPECT_TRUE(MatrixNear(r.gripper_T_target.matrix(), s.gripper_T_target.matrix(), 1e-6)) << HandEyeMethodName(m);
    EXPECT_LT(r.position_max_mm, 1e-3) << HandEyeMethodName(m);
    EXPECT_LT(r.angle_max_deg, 1e-4) << HandEyeMethodName(m);
    EXPECT_LT(r.motion_angle_mismatch_max_deg, 1e-6);
    EXPECT_EQ(r.position_error_mm.size(), 12u);
    const double mm = 1000.0 * (r.base_T_camera.translation() - s.base_T_camera.translation()).norm();
    std::printf("[measured] exact poses, %-10s: base_T_camera error %.3g mm %.3g deg\n", HandEyeMethodName(m), mm,
                AngleDeg(r.base_T_camera.linear(), s.base_T_camera.linear()));
  }
}

// Verifies that with PnP-like noise on camera_T_target (0.2 mm, 0.02 deg) base_T_camera comes back within 1 mm and
// 0.1 deg, and the residuals report a spread of the order of the noise.
TEST(CalibrateEyeToHandTest, NoisyRoundTrip) {
  const HandEyeScene s = MakeHandEyeScene(15, 5, 0.2, 0.02);
  for (HandEyeMethod m : {HandEyeMethod::kTsai, HandEyeMethod::kPark, HandEyeMethod::kDaniilidis}) {
    HandEyeOptions o;
    o.method = m;
    const HandEyeResult r = CalibrateEyeToHand(s.poses, o);
    const double mm = 1000.0 * (r.base_T_camera.translation() - s.base_T_camera.translation()).norm();
    const double deg = AngleDeg(r.base_T_camera.linear(), s.base_T_camera.linear());
    EXPECT_LT(mm, 1.0) << HandEyeMethodName(m);
    EXPECT_LT(deg, 0.1) << HandEyeMethodName(m);
    EXPECT_GT(r.position_rms_mm, 0.01);
    EXPECT_LT(r.position_rms_mm, 2.0);
    EXPECT_LT(r.angle_rms_deg, 0.2);
    EXPECT_LT(r.motion_angle_mismatch_max_deg, 0.2);
    std::printf(
        "[measured] noisy poses (0.2 mm, 0.02 deg), %-10s: base_T_camera error %.3f mm %.4f deg; residual "
        "rms %.3f mm %.4f deg, max %.3f mm %.4f deg\n",
        HandEyeMethodName(m), mm, deg, r.position_rms_mm, r.angle_rms_deg, r.position_max_mm, r.angle_max_deg);
  }
}

// Verifies that wrong inputs show in the figures rather than as a quiet wrong answer: inverted camera poses
// (target_T_camera passed by mistake) give large residuals, mispaired poses a motion-angle mismatch.
TEST(CalibrateEyeToHandTest, WrongInputsShowInResiduals) {
  HandEyeScene s = MakeHandEyeScene(12, 11, 0.0, 0.0);
  std::vector<HandEyePose> inverted = s.poses;
  for (HandEyePose& p : inverted) p.camera_T_target = p.camera_T_target.inverse();
  const HandEyeResult r = CalibrateEyeToHand(inverted);
  EXPECT_GT(r.position_rms_mm, 10.0);
  std::vector<HandEyePose> mispaired = s.poses;
  std::swap(mispaired[3].camera_T_target, mispaired[7].camera_T_target);
  const HandEyeResult m = CalibrateEyeToHand(mispaired);
  EXPECT_GT(m.motion_angle_mismatch_max_deg, 1.0);
  EXPECT_GT(m.position_max_mm, 10.0);
}

// Verifies that degenerate or malformed inputs throw with the pose index, field or reason named.
TEST(CalibrateEyeToHandTest, DegenerateInputsThrow) {
  const HandEyeScene s = MakeHandEyeScene(10, 3, 0.0, 0.0);
  ExpectThrowNaming([&] { CalibrateEyeToHand({s.poses[0], s.poses[1]}); }, "needs >= 3 poses, got 2");

  std::vector<HandEyePose> bad = s.poses;
  bad[4].base_T_gripper.matrix()(0, 3) = std::numeric_limits<double>::quiet_NaN();
  ExpectThrowNaming([&] { CalibrateEyeToHand(bad); }, "poses[4].base_T_gripper must be finite");
  bad = s.poses;
  bad[2].camera_T_target.matrix()(0, 0) *= 1.01;
  ExpectThrowNaming([&] { CalibrateEyeToHand(bad); }, "poses[2].camera_T_target rotation must be orthonormal");
  bad = s.poses;
  bad[1].base_T_gripper.matrix()(3, 0) = 0.5;
  ExpectThrowNaming([&] { CalibrateEyeToHand(bad); }, "poses[1].base_T_gripper last row must be (0 0 0 1)");
  bad = s.poses;
  bad[3].camera_T_target.linear() = -bad[3].camera_T_target.linear();  // orthonormal, but a reflection
  ExpectThrowNaming([&] { CalibrateEyeToHand(bad); }, "poses[3].camera_T_target rotation must have determinant +1");

  // Pure translations: nothing turns.
  std::vector<HandEyePose> translations;
  for (int i = 0; i < 6; ++i) {
    HandEyePose p;
    p.base_T_gripper = Pose(Eigen::Vector3d(0.1, 0.0, 0.0), Eigen::Vector3d(0.2 + 0.02 * i, 0.01 * i * i, 0.3));
    p.camera_T_target = s.base_T_camera.inverse() * p.base_T_gripper * s.gripper_T_target;
    translations.push_back(p);
  }
  ExpectThrowNaming([&] { CalibrateEyeToHand(translations); }, "the robot barely rotates the board");

  // A SCARA: every rotation is about the base z axis.
  std::vector<HandEyePose> scara;
  for (int i = 0; i < 8; ++i) {
    HandEyePose p;
    p.base_T_gripper =
        Pose(Eigen::Vector3d(0.0, 0.0, -1.0 + 0.3 * i), Eigen::Vector3d(0.2 + 0.01 * i, 0.1 - 0.03 * i, 0.3));
    p.camera_T_target = s.base_T_camera.inverse() * p.base_T_gripper * s.gripper_T_target;
    scara.push_back(p);
  }
  ExpectThrowNaming([&] { CalibrateEyeToHand(scara); }, "every rotation between poses is about nearly the same axis");

  HandEyeOptions o;
  o.min_motion_deg = -1.0;
  ExpectThrowNaming([&] { CalibrateEyeToHand(s.poses, o); }, "min_motion_deg must be finite and >= 0, got -1");
}

// A SCARA cell: the gripper's z points down (a half-turn about base x) and turns only about the base z; the board
// hangs 9 cm below the gripper origin, tilted by 20 deg so that it is not parallel to anything.
HandEyeScene MakeScaraScene(int count, std::uint64_t seed, double sigma_mm, double sigma_deg) {
  HandEyeScene s;
  s.base_T_camera = Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d(0.26, -0.02, 0.95)) *
                    Pose(Eigen::Vector3d(0.04, 0.06, -0.5), Eigen::Vector3d::Zero());
  // Under the flipped gripper, +z of the gripper is down: the board origin 9 cm below is at gripper z = +0.09.
  s.gripper_T_target = Pose(Eigen::Vector3d(0.35, 0.0, 0.3), Eigen::Vector3d(0.02, 0.01, 0.09));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0.12, 0.38), uy(-0.2, 0.2), uz(0.05, 0.2), ut(-2.5, 2.5);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int i = 0; i < count; ++i) {
    HandEyePose p;
    p.base_T_gripper = Pose(Eigen::Vector3d(0.0, 0.0, ut(rng)), Eigen::Vector3d(ux(rng), uy(rng), uz(rng))) *
                       Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d::Zero());
    p.camera_T_target = s.base_T_camera.inverse() * p.base_T_gripper * s.gripper_T_target;
    if (sigma_mm > 0.0 || sigma_deg > 0.0) {
      const Eigen::Vector3d axis = Eigen::Vector3d(noise(rng), noise(rng), noise(rng)).normalized();
      const Eigen::Vector3d dt(noise(rng), noise(rng), noise(rng));
      p.camera_T_target = Pose(axis * sigma_deg * kDeg * noise(rng), dt * sigma_mm * 1e-3) * p.camera_T_target;
    }
    s.poses.push_back(p);
  }
  return s;
}

// Verifies that the SCARA solver recovers base_T_camera from exact SCARA poses to ~1e-6 given the board's vertical
// offset, that the general solver refuses the same poses, and that an error in the offset moves only the camera
// height, one for one.
TEST(CalibrateEyeToHandScaraTest, ExactRoundTrip) {
  const HandEyeScene s = MakeScaraScene(12, 21, 0.0, 0.0);
  const double offset = -0.09;  // the board origin is 9 cm below the gripper origin
  EXPECT_NEAR(
      (s.poses[0].base_T_gripper * s.gripper_T_target).translation().z() - s.poses[0].base_T_gripper.translation().z(),
      offset, 1e-12);
  const HandEyeResult r = CalibrateEyeToHandScara(s.poses, offset);
  EXPECT_TRUE(MatrixNear(r.base_T_camera.matrix(), s.base_T_camera.matrix(), 1e-6));
  EXPECT_TRUE(MatrixNear(r.gripper_T_target.matrix(), s.gripper_T_target.matrix(), 1e-6));
  EXPECT_LT(r.position_max_mm, 1e-3);
  ExpectThrowNaming([&] { CalibrateEyeToHand(s.poses); }, "every rotation between poses is about nearly the same axis");

  const HandEyeResult shifted = CalibrateEyeToHandScara(s.poses, offset + 0.004);
  Eigen::Isometry3d expected = s.base_T_camera;
  expected.translation().z() += 0.004;
  EXPECT_TRUE(MatrixNear(shifted.base_T_camera.matrix(), expected.matrix(), 1e-6));
  EXPECT_LT(shifted.position_max_mm, 1e-3);  // the height is invisible to the residuals: that is why it is an input
  std::printf("[measured] exact SCARA poses: base_T_camera error %.3g mm %.3g deg\n",
              1000.0 * (r.base_T_camera.translation() - s.base_T_camera.translation()).norm(),
              AngleDeg(r.base_T_camera.linear(), s.base_T_camera.linear()));
}

// Verifies the SCARA solver under PnP-like noise (0.2 mm, 0.02 deg): within 1 mm and 0.1 deg.
TEST(CalibrateEyeToHandScaraTest, NoisyRoundTrip) {
  const HandEyeScene s = MakeScaraScene(15, 8, 0.2, 0.02);
  const HandEyeResult r = CalibrateEyeToHandScara(s.poses, -0.09);
  const double mm = 1000.0 * (r.base_T_camera.translation() - s.base_T_camera.translation()).norm();
  const double deg = AngleDeg(r.base_T_camera.linear(), s.base_T_camera.linear());
  EXPECT_LT(mm, 1.0);
  EXPECT_LT(deg, 0.1);
  EXPECT_LT(r.position_rms_mm, 2.0);
  std::printf(
      "[measured] noisy SCARA poses (0.2 mm, 0.02 deg): base_T_camera error %.3f mm %.4f deg; residual rms "
      "%.3f mm %.4f deg\n",
      mm, deg, r.position_rms_mm, r.angle_rms_deg);
}

// Verifies the SCARA solver's refusals: a pose that tilts the gripper, no turn, a non-finite offset.
TEST(CalibrateEyeToHandScaraTest, RefusesNonScaraOrDegenerateInput) {
  const HandEyeScene s = MakeScaraScene(8, 2, 0.0, 0.0);
  std::vector<HandEyePose> tilted = s.poses;
  tilted[5].base_T_gripper = tilted[5].base_T_gripper * Pose(Eigen::Vector3d(0.05, 0.0, 0.0), Eigen::Vector3d::Zero());
  ExpectThrowNaming([&] { CalibrateEyeToHandScara(tilted, -0.09); },
                    "poses[5].base_T_gripper turns about an axis other than the base z");
  std::vector<HandEyePose> still;
  for (int i = 0; i < 5; ++i) {
    HandEyePose p;
    p.base_T_gripper = Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d(0.2 + 0.03 * i, 0.01 * i, 0.1));
    p.camera_T_target = s.base_T_camera.inverse() * p.base_T_gripper * s.gripper_T_target;
    still.push_back(p);
  }
  ExpectThrowNaming([&] { CalibrateEyeToHandScara(still, -0.09); }, "the robot barely turns the gripper");
  ExpectThrowNaming([&] { CalibrateEyeToHandScara(s.poses, std::numeric_limits<double>::infinity()); },
                    "target_z_offset_m must be finite");
}

// Verifies the method names used on the command line.
TEST(CalibrateEyeToHandTest, MethodNames) {
  for (HandEyeMethod m : {HandEyeMethod::kTsai, HandEyeMethod::kPark, HandEyeMethod::kHoraud, HandEyeMethod::kAndreff,
                          HandEyeMethod::kDaniilidis}) {
    EXPECT_EQ(ParseHandEyeMethod(HandEyeMethodName(m)), m);
  }
  ExpectThrowNaming([] { ParseHandEyeMethod("TSAI"); }, "got 'TSAI'");
}

// Verifies that the table height comes from a rendered board lying on the table under a known base_T_camera, with
// the board thickness subtracted and the tilt ~0.
TEST(EstimateTablePlaneTest, RecoversTableHeight) {
  CameraCalibration c = SyntheticCamera();
  // 0.9 m above a table at z = -0.02, looking down with a 10 deg tilt.
  c.base_T_camera = Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d(0.3, 0.0, 0.88)) *
                    Pose(Eigen::Vector3d(0.17, 0.0, 0.0), Eigen::Vector3d::Zero());
  const double table_z = -0.02, thickness = 0.004;
  const ChessboardPattern p{9, 6, 0.025};
  // The board lies printed side up: its z (into the board) points down the base z.
  Eigen::Isometry3d base_T_target =
      Pose(Eigen::Vector3d(core::kPi, 0.0, 0.0), Eigen::Vector3d(0.35, 0.05, table_z + thickness));
  base_T_target = base_T_target * Pose(Eigen::Vector3d(0.0, 0.0, 0.7), Eigen::Vector3d::Zero());
  const Eigen::Isometry3d camera_T_target = c.base_T_camera.inverse() * base_T_target;
  const cv::Mat image = RenderBoard(c.camera_matrix, camera_T_target, p, cv::Size(640, 480));
  const TablePlane plane = EstimateTablePlane(image, p, c, thickness);
  EXPECT_NEAR(plane.table_z, table_z, 1e-3);
  EXPECT_LT(plane.board_tilt_deg, 0.3);
  EXPECT_LT(plane.rms_px, 0.2);
  const Eigen::Vector3d centre = base_T_target * Eigen::Vector3d(0.1, 0.0625, 0.0);
  EXPECT_LT((plane.board_centre_base - centre).norm(), 2e-3);
  std::printf("[measured] table_z from a rendered board: error %.3f mm, tilt %.3f deg\n",
              1000.0 * (plane.table_z - table_z), plane.board_tilt_deg);
  ExpectThrowNaming([&] { EstimateTablePlane(image, p, c, -0.001); }, "board_thickness_m must be finite and >= 0");
}

}  // namespace
}  // namespace skill::learning
