// Fuzzes client::ReadCalibration (OpenCV FileStorage YAML): a calibration that passes its checks, or an error.
#include <opencv2/core.hpp>

#include "client/calibration_io.h"
#include "client/trajectory_io.h"
#include "fuzz/fuzz_util.h"
#include "core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (256 << 10)) return 0;
  const skill::fuzz::TempFile file(data, size, ".yaml");
  try {
    skill::client::ReadCalibration(file.path());
  } catch (const skill::client::InputError&) {  // the reader's one error type, FileStorage's errors included
  }
  return 0;
}
