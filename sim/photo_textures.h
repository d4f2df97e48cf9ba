// The photographic style's textures (sim/photo/*.png, cut from OpenCV's sample photographs; licence in
// sim/photo/NOTICE.md), compiled into the library so that no program or test reads a file for them.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace skill::sim {

/// The texture `name` (a file name of sim/photo/ without ".png", e.g. "table_desk") decoded as CV_8UC3 BGR.
/// Throws LearningError for an unknown name.
cv::Mat PhotoTexture(const std::string& name);

}  // namespace skill::sim
