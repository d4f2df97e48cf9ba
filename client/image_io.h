// Reading camera image files for the goal commands: learning::DecodeImage's checks plus the file's own
// (missing, unreadable, wrong size), with one clear message each.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "vision/image_codec.h"

namespace skill::client {

using learning::ImageLimits;

/// Reads and decodes the image file at `path` (see learning::DecodeImage). If `expected` is not empty, an image
/// of another size is refused with both sizes in the message. Throws InputError.
cv::Mat ReadImage(const std::string& path, cv::Size expected = {}, const ImageLimits& limits = {});

/// Writes `image` as PNG (lossless). Throws InputError on failure.
void WritePng(const std::string& path, const cv::Mat& image);

}  // namespace skill::client
