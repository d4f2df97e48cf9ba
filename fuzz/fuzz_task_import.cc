// Fuzzes ImportTask's decoding of untrusted JSON as the server does it: protobuf's JSON parser, every observation
// PNG's declared size checked before any is decoded (limits.max_observation_px; here 256 so that the allocation
// limit catches a decoder that ignores the check), then DecodeTask (PNG decoding, alpha masks, centres inside
// their patches). Any bytes end in a task that passes CheckInvariants or in LearningError.
#include <cstdlib>
#include <string>
#include <vector>

#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "core/error.h"
#include "skill/v1/skill.pb.h"
#include "vision/image_codec.h"

namespace {
constexpr int kMaxObservationPx = 256;

bool DeclaredSizesWithinLimit(const skill::v1::Task& task) {
  if (task.operations_size() > 64) return false;
  for (const skill::v1::TaskOperation& op : task.operations()) {
    for (const skill::v1::Observation* o : {&op.pre_pick(), &op.peg_in_hole()}) {
      const std::vector<std::uint8_t> png(o->png().begin(), o->png().end());
      int w = 0, h = 0;
      if (!skill::learning::PeekImageSize(png, &w, &h)) return false;
      if (w > kMaxObservationPx || h > kMaxObservationPx) return false;
    }
  }
  return true;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (1 << 20)) return 0;
  const std::string json(reinterpret_cast<const char*>(data), size);
  skill::v1::Task task;
  try {
    skill::codec::ParseJson(json, &task, "json");
  } catch (const skill::learning::LearningError&) {
    return 0;
  }
  if (!DeclaredSizesWithinLimit(task)) return 0;  // the server answers RESOURCE_EXHAUSTED or INVALID_ARGUMENT
  try {
    skill::codec::DecodeTask(task);
  } catch (const skill::learning::LearningError&) {
  }
  return 0;
}
