#include "vision/image_codec.h"

#include <algorithm>
#include <csetjmp>
#include <cstdio>
#include <cstring>

#include <jpeglib.h>

#include "core/error.h"
#include "vision/media/media.h"

namespace skill::learning {
namespace {

constexpr std::uint8_t kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

bool IsPng(const std::vector<std::uint8_t>& b) {
  return b.size() >= 8 && std::memcmp(b.data(), kPngSignature, 8) == 0;
}
bool IsJpeg(const std::vector<std::uint8_t>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }

std::uint32_t BigEndian32(const std::uint8_t* p) {
  return (std::uint32_t(p[0]) << 24) | (std::uint32_t(p[1]) << 16) | (std::uint32_t(p[2]) << 8) | p[3];
}

// A complete PNG ends with the IEND chunk (length 0, type, CRC).
bool PngComplete(const std::vector<std::uint8_t>& b) {
  static const std::uint8_t kIend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82};
  return b.size() >= 8 + 12 && std::memcmp(b.data() + b.size() - 12, kIend, 12) == 0;
}

// A complete JPEG ends with the EOI marker, possibly followed by padding some writers add.
bool JpegComplete(const std::vector<std::uint8_t>& b) {
  for (std::size_t i = b.size(); i >= 2 && b.size() - i < 4096; --i) {
    if (b[i - 2] == 0xFF && b[i - 1] == 0xD9) return true;
  }
  return false;
}

// libjpeg's error manager with its warnings kept: libjpeg decodes a cut-short scan (even one with an end marker
// appended) by filling the rest with grey and only warns ("Premature end of JPEG file", "Corrupt JPEG data");
// OpenCV's imdecode drops those warnings and returns the partial image. Errors jump back to DecodeJpegStrict.
struct StrictJpegErrors {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {};
  bool warned = false;
};

void JpegErrorExit(j_common_ptr info) {
  auto* errors = reinterpret_cast<StrictJpegErrors*>(info->err);
  (*info->err->format_message)(info, errors->message);
  std::longjmp(errors->jump, 1);
}

void JpegEmitMessage(j_common_ptr info, int level) {
  auto* errors = reinterpret_cast<StrictJpegErrors*>(info->err);
  if (level < 0 && !errors->warned) {  // -1: a warning (corrupt or truncated data); >= 0: trace messages
    errors->warned = true;
    (*info->err->format_message)(info, errors->message);
  }
}

// Decodes a JPEG to 8-bit BGR with libjpeg directly, refusing any data libjpeg had to warn about. Returns false
// with `problem` set (libjpeg's message). A CMYK image comes back as its 4 channels with `cmyk` set. Every object
// that lives across setjmp is declared before it.
bool DecodeJpegStrict(const std::vector<std::uint8_t>& bytes, cv::Mat* image, bool* cmyk, std::string* problem) {
  jpeg_decompress_struct info{};
  StrictJpegErrors errors;
  info.err = jpeg_std_error(&errors.manager);
  errors.manager.error_exit = JpegErrorExit;
  errors.manager.emit_message = JpegEmitMessage;
  if (setjmp(errors.jump) != 0) {
    jpeg_destroy_decompress(&info);
    *problem = errors.message;
    image->release();
    return false;
  }
  jpeg_create_decompress(&info);
  jpeg_mem_src(&info, bytes.data(), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&info, TRUE);
  // libjpeg converts grey and YCbCr to BGR itself; CMYK (Adobe) it decodes as it is, and OpenCV converts it after
  // this pass has shown the data complete.
  *cmyk = info.jpeg_color_space == JCS_CMYK || info.jpeg_color_space == JCS_YCCK;
  info.out_color_space = *cmyk ? JCS_CMYK : JCS_EXT_BGR;
  jpeg_start_decompress(&info);
  image->create(static_cast<int>(info.output_height), static_cast<int>(info.output_width), *cmyk ? CV_8UC4 : CV_8UC3);
  while (info.output_scanline < info.output_height && !errors.warned) {
    JSAMPROW row = image->ptr<std::uint8_t>(static_cast<int>(info.output_scanline));
    jpeg_read_scanlines(&info, &row, 1);
  }
  if (!errors.warned) jpeg_finish_decompress(&info);  // reads to the end marker: may warn about trailing data
  jpeg_destroy_decompress(&info);
  if (errors.warned) {
    *problem = errors.message;
    image->release();
    return false;
  }
  return true;
}

}  // namespace

bool PeekImageSize(const std::vector<std::uint8_t>& b, int* width, int* height) {
  if (IsPng(b)) {
    // Signature, then the IHDR chunk: length (4), "IHDR" (4), width (4), height (4).
    if (b.size() < 24 || std::memcmp(b.data() + 12, "IHDR", 4) != 0) return false;
    *width = static_cast<int>(std::min<std::uint32_t>(BigEndian32(b.data() + 16), 1u << 30));
    *height = static_cast<int>(std::min<std::uint32_t>(BigEndian32(b.data() + 20), 1u << 30));
    return true;
  }
  if (IsJpeg(b)) {
    // Walk the marker segments to the first start-of-frame (SOF0..SOF15 except DHT, JPG and DAC).
    std::size_t i = 2;
    while (i + 4 <= b.size()) {
      if (b[i] != 0xFF) return false;
      const std::uint8_t marker = b[i + 1];
      if (marker == 0xFF) {  // fill byte
        ++i;
        continue;
      }
      if (marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7) || marker == 0x01) {
        i += 2;
        continue;
      }
      const std::size_t length = (std::size_t(b[i + 2]) << 8) | b[i + 3];
      const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
      if (sof) {
        if (i + 9 > b.size()) return false;
        *height = (int(b[i + 5]) << 8) | b[i + 6];
        *width = (int(b[i + 7]) << 8) | b[i + 8];
        return true;
      }
      if (length < 2) return false;
      i += 2 + length;
    }
  }
  return false;
}

cv::Mat DecodeImage(const std::vector<std::uint8_t>& bytes, const std::string& what, const ImageLimits& limits) {
  if (bytes.empty()) SKILL_THROW_UNLESS(false, what + ": empty (0 bytes), expected a PNG or JPEG image");
  if (static_cast<std::int64_t>(bytes.size()) > limits.max_bytes) {
    SKILL_THROW_KIND_UNLESS(core::ErrorKind::kResourceExhausted, false,
                            what + ": " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                std::to_string(limits.max_bytes));
  }
  const bool png = IsPng(bytes);
  if (!png && !IsJpeg(bytes)) SKILL_THROW_UNLESS(false, what + ": not a PNG or JPEG image (unrecognised signature)");
  int width = 0, height = 0;
  if (!PeekImageSize(bytes, &width, &height)) {
    SKILL_THROW_UNLESS(false, what + ": truncated or malformed " + (png ? "PNG" : "JPEG") + " header");
  }
  if (width <= 0 || height <= 0 || width > limits.max_width || height > limits.max_height) {
    // Over the limits is a refused resource (a decompression bomb), an empty declared size a malformed image.
    SKILL_THROW_KIND_UNLESS(width <= 0 || height <= 0 ? core::ErrorKind::kInvalidArgument
                                                      : core::ErrorKind::kResourceExhausted,
                            false,
                            what + ": declared size " + std::to_string(width) + "x" + std::to_string(height) +
                                " outside 1x1 .. " + std::to_string(limits.max_width) + "x" +
                                std::to_string(limits.max_height) + " (refused before decoding)");
  }
  if (png ? !PngComplete(bytes) : !JpegComplete(bytes)) {
    SKILL_THROW_UNLESS(false, what + ": truncated " + std::string(png ? "PNG (no IEND chunk at the end)" : "JPEG (no end marker)"));
  }
  cv::Mat image;
  bool cmyk = false;
  if (!png) {
    std::string problem;
    if (!DecodeJpegStrict(bytes, &image, &cmyk, &problem)) {
      SKILL_THROW_UNLESS(false, what + ": truncated or corrupt JPEG data, refused (libjpeg: " + problem + ")");
    }
  }
  if (png || cmyk) {
    try {
      image = media::DecodeImage(bytes, media::kDecodeColor);
    } catch (const cv::Exception&) {
      image.release();
    }
  }
  if (image.empty()) SKILL_THROW_UNLESS(false, what + ": corrupt " + std::string(png ? "PNG" : "JPEG") + " data, cannot decode");
  if (image.cols != width || image.rows != height) {
    SKILL_THROW_UNLESS(false, what + ": decoded size differs from the header's");
  }
  return image;
}

}  // namespace skill::learning
