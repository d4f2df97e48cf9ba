#include "server/request_checks.h"

#include <algorithm>
#include <cstdio>

#include "server/status.h"

namespace skill::server {

std::string EscapeForLog(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '"' || c == '\\') {
      out.push_back('\\');
      out.push_back(ch);
    } else if (c < 0x20 || c >= 0x7f) {
      char hex[5];
      std::snprintf(hex, sizeof hex, "\\x%02x", c);
      out += hex;
    } else {
      out.push_back(ch);
    }
  }
  return out;
}

// An uploaded video must be a container FFmpeg decodes from its own bytes (AVI, MP4/QuickTime, Matroska/WebM),
// told by its magic before FFmpeg sees the file: a playlist or concat script would make FFmpeg open other files.
void CheckVideoContainer(const std::string& bytes) {
  const auto at = [&bytes](std::size_t offset, std::string_view magic) {
    return bytes.size() >= offset + magic.size() && std::string_view(bytes).substr(offset, magic.size()) == magic;
  };
  const bool avi = at(0, "RIFF") && at(8, "AVI ");
  const bool mp4 = at(4, "ftyp");
  const bool mkv = at(0, "\x1a\x45\xdf\xa3");
  if (!avi && !mp4 && !mkv) {
    std::string head;
    for (std::size_t i = 0; i < std::min<std::size_t>(bytes.size(), 8); ++i) {
      char hex[4];
      std::snprintf(hex, sizeof hex, "%02x", static_cast<unsigned char>(bytes[i]));
      head += hex;
    }
    InvalidArgument("video: not an AVI, MP4/QuickTime or Matroska/WebM file (first bytes " + head + ")");
  }
}

}  // namespace skill::server
