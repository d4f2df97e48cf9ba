// Errors of the learning library.
//
// Two tiers, after Drake: SKILL_THROW_UNLESS checks caller input and can never be compiled out (it throws
// LearningError with the condition and a message carrying the offending values); SKILL_DEMAND checks an
// internal invariant and aborts, because a broken invariant is a bug and not a caller's mistake.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <string>

namespace skill::learning {

/// The one exception type of the offline (set-up, learning) paths. Its message names the value at fault.
class LearningError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace internal {
[[noreturn]] inline void Abort(const char* condition, const char* file, int line) {
  std::fprintf(stderr, "skill: internal invariant broken: %s at %s:%d\n", condition, file, line);
  std::abort();
}
}  // namespace internal

}  // namespace skill::learning

/// Throws LearningError unless `condition` holds; the streamed message should name field and value:
///   SKILL_THROW_UNLESS(window >= 1, "moving-average window must be >= 1, got " << window);
#define SKILL_THROW_UNLESS(condition, message)                                   \
  do {                                                                           \
    if (!(condition)) {                                                          \
      std::ostringstream skill_throw_stream_;                                    \
      skill_throw_stream_ << message;                                            \
      throw ::skill::learning::LearningError(skill_throw_stream_.str());         \
    }                                                                            \
  } while (false)

/// Aborts unless an internal invariant holds.
#define SKILL_DEMAND(condition)                                                  \
  do {                                                                           \
    if (!(condition)) ::skill::learning::internal::Abort(#condition, __FILE__, __LINE__); \
  } while (false)
