// What both of scara-sim's services share: one log line per call, the unary answer that writes it, and the
// controller's result as a gRPC status.
#pragma once

#include <chrono>
#include <string>

#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include "codec/status_names.h"
#include "sim/controller.h"

namespace skill::sim {

inline grpc::Status ToStatus(const ControlResult& r) {
  switch (r.code) {
    case ControlCode::kOk: return grpc::Status::OK;
    case ControlCode::kInvalidArgument: return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, r.message);
    case ControlCode::kFailedPrecondition: return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, r.message);
    case ControlCode::kRefused: return grpc::Status(grpc::StatusCode::ABORTED, r.message);
    case ControlCode::kFaulted: return grpc::Status(grpc::StatusCode::ABORTED, r.message);
  }
  return grpc::Status(grpc::StatusCode::INTERNAL, "unknown control code");
}

// One log line per call, at its end.
class CallLog {
 public:
  CallLog(spdlog::logger& log, const char* method, const grpc::CallbackServerContext* ctx)
      : log_(log), method_(method), peer_(ctx->peer()), start_(std::chrono::steady_clock::now()) {}
  void Done(const grpc::Status& status, const std::string& detail = "") const {
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start_).count();
    log_.log(status.ok() ? spdlog::level::info : spdlog::level::warn,
             "call method={} peer={} status={} latency_ms={:.3f}{}{}{}", method_, peer_,
             codec::StatusCodeName(status.error_code()), ms, detail.empty() ? "" : " ", detail,
             status.ok() ? std::string() : " message=\"" + status.error_message() + "\"");
  }

 private:
  spdlog::logger& log_;
  const char* method_;
  std::string peer_;
  std::chrono::steady_clock::time_point start_;
};

inline grpc::ServerUnaryReactor* Finish(grpc::CallbackServerContext* ctx, const CallLog& log, const grpc::Status& status,
                                      const std::string& detail = "") {
  grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
  log.Done(status, detail);
  reactor->Finish(status);
  return reactor;
}

}  // namespace skill::sim
