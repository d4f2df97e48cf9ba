// Who may call what, against the real skill-server process (acceptance 3 of the server issue). The spec is the
// issue's: demonstrator (upload, learn), cell (generalise, plan, generate, report executions, read), operator
// (everything, including delete, import, backup). Reading what demonstrators upload and learn (demonstrations,
// skills, tasks) is open to every role: a demonstrator lists its uploads and inspects the skill it learned; the
// cell's side (calibration, executions) is read by cells and operators. Tokens are created with CreateToken by
// the first operator token. A call that passes the role check may still fail validation: for an allowed call
// only "neither UNAUTHENTICATED nor PERMISSION_DENIED" is asserted.
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <gtest/gtest.h>

#include "codec/task_codec.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;
using Stub = v1::SkillService::Stub;

constexpr v1::Role kD = v1::ROLE_DEMONSTRATOR;
constexpr v1::Role kC = v1::ROLE_CELL;
constexpr v1::Role kO = v1::ROLE_OPERATOR;

// One RPC: its name, its group, the roles that may call it, and a request that is harmless for any caller (an
// unknown name to delete, an invalid import, ...).
struct Call {
  std::string method;
  std::string group;
  std::set<v1::Role> roles;
  std::function<grpc::Status(Stub&, const std::string& token)> send;
};

template <typename Request, typename Response>
using UnaryMethod = grpc::Status (Stub::*)(grpc::ClientContext*, const Request&, Response*);

template <typename Request, typename Response>
std::function<grpc::Status(Stub&, const std::string&)> Unary(UnaryMethod<Request, Response> method, Request req) {
  return [method, req](Stub& stub, const std::string& token) {
    Response resp;
    auto ctx = Authorized(token, 20);
    return (stub.*method)(ctx.get(), req, &resp);
  };
}

template <typename Message, typename Request, typename Method>
std::function<grpc::Status(Stub&, const std::string&)> ServerStream(Method method, Request req) {
  return [method, req](Stub& stub, const std::string& token) {
    auto ctx = Authorized(token, 20);
    auto reader = (stub.*method)(ctx.get(), req);
    return testing::ReadAll<Message>(reader);
  };
}

v1::Samples Line(int n) {
  v1::Samples s;
  for (int i = 0; i < n; ++i) {
    s.add_t(i / 15.0);
    s.add_x(0.2 + 0.001 * i);
    s.add_y(0.0);
    s.add_z(0.1);
  }
  return s;
}

template <typename T>
T With(std::function<void(T*)> set) {
  T m;
  set(&m);
  return m;
}

std::vector<Call> Calls() {
  std::vector<Call> c;
  const auto add = [&c](std::string method, std::string group, std::set<v1::Role> roles,
                        std::function<grpc::Status(Stub&, const std::string&)> send) {
    c.push_back({std::move(method), std::move(group), std::move(roles), std::move(send)});
  };
  // ---- demonstrations ----
  add("UploadDemonstration", "demonstrations", {kD, kO}, [](Stub& stub, const std::string& token) {
    return testing::Upload(stub, token, testing::UploadMessages("roles", Line(12)), nullptr, 20);
  });
  add("ListDemonstrations", "demonstrations", {kD, kC, kO},
      Unary(&Stub::ListDemonstrations,
            With<v1::ListDemonstrationsRequest>([](auto* r) { r->set_skill("roles"); })));
  add("GetDemonstration", "demonstrations", {kD, kC, kO},
      Unary(&Stub::GetDemonstration, With<v1::GetDemonstrationRequest>([](auto* r) { r->set_id(1); })));
  add("DeleteDemonstration", "demonstrations", {kO},
      Unary(&Stub::DeleteDemonstration, With<v1::DeleteDemonstrationRequest>([](auto* r) { r->set_id(999999); })));
  // ---- skills ----
  add("LearnSkill", "skills", {kD, kO},
      ServerStream<v1::LearnSkillEvent>(&Stub::LearnSkill,
                                        With<v1::LearnSkillRequest>([](auto* r) { r->set_skill("no-such-skill"); })));
  add("GetSkill", "skills", {kD, kC, kO},
      Unary(&Stub::GetSkill, With<v1::GetSkillRequest>([](auto* r) { r->set_skill("no-such-skill"); })));
  add("ListSkills", "skills", {kD, kC, kO}, Unary(&Stub::ListSkills, v1::ListSkillsRequest()));
  add("ExportSkill", "skills", {kD, kC, kO},
      Unary(&Stub::ExportSkill, With<v1::GetSkillRequest>([](auto* r) { r->set_skill("no-such-skill"); })));
  add("ImportSkill", "skills", {kO},
      Unary(&Stub::ImportSkill, With<v1::ImportSkillRequest>([](auto* r) { r->set_json("{}"); })));
  add("DeleteSkill", "skills", {kO},
      Unary(&Stub::DeleteSkill, With<v1::DeleteSkillRequest>([](auto* r) { r->set_skill("no-such-skill"); })));
  add("PinSkill", "skills", {kO}, Unary(&Stub::PinSkill, With<v1::PinRequest>([](auto* r) {
                                          r->set_name("no-such-skill");
                                          r->set_version(1);
                                        })));
  // ---- tasks ----
  add("LearnTask", "tasks", {kD, kO},
      [](Stub& stub, const std::string& token) { return testing::LearnTask(stub, token, {}); });
  add("GetTask", "tasks", {kD, kC, kO},
      Unary(&Stub::GetTask, With<v1::GetTaskRequest>([](auto* r) { r->set_task("no-such-task"); })));
  add("ListTasks", "tasks", {kD, kC, kO}, Unary(&Stub::ListTasks, v1::ListTasksRequest()));
  add("ExportTask", "tasks", {kD, kC, kO},
      Unary(&Stub::ExportTask, With<v1::GetTaskRequest>([](auto* r) { r->set_task("no-such-task"); })));
  add("ImportTask", "tasks", {kO},
      Unary(&Stub::ImportTask, With<v1::ImportTaskRequest>([](auto* r) { r->set_json("{}"); })));
  add("DeleteTask", "tasks", {kO},
      Unary(&Stub::DeleteTask, With<v1::DeleteTaskRequest>([](auto* r) { r->set_task("no-such-task"); })));
  add("PinTask", "tasks", {kO}, Unary(&Stub::PinTask, With<v1::PinRequest>([](auto* r) {
                                        r->set_name("no-such-task");
                                        r->set_version(1);
                                      })));
  // ---- calibration ----
  add("PutCalibration", "calibration", {kO},
      Unary(&Stub::PutCalibration, With<v1::PutCalibrationRequest>([](auto* r) {
              *r->mutable_calibration() = codec::EncodeCalibration(testing::TestCalibration(), "roles");
            })));
  add("GetCalibration", "calibration", {kC, kO},
      Unary(&Stub::GetCalibration, With<v1::GetCalibrationRequest>([](auto* r) { r->set_name("no-such-camera"); })));
  add("ListCalibrations", "calibration", {kC, kO}, Unary(&Stub::ListCalibrations, With<v1::ListCalibrationsRequest>([](auto*) {})));
  // ---- generalisation and planning ----
  add("GeneralizeGoals", "planning", {kC, kO},
      Unary(&Stub::GeneralizeGoals, With<v1::GeneralizeGoalsRequest>([](auto* r) { r->set_task("no-such-task"); })));
  add("GenerateTrajectory", "planning", {kC, kO},
      ServerStream<v1::TrajectoryChunk>(&Stub::GenerateTrajectory, With<v1::GenerateTrajectoryRequest>([](auto* r) {
                                          r->set_skill("no-such-skill");
                                          r->set_phase(v1::PHASE_WITHDRAW);
                                        })));
  add("PlanTask", "planning", {kC, kO},
      ServerStream<v1::PlanChunk>(&Stub::PlanTask,
                                  With<v1::PlanTaskRequest>([](auto* r) { r->set_task("no-such-task"); })));
  // ---- executions ----
  add("ReportExecution", "executions", {kC, kO},
      Unary(&Stub::ReportExecution, With<v1::ExecutionReport>([](auto* r) { r->set_plan_id("no-such-plan"); })));
  add("ListExecutions", "executions", {kC, kO},
      Unary(&Stub::ListExecutions, With<v1::ListExecutionsRequest>([](auto* r) { r->set_plan_id("no-such-plan"); })));
  // ---- administration ----
  add("CreateToken", "administration", {kO},
      Unary(&Stub::CreateToken, With<v1::CreateTokenRequest>([](auto* r) { r->set_role(v1::ROLE_UNSPECIFIED); })));
  add("ListTokens", "administration", {kO}, Unary(&Stub::ListTokens, v1::ListTokensRequest()));
  add("RevokeToken", "administration", {kO},
      Unary(&Stub::RevokeToken, With<v1::RevokeTokenRequest>([](auto* r) { r->set_id("no-such-token"); })));
  add("Backup", "administration", {kO}, ServerStream<v1::FileChunk>(&Stub::Backup, v1::BackupRequest()));
  return c;
}

const std::vector<std::string>& Groups() {
  static const std::vector<std::string> groups{"demonstrations", "skills",     "tasks",         "calibration",
                                               "planning",       "executions", "administration"};
  return groups;
}

const char* RoleLabel(v1::Role role) {
  switch (role) {
    case v1::ROLE_DEMONSTRATOR: return "demonstrator";
    case v1::ROLE_CELL: return "cell";
    case v1::ROLE_OPERATOR: return "operator";
    default: return "unspecified";
  }
}

// One server and one token per role for every test of the program.
class RolesTest : public ::testing::Test {
 public:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(testing::TempDir("roles"));
    server_ = new ServerProcess(*dir_ / "data");
    stub_ = server_->Stub().release();
    tokens_ = new std::map<v1::Role, std::string>;
    (*tokens_)[kO] = server_->operator_token();
    (*tokens_)[kD] = testing::CreateToken(*stub_, server_->operator_token(), kD);
    (*tokens_)[kC] = testing::CreateToken(*stub_, server_->operator_token(), kC);
  }
  static void TearDownTestSuite() {
    delete stub_;
    delete server_;
    delete tokens_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
  }

 protected:
  void SetUp() override {
    for (v1::Role role : {kD, kC, kO}) ASSERT_FALSE(token(role).empty()) << RoleLabel(role);
  }
  static const std::string& token(v1::Role role) { return (*tokens_)[role]; }
  static Stub& stub() { return *stub_; }
  static ServerProcess& server() { return *server_; }

 private:
  static std::filesystem::path* dir_;
  static ServerProcess* server_;
  static Stub* stub_;
  static std::map<v1::Role, std::string>* tokens_;
};

std::filesystem::path* RolesTest::dir_ = nullptr;
ServerProcess* RolesTest::server_ = nullptr;
Stub* RolesTest::stub_ = nullptr;
std::map<v1::Role, std::string>* RolesTest::tokens_ = nullptr;

class RoleAndGroupTest : public RolesTest, public ::testing::WithParamInterface<std::tuple<v1::Role, std::string>> {};

// Verifies that the role may make exactly the calls of the group that the spec gives it: an allowed call is
// neither UNAUTHENTICATED nor PERMISSION_DENIED, every other gets PERMISSION_DENIED naming the role and method.
TEST_P(RoleAndGroupTest, RoleMakesExactlyItsCallsOfTheGroup) {
  const auto& [role, group] = GetParam();
  int calls = 0;
  for (const Call& call : Calls()) {
    if (call.group != group) continue;
    ++calls;
    SCOPED_TRACE(call.method);
    const grpc::Status status = call.send(stub(), token(role));
    if (call.roles.count(role)) {
      EXPECT_NE(status.error_code(), StatusCode::PERMISSION_DENIED) << status.error_message();
      EXPECT_NE(status.error_code(), StatusCode::UNAUTHENTICATED) << status.error_message();
    } else {
      EXPECT_EQ(status.error_code(), StatusCode::PERMISSION_DENIED) << status.error_message();
      EXPECT_NE(status.error_message().find(std::string("role ") + RoleLabel(role) + " may not call " + call.method),
                std::string::npos)
          << status.error_message();
    }
  }
  EXPECT_GT(calls, 0) << "no call in group " << group;
  EXPECT_TRUE(server().Healthy());
}

INSTANTIATE_TEST_SUITE_P(EveryRoleAndGroup, RoleAndGroupTest,
                         ::testing::Combine(::testing::Values(kD, kC, kO), ::testing::ValuesIn(Groups())),
                         [](const ::testing::TestParamInfo<RoleAndGroupTest::ParamType>& info) {
                           return std::string(RoleLabel(std::get<0>(info.param))) + "_" + std::get<1>(info.param);
                         });

// Verifies that the table above covers every RPC of skill.v1.SkillService once, so that an RPC added later
// cannot go without a decision about who may call it.
TEST_F(RolesTest, EveryMethodOfTheServiceHasItsRoles) {
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("skill.v1.SkillService");
  ASSERT_NE(service, nullptr);
  std::set<std::string> methods;
  for (int i = 0; i < service->method_count(); ++i) methods.insert(service->method(i)->name());
  std::multiset<std::string> table;
  for (const Call& call : Calls()) {
    table.insert(call.method);
    EXPECT_TRUE(std::find(Groups().begin(), Groups().end(), call.group) != Groups().end()) << call.method;
  }
  for (const std::string& m : methods) EXPECT_EQ(table.count(m), 1u) << m << " is not in the role table once";
  for (const std::string& m : table) EXPECT_TRUE(methods.count(m)) << m << " is not a method of the service";
}

// Verifies that every call without a token, with an unknown token or with a malformed authorization header is
// UNAUTHENTICATED, before any role or validation check.
TEST_F(RolesTest, MissingWrongOrMalformedTokenIsUnauthenticatedOnEveryCall) {
  for (const Call& call : Calls()) {
    SCOPED_TRACE(call.method);
    const grpc::Status missing = call.send(stub(), "");
    EXPECT_EQ(missing.error_code(), StatusCode::UNAUTHENTICATED) << missing.error_message();
    EXPECT_NE(missing.error_message().find("missing token"), std::string::npos) << missing.error_message();
    const grpc::Status wrong = call.send(stub(), token(kO) + "x");
    EXPECT_EQ(wrong.error_code(), StatusCode::UNAUTHENTICATED) << wrong.error_message();
    EXPECT_NE(wrong.error_message().find("unknown or revoked token"), std::string::npos) << wrong.error_message();
  }
  // A token under another scheme than Bearer.
  v1::ListSkillsResponse resp;
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", "Token " + token(kO));
  EXPECT_EQ(stub().ListSkills(&ctx, v1::ListSkillsRequest(), &resp).error_code(), StatusCode::UNAUTHENTICATED);
  EXPECT_TRUE(server().Healthy());
}

// Verifies that a revoked token is UNAUTHENTICATED on every call, including the ones its role allowed, while
// other tokens of the same role keep working; and that only an operator may revoke.
TEST_F(RolesTest, RevokedTokenIsUnauthenticated) {
  std::string id;
  const std::string secret = testing::CreateToken(stub(), token(kO), kC, &id);
  ASSERT_FALSE(secret.empty());
  const auto list_skills = [this](const std::string& t) {
    v1::ListSkillsResponse resp;
    auto ctx = Authorized(t);
    return stub().ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp);
  };
  ASSERT_TRUE(list_skills(secret).ok());

  v1::RevokeTokenRequest req;
  req.set_id(id);
  v1::TokenInfo info;
  {
    auto ctx = Authorized(token(kC));
    EXPECT_EQ(stub().RevokeToken(ctx.get(), req, &info).error_code(), StatusCode::PERMISSION_DENIED);
  }
  {
    auto ctx = Authorized(token(kO));
    const grpc::Status revoked = stub().RevokeToken(ctx.get(), req, &info);
    ASSERT_TRUE(revoked.ok()) << revoked.error_message();
    EXPECT_TRUE(info.revoked());
    EXPECT_EQ(info.role(), kC);
  }
  for (const Call& call : Calls()) {
    SCOPED_TRACE(call.method);
    const grpc::Status status = call.send(stub(), secret);
    EXPECT_EQ(status.error_code(), StatusCode::UNAUTHENTICATED) << status.error_message();
  }
  EXPECT_TRUE(list_skills(token(kC)).ok()) << "another cell token stopped working";
  EXPECT_TRUE(server().Healthy());
}

// Verifies (issue 19, finding 8) that a token made with a lifetime carries its expiry (created, listed), works
// until then, and from then on is UNAUTHENTICATED on every call naming its id and when it expired; that a lifetime
// over limits.max_token_lifetime_s is refused naming the limit; and that a token without one never expires.
TEST_F(RolesTest, ExpiredTokenIsUnauthenticatedNamingItsExpiry) {
  v1::CreateTokenRequest req;
  req.set_role(kC);
  req.set_label("expires soon");
  req.set_lifetime_s(2);
  v1::CreateTokenResponse created;
  {
    auto ctx = Authorized(token(kO));
    const grpc::Status s = stub().CreateToken(ctx.get(), req, &created);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  const std::string expires_at = created.info().expires_at();
  ASSERT_EQ(expires_at.size(), std::string("2026-01-01T00:00:00.000Z").size()) << expires_at;
  EXPECT_GT(expires_at, created.info().created_at());
  {
    v1::ListTokensResponse listed;
    auto ctx = Authorized(token(kO));
    ASSERT_TRUE(stub().ListTokens(ctx.get(), v1::ListTokensRequest(), &listed).ok());
    bool found = false;
    for (const v1::TokenInfo& t : listed.tokens()) {
      if (t.id() == created.info().id()) {
        found = true;
        EXPECT_EQ(t.expires_at(), expires_at) << "listed with its expiry";
      } else if (t.id().rfind("operator-", 0) == 0) {
        EXPECT_EQ(t.expires_at(), "") << "the first operator token never expires";
      }
    }
    EXPECT_TRUE(found);
  }
  const auto list_skills = [this](const std::string& t) {
    v1::ListSkillsResponse resp;
    auto ctx = Authorized(t);
    return stub().ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp);
  };
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status before = list_skills(created.token());
  if (std::chrono::steady_clock::now() - start < std::chrono::seconds(2)) {
    EXPECT_TRUE(before.ok()) << before.error_message();
  }
  std::this_thread::sleep_until(start + std::chrono::milliseconds(2300));
  for (const Call& call : Calls()) {
    SCOPED_TRACE(call.method);
    const grpc::Status status = call.send(stub(), created.token());
    EXPECT_EQ(status.error_code(), StatusCode::UNAUTHENTICATED) << status.error_message();
    EXPECT_NE(status.error_message().find("token " + created.info().id() + " expired at " + expires_at),
              std::string::npos)
        << status.error_message();
  }

  req.set_lifetime_s(1000000000);
  {
    auto ctx = Authorized(token(kO));
    const grpc::Status s = stub().CreateToken(ctx.get(), req, &created);
    EXPECT_EQ(s.error_code(), StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(s.error_message().find("lifetime_s: 1000000000, over max_token_lifetime_s = 31622400"),
              std::string::npos)
        << s.error_message();
  }
  req.set_lifetime_s(0);
  {
    auto ctx = Authorized(token(kO));
    ASSERT_TRUE(stub().CreateToken(ctx.get(), req, &created).ok());
    EXPECT_EQ(created.info().expires_at(), "");
  }
  EXPECT_TRUE(list_skills(created.token()).ok());
  EXPECT_TRUE(list_skills(token(kC)).ok()) << "another cell token stopped working";
}

// Verifies (issue 19, finding 8) that a cell token bound to a cell name may report executions only under that
// name (another cell's name is PERMISSION_DENIED naming both; an empty one is filled in), that only cell tokens can
// be bound, that a cell name is checked like any name, and that an unbound cell token names any cell as before.
TEST_F(RolesTest, CellTokenBoundToACellReportsOnlyForIt) {
  const auto create = [this](v1::Role role, const std::string& cell, v1::CreateTokenResponse* out) {
    v1::CreateTokenRequest req;
    req.set_role(role);
    req.set_cell(cell);
    auto ctx = Authorized(token(kO));
    return stub().CreateToken(ctx.get(), req, out);
  };
  v1::CreateTokenResponse bound;
  ASSERT_TRUE(create(kC, "cell-a", &bound).ok());
  EXPECT_EQ(bound.info().cell(), "cell-a");
  const auto report = [this](const std::string& secret, const std::string& cell) {
    v1::ExecutionReport req;
    req.set_plan_id("no-such-plan");
    req.set_cell(cell);
    req.add_operations()->set_outcome(v1::OUTCOME_SUCCEEDED);
    v1::ExecutionReport resp;
    auto ctx = Authorized(secret);
    return stub().ReportExecution(ctx.get(), req, &resp);
  };
  const grpc::Status other = report(bound.token(), "cell-b");
  EXPECT_EQ(other.error_code(), StatusCode::PERMISSION_DENIED) << other.error_message();
  EXPECT_NE(other.error_message().find("cell: 'cell-b', but token " + bound.info().id() +
                                       " is bound to cell 'cell-a'"),
            std::string::npos)
      << other.error_message();
  // Its own name and an empty one pass the check (and then find no such plan).
  EXPECT_EQ(report(bound.token(), "cell-a").error_code(), StatusCode::NOT_FOUND);
  EXPECT_EQ(report(bound.token(), "").error_code(), StatusCode::NOT_FOUND);
  EXPECT_EQ(report(token(kC), "cell-b").error_code(), StatusCode::NOT_FOUND) << "an unbound cell token";

  v1::CreateTokenResponse refused;
  const grpc::Status demonstrator = create(kD, "cell-a", &refused);
  EXPECT_EQ(demonstrator.error_code(), StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(demonstrator.error_message().find("cell: only cell tokens are bound to a cell"), std::string::npos)
      << demonstrator.error_message();
  const grpc::Status escape = create(kC, "cell\x1b[2J", &refused);
  EXPECT_EQ(escape.error_code(), StatusCode::INVALID_ARGUMENT) << escape.error_message();
  EXPECT_NE(escape.error_message().find("cell"), std::string::npos) << escape.error_message();
}

// Verifies that the health check needs no token (a load balancer has none) while the service's calls do.
TEST_F(RolesTest, HealthCheckNeedsNoToken) {
  auto health = grpc::health::v1::Health::NewStub(server().channel());
  grpc::ClientContext ctx;
  grpc::health::v1::HealthCheckResponse resp;
  ASSERT_TRUE(health->Check(&ctx, grpc::health::v1::HealthCheckRequest(), &resp).ok());
  EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
}

}  // namespace
}  // namespace skill
