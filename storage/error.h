// Errors of the skill library: one exception type with a small code enum, finer than the project's error kinds
// (core/error.h) that the server maps to gRPC statuses. The message always names the record or the file at fault.
#pragma once

#include <string>

#include "core/error.h"

namespace skill::storage {

/// What went wrong, coarse enough for a caller to act on. Keep it small: every value needs a gRPC mapping.
enum class ErrorCode {
  kNotFound,            ///< the named record (or version) does not exist
  kAlreadyExists,       ///< a record with that key exists (a plan id, a token id or secret)
  kInvalidArgument,     ///< the record fails this layer's integrity checks (a name, a size, an unreadable string)
  kFailedPrecondition,  ///< the file is not a skill library, or its schema is newer than this build's
  kBusy,                ///< a lock was not obtained within the busy timeout (another process writes); retryable
  kCorrupt,             ///< the file failed integrity_check, is not a database, or a stored blob does not parse
  kIo,                  ///< the operating system failed us: I/O error, disk full, cannot open, read-only
  kUnavailable,         ///< the database server cannot be reached or dropped the connection; retryable
  kInternal,            ///< a bug in this library (SQL misuse, an SQLite result nobody expected)
};

/// The code's enumerator name without the k ("NotFound"), for logs and messages.
const char* ErrorCodeName(ErrorCode code);

/// The project-wide kind of a storage code: kBusy and kIo are kUnavailable (retryable), kCorrupt is kDataLoss.
constexpr core::ErrorKind KindOf(ErrorCode code) {
  switch (code) {
    case ErrorCode::kNotFound: return core::ErrorKind::kNotFound;
    case ErrorCode::kAlreadyExists: return core::ErrorKind::kAlreadyExists;
    case ErrorCode::kInvalidArgument: return core::ErrorKind::kInvalidArgument;
    case ErrorCode::kFailedPrecondition: return core::ErrorKind::kFailedPrecondition;
    case ErrorCode::kBusy: return core::ErrorKind::kUnavailable;
    case ErrorCode::kCorrupt: return core::ErrorKind::kDataLoss;
    case ErrorCode::kIo: return core::ErrorKind::kUnavailable;
    case ErrorCode::kUnavailable: return core::ErrorKind::kUnavailable;
    case ErrorCode::kInternal: return core::ErrorKind::kInternal;
  }
  return core::ErrorKind::kInternal;
}

/// The one exception type of storage/. what() names the record: "skill 'peg' version 7 not found". Its kind is
/// KindOf(code()).
class StorageError : public core::Error {
 public:
  StorageError(ErrorCode code, const std::string& message) : core::Error(KindOf(code), message), code_(code) {}

  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace skill::storage
