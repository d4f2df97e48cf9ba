// Fuzzes client::ReadTrajectory in both formats: any bytes end in a trajectory that satisfies the reader's contract
// or in its InputError, never a crash, a leak or another exception.
#include <cmath>
#include <cstdlib>

#include "client/trajectory_io.h"
#include "fuzz/fuzz_util.h"
#include "core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (1 << 20)) return 0;
  const skill::fuzz::TempFile file(data, size, ".rec");
  for (const auto format : {skill::client::ReadOptions::Format::kCsv, skill::client::ReadOptions::Format::kHumanAssembly}) {
    skill::client::ReadOptions options;
    options.format = format;
    try {
      const skill::learning::Trajectory tr = skill::client::ReadTrajectory(file.path(), options);
      // The contract: at least 2 samples, finite, strictly increasing times.
      if (tr.size() < 2 || !tr.x.allFinite() || !tr.t.allFinite()) std::abort();
      for (Eigen::Index i = 1; i < tr.size(); ++i) {
        if (!(tr.t(i) > tr.t(i - 1))) std::abort();
      }
    } catch (const skill::client::InputError&) {  // the reader's one error type
    }
  }
  return 0;
}
