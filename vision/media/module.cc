// libskill-media.so: the only code linked with OpenCV's imgcodecs and videoio (see vision/media/media.h).
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "vision/media/module_api.h"

namespace skill::media {
namespace {

cv::Mat Decode(const std::vector<std::uint8_t>& bytes, int flags) { return cv::imdecode(bytes, flags); }

bool Encode(const std::string& extension, const cv::Mat& image, std::vector<std::uint8_t>* out,
            const std::vector<int>& params) {
  return cv::imencode(extension, image, *out, params);
}

bool Write(const std::string& path, const cv::Mat& image) {
  try {
    return cv::imwrite(path, image);
  } catch (const cv::Exception&) {
    return false;  // an extension OpenCV does not know
  }
}

class CaptureReader final : public VideoReader {
 public:
  explicit CaptureReader(const std::string& path) : capture_(path) {}
  bool opened() const { return capture_.isOpened(); }
  bool Read(cv::Mat* frame) override { return capture_.read(*frame); }
  double FrameCount() const override { return capture_.get(cv::CAP_PROP_FRAME_COUNT); }

 private:
  mutable cv::VideoCapture capture_;
};

std::unique_ptr<VideoReader> OpenVideo(const std::string& path) {
  auto reader = std::make_unique<CaptureReader>(path);
  if (!reader->opened()) return nullptr;
  return reader;
}

class MjpegWriter final : public VideoWriter {
 public:
  MjpegWriter(const std::string& path, double fps, cv::Size size)
      : writer_(path, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, size, true) {}
  cv::VideoWriter& writer() { return writer_; }
  void Write(const cv::Mat& frame) override { writer_.write(frame); }

 private:
  cv::VideoWriter writer_;
};

std::unique_ptr<VideoWriter> OpenMjpeg(const std::string& path, double fps, cv::Size size, double quality,
                                       std::string* error) {
  auto w = std::make_unique<MjpegWriter>(path, fps, size);
  if (!w->writer().isOpened()) {
    *error = "cannot open an MJPG video writer";
    return nullptr;
  }
  if (!w->writer().set(cv::VIDEOWRITER_PROP_QUALITY, quality)) {
    *error = "the MJPG writer refused quality " + std::to_string(quality);
    return nullptr;
  }
  return w;
}

const ModuleApi kApi{kModuleApiVersion, Decode, Encode, Write, OpenVideo, OpenMjpeg};

}  // namespace
}  // namespace skill::media

extern "C" __attribute__((visibility("default"))) const skill::media::ModuleApi* skill_media_module_api() {
  return &skill::media::kApi;
}
