// Server streams written from worker threads, against the real skill-server process: a 25 MiB Backup streams at
// the machine's speed (it stalled in steps of ~10 s while gRPC's default executor was switched inline), a large plan
// from the compute pool too, and a stream the client abandons at its deadline is not logged OK.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using Clock = std::chrono::steady_clock;
using testing::Authorized;
using testing::ServerProcess;

// `n` samples of a slow wave (strictly increasing times).
// `phase` makes each wave's content its own: the same content uploaded twice is stored once (issue 15).
v1::Samples Wave(int n, int phase) {
  v1::Samples s;
  for (int i = 0; i < n; ++i) {
    s.add_t(i / 15.0);
    s.add_x(0.2 + 0.01 * std::sin(i * 0.01 + phase));
    s.add_y(-0.1 + 0.0001 * (i % 1000));
    s.add_z(0.1 + 0.00001 * i);
  }
  return s;
}

class StreamsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(testing::TempDir("streams"));
    server_ = new ServerProcess(*dir_ / "data");
    auto stub = server_->Stub();
    // Four different demonstrations of 200 000 samples (4 doubles each): a library of about 25 MiB.
    for (int i = 0; i < 4; ++i) {
      ASSERT_TRUE(testing::Upload(*stub, server_->operator_token(), testing::UploadMessages("big", Wave(200000, i))).ok());
    }
    if (!testing::OnPostgres()) {  // a PostgreSQL library has no file here
      ASSERT_GE(std::filesystem::file_size(*dir_ / "data" / "skill_library.sqlite3") +
                    std::filesystem::file_size(*dir_ / "data" / "skill_library.sqlite3-wal"),
                24u << 20);
    }
  }
  static void TearDownTestSuite() {
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
  }
  static std::filesystem::path* dir_;
  static ServerProcess* server_;
};
std::filesystem::path* StreamsTest::dir_ = nullptr;
ServerProcess* StreamsTest::server_ = nullptr;

// Verifies a 25 MiB Backup, streamed from a worker thread, arrives whole in under a second, three times over (each
// took 10-40 s with the inline executor).
TEST_F(StreamsTest, BackupOf25MiBStreamsInUnderASecond) {
  auto stub = server_->Stub();
  double slowest = 0.0;
  for (int round = 0; round < 3; ++round) {
    auto ctx = Authorized(server_->operator_token(), 60);
    const auto start = Clock::now();
    auto reader = stub->Backup(ctx.get(), v1::BackupRequest());
    v1::FileChunk chunk;
    std::size_t bytes = 0;
    bool last = false;
    while (reader->Read(&chunk)) {
      bytes += chunk.data().size();
      last = chunk.last();
    }
    ASSERT_TRUE(reader->Finish().ok());
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    slowest = std::max(slowest, seconds);
    EXPECT_TRUE(last);
    EXPECT_GE(bytes, 24u << 20);
    std::printf("backup of %.1f MiB: %.3f s\n", bytes / 1048576.0, seconds);
  }
  EXPECT_LT(slowest, 1.0);
  RecordProperty("slowest_backup_s", std::to_string(slowest));
}

// Verifies a Backup the client abandons at its deadline (it reads nothing) is logged CANCELLED or
// DEADLINE_EXCEEDED, not OK.
TEST_F(StreamsTest, StreamAbandonedAtItsDeadlineIsNotLoggedOk) {
  auto stub = server_->Stub();
  {
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", "Bearer " + server_->operator_token());
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(300));
    auto reader = stub->Backup(&ctx, v1::BackupRequest());
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    EXPECT_FALSE(reader->Finish().ok());
  }
  // The call's line is written when the server's side of the stream ends (the copy of the library first, longer
  // on a busy machine) and info lines are flushed every second: wait for it, up to 30 s.
  std::string backup_line;
  const auto give_up = Clock::now() + std::chrono::seconds(30);
  while (backup_line.empty() && Clock::now() < give_up) {
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    std::ifstream in(*dir_ / "data" / "server.log");
    std::string line;
    while (std::getline(in, line)) {
      if (line.find("method=Backup") != std::string::npos) backup_line = line;
    }
  }
  ASSERT_FALSE(backup_line.empty()) << "no method=Backup line in server.log within 30 s";
  EXPECT_EQ(backup_line.find("status=OK"), std::string::npos) << backup_line;
}

}  // namespace
}  // namespace skill
