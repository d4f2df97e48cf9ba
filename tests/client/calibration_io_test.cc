#include "client/calibration_io.h"

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "client/opencv_yaml.h"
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
      {"twice.yaml", head + k + d + t + "table_z: 0.\ntable_z: 1.\n", "the key 'table_z' twice"},
      {"count.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1., 0., 0., 0., 1., 0., 0., 0.]\n" +
           d + t + "table_z: 0.\n",
       "data has 8 values, rows x cols is 9"},
      {"nan.yaml", head + k + d + t + "table_z: .nan\n", "key 'table_z' is not finite"},
      {"inf.yaml",
       head + k + "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [0., -.Inf, 0., 0., 0.]\n" +
           t + "table_z: 0.\n",
       "data[1] is not finite"},
      {"channels.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: 3d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "'camera_matrix' is 3x1, expected 3x3"},
      {"dt.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: 3d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "dt '3d' is not a single-channel type"},
      {"uchar.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: u\n  data: [1, 0, 0, 0, 256, 0, 0, 0, 1]\n" +
           d + t + "table_z: 0.\n",
       "data[4] is 256, not a value of dt 'u'"},
      {"quoted.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: \"3\"\n  cols: 3\n  dt: d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "rows and cols are not both integers"},
      {"width.yaml", head + k + d + t + "table_z: 0.\nimage_width: 1920.5\n", "key 'image_width' is not an integer"},
      {"width0.yaml", head + k + d + t + "table_z: 0.\nimage_width: 0\n", "key 'image_width' is 0, outside [1,"},
      {"version.yaml", "%YAML:2.0\n---\n" + k + d + t + "table_z: 0.\n", "is not %YAML:1.x"},
      {"sequence.yaml", head + "- 1\n- 2\n", "top level of the document is not a mapping"},
      // The fuzzer's input: "rows:$3" is no integer, and OpenCV would allocate what it read as a shape (48 GiB).
      // yaml-cpp finds no map value in it.
      {"rows_not_int.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows:$3\n  cols: 3\n  dt: d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "line 5, column 7: illegal map value"},
      {"rows_real.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 3.\n  cols: 3\n  dt: d\n  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n" +
           d + t + "table_z: 0.\n",
       "rows and cols are not both integers"},
      {"rows_huge.yaml",
       head + "camera_matrix: !!opencv-matrix\n  rows: 200000\n  cols: 60000\n  dt: d\n  data: [1.]\n" +
           d + t + "table_z: 0.\n",
       "'camera_matrix' is 200000x60000, expected 3x3"},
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
  // More than 1 MiB is refused before it is parsed.
  const std::string big = Write("big.yaml", head + k + d + t + "table_z: 0.\n# " + std::string(1 << 20, 'x') + "\n");
  try {
    ReadCalibration(big);
    ADD_FAILURE() << "big.yaml: no throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("larger than 1048576 bytes"), std::string::npos) << e.what();
  }
  fs::remove(big);
}

// Verifies that both forms of the version-1 header (OpenCV's `%YAML:1.0`, the standard `%YAML 1.2`), a byte order
// mark before it and no header at all read the same calibration, with yaml-cpp's line numbers still the file's.
TEST(CalibrationIoTest, TakesOpenCvAndStandardHeaders) {
  learning::CameraCalibration c = sim::TopDownKinectCalibration(0.27, -0.03, 1.1, 0.012);
  const std::string path = TempPath("header.yaml");
  WriteCalibration(path, c);
  std::ifstream in(path);
  const std::string written((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(written.rfind("%YAML:1.0\n---\n", 0), 0u) << "OpenCV no longer writes its header: " << written.substr(0, 20);
  const std::string body = written.substr(std::string("%YAML:1.0\n").size());
  for (const std::string& head : {std::string("%YAML:1.0\n"), std::string("%YAML 1.2\n"), std::string("%YAML:1.0 \r\n"),
                                  std::string("\xEF\xBB\xBF%YAML:1.0\n"), std::string()}) {
    const learning::CameraCalibration r = ReadCalibration(Write("header.yaml", head + body));
    EXPECT_EQ(r.camera_matrix, c.camera_matrix) << head;
    EXPECT_EQ(r.base_T_camera.matrix(), c.base_T_camera.matrix()) << head;
  }
  for (const std::string& head : {std::string("%YAML:1.\n"), std::string("%YAML1.0\n"), std::string("%YAML: 1.0\n")}) {
    EXPECT_THROW(ReadCalibration(Write("header.yaml", head + body)), InputError) << head;
  }
  try {
    ReadCalibration(Write("header.yaml", "%YAML:1.0\n---\ntable_z: 1\nimage_width: c: d\nimage_height: 2\n"));
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("line 4, column 15: illegal map value"), std::string::npos) << e.what();
  }
  fs::remove(path);
}

// Verifies that matrices written by cv::FileStorage (doubles of every magnitude, subnormals, the largest, integers;
// floats; small integer types) read back with our reader equal to the bit to what was written, and to what OpenCV's
// own reader makes of the same file. The one value OpenCV's writer changes is -0, which it writes "0.": both
// readers then read +0.
TEST(CalibrationIoTest, ReadsWhatOpenCvWritesToTheBit) {
  std::mt19937_64 random(19);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_int_distribution<int> exponent(-320, 300);
  const std::string path = TempPath("opencv.yaml");
  for (int round = 0; round < 20; ++round) {
    cv::Mat d(4, 4, CV_64F), f(1, 5, CV_32F), i(3, 3, CV_32S), u(5, 1, CV_8U), s(3, 3, CV_16S);
    for (int j = 0; j < 16; ++j) d.at<double>(j) = unit(random) * std::pow(10.0, exponent(random));
    d.at<double>(0) = -0.0;
    d.at<double>(1) = std::numeric_limits<double>::denorm_min();
    d.at<double>(2) = std::numeric_limits<double>::max();
    d.at<double>(3) = 1060.0;
    d.at<double>(4) = -std::numeric_limits<double>::min();
    for (int j = 0; j < 5; ++j) f.at<float>(j) = static_cast<float>(unit(random) * std::pow(10.0, exponent(random) % 38));
    for (int j = 0; j < 9; ++j) i.at<int>(j) = static_cast<int>(unit(random) * 2147483647.0);
    i.at<int>(0) = std::numeric_limits<int>::min();
    for (int j = 0; j < 5; ++j) u.at<unsigned char>(j) = static_cast<unsigned char>(j * 63);
    for (int j = 0; j < 9; ++j) s.at<short>(j) = static_cast<short>(unit(random) * 32767.0);
    {
      cv::FileStorage out(path, cv::FileStorage::WRITE);
      out << "d" << d << "f" << f << "i" << i << "u" << u << "s" << s;
    }
    cv::FileStorage opencv(path, cv::FileStorage::READ);
    const YAML::Node root = LoadOpenCvYaml(path, "test file", 1 << 20);
    for (const char* key : {"d", "f", "i", "u", "s"}) {
      cv::Mat expected;
      opencv[key] >> expected;
      expected.convertTo(expected, CV_64F);
      const OpenCvMatrix m = ReadOpenCvMatrix(root[key], path, key, {{expected.rows, expected.cols}});
      ASSERT_EQ(m.rows, expected.rows);
      ASSERT_EQ(m.cols, expected.cols);
      ASSERT_EQ(m.data.size(), expected.total());
      EXPECT_EQ(std::memcmp(m.data.data(), expected.ptr<double>(), m.data.size() * sizeof(double)), 0)
          << "round " << round << ", key " << key;
    }
    cv::Mat written;
    d.copyTo(written);
    written.at<double>(0) = 0.0;  // -0, written "0." by OpenCV
    const OpenCvMatrix m = ReadOpenCvMatrix(root["d"], path, "d", {{4, 4}});
    EXPECT_EQ(std::memcmp(m.data.data(), written.ptr<double>(), 16 * sizeof(double)), 0) << "round " << round;
    cv::Mat f64, i64, u64, s64;
    f.convertTo(f64, CV_64F);
    i.convertTo(i64, CV_64F);
    u.convertTo(u64, CV_64F);
    s.convertTo(s64, CV_64F);
    for (const auto& [key, mat] : {std::pair<const char*, cv::Mat>{"f", f64}, {"i", i64}, {"u", u64}, {"s", s64}}) {
      const OpenCvMatrix n = ReadOpenCvMatrix(root[key], path, key, {{mat.rows, mat.cols}});
      EXPECT_EQ(std::memcmp(n.data.data(), mat.ptr<double>(), n.data.size() * sizeof(double)), 0)
          << "round " << round << ", key " << key;
    }
  }
  fs::remove(path);
}

// Verifies that the input on which OpenCV 4.6's FileStorage YAML parser never returns (fuzz/fuzz_calibration_yaml
// found it; with its broken header or a valid one) is refused at once.
TEST(CalibrationIoTest, RefusesTheInputThatHangsOpenCvsParserAtOnce) {
  for (const char* name : {"calibration_opencv_parser_hang.yaml", "calibration_opencv_parser_hang_valid_header.yaml"}) {
    const std::string path = std::string(SKILL_TEST_DATA_DIR) + "/fuzz/" + name;
    ASSERT_TRUE(fs::exists(path)) << path;
    const auto start = std::chrono::steady_clock::now();
    EXPECT_THROW(ReadCalibration(path), InputError) << name;
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 1.0) << name;
  }
}

}  // namespace
}  // namespace skill::client
