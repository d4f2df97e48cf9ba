// Checks of untrusted request bytes that need no service state (the fuzz targets call them directly).
#pragma once

#include <string>
#include <string_view>

namespace skill::server {

/// `text` for a log line: '"' and '\\' escaped, control and non-ASCII bytes as \\xNN (no client string can end a
/// line or fake a field).
std::string EscapeForLog(std::string_view text);

/// Throws ServiceError INVALID_ARGUMENT unless `bytes` start as a container FFmpeg decodes from its own bytes
/// (AVI, MP4/QuickTime, Matroska/WebM); the message gives the first bytes in hex.
void CheckVideoContainer(const std::string& bytes);

}  // namespace skill::server
