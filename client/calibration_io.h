// Reading and writing the cell's camera calibration file: OpenCV FileStorage YAML with the keys
// camera_matrix (3x3), distortion_coefficients (1x5), base_T_camera (4x4, metres), table_z (metres), and
// optionally image_width and image_height (pixels, default 1920 x 1080). Written with cv::FileStorage, read with
// yaml-cpp (client/opencv_yaml.h: OpenCV's own YAML parser can hang on a crafted file).
#pragma once

#include <string>

#include "vision/camera.h"

namespace skill::client {

/// Reads and checks a calibration file (at most 1 MiB). Throws client::InputError naming the file and the problem:
/// a file that cannot be opened or parsed, a missing or repeated key, a matrix of the wrong shape or type, a value
/// that is not a finite number, or a calibration that fails CameraCalibration::CheckInvariants (the field is named).
learning::CameraCalibration ReadCalibration(const std::string& path);

/// Writes `calibration` so that ReadCalibration returns it exactly. Throws client::InputError on failure.
void WriteCalibration(const std::string& path, const learning::CameraCalibration& calibration);

}  // namespace skill::client
