// The kinds of DecodeImage's refusals: a limit (bytes, the size the header declares) is RESOURCE_EXHAUSTED's kind,
// a malformed image invalid input; the server answers each with its kind's status.
#include "vision/image_codec.h"

#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

std::vector<std::uint8_t> Png(int width, int height) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".png", cv::Mat(height, width, CV_8UC3, cv::Scalar(40, 80, 120)), bytes);
  return bytes;
}

core::ErrorKind KindOf(const std::vector<std::uint8_t>& bytes, const ImageLimits& limits, std::string* message) {
  try {
    DecodeImage(bytes, "image", limits);
  } catch (const LearningError& e) {
    *message = e.what();
    return e.kind();
  }
  ADD_FAILURE() << "decoded";
  return core::ErrorKind::kInternal;
}

// Verifies that an image over the byte limit or declaring a size over the size limits is refused with kind
// kResourceExhausted naming the limit, before decoding, and that a malformed image is invalid input.
TEST(ImageCodecTest, LimitsAreResourceExhaustedAndMalformedImagesInvalidInput) {
  std::string message;
  EXPECT_EQ(KindOf(Png(64, 48), {32, 32, 64 << 20}, &message), core::ErrorKind::kResourceExhausted);
  EXPECT_EQ(message, "image: declared size 64x48 outside 1x1 .. 32x32 (refused before decoding)");
  const std::vector<std::uint8_t> png = Png(64, 48);
  EXPECT_EQ(KindOf(png, {8192, 8192, static_cast<std::int64_t>(png.size()) - 1}, &message),
            core::ErrorKind::kResourceExhausted);
  EXPECT_NE(message.find("bytes, over the limit of"), std::string::npos) << message;

  const std::vector<std::uint8_t> garbage = {'n', 'o', 't', ' ', 'a', 'n', ' ', 'i', 'm', 'a', 'g', 'e'};
  EXPECT_EQ(KindOf(garbage, {}, &message), core::ErrorKind::kInvalidArgument);
  std::vector<std::uint8_t> truncated = png;
  truncated.resize(truncated.size() / 2);
  EXPECT_EQ(KindOf(truncated, {}, &message), core::ErrorKind::kInvalidArgument);

  const cv::Mat image = DecodeImage(png, "image", {64, 48, static_cast<std::int64_t>(png.size())});
  EXPECT_EQ(image.cols, 64);
  EXPECT_EQ(image.rows, 48);
}

}  // namespace
}  // namespace skill::learning
