#include "core/error.h"

#include <string>

#include <gtest/gtest.h>

namespace skill::core {
namespace {

template <typename F>
learning::LearningError Caught(F&& f) {
  try {
    f();
  } catch (const learning::LearningError& e) {
    return e;
  }
  ADD_FAILURE() << "nothing was thrown";
  return learning::LearningError(ErrorKind::kInternal, "nothing was thrown");
}

// Verifies that a LearningError built from a message alone is invalid input, so the throw sites written before
// kinds existed keep their meaning.
TEST(ErrorTest, ALearningErrorFromAMessageIsInvalidInput) {
  const learning::LearningError e("window: 0, must be >= 1");
  EXPECT_EQ(e.kind(), ErrorKind::kInvalidArgument);
  EXPECT_STREQ(e.what(), "window: 0, must be >= 1");
  const Error& base = e;  // every kinded error is caught as core::Error
  EXPECT_EQ(base.kind(), ErrorKind::kInvalidArgument);
}

// Verifies that each checking macro throws its kind with the streamed message, and nothing when the condition holds.
TEST(ErrorTest, EachCheckThrowsItsKind) {
  const int window = 0;
  const auto input = Caught([&] { SKILL_THROW_UNLESS(window >= 1, "window: " << window << ", must be >= 1"); });
  EXPECT_EQ(input.kind(), ErrorKind::kInvalidArgument);
  EXPECT_STREQ(input.what(), "window: 0, must be >= 1");

  const int width = 9000;
  const auto limit = Caught([&] {
    SKILL_THROW_KIND_UNLESS(ErrorKind::kResourceExhausted, width <= 8192, "width " << width << ", over 8192");
  });
  EXPECT_EQ(limit.kind(), ErrorKind::kResourceExhausted);
  EXPECT_STREQ(limit.what(), "width 9000, over 8192");

  const int rows = 3;
  const auto internal = Caught([&] { SKILL_INTERNAL_UNLESS(rows == 4, "assembled " << rows << " rows of 4"); });
  EXPECT_EQ(internal.kind(), ErrorKind::kInternal);
  const std::string text = internal.what();
  EXPECT_NE(text.find("internal check failed: rows == 4 (assembled 3 rows of 4) at "), std::string::npos) << text;
  EXPECT_NE(text.find("error_test.cc:"), std::string::npos) << text;

  EXPECT_NO_THROW(SKILL_THROW_UNLESS(window == 0, "never"));
  EXPECT_NO_THROW(SKILL_THROW_KIND_UNLESS(ErrorKind::kResourceExhausted, width > 0, "never"));
  EXPECT_NO_THROW(SKILL_INTERNAL_UNLESS(rows == 3, "never"));
}

// Verifies that every kind has its own name (the names go into logs).
TEST(ErrorTest, EveryKindHasItsName) {
  EXPECT_STREQ(ErrorKindName(ErrorKind::kInvalidArgument), "InvalidArgument");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kNotFound), "NotFound");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kAlreadyExists), "AlreadyExists");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kFailedPrecondition), "FailedPrecondition");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kResourceExhausted), "ResourceExhausted");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kUnavailable), "Unavailable");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kDataLoss), "DataLoss");
  EXPECT_STREQ(ErrorKindName(ErrorKind::kInternal), "Internal");
}

}  // namespace
}  // namespace skill::core
