// Domain errors -> gRPC statuses: the one place that decides, with an exhaustive switch over the error kinds
// (core/error.h) that every kinded exception carries. Every status message names the field and the value (the
// domain's messages already do).
#pragma once

#include <exception>
#include <stdexcept>
#include <string>

#include <grpcpp/support/status.h>

#include "core/error.h"
#include "storage/error.h"

namespace skill::server {

/// A request the service itself refuses, with the status to answer.
class ServiceError : public std::runtime_error {
 public:
  ServiceError(grpc::StatusCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  grpc::StatusCode code() const { return code_; }

 private:
  grpc::StatusCode code_;
};

/// The status for an error kind.
grpc::StatusCode ToStatusCode(core::ErrorKind kind);

/// The status for whatever a handler caught: ServiceError as given; any core::Error (learning::LearningError,
/// storage::StorageError, ...) by its kind; anything else INTERNAL.
grpc::Status ToStatus(const std::exception& e);

/// Shorthands for handlers.
[[noreturn]] void Fail(grpc::StatusCode code, const std::string& message);
[[noreturn]] inline void InvalidArgument(const std::string& message) { Fail(grpc::StatusCode::INVALID_ARGUMENT, message); }

}  // namespace skill::server
