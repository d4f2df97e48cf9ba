// Crash safety: a child process appends demonstrations and acknowledges each through a pipe; it is killed
// with SIGKILL at random moments, and every acknowledged demonstration must survive byte for byte.
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "storage/skill_library.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::MakeInfo;
using testing::MakeSamples;
using testing::TempDir;

// What the child writes to the pipe after Add() returned: fixed size, far below PIPE_BUF, so atomic.
struct Ack {
  std::uint64_t id;
  std::uint32_t round;
  std::uint32_t sequence;
};

std::uint64_t SeedOf(std::uint32_t round, std::uint32_t sequence) { return 1'000'000ull * round + sequence; }

std::string SourceOf(std::uint32_t round, std::uint32_t sequence) {
  return "round " + std::to_string(round) + " seq " + std::to_string(sequence);
}

[[noreturn]] void RunChild(const TempDir& dir, std::uint32_t round, int ack_fd) {
  try {
    const std::unique_ptr<SkillLibrary> owned = testing::OpenTestLibrary(dir, "crash.sqlite3");
    SkillLibrary& library = *owned;
    for (std::uint32_t sequence = 0;; ++sequence) {
      const auto info = library.demonstrations().Add(MakeInfo("crash", SourceOf(round, sequence)),
                                                     MakeSamples(300, SeedOf(round, sequence)));
      const Ack ack{info.id(), round, sequence};
      if (::write(ack_fd, &ack, sizeof ack) != static_cast<ssize_t>(sizeof ack)) ::_exit(4);
    }
  } catch (...) {
    ::_exit(3);
  }
}

std::uint64_t EnvOr(const char* name, std::uint64_t fallback) {
  const char* value = std::getenv(name);
  return value != nullptr ? std::strtoull(value, nullptr, 10) : fallback;
}

std::string RawIntegrityCheck(const std::string& path) {
  sqlite3* db = nullptr;
  std::string result = "cannot open";
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE, nullptr) == SQLITE_OK) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &stmt, nullptr) == SQLITE_OK &&
        sqlite3_step(stmt) == SQLITE_ROW) {
      result = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
    }
    sqlite3_finalize(stmt);
  }
  sqlite3_close(db);
  return result;
}

// Verifies, over several seeded rounds, that when the writing process is SIGKILLed at a random moment (after
// a random number of acknowledged writes plus a random delay, so the kill lands inside a transaction as
// often as between two), reopening the library finds every acknowledged demonstration with its exact bytes,
// at most one unacknowledged (committed, killed before it could say so) per round, and (SQLite) an
// integrity_check of "ok". On PostgreSQL the kill leaves the server a dead connection mid-transaction.
TEST(CrashTest, AcknowledgedDemonstrationsSurviveSigkill) {
  TempDir dir;
  const std::string path = dir.File("crash.sqlite3");
  // A soak: SKILL_PROPERTY_COUNT=200 SKILL_PROPERTY_SEED=7 storage_tests --gtest_filter='CrashTest.*'
  const std::uint64_t seed = EnvOr("SKILL_PROPERTY_SEED", 20240501);
  const std::uint32_t kRounds = static_cast<std::uint32_t>(EnvOr("SKILL_PROPERTY_COUNT", 8));
  SCOPED_TRACE("seed " + std::to_string(seed) + ", " + std::to_string(kRounds) + " rounds");
  std::mt19937_64 rng(seed);
  std::vector<Ack> acknowledged;
  for (std::uint32_t round = 0; round < kRounds; ++round) {
    int fds[2];
    ASSERT_EQ(::pipe(fds), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(fds[0]);
      RunChild(dir, round, fds[1]);
    }
    ::close(fds[1]);
    const int acks_before_kill = std::uniform_int_distribution<int>(1, 25)(rng);
    const int delay_us = std::uniform_int_distribution<int>(0, 3000)(rng);
    int received = 0;
    Ack ack{};
    while (received < acks_before_kill && ::read(fds[0], &ack, sizeof ack) == static_cast<ssize_t>(sizeof ack)) {
      acknowledged.push_back(ack);
      ++received;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us));
    ASSERT_EQ(::kill(child, SIGKILL), 0);
    // Acknowledgements already in the pipe count too: they were sent after a commit.
    while (::read(fds[0], &ack, sizeof ack) == static_cast<ssize_t>(sizeof ack)) acknowledged.push_back(ack);
    ::close(fds[0]);
    int status = 0;
    ASSERT_EQ(::waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
        << "the child ended on its own (status " << status << ") before it was killed";
    ASSERT_GE(received, acks_before_kill) << "round " << round << ": the child stopped acknowledging";
  }

  if (!testing::OnPostgres()) {
    ASSERT_EQ(RawIntegrityCheck(path), "ok");
  }
  const std::unique_ptr<SkillLibrary> owned = testing::OpenTestLibrary(dir, "crash.sqlite3");
  SkillLibrary& library = *owned;
  std::map<std::uint64_t, Ack> by_id;
  for (const Ack& a : acknowledged) {
    ASSERT_TRUE(by_id.emplace(a.id, a).second) << "id " << a.id << " acknowledged twice";
  }
  for (const auto& [id, a] : by_id) {
    const v1::Demonstration d = library.demonstrations().Get(id);
    ASSERT_EQ(d.info().source(), SourceOf(a.round, a.sequence)) << "id " << id;
    ASSERT_EQ(d.samples().SerializeAsString(), MakeSamples(300, SeedOf(a.round, a.sequence)).SerializeAsString())
        << "id " << id;
  }
  const std::size_t stored = library.demonstrations().List("crash").size();
  EXPECT_GE(stored, by_id.size());
  EXPECT_LE(stored, by_id.size() + kRounds);
  RecordProperty("acknowledged", static_cast<int>(by_id.size()));
  RecordProperty("committed_unacknowledged", static_cast<int>(stored - by_id.size()));
}

}  // namespace
}  // namespace skill::storage
