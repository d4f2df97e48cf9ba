#include "client/calibration_io.h"

#include <fstream>
#include <new>
#include <stdexcept>

#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

#include "client/trajectory_io.h"
#include "core/error.h"

namespace skill::client {
namespace {

[[noreturn]] void Fail(const std::string& path, const std::string& why) { throw InputError(path + ": " + why); }

template <int R, int C>
Eigen::Matrix<double, R, C> ReadMatrix(const cv::FileStorage& fs, const std::string& path, const char* key) {
  const cv::FileNode node = fs[key];
  if (node.empty()) Fail(path, std::string("missing key '") + key + "'");
  // The declared shape before OpenCV allocates it (fuzz/fuzz_calibration_yaml: rows and cols asking for 48 GiB).
  // A shape that is not two integers is refused too: OpenCV would read one anyway and allocate what it makes of it
  // (a "rows:$3" key asked for 48 GiB under the fuzzer's ASan build).
  if (node.isMap()) {
    if (!node["rows"].isInt() || !node["cols"].isInt()) {
      Fail(path, std::string("key '") + key + "': its rows and cols are not both integers");
    }
    const int rows = static_cast<int>(node["rows"]), cols = static_cast<int>(node["cols"]);
    if (static_cast<long long>(rows) * cols != R * C) {
      Fail(path, std::string("key '") + key + "' is " + std::to_string(rows) + "x" + std::to_string(cols) +
                     ", expected " + std::to_string(R == 5 ? 1 : R) + "x" + std::to_string(R == 5 ? 5 : C));
    }
  }
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception& e) {
    Fail(path, std::string("key '") + key + "' is not a matrix: " + e.msg);
  }
  if (m.empty() || m.rows * m.cols != R * C || (m.rows != R && !(R == 5 && m.rows == 1 && m.cols == 5))) {
    Fail(path, std::string("key '") + key + "' is " + std::to_string(m.rows) + "x" + std::to_string(m.cols) +
                   ", expected " + std::to_string(R == 5 ? 1 : R) + "x" + std::to_string(R == 5 ? 5 : C));
  }
  m.convertTo(m, CV_64F);
  Eigen::Matrix<double, R, C> out;
  m = m.reshape(1, R);
  cv::cv2eigen(m, out);
  return out;
}

double ReadNumber(const cv::FileStorage& fs, const std::string& path, const char* key, bool required,
                  double fallback) {
  const cv::FileNode node = fs[key];
  if (node.empty()) {
    if (required) Fail(path, std::string("missing key '") + key + "'");
    return fallback;
  }
  if (!node.isReal() && !node.isInt()) Fail(path, std::string("key '") + key + "' is not a number");
  return static_cast<double>(node);
}

}  // namespace

learning::CameraCalibration ReadCalibration(const std::string& path) {
  // Checked here first: OpenCV would also log its own complaint to stderr.
  if (!std::ifstream(path).good()) Fail(path, "cannot open calibration file");
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) Fail(path, "cannot open calibration file");
  } catch (const cv::Exception& e) {
    Fail(path, "not a calibration file (OpenCV FileStorage YAML): " + e.msg);
  } catch (const std::length_error& e) {
    // OpenCV's parser rethrows what its string handling throws on a crafted file (fuzz/fuzz_calibration_yaml found
    // it: tests/data/fuzz/calibration_length_error.yaml); it used to end the program.
    Fail(path, std::string("not a calibration file (OpenCV FileStorage YAML): ") + e.what());
  } catch (const std::bad_alloc&) {
    Fail(path, "not a calibration file (OpenCV FileStorage YAML): it asks for more memory than there is");
  }
  // A document whose top level is not a mapping makes every lookup throw (fuzz/fuzz_calibration_yaml found it).
  if (!fs.root().isMap()) Fail(path, "not a calibration file: the top level of the document is not a mapping of keys");
  learning::CameraCalibration c;
  c.camera_matrix = ReadMatrix<3, 3>(fs, path, "camera_matrix");
  c.distortion = ReadMatrix<5, 1>(fs, path, "distortion_coefficients");
  c.base_T_camera.matrix() = ReadMatrix<4, 4>(fs, path, "base_T_camera");
  c.table_z = ReadNumber(fs, path, "table_z", true, 0.0);
  c.width = static_cast<int>(ReadNumber(fs, path, "image_width", false, 1920));
  c.height = static_cast<int>(ReadNumber(fs, path, "image_height", false, 1080));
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
