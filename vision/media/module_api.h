// The table of functions libskill-media.so exports (vision/media/module.cc) to the loader (vision/media/loader.cc). Bump the
// version when a signature changes: the loader refuses a module of another version.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "vision/media/media.h"

namespace skill::media {

inline constexpr int kModuleApiVersion = 1;

struct ModuleApi {
  int version;
  cv::Mat (*decode_image)(const std::vector<std::uint8_t>& bytes, int flags);
  bool (*encode_image)(const std::string& extension, const cv::Mat& image, std::vector<std::uint8_t>* out,
                       const std::vector<int>& params);
  bool (*write_image)(const std::string& path, const cv::Mat& image);
  std::unique_ptr<VideoReader> (*open_video)(const std::string& path);
  std::unique_ptr<VideoWriter> (*open_mjpeg_writer)(const std::string& path, double fps, cv::Size size,
                                                    double quality, std::string* error);
};

}  // namespace skill::media

/// The module's one exported symbol.
extern "C" const skill::media::ModuleApi* skill_media_module_api();
