// The reactors every SkillServiceImpl handler is served through (internal to the server): the per-call log line,
// unary calls inline or on a worker pool, server streams whose request is read after the token (ReadThenStream)
// written at once or from a worker (QueueWriter, Stream). Shared by the per-noun handler files (demonstrations.cc, skills.cc, tasks.cc, goals.cc,
// plans.cc, executions.cc, administration.cc).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <grpcpp/generic/async_generic_service.h>
#include <spdlog/spdlog.h>

#include "codec/status_names.h"
#include "server/request_checks.h"
#include "server/roles.h"
#include "server/service.h"
#include "server/status.h"

namespace skill::server {

using Clock = std::chrono::steady_clock;
using grpc::StatusCode;

// Deletes a temporary file when the scope ends, whatever happened.
struct RemoveOnExit {
  std::filesystem::path path;
  ~RemoveOnExit() {
    std::error_code ec;
    std::filesystem::remove(path, ec);
  }
};

// One structured log line per call, written when the call ends. Every string a client chose (names, units, its
// messages echoed in a status) is escaped: a line cannot be forged. The token's public id says who called (also
// on PERMISSION_DENIED, with the role the token has).
class CallLog {
 public:
  CallLog(spdlog::logger& log, const char* method, const grpc::CallbackServerContext* ctx)
      : log_(log), method_(method), ctx_(ctx), peer_(ctx->peer()), start_(Clock::now()) {}
  void set_role(v1::Role role) { caller_.role = role; }
  /// Where Authorize writes who called, as soon as the token is known.
  Caller* caller() { return &caller_; }
  void Done(const grpc::Status& given) const {
    calls_done_.fetch_add(1, std::memory_order_relaxed);
    // A stream the client abandoned (cancelled, or its deadline passed) before it ended is not OK.
    const grpc::Status status = given.ok() && ctx_->IsCancelled()
                                    ? grpc::Status(StatusCode::CANCELLED, "the client cancelled or its deadline passed")
                                    : given;
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start_).count();
    const auto level = status.ok() ? spdlog::level::info
                       : status.error_code() == StatusCode::INTERNAL || status.error_code() == StatusCode::DATA_LOSS
                           ? spdlog::level::err
                           : spdlog::level::warn;
    log_.log(level, "call method={} peer={} role={} token={} status={} latency_ms={:.3f}{}{}", method_,
             EscapeForLog(peer_), RoleName(caller_.role), caller_.token_id.empty() ? "-" : EscapeForLog(caller_.token_id),
             codec::StatusCodeName(status.error_code()), ms, status.ok() ? "" : " message=",
             status.ok() ? std::string() : "\"" + EscapeForLog(status.error_message()) + "\"");
  }

 private:
  spdlog::logger& log_;
  const char* method_;
  const grpc::CallbackServerContext* ctx_;
  std::string peer_;
  Clock::time_point start_;
  Caller caller_;
  static std::atomic<std::uint64_t> calls_done_;
  friend std::uint64_t skill::server::CallsDone();
};

// The answer to a call whose work would wait behind max_queued_jobs others.
grpc::Status QueueFull(const WorkerPool& pool);

// How a unary handler ends its call when the call is not gRPC's unary one: the unary methods are served as
// streams whose request is read only after the token was checked (ReadAfterAuthorizing), and their reactor sets
// this (for the thread that runs the handler) so that Unary and UnaryOnPool finish through it.
class UnaryEnd {
 public:
  virtual void End(const grpc::Status& status) = 0;

 protected:
  ~UnaryEnd() = default;
};
// Set by the reactor that runs a unary handler after reading its message (AuthorizedFirst, service.cc).
extern thread_local UnaryEnd* t_unary_end;

// Runs `body` (which may throw) for a unary call and finishes it; inline on the RPC thread.
template <typename Body>
grpc::ServerUnaryReactor* Unary(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method,
                                Body&& body) {
  // A method read after its token (AuthorizedFirst) ends through its UnaryEnd; any other through gRPC's reactor.
  UnaryEnd* const end = t_unary_end;
  grpc::ServerUnaryReactor* const reactor = end == nullptr ? ctx->DefaultReactor() : nullptr;
  CallLog log(service->log(), method, ctx);
  grpc::Status status;
  try {
    const Caller caller = service->Authorize(ctx, method, log.caller());
    body(caller);
  } catch (const std::exception& e) {
    status = ToStatus(e);
  }
  log.Done(status);
  if (end != nullptr) {
    end->End(status);
  } else {
    reactor->Finish(status);
  }
  return reactor;
}

// The same, with the body on a worker pool (work that takes milliseconds or more).
template <typename Body>
grpc::ServerUnaryReactor* UnaryOnPool(SkillServiceImpl* service, WorkerPool& pool, grpc::CallbackServerContext* ctx,
                                      const char* method, Body body) {
  UnaryEnd* const end = t_unary_end;
  grpc::ServerUnaryReactor* reactor = end != nullptr ? nullptr : ctx->DefaultReactor();
  const auto finish = [end, reactor](const grpc::Status& status) {
    if (end != nullptr) {
      end->End(status);
    } else {
      reactor->Finish(status);
    }
  };
  auto log = std::make_shared<CallLog>(service->log(), method, ctx);
  Caller caller;
  try {
    caller = service->Authorize(ctx, method, log->caller());
  } catch (const std::exception& e) {
    const grpc::Status status = ToStatus(e);
    log->Done(status);
    finish(status);
    return reactor;
  }
  const bool queued = pool.TryPost([finish, log, caller, ctx, body = std::move(body)]() mutable {
    grpc::Status status;
    try {
      if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the work started");
      body(caller);
    } catch (const std::exception& e) {
      status = ToStatus(e);
    }
    log->Done(status);
    finish(status);
  });
  if (!queued) {
    const grpc::Status status = QueueFull(pool);
    log->Done(status);
    finish(status);
  }
  return reactor;
}

// A server stream fed from any thread: Push messages, then Close with the status; one write at a time. Served on
// the generic API (read_after_authorizing.h): each message is serialized by protobuf when it is pushed, on the
// producer's thread, and written as a byte buffer. Owned jointly by gRPC (self_, dropped in OnDone) and the
// producer (a shared_ptr in its job): Close() calls Finish() from the producer's thread, and gRPC may run OnDone on
// another thread before Close() has released mutex_, so OnDone alone must not free the object. The call finishes
// only once the producer has closed it (even when the client went away), so the producer may use the call's
// context until then. ReadThenStream, below, is the one kind there is: it reads the request first.
template <typename T>
class QueueWriter : public grpc::ServerGenericBidiReactor, public std::enable_shared_from_this<QueueWriter<T>> {
 public:
  void set_role(v1::Role role) { log_.set_role(role); }
  Caller* caller() { return log_.caller(); }

  void Push(const T& message) {
    grpc::ByteBuffer wire;
    if (!Serialize(message, &wire)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_ || client_gone_) return;
    queue_.push_back(std::move(wire));
    Pump();
  }

  /// Push every message, then Close with OK, in one step: the last message goes out with the status
  /// (StartWriteAndFinish), one write fewer than Push and Close.
  void PushAllAndClose(const std::vector<T>& messages) {
    std::vector<grpc::ByteBuffer> wire(messages.size());
    for (std::size_t i = 0; i < messages.size(); ++i) {
      if (!Serialize(messages[i], &wire[i])) return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    if (!client_gone_) {
      for (grpc::ByteBuffer& m : wire) queue_.push_back(std::move(m));
    }
    closed_ = true;
    Pump();
  }

  void Close(const grpc::Status& status) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    closed_ = true;
    if (!client_gone_) final_ = status;
    Pump();
  }

  bool cancelled() const { return cancelled_.load(); }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mutex_);
    writing_ = false;
    if (!ok) {
      // The client went away: drop the rest (the call finishes when the producer closes it).
      queue_.clear();
      if (!client_gone_ && !closed_) final_ = grpc::Status(StatusCode::CANCELLED, "the client stopped reading");
      client_gone_ = true;
      cancelled_ = true;
    }
    Pump();
  }
  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    log_.Done(final_);
    const std::shared_ptr<QueueWriter> last = std::move(self_);  // frees this unless the producer still holds it
  }

 protected:
  QueueWriter(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method)
      : log_(service->log(), method, ctx) {}
  ~QueueWriter() override = default;

  std::shared_ptr<QueueWriter> self_;  // gRPC's share, from the call's start to OnDone

 private:
  // A message on the wire; a message protobuf cannot serialize (over 2 GiB) ends the call INTERNAL.
  bool Serialize(const T& message, grpc::ByteBuffer* wire) {
    bool own = false;
    if (grpc::SerializationTraits<T>::Serialize(message, wire, &own).ok()) return true;
    Close(grpc::Status(StatusCode::INTERNAL, std::string("cannot serialize a ") + T::descriptor()->full_name()));
    return false;
  }

  // Called with mutex_ held.
  void Pump() {
    if (writing_ || finished_) return;
    if (!queue_.empty()) {
      current_ = std::move(queue_.front());
      queue_.pop_front();
      writing_ = true;
      if (closed_ && queue_.empty()) {  // the last message carries the status (no OnWriteDone follows)
        finished_ = true;
        this->StartWriteAndFinish(&current_, grpc::WriteOptions(), final_);
        return;
      }
      this->StartWrite(&current_);
      return;
    }
    if (closed_) {
      finished_ = true;
      this->Finish(final_);
    }
  }

  CallLog log_;
  std::mutex mutex_;
  std::deque<grpc::ByteBuffer> queue_;
  grpc::ByteBuffer current_;
  bool writing_ = false;
  bool closed_ = false;
  bool client_gone_ = false;
  bool finished_ = false;
  std::atomic<bool> cancelled_{false};
  grpc::Status final_;
};

// One call of a server-streaming method: the token is checked from the call's metadata when it starts; a refused
// call ends with nothing of its message read. Otherwise the message is read (the one StartRead), parsed as
// `Request` and handed to the method's handler with this stream, which it writes (Push, PushAllAndClose) and ends
// (Close), at once or from a worker (Stream). A handler's exception ends the call with its status.
template <typename Request, typename Response>
class ReadThenStream final : public QueueWriter<Response> {
 public:
  using Handler = void (SkillServiceImpl::*)(grpc::CallbackServerContext*, const Request*,
                                             std::shared_ptr<QueueWriter<Response>>);

  /// The reactor of a new call of `method` (gRPC owns it until OnDone).
  static grpc::ServerGenericBidiReactor* Start(SkillServiceImpl* service, grpc::CallbackServerContext* ctx,
                                               const char* method, Handler handler) {
    std::shared_ptr<ReadThenStream> call(new ReadThenStream(service, ctx, method, handler));
    call->self_ = call;
    try {
      service->Authorize(ctx, method, call->caller());
    } catch (const std::exception& e) {
      call->Close(ToStatus(e));  // nothing of the message was read
      return call.get();
    }
    call->StartRead(&call->wire_);
    return call.get();
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      this->Close(grpc::Status(StatusCode::INVALID_ARGUMENT, "request: no message before the end of the stream"));
      return;
    }
    Request request;
    if (!grpc::SerializationTraits<Request>::Deserialize(&wire_, &request).ok()) {
      this->Close(grpc::Status(StatusCode::INVALID_ARGUMENT,
                               std::string("request: not a ") + Request::descriptor()->full_name()));
      return;
    }
    try {
      (service_->*handler_)(ctx_, &request, this->shared_from_this());
    } catch (const std::exception& e) {
      this->Close(ToStatus(e));
    }
  }

 private:
  ReadThenStream(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method, Handler handler)
      : QueueWriter<Response>(service, ctx, method), service_(service), ctx_(ctx), handler_(handler) {}

  SkillServiceImpl* service_;
  grpc::CallbackServerContext* ctx_;
  Handler handler_;
  grpc::ByteBuffer wire_;
};

// Runs `produce` for the stream `writer` on `pool` (it pushes as it goes); the stream is closed with its outcome.
template <typename T, typename Produce>
void Stream(WorkerPool& pool, grpc::CallbackServerContext* ctx, std::shared_ptr<QueueWriter<T>> writer,
            Produce produce) {
  const Caller caller = *writer->caller();
  QueueWriter<T>* const raw = writer.get();
  const bool queued = pool.TryPost([writer = std::move(writer), caller, ctx, produce = std::move(produce)]() mutable {
    grpc::Status status;
    try {
      if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the work started");
      produce(caller, writer.get());
    } catch (const std::exception& e) {
      status = ToStatus(e);
    }
    writer->Close(status);
  });
  if (!queued) raw->Close(QueueFull(pool));
}

}  // namespace skill::server
