// The pinhole camera with OpenCV's distortion model that watches the cell from above: pixels to rays, rays to
// points on the table plane, and base-frame points back to pixels. Pure math; reading a calibration file is
// the job of the I/O layer.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace skill::learning {

/// The calibration of the top camera over the cell (later read from an OpenCV FileStorage YAML with keys
/// camera_matrix 3x3, distortion_coefficients 1x5, base_T_camera 4x4 metres, table_z metres).
/// The camera frame is OpenCV's: x to the image right, y down the image, z along the optical axis.
struct CameraCalibration {
  Eigen::Matrix3d camera_matrix = Eigen::Matrix3d::Identity();     ///< fx s cx; 0 fy cy; 0 0 1 (pixels)
  Eigen::Matrix<double, 5, 1> distortion = Eigen::Matrix<double, 5, 1>::Zero();  ///< k1 k2 p1 p2 k3 (OpenCV order)
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();  ///< maps camera-frame points into the base frame
  double table_z = 0.0;  ///< height of the table plane in the base frame, m
  int width = 1920;      ///< image width the intrinsics belong to, pixels
  int height = 1080;     ///< image height the intrinsics belong to, pixels

  /// Throws LearningError naming the field at fault unless: every value is finite; fx, fy > 0; the last row
  /// of camera_matrix is (0 0 1) and its (1,0) entry is 0; the principal point lies inside the image;
  /// width, height > 0; base_T_camera's rotation is orthonormal with determinant +1 (to 1e-6) and its last
  /// row is (0 0 0 1).
  void CheckInvariants() const;
};

/// The undistorted ray through `pixel` in the camera frame, as normalised image coordinates (x, y, 1)
/// (cv::undistortPoints, iterated to convergence rather than OpenCV's default 5 steps).
/// Precondition: `c` satisfies CheckInvariants() (not re-checked: this sits on the per-pixel path).
Eigen::Vector3d PixelRay(const CameraCalibration& c, const Eigen::Vector2d& pixel);

/// Back-projects `pixel` onto the plane z = table_z + height_above_table_m of the base frame (the pick or
/// place point before offsets). Throws LearningError if the ray is parallel to the plane or the intersection
/// lies behind the camera. Precondition: `c` satisfies CheckInvariants().
Eigen::Vector3d PixelToTable(const CameraCalibration& c, const Eigen::Vector2d& pixel,
                             double height_above_table_m = 0.0);

/// Projects the base-frame point `point_base` to a pixel with distortion (cv::projectPoints semantics; the
/// pixel may lie outside the image). Throws LearningError if the point is not in front of the camera.
/// Precondition: `c` satisfies CheckInvariants().
Eigen::Vector2d ProjectToPixel(const CameraCalibration& c, const Eigen::Vector3d& point_base);

}  // namespace skill::learning
