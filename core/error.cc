#include "core/error.h"

namespace skill::core {

const char* ErrorKindName(ErrorKind kind) {
  switch (kind) {
    case ErrorKind::kInvalidArgument: return "InvalidArgument";
    case ErrorKind::kNotFound: return "NotFound";
    case ErrorKind::kAlreadyExists: return "AlreadyExists";
    case ErrorKind::kFailedPrecondition: return "FailedPrecondition";
    case ErrorKind::kResourceExhausted: return "ResourceExhausted";
    case ErrorKind::kUnavailable: return "Unavailable";
    case ErrorKind::kDataLoss: return "DataLoss";
    case ErrorKind::kInternal: return "Internal";
  }
  return "Unknown";
}

}  // namespace skill::core
