// Fuzzes the image header peek and DecodeImage with small limits: the decoder never allocates beyond the limits
// (ASan's allocation limit catches a bomb), returns an image within them, or throws LearningError.
#include <cstdlib>
#include <vector>

#include "core/error.h"
#include "vision/image_codec.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::vector<std::uint8_t> bytes(data, data + size);
  int w = 0, h = 0;
  const bool peeked = skill::learning::PeekImageSize(bytes, &w, &h);
  if (peeked && (w < 0 || h < 0)) std::abort();
  skill::learning::ImageLimits limits;
  limits.max_width = 512;
  limits.max_height = 512;
  limits.max_bytes = 4 << 20;
  try {
    const cv::Mat image = skill::learning::DecodeImage(bytes, "fuzz", limits);
    if (image.cols > limits.max_width || image.rows > limits.max_height || image.empty()) std::abort();
  } catch (const skill::learning::LearningError&) {
  }
  return 0;
}
