#include "client/calibration_io.h"

#include <limits>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

#include "client/opencv_yaml.h"
#include "client/trajectory_io.h"
#include "core/error.h"

namespace skill::client {
namespace {

[[noreturn]] void Fail(const std::string& path, const std::string& why) { throw InputError(path + ": " + why); }

// A calibration file is a few hundred bytes; this bounds what is read before parsing.
constexpr std::size_t kMaxCalibrationBytes = 1 << 20;

template <int R, int C>
Eigen::Matrix<double, R, C> ReadMatrix(const YAML::Node& root, const std::string& path, const char* key,
                                       const std::vector<std::pair<int, int>>& shapes) {
  const OpenCvMatrix m = ReadOpenCvMatrix(root[key], path, std::string("key '") + key + "'", shapes);
  Eigen::Matrix<double, R, C> out;  // the values row-major, as OpenCV lays them out; a 1x5 row fills the 5x1 column
  for (int i = 0; i < R * C; ++i) out(i / C, i % C) = m.data[static_cast<std::size_t>(i)];
  return out;
}

}  // namespace

// Parsed with yaml-cpp (client/opencv_yaml), not OpenCV's FileStorage: OpenCV 4.6's YAML parser never returns on
// some crafted files (tests/data/fuzz/calibration_opencv_parser_hang.yaml).
learning::CameraCalibration ReadCalibration(const std::string& path) {
  const YAML::Node root = LoadOpenCvYaml(path, "calibration file", kMaxCalibrationBytes);
  learning::CameraCalibration c;
  c.camera_matrix = ReadMatrix<3, 3>(root, path, "camera_matrix", {{3, 3}});
  c.distortion = ReadMatrix<5, 1>(root, path, "distortion_coefficients", {{1, 5}, {5, 1}});
  c.base_T_camera.matrix() = ReadMatrix<4, 4>(root, path, "base_T_camera", {{4, 4}});
  c.table_z = ReadOpenCvNumber(root["table_z"], path, "key 'table_z'");
  constexpr long long kMaxSide = std::numeric_limits<int>::max();
  if (root["image_width"].IsDefined()) {
    c.width = static_cast<int>(ReadOpenCvInteger(root["image_width"], path, "key 'image_width'", 1, kMaxSide));
  }
  if (root["image_height"].IsDefined()) {
    c.height = static_cast<int>(ReadOpenCvInteger(root["image_height"], path, "key 'image_height'", 1, kMaxSide));
  }
  try {
    c.CheckInvariants();
  } catch (const learning::LearningError& e) {
    Fail(path, e.what());
  }
  return c;
}

void WriteCalibration(const std::string& path, const learning::CameraCalibration& c) {
  try {
    c.CheckInvariants();
  } catch (const learning::LearningError& e) {
    Fail(path, std::string("refusing to write an invalid calibration: ") + e.what());
  }
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::WRITE)) Fail(path, "cannot write");
    cv::Mat k, d, t;
    cv::eigen2cv(c.camera_matrix, k);
    const Eigen::Matrix<double, 1, 5> row = c.distortion.transpose();
    cv::eigen2cv(row, d);
    const Eigen::Matrix4d m = c.base_T_camera.matrix();
    cv::eigen2cv(m, t);
    fs << "camera_matrix" << k << "distortion_coefficients" << d << "base_T_camera" << t << "table_z" << c.table_z
       << "image_width" << c.width << "image_height" << c.height;
    fs.release();
  } catch (const cv::Exception& e) {
    Fail(path, "cannot write: " + e.msg);
  }
}

}  // namespace skill::client
