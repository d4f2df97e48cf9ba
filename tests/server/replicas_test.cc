// Replicas on one PostgreSQL library (issue 20, acceptance 5): what one replica writes, every other serves from its
// next call on, although each keeps decoded skills and known tokens in memory (skipped on a SQLite run: one file
// has one server); and the start-up errors of the engine choice.
#include <sys/socket.h>
#include <sys/wait.h>
#include <netinet/in.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

// Uploads `count` simulated demonstrations (seeded) of skill "peg" in the base frame.
void UploadDemonstrations(v1::SkillService::Stub& stub, const std::string& token, int count, int seed) {
  for (const auto& d : sim::SimulateDemonstrations(count, seed)) {
    ASSERT_TRUE(testing::Upload(stub, token, testing::UploadMessages("peg", testing::ToSamples(d.trajectory))).ok());
  }
}

// The approach-pick trajectory of the served version of "peg" between two fixed points, as the x column.
std::vector<double> Generate(v1::SkillService::Stub& stub, const std::string& token) {
  v1::GenerateTrajectoryRequest req;
  req.set_skill("peg");
  req.set_phase(v1::PHASE_APPROACH_PICK);
  req.mutable_start()->set_x(0.20);
  req.mutable_start()->set_y(0.05);
  req.mutable_start()->set_z(0.15);
  req.mutable_goal()->set_x(0.30);
  req.mutable_goal()->set_y(-0.05);
  req.mutable_goal()->set_z(0.02);
  req.set_dt(0.01);
  auto ctx = Authorized(token);
  auto reader = stub.GenerateTrajectory(ctx.get(), req);
  std::vector<double> x;
  v1::TrajectoryChunk chunk;
  while (reader->Read(&chunk)) x.insert(x.end(), chunk.x().begin(), chunk.x().end());
  const grpc::Status status = reader->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  return x;
}

grpc::StatusCode ListSkillsStatus(v1::SkillService::Stub& stub, const std::string& token) {
  v1::ListSkillsResponse resp;
  auto ctx = Authorized(token);
  return stub.ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp).error_code();
}

// Verifies that with two replicas on one library: a skill learned through A is served by B; relearned through A
// (new demonstrations, so another model) B serves the new version on its very next call, equal to A's, not the
// model it had decoded before; and a token revoked through A is refused by B on its next call.
TEST(ReplicasTest, WritesThroughOneReplicaCountOnTheOthersAtTheirNextCall) {
  if (!testing::OnPostgres()) GTEST_SKIP() << "replicas share a PostgreSQL library (the .postgres run)";
  const std::filesystem::path dir = testing::TempDir("replicas");
  ServerProcess a(dir / "a");
  // B opens the same library: the same connection string (the harness reads it from the data directory).
  std::filesystem::create_directories(dir / "b");
  std::filesystem::copy_file(dir / "a" / "postgres.dsn", dir / "b" / "postgres.dsn");
  ServerProcess b(dir / "b");
  EXPECT_FALSE(std::filesystem::exists(dir / "b" / "operator.token")) << "B made a first token of its own";
  const std::string token = a.operator_token();
  auto stub_a = a.Stub();
  auto stub_b = b.Stub();

  UploadDemonstrations(*stub_a, token, 4, 11);
  v1::Skill first;
  ASSERT_TRUE(testing::LearnSkill(*stub_a, token, "peg", &first).ok());
  EXPECT_EQ(first.version(), 1u);
  const std::vector<double> b_first = Generate(*stub_b, token);
  ASSERT_FALSE(b_first.empty());
  EXPECT_EQ(Generate(*stub_a, token), b_first);
  EXPECT_EQ(Generate(*stub_b, token), b_first) << "B's cached model";

  UploadDemonstrations(*stub_a, token, 4, 23);
  v1::Skill second;
  ASSERT_TRUE(testing::LearnSkill(*stub_a, token, "peg", &second).ok());
  EXPECT_EQ(second.version(), 2u);
  const std::vector<double> b_second = Generate(*stub_b, token);
  EXPECT_NE(b_second, b_first) << "B still serves version 1 after A relearned";
  EXPECT_EQ(b_second, Generate(*stub_a, token));

  std::string cell_id;
  const std::string cell = testing::CreateToken(*stub_a, token, v1::ROLE_CELL, &cell_id);
  ASSERT_FALSE(cell.empty());
  EXPECT_EQ(ListSkillsStatus(*stub_b, cell), grpc::StatusCode::OK);
  v1::RevokeTokenRequest revoke;
  revoke.set_id(cell_id);
  v1::TokenInfo revoked;
  auto ctx = Authorized(token);
  ASSERT_TRUE(stub_a->RevokeToken(ctx.get(), revoke, &revoked).ok());
  EXPECT_EQ(ListSkillsStatus(*stub_b, cell), grpc::StatusCode::UNAUTHENTICATED) << "B still accepts a revoked token";
  a.Stop();
  b.Stop();
  std::filesystem::remove_all(dir);
}

struct RunResult {
  int exit_code;
  std::string err;
  double seconds;
};

// skill-server with `args` and `environment` (VAR=value ...), under `timeout`: a server that starts when it should
// have refused is stopped (exit 124).
RunResult RunServer(const std::string& environment, const std::string& args, const std::filesystem::path& dir) {
  const std::string err = (dir / "err.txt").string();
  const std::string cmd = "env " + environment + " timeout 20 " + std::string(SKILL_BINARY_DIR) +
                          "/server/skill-server --listen 127.0.0.1:0 --data-dir " + (dir / "d").string() + " " + args +
                          " >/dev/null 2>" + err;
  const auto start = std::chrono::steady_clock::now();
  const int status = std::system(cmd.c_str());
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::ifstream f(err);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, std::string(std::istreambuf_iterator<char>(f), {}), seconds};
}

// A loopback port with nothing listening on it.
int ClosedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t length = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &length);
  ::close(fd);
  return ntohs(a.sin_port);
}

// Verifies the start-up errors of the engine choice: an unknown engine and postgres without a dsn exit 2 naming
// the key; a database that cannot be reached exits 1 within a second or two naming the host and port and libpq's
// reason, and the password of the dsn (given in the environment) is in no message.
TEST(StorageConfigTest, TheEngineChoiceFailsAtStartWithTheReason) {
  const std::filesystem::path dir = testing::TempDir("storage_config");
  RunResult r = RunServer("SKILL_STORAGE_DSN=", "--storage-engine mysql", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("storage.engine: 'mysql' is not one of sqlite postgres"), std::string::npos) << r.err;
  r = RunServer("SKILL_STORAGE_DSN=", "--storage-engine postgres", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("storage.dsn: required with storage.engine postgres"), std::string::npos) << r.err;
  const int port = ClosedPort();
  r = RunServer("'SKILL_STORAGE_DSN=host=127.0.0.1 port=" + std::to_string(port) + " user=skill password=hunter2secret'",
                "--storage-engine postgres", dir);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_LT(r.seconds, 5.0) << r.err;
  EXPECT_NE(r.err.find("cannot connect to PostgreSQL (host=127.0.0.1 port=" + std::to_string(port)), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("Connection refused"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("hunter2secret"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
