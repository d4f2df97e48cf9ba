// skill.v1.SkillService on gRPC's callback API: handlers authenticate, validate and convert, then call the
// learning library and the skill library; heavy work (learning, generalisation, planning from an image) runs on
// worker pools so that it never stalls the RPC threads (an explicit-goal plan, tens of microseconds, is made on
// the RPC thread). One log line per call: method, peer, role, status, latency.
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>

#include <spdlog/logger.h>

#include "vision/goal_generalisation.h"
#include "learning/skill_learner.h"
#include "server/config.h"
#include "server/generation_cache.h"
#include "server/model_cache.h"
#include "server/read_after_authorizing.h"
#include "server/worker_pool.h"
#include "skill/v1/service.grpc.pb.h"
#include "storage/skill_library.h"

namespace skill::server {

/// The caller of one call, once authenticated.
struct Caller {
  v1::Role role = v1::ROLE_UNSPECIFIED;
  std::string token_id;
  std::string cell;  ///< the cell name a cell token is bound to ("" = unbound)
};

/// Calls ended so far (every call's log line counts one): the server's idle detector for malloc_trim.
std::uint64_t CallsDone();

/// A new access token's secret: 40 characters from [A-Za-z0-9] drawn from std::random_device (~238 bits).
std::string NewTokenSecret();

template <typename T>
class QueueWriter;

// The typed service: every method whose request is one message is marked generic on it and served by
// TokenFirstService (read_after_authorizing.h) so that its token is checked before its message is read; the
// client-streaming methods stay on it.
using SkillServiceBase = v1::SkillService::CallbackService;

class SkillServiceImpl final : public SkillServiceBase {
 public:
  SkillServiceImpl(storage::SkillLibrary& library, const ServerConfig& config, std::shared_ptr<spdlog::logger> log);
  ~SkillServiceImpl() override;

  // Demonstrations.
  grpc::ServerReadReactor<v1::UploadDemonstrationRequest>* UploadDemonstration(grpc::CallbackServerContext* ctx,
                                                                                v1::DemonstrationInfo* response) override;
  grpc::ServerUnaryReactor* ListDemonstrations(grpc::CallbackServerContext* ctx, const v1::ListDemonstrationsRequest* req,
                                               v1::ListDemonstrationsResponse* resp) override;
  grpc::ServerUnaryReactor* GetDemonstration(grpc::CallbackServerContext* ctx, const v1::GetDemonstrationRequest* req,
                                             v1::Demonstration* resp) override;
  grpc::ServerUnaryReactor* DeleteDemonstration(grpc::CallbackServerContext* ctx,
                                                const v1::DeleteDemonstrationRequest* req,
                                                v1::DeleteResponse* resp) override;
  // Skills.
  // The server-streaming handlers (LearnSkill, GenerateTrajectory, PlanTask, Backup) are called once the token was
  // checked and the request read (ReadThenStream); each writes its answers to `out` and closes it, at once or from
  // a worker pool (Stream).
  void LearnSkill(grpc::CallbackServerContext* ctx, const v1::LearnSkillRequest* req,
                  std::shared_ptr<QueueWriter<v1::LearnSkillEvent>> out);
  grpc::ServerUnaryReactor* GetSkill(grpc::CallbackServerContext* ctx, const v1::GetSkillRequest* req,
                                     v1::Skill* resp) override;
  grpc::ServerUnaryReactor* ListSkills(grpc::CallbackServerContext* ctx, const v1::ListSkillsRequest* req,
                                       v1::ListSkillsResponse* resp) override;
  grpc::ServerUnaryReactor* ExportSkill(grpc::CallbackServerContext* ctx, const v1::GetSkillRequest* req,
                                        v1::ExportResponse* resp) override;
  grpc::ServerUnaryReactor* ImportSkill(grpc::CallbackServerContext* ctx, const v1::ImportSkillRequest* req,
                                        v1::Skill* resp) override;
  grpc::ServerUnaryReactor* DeleteSkill(grpc::CallbackServerContext* ctx, const v1::DeleteSkillRequest* req,
                                        v1::DeleteResponse* resp) override;
  grpc::ServerUnaryReactor* PinSkill(grpc::CallbackServerContext* ctx, const v1::PinRequest* req,
                                     v1::SkillSummary* resp) override;
  // Tasks.
  grpc::ServerReadReactor<v1::LearnTaskRequest>* LearnTask(grpc::CallbackServerContext* ctx, v1::Task* resp) override;
  grpc::ServerUnaryReactor* GetTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                    v1::Task* resp) override;
  grpc::ServerUnaryReactor* ListTasks(grpc::CallbackServerContext* ctx, const v1::ListTasksRequest* req,
                                      v1::ListTasksResponse* resp) override;
  grpc::ServerUnaryReactor* ExportTask(grpc::CallbackServerContext* ctx, const v1::GetTaskRequest* req,
                                       v1::ExportResponse* resp) override;
  grpc::ServerUnaryReactor* ImportTask(grpc::CallbackServerContext* ctx, const v1::ImportTaskRequest* req,
                                       v1::Task* resp) override;
  grpc::ServerUnaryReactor* DeleteTask(grpc::CallbackServerContext* ctx, const v1::DeleteTaskRequest* req,
                                       v1::DeleteResponse* resp) override;
  grpc::ServerUnaryReactor* PinTask(grpc::CallbackServerContext* ctx, const v1::PinRequest* req,
                                    v1::TaskSummary* resp) override;
  // Calibration.
  grpc::ServerUnaryReactor* PutCalibration(grpc::CallbackServerContext* ctx, const v1::PutCalibrationRequest* req,
                                           v1::Calibration* resp) override;
  grpc::ServerUnaryReactor* GetCalibration(grpc::CallbackServerContext* ctx, const v1::GetCalibrationRequest* req,
                                           v1::Calibration* resp) override;
  grpc::ServerUnaryReactor* ListCalibrations(grpc::CallbackServerContext* ctx, const v1::ListCalibrationsRequest* req,
                                             v1::ListCalibrationsResponse* resp) override;
  // Generalisation and planning.
  grpc::ServerUnaryReactor* GeneralizeGoals(grpc::CallbackServerContext* ctx, const v1::GeneralizeGoalsRequest* req,
                                            v1::GeneralizedGoals* resp) override;
  void GenerateTrajectory(grpc::CallbackServerContext* ctx, const v1::GenerateTrajectoryRequest* req,
                          std::shared_ptr<QueueWriter<v1::TrajectoryChunk>> out);
  void PlanTask(grpc::CallbackServerContext* ctx, const v1::PlanTaskRequest* req,
                std::shared_ptr<QueueWriter<v1::PlanChunk>> out);
  // Executions.
  grpc::ServerUnaryReactor* ReportExecution(grpc::CallbackServerContext* ctx, const v1::ExecutionReport* req,
                                            v1::ExecutionReport* resp) override;
  grpc::ServerUnaryReactor* ListExecutions(grpc::CallbackServerContext* ctx, const v1::ListExecutionsRequest* req,
                                           v1::ListExecutionsResponse* resp) override;
  // Administration.
  grpc::ServerUnaryReactor* CreateToken(grpc::CallbackServerContext* ctx, const v1::CreateTokenRequest* req,
                                        v1::CreateTokenResponse* resp) override;
  grpc::ServerUnaryReactor* ListTokens(grpc::CallbackServerContext* ctx, const v1::ListTokensRequest* req,
                                       v1::ListTokensResponse* resp) override;
  grpc::ServerUnaryReactor* RevokeToken(grpc::CallbackServerContext* ctx, const v1::RevokeTokenRequest* req,
                                        v1::TokenInfo* resp) override;
  void Backup(grpc::CallbackServerContext* ctx, const v1::BackupRequest* req,
              std::shared_ptr<QueueWriter<v1::FileChunk>> out);

  /// Authenticates the call's bearer token and checks the role may call `method` (the short name, e.g.
  /// "PlanTask"). Known tokens are cached (GenerationCache): a token created or revoked counts from the next
  /// call on. Throws ServiceError UNAUTHENTICATED or PERMISSION_DENIED, or what the token store throws.
  /// `identified` (optional) gets the caller as soon as the token is known, before the role is checked (the log
  /// line of a PERMISSION_DENIED call names the token and its role).
  Caller Authorize(const grpc::CallbackServerContext* ctx, const char* method, Caller* identified = nullptr) const;

  // Shared by the reactors (service.cc).
  storage::SkillLibrary& library() { return library_; }
  const ServerConfig& config() const { return config_; }
  spdlog::logger& log() { return *log_; }
  WorkerPool& learning_pool() { return learning_pool_; }
  WorkerPool& compute_pool() { return compute_pool_; }
  /// The skill (name, version: 0 = pinned or latest) ready to generate, from the model cache (ModelCache::Skill).
  std::shared_ptr<const learning::SkillModel> Skill(const std::string& name, std::uint32_t version,
                                                    ServedVersion* served) {
    return models_.Skill(name, version, served);
  }
  /// GenerateTask's prepared rollouts of `skill` (as Skill returned it) at dt (ModelCache::Rollouts).
  std::shared_ptr<const learning::TaskRollouts> Rollouts(const std::shared_ptr<const learning::SkillModel>& skill,
                                                         double dt) {
    return models_.Rollouts(skill, dt);
  }
  /// The task ready to generalise (ModelCache::Task).
  std::shared_ptr<const learning::GoalGeneraliser> Task(const std::string& name, std::uint32_t version,
                                                        ServedVersion* served) {
    return models_.Task(name, version, served);
  }
  ModelCache& models() { return models_; }
  /// The generic service that serves every method read after its token: registered with the server beside this
  /// one (ServerBuilder::RegisterCallbackGenericService), else those methods are UNIMPLEMENTED.
  grpc::CallbackGenericService* token_first_service() { return &token_first_; }

 private:
  /// Serves the unary method named `method` (found in service.proto's descriptor) as a stream whose message is read only once
  /// the call's token was checked, then handed to `handler`.
  template <typename Request, typename Response>
  void ReadAfterAuthorizing(const char* method,
                            grpc::ServerUnaryReactor* (SkillServiceImpl::*handler)(grpc::CallbackServerContext*,
                                                                                   const Request*, Response*));
  /// The same for the server-streaming method `method`: its message is read once the token was checked, then
  /// handed to `handler` with the stream it answers on (ReadThenStream).
  template <typename Request, typename Response>
  void ReadAfterAuthorizing(const char* method,
                            void (SkillServiceImpl::*handler)(grpc::CallbackServerContext*, const Request*,
                                                              std::shared_ptr<QueueWriter<Response>>));

  storage::SkillLibrary& library_;
  ServerConfig config_;
  std::shared_ptr<spdlog::logger> log_;
  // A stored token as Authorize needs it, keyed by the SHA-256 of its secret (known tokens only, revoked ones
  // included: unknown secrets are not kept, so guessing cannot fill the cache).
  struct KnownToken {
    Caller caller;
    bool revoked = false;
    std::string expires_at;  ///< RFC 3339 UTC as NowRfc3339 writes it; "" = never
  };
  mutable GenerationCache<KnownToken> known_tokens_;
  ModelCache models_;  // before the pools: they join before the models die
  WorkerPool learning_pool_;
  WorkerPool compute_pool_;
  TokenFirstService token_first_;
};

}  // namespace skill::server
