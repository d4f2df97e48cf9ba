#include "server/service.h"

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <string_view>

#include <google/protobuf/descriptor.h>

#include "server/call_reactors.h"
#include "server/roles.h"
#include "server/status.h"
#include "storage/sha256.h"
#include "storage/validation.h"

// The service: its construction (which methods are read after their token), Authorize and the token secrets. The
// handlers are in one file per noun: demonstrations.cc, skills.cc, tasks.cc, goals.cc (calibrations and goal
// generalisation), plans.cc, executions.cc, administration.cc (tokens, backup); what they share in
// call_reactors.h, conversions.h and request_fields.h.

namespace skill::server {
namespace {

// One call of a unary method, served on the generic API (read_after_authorizing.h): the token is checked from the
// metadata first; only then is the message read (StartRead), parsed and handed to the unary handler, which ends
// the call through End (t_unary_end). The client sees a unary call: one request, one response or a status.
template <typename Request, typename Response>
class AuthorizedFirst final : public grpc::ServerGenericBidiReactor, public UnaryEnd {
 public:
  using Handler = grpc::ServerUnaryReactor* (SkillServiceImpl::*)(grpc::CallbackServerContext*, const Request*,
                                                                  Response*);
  AuthorizedFirst(SkillServiceImpl* service, grpc::CallbackServerContext* ctx, const char* method, Handler handler)
      : service_(service), ctx_(ctx), method_(method), handler_(handler) {
    try {
      service->Authorize(ctx, method, &caller_);
    } catch (const std::exception& e) {
      Refuse(ToStatus(e));  // nothing of the message was read
      return;
    }
    StartRead(&wire_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      Refuse(grpc::Status(StatusCode::INVALID_ARGUMENT, "request: no message before the end of the stream"));
      return;
    }
    if (!grpc::SerializationTraits<Request>::Deserialize(&wire_, &request_).ok()) {
      Refuse(grpc::Status(StatusCode::INVALID_ARGUMENT, std::string("request: not a ") + Request::descriptor()->full_name()));
      return;
    }
    t_unary_end = this;
    try {
      (service_->*handler_)(ctx_, &request_, &response_);
    } catch (...) {
      t_unary_end = nullptr;
      throw;
    }
    t_unary_end = nullptr;
  }

  void End(const grpc::Status& status) override {
    if (!status.ok()) {
      Finish(status);
      return;
    }
    bool own = false;
    if (!grpc::SerializationTraits<Response>::Serialize(response_, &out_, &own).ok()) {
      Finish(grpc::Status(StatusCode::INTERNAL, "cannot serialize the response"));
      return;
    }
    StartWriteAndFinish(&out_, grpc::WriteOptions(), grpc::Status::OK);
  }

  void OnDone() override { delete this; }
  void OnCancel() override {}

 private:
  void Refuse(const grpc::Status& status) {
    CallLog log(service_->log(), method_, ctx_);
    *log.caller() = caller_;
    log.Done(status);
    Finish(status);
  }

  SkillServiceImpl* service_;
  Caller caller_;
  grpc::CallbackServerContext* ctx_;
  const char* method_;
  Handler handler_;
  grpc::ByteBuffer wire_;
  Request request_;
  Response response_;
  grpc::ByteBuffer out_;
};

}  // namespace

namespace {

// The descriptor of the method `method` of skill.v1.SkillService, which must be unary (`streaming` false) or
// server-streaming (true). The method's index in the generated service is its order in proto/skill/v1/service.proto:
// looked up by name, so that a method added or moved there cannot leave another method's handler in its place.
const google::protobuf::MethodDescriptor& SingleRequestMethod(const char* method, bool streaming) {
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("skill.v1.SkillService");
  const google::protobuf::MethodDescriptor* found = service == nullptr ? nullptr : service->FindMethodByName(method);
  if (found == nullptr || found->client_streaming() || found->server_streaming() != streaming) {
    std::fprintf(stderr, "skill-server: internal error: skill.v1.SkillService has no %s method %s\n",
                 streaming ? "server-streaming" : "unary", method);
    std::abort();  // a build whose handlers and service.proto disagree: no call could be served right
  }
  return *found;
}

}  // namespace

template <typename Request, typename Response>
void SkillServiceImpl::ReadAfterAuthorizing(
    const char* method,
    grpc::ServerUnaryReactor* (SkillServiceImpl::*handler)(grpc::CallbackServerContext*, const Request*, Response*)) {
  const google::protobuf::MethodDescriptor& found = SingleRequestMethod(method, false);
  // Generic: gRPC hands the call to TokenFirstService with nothing read (read_after_authorizing.h).
  MarkMethodGeneric(found.index());
  token_first_.Add("/" + found.service()->full_name() + "/" + found.name(),
                   [this, method, handler](grpc::GenericCallbackServerContext* ctx) {
                     return new AuthorizedFirst<Request, Response>(this, ctx, method, handler);
                   });
}

template <typename Request, typename Response>
void SkillServiceImpl::ReadAfterAuthorizing(
    const char* method,
    void (SkillServiceImpl::*handler)(grpc::CallbackServerContext*, const Request*,
                                      std::shared_ptr<QueueWriter<Response>>)) {
  const google::protobuf::MethodDescriptor& found = SingleRequestMethod(method, true);
  MarkMethodGeneric(found.index());
  token_first_.Add("/" + found.service()->full_name() + "/" + found.name(),
                   [this, method, handler](grpc::GenericCallbackServerContext* ctx) {
                     return ReadThenStream<Request, Response>::Start(this, ctx, method, handler);
                   });
}

std::string NewTokenSecret() {
  static const char kAlphabet[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  std::random_device rd;
  std::string s;
  for (int i = 0; i < 40; ++i) s.push_back(kAlphabet[rd() % 62]);
  return s;
}

SkillServiceImpl::SkillServiceImpl(storage::SkillLibrary& library, const ServerConfig& config,
                                   std::shared_ptr<spdlog::logger> log)
    : library_(library),
      config_(config),
      log_(std::move(log)),
      models_(library, static_cast<std::size_t>(config.limits.model_cache_bytes)),
      learning_pool_("learning", config.learning_threads, static_cast<std::size_t>(config.limits.max_queued_jobs)),
      compute_pool_("compute", config.compute_threads, static_cast<std::size_t>(config.limits.max_queued_jobs)) {
  // Every unary method: the token before the message (AuthorizedFirst).
  ReadAfterAuthorizing("ListDemonstrations", &SkillServiceImpl::ListDemonstrations);
  ReadAfterAuthorizing("GetDemonstration", &SkillServiceImpl::GetDemonstration);
  ReadAfterAuthorizing("DeleteDemonstration", &SkillServiceImpl::DeleteDemonstration);
  ReadAfterAuthorizing("GetSkill", &SkillServiceImpl::GetSkill);
  ReadAfterAuthorizing("ListSkills", &SkillServiceImpl::ListSkills);
  ReadAfterAuthorizing("ExportSkill", &SkillServiceImpl::ExportSkill);
  ReadAfterAuthorizing("ImportSkill", &SkillServiceImpl::ImportSkill);
  ReadAfterAuthorizing("DeleteSkill", &SkillServiceImpl::DeleteSkill);
  ReadAfterAuthorizing("PinSkill", &SkillServiceImpl::PinSkill);
  ReadAfterAuthorizing("GetTask", &SkillServiceImpl::GetTask);
  ReadAfterAuthorizing("ListTasks", &SkillServiceImpl::ListTasks);
  ReadAfterAuthorizing("ExportTask", &SkillServiceImpl::ExportTask);
  ReadAfterAuthorizing("ImportTask", &SkillServiceImpl::ImportTask);
  ReadAfterAuthorizing("DeleteTask", &SkillServiceImpl::DeleteTask);
  ReadAfterAuthorizing("PinTask", &SkillServiceImpl::PinTask);
  ReadAfterAuthorizing("PutCalibration", &SkillServiceImpl::PutCalibration);
  ReadAfterAuthorizing("GetCalibration", &SkillServiceImpl::GetCalibration);
  ReadAfterAuthorizing("ListCalibrations", &SkillServiceImpl::ListCalibrations);
  ReadAfterAuthorizing("GeneralizeGoals", &SkillServiceImpl::GeneralizeGoals);
  ReadAfterAuthorizing("ReportExecution", &SkillServiceImpl::ReportExecution);
  ReadAfterAuthorizing("ListExecutions", &SkillServiceImpl::ListExecutions);
  ReadAfterAuthorizing("CreateToken", &SkillServiceImpl::CreateToken);
  ReadAfterAuthorizing("ListTokens", &SkillServiceImpl::ListTokens);
  ReadAfterAuthorizing("RevokeToken", &SkillServiceImpl::RevokeToken);
  // Every server-streaming method too (ReadThenStream).
  ReadAfterAuthorizing("LearnSkill", &SkillServiceImpl::LearnSkill);
  ReadAfterAuthorizing("GenerateTrajectory", &SkillServiceImpl::GenerateTrajectory);
  ReadAfterAuthorizing("PlanTask", &SkillServiceImpl::PlanTask);
  ReadAfterAuthorizing("Backup", &SkillServiceImpl::Backup);
}

SkillServiceImpl::~SkillServiceImpl() = default;

Caller SkillServiceImpl::Authorize(const grpc::CallbackServerContext* ctx, const char* method,
                                   Caller* identified) const {
  const auto& metadata = ctx->client_metadata();
  const auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    Fail(StatusCode::UNAUTHENTICATED, "missing token: send the metadata 'authorization: Bearer <token>'");
  }
  const std::string value(it->second.data(), it->second.size());
  constexpr std::string_view kBearer = "Bearer ";
  if (value.compare(0, kBearer.size(), kBearer) != 0) {
    Fail(StatusCode::UNAUTHENTICATED, "authorization metadata must be 'Bearer <token>'");
  }
  const std::string_view secret = std::string_view(value).substr(kBearer.size());
  const storage::Sha256Digest digest = storage::Sha256(secret);
  const std::string key(reinterpret_cast<const char*>(digest.data()), digest.size());
  const std::uint64_t generation = library_.tokens().generation();  // before the query: see GenerationCache
  std::optional<KnownToken> token = known_tokens_.Find(key, generation);
  if (!token) {
    const std::optional<v1::TokenInfo> stored = library_.tokens().Find(secret);
    if (!stored) Fail(StatusCode::UNAUTHENTICATED, "unknown or revoked token");
    token = KnownToken{{stored->role(), stored->id(), stored->cell()}, stored->revoked(), stored->expires_at()};
    known_tokens_.Put(key, generation, *token);
  }
  if (token->revoked) Fail(StatusCode::UNAUTHENTICATED, "unknown or revoked token");
  // Checked on every call, cached or not. Both times are NowRfc3339's one fixed-width UTC format, which sorts as
  // the times follow each other.
  if (!token->expires_at.empty() && storage::NowRfc3339() >= token->expires_at) {
    if (identified != nullptr) *identified = token->caller;
    Fail(StatusCode::UNAUTHENTICATED, "token " + token->caller.token_id + " expired at " + token->expires_at +
                                          ": ask an operator for a new one");
  }
  if (identified != nullptr) *identified = token->caller;
  const std::string full = std::string("/skill.v1.SkillService/") + method;
  if (!RoleAllows(token->caller.role, full)) {
    Fail(StatusCode::PERMISSION_DENIED, std::string("role ") + RoleName(token->caller.role) + " may not call " + method);
  }
  return token->caller;
}

}  // namespace skill::server
