// The reactors every SkillServiceImpl handler is served through (internal to the server): the per-call log line,
// unary calls inline or on a worker pool, server streams fed from a worker (QueueWriter) or made up front
// (PresetStream). Shared by the per-noun handler files (demonstrations.cc, skills.cc, tasks.cc, goals.cc,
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

// A server stream fed from any thread: Push messages, then Close with the status. Writes one at a time.
// Owned jointly by gRPC (self_, dropped in OnDone) and the producer (a shared_ptr in its job): Close() calls
// Finish() from the producer's thread, and gRPC may run OnDone on another thread before Close() has released
// mutex_, so OnDone alone must not free the object. The call finishes only once the producer has closed it (even
// when the client went away), so the producer may use the call's context until then.
template <typename T>
class QueueWriter final : public grpc::ServerWriteReactor<T> {
 public:
  QueueWriter(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method)
      : log_(service->log(), method, ctx) {}

  /// Makes a writer that gRPC holds until OnDone.
  static std::shared_ptr<QueueWriter> Create(SkillServiceImpl* service, grpc::CallbackServerContext* ctx,
                                             const char* method) {
    auto writer = std::make_shared<QueueWriter>(service, ctx, method);
    writer->self_ = writer;
    return writer;
  }

  void set_role(v1::Role role) { log_.set_role(role); }
  Caller* caller() { return log_.caller(); }

  void Push(T message) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_ || client_gone_) return;
    queue_.push_back(std::move(message));
    Pump();
  }

  /// Push every message, then Close with OK, in one step: the last message goes out with the status
  /// (StartWriteAndFinish), one write fewer than Push and Close.
  void PushAllAndClose(std::vector<T> messages) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    if (!client_gone_) {
      for (T& m : messages) queue_.push_back(std::move(m));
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

 private:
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
  std::deque<T> queue_;
  T current_;
  bool writing_ = false;
  bool closed_ = false;
  bool client_gone_ = false;
  bool finished_ = false;
  std::atomic<bool> cancelled_{false};
  grpc::Status final_;
  std::shared_ptr<QueueWriter> self_;
};

// A server stream whose messages are all made before it starts (a plan with explicit goals, made on the RPC
// thread): it writes them in order, the last with the status, and frees itself in OnDone. Its reactions run one
// at a time (each write starts from the end of the one before), so it needs no lock.
template <typename T>
class PresetStream final : public grpc::ServerWriteReactor<T> {
 public:
  PresetStream(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method)
      : log_(service->log(), method, ctx) {}

  void set_role(v1::Role role) { log_.set_role(role); }
  Caller* caller() { return log_.caller(); }

  /// Writes `messages` and ends the call with OK. Call once.
  void Start(std::vector<T> messages) {
    messages_ = std::move(messages);
    WriteNext();
  }
  /// Ends the call with `status` (not OK), writing nothing. Call once, instead of Start.
  void Fail(const grpc::Status& status) {
    final_ = status;
    this->Finish(final_);
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {  // the client went away
      final_ = grpc::Status(StatusCode::CANCELLED, "the client stopped reading");
      this->Finish(final_);
      return;
    }
    WriteNext();
  }
  void OnCancel() override {}
  void OnDone() override {
    log_.Done(final_);
    delete this;
  }

 private:
  void WriteNext() {
    if (next_ == messages_.size()) {
      this->Finish(final_);
      return;
    }
    const T* message = &messages_[next_++];
    if (next_ == messages_.size()) {
      this->StartWriteAndFinish(message, grpc::WriteOptions(), final_);  // the last message carries the status
    } else {
      this->StartWrite(message);
    }
  }

  CallLog log_;
  std::vector<T> messages_;
  std::size_t next_ = 0;
  grpc::Status final_;
};

// Starts a server stream whose messages `produce` computes on `pool` (pushing as it goes).
template <typename T, typename Produce>
grpc::ServerWriteReactor<T>* Stream(SkillServiceImpl* service, WorkerPool& pool, grpc::CallbackServerContext* ctx,
                                    const char* method, Produce produce) {
  const std::shared_ptr<QueueWriter<T>> writer = QueueWriter<T>::Create(service, ctx, method);
  Caller caller;
  try {
    caller = service->Authorize(ctx, method, writer->caller());
  } catch (const std::exception& e) {
    writer->Close(ToStatus(e));
    return writer.get();
  }
  const bool queued = pool.TryPost([writer, caller, ctx, produce = std::move(produce)]() mutable {
    grpc::Status status;
    try {
      if (ctx->IsCancelled()) Fail(StatusCode::CANCELLED, "cancelled before the work started");
      produce(caller, writer.get());
    } catch (const std::exception& e) {
      status = ToStatus(e);
    }
    writer->Close(status);
  });
  if (!queued) writer->Close(QueueFull(pool));
  return writer.get();
}

}  // namespace skill::server
