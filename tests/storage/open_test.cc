// Opening a library file: migrations from an empty file, refusal of foreign, newer, non-database and corrupt
// files (with messages that say why), and the settings every connection gets.
#include <sqlite3.h>

#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "storage/schema.h"
#include "storage/skill_library.h"
#include "storage/sqlite.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::ExpectStorageError;
using testing::MakeInfo;
using testing::MakeSamples;
using testing::MakeSkill;
using testing::TempDir;

// Runs `sql` on `path` with a plain SQLite connection, as another program would.
void RawExec(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* error = nullptr;
  const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error);
  EXPECT_EQ(rc, SQLITE_OK) << (error != nullptr ? error : "");
  sqlite3_free(error);
  sqlite3_close(db);
}

std::int64_t RawInt(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
  std::int64_t value = -1;
  if (sqlite3_step(stmt) == SQLITE_ROW) value = sqlite3_column_int64(stmt, 0);
  sqlite3_finalize(stmt);
  sqlite3_close(db);
  return value;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

bool Exists(const std::string& path) { return std::ifstream(path).good(); }

// Verifies that a missing file and a zero-byte file both become a library at the current schema version with
// the project's application_id, in WAL mode, and that reopening keeps the data and migrates nothing again.
TEST(OpenTest, MigratesFromAnEmptyFile) {
  TempDir dir;
  const std::string missing = dir.File("new.sqlite3");
  const std::string empty = dir.File("empty.sqlite3");
  std::ofstream(empty).close();
  for (const std::string& path : {missing, empty}) {
    {
      SkillLibrary library(path);
      EXPECT_EQ(library.schema_version(), SchemaVersion());
      library.skills().Add(MakeSkill("peg", 1));
    }
    EXPECT_FALSE(Exists(path + "-wal")) << "the last close checkpoints and removes the WAL";
    // Byte 18 of the header is the read version: 2 = WAL, kept in the file.
    EXPECT_EQ(static_cast<int>(ReadFile(path).at(18)), 2) << "not in WAL mode";
    EXPECT_EQ(RawInt(path, "PRAGMA application_id"), kApplicationId);
    EXPECT_EQ(RawInt(path, "PRAGMA user_version"), SchemaVersion());
    EXPECT_EQ(RawInt(path, "SELECT count(*) FROM sqlite_schema WHERE type = 'table' AND name = 'skill_versions'"), 1);
    SkillLibrary reopened(path);
    EXPECT_EQ(reopened.skills().Get("peg").version(), 1u);
  }
}

// Verifies that each migration step is its own transaction: a failing step leaves the file at the previous
// step's version with none of its own changes, and a later run applies only the steps still missing.
TEST(OpenTest, MigrationStepsAreAtomic) {
  TempDir dir;
  const std::string path = dir.File("steps.sqlite3");
  const std::vector<Migration> good = {{1, "first", "CREATE TABLE a (x INTEGER) STRICT;"},
                                       {2, "second", "CREATE TABLE b (x INTEGER) STRICT;"}};
  std::vector<Migration> failing = good;
  failing.push_back({3, "third, broken", "CREATE TABLE c (x INTEGER) STRICT; INSERT INTO nowhere VALUES (1);"});
  {
    internal::Connection c(path, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    ExpectStorageError([&] { internal::Migrate(c, failing); }, ErrorCode::kInternal,
                       "to schema version 3 (third, broken)");
  }
  EXPECT_EQ(RawInt(path, "PRAGMA user_version"), 2);
  EXPECT_EQ(RawInt(path, "PRAGMA application_id"), kApplicationId);
  EXPECT_EQ(RawInt(path, "SELECT count(*) FROM sqlite_schema WHERE name = 'c'"), 0) << "step 3 was rolled back";
  {
    internal::Connection c(path, SQLITE_OPEN_READWRITE);
    failing.back().sql = "CREATE TABLE c (x INTEGER) STRICT;";
    EXPECT_EQ(internal::Migrate(c, failing), 3);
  }
  EXPECT_EQ(RawInt(path, "SELECT count(*) FROM sqlite_schema WHERE name IN ('a', 'b', 'c')"), 3);
}

// Verifies (issue 19) that a library written by the previous schema (version 2, before deleted names kept their
// last version number) migrates to version 3 with its skills intact, and that from then on a skill deleted and
// learned again goes on from its last version.
TEST(OpenTest, MigratesAVersion2LibraryKeepingItsSkills) {
  TempDir dir;
  const std::string path = dir.File("v2.sqlite3");
  const std::vector<Migration> v2(Migrations().begin(), Migrations().begin() + 2);
  ASSERT_EQ(v2.back().to_version, 2);
  {
    internal::Connection c(path, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    EXPECT_EQ(internal::Migrate(c, v2), 2);
  }
  v1::Skill stored = MakeSkill("peg", 1);
  stored.set_version(2);
  stored.set_created_at("2026-01-01T00:00:00.000Z");
  const std::string blob = stored.SerializeAsString();
  std::string hex;
  for (unsigned char byte : blob) {
    static const char* digits = "0123456789abcdef";
    hex += digits[byte >> 4];
    hex += digits[byte & 15];
  }
  RawExec(path, "INSERT INTO skills (name, last_version) VALUES ('peg', 2); "
                "INSERT INTO skill_versions (name, version, created_at, record) VALUES "
                "('peg', 2, '2026-01-01T00:00:00.000Z', x'" + hex + "');");
  EXPECT_EQ(RawInt(path, "SELECT count(*) FROM sqlite_schema WHERE name = 'deleted_skills'"), 0);
  {
    SkillLibrary library(path);
    EXPECT_EQ(library.schema_version(), 3);
    EXPECT_EQ(library.skills().Get("peg").SerializeAsString(), blob) << "the v2 record survives the migration";
    library.skills().Delete("peg");
    EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 3u);
  }
  EXPECT_EQ(RawInt(path, "PRAGMA user_version"), 3);
  EXPECT_EQ(RawInt(path, "SELECT last_version FROM deleted_skills WHERE name = 'peg'"), 2);
}

// Verifies that a database of another application is refused, naming its application_id, and is not changed
// by the attempt; so is a plain SQLite file without an application_id that already holds tables.
TEST(OpenTest, RefusesAFileOfAnotherApplication) {
  TempDir dir;
  const std::string foreign = dir.File("foreign.sqlite3");
  RawExec(foreign, "PRAGMA application_id = 305419896; CREATE TABLE t (x); INSERT INTO t VALUES (1);");
  const std::string before = ReadFile(foreign);
  ExpectStorageError([&] { SkillLibrary library(foreign); }, ErrorCode::kFailedPrecondition,
                     "belongs to another application (application_id 0x12345678");
  EXPECT_EQ(ReadFile(foreign), before) << "the refusal wrote to the file";
  EXPECT_FALSE(Exists(foreign + "-wal"));

  const std::string plain = dir.File("plain.sqlite3");
  RawExec(plain, "CREATE TABLE t (x);");
  ExpectStorageError([&] { SkillLibrary library(plain); }, ErrorCode::kFailedPrecondition,
                     "application_id 0x00000000, user_version 0, 1 schema objects; a skill library has "
                     "application_id 0x534b4c42");
}

// Verifies that a library written by a newer schema is refused with both version numbers, untouched.
TEST(OpenTest, RefusesANewerSchema) {
  TempDir dir;
  const std::string path = dir.File("newer.sqlite3");
  const int newer = SchemaVersion() + 1;
  RawExec(path, "PRAGMA application_id = " + std::to_string(kApplicationId) + "; PRAGMA user_version = " +
                    std::to_string(newer) + "; CREATE TABLE future (x);");
  const std::string before = ReadFile(path);
  ExpectStorageError([&] { SkillLibrary library(path); }, ErrorCode::kFailedPrecondition,
                     "has schema version " + std::to_string(newer) + ", newer than this build's schema version " +
                         std::to_string(SchemaVersion()));
  EXPECT_EQ(ReadFile(path), before);
}

// Verifies that a file that is not an SQLite database at all is refused as corrupt.
TEST(OpenTest, RefusesAFileThatIsNotADatabase) {
  TempDir dir;
  const std::string path = dir.File("noise.sqlite3");
  std::ofstream(path, std::ios::binary) << std::string(8192, 'Z');
  ExpectStorageError([&] { SkillLibrary library(path); }, ErrorCode::kCorrupt, "is not a skill library");
}

// Verifies that a library whose pages were overwritten in the middle fails PRAGMA integrity_check on open,
// and that the error carries the check's own messages.
TEST(OpenTest, RefusesACorruptFile) {
  TempDir dir;
  const std::string path = dir.File("corrupt.sqlite3");
  {
    SkillLibrary library(path);
    for (int i = 0; i < 40; ++i) library.demonstrations().Add(MakeInfo(i % 2 ? "a" : "b"), MakeSamples(300, i));
  }
  ASSERT_FALSE(Exists(path + "-wal")) << "a closed library keeps everything in the main file";
  std::string bytes = ReadFile(path);
  constexpr std::size_t kPage = 4096;
  const std::size_t pages = bytes.size() / kPage;
  ASSERT_GT(pages, 40u);
  std::mt19937_64 rng(2024);
  for (std::size_t page = pages / 2; page < pages / 2 + 4; ++page) {
    for (std::size_t i = 0; i < kPage; ++i) bytes[page * kPage + i] = static_cast<char>(rng());
  }
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
  try {
    SkillLibrary library(path);
    ADD_FAILURE() << "a corrupt library opened";
  } catch (const StorageError& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCorrupt) << e.what();
    const std::string message = e.what();
    EXPECT_NE(message.find("failed PRAGMA integrity_check"), std::string::npos) << message;
    EXPECT_NE(message.find("On tree page"), std::string::npos) << "the check's own message is missing: " << message;
  }
}

// Verifies that a library in a directory that does not exist is an I/O error naming the path.
TEST(OpenTest, MissingDirectoryIsAnIoError) {
  TempDir dir;
  const std::string path = dir.File("no/such/dir/lib.sqlite3");
  ExpectStorageError([&] { SkillLibrary library(path); }, ErrorCode::kIo, path);
}

}  // namespace
}  // namespace skill::storage
