// Clients spread over several servers and retry (issue 20): client::CreateChannel with a comma-separated list sends
// calls round-robin to every server that is up, and an idempotent call meeting a dead server is retried on another,
// so the caller sees no failure. The two servers here have libraries of their own (on a PostgreSQL run, one schema
// each), so that which server answered shows in the answer.
#include <chrono>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <gtest/gtest.h>

#include "client/skill_client.h"
#include "client/trajectory_io.h"
#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

// How many demonstrations of "spread" the server the channel picked holds (NOT_FOUND counts as none); -1 if the call
// failed otherwise.
int CountDemonstrations(v1::SkillService::Stub& stub, const std::string& token) {
  v1::ListDemonstrationsRequest req;
  req.set_skill("spread");
  v1::ListDemonstrationsResponse resp;
  auto ctx = Authorized(token, 10);
  const grpc::Status status = stub.ListDemonstrations(ctx.get(), req, &resp);
  if (status.error_code() == grpc::StatusCode::NOT_FOUND) return 0;
  if (!status.ok()) return -1;
  return resp.demonstrations_size();
}

// Verifies that the retried methods are exactly the ones that change nothing more when sent again: every read
// (Get, List, Export), the computed answers, the pins and uploads; never a method that stores or changes something
// each time (learning, imports, reports, deletes, tokens, calibrations). The list comes from service.proto's
// idempotency_level options, so a method added without one is not retried.
TEST(SpreadTest, RetriedMethodsAreTheIdempotentOnesOfTheService) {
  const std::vector<std::string> retried = client::RetriedMethods();
  const std::set<std::string> got(retried.begin(), retried.end());
  for (const char* name : {"ListDemonstrations", "GetDemonstration", "GetSkill", "ListSkills", "ExportSkill",
                           "GetTask", "ListTasks", "ExportTask", "GetCalibration", "ListCalibrations",
                           "GeneralizeGoals", "GenerateTrajectory", "PlanTask", "ListExecutions", "ListTokens",
                           "Backup", "UploadDemonstration", "PinSkill", "PinTask"}) {
    EXPECT_EQ(got.count(name), 1u) << name << " is not retried";
  }
  for (const char* name : {"LearnSkill", "LearnTask", "ImportSkill", "ImportTask", "DeleteDemonstration",
                           "DeleteSkill", "DeleteTask", "PutCalibration", "ReportExecution", "CreateToken",
                           "RevokeToken"}) {
    EXPECT_EQ(got.count(name), 0u) << name << " would be retried";
  }
  // Every method of the service is one or the other: a new method fails here until it is classified.
  const auto* service = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(
      v1::SkillService::service_full_name());
  ASSERT_NE(service, nullptr);
  EXPECT_EQ(service->method_count(), 30);
  EXPECT_NE(client::ServiceConfigJson().find(R"("method":"ListCalibrations")"), std::string::npos);
}

// Verifies that an address list is parsed entry by entry: spaces dropped, and an empty entry or one without a port
// refused, naming the entry.
TEST(SpreadTest, AddressListsAreCheckedEntryByEntry) {
  EXPECT_EQ(client::ServerAddresses("127.0.0.1:1, 127.0.0.1:2"),
            (std::vector<std::string>{"127.0.0.1:1", "127.0.0.1:2"}));
  client::ConnectionFlags flags;
  flags.server = "127.0.0.1:1,127.0.0.1:2,[::1]:3";
  EXPECT_EQ(client::ResolveConnection(flags).address, flags.server);
  flags.server = "127.0.0.1:1,,127.0.0.1:2";
  try {
    client::ResolveConnection(flags);
    ADD_FAILURE() << "an empty entry was accepted";
  } catch (const client::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("empty entry"), std::string::npos) << e.what();
  }
  flags.server = "127.0.0.1:1,replica-b";
  try {
    client::ResolveConnection(flags);
    ADD_FAILURE() << "an entry without a port was accepted";
  } catch (const client::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'replica-b' has no port"), std::string::npos) << e.what();
  }
  // A list mixing address families cannot be one static list.
  client::Connection mixed;
  mixed.address = "127.0.0.1:1,[::1]:2";
  EXPECT_THROW(client::CreateChannel(mixed), client::InputError);
}

// Verifies that a channel to two servers sends calls to both (round-robin), and that once one is killed every call
// still succeeds: the calls sent to the dead one are retried on the other (gRPC's retry policy), and the dead one
// is skipped from then on. Also times the calls right after the kill.
TEST(SpreadTest, CallsGoRoundRobinAndAreRetriedOnTheOtherServerWhenOneDies) {
  const std::filesystem::path dir = testing::TempDir("spread");
  ServerProcess a(dir / "a");
  ServerProcess b(dir / "b");
  // One demonstration on A only: A answers 1, B answers 0.
  auto direct_a = a.Stub();
  const auto demos = sim::SimulateDemonstrations(1, 3);
  ASSERT_TRUE(testing::Upload(*direct_a, a.operator_token(),
                              testing::UploadMessages("spread", testing::ToSamples(demos[0].trajectory)))
                  .ok());
  // The libraries are separate, so B does not know A's operator token: a call with it answered UNAUTHENTICATED
  // came from B (replicas on one PostgreSQL library share their tokens; ReplicasTest covers that).
  const std::string token_a = a.operator_token();

  client::Connection connection;
  connection.address = a.address() + "," + b.address();
  connection.token = token_a;
  auto channel = client::CreateChannel(connection);
  auto stub = v1::SkillService::NewStub(channel);

  std::set<int> seen;
  int unauthenticated = 0;
  for (int i = 0; i < 12; ++i) {
    v1::ListDemonstrationsRequest req;
    req.set_skill("spread");
    v1::ListDemonstrationsResponse resp;
    auto ctx = Authorized(token_a, 10);
    const grpc::Status status = stub->ListDemonstrations(ctx.get(), req, &resp);
    if (status.error_code() == grpc::StatusCode::UNAUTHENTICATED) {
      ++unauthenticated;  // B does not know A's token: B answered
    } else {
      ASSERT_TRUE(status.ok()) << client::FormatStatus(status);
      seen.insert(resp.demonstrations_size());
    }
  }
  EXPECT_EQ(seen, std::set<int>{1}) << "A answered otherwise than with its one demonstration";
  EXPECT_GT(unauthenticated, 0) << "no call went to B";
  EXPECT_LT(unauthenticated, 12) << "no call went to A";

  // Kill B: the calls keep succeeding, all answered by A.
  b.Kill();
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 20; ++i) {
    EXPECT_EQ(CountDemonstrations(*stub, token_a), 1) << "call " << i << " after B was killed";
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("20 calls after one of two servers was killed: all answered, %.3f s\n", seconds);
  EXPECT_LT(seconds, 10.0);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
