// Decoding camera images from bytes with whole-buffer checks (empty, not PNG or JPEG, too large by the header
// before decoding: a decompression bomb is refused unread, truncated, corrupt), one clear message each. Used by
// skillctl for files and by the server for uploaded images.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace skill::learning {

/// Limits on an image accepted from a file or a client.
struct ImageLimits {
  int max_width = 8192;    ///< checked from the header, before decoding
  int max_height = 8192;
  std::int64_t max_bytes = 64 << 20;
};

/// Width and height read from a PNG or JPEG header without decoding the pixels; false if `bytes` is neither
/// or the header is cut short.
bool PeekImageSize(const std::vector<std::uint8_t>& bytes, int* width, int* height);

/// Decodes PNG or JPEG `bytes` to 8-bit BGR. Throws LearningError naming `what`: of kind kResourceExhausted for
/// more bytes than the limit or a size over the limits (from the header, before any pixel is decoded), else
/// invalid input: empty data, a format that is not PNG or JPEG, a truncated file (no PNG IEND chunk or JPEG end
/// marker), or data OpenCV cannot decode. JPEG is decoded with libjpeg directly and refused on any warning it
/// gives (a scan cut short and padded with an end marker decodes "successfully" in OpenCV, half grey).
cv::Mat DecodeImage(const std::vector<std::uint8_t>& bytes, const std::string& what, const ImageLimits& limits = {});

}  // namespace skill::learning
