#include "client/calibration_io.h"

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "client/trajectory_io.h"
#include "sim/cell.h"

namespace skill::client {
namespace {

namespace fs = std::filesystem;

std::string TempPath(const std::string& name) {
  return (fs::temp_directory_path() / ("calibration_io_" + std::to_string(::getpid()) + "_" + name)).string();
}

std::string Write(const std::string& name, const std::string& text) {
  const std::string p = TempPath(name);
  std::ofstream(p) << text;
  return p;
}

// Verifies that a written calibration reads back exactly, distortion and odd rotations included.
TEST(CalibrationIoTest, RoundTripsExactly) {
  learning::CameraCalibration c = sim::TopDownKinectCalibration(0.27, -0.03, 1.1, 0.012);
  c.distortion << 0.1, -0.05, 1e-3, -5e-4, 0.01;
  c.base_T_camera.rotate(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  const std::string path = TempPath("round.yaml");
  WriteCalibration(path, c);
  const learning::CameraCalibration r = ReadCalibration(path);
  EXPECT_EQ(r.camera_matrix, c.camera_matrix);
  EXPECT_EQ(r.distortion, c.distortion);
  EXPECT_EQ(r.base_T_camera.matrix(), c.base_T_camera.matrix());
  EXPECT_EQ(r.table_z, c.table_z);
  EXPECT_EQ(r.width, 1920);
  EXPECT_EQ(r.height, 1080);
  fs::remove(path);
}

// Verifies that a missing key, a wrong shape, a broken file and an invalid calibration are refused with
// the file and the key or field named.
TEST(CalibrationIoTest, RefusesBadFiles) {
  const std::string k = "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                        "  data: [1060., 0., 959.5, 0., 1060., 539.5, 0., 0., 1.]\n";
  const std::string d = "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n"
                        "  data: [0., 0., 0., 0., 0.]\n";
  const std::string t = "base_T_camera: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: d\n"
                        "  data: [1., 0., 0., 0.25, 0., -1., 0., 0., 0., 0., -1., 1., 0., 0., 0., 1.]\n";
  const std::string head = "%YAML:1.0\n---\n";
  EXPECT_NO_THROW(ReadCalibration(Write("ok.yaml", head + k + d + t + "table_z: 0.\n")));
  struct Case {
    std::string name, text, expect;
  };
  const std::vector<Case> cases = {
      {"no_table.yaml", head + k + d + t, "missing key 'table_z'"},
      {"no_k.yaml", head + d + t + "table_z: 0.\n", "missing key 'camera_matrix'"},
      {"no_t.yaml", head + k + d + "table_z: 0.\n", "missing key 'base_T_camera'"},
      {"shape.yaml",
       head + k + "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 4\n  dt: d\n  data: [0., 0., 0., 0.]\n" +
           t + "table_z: 0.\n",
       "'distortion_coefficients' is 1x4"},
      {"fx.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [-1., 0., 959.5, 0., 1060., 539.5, 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "fx"},
      {"junk.yaml", "this is not yaml: [\n", "junk.yaml"},
      // The fuzzer's input: "rows:$3" is no integer, and OpenCV would allocate what it read as a shape (48 GiB).
      {"rows_not_int.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows:$3\n  cols: 3\n  dt: d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "rows and cols are not both integers"},
  };
  for (const Case& c : cases) {
    const std::string p = Write(c.name, c.text);
    try {
      ReadCalibration(p);
      ADD_FAILURE() << c.name << ": no throw";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.name), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(c.expect), std::string::npos) << c.name << ": " << e.what();
    }
    fs::remove(p);
  }
  EXPECT_THROW(ReadCalibration(TempPath("absent.yaml")), InputError);
}

}  // namespace
}  // namespace skill::client
