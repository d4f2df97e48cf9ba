// A record read back from the library that does not decode is damaged data (DATA_LOSS), not the caller's fault.
#include "codec/stored_record.h"

#include <string>

#include <gtest/gtest.h>

#include "codec/skill_codec.h"

namespace skill::codec {
namespace {

using core::ErrorKind;
using learning::LearningError;

// Verifies that a skill message with a phase missing is refused as invalid input when it is an upload, and as data
// loss naming the record when it was read back from the library.
TEST(StoredRecordTest, AStoredSkillThatDoesNotDecodeIsDataLoss) {
  v1::Skill message;
  message.set_name("peg");  // no primitives at all
  try {
    DecodeSkill(message);
    FAIL() << "a skill without primitives decoded";
  } catch (const LearningError& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInvalidArgument) << e.what();
  }
  try {
    DecodeStored("skill 'peg' version 3", [&] { return DecodeSkill(message); });
    FAIL() << "a stored skill without primitives decoded";
  } catch (const LearningError& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kDataLoss) << e.what();
    const std::string text = e.what();
    EXPECT_EQ(text.rfind("stored skill 'peg' version 3 does not decode: ", 0), 0u) << text;
  }
}

// Verifies that a limit or an internal check inside the decode keeps its kind, and that a good record's value is
// returned unchanged.
TEST(StoredRecordTest, OtherKindsAndValuesPassThrough) {
  for (ErrorKind kind : {ErrorKind::kResourceExhausted, ErrorKind::kInternal}) {
    try {
      DecodeStored("task 'board' version 1", [&]() -> int { throw LearningError(kind, "over the limit"); });
      FAIL() << "nothing was thrown";
    } catch (const LearningError& e) {
      EXPECT_EQ(e.kind(), kind);
      EXPECT_STREQ(e.what(), "over the limit");
    }
  }
  EXPECT_EQ(DecodeStored("calibration 'default'", [] { return 42; }), 42);
}

}  // namespace
}  // namespace skill::codec
