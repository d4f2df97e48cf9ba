// Fuzzes ImportSkill's decoding of untrusted JSON: protobuf's JSON parser, then DecodeSkill's checks of every field
// (phases, matrix shapes, finite values, DMP parameters). Any bytes end in a skill that passes CheckInvariants or in
// LearningError; a skill that decodes is exported and imported again to an equal skill, and decodes again.
#include <cstdlib>
#include <string>

#include <google/protobuf/util/message_differencer.h>

#include "codec/skill_codec.h"
#include "core/error.h"
#include "skill/v1/skill.pb.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > (1 << 20)) return 0;  // the import's JSON field is bounded by max_message_mb long before this
  const std::string json(reinterpret_cast<const char*>(data), size);
  skill::v1::Skill skill;
  try {
    skill::codec::ParseJson(json, &skill, "json");
  } catch (const skill::learning::LearningError&) {
    return 0;
  }
  try {
    skill::codec::DecodeSkill(skill);
  } catch (const skill::learning::LearningError&) {
    return 0;
  }
  skill::v1::Skill again;
  skill::codec::ParseJson(skill::codec::ToJson(skill), &again, "exported json");  // throws: a finding
  // Equal by value, not byte for byte: protobuf's JSON parser reads the "-0" its printer writes for -0.0 as +0
  // (tests/data/fuzz/skill_negative_zero_weight.json; the same number in every computation).
  if (!google::protobuf::util::MessageDifferencer::Equals(again, skill)) std::abort();
  skill::codec::DecodeSkill(again);
  return 0;
}
