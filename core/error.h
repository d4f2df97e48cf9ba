// Errors with a kind: the one scheme every part's exceptions share, so that a caller (the server's one status
// mapping, a client's exit code) decides by kind and never by message text.
//
// Checks, after Drake:
// - SKILL_THROW_UNLESS checks caller input and can never be compiled out: it throws LearningError (kind
//   kInvalidArgument) with the streamed message, which should name the field and the offending value;
// - SKILL_THROW_KIND_UNLESS does the same with another kind (a limit: kResourceExhausted);
// - SKILL_INTERNAL_UNLESS checks an internal invariant on a set-up or offline path: a broken one is a bug and
//   not the caller's mistake, so it throws kind kInternal with the condition, the message and where;
// - SKILL_DEMAND checks an internal invariant on a path that must not throw (real-time, noexcept) and aborts.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <string>

namespace skill::core {

/// What kind of failure an error is, coarse enough for a caller to act on. Every kind has exactly one gRPC status
/// (server/status.cc); keep the list small.
enum class ErrorKind {
  kInvalidArgument,     ///< the caller's input is wrong: the message names the field and the value
  kNotFound,            ///< a named thing does not exist
  kAlreadyExists,       ///< a thing with that key exists
  kFailedPrecondition,  ///< the system is not in a state that allows it (a file that is no skill library)
  kResourceExhausted,   ///< a configured or built-in limit refuses the input (size, count, duration)
  kUnavailable,         ///< a resource is temporarily out of reach (a busy lock, a database server); retryable
  kDataLoss,            ///< stored data is damaged: a record read back that does not decode or check
  kInternal,            ///< a bug: an internal invariant does not hold
};

/// The kind's enumerator name without the k ("DataLoss"), for logs and messages.
const char* ErrorKindName(ErrorKind kind);

/// The base of every exception type of the project that has a kind. what() names the value at fault.
class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  ErrorKind kind() const { return kind_; }

 private:
  ErrorKind kind_;
};

}  // namespace skill::core

namespace skill::learning {

/// The exception type of the libraries' set-up and offline paths (learning, vision, robot, codecs, sim). Built
/// from a message alone it is invalid input, which is what almost every check refuses.
class LearningError : public core::Error {
 public:
  explicit LearningError(const std::string& message) : core::Error(core::ErrorKind::kInvalidArgument, message) {}
  LearningError(core::ErrorKind kind, const std::string& message) : core::Error(kind, message) {}
};

namespace internal {
[[noreturn]] inline void Abort(const char* condition, const char* file, int line) {
  std::fprintf(stderr, "skill: internal invariant broken: %s at %s:%d\n", condition, file, line);
  std::abort();
}
}  // namespace internal

}  // namespace skill::learning

/// Throws LearningError (invalid input) unless `condition` holds, with the streamed message alone (the condition
/// is not part of it), which should name field and value:
///   SKILL_THROW_UNLESS(window >= 1, "moving-average window must be >= 1, got " << window);
#define SKILL_THROW_UNLESS(condition, message) \
  SKILL_THROW_KIND_UNLESS(::skill::core::ErrorKind::kInvalidArgument, condition, message)

/// Throws LearningError of `kind` unless `condition` holds, with the streamed message alone:
///   SKILL_THROW_KIND_UNLESS(core::ErrorKind::kResourceExhausted, w <= max_w, "image width " << w << ", over " << max_w);
#define SKILL_THROW_KIND_UNLESS(kind, condition, message)                        \
  do {                                                                           \
    if (!(condition)) {                                                          \
      std::ostringstream skill_throw_stream_;                                    \
      skill_throw_stream_ << message;                                            \
      throw ::skill::learning::LearningError((kind), skill_throw_stream_.str()); \
    }                                                                            \
  } while (false)

/// Throws LearningError of kind kInternal unless an internal invariant holds: "internal check failed: <condition>
/// (<message>) at <file>:<line>".
#define SKILL_INTERNAL_UNLESS(condition, message)                                                          \
  do {                                                                                                     \
    if (!(condition)) {                                                                                    \
      std::ostringstream skill_throw_stream_;                                                              \
      skill_throw_stream_ << "internal check failed: " #condition " (" << message << ") at " << __FILE__ \
                          << ":" << __LINE__;                                                             \
      throw ::skill::learning::LearningError(::skill::core::ErrorKind::kInternal, skill_throw_stream_.str()); \
    }                                                                                                      \
  } while (false)

/// Aborts unless an internal invariant holds.
#define SKILL_DEMAND(condition)                                                  \
  do {                                                                           \
    if (!(condition)) ::skill::learning::internal::Abort(#condition, __FILE__, __LINE__); \
  } while (false)
