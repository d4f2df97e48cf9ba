// The methods whose request message is read only after the call's token was checked, served on gRPC's public
// generic callback API.
//
// gRPC reads the one request message of a unary or server-streaming method before the application sees the call:
// a 60 MiB PlanTask, ImportSkill or Backup call without a token was received (and parsed) before it was refused.
// So every such method of skill.v1.SkillService is marked generic on the typed service (grpc::Service::
// MarkMethodGeneric) and served by TokenFirstService, a grpc::CallbackGenericService (registered with
// ServerBuilder::RegisterCallbackGenericService): gRPC hands such a call over as soon as its metadata has arrived,
// as a bidirectional stream of serialized messages, and reads no message before the reactor asks for one. The
// method's reactor (AuthorizedFirst in service.cc for a unary method, ReadThenStream in call_reactors.h for a
// server-streaming one) checks the token first; a refused call ends with nothing read; otherwise it reads the
// message, parses it as the method's request (grpc::SerializationTraits: protobuf), calls the method's typed
// handler and serializes its typed answers the same way. The client sees the unary or server-streaming call it
// made. Only the client-streaming methods (UploadDemonstration, LearnTask) stay on the typed service: gRPC reads
// none of their messages before the handler asks either.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <utility>

#include <grpcpp/generic/async_generic_service.h>
#include <grpcpp/grpcpp.h>

namespace skill::server {

class TokenFirstService final : public grpc::CallbackGenericService {
 public:
  /// Makes the reactor of one call of a method (its token not yet checked, nothing read).
  using MakeReactor = std::function<grpc::ServerGenericBidiReactor*(grpc::GenericCallbackServerContext*)>;

  /// Serves `full_method` ("/skill.v1.SkillService/PlanTask") with the reactors `make` makes. Before the server
  /// starts (the table is read without a lock once calls come).
  void Add(std::string full_method, MakeReactor make) { methods_[std::move(full_method)] = std::move(make); }

  /// gRPC's entry for every call no registered service has: a method of the table, or UNIMPLEMENTED naming it.
  grpc::ServerGenericBidiReactor* CreateReactor(grpc::GenericCallbackServerContext* ctx) override {
    const auto it = methods_.find(ctx->method());
    if (it != methods_.end()) return it->second(ctx);
    class Unknown final : public grpc::ServerGenericBidiReactor {
     public:
      explicit Unknown(const std::string& method) {
        Finish(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, "unknown method " + method));
      }
      void OnDone() override { delete this; }
    };
    return new Unknown(ctx->method());
  }

 private:
  std::map<std::string, MakeReactor, std::less<>> methods_;
};

}  // namespace skill::server
