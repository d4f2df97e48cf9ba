// `skillctl calibrate camera` and `skillctl calibrate hand-eye`, run as the real program on OpenCV's chessboard
// photos, on synthetic robot poses and on rendered board images: the calibration file they write, and their
// answers to bad input (a message naming the file or key, and a non-zero exit).
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "client/calibration_io.h"
#include "client/image_io.h"
#include "core/angles.h"
#include "tests/test_util.h"

namespace {

namespace fs = std::filesystem;
using skill::testing::MatrixNear;

constexpr double kDeg = skill::core::kPi / 180.0;

struct Result {
  int exit_code;
  std::string out;
  std::string err;
};

Eigen::Isometry3d Pose(const Eigen::Vector3d& rotation_vector, const Eigen::Vector3d& t) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  if (rotation_vector.norm() > 0.0) {
    p.linear() = Eigen::AngleAxisd(rotation_vector.norm(), rotation_vector.normalized()).matrix();
  }
  p.translation() = t;
  return p;
}

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(Eigen::Quaterniond(a.transpose() * b).normalized()).angle() / kDeg;
}

// Box-filtered (over a pixel footprint of width w, in squares) +-1 parity of floor(x): an anti-aliased edge.
double FilteredParity(double x, double w) {
  const double n = std::floor(x);
  const double parity = (static_cast<long>(n) % 2 == 0) ? 1.0 : -1.0;
  return parity * std::min(1.0, 2.0 * std::min(x - n, n + 1.0 - x) / w);
}

// Box-filtered indicator of lo <= x <= hi.
double FilteredInside(double x, double lo, double hi, double w) {
  return std::clamp(0.5 + std::min(x - lo, hi - x) / w, 0.0, 1.0);
}

// Renders a 9x6 board of `square_m` squares seen at camera_T_target by a distortion-free camera `k`, on white;
// the outer square beyond the first inner corner is dark (the orientation skillctl assumes).
cv::Mat RenderBoard(const Eigen::Matrix3d& k, const Eigen::Isometry3d& camera_T_target, double square_m,
                    cv::Size size) {
  constexpr int kColumns = 9, kRows = 6;
  Eigen::Matrix3d h;
  h << camera_T_target.linear().col(0), camera_T_target.linear().col(1), camera_T_target.translation();
  const Eigen::Matrix3d pixel_to_board = (k * h).inverse();
  auto board = [&](double u, double v) {
    const Eigen::Vector3d b = pixel_to_board * Eigen::Vector3d(u, v, 1.0);
    return Eigen::Vector2d(b.x() / b.z() / square_m, b.y() / b.z() / square_m);
  };
  cv::Mat image(size, CV_8UC3);
  for (int v = 0; v < size.height; ++v) {
    for (int u = 0; u < size.width; ++u) {
      const Eigen::Vector2d b = board(u, v);
      const Eigen::Vector2d du = board(u + 0.5, v) - board(u - 0.5, v), dv = board(u, v + 0.5) - board(u, v - 0.5);
      const double wx = std::abs(du.x()) + std::abs(dv.x()), wy = std::abs(du.y()) + std::abs(dv.y());
      const double checker = FilteredParity(b.x(), wx) * FilteredParity(b.y(), wy);
      const double inside = FilteredInside(b.x(), -1.0, kColumns, wx) * FilteredInside(b.y(), -1.0, kRows, wy);
      const auto level = cv::saturate_cast<std::uint8_t>(inside * (130.0 - 105.0 * checker) + (1.0 - inside) * 235.0);
      image.at<cv::Vec3b>(v, u) = cv::Vec3b(level, level, level);
    }
  }
  cv::GaussianBlur(image, image, cv::Size(0, 0), 0.7);
  return image;
}

// The synthetic cell: a 640 x 480 camera 1 m over the table looking down, a board hanging under a gripper whose z
// points down, and robot poses that tilt the gripper up to ~20 deg (general) or only turn it about z (SCARA).
struct Scene {
  skill::learning::CameraCalibration camera;  // intrinsics and the true base_T_camera
  Eigen::Isometry3d gripper_T_target;
  std::vector<Eigen::Isometry3d> base_T_gripper;
  std::vector<Eigen::Isometry3d> camera_T_target;
};

Scene MakeScene(int count, bool scara, std::uint64_t seed) {
  Scene s;
  s.camera.width = 640;
  s.camera.height = 480;
  s.camera.camera_matrix << 520.0, 0.0, 319.5, 0.0, 520.0, 239.5, 0.0, 0.0, 1.0;
  s.camera.base_T_camera = Pose(Eigen::Vector3d(skill::core::kPi, 0.0, 0.0), Eigen::Vector3d(0.3, 0.0, 1.0)) *
                           Pose(Eigen::Vector3d(0.03, -0.02, 0.4), Eigen::Vector3d::Zero());
  s.camera.table_z = 0.01;
  // The board's z (into the board) is the gripper's z, which points down, so the printed side faces the camera;
  // the board's centre (0.1, 0.0625) sits 8 cm below the gripper origin.
  s.gripper_T_target = Pose(Eigen::Vector3d(0.0, 0.0, 0.2), Eigen::Vector3d::Zero()) *
                       Pose(Eigen::Vector3d::Zero(), Eigen::Vector3d(-0.1, -0.0625, 0.08));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(0.24, 0.36), uy(-0.08, 0.08), uz(0.3, 0.42), uyaw(-0.8, 0.8),
      utilt(-0.35, 0.35);
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector3d tilt = scara ? Eigen::Vector3d::Zero() : Eigen::Vector3d(utilt(rng), utilt(rng), 0.0);
    const Eigen::Isometry3d g = Pose(Eigen::Vector3d(0.0, 0.0, uyaw(rng)), Eigen::Vector3d(ux(rng), uy(rng), uz(rng))) *
                                Pose(tilt, Eigen::Vector3d::Zero()) *
                                Pose(Eigen::Vector3d(skill::core::kPi, 0.0, 0.0), Eigen::Vector3d::Zero());
    s.base_T_gripper.push_back(g);
    s.camera_T_target.push_back(s.camera.base_T_camera.inverse() * g * s.gripper_T_target);
  }
  return s;
}

cv::Mat ToCv(const Eigen::Isometry3d& t) {
  cv::Mat m;
  const Eigen::Matrix4d e = t.matrix();
  cv::eigen2cv(e, m);
  return m;
}

class CalibrateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("calibrate_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::string Write(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name), std::ios::binary) << text;
    return Path(name);
  }

  // POSES.yaml with the given sequences (a sequence is left out when empty).
  std::string WritePoses(const std::string& name, const std::vector<Eigen::Isometry3d>& base_T_gripper,
                         const std::vector<Eigen::Isometry3d>& camera_T_target) const {
    cv::FileStorage fs(Path(name), cv::FileStorage::WRITE);
    if (!base_T_gripper.empty()) {
      fs << "base_T_gripper"
         << "[";
      for (const auto& t : base_T_gripper) fs << ToCv(t);
      fs << "]";
    }
    if (!camera_T_target.empty()) {
      fs << "camera_T_target"
         << "[";
      for (const auto& t : camera_T_target) fs << ToCv(t);
      fs << "]";
    }
    fs.release();
    return Path(name);
  }

  Result Run(const std::string& args) const {
    const std::string out = Path("stdout"), err = Path("stderr");
    const std::string cmd = std::string(SKILL_BINARY_DIR) + "/client/skillctl " + args + " >" + out + " 2>" + err;
    const int status = std::system(cmd.c_str());
    auto slurp = [](const std::string& p) {
      std::ifstream f(p);
      return std::string(std::istreambuf_iterator<char>(f), {});
    };
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(out), slurp(err)};
  }

  static std::string Photos() {
    std::string s;
    for (int i : {1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14}) {
      char name[64];
      std::snprintf(name, sizeof name, "/chessboard/left%02d.jpg", i);
      s += " " + std::string(SKILL_TEST_DATA_DIR) + name;
    }
    return s;
  }

  fs::path dir_;
};

// Verifies that calibrate camera on the 13 real photos writes a calibration that reads back with the intrinsics
// of a 640 x 480 camera, identity base_T_camera and table_z 0, and prints the RMS and per-view errors.
TEST_F(CalibrateTest, CameraFromRealPhotos) {
  const Result r =
      Run("calibrate camera --images" + Photos() + " --pattern 9x6 --square 0.025 --out " + Path("calib.yaml"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const skill::learning::CameraCalibration c = skill::client::ReadCalibration(Path("calib.yaml"));
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  EXPECT_NEAR(c.camera_matrix(0, 0), 530.0, 30.0);
  EXPECT_NEAR(c.camera_matrix(1, 1), 530.0, 30.0);
  EXPECT_NEAR(c.camera_matrix(0, 2), 320.0, 40.0);
  EXPECT_NEAR(c.camera_matrix(1, 2), 240.0, 40.0);
  EXPECT_TRUE(c.base_T_camera.matrix().isIdentity(0.0));
  EXPECT_EQ(c.table_z, 0.0);
  EXPECT_NE(r.out.find("from 13 of 13 images"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("RMS reprojection error 0."), std::string::npos) << r.out;  // sub-pixel
  EXPECT_NE(r.out.find("left14.jpg  0."), std::string::npos) << r.out;
}

// Verifies that a photo without the board is reported as rejected, not fatal, when enough others remain.
TEST_F(CalibrateTest, CameraReportsRejectedPhotos) {
  skill::client::WritePng(Path("blank.png"), cv::Mat(480, 640, CV_8UC3, cv::Scalar(128, 128, 128)));
  const Result r =
      Run("calibrate camera --images" + Photos() + " " + Path("blank.png") + " --out " + Path("calib.yaml"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("from 13 of 14 images"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("blank.png  rejected: no 9x6 chessboard found"), std::string::npos) << r.out;
}

// Verifies that hand-eye on a synthetic POSES.yaml (board poses given) writes the true base_T_camera (to 1e-6),
// keeps the intrinsics and table_z, and prints the residuals.
TEST_F(CalibrateTest, HandEyeFromPosesFile) {
  const Scene s = MakeScene(12, false, 4);
  skill::learning::CameraCalibration start = s.camera;
  start.base_T_camera = Eigen::Isometry3d::Identity();
  skill::client::WriteCalibration(Path("calib.yaml"), start);
  const std::string poses = WritePoses("poses.yaml", s.base_T_gripper, s.camera_T_target);
  const Result r = Run("calibrate hand-eye --calibration " + Path("calib.yaml") + " --poses " + poses + " --out " +
                       Path("calib.yaml"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const skill::learning::CameraCalibration c = skill::client::ReadCalibration(Path("calib.yaml"));
  EXPECT_TRUE(MatrixNear(c.base_T_camera.matrix(), s.camera.base_T_camera.matrix(), 1e-6));
  EXPECT_EQ(c.camera_matrix, s.camera.camera_matrix);
  EXPECT_EQ(c.table_z, s.camera.table_z);
  EXPECT_NE(r.out.find("position rms 0.000 mm"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("pose 11"), std::string::npos) << r.out;

  // The SCARA solver through the command line, with the board origin's true height offset.
  const Scene scara = MakeScene(10, true, 6);
  const double offset =
      (scara.base_T_gripper[0] * scara.gripper_T_target).translation().z() - scara.base_T_gripper[0].translation().z();
  const std::string scara_poses = WritePoses("scara.yaml", scara.base_T_gripper, scara.camera_T_target);
  const Result bad = Run("calibrate hand-eye --calibration " + Path("calib.yaml") + " --poses " + scara_poses +
                         " --out " + Path("scara_calib.yaml"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("--method scara"), std::string::npos) << bad.err;
  char offset_text[32];
  std::snprintf(offset_text, sizeof offset_text, "%.17g", offset);
  const Result ok = Run("calibrate hand-eye --calibration " + Path("calib.yaml") + " --poses " + scara_poses +
                        " --method scara --target-z-offset " + offset_text + " --out " + Path("scara_calib.yaml"));
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_TRUE(MatrixNear(skill::client::ReadCalibration(Path("scara_calib.yaml")).base_T_camera.matrix(),
                         scara.camera.base_T_camera.matrix(), 1e-6));
}

// Verifies the whole image path: board poses measured from rendered photos of the board in the gripper, and
// table_z from a rendered photo of the board on the table, give base_T_camera and table_z close to the truth.
TEST_F(CalibrateTest, HandEyeFromImages) {
  const Scene s = MakeScene(10, false, 9);
  skill::learning::CameraCalibration start = s.camera;
  start.base_T_camera = Eigen::Isometry3d::Identity();
  start.table_z = 0.0;
  skill::client::WriteCalibration(Path("calib.yaml"), start);
  std::string images;
  for (std::size_t i = 0; i < s.camera_T_target.size(); ++i) {
    const std::string name = Path("pose" + std::to_string(i) + ".png");
    skill::client::WritePng(name, RenderBoard(s.camera.camera_matrix, s.camera_T_target[i], 0.025, cv::Size(640, 480)));
    images += " " + name;
  }
  const double thickness = 0.003;
  const Eigen::Isometry3d base_T_table_board =
      Pose(Eigen::Vector3d::Zero(), Eigen::Vector3d(0.22, 0.02, s.camera.table_z + thickness)) *
      Pose(Eigen::Vector3d(skill::core::kPi, 0.0, 0.0), Eigen::Vector3d::Zero()) *
      Pose(Eigen::Vector3d(0.0, 0.0, 0.5), Eigen::Vector3d::Zero());
  skill::client::WritePng(Path("table.png"),
                          RenderBoard(s.camera.camera_matrix, s.camera.base_T_camera.inverse() * base_T_table_board,
                                      0.025, cv::Size(640, 480)));
  const std::string poses = WritePoses("poses.yaml", s.base_T_gripper, {});
  const Result r = Run("calibrate hand-eye --calibration " + Path("calib.yaml") + " --poses " + poses + " --images" +
                       images + " --pattern 9x6 --square 0.025 --table-image " + Path("table.png") +
                       " --board-thickness 0.003 --out " + Path("out.yaml"));
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const skill::learning::CameraCalibration c = skill::client::ReadCalibration(Path("out.yaml"));
  const double mm = 1000.0 * (c.base_T_camera.translation() - s.camera.base_T_camera.translation()).norm();
  const double deg = AngleDeg(c.base_T_camera.linear(), s.camera.base_T_camera.linear());
  EXPECT_LT(mm, 3.0);
  EXPECT_LT(deg, 0.3);
  EXPECT_NEAR(c.table_z, s.camera.table_z, 2e-3);
  std::printf(
      "[measured] hand-eye from 10 rendered 640x480 photos: base_T_camera error %.3f mm %.4f deg, table_z "
      "error %.3f mm\n",
      mm, deg, 1000.0 * (c.table_z - s.camera.table_z));
}

struct Case {
  const char* name;
  std::string args;
  std::vector<std::string> expect;
};

// Verifies that calibrate camera's bad inputs give a message naming the file or flag, and a non-zero exit.
TEST_F(CalibrateTest, CameraBadInputsNameTheFileOrFlag) {
  const std::string not_image = Write("notes.jpg", "this is not a JPEG\n");
  for (int i = 0; i < 3; ++i) {
    skill::client::WritePng(Path("blank" + std::to_string(i) + ".png"),
                            cv::Mat(480, 640, CV_8UC3, cv::Scalar::all(90)));
  }
  const std::vector<Case> cases = {
      {"missing image",
       "calibrate camera --images " + Path("absent.jpg") + " --out " + Path("o.yaml"),
       {"absent.jpg", "cannot open"}},
      {"non-image file",
       "calibrate camera --images" + Photos() + " " + not_image + " --out " + Path("o.yaml"),
       {"notes.jpg"}},
      {"no board in the images",
       "calibrate camera --images " + Path("blank0.png") + " " + Path("blank1.png") + " " + Path("blank2.png") +
           " --out " + Path("o.yaml"),
       {"--images", "only 0 of 3 images", "blank0.png: no 9x6 chessboard found"}},
      {"bad pattern",
       "calibrate camera --images" + Photos() + " --pattern 9by6 --out " + Path("o.yaml"),
       {"--pattern", "9by6"}},
      {"bad square",
       "calibrate camera --images" + Photos() + " --square -1 --out " + Path("o.yaml"),
       {"--square", "square size must be finite and > 0 m, got -1"}},
      {"bad size", "calibrate camera --images" + Photos() + " --size 640 --out " + Path("o.yaml"), {"--size", "640"}},
  };
  for (const Case& c : cases) {
    const Result r = Run(c.args);
    EXPECT_NE(r.exit_code, 0) << c.name;
    for (const std::string& e : c.expect) EXPECT_NE(r.err.find(e), std::string::npos) << c.name << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists(Path("o.yaml")));
}

// Verifies that malformed poses and calibration files give a message naming the file and key, and a non-zero exit.
TEST_F(CalibrateTest, HandEyeBadFilesNameTheFileAndKey) {
  const Scene s = MakeScene(6, false, 2);
  skill::client::WriteCalibration(Path("calib.yaml"), s.camera);
  const std::string no_gripper = WritePoses("no_gripper.yaml", {}, s.camera_T_target);
  const std::string no_camera = WritePoses("no_camera.yaml", s.base_T_gripper, {});
  std::vector<Eigen::Isometry3d> short_list(s.camera_T_target.begin(), s.camera_T_target.end() - 1);
  const std::string mismatched = WritePoses("mismatched.yaml", s.base_T_gripper, short_list);
  const std::string not_4x4 = Write("not4x4.yaml",
                                    "%YAML:1.0\n---\nbase_T_gripper:\n  - !!opencv-matrix\n"
                                    "    rows: 3\n    cols: 3\n    dt: d\n"
                                    "    data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n");
  std::vector<Eigen::Isometry3d> skewed = s.base_T_gripper;
  skewed[2].matrix()(0, 0) = 1.5;
  const std::string not_rotation = WritePoses("skewed.yaml", skewed, s.camera_T_target);
  const std::string calib = " --calibration " + Path("calib.yaml") + " --out " + Path("out.yaml");
  const std::vector<Case> cases = {
      {"missing calibration",
       "calibrate hand-eye --calibration " + Path("absent.yaml") + " --poses " + no_camera + " --out " +
           Path("out.yaml"),
       {"absent.yaml", "cannot open"}},
      {"missing poses file",
       "calibrate hand-eye --poses " + Path("absent_poses.yaml") + calib,
       {"absent_poses.yaml", "cannot open"}},
      {"poses missing base_T_gripper",
       "calibrate hand-eye --poses " + no_gripper + calib,
       {"no_gripper.yaml", "missing key 'base_T_gripper'"}},
      {"poses missing camera_T_target",
       "calibrate hand-eye --poses " + no_camera + calib,
       {"no_camera.yaml", "missing key 'camera_T_target'"}},
      {"count mismatch",
       "calibrate hand-eye --poses " + mismatched + calib,
       {"mismatched.yaml", "'base_T_gripper' has 6 matrices but 'camera_T_target' has 5"}},
      {"not 4x4", "calibrate hand-eye --poses " + not_4x4 + calib, {"not4x4.yaml", "base_T_gripper[0] is 3x3"}},
      {"not a rotation",
       "calibrate hand-eye --poses " + not_rotation + calib,
       {"skewed.yaml", "poses[2].base_T_gripper rotation must be orthonormal"}},
  };
  for (const Case& c : cases) {
    const Result r = Run(c.args);
    EXPECT_NE(r.exit_code, 0) << c.name;
    for (const std::string& e : c.expect) EXPECT_NE(r.err.find(e), std::string::npos) << c.name << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists(Path("out.yaml")));
}

// Verifies that bad hand-eye flags and board photos give a message naming the flag or photo, and a non-zero exit.
TEST_F(CalibrateTest, HandEyeBadFlagsAndPhotosNameThem) {
  for (int i = 0; i < 3; ++i) {
    skill::client::WritePng(Path("blank" + std::to_string(i) + ".png"),
                            cv::Mat(480, 640, CV_8UC3, cv::Scalar::all(90)));
  }
  const Scene s = MakeScene(6, false, 2);
  skill::client::WriteCalibration(Path("calib.yaml"), s.camera);
  const std::string with_camera = WritePoses("poses.yaml", s.base_T_gripper, s.camera_T_target);
  const std::string no_camera = WritePoses("no_camera.yaml", s.base_T_gripper, {});
  const std::string calib = " --calibration " + Path("calib.yaml") + " --out " + Path("out.yaml");
  std::string blanks;
  for (int i = 0; i < 6; ++i) blanks += " " + Path("blank" + std::to_string(i % 3) + ".png");
  const std::vector<Case> cases = {
      {"unknown method",
       "calibrate hand-eye --poses " + with_camera + calib + " --method magic",
       {"--method", "magic"}},
      {"scara without offset",
       "calibrate hand-eye --poses " + with_camera + calib + " --method scara",
       {"--target-z-offset"}},
      {"images without square",
       "calibrate hand-eye --poses " + no_camera + calib + " --images " + Path("blank0.png"),
       {"--square"}},
      {"image count",
       "calibrate hand-eye --poses " + no_camera + calib + " --square 0.025 --images " + Path("blank0.png"),
       {"--images", "1 images for 6 poses"}},
      {"photo without the board",
       "calibrate hand-eye --poses " + no_camera + calib + " --square 0.025 --images" + blanks,
       {"blank0.png: no 9x6 chessboard found in the image"}},
  };
  for (const Case& c : cases) {
    const Result r = Run(c.args);
    EXPECT_NE(r.exit_code, 0) << c.name;
    for (const std::string& e : c.expect) EXPECT_NE(r.err.find(e), std::string::npos) << c.name << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists(Path("out.yaml")));
}

}  // namespace
