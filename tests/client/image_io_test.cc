// Reading camera images: every way a file can be unusable gets its own message naming the file.
#include "client/image_io.h"

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "vision/image_codec.h"

#include "client/trajectory_io.h"

namespace skill::client {
namespace {

namespace fs = std::filesystem;

class ImageIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("image_io_test_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
    image_ = cv::Mat(48, 64, CV_8UC3);
    cv::randu(image_, 0, 255);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::string WriteBytes(const std::string& name, const std::vector<std::uint8_t>& bytes) const {
    std::ofstream f(Path(name), std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    return Path(name);
  }

  std::vector<std::uint8_t> Encode(const std::string& ext) const {
    std::vector<std::uint8_t> bytes;
    cv::imencode(ext, image_, bytes);
    return bytes;
  }

  void ExpectError(const std::string& path, const std::string& needle, cv::Size expected = {}) {
    try {
      ReadImage(path, expected);
      ADD_FAILURE() << "no InputError for " << path;
    } catch (const InputError& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find(path), std::string::npos) << message;
      EXPECT_NE(message.find(needle), std::string::npos) << message;
    }
  }

  fs::path dir_;
  cv::Mat image_;
};

TEST_F(ImageIoTest, ReadsPngLosslesslyAndJpeg) {
  // Verifies that a PNG comes back pixel for pixel and a JPEG with its size, and that the header peek agrees.
  const std::string png = WriteBytes("a.png", Encode(".png"));
  const cv::Mat back = ReadImage(png, image_.size());
  EXPECT_EQ(cv::norm(back, image_, cv::NORM_INF), 0.0);
  const std::vector<std::uint8_t> jpeg = Encode(".jpg");
  int w = 0, h = 0;
  ASSERT_TRUE(learning::PeekImageSize(jpeg, &w, &h));
  EXPECT_EQ(w, 64);
  EXPECT_EQ(h, 48);
  EXPECT_EQ(ReadImage(WriteBytes("a.jpg", jpeg)).size(), image_.size());
}

TEST_F(ImageIoTest, NamesTheFileAndTheProblem) {
  // Verifies one message per problem: missing, empty, not an image, truncated PNG and JPEG, wrong size, and a
  // decompression bomb refused from its header.
  ExpectError(Path("missing.png"), "cannot open");
  ExpectError(WriteBytes("empty.png", {}), "empty");
  ExpectError(WriteBytes("text.png", {'h', 'e', 'l', 'l', 'o', '\n'}), "not a PNG or JPEG");
  std::vector<std::uint8_t> png = Encode(".png");
  ExpectError(WriteBytes("cut.png", std::vector<std::uint8_t>(png.begin(), png.begin() + png.size() / 2)), "truncated");
  ExpectError(WriteBytes("header.png", std::vector<std::uint8_t>(png.begin(), png.begin() + 12)), "header");
  std::vector<std::uint8_t> jpeg = Encode(".jpg");
  ExpectError(WriteBytes("cut.jpg", std::vector<std::uint8_t>(jpeg.begin(), jpeg.begin() + jpeg.size() / 2)),
              "truncated");
  ExpectError(WriteBytes("b.png", png), "expected 1920x1080", cv::Size(1920, 1080));
  // A valid PNG header declaring 100000 x 100000 pixels: refused before any decoding.
  std::vector<std::uint8_t> bomb = png;
  const std::uint32_t big = 100000;
  for (int k = 0; k < 4; ++k) {
    bomb[16 + k] = static_cast<std::uint8_t>(big >> (24 - 8 * k));
    bomb[20 + k] = static_cast<std::uint8_t>(big >> (24 - 8 * k));
  }
  ExpectError(WriteBytes("bomb.png", bomb), "refused before decoding");
  // Corrupt pixel data inside an otherwise complete PNG.
  std::vector<std::uint8_t> corrupt = png;
  for (std::size_t i = 60; i < corrupt.size() - 40; ++i) corrupt[i] ^= 0x5A;
  ExpectError(WriteBytes("corrupt.png", corrupt), "corrupt");
}

// Verifies (issue 19, finding 10) that a JPEG cut short with an end marker appended, which OpenCV's imdecode
// decodes half grey without a word, is refused as truncated, naming libjpeg's reason; and that complete colour and
// grey JPEGs decode to the same pixels OpenCV gives.
TEST_F(ImageIoTest, TruncatedJpegWithAnEndMarkerAppendedIsRefused) {
  cv::Mat scene(240, 320, CV_8UC3);
  cv::randu(scene, 0, 255);
  std::vector<std::uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", scene, jpeg));
  std::vector<std::uint8_t> cut(jpeg.begin(), jpeg.begin() + static_cast<std::ptrdiff_t>(jpeg.size() * 2 / 3));
  cut.push_back(0xFF);
  cut.push_back(0xD9);
  const cv::Mat lenient = cv::imdecode(cut, cv::IMREAD_COLOR);
  ASSERT_FALSE(lenient.empty()) << "the finding: OpenCV takes the cut JPEG as a " << lenient.cols << "x" << lenient.rows
                                << " image";
  ExpectError(WriteBytes("cut-with-eoi.jpg", cut), "truncated or corrupt JPEG data, refused (libjpeg: ");
  try {
    learning::DecodeImage(cut, "image");
    ADD_FAILURE() << "DecodeImage took the cut JPEG";
  } catch (const learning::LearningError& e) {
    EXPECT_NE(std::string(e.what()).find("image: truncated or corrupt JPEG data"), std::string::npos) << e.what();
  }

  const cv::Mat whole = learning::DecodeImage(jpeg, "image");
  EXPECT_EQ(cv::norm(whole, cv::imdecode(jpeg, cv::IMREAD_COLOR), cv::NORM_INF), 0.0);
  cv::Mat grey;
  cv::cvtColor(scene, grey, cv::COLOR_BGR2GRAY);
  std::vector<std::uint8_t> grey_jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", grey, grey_jpeg));
  const cv::Mat grey_back = learning::DecodeImage(grey_jpeg, "image");
  EXPECT_EQ(grey_back.type(), CV_8UC3);
  EXPECT_EQ(cv::norm(grey_back, cv::imdecode(grey_jpeg, cv::IMREAD_COLOR), cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace skill::client
