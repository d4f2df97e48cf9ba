// Calibrating the top camera of the cell: intrinsics from chessboard photos (cv::calibrateCamera), the camera's
// pose in the robot base frame from robot poses with the board held by the gripper (eye-to-hand,
// cv::calibrateHandEye), and the table height from one photo of the board lying on the table. Pure functions on
// decoded images and Eigen values; reading image files and writing the calibration file is the client's job.
//
// Frames and names: a_T_b maps points of frame b into frame a (p_a = a_T_b * p_b). The target (board) frame has
// its origin at the first inner corner, x along a row of inner corners, y to the next row, z = x cross y (into
// the board, away from a camera that sees its printed side); see ChessboardObjectPoints.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "vision/camera.h"

namespace skill::learning {

/// A chessboard calibration target, counted in inner corners (where four squares meet): OpenCV's 9x6 sample
/// board has 10 x 7 squares.
struct ChessboardPattern {
  int columns = 9;          ///< inner corners along a row, >= 2
  int rows = 6;             ///< inner corners along a column, >= 2
  double square_m = 0.025;  ///< side of one square, metres, finite and > 0

  /// Throws LearningError naming the field unless columns, rows >= 2 and square_m is finite and > 0.
  void Check() const;
};

/// The board's inner corners in the target frame, row by row: corner (r, c) is at (c * square_m, r * square_m, 0)
/// and has index r * columns + c (the order of DetectChessboard's corners). Throws as ChessboardPattern::Check.
std::vector<cv::Point3f> ChessboardObjectPoints(const ChessboardPattern& pattern);

/// Finds the pattern's inner corners in an 8-bit grey, BGR or BGRA image: cv::findChessboardCorners with
/// adaptive thresholding, gamma normalisation and the fast negative check, then cv::cornerSubPix on the grey
/// image with a search window scaled to the detected square size (at most 23 x 23 px, so that it never spans a
/// neighbouring corner). Returns the corners in ChessboardObjectPoints order, or nothing if the whole board was not
/// found. Throws LearningError on an empty image, an image that is not 8-bit with 1, 3 or 4 channels, or a bad
/// pattern.
std::optional<std::vector<cv::Point2f>> DetectChessboard(const cv::Mat& image, const ChessboardPattern& pattern);

/// What to do with the images of a camera calibration.
struct CameraCalibrationOptions {
  /// If non-empty, images of another size are rejected (with a reason) rather than making the call throw.
  cv::Size expected_size{0, 0};
  /// Labels for the images in messages (file names, say); "image #i" (0-based) where absent or empty.
  std::vector<std::string> image_names;
};

/// One input image of a camera calibration.
struct CalibrationView {
  bool used = false;      ///< the board was found and the view went into cv::calibrateCamera
  std::string rejection;  ///< why the view was not used ("no 9x6 chessboard found", "wrong size ..."); empty if used
  double rms_px = 0.0;    ///< RMS reprojection error of this view's corners with the final model, pixels (used only)
  std::vector<cv::Point2f> corners;                                   ///< the refined corners (used only)
  Eigen::Isometry3d camera_T_target = Eigen::Isometry3d::Identity();  ///< the view's board pose (used only)
};

/// The result of a chessboard camera calibration.
struct CameraIntrinsics {
  Eigen::Matrix3d camera_matrix = Eigen::Matrix3d::Identity();                   ///< fx 0 cx; 0 fy cy; 0 0 1 (pixels)
  Eigen::Matrix<double, 5, 1> distortion = Eigen::Matrix<double, 5, 1>::Zero();  ///< k1 k2 p1 p2 k3
  int width = 0;                                                                 ///< pixels
  int height = 0;                                                                ///< pixels
  double rms_px = 0.0;                 ///< overall RMS reprojection error over every corner of every used view, pixels
  std::vector<CalibrationView> views;  ///< one per input image, in input order
  int used_views = 0;

  /// The intrinsics as a calibration of the cell camera with base_T_camera = identity and table_z = 0 (what is
  /// known before the hand-eye calibration).
  CameraCalibration ToCalibration() const;
};

/// Calibrates the camera from photos of `pattern` (cv::calibrateCamera, the 5-coefficient model k1 k2 p1 p2 k3,
/// zero skew). Images without the whole board, empty images and (with options.expected_size) images of another
/// size are rejected with a reason and left out.
/// Throws LearningError naming the argument and value on: no images, a bad pattern, images of differing sizes
/// (without options.expected_size; the first non-empty image sets the size), an image that is not 8-bit 1, 3 or
/// 4 channel, or fewer than 3 usable views (the message lists every rejected image and why).
CameraIntrinsics CalibrateCameraFromChessboards(const std::vector<cv::Mat>& images, const ChessboardPattern& pattern,
                                                const CameraCalibrationOptions& options = {});

/// The board's pose in one image, from its detected corners.
struct TargetPose {
  Eigen::Isometry3d camera_T_target = Eigen::Isometry3d::Identity();
  double rms_px = 0.0;               ///< RMS reprojection error of the corners under this pose, pixels
  std::vector<cv::Point2f> corners;  ///< in ChessboardObjectPoints order (after the orientation is settled)
};

/// Detects `pattern` in `image` and estimates camera_T_target with solvePnP (IPPE for planar targets, refined by
/// Levenberg-Marquardt) under the intrinsics and distortion of `intrinsics` (its base_T_camera is not used).
///
/// A chessboard looks the same after a half-turn, and cv::findChessboardCorners may start its corner list at
/// either end; this function settles it so that poses of one board agree across views: the outer square
/// diagonally beyond the first corner is the dark one. That needs a board whose two opposite corner squares
/// differ in colour, i.e. columns + rows odd (9x6 is; 8x6 is not: such a pattern throws).
/// Throws LearningError if the image size differs from intrinsics' width x height, no board is found, the
/// pattern is symmetric, the orientation squares fall outside the image, or as DetectChessboard.
/// Precondition: `intrinsics` satisfies CheckInvariants().
TargetPose EstimateTargetPose(const cv::Mat& image, const ChessboardPattern& pattern,
                              const CameraCalibration& intrinsics);

/// cv::calibrateHandEye's solvers (OpenCV's HandEyeCalibrationMethod).
enum class HandEyeMethod { kTsai, kPark, kHoraud, kAndreff, kDaniilidis };

/// "tsai", "park", "horaud", "andreff", "daniilidis" (lower case), as used on skillctl's command line.
const char* HandEyeMethodName(HandEyeMethod method);
/// The inverse of HandEyeMethodName; throws LearningError naming the text and the valid names otherwise.
HandEyeMethod ParseHandEyeMethod(const std::string& name);

/// One station of an eye-to-hand calibration: where the robot says its gripper is, and where the fixed camera
/// sees the board that the gripper holds.
struct HandEyePose {
  Eigen::Isometry3d base_T_gripper = Eigen::Isometry3d::Identity();   ///< robot kinematics, metres
  Eigen::Isometry3d camera_T_target = Eigen::Isometry3d::Identity();  ///< e.g. EstimateTargetPose, metres
};

struct HandEyeOptions {
  HandEyeMethod method = HandEyeMethod::kTsai;
  /// A relative rotation between two robot poses counts as a motion for the diversity check only if it turns by
  /// at least this much, degrees.
  double min_motion_deg = 5.0;
  /// Some motion's rotation axis must be this far from the largest motion's axis, degrees (OpenCV needs two motions
  /// with non-parallel axes; nearly parallel ones make the solution ill-conditioned).
  double min_axis_separation_deg = 10.0;
};

/// The result of an eye-to-hand calibration, with its consistency figures.
///
/// The residuals: in eye-to-hand the board is fixed to the gripper, so every pose gives its own estimate of
/// gripper_T_target = base_T_gripper^-1 * base_T_camera * camera_T_target. Their (chordal) mean is reported, and
/// per pose the distance of its estimate's origin from the mean's and the angle between their rotations. This
/// is the same as comparing the board pose in the base frame predicted through the robot (base_T_gripper *
/// gripper_T_target) with the one seen through the camera (base_T_camera * camera_T_target): the base-frame
/// distance and angle are identical.
struct HandEyeResult {
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d gripper_T_target = Eigen::Isometry3d::Identity();  ///< mean over the poses
  std::vector<double> position_error_mm;                               ///< per pose, see above
  std::vector<double> angle_error_deg;                                 ///< per pose, see above
  double position_rms_mm = 0.0;
  double position_max_mm = 0.0;
  double angle_rms_deg = 0.0;
  double angle_max_deg = 0.0;
  /// A relative motion turns the gripper and the board by the same angle whatever base_T_camera is; the largest
  /// difference between the two over every pair of poses (degrees) exposes mispaired inputs (inverted ones keep
  /// the angles and show in the residuals instead).
  double motion_angle_mismatch_max_deg = 0.0;
  double largest_motion_deg = 0.0;  ///< the largest relative rotation between two robot poses, degrees
  /// The largest angle (0..90 deg) between the largest motion's axis and another motion's: within a factor 2 of
  /// the widest pair, and linear in the number of motions.
  double axis_separation_deg = 0.0;
};

/// Eye-to-hand calibration: the camera is fixed over the cell and the board is held by the gripper; returns
/// base_T_camera (camera-frame points into the base frame).
///
/// The convention, exactly: cv::calibrateHandEye solves A_i X = X B_i for the eye-in-hand X = gripper_T_camera
/// from "gripper2base" (base_T_gripper) and "target2cam" (camera_T_target) inputs. For eye-to-hand the constant
/// link is gripper_T_target = gripper_T_base_i * base_T_camera * camera_T_target_i, so this function passes
/// gripper_T_base_i = base_T_gripper_i^-1 in place of the "gripper2base" input, and OpenCV's "cam2gripper" output
/// is then base_T_camera itself (no inversion of the result).
///
/// Throws LearningError naming the pose index and value on: fewer than 3 poses; non-finite values; a rotation
/// that is not orthonormal with determinant +1 (max |R^T R - I| <= 1e-5, loose enough for poses printed with 6
/// decimals) or a last row other than (0 0 0 1); too little rotation: no relative robot rotation of at least
/// options.min_motion_deg, or every motion axis within options.min_axis_separation_deg of the largest motion's.
/// Also throws on a bad option (non-finite or negative thresholds).
///
/// A 4-axis SCARA, which turns its gripper only about the vertical, always hits the axis check: with parallel
/// rotation axes AX = XB cannot fix the camera's rotation (Tsai's first step) and even in principle leaves its
/// height unobservable (Ulrich and Steger, "Hand-eye calibration of SCARA robots using dual quaternions", 2016).
/// Use CalibrateEyeToHandScara for such a robot.
HandEyeResult CalibrateEyeToHand(const std::vector<HandEyePose>& poses, const HandEyeOptions& options = {});

/// Eye-to-hand calibration for a robot that turns its gripper only about the base z axis (a 4-axis SCARA such as
/// the cell's HITBOT Z-Arm), where the general solvers are degenerate. Every base_T_gripper must be the first
/// pose's rotation turned about the base z (to 0.5 deg); the board may sit at any angle in the gripper.
///
/// With all turns about one vertical axis the camera's height and the board's height under the gripper cannot be
/// told apart from the images, so one of them is an input: `target_z_offset_m` is the base-frame vertical offset
/// of the board origin (its first inner corner) from the gripper origin, (base_T_gripper * o_target).z -
/// base_T_gripper.translation().z, the same at every pose of a SCARA; negative when the board hangs below the
/// gripper origin. Measure it by hand: an error in it goes one for one into the camera height, and nowhere else.
///
/// The solution is closed form: the base z axis in the camera frame from the camera's rotation axes (each camera
/// motion turns by the robot's angle about it), then the camera's heading and horizontal position, and the
/// board's horizontal offset, by linear least squares on the horizontal translations (complex numbers), and the
/// camera height from the vertical ones and `target_z_offset_m`. Residuals as for CalibrateEyeToHand;
/// axis_separation_deg is 0.
/// Throws LearningError on: the input errors of CalibrateEyeToHand; a non-finite offset; a pose that turns
/// about another axis; no turn of at least options.min_motion_deg between two poses; positions and turns that
/// leave the horizontal least squares singular. options.method and min_axis_separation_deg are not used.
HandEyeResult CalibrateEyeToHandScara(const std::vector<HandEyePose>& poses, double target_z_offset_m,
                                      const HandEyeOptions& options = {});

/// The table plane measured from one photo of the board lying flat on the table.
struct TablePlane {
  double table_z = 0.0;  ///< table height in the base frame: the board surface at its centre minus the thickness, m
  double board_tilt_deg = 0.0;  ///< angle between the board's normal and the base z axis, degrees (should be ~0)
  Eigen::Vector3d board_centre_base = Eigen::Vector3d::Zero();  ///< centre of the inner corners, base frame, m
  double rms_px = 0.0;                                          ///< RMS reprojection error of the board pose, pixels
};

/// The height of the table (base z up) from an image of `pattern` lying printed side up on it: the board pose from
/// EstimateTargetPose, carried into the base frame with calibration.base_T_camera; table_z is the base-frame z of
/// the centre of the board's inner corners minus `board_thickness_m` (the printed surface sits that far above the
/// table: a board printed on 3 mm card or glued on 5 mm plate is 3 or 5 mm thick). The tilt is reported, not
/// corrected: a large tilt means a wrong base_T_camera or a board not lying flat.
/// Throws LearningError on a negative or non-finite thickness, or as EstimateTargetPose.
/// Precondition: `calibration` satisfies CheckInvariants().
TablePlane EstimateTablePlane(const cv::Mat& image, const ChessboardPattern& pattern,
                              const CameraCalibration& calibration, double board_thickness_m = 0.0);

}  // namespace skill::learning
