// The light skillctl's BaseTCameraOf (see camera_frame.h): never reached, since main.cc hands every command given
// --calibration to skillctl-full before it runs; kept as a plain error should that rule ever be broken.
#include <stdexcept>

#include "client/skillctl/camera_frame.h"

namespace skill::skillctl {

Eigen::Isometry3d BaseTCameraOf(const std::string& calibration_file) {
  throw std::logic_error("--calibration " + calibration_file +
                         ": calibration files are read by skillctl-full, which this command should have been "
                         "handed to (a bug in skillctl's front)");
}

}  // namespace skill::skillctl
