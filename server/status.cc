#include "server/status.h"

#include "core/error.h"

namespace skill::server {

grpc::StatusCode ToStatusCode(storage::ErrorCode code) {
  switch (code) {
    case storage::ErrorCode::kNotFound: return grpc::StatusCode::NOT_FOUND;
    case storage::ErrorCode::kAlreadyExists: return grpc::StatusCode::ALREADY_EXISTS;
    case storage::ErrorCode::kInvalidArgument: return grpc::StatusCode::INVALID_ARGUMENT;
    case storage::ErrorCode::kFailedPrecondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case storage::ErrorCode::kBusy: return grpc::StatusCode::UNAVAILABLE;  // retryable
    case storage::ErrorCode::kCorrupt: return grpc::StatusCode::DATA_LOSS;
    case storage::ErrorCode::kIo: return grpc::StatusCode::UNAVAILABLE;
    case storage::ErrorCode::kInternal: return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::INTERNAL;
}

grpc::Status ToStatus(const std::exception& e) {
  if (const auto* s = dynamic_cast<const ServiceError*>(&e)) return {s->code(), s->what()};
  if (const auto* s = dynamic_cast<const storage::StorageError*>(&e)) return {ToStatusCode(s->code()), s->what()};
  if (dynamic_cast<const learning::LearningError*>(&e) != nullptr) {
    return {grpc::StatusCode::INVALID_ARGUMENT, e.what()};
  }
  return {grpc::StatusCode::INTERNAL, std::string("internal error: ") + e.what()};
}

void Fail(grpc::StatusCode code, const std::string& message) { throw ServiceError(code, message); }

}  // namespace skill::server
