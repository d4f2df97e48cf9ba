#include "vision/camera.h"

#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "core/error.h"
#include "sim/cell.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::ExpectThrowNaming;
using skill::testing::MatrixNear;
using skill::sim::TopDownKinectCalibration;

constexpr double kDeg = core::kPi / 180.0;

Eigen::Matrix<double, 5, 1> RealisticDistortion() {
  Eigen::Matrix<double, 5, 1> d;
  d << 0.1, -0.05, 1e-3, -5e-4, 0.01;  // k1 k2 p1 p2 k3
  return d;
}

// The top-down camera tilted by `tilt` about its own x axis, which swings the optical axis towards base +x.
CameraCalibration Tilted(double tilt, double x_camera, double height_m) {
  CameraCalibration c = TopDownKinectCalibration(x_camera, 0.0, height_m);
  c.base_T_camera.linear() = c.base_T_camera.linear() * Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()).matrix();
  return c;
}

bool InImage(const CameraCalibration& c, const Eigen::Vector2d& px) {
  return px.x() >= 0.0 && px.x() <= c.width - 1 && px.y() >= 0.0 && px.y() <= c.height - 1;
}

bool InFront(const CameraCalibration& c, const Eigen::Vector3d& p) { return (c.base_T_camera.inverse() * p).z() > 0.0; }

// Projects seeded random points of the plane z = table_z + h (h random in [0, max_height]) in the box
// [x_lo, x_hi] x [y_lo, y_hi], back-projects the pixels that fall in the image, and returns the largest
// position error; `accepted` counts the points that were in view.
double MaxRoundTripError(const CameraCalibration& c, double x_lo, double x_hi, double y_lo, double y_hi,
                         double max_height, int* accepted) {
  std::mt19937_64 rng(skill::testing::PropertySeed(7));
  std::uniform_real_distribution<double> ux(x_lo, x_hi), uy(y_lo, y_hi), uh(0.0, max_height);
  const int count = skill::testing::PropertyCount(300);
  double worst = 0.0;
  *accepted = 0;
  for (int i = 0; i < count; ++i) {
    const double h = uh(rng);
    const Eigen::Vector3d p(ux(rng), uy(rng), c.table_z + h);
    if (!InFront(c, p)) continue;
    const Eigen::Vector2d px = ProjectToPixel(c, p);
    if (!InImage(c, px)) continue;
    ++*accepted;
    const double err = (PixelToTable(c, px, h) - p).norm();
    EXPECT_LT(err, 1e-6) << "point " << p.transpose() << " pixel " << px.transpose();
    worst = std::max(worst, err);
  }
  return worst;
}

// Verifies the closed-form geometry of the top-down camera: the principal point maps straight below it, and
// a base-frame offset (dx, dy) on the table moves the pixel by f / h * (-dy, -dx).
TEST(CameraTest, TopDownCameraMatchesClosedForm) {
  const double x0 = 0.3, y0 = -0.1, h = 1.2, tz = 0.05;
  const CameraCalibration c = TopDownKinectCalibration(x0, y0, h, tz);
  EXPECT_NO_THROW(c.CheckInvariants());
  const Eigen::Vector2d principal(c.camera_matrix(0, 2), c.camera_matrix(1, 2));
  EXPECT_TRUE(MatrixNear(PixelToTable(c, principal), Eigen::Vector3d(x0, y0, tz), 1e-12));
  EXPECT_TRUE(MatrixNear(PixelToTable(c, principal, 0.1), Eigen::Vector3d(x0, y0, tz + 0.1), 1e-12));
  EXPECT_TRUE(MatrixNear(ProjectToPixel(c, Eigen::Vector3d(x0, y0, tz)), principal, 1e-9));
  const double f = c.camera_matrix(0, 0);
  const double dx = 0.1, dy = 0.05;
  EXPECT_TRUE(MatrixNear(ProjectToPixel(c, Eigen::Vector3d(x0 + dx, y0 + dy, tz)),
                         principal + f / h * Eigen::Vector2d(-dy, -dx), 1e-9));
  // A point 0.2 m above the table is 0.2 m closer to the camera.
  EXPECT_TRUE(MatrixNear(ProjectToPixel(c, Eigen::Vector3d(x0 + dx, y0 + dy, tz + 0.2)),
                         principal + f / (h - 0.2) * Eigen::Vector2d(-dy, -dx), 1e-9));
}

// Verifies that projecting random table points and back-projecting their pixels recovers them to 1e-9 m
// without distortion.
TEST(CameraTest, RoundTripWithoutDistortion) {
  const CameraCalibration c = TopDownKinectCalibration(0.25, 0.0, 1.0, 0.02);
  int accepted = 0;
  const double worst = MaxRoundTripError(c, -0.7, 1.2, -1.0, 1.0, 0.3, &accepted);
  EXPECT_GT(accepted, skill::testing::PropertyCount(300) / 5);
  EXPECT_LT(worst, 1e-9);
}

// Verifies the round trip to 1e-6 m with realistic radial and tangential distortion.
TEST(CameraTest, RoundTripWithDistortion) {
  CameraCalibration c = TopDownKinectCalibration(0.25, 0.0, 1.0, 0.02);
  c.distortion = RealisticDistortion();
  c.CheckInvariants();
  int accepted = 0;
  const double worst = MaxRoundTripError(c, -0.7, 1.2, -1.0, 1.0, 0.3, &accepted);
  EXPECT_GT(accepted, skill::testing::PropertyCount(300) / 5);
  EXPECT_LT(worst, 1e-6);
}

// Verifies that PixelRay inverts the distortion to 1e-12 at the image corners, where distortion is largest,
// against the normalised coordinates of a camera-frame point (OpenCV's default 5 undistortion steps leave
// ~3e-8 there).
TEST(CameraTest, PixelRayUndistortsCorners) {
  CameraCalibration c = TopDownKinectCalibration();
  c.distortion = RealisticDistortion();
  c.base_T_camera = Eigen::Isometry3d::Identity();  // camera frame = base frame
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0.9, 0.5, 1.0), Eigen::Vector3d(-0.85, -0.48, 1.0),
                                   Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.3, -0.45, 1.0)}) {
    const Eigen::Vector2d px = ProjectToPixel(c, p);
    EXPECT_TRUE(MatrixNear(PixelRay(c, px), Eigen::Vector3d(p.x() / p.z(), p.y() / p.z(), 1.0), 1e-12))
        << "pixel " << px.transpose();
  }
}

// Verifies that a camera tilted by 30 degrees looks at the table point h * tan(30 deg) ahead of its foot
// and round-trips random table points, with and without distortion.
TEST(CameraTest, TiltedCameraRoundTrips) {
  const double h = 1.1, x_camera = -0.2;
  CameraCalibration c = Tilted(30.0 * kDeg, x_camera, h);
  c.CheckInvariants();
  const Eigen::Vector2d principal(c.camera_matrix(0, 2), c.camera_matrix(1, 2));
  EXPECT_TRUE(MatrixNear(PixelToTable(c, principal), Eigen::Vector3d(x_camera + h * std::tan(30.0 * kDeg), 0.0, 0.0),
                         1e-12));
  int accepted = 0;
  EXPECT_LT(MaxRoundTripError(c, -0.3, 1.8, -1.5, 1.5, 0.3, &accepted), 1e-9);
  EXPECT_GT(accepted, skill::testing::PropertyCount(300) / 4);
  c.distortion = RealisticDistortion();
  EXPECT_LT(MaxRoundTripError(c, -0.3, 1.8, -1.5, 1.5, 0.3, &accepted), 1e-6);
  EXPECT_GT(accepted, skill::testing::PropertyCount(300) / 4);
}

// Verifies that a ray parallel to the plane, a plane behind the camera and a point behind the camera are
// refused.
TEST(CameraTest, RefusesDegenerateGeometry) {
  const CameraCalibration level = Tilted(90.0 * kDeg, 0.0, 1.0);  // optical axis horizontal, along base +x
  const Eigen::Vector2d principal(level.camera_matrix(0, 2), level.camera_matrix(1, 2));
  ExpectThrowNaming([&] { PixelToTable(level, principal); }, "parallel");
  // Pixels above the horizon see the table plane only behind the camera.
  ExpectThrowNaming([&] { PixelToTable(level, Eigen::Vector2d(principal.x(), 100.0)); }, "behind the camera");
  EXPECT_NO_THROW(PixelToTable(level, Eigen::Vector2d(principal.x(), 1000.0)));

  const CameraCalibration top = TopDownKinectCalibration(0.25, 0.0, 1.0);
  ExpectThrowNaming([&] { PixelToTable(top, principal, 1.5); }, "behind the camera");
  ExpectThrowNaming([&] { ProjectToPixel(top, Eigen::Vector3d(0.25, 0.0, 1.5)); }, "not in front");
  ExpectThrowNaming([&] { ProjectToPixel(top, Eigen::Vector3d(0.25, 0.0, 1.0)); }, "not in front");
  ExpectThrowNaming([&] { PixelToTable(top, Eigen::Vector2d(std::nan(""), 1.0)); }, "pixel");
  ExpectThrowNaming([&] { TopDownKinectCalibration(0.0, 0.0, 0.0); }, "height_m");
}

// Verifies that CheckInvariants names the field at fault.
TEST(CameraTest, CheckInvariantsNamesField) {
  const CameraCalibration good = TopDownKinectCalibration();
  EXPECT_NO_THROW(good.CheckInvariants());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto expect_refused = [&](auto mutate, const std::string& needle) {
    CameraCalibration c = good;
    mutate(c);
    ExpectThrowNaming([&] { c.CheckInvariants(); }, needle);
  };
  expect_refused([](CameraCalibration& c) { c.camera_matrix(0, 0) = 0.0; }, "fx");
  expect_refused([](CameraCalibration& c) { c.camera_matrix(1, 1) = -1060.0; }, "fy");
  expect_refused([&](CameraCalibration& c) { c.camera_matrix(0, 2) = nan; }, "camera_matrix must be finite");
  expect_refused([](CameraCalibration& c) { c.camera_matrix(2, 2) = 2.0; }, "camera_matrix must have the form");
  expect_refused([](CameraCalibration& c) { c.camera_matrix(0, 2) = 2500.0; }, "principal point");
  expect_refused([](CameraCalibration& c) { c.width = 0; }, "width");
  expect_refused([&](CameraCalibration& c) { c.distortion(3) = nan; }, "distortion");
  expect_refused([](CameraCalibration& c) { c.base_T_camera.linear() *= 1.01; }, "orthonormal");
  expect_refused([](CameraCalibration& c) { c.base_T_camera.linear().col(0) *= -1.0; }, "determinant");
  expect_refused([](CameraCalibration& c) { c.base_T_camera.matrix()(3, 0) = 0.5; }, "last row");
  expect_refused([&](CameraCalibration& c) { c.base_T_camera.translation().x() = nan; }, "base_T_camera must be finite");
  expect_refused([&](CameraCalibration& c) { c.table_z = nan; }, "table_z");
}

}  // namespace
}  // namespace skill::learning
