// Files, logs and tokens of the real skill-server process as a factory's security review sees them: modes of the
// data directory and its files, leftovers of a crash removed, a zero-length library refused, the operator token
// never overwritten; log lines that a client's strings cannot forge, that name the token; token ids independent of
// the secret, labels without control characters, the last operator token kept.
#include <signal.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "codec/skill_codec.h"
#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

unsigned Mode(const std::filesystem::path& p) {
  struct stat st {};
  if (::stat(p.c_str(), &st) != 0) return 0;
  return st.st_mode & 0777;
}

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// The server's log once its buffered lines are flushed (it flushes every second; a stop flushes all).
std::string LogAfterStop(ServerProcess& server) {
  server.Stop();
  return ReadFile(server.data_dir() / "server.log");
}

// Verifies the modes: data directory 0750 (was 0755), the library and its WAL 0600 (were 0644), operator.token 0600;
// and that a backup copy and an uploaded video left by a crash are removed at start.
TEST(HardeningTest, DataDirectoryAndFilesAreTheServersAlone) {
  const std::filesystem::path dir = testing::TempDir("hardening_files");
  const std::filesystem::path data = dir / "data";
  std::filesystem::create_directories(data);
  std::filesystem::permissions(data, std::filesystem::perms(0755), std::filesystem::perm_options::replace);
  std::ofstream(data / "backup-12345.sqlite3") << "a backup copy a crash left behind";
  std::ofstream(data / "upload-678.video") << "an upload a crash left behind";
  {
    ServerProcess server(data);
    // A write, so that the WAL exists.
    ASSERT_FALSE(testing::CreateToken(*server.Stub(), server.operator_token(), v1::ROLE_CELL).empty());
    EXPECT_EQ(Mode(data), 0750u);
    if (!testing::OnPostgres()) {  // a PostgreSQL library has no file here
      EXPECT_EQ(Mode(data / "skill_library.sqlite3"), 0600u);
      EXPECT_EQ(Mode(data / "skill_library.sqlite3-wal"), 0600u);
    }
    EXPECT_EQ(Mode(data / "operator.token"), 0600u);
    EXPECT_FALSE(std::filesystem::exists(data / "backup-12345.sqlite3"));
    EXPECT_FALSE(std::filesystem::exists(data / "upload-678.video"));
    const std::string log = LogAfterStop(server);
    EXPECT_NE(log.find("removed backup-12345.sqlite3 left by an earlier run"), std::string::npos) << log;
  }
  std::filesystem::remove_all(dir);
}

// Verifies a zero-length library file is refused (it was silently re-initialised and the operator token
// replaced), and that an existing operator.token is never overwritten.
TEST(HardeningTest, ZeroLengthLibraryIsRefusedAndTheTokenFileKept) {
  if (testing::OnPostgres()) GTEST_SKIP() << "the SQLite library file; a PostgreSQL library has none";
  const std::filesystem::path dir = testing::TempDir("hardening_empty");
  const std::filesystem::path data = dir / "data";
  std::filesystem::create_directories(data);
  std::ofstream(data / "skill_library.sqlite3").close();
  std::ofstream(data / "operator.token") << "the operator's old secret\n";
  EXPECT_THROW(ServerProcess server(data), std::runtime_error);
  EXPECT_EQ(std::filesystem::file_size(data / "skill_library.sqlite3"), 0u);
  EXPECT_EQ(ReadFile(data / "operator.token"), "the operator's old secret\n");
  EXPECT_NE(ReadFile(data / "server.log").find("the library file is empty (0 bytes)"), std::string::npos)
      << ReadFile(data / "server.log");
  // A new library over a token file that exists: refused too (O_EXCL), the old file unchanged.
  std::filesystem::remove(data / "skill_library.sqlite3");
  EXPECT_THROW(ServerProcess server(data), std::runtime_error);
  EXPECT_EQ(ReadFile(data / "operator.token"), "the operator's old secret\n");
  std::filesystem::remove_all(dir);
}

// Verifies a client's strings cannot forge a log line (units with a newline and a fake CreateToken line were
// written raw), that every call's line names the token, and that PERMISSION_DENIED names the role.
TEST(HardeningTest, LogLinesCannotBeForgedAndNameTheToken) {
  const std::filesystem::path dir = testing::TempDir("hardening_log");
  ServerProcess server(dir / "data");
  auto stub = server.Stub();
  std::string cell_id;
  const std::string cell = testing::CreateToken(*stub, server.operator_token(), v1::ROLE_CELL, &cell_id);
  ASSERT_FALSE(cell.empty());
  const std::string forged =
      "m\"\n[2026-12-18 04:00:00.000] [skill-server] [info] call method=CreateToken peer=ipv4:127.0.0.1:1 "
      "role=operator status=OK latency_ms=0.1\x1b[2K";
  std::vector<v1::UploadDemonstrationRequest> messages{testing::UploadHeader("forge", 0)};
  messages[0].mutable_header()->set_units(forged);
  EXPECT_EQ(testing::Upload(*stub, server.operator_token(), messages).error_code(), StatusCode::INVALID_ARGUMENT);
  {
    v1::DeleteSkillRequest req;
    req.set_skill("peg");
    v1::DeleteResponse resp;
    auto ctx = Authorized(cell);
    EXPECT_EQ(stub->DeleteSkill(ctx.get(), req, &resp).error_code(), StatusCode::PERMISSION_DENIED);
  }
  const std::string log = LogAfterStop(server);
  std::istringstream lines(log);
  int create_token_lines = 0;
  bool denied_named = false;
  for (std::string line; std::getline(lines, line);) {
    EXPECT_EQ(line.find('\x1b'), std::string::npos) << "a raw escape in: " << line;
    // A line of the logger's own: its time stamp, name and level, then the call.
    static const std::regex kCallLine(R"(^\[[0-9: .-]+\] \[skill-server\] \[[a-z]+\] call method=CreateToken )");
    if (std::regex_search(line, kCallLine)) ++create_token_lines;
    if (line.find("method=DeleteSkill") != std::string::npos) {
      denied_named = line.find("role=cell token=" + cell_id + " status=PERMISSION_DENIED") != std::string::npos;
    }
    if (line.find("call method=") != std::string::npos) {
      EXPECT_NE(line.find(" token="), std::string::npos) << line;
      EXPECT_EQ(line.rfind("[20", 0), 0u) << "every line starts with the logger's own time stamp: " << line;
    }
  }
  EXPECT_EQ(create_token_lines, 1) << "only the real CreateToken call is logged as one:\n" << log;
  EXPECT_TRUE(denied_named) << log;
  EXPECT_NE(log.find("method=UploadDemonstration"), std::string::npos);
  EXPECT_NE(log.find("\\x0a[2026-12-18"), std::string::npos) << "the newline is escaped, the text kept:\n" << log;
  std::filesystem::remove_all(dir);
}

// Verifies tokens: the public id is not a part of the secret (it was its first 8 characters), a label with a
// terminal escape is refused, and the last operator token cannot be revoked (by itself or another).
TEST(HardeningTest, TokenIdsLabelsAndTheLastOperator) {
  const std::filesystem::path dir = testing::TempDir("hardening_tokens");
  ServerProcess server(dir / "data");
  auto stub = server.Stub();
  const std::string op = server.operator_token();
  for (int i = 0; i < 5; ++i) {
    std::string id;
    const std::string secret = testing::CreateToken(*stub, op, v1::ROLE_DEMONSTRATOR, &id);
    ASSERT_FALSE(secret.empty());
    const std::string public_part = id.substr(id.find('-') + 1);
    EXPECT_EQ(secret.find(public_part), std::string::npos) << id << " is a part of its secret";
  }
  {
    v1::CreateTokenRequest req;
    req.set_role(v1::ROLE_CELL);
    req.set_label("bench\x1b]0;owned\x07");
    v1::CreateTokenResponse resp;
    auto ctx = Authorized(op);
    const grpc::Status s = stub->CreateToken(ctx.get(), req, &resp);
    EXPECT_EQ(s.error_code(), StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(s.error_message().find("label: 'bench\\x1b]0;owned\\x07' has a control character"), std::string::npos)
        << s.error_message();
  }
  const auto revoke = [&](const std::string& token, const std::string& id) {
    v1::RevokeTokenRequest req;
    req.set_id(id);
    v1::TokenInfo resp;
    auto ctx = Authorized(token);
    return stub->RevokeToken(ctx.get(), req, &resp);
  };
  const grpc::Status self = revoke(op, "operator-bootstrap");
  EXPECT_EQ(self.error_code(), StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(self.error_message().find("is the last operator token (the caller's own)"), std::string::npos)
      << self.error_message();
  std::string second_id;
  const std::string second = testing::CreateToken(*stub, op, v1::ROLE_OPERATOR, &second_id);
  ASSERT_FALSE(second.empty());
  EXPECT_TRUE(revoke(second, "operator-bootstrap").ok()) << "with two operators one may go";
  EXPECT_EQ(revoke(second, second_id).error_code(), StatusCode::FAILED_PRECONDITION);
  std::filesystem::remove_all(dir);
}

// The server's peak resident memory, KiB (VmHWM).
long PeakRssKiB(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

// Verifies the token is checked before the message is read: six unauthenticated 60 MiB calls (ImportSkill,
// PutCalibration, GeneralizeGoals, with no token or a wrong one) are refused UNAUTHENTICATED and the server's peak
// memory grows by far less than the six messages (it grew by 203-281 MiB when gRPC received and parsed them first).
TEST(HardeningTest, UnauthenticatedLargeCallsAreRefusedBeforeTheirMessageIsRead) {
  const std::filesystem::path dir = testing::TempDir("hardening_auth");
  ServerProcess server(dir / "data");
  auto stub = server.Stub();
  const long before = PeakRssKiB(server.pid());
  const std::string big(60u << 20, 'x');
  double slowest = 0.0;
  for (int i = 0; i < 6; ++i) {
    grpc::ClientContext ctx;
    if (i % 2 == 1) ctx.AddMetadata("authorization", "Bearer not-a-token");
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const auto start = std::chrono::steady_clock::now();
    grpc::Status s;
    if (i / 2 == 0) {
      v1::ImportSkillRequest req;
      req.set_json(big);
      v1::Skill resp;
      s = stub->ImportSkill(&ctx, req, &resp);
    } else if (i / 2 == 1) {
      v1::PutCalibrationRequest req;
      req.mutable_calibration()->set_name(big);
      v1::Calibration resp;
      s = stub->PutCalibration(&ctx, req, &resp);
    } else {
      v1::GeneralizeGoalsRequest req;
      req.set_image(big);
      v1::GeneralizedGoals resp;
      s = stub->GeneralizeGoals(&ctx, req, &resp);
    }
    slowest = std::max(slowest, std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    EXPECT_EQ(s.error_code(), StatusCode::UNAUTHENTICATED) << i << ": " << s.error_message();
  }
  const long after = PeakRssKiB(server.pid());
  std::printf("six unauthenticated 60 MiB calls: peak RSS %ld -> %ld KiB (+%ld KiB), slowest refusal %.3f s\n", before,
              after, after - before, slowest);
  // Before: +203 MiB (six messages received and parsed). Now 14-63 MiB over runs: the transport buffers what the
  // client had in flight when the refusal came, never all six.
  EXPECT_LT(after - before, 96 * 1024) << "the 60 MiB messages were received or parsed";
  EXPECT_TRUE(server.Healthy());
  std::filesystem::remove_all(dir);
}

// The peak memory (KiB) six unauthenticated calls of one server-streaming method add to a fresh server, each with
// a 60 MiB message (field 1, a string of every request here but BackupRequest's, where it is an unknown field,
// parsed and kept all the same); every call must be refused UNAUTHENTICATED.
template <typename Request, typename Event, typename Call>
long SixUnauthenticatedStreams(const std::filesystem::path& data, Call call, double* slowest) {
  ServerProcess server(data);
  auto stub = server.Stub();
  const long before = PeakRssKiB(server.pid());
  Request req;
  req.GetReflection()->MutableUnknownFields(&req)->AddLengthDelimited(1, std::string(60u << 20, 'x'));
  for (int i = 0; i < 6; ++i) {
    grpc::ClientContext ctx;
    if (i % 2 == 1) ctx.AddMetadata("authorization", "Bearer not-a-token");
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const auto start = std::chrono::steady_clock::now();
    auto reader = call(*stub, &ctx, req);
    Event event;
    while (reader->Read(&event)) {
    }
    const grpc::Status s = reader->Finish();
    *slowest = std::max(*slowest, std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    EXPECT_EQ(s.error_code(), StatusCode::UNAUTHENTICATED) << i << ": " << s.error_message();
  }
  const long grown = PeakRssKiB(server.pid()) - before;
  EXPECT_TRUE(server.Healthy());
  return grown;
}

// Verifies the same for the server-streaming methods (PlanTask, LearnSkill, GenerateTrajectory, Backup): their
// message was received (and, but for PlanTask's, parsed) before the token was checked, now it is read only after
// (PlanTask's since it is served on the generic API too: +137 to +187 MiB before).
TEST(HardeningTest, UnauthenticatedLargeStreamingCallsAreRefusedBeforeTheirMessageIsRead) {
  const std::filesystem::path dir = testing::TempDir("hardening_auth_streams");
  double slowest = 0.0;
  const long plan = SixUnauthenticatedStreams<v1::PlanTaskRequest, v1::PlanChunk>(
      dir / "plan", [](auto& stub, auto* ctx, const auto& req) { return stub.PlanTask(ctx, req); }, &slowest);
  const long learn = SixUnauthenticatedStreams<v1::LearnSkillRequest, v1::LearnSkillEvent>(
      dir / "learn", [](auto& stub, auto* ctx, const auto& req) { return stub.LearnSkill(ctx, req); }, &slowest);
  const long generate = SixUnauthenticatedStreams<v1::GenerateTrajectoryRequest, v1::TrajectoryChunk>(
      dir / "generate", [](auto& stub, auto* ctx, const auto& req) { return stub.GenerateTrajectory(ctx, req); },
      &slowest);
  const long backup = SixUnauthenticatedStreams<v1::BackupRequest, v1::FileChunk>(
      dir / "backup", [](auto& stub, auto* ctx, const auto& req) { return stub.Backup(ctx, req); }, &slowest);
  std::printf("six unauthenticated 60 MiB calls, peak RSS growth: PlanTask +%ld KiB, LearnSkill +%ld KiB, "
              "GenerateTrajectory +%ld KiB, Backup +%ld KiB; slowest refusal %.3f s\n",
              plan, learn, generate, backup, slowest);
  // Received first, one 60 MiB message alone is 60 MiB (and its parsed copy as much again); the unary methods'
  // bound (the transport buffers what the client had in flight when the refusal came, never all six).
  const long bound = 96 * 1024;
  EXPECT_LT(plan, bound) << "PlanTask's 60 MiB messages were received or parsed";
  EXPECT_LT(learn, bound) << "LearnSkill's 60 MiB messages were received or parsed";
  EXPECT_LT(generate, bound) << "GenerateTrajectory's 60 MiB messages were received or parsed";
  EXPECT_LT(backup, bound) << "Backup's 60 MiB messages were received or parsed";
  std::filesystem::remove_all(dir);
}

// A LearnSkill of "peg" that runs for minutes (em_tolerance 1e-300, 10000 EM iterations, K up to 20, 1000 steps):
// the defaults first (a message's unset fields are zeros, which are not valid parameters), then the heavy ones.
v1::LearnSkillRequest HeavyLearning() {
  v1::LearnSkillRequest heavy;
  heavy.set_skill("peg");
  *heavy.mutable_parameters() = codec::EncodeLearningParameters(learning::SkillLearningParams{});
  heavy.mutable_parameters()->set_steps(1000);
  heavy.mutable_parameters()->set_k_min(1);
  heavy.mutable_parameters()->set_k_max(20);
  heavy.mutable_parameters()->set_em_max_iterations(10000);
  heavy.mutable_parameters()->set_em_tolerance(1e-300);
  return heavy;
}

// Verifies (issue 19, finding 2: "learning ignores the client's deadline and cannot be cancelled") that a
// LearnSkill whose client deadline passes stops its work there: with one learning worker, a second LearnSkill sent
// right after the first one's deadline is served at once instead of queueing behind minutes of EM (em_tolerance 0,
// 10000 iterations, K up to 20, 1000 steps over 12 demonstrations), and the first call is logged CANCELLED.
TEST(HardeningTest, LearningStopsAtTheClientsDeadline) {
  const std::filesystem::path dir = testing::TempDir("learn_deadline");
  ServerProcess server(dir / "data");
  auto stub = server.Stub();
  const std::string op = server.operator_token();
  for (const auto& d : sim::SimulateDemonstrations(12, 7)) {
    ASSERT_TRUE(testing::Upload(*stub, op, testing::UploadMessages("peg", testing::ToSamples(d.trajectory))).ok());
  }
  const v1::LearnSkillRequest heavy = HeavyLearning();
  const auto start = std::chrono::steady_clock::now();
  {
    auto ctx = Authorized(op, 1);
    auto reader = stub->LearnSkill(ctx.get(), heavy);
    const grpc::Status s = testing::ReadAll<v1::LearnSkillEvent>(reader);
    EXPECT_EQ(s.error_code(), StatusCode::DEADLINE_EXCEEDED) << s.error_message();
  }
  const auto cancelled = std::chrono::steady_clock::now();
  v1::Skill learned;
  const grpc::Status light = testing::LearnSkill(*stub, op, "peg", &learned);
  ASSERT_TRUE(light.ok()) << light.error_message();
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - cancelled).count();
  std::printf("LearnSkill cancelled by its 1 s deadline after %.2f s; the next LearnSkill served %.2f s later\n",
              std::chrono::duration<double>(cancelled - start).count(), waited);
  EXPECT_LT(waited, 20.0) << "the next LearnSkill waited behind the abandoned one's work";
  EXPECT_EQ(learned.version(), 1u) << "the abandoned call stored a skill";
  const std::string log = LogAfterStop(server);
  EXPECT_NE(log.find("method=LearnSkill"), std::string::npos);
  EXPECT_NE(log.find("status=CANCELLED"), std::string::npos) << "the abandoned LearnSkill is not logged CANCELLED";
  std::filesystem::remove_all(dir);
}

// Verifies (issue 19, finding 10: "SIGTERM during learning did not stop the server within 20 s") that a SIGTERM
// while a heavy LearnSkill runs (no client deadline) ends the process within its stated grace: calls in flight get
// 5 s, the process ends within 10 s of the signal (server/main.cc), and the learning client gets an error, not OK.
// The run must outlast the grace: HeavyLearning over 12 demonstrations is about 7 s of work on a quiet machine (it
// finished inside the 5 s grace and answered OK), so this test learns from 48 (about four times the work).
TEST(HardeningTest, SigtermDuringLearningEndsTheProcessWithinItsGrace) {
  const std::filesystem::path dir = testing::TempDir("learn_sigterm");
  ServerProcess server(dir / "data");
  auto stub = server.Stub();
  const std::string op = server.operator_token();
  for (const auto& d : sim::SimulateDemonstrations(48, 7)) {
    ASSERT_TRUE(testing::Upload(*stub, op, testing::UploadMessages("peg", testing::ToSamples(d.trajectory))).ok());
  }
  const v1::LearnSkillRequest heavy = HeavyLearning();
  grpc::Status learned;
  std::thread learner([&] {
    auto ctx = Authorized(op, 120);
    auto reader = stub->LearnSkill(ctx.get(), heavy);
    learned = testing::ReadAll<v1::LearnSkillEvent>(reader);
  });
  std::this_thread::sleep_for(std::chrono::seconds(2));  // the learning run is under way
  const auto signalled = std::chrono::steady_clock::now();
  ASSERT_EQ(::kill(server.pid(), SIGTERM), 0);
  const int status = server.WaitExit(std::chrono::milliseconds(20000));
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - signalled).count();
  learner.join();
  std::printf("SIGTERM during LearnSkill: the process ended %.2f s later (exit status %d); the call got %s\n", took,
              status, learned.error_message().c_str());
  ASSERT_NE(status, -1) << "the server still runs 20 s after SIGTERM";
  EXPECT_LT(took, 11.0) << "the process outlived its 10 s hard stop";
  EXPECT_FALSE(learned.ok()) << "a learning run cut by SIGTERM answered OK";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
