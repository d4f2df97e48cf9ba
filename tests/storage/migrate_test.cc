// CopyLibrary, the heart of `skill-server migrate` (issue 20): a SQLite library copied into the run's engine (a
// PostgreSQL schema on the .postgres run, another SQLite file otherwise), every record equal, and the copy a
// working library afterwards: new ids continue after the copied ones (PostgreSQL's identity sequences set), pins
// and versions kept, tokens found by their secret. A destination that is not empty is refused.
#include <gtest/gtest.h>

#include "storage/database.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::ExpectStorageError;
using testing::TempDir;

// A SQLite library with a little of every record kind: three demonstrations (one deleted, so that ids have a hole),
// two versions of a skill with version 1 pinned, a task, a calibration, a plan with an execution report, a token.
void Fill(SkillLibrary& library) {
  for (int i = 0; i < 3; ++i) {
    library.demonstrations().Add(testing::MakeInfo("peg"), testing::MakeSamples(40 + i, 10 + i));
  }
  library.demonstrations().Delete({2});
  library.skills().Add(testing::MakeSkill("peg", 1));
  library.skills().Add(testing::MakeSkill("peg", 2));
  library.skills().Pin("peg", 1);
  library.tasks().Add(testing::MakeTask("pegs", 3));
  v1::Calibration calibration;
  calibration.set_name("top");
  calibration.set_image_width(1920);
  calibration.set_image_height(1080);
  library.calibrations().Put(calibration);
  v1::Plan plan;
  plan.mutable_header()->set_plan_id("plan-1");
  plan.mutable_header()->set_task("pegs");
  plan.mutable_header()->set_task_version(1);
  plan.mutable_header()->set_skill("peg");
  plan.mutable_header()->set_skill_version(1);
  library.plans().Add(plan);
  v1::ExecutionReport report;
  report.set_plan_id("plan-1");
  report.set_cell("cell-a");
  library.executions().Add(report);
  v1::TokenInfo token;
  token.set_id("op");
  token.set_role(v1::ROLE_OPERATOR);
  library.tokens().Add("0123456789abcdef0123456789abcdef", token);
}

// Verifies that every record arrives, that the copy then works as a library of its own, and that copying into a
// library that holds something is refused, naming what it holds.
TEST(MigrateTest, CopiesEveryRecordVerifiedAndTheCopyGoesOnFromTheCopiedIds) {
  TempDir dir;
  auto owned = std::make_unique<SqliteDatabase>(dir.File("source.sqlite3"));
  SqliteDatabase* source_db = owned.get();
  SkillLibrary source(std::move(owned));
  Fill(source);

  std::unique_ptr<Database> destination_db =
      testing::OnPostgres() ? OpenPostgres(testing::TestSchemaDsn(dir.File("migrated")))
                            : std::unique_ptr<Database>(std::make_unique<SqliteDatabase>(dir.File("migrated.sqlite3")));
  Database* destination_raw = destination_db.get();
  const CopyReport report = CopyLibrary(*source_db, *destination_raw);
  long demonstrations = -1, skill_versions = -1, tokens = -1;
  for (const auto& [table, rows] : report.tables) {
    if (table == "demonstrations") demonstrations = rows;
    if (table == "skill_versions") skill_versions = rows;
    if (table == "tokens") tokens = rows;
  }
  EXPECT_EQ(demonstrations, 2);
  EXPECT_EQ(skill_versions, 2);
  EXPECT_EQ(tokens, 1);
  EXPECT_EQ(report.rows, 2 + 1 + 2 + 1 + 1 + 1 + 1 + 1 + 1);

  // Copying again into it: refused, it is not empty.
  ExpectStorageError([&] { CopyLibrary(*source_db, *destination_raw); }, ErrorCode::kFailedPrecondition,
                     "is not empty (2 demonstrations");

  SkillLibrary copy(std::move(destination_db));
  EXPECT_EQ(copy.demonstrations().List("peg").size(), 2u);
  EXPECT_TRUE(testing::SameBytes(copy.demonstrations().Get(3), source.demonstrations().Get(3)));
  EXPECT_EQ(copy.skills().Get("peg").version(), 1u) << "the pin was not kept";
  EXPECT_TRUE(testing::SameBytes(copy.skills().Get("peg", 2), source.skills().Get("peg", 2)));
  EXPECT_TRUE(copy.tokens().Find("0123456789abcdef0123456789abcdef").has_value());
  EXPECT_EQ(copy.executions().ListForPlan("plan-1").size(), 1u);
  // The next ids follow the copied ones (on PostgreSQL: the identity sequences were set past them).
  const v1::DemonstrationInfo next = copy.demonstrations().Add(testing::MakeInfo("peg"), testing::MakeSamples(30, 99));
  EXPECT_EQ(next.id(), 4u);
  v1::ExecutionReport second;
  second.set_plan_id("plan-1");
  EXPECT_EQ(copy.executions().Add(second).id(), 2u);
  EXPECT_EQ(copy.skills().Add(testing::MakeSkill("peg", 5)).version(), 3u);
}

// Verifies that an empty library copies as 0 rows (and verifies).
TEST(MigrateTest, AnEmptyLibraryCopiesAsZeroRows) {
  TempDir dir;
  SqliteDatabase source(dir.File("empty.sqlite3"));
  std::unique_ptr<Database> destination =
      testing::OnPostgres() ? OpenPostgres(testing::TestSchemaDsn(dir.File("empty-copy")))
                            : std::unique_ptr<Database>(std::make_unique<SqliteDatabase>(dir.File("copy.sqlite3")));
  EXPECT_EQ(CopyLibrary(source, *destination).rows, 0);
}

}  // namespace
}  // namespace skill::storage
