#include "client/image_io.h"

#include <fstream>
#include <iterator>

#include "client/trajectory_io.h"
#include "core/error.h"
#include "vision/media/media.h"

namespace skill::client {

cv::Mat ReadImage(const std::string& path, cv::Size expected, const ImageLimits& limits) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw InputError(path + ": cannot open image file");
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  if (file.bad()) throw InputError(path + ": read error");
  cv::Mat image;
  try {
    image = learning::DecodeImage(bytes, path, limits);
  } catch (const learning::LearningError& e) {
    throw InputError(e.what());
  }
  if (!expected.empty() && image.size() != expected) {
    throw InputError(path + ": image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                     ", expected " + std::to_string(expected.width) + "x" + std::to_string(expected.height) +
                     " (the calibration's image size)");
  }
  return image;
}

void WritePng(const std::string& path, const cv::Mat& image) {
  bool ok = false;
  try {
    ok = media::WriteImage(path, image);
  } catch (const cv::Exception& e) {
    throw InputError(path + ": cannot write PNG: " + e.what());
  }
  if (!ok) throw InputError(path + ": cannot write PNG");
}

}  // namespace skill::client
