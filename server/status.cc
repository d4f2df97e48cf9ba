#include "server/status.h"

namespace skill::server {

grpc::StatusCode ToStatusCode(core::ErrorKind kind) {
  switch (kind) {
    case core::ErrorKind::kInvalidArgument: return grpc::StatusCode::INVALID_ARGUMENT;
    case core::ErrorKind::kNotFound: return grpc::StatusCode::NOT_FOUND;
    case core::ErrorKind::kAlreadyExists: return grpc::StatusCode::ALREADY_EXISTS;
    case core::ErrorKind::kFailedPrecondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case core::ErrorKind::kResourceExhausted: return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case core::ErrorKind::kUnavailable: return grpc::StatusCode::UNAVAILABLE;  // retryable
    case core::ErrorKind::kDataLoss: return grpc::StatusCode::DATA_LOSS;
    case core::ErrorKind::kInternal: return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::INTERNAL;
}

grpc::Status ToStatus(const std::exception& e) {
  if (const auto* s = dynamic_cast<const ServiceError*>(&e)) return {s->code(), s->what()};
  if (const auto* k = dynamic_cast<const core::Error*>(&e)) return {ToStatusCode(k->kind()), k->what()};
  return {grpc::StatusCode::INTERNAL, std::string("internal error: ") + e.what()};
}

void Fail(grpc::StatusCode code, const std::string& message) { throw ServiceError(code, message); }

}  // namespace skill::server
