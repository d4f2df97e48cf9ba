// Fuzzes the request checks that need no service state: EscapeForLog never lets a control byte, a raw quote or a
// non-ASCII byte through (a log line cannot be forged); CheckVideoContainer accepts only the three containers'
// magic and refuses everything else with ServiceError.
#include <cstdlib>
#include <string>

#include "server/request_checks.h"
#include "server/status.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  const std::string escaped = skill::server::EscapeForLog(bytes);
  for (std::size_t i = 0; i < escaped.size(); ++i) {
    const auto c = static_cast<unsigned char>(escaped[i]);
    if (c < 0x20 || c >= 0x7f) std::abort();
    if (c == '"' && (i == 0 || escaped[i - 1] != '\\')) std::abort();
  }
  bool accepted = true;
  try {
    skill::server::CheckVideoContainer(bytes);
  } catch (const skill::server::ServiceError& e) {
    accepted = false;
    if (e.code() != grpc::StatusCode::INVALID_ARGUMENT) std::abort();
  }
  const bool avi = size >= 12 && bytes.compare(0, 4, "RIFF") == 0 && bytes.compare(8, 4, "AVI ") == 0;
  const bool mp4 = size >= 8 && bytes.compare(4, 4, "ftyp") == 0;
  const bool mkv = size >= 4 && bytes.compare(0, 4, "\x1a\x45\xdf\xa3") == 0;
  if (accepted != (avi || mp4 || mkv)) std::abort();
  return 0;
}
