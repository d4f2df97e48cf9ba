// Fuzzes client::ReadCalibration (OpenCV FileStorage's YAML form, read with yaml-cpp): a calibration that passes its
// checks, or an error. A calibration it accepts must survive WriteCalibration (cv::FileStorage) and read back equal:
// the reader and OpenCV's writer agree on every value they let through (by value: OpenCV writes -0 as "0.").
#include <cstdlib>

#include "client/calibration_io.h"
#include "client/trajectory_io.h"
#include "fuzz/fuzz_util.h"

namespace {

template <typename M>
bool Same(const M& a, const M& b) {
  return (a.array() == b.array()).all();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (256 << 10)) return 0;
  const skill::fuzz::TempFile file(data, size, ".yaml");
  skill::learning::CameraCalibration c;
  try {
    c = skill::client::ReadCalibration(file.path());
  } catch (const skill::client::InputError&) {  // the reader's one error type
    return 0;
  }
  const skill::fuzz::TempFile copy(nullptr, 0, ".out.yaml");
  skill::client::WriteCalibration(copy.path(), c);  // c passed CheckInvariants: writing it must not fail
  const skill::learning::CameraCalibration r = skill::client::ReadCalibration(copy.path());
  if (!Same(r.camera_matrix, c.camera_matrix) || !Same(r.distortion, c.distortion) ||
      !Same(r.base_T_camera.matrix(), c.base_T_camera.matrix()) ||
      r.table_z != c.table_z || r.width != c.width || r.height != c.height) {
    std::abort();  // the round trip changed a value
  }
  return 0;
}
