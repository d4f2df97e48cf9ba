// A server-streaming method served so that its request message is read only after the call's token was checked.
//
// gRPC reads the one request message of a server-streaming method (as of a unary one) before the application sees
// the call: a 60 MiB PlanTask, LearnSkill, GenerateTrajectory or Backup call without a token was received (and
// parsed) before it was refused. Registered as a bidirectional stream instead, the method gets no message before it
// asks: ReadThenStream is handed the authorisation's outcome when the call starts; if it is refused, the call ends
// with nothing read; else it reads the message (StartRead), parses it and hands it to the method's own handler,
// whose ServerWriteReactor is then driven through this stream: its writes and its end are forwarded (Bridge, a
// grpc::ServerCallbackWriter, the interface gRPC provides for driving a write reactor outside its own handler),
// and this stream's reactions are forwarded back to it. The client sees the server-streaming call it made.
#pragma once

#include <functional>
#include <mutex>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>
#include <grpcpp/support/server_callback.h>

namespace skill::server {

template <typename Request, typename Response>
class ReadThenStream final : public grpc::ServerBidiReactor<grpc::ByteBuffer, grpc::ByteBuffer> {
 public:
  /// Makes the method's write reactor for the parsed request (the method's handler, called once).
  using Start = std::function<grpc::ServerWriteReactor<Response>*(const Request*)>;
  /// Logs a call this stream ends itself (refused, or no parsable message).
  using LogEnd = std::function<void(const grpc::Status&)>;

  /// `authorized` is the outcome of the token check made from the call's metadata: not OK ends the call at once.
  ReadThenStream(const grpc::Status& authorized, std::string request_name, Start start, LogEnd log_end)
      : request_name_(std::move(request_name)), start_(std::move(start)), log_end_(std::move(log_end)), bridge_(this) {
    if (!authorized.ok()) {
      End(authorized);  // nothing of the message was read
      return;
    }
    StartRead(&wire_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      End(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "request: no message before the end of the stream"));
      return;
    }
    if (!grpc::SerializationTraits<Request>::Deserialize(&wire_, &request_).ok()) {
      End(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "request: not a " + request_name_));
      return;
    }
    grpc::ServerWriteReactor<Response>* const inner = start_(&request_);
    bool cancelled = false;
    {
      // Known before it is bound: the writes Bind replays may be done (OnWriteDone) before Bind returns.
      std::lock_guard<std::mutex> lock(mutex_);
      inner_ = inner;
      cancelled = cancelled_;
    }
    if (cancelled) inner->OnCancel();
    bridge_.Bind(inner);  // replays what the handler already asked for (gRPC's backlog), then forwards directly
  }
  void OnWriteDone(bool ok) override { inner()->OnWriteDone(ok); }
  void OnSendInitialMetadataDone(bool ok) override {
    if (auto* r = inner()) r->OnSendInitialMetadataDone(ok);
  }
  void OnCancel() override {
    grpc::ServerWriteReactor<Response>* r = nullptr;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      cancelled_ = true;
      r = inner_;
    }
    if (r != nullptr) r->OnCancel();
  }
  void OnDone() override {
    if (auto* r = inner()) r->OnDone();  // the method's reactor frees itself there
    delete this;
  }

 private:
  // The method's reactor's view of this stream.
  class Bridge final : public grpc::ServerCallbackWriter<Response> {
   public:
    explicit Bridge(ReadThenStream* owner) : owner_(owner) {}
    void Bind(grpc::ServerWriteReactor<Response>* reactor) {
      reactor_ = reactor;
      this->BindReactor(reactor);
    }
    void Finish(grpc::Status s) override { owner_->Finish(std::move(s)); }
    void SendInitialMetadata() override { owner_->StartSendInitialMetadata(); }
    void Write(const Response* message, grpc::WriteOptions options) override {
      if (owner_->Serialize(*message)) {
        owner_->StartWrite(&owner_->out_, std::move(options));
      } else {
        owner_->Finish(grpc::Status(grpc::StatusCode::INTERNAL, "cannot serialize a response message"));
      }
    }
    void WriteAndFinish(const Response* message, grpc::WriteOptions options, grpc::Status s) override {
      if (owner_->Serialize(*message)) {
        owner_->StartWriteAndFinish(&owner_->out_, std::move(options), std::move(s));
      } else {
        owner_->Finish(grpc::Status(grpc::StatusCode::INTERNAL, "cannot serialize a response message"));
      }
    }

   private:
    // gRPC's own bookkeeping of a call object; this one is driven by ReadThenStream, so there is none to do.
    grpc::internal::ServerReactor* reactor() override { return reactor_; }
    void CallOnDone() override {}

    ReadThenStream* owner_;
    grpc::internal::ServerReactor* reactor_ = nullptr;
  };

  grpc::ServerWriteReactor<Response>* inner() {
    std::lock_guard<std::mutex> lock(mutex_);
    return inner_;
  }
  // One write at a time (the write reactor's contract), so one buffer; the one before is done with it (gRPC's
  // serializer wants an empty buffer).
  bool Serialize(const Response& message) {
    out_.Clear();
    bool own = false;
    return grpc::SerializationTraits<Response>::Serialize(message, &out_, &own).ok();
  }
  void End(const grpc::Status& status) {
    log_end_(status);
    Finish(status);
  }

  std::string request_name_;
  Start start_;
  LogEnd log_end_;
  Bridge bridge_;
  grpc::ByteBuffer wire_;
  Request request_;
  grpc::ByteBuffer out_;
  std::mutex mutex_;
  grpc::ServerWriteReactor<Response>* inner_ = nullptr;
  bool cancelled_ = false;
};

}  // namespace skill::server
