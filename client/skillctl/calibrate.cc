// `skillctl calibrate camera` and `skillctl calibrate hand-eye`: writing the cell's calibration file from
// chessboard photos and robot poses.
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>  // after Eigen

#include "client/calibration_io.h"
#include "client/image_io.h"
#include "client/opencv_yaml.h"
#include "client/skillctl/commands.h"
#include "client/trajectory_io.h"
#include "vision/calibration.h"
#include "core/error.h"

namespace skill::skillctl {
namespace {

// Board options shared by both commands.
struct BoardOptions {
  std::string pattern = "9x6";
  double square_m = 0.025;
  bool square_given = false;

  learning::ChessboardPattern Parse() const {
    learning::ChessboardPattern p;
    char x = 0;
    char rest = 0;
    if (std::sscanf(pattern.c_str(), "%d%c%d%c", &p.columns, &x, &p.rows, &rest) != 3 || (x != 'x' && x != 'X')) {
      throw client::InputError("--pattern: '" + pattern + "' is not COLUMNSxROWS of inner corners (e.g. 9x6)");
    }
    p.square_m = square_m;
    try {
      p.Check();
    } catch (const learning::LearningError& e) {
      throw client::InputError(std::string("--pattern/--square: ") + e.what());
    }
    return p;
  }
};

void AddBoardOptions(CLI::App* cmd, BoardOptions* b) {
  cmd->add_option("--pattern", b->pattern, "inner corners of the chessboard, COLUMNSxROWS (10x7 squares = 9x6)")
      ->capture_default_str();
  cmd->add_option_function<double>(
      "--square",
      [b](double v) {
        b->square_m = v;
        b->square_given = true;
      },
      "side of one chessboard square in metres (default 0.025)");
}

std::string SizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

// ---- calibrate camera ------------------------------------------------------------------------------------

struct CameraOptions {
  std::vector<std::string> images;
  BoardOptions board;
  std::string size;
  std::string out;
};

void RunCamera(const CameraOptions& o) {
  const learning::ChessboardPattern pattern = o.board.Parse();
  learning::CameraCalibrationOptions options;
  if (!o.size.empty()) {
    char x = 0;
    char rest = 0;
    if (std::sscanf(o.size.c_str(), "%d%c%d%c", &options.expected_size.width, &x, &options.expected_size.height,
                    &rest) != 3 ||
        x != 'x' || options.expected_size.width <= 0 || options.expected_size.height <= 0) {
      throw client::InputError("--size: '" + o.size + "' is not WIDTHxHEIGHT in pixels (e.g. 1920x1080)");
    }
  }
  std::vector<cv::Mat> images;
  for (const std::string& f : o.images) images.push_back(client::ReadImage(f));
  options.image_names = o.images;
  learning::CameraIntrinsics r;
  try {
    r = learning::CalibrateCameraFromChessboards(images, pattern, options);
  } catch (const learning::LearningError& e) {
    // The library names its argument "images"; on the command line that is the flag.
    const std::string what = e.what();
    throw client::InputError("--images: " + (what.rfind("images: ", 0) == 0 ? what.substr(8) : what));
  }
  client::WriteCalibration(o.out, r.ToCalibration());

  const Eigen::Matrix3d& k = r.camera_matrix;
  std::printf("calibrated %s from %d of %zu images (%s inner corners)\n", SizeText(r.width, r.height).c_str(),
              r.used_views, o.images.size(), o.board.pattern.c_str());
  std::printf("RMS reprojection error %.4f px\n", r.rms_px);
  std::printf("fx %.3f fy %.3f cx %.3f cy %.3f px\n", k(0, 0), k(1, 1), k(0, 2), k(1, 2));
  std::printf("distortion k1 %.6f k2 %.6f p1 %.6f p2 %.6f k3 %.6f\n", r.distortion(0), r.distortion(1), r.distortion(2),
              r.distortion(3), r.distortion(4));
  std::printf("views:\n");
  for (std::size_t i = 0; i < r.views.size(); ++i) {
    const learning::CalibrationView& v = r.views[i];
    if (v.used) {
      std::printf("  %s  %.4f px\n", o.images[i].c_str(), v.rms_px);
    } else {
      std::printf("  %s  rejected: %s\n", o.images[i].c_str(), v.rejection.c_str());
    }
  }
  std::printf("wrote %s (base_T_camera identity and table_z 0 until `skillctl calibrate hand-eye`)\n", o.out.c_str());
}

// ---- calibrate hand-eye ----------------------------------------------------------------------------------

struct HandEyeCommandOptions {
  std::string calibration;
  std::string poses;
  std::vector<std::string> images;
  BoardOptions board;
  std::string table_image;
  double board_thickness_m = 0.0;
  std::string method = "tsai";
  double target_z_offset_m = 0.0;
  bool target_z_offset_given = false;
  std::string out;
};

[[noreturn]] void PosesFail(const std::string& path, const std::string& why) {
  throw client::InputError(path + ": " + why);
}

// A sequence of 4x4 !!opencv-matrix maps under `key`; empty if the key is absent.
std::vector<Eigen::Isometry3d> ReadTransforms(const YAML::Node& root, const std::string& path, const char* key) {
  const YAML::Node node = root[key];
  std::vector<Eigen::Isometry3d> out;
  if (!node.IsDefined()) return out;
  if (!node.IsSequence()) PosesFail(path, std::string("key '") + key + "' must be a sequence of 4x4 matrices");
  int index = 0;
  for (const YAML::Node& item : node) {
    const std::string where = std::string(key) + "[" + std::to_string(index++) + "]";
    if (!item.IsMap()) PosesFail(path, where + " is not a matrix (expected a 4x4 !!opencv-matrix)");
    const client::OpenCvMatrix m = client::ReadOpenCvMatrix(item, path, where, {{4, 4}});
    Eigen::Isometry3d t;
    for (int i = 0; i < 16; ++i) t.matrix()(i / 4, i % 4) = m.data[static_cast<std::size_t>(i)];
    out.push_back(t);
  }
  return out;
}

struct PosesFile {
  std::vector<Eigen::Isometry3d> base_T_gripper;
  std::vector<Eigen::Isometry3d> camera_T_target;
};

// Parsed with yaml-cpp (client/opencv_yaml.h), not OpenCV's FileStorage, whose YAML parser can hang on a crafted
// file. 16 MiB holds some 20,000 poses.
PosesFile ReadPosesFile(const std::string& path) {
  const YAML::Node root = client::LoadOpenCvYaml(path, "poses file", std::size_t{16} << 20);
  PosesFile p;
  p.base_T_gripper = ReadTransforms(root, path, "base_T_gripper");
  if (p.base_T_gripper.empty()) PosesFail(path, "missing key 'base_T_gripper' (a sequence of 4x4 matrices)");
  p.camera_T_target = ReadTransforms(root, path, "camera_T_target");
  return p;
}

void PrintMatrix(const char* name, const Eigen::Matrix4d& m) {
  std::printf("%s =\n", name);
  for (int r = 0; r < 4; ++r) std::printf("  %12.6f %12.6f %12.6f %12.6f\n", m(r, 0), m(r, 1), m(r, 2), m(r, 3));
}

void RunHandEye(const HandEyeCommandOptions& o) {
  learning::CameraCalibration calibration = client::ReadCalibration(o.calibration);
  const PosesFile file = ReadPosesFile(o.poses);
  const bool scara = o.method == "scara";
  learning::HandEyeOptions options;
  if (!scara) {
    try {
      options.method = learning::ParseHandEyeMethod(o.method);
    } catch (const learning::LearningError&) {
      throw client::InputError("--method: '" + o.method +
                               "' is not one of tsai, park, horaud, andreff, daniilidis, scara");
    }
  }
  if (scara && !o.target_z_offset_given) {
    throw client::InputError(
        "--target-z-offset: required with --method scara (the board origin's height above the "
        "gripper origin in metres, negative below it)");
  }
  if ((!o.images.empty() || !o.table_image.empty()) && !o.board.square_given) {
    throw client::InputError("--square: required with --images or --table-image (the square size sets the scale)");
  }

  std::vector<learning::HandEyePose> poses(file.base_T_gripper.size());
  for (std::size_t i = 0; i < poses.size(); ++i) poses[i].base_T_gripper = file.base_T_gripper[i];
  if (!o.images.empty()) {
    if (!file.camera_T_target.empty()) {
      throw client::InputError(o.poses + ": has 'camera_T_target' and --images was given: use one of them");
    }
    if (o.images.size() != poses.size()) {
      throw client::InputError("--images: " + std::to_string(o.images.size()) + " images for " +
                               std::to_string(poses.size()) + " poses in " + o.poses + " (one image per pose)");
    }
    const learning::ChessboardPattern pattern = o.board.Parse();
    std::printf("board poses from images:\n");
    for (std::size_t i = 0; i < o.images.size(); ++i) {
      const cv::Mat image = client::ReadImage(o.images[i], cv::Size(calibration.width, calibration.height));
      try {
        const learning::TargetPose t = learning::EstimateTargetPose(image, pattern, calibration);
        poses[i].camera_T_target = t.camera_T_target;
        std::printf("  %s  reprojection %.4f px\n", o.images[i].c_str(), t.rms_px);
      } catch (const learning::LearningError& e) {
        throw client::InputError(o.images[i] + ": " + e.what());
      }
    }
  } else {
    if (file.camera_T_target.empty()) {
      PosesFail(o.poses, "missing key 'camera_T_target' (a sequence of 4x4 matrices), and no --images given");
    }
    if (file.camera_T_target.size() != poses.size()) {
      PosesFail(o.poses, "'base_T_gripper' has " + std::to_string(poses.size()) +
                             " matrices but 'camera_T_target' has " + std::to_string(file.camera_T_target.size()));
    }
    for (std::size_t i = 0; i < poses.size(); ++i) poses[i].camera_T_target = file.camera_T_target[i];
  }

  learning::HandEyeResult r;
  try {
    r = scara ? learning::CalibrateEyeToHandScara(poses, o.target_z_offset_m, options)
              : learning::CalibrateEyeToHand(poses, options);
  } catch (const learning::LearningError& e) {
    const std::string what = e.what();
    const bool hint = what.find("SCARA") != std::string::npos;
    throw client::InputError(o.poses + ": " + what + (hint ? " (--method scara --target-z-offset Z)" : ""));
  }
  calibration.base_T_camera = r.base_T_camera;

  std::printf("eye-to-hand calibration (%s) from %zu poses\n", o.method.c_str(), poses.size());
  PrintMatrix("base_T_camera", r.base_T_camera.matrix());
  PrintMatrix("gripper_T_target (mean)", r.gripper_T_target.matrix());
  std::printf("residuals (each pose's gripper_T_target against the mean):\n");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    std::printf("  pose %zu  %.3f mm  %.4f deg\n", i, r.position_error_mm[i], r.angle_error_deg[i]);
  }
  std::printf("position rms %.3f mm max %.3f mm; angle rms %.4f deg max %.4f deg\n", r.position_rms_mm,
              r.position_max_mm, r.angle_rms_deg, r.angle_max_deg);
  std::printf("largest motion %.2f deg, axis separation %.2f deg, motion-angle mismatch max %.4f deg\n",
              r.largest_motion_deg, r.axis_separation_deg, r.motion_angle_mismatch_max_deg);

  if (!o.table_image.empty()) {
    const learning::ChessboardPattern pattern = o.board.Parse();
    const cv::Mat image = client::ReadImage(o.table_image, cv::Size(calibration.width, calibration.height));
    try {
      const learning::TablePlane t = learning::EstimateTablePlane(image, pattern, calibration, o.board_thickness_m);
      calibration.table_z = t.table_z;
      std::printf("table_z %.5f m (board centre %.4f %.4f %.4f m, tilt %.3f deg, reprojection %.4f px)\n", t.table_z,
                  t.board_centre_base.x(), t.board_centre_base.y(), t.board_centre_base.z(), t.board_tilt_deg,
                  t.rms_px);
    } catch (const learning::LearningError& e) {
      throw client::InputError(o.table_image + ": " + e.what());
    }
  } else {
    std::printf("table_z %.5f m (kept from %s)\n", calibration.table_z, o.calibration.c_str());
  }
  client::WriteCalibration(o.out, calibration);
  std::printf("wrote %s\n", o.out.c_str());
}

}  // namespace

void AddCalibrateCommands(CLI::App& app) {
  CLI::App* calibrate = app.add_subcommand("calibrate", "Calibrate the cell camera: intrinsics, then base_T_camera");
  calibrate->require_subcommand(1);

  auto cam = std::make_shared<CameraOptions>();
  CLI::App* c = calibrate->add_subcommand(
      "camera",
      "Camera intrinsics (camera_matrix, distortion_coefficients k1 k2 p1 p2 k3, image size) from "
      "chessboard photos (cv::calibrateCamera)");
  c->add_option("--images", cam->images, "photos of the chessboard at >= 3 (better 10-20) different poses")->required();
  AddBoardOptions(c, &cam->board);
  c->add_option("--size", cam->size,
                "expected image size WIDTHxHEIGHT; photos of another size are skipped "
                "(default: all photos must share one size)");
  c->add_option("--out", cam->out, "calibration file to write (OpenCV FileStorage YAML)")->required();
  c->footer(
      "Writes CALIB.yaml with camera_matrix, distortion_coefficients, image_width and image_height, and\n"
      "base_T_camera = identity, table_z = 0 until `skillctl calibrate hand-eye` fills them in. Prints the\n"
      "overall RMS reprojection error, each photo's error and each rejected photo with its reason (no board\n"
      "found, wrong size). A photo that cannot be read, fewer than 3 usable photos, or photos of differing\n"
      "sizes are errors (exit 1). --square does not change the intrinsics.\n"
      "Example: skillctl calibrate camera --images left*.jpg --pattern 9x6 --square 0.025 --out calib.yaml");
  c->callback([cam] { RunCamera(*cam); });

  auto he = std::make_shared<HandEyeCommandOptions>();
  CLI::App* h = calibrate->add_subcommand(
      "hand-eye",
      "base_T_camera from robot poses with the chessboard held by the gripper (eye-to-hand), and "
      "optionally table_z from a photo of the board on the table");
  h->add_option("--calibration", he->calibration, "calibration file with the intrinsics (from calibrate camera)")
      ->required();
  h->add_option("--poses", he->poses, "POSES.yaml: robot poses, and board poses unless --images is given")->required();
  h->add_option("--images", he->images, "one photo of the board in the gripper per pose, in the order of POSES.yaml");
  AddBoardOptions(h, &he->board);
  h->add_option("--table-image", he->table_image, "photo of the board lying flat on the table, for table_z");
  h->add_option("--board-thickness", he->board_thickness_m,
                "thickness of the board on the table in metres: table_z = board surface - thickness")
      ->capture_default_str();
  h->add_option("--method", he->method, "tsai, park, horaud, andreff, daniilidis (cv::calibrateHandEye), or scara")
      ->capture_default_str();
  h->add_option_function<double>(
      "--target-z-offset",
      [he](double v) {
        he->target_z_offset_m = v;
        he->target_z_offset_given = true;
      },
      "--method scara only: height of the board origin (first inner corner) above the gripper origin along the "
      "base z, metres (negative when the board hangs below)");
  h->add_option("--out", he->out, "calibration file to write (may be the same as --calibration)")->required();
  h->footer(
      "POSES.yaml is an OpenCV FileStorage file (metres):\n"
      "  base_T_gripper: a sequence of 4x4 matrices, the gripper pose in the robot base frame at each station\n"
      "  camera_T_target: a sequence of 4x4 matrices, the board pose in the camera frame at each station\n"
      "                   (leave it out and give --images, --pattern and --square to measure it with solvePnP)\n"
      "a_T_b maps frame-b points into frame a. The camera is fixed; the board is rigidly held by the gripper.\n"
      "Writes --out with base_T_camera replaced (and table_z, with --table-image; otherwise kept), and prints\n"
      "base_T_camera, the board pose in the gripper, and the residuals: each pose's estimate of that board pose\n"
      "against their mean (mm, deg). A SCARA turns only about the vertical, which leaves the general solvers\n"
      "degenerate: use --method scara --target-z-offset Z. Bad files, missing keys, too few or too similar poses\n"
      "are errors naming the file and key (exit 1).");
  h->callback([he] { RunHandEye(*he); });
}

}  // namespace skill::skillctl
