// Image and video files through OpenCV's imgcodecs and videoio, loaded on first use. Those two modules pull in
// about 220 shared libraries (GDAL, poppler, HDF5, FFmpeg, GStreamer): linked into a program they cost every run
// ~0.3 s and ~80 MB before main(), also the runs that never touch an image. They live in a module of their own
// (libskill-media.so) that the first call here opens; a program that never decodes an image never loads them.
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace skill::media {

/// Thrown when the module cannot be found or opened; the message says where it was looked for.
class MediaError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Flags of DecodeImage (the values of cv::ImreadModes).
enum DecodeFlags : int { kDecodeUnchanged = -1, kDecodeGrayscale = 0, kDecodeColor = 1 };

/// cv::imdecode: an empty Mat when OpenCV cannot decode `bytes`.
cv::Mat DecodeImage(const std::vector<std::uint8_t>& bytes, int flags);

/// cv::imencode with `extension` (".png", ".jpg"); false when OpenCV refuses.
bool EncodeImage(const std::string& extension, const cv::Mat& image, std::vector<std::uint8_t>* out,
                 const std::vector<int>& params = {});

/// cv::imwrite: the format from the file's extension; false on failure.
bool WriteImage(const std::string& path, const cv::Mat& image);

/// A video file read frame by frame (cv::VideoCapture).
class VideoReader {
 public:
  virtual ~VideoReader() = default;
  /// The next frame (8-bit BGR); false at the end.
  virtual bool Read(cv::Mat* frame) = 0;
  /// The container's frame count, or <= 0 if it does not say.
  virtual double FrameCount() const = 0;
};

/// nullptr when the file cannot be opened as a video.
std::unique_ptr<VideoReader> OpenVideo(const std::string& path);

/// An MJPEG AVI written frame by frame with OpenCV's own writer (cv::CAP_OPENCV_MJPEG), which honours `quality`.
class VideoWriter {
 public:
  virtual ~VideoWriter() = default;
  virtual void Write(const cv::Mat& frame) = 0;
};

/// nullptr with `*error` set when the writer cannot be opened or refuses the quality.
std::unique_ptr<VideoWriter> OpenMjpegWriter(const std::string& path, double fps, cv::Size size, double quality,
                                             std::string* error);

/// Where the module was loaded from (loading it now if it was not yet); throws MediaError.
std::string ModulePath();

}  // namespace skill::media
