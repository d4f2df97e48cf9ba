// Online backup: the copy is taken while another thread keeps writing, and opens as a valid library holding
// a consistent prefix of what was written.
#include <atomic>
#include <chrono>
#include <fstream>
#include <set>
#include <string>
#include <thread>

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

bool Exists(const std::string& path) { return std::ifstream(path).good(); }

// Demonstration n (1-based, equal to its id in a fresh library) has samples seeded with n.
constexpr int kSamples = 300;

// Verifies, on the engine of the run (a PostgreSQL library's backup is a SQLite library file too), that a backup
// taken in small steps while a writer thread keeps adding demonstrations (a) lets
// the writer commit during the backup, (b) opens as a valid library (schema, integrity_check), and (c) holds
// exactly the demonstrations 1..k for some k, each byte for byte: a consistent prefix, not a torn mix.
TEST(BackupTest, CopiesAConsistentPrefixWhileAnotherThreadWrites) {
  TempDir dir;
  const std::unique_ptr<SkillLibrary> owned = testing::OpenTestLibrary(dir, "live.sqlite3");
  SkillLibrary& library = *owned;
  library.skills().Add(MakeSkill("peg", 1));
  for (int n = 1; n <= 40; ++n) library.demonstrations().Add(MakeInfo("peg"), MakeSamples(kSamples, n));

  std::atomic<int> written{40};
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    for (int n = 41; !stop.load(); ++n) {
      library.demonstrations().Add(MakeInfo("peg"), MakeSamples(kSamples, n));
      written.store(n);
    }
  });

  int steps = 0;
  int written_during_backup = 0;
  BackupOptions options;
  options.pages_per_step = 8;
  options.progress = [&](int remaining, int total) {
    ++steps;
    EXPECT_GE(total, remaining);
    if (steps == 1) {
      // Hold the backup open until the writer has committed twice: it must not be blocked by the backup.
      const int before = written.load();
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
      while (written.load() < before + 2 && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
      written_during_backup = written.load() - before;
    }
  };
  const std::string copy = dir.File("copy.sqlite3");
  library.Backup(copy, options);
  stop.store(true);
  writer.join();

  EXPECT_GE(written_during_backup, 2) << "the writer was blocked while the backup ran";
  // SQLite copies pages_per_step pages per step; PostgreSQL copies pages_per_step rows per step.
  EXPECT_GT(steps, testing::OnPostgres() ? 4 : 10) << "the backup did not run in steps";
  EXPECT_FALSE(Exists(copy + ".partial"));

  SkillLibrary restored(copy);
  EXPECT_EQ(restored.schema_version(), library.schema_version());
  EXPECT_EQ(restored.skills().Get("peg").version(), 1u);
  const auto infos = restored.demonstrations().List("peg");
  ASSERT_GE(infos.size(), 40u);
  EXPECT_LT(static_cast<int>(infos.size()), written.load() + 1);
  for (std::size_t i = 0; i < infos.size(); ++i) {
    ASSERT_EQ(infos[i].id(), i + 1) << "the copy is not a prefix";
  }
  for (const auto& d : restored.demonstrations().GetAll("peg")) {
    ASSERT_EQ(d.samples().SerializeAsString(), MakeSamples(kSamples, d.info().id()).SerializeAsString())
        << "demonstration " << d.info().id();
  }
  // The live library went on: everything the writer acknowledged is there.
  EXPECT_EQ(static_cast<int>(library.demonstrations().List("peg").size()), written.load());
}

// Verifies that a backup never replaces an existing file.
TEST(BackupTest, RefusesAnExistingDestination) {
  TempDir dir;
  const std::unique_ptr<SkillLibrary> library = testing::OpenTestLibrary(dir, "live.sqlite3");
  const std::string copy = dir.File("copy.sqlite3");
  std::ofstream(copy) << "precious";
  ExpectStorageError([&] { library->Backup(copy); }, ErrorCode::kAlreadyExists, "'" + copy + "' already exists");
  std::string content;
  std::ifstream(copy) >> content;
  EXPECT_EQ(content, "precious");
}

}  // namespace
}  // namespace skill::storage
