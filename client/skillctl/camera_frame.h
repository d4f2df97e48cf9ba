// The base_T_camera of a calibration file, for the trajectory commands' `--frame camera --calibration FILE`
// (trajectory.cc). Two definitions, one per program: skillctl-full's reads the file (camera_frame.cc:
// client/calibration_io, OpenCV's YAML); the light skillctl links no OpenCV and hands every command given
// --calibration to skillctl-full before it runs (front/main.cc), so its own (front/camera_frame.cc) is never reached.
#pragma once

#include <string>

#include <Eigen/Geometry>

namespace skill::skillctl {

Eigen::Isometry3d BaseTCameraOf(const std::string& calibration_file);

}  // namespace skill::skillctl
