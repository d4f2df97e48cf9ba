#include "vision/camera.h"

#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

// OpenCV's default of 5 fixed-point steps leaves normalised-coordinate errors of ~3e-8 near the image corners
// for k1 ~ 0.1 (measured); iterate until the reprojection error (pixels) is negligible instead.
const cv::TermCriteria kUndistortCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12);

// Rays closer than this to parallel with the plane (sine of the angle) would put the point at infinity.
constexpr double kParallelTolerance = 1e-9;

cv::Matx33d ToCv(const Eigen::Matrix3d& m) {
  return cv::Matx33d(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), m(2, 0), m(2, 1), m(2, 2));
}

cv::Vec<double, 5> ToCv(const Eigen::Matrix<double, 5, 1>& d) { return cv::Vec<double, 5>(d(0), d(1), d(2), d(3), d(4)); }

}  // namespace

void CameraCalibration::CheckInvariants() const {
  const Eigen::Matrix3d& k = camera_matrix;
  SKILL_THROW_UNLESS(k.allFinite(), "camera_matrix must be finite, got\n" << k);
  SKILL_THROW_UNLESS(k(0, 0) > 0.0, "camera_matrix fx must be > 0, got " << k(0, 0));
  SKILL_THROW_UNLESS(k(1, 1) > 0.0, "camera_matrix fy must be > 0, got " << k(1, 1));
  SKILL_THROW_UNLESS(k(1, 0) == 0.0 && k(2, 0) == 0.0 && k(2, 1) == 0.0 && k(2, 2) == 1.0,
                     "camera_matrix must have the form [fx s cx; 0 fy cy; 0 0 1], got\n" << k);
  SKILL_THROW_UNLESS(width > 0 && height > 0, "image width and height must be > 0, got " << width << " x " << height);
  SKILL_THROW_UNLESS(k(0, 2) >= 0.0 && k(0, 2) <= width && k(1, 2) >= 0.0 && k(1, 2) <= height,
                     "camera_matrix principal point (cx, cy) = (" << k(0, 2) << ", " << k(1, 2)
                         << ") must lie inside the " << width << " x " << height << " image");
  SKILL_THROW_UNLESS(distortion.allFinite(), "distortion (k1 k2 p1 p2 k3) must be finite, got "
                                                 << distortion.transpose());
  const Eigen::Matrix4d& m = base_T_camera.matrix();
  SKILL_THROW_UNLESS(m.allFinite(), "base_T_camera must be finite, got\n" << m);
  SKILL_THROW_UNLESS(m.row(3) == Eigen::RowVector4d(0, 0, 0, 1),
                     "base_T_camera last row must be (0 0 0 1), got " << m.row(3));
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  const double orthonormality = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  SKILL_THROW_UNLESS(orthonormality <= 1e-6,
                     "base_T_camera rotation must be orthonormal, max |R^T R - I| = " << orthonormality << ", R =\n" << r);
  SKILL_THROW_UNLESS(r.determinant() > 0.0,
                     "base_T_camera rotation must have determinant +1 (no reflection), got " << r.determinant());
  SKILL_THROW_UNLESS(std::isfinite(table_z), "table_z must be finite, got " << table_z);
}

Eigen::Vector3d PixelRay(const CameraCalibration& c, const Eigen::Vector2d& pixel) {
  const std::vector<cv::Point2d> distorted{cv::Point2d(pixel.x(), pixel.y())};
  std::vector<cv::Point2d> normalised;
  cv::undistortPoints(distorted, normalised, ToCv(c.camera_matrix), ToCv(c.distortion), cv::noArray(), cv::noArray(),
                      kUndistortCriteria);
  SKILL_DEMAND(normalised.size() == 1);
  return Eigen::Vector3d(normalised[0].x, normalised[0].y, 1.0);
}

Eigen::Vector3d PixelToTable(const CameraCalibration& c, const Eigen::Vector2d& pixel, double height_above_table_m) {
  SKILL_THROW_UNLESS(std::isfinite(pixel.x()) && std::isfinite(pixel.y()),
                     "pixel must be finite, got (" << pixel.x() << ", " << pixel.y() << ")");
  SKILL_THROW_UNLESS(std::isfinite(height_above_table_m),
                     "height_above_table_m must be finite, got " << height_above_table_m);
  const double plane_z = c.table_z + height_above_table_m;
  const Eigen::Vector3d origin = c.base_T_camera.translation();
  const Eigen::Vector3d direction = c.base_T_camera.linear() * PixelRay(c, pixel);
  SKILL_THROW_UNLESS(std::abs(direction.z()) > kParallelTolerance * direction.norm(),
                     "ray through pixel (" << pixel.x() << ", " << pixel.y() << ") is parallel to the plane z = "
                                           << plane_z << " m (ray direction in base frame " << direction.transpose()
                                           << ")");
  // The ray is origin + s * direction with s > 0 in front of the camera (direction has camera-frame z = 1).
  const double s = (plane_z - origin.z()) / direction.z();
  SKILL_THROW_UNLESS(s > 0.0, "plane z = " << plane_z << " m meets the ray through pixel (" << pixel.x() << ", "
                                           << pixel.y() << ") behind the camera (ray parameter " << s << ")");
  Eigen::Vector3d point = origin + s * direction;
  point.z() = plane_z;  // exact, free of the rounding in s
  return point;
}

Eigen::Vector2d ProjectToPixel(const CameraCalibration& c, const Eigen::Vector3d& point_base) {
  const Eigen::Vector3d p = c.base_T_camera.inverse() * point_base;
  SKILL_THROW_UNLESS(p.allFinite() && p.z() > 0.0, "point " << point_base.transpose()
                                                            << " (base frame) is not in front of the camera: camera-frame "
                                                            << p.transpose());
  const std::vector<cv::Point3d> object{cv::Point3d(p.x(), p.y(), p.z())};
  std::vector<cv::Point2d> image;
  cv::projectPoints(object, cv::Vec3d::zeros(), cv::Vec3d::zeros(), ToCv(c.camera_matrix), ToCv(c.distortion), image);
  SKILL_DEMAND(image.size() == 1);
  return Eigen::Vector2d(image[0].x, image[0].y);
}

}  // namespace skill::learning
