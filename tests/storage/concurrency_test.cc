// Many threads at once: writers of demonstrations and skill versions beside readers, on a small reader pool.
#include <sqlite3.h>

#include <atomic>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "storage/skill_library.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::ExpectStorageError;
using testing::MakeInfo;
using testing::MakeSamples;
using testing::MakeSkill;
using testing::TempDir;

// Verifies, on the engine of the run, that 4 writer threads and 4 reader threads sharing 2 reader connections lose nothing and never
// see a torn record: every id is unique, every demonstration read back matches what its writer stored,
// versions of one skill written from several threads are exactly 1..N, and no call fails.
TEST(ConcurrencyTest, WritersAndReadersFromSeveralThreads) {
  TempDir dir;
  DatabaseOptions options;
  options.reader_connections = 2;
  const std::unique_ptr<SkillLibrary> owned = testing::OpenTestLibrary(dir, "busy.sqlite3", options);
  SkillLibrary& library = *owned;

  constexpr int kWriters = 4;
  constexpr int kDemosPerWriter = 12;
  constexpr int kSkillsPerWriter = 3;
  std::atomic<bool> writers_done{false};
  std::atomic<int> failures{0};
  std::atomic<int> reads{0};
  std::vector<std::vector<std::uint64_t>> ids(kWriters);

  // Samples are seeded with writer * 1000 + i and the source says so, so a reader can check any record.
  std::vector<std::thread> threads;
  for (int w = 0; w < kWriters; ++w) {
    threads.emplace_back([&, w] {
      try {
        for (int i = 0; i < kDemosPerWriter; ++i) {
          const int seed = w * 1000 + i;
          const auto info = library.demonstrations().Add(MakeInfo("peg", std::to_string(seed)), MakeSamples(100, seed));
          ids[w].push_back(info.id());
          if (i % (kDemosPerWriter / kSkillsPerWriter) == 0) library.skills().Add(MakeSkill("peg", seed));
        }
      } catch (const std::exception& e) {
        ADD_FAILURE() << "writer " << w << ": " << e.what();
        ++failures;
      }
    });
  }
  for (int r = 0; r < 4; ++r) {
    threads.emplace_back([&] {
      try {
        while (!writers_done.load()) {
          for (const auto& info : library.demonstrations().List("peg")) {
            const auto d = library.demonstrations().Get(info.id());
            const int seed = std::stoi(d.info().source());
            if (d.samples().SerializeAsString() != MakeSamples(100, seed).SerializeAsString()) {
              ADD_FAILURE() << "demonstration " << info.id() << " read back wrong";
              ++failures;
            }
            ++reads;
          }
          for (const auto& s : library.skills().List()) library.skills().Get(s.name);
        }
      } catch (const std::exception& e) {
        ADD_FAILURE() << "reader: " << e.what();
        ++failures;
      }
    });
  }
  for (int w = 0; w < kWriters; ++w) threads[w].join();
  writers_done.store(true);
  for (std::size_t t = kWriters; t < threads.size(); ++t) threads[t].join();

  EXPECT_EQ(failures.load(), 0);
  EXPECT_GT(reads.load(), 0);
  std::set<std::uint64_t> unique;
  for (const auto& v : ids) unique.insert(v.begin(), v.end());
  EXPECT_EQ(unique.size(), static_cast<std::size_t>(kWriters * kDemosPerWriter));
  EXPECT_EQ(library.demonstrations().List("peg").size(), unique.size());
  const auto versions = library.skills().Versions("peg");
  ASSERT_EQ(versions.size(), static_cast<std::size_t>(kWriters * kSkillsPerWriter));
  for (std::size_t i = 0; i < versions.size(); ++i) EXPECT_EQ(versions[i].version, i + 1);
}

// Verifies that when another process holds the write lock longer than the busy timeout, a write fails with
// kBusy (retryable) and changes nothing, while reads go on; and that it succeeds once the lock is released.
TEST(ConcurrencyTest, AWriteLockHeldElsewhereIsBusy) {
  if (testing::OnPostgres()) GTEST_SKIP() << "SQLite's file lock; PostgresTest.ARowLockHeldElsewhereIsBusy is its analogue";
  TempDir dir;
  const std::string path = dir.File("locked.sqlite3");
  DatabaseOptions options;
  options.busy_timeout = std::chrono::milliseconds(50);
  SkillLibrary library(path, options);
  library.skills().Add(MakeSkill("peg", 1));

  sqlite3* other = nullptr;  // stands for another program on the same file
  ASSERT_EQ(sqlite3_open(path.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  ExpectStorageError([&] { library.skills().Add(MakeSkill("peg", 2)); }, ErrorCode::kBusy, "database is locked");
  EXPECT_EQ(library.skills().Get("peg").version(), 1u) << "reads are not blocked by a writer";
  ASSERT_EQ(sqlite3_exec(other, "COMMIT", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(other);
  EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 2u);
}

}  // namespace
}  // namespace skill::storage
