// Errors of the skill library: one exception type with a small code enum that the server maps to gRPC
// statuses with an exhaustive switch. The message always names the record or the file at fault.
#pragma once

#include <stdexcept>
#include <string>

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

/// The one exception type of storage/. what() names the record: "skill 'peg' version 7 not found".
class StorageError : public std::runtime_error {
 public:
  StorageError(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}

  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace skill::storage
