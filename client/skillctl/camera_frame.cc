// skillctl-full's reading of --calibration for the trajectory commands (see camera_frame.h).
#include "client/calibration_io.h"
#include "client/skillctl/camera_frame.h"

namespace skill::skillctl {

Eigen::Isometry3d BaseTCameraOf(const std::string& calibration_file) {
  return client::ReadCalibration(calibration_file).base_T_camera;
}

}  // namespace skill::skillctl
