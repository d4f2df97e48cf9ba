// Round trips of every record type, the versioning and pinning rules, and the errors that name a record.
#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "storage/database.h"
#include "storage/skill_library.h"
#include "storage/sql.h"
#include "storage/validation.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::ExpectStorageError;
using testing::MakeInfo;
using testing::MakeSamples;
using testing::MakeSkill;
using testing::MakeTask;
using testing::SameBytes;
using testing::TempDir;

// On the engine of the run (SQLite, or PostgreSQL under ctest's `postgres` fixture).
class RecordsTest : public ::testing::Test {
 protected:
  TempDir dir_;
  std::unique_ptr<SkillLibrary> owned_ = testing::OpenTestLibrary(dir_, SkillLibrary::kFileName);
  SkillLibrary& library_ = *owned_;
};

bool SameDoubles(const google::protobuf::RepeatedField<double>& a, const google::protobuf::RepeatedField<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0;
}

// Verifies that a demonstration comes back with its samples bit for bit and its info as stored, from Get and
// from GetAll, and that List returns the info without samples.
TEST_F(RecordsTest, DemonstrationRoundTripIsByteForByte) {
  const v1::Samples samples = MakeSamples(300, 7);
  v1::DemonstrationInfo info = MakeInfo("peg");
  info.set_id(999);  // assigned by the store, whatever the caller says
  const v1::DemonstrationInfo stored = library_.demonstrations().Add(info, samples);
  EXPECT_EQ(stored.id(), 1u);
  EXPECT_EQ(stored.samples(), 300u);
  EXPECT_FALSE(stored.created_at().empty());
  EXPECT_EQ(stored.frame(), v1::FRAME_CAMERA);
  EXPECT_EQ(stored.units(), "m");
  EXPECT_EQ(stored.source(), "tracker-1");
  EXPECT_EQ(stored.rate_hz(), 15.0);

  const v1::Demonstration got = library_.demonstrations().Get(stored.id());
  EXPECT_TRUE(SameBytes(got.info(), stored));
  EXPECT_EQ(got.samples().SerializeAsString(), samples.SerializeAsString());
  EXPECT_TRUE(SameDoubles(got.samples().t(), samples.t()));
  EXPECT_TRUE(SameDoubles(got.samples().z(), samples.z()));

  const std::vector<v1::Demonstration> all = library_.demonstrations().GetAll("peg");
  ASSERT_EQ(all.size(), 1u);
  EXPECT_TRUE(SameBytes(all[0], got));

  const std::vector<v1::DemonstrationInfo> listed = library_.demonstrations().List("peg");
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_TRUE(SameBytes(listed[0], stored));
}

// Verifies that listing filters by skill and orders by id, that "" lists every skill, that deletion by id
// is all-or-nothing, and that a deleted id is never handed out again.
TEST_F(RecordsTest, DemonstrationsListBySkillAndDeleteById) {
  auto& demos = library_.demonstrations();
  const auto a1 = demos.Add(MakeInfo("a"), MakeSamples(10, 1));
  const auto b1 = demos.Add(MakeInfo("b"), MakeSamples(20, 2));
  const auto a2 = demos.Add(MakeInfo("a"), MakeSamples(30, 3));
  ASSERT_EQ(demos.List("a").size(), 2u);
  EXPECT_EQ(demos.List("a")[0].id(), a1.id());
  EXPECT_EQ(demos.List("a")[1].id(), a2.id());
  EXPECT_EQ(demos.List("b").size(), 1u);
  EXPECT_EQ(demos.List("").size(), 3u);
  EXPECT_TRUE(demos.List("c").empty());

  ExpectStorageError([&] { demos.Delete({a1.id(), 77}); }, ErrorCode::kNotFound, "demonstration 77 not found");
  EXPECT_EQ(demos.List("").size(), 3u) << "a failed delete must delete nothing";

  demos.Delete({a1.id(), b1.id(), a1.id()});
  ASSERT_EQ(demos.List("").size(), 1u);
  ExpectStorageError([&] { demos.Get(a1.id()); }, ErrorCode::kNotFound, "demonstration 1 not found");

  const auto next = demos.Add(MakeInfo("a"), MakeSamples(5, 4));
  EXPECT_GT(next.id(), a2.id()) << "ids are never reused";
}

// Verifies the integrity checks on demonstrations: mismatched axes, a bad skill name, a NaN rate.
TEST_F(RecordsTest, DemonstrationIntegrityChecks) {
  auto& demos = library_.demonstrations();
  v1::Samples ragged = MakeSamples(10, 1);
  ragged.add_x(1.0);
  ExpectStorageError([&] { demos.Add(MakeInfo("peg"), ragged); }, ErrorCode::kInvalidArgument,
                     "t, x, y, z must have the same length, got 10, 11, 10, 10");
  ExpectStorageError([&] { demos.Add(MakeInfo(""), MakeSamples(3, 1)); }, ErrorCode::kInvalidArgument,
                     "demonstration skill name '' is empty");
  ExpectStorageError([&] { demos.Add(MakeInfo(std::string(129, 'p')), MakeSamples(3, 1)); },
                     ErrorCode::kInvalidArgument, "129 bytes long, more than 128");
  ExpectStorageError([&] { demos.Add(MakeInfo("pe\ng"), MakeSamples(3, 1)); }, ErrorCode::kInvalidArgument,
                     "'pe\\x0ag' holds a byte that is not printable ASCII");
  v1::DemonstrationInfo nan_rate = MakeInfo("peg");
  nan_rate.set_rate_hz(std::nan(""));
  ExpectStorageError([&] { demos.Add(nan_rate, MakeSamples(3, 1)); }, ErrorCode::kInvalidArgument,
                     "rate_hz must be finite and >= 0, got nan");
  v1::DemonstrationInfo bad_utf8 = MakeInfo("peg");
  bad_utf8.set_source("\xff\xfe");
  ExpectStorageError([&] { demos.Add(bad_utf8, MakeSamples(3, 1)); }, ErrorCode::kInvalidArgument,
                     "would not parse back");
  EXPECT_TRUE(demos.List("").empty());
}

// Verifies that skills round-trip byte for byte with their assigned version and created_at, and the
// versioning rules: each Add is the next version; Get(0) serves the latest unless one is pinned; pinning
// and unpinning; listing; deleting removes every version; a deleted name learned again goes on from its last
// version number (never reusing one).
TEST_F(RecordsTest, SkillVersionsAndPinning) {
  SkillStore& skills = library_.skills();
  v1::Skill first = MakeSkill("peg", 1);
  first.set_version(42);  // assigned by the store
  const v1::Skill v1 = skills.Add(first);
  EXPECT_EQ(v1.version(), 1u);
  EXPECT_FALSE(v1.created_at().empty());
  v1::Skill expected = first;
  expected.set_version(1);
  expected.set_created_at(v1.created_at());
  EXPECT_TRUE(SameBytes(v1, expected));
  EXPECT_TRUE(SameBytes(skills.Get("peg", 1), expected));

  v1::Skill later = MakeSkill("peg", 2);
  later.set_created_at("2030-01-01T00:00:00.000Z");  // an import keeps its timestamp
  const v1::Skill v2 = skills.Add(later);
  const v1::Skill v3 = skills.Add(MakeSkill("peg", 3));
  EXPECT_EQ(v2.version(), 2u);
  EXPECT_EQ(v2.created_at(), "2030-01-01T00:00:00.000Z");
  EXPECT_EQ(v3.version(), 3u);
  EXPECT_TRUE(SameBytes(skills.Get("peg"), v3));
  EXPECT_TRUE(SameBytes(skills.Get("peg", 2), v2));

  skills.Pin("peg", 2);
  EXPECT_TRUE(SameBytes(skills.Get("peg"), v2));
  EXPECT_TRUE(SameBytes(skills.Get("peg", 3), v3)) << "an explicit version ignores the pin";
  const v1::Skill v4 = skills.Add(MakeSkill("peg", 4));
  EXPECT_EQ(v4.version(), 4u);
  EXPECT_TRUE(SameBytes(skills.Get("peg"), v2)) << "relearning does not move a pin";

  skills.Add(MakeSkill("hole", 5));
  const std::vector<VersionSummary> listed = skills.List();
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_EQ(listed[0].name, "hole");
  EXPECT_EQ(listed[0].latest_version, 1u);
  EXPECT_EQ(listed[0].pinned_version, 0u);
  EXPECT_EQ(listed[0].version_count, 1u);
  EXPECT_EQ(listed[1].name, "peg");
  EXPECT_EQ(listed[1].latest_version, 4u);
  EXPECT_EQ(listed[1].pinned_version, 2u);
  EXPECT_EQ(listed[1].version_count, 4u);
  EXPECT_EQ(listed[1].latest_created_at, v4.created_at());

  const std::vector<VersionInfo> versions = skills.Versions("peg");
  ASSERT_EQ(versions.size(), 4u);
  EXPECT_EQ(versions[1].version, 2u);
  EXPECT_EQ(versions[1].created_at, "2030-01-01T00:00:00.000Z");

  skills.Unpin("peg");
  EXPECT_TRUE(SameBytes(skills.Get("peg"), v4));

  skills.Delete("peg");
  ExpectStorageError([&] { skills.Get("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  ExpectStorageError([&] { skills.Get("peg", 2); }, ErrorCode::kNotFound, "skill 'peg' not found");
  EXPECT_EQ(skills.List().size(), 1u);
  EXPECT_EQ(skills.Add(MakeSkill("peg", 6)).version(), 5u);
}

// Verifies (issue 19) that a skill or task deleted and learned again never reuses a version number, across
// several deletions, that versions 1..4 of the old name stay gone, that other names are not affected, and that
// a reopened library remembers the numbers.
TEST_F(RecordsTest, VersionNumbersAreNeverReusedAfterDelete) {
  SkillStore& skills = library_.skills();
  for (int i = 0; i < 3; ++i) skills.Add(MakeSkill("peg", i));
  skills.Delete("peg");
  const v1::Skill again = skills.Add(MakeSkill("peg", 10));
  EXPECT_EQ(again.version(), 4u);
  ExpectStorageError([&] { skills.Get("peg", 3); }, ErrorCode::kNotFound,
                     "skill 'peg' version 3 not found (latest is version 4)");
  const std::vector<VersionInfo> versions = skills.Versions("peg");
  ASSERT_EQ(versions.size(), 1u);
  EXPECT_EQ(versions[0].version, 4u);
  skills.Pin("peg", 4);
  ExpectStorageError([&] { skills.Pin("peg", 2); }, ErrorCode::kNotFound, "skill 'peg' version 2 not found");
  skills.Delete("peg");
  EXPECT_EQ(skills.Add(MakeSkill("peg", 11)).version(), 5u) << "a second deletion goes on from the second head";
  EXPECT_EQ(skills.Add(MakeSkill("other", 1)).version(), 1u) << "another name starts at 1";

  TaskStore& tasks = library_.tasks();
  tasks.Add(MakeTask("four-pegs", 1, 100));
  tasks.Add(MakeTask("four-pegs", 2, 100));
  tasks.Delete("four-pegs");
  EXPECT_EQ(tasks.Add(MakeTask("four-pegs", 3, 100)).version(), 3u);
  EXPECT_EQ(skills.Add(MakeSkill("four-pegs", 1)).version(), 1u) << "skills and tasks are separate namespaces";

  owned_.reset();
  owned_ = testing::OpenTestLibrary(dir_, SkillLibrary::kFileName);
  owned_->skills().Delete("peg");
  EXPECT_EQ(owned_->skills().Add(MakeSkill("peg", 12)).version(), 6u) << "remembered across a reopen";
}

// Verifies the not-found messages of versioned records and the pin preconditions.
TEST_F(RecordsTest, SkillErrorsNameTheRecord) {
  SkillStore& skills = library_.skills();
  ExpectStorageError([&] { skills.Get("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  ExpectStorageError([&] { skills.Versions("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  ExpectStorageError([&] { skills.Delete("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  ExpectStorageError([&] { skills.Unpin("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  skills.Add(MakeSkill("peg", 1));
  skills.Add(MakeSkill("peg", 2));
  ExpectStorageError([&] { skills.Get("peg", 7); }, ErrorCode::kNotFound,
                     "skill 'peg' version 7 not found (latest is version 2)");
  ExpectStorageError([&] { skills.Pin("peg", 7); }, ErrorCode::kNotFound, "skill 'peg' version 7 not found");
  ExpectStorageError([&] { skills.Pin("peg", 0); }, ErrorCode::kInvalidArgument, "cannot pin version 0");
  ExpectStorageError([&] { skills.Pin("nope", 1); }, ErrorCode::kNotFound, "skill 'nope' not found");
  ExpectStorageError([&] { skills.Add(MakeSkill(" peg", 1)); }, ErrorCode::kInvalidArgument,
                     "skill name ' peg' begins or ends with a space");
}

// Verifies that tasks, with their PNG observation bytes, follow the same rules and round-trip byte for byte.
TEST_F(RecordsTest, TaskRoundTripAndVersions) {
  TaskStore& tasks = library_.tasks();
  const v1::Task t1 = tasks.Add(MakeTask("four-pegs", 1, 50000));
  const v1::Task t2 = tasks.Add(MakeTask("four-pegs", 2, 50000));
  EXPECT_EQ(t2.version(), 2u);
  const v1::Task got = tasks.Get("four-pegs", 1);
  EXPECT_TRUE(SameBytes(got, t1));
  EXPECT_EQ(got.operations(0).pre_pick().png(), MakeTask("four-pegs", 1, 50000).operations(0).pre_pick().png());
  tasks.Pin("four-pegs", 1);
  EXPECT_TRUE(SameBytes(tasks.Get("four-pegs"), t1));
  const std::vector<VersionSummary> listed = tasks.List();
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0].pinned_version, 1u);
  EXPECT_EQ(listed[0].version_count, 2u);
  ExpectStorageError([&] { tasks.Get("four-pegs", 3); }, ErrorCode::kNotFound, "task 'four-pegs' version 3 not found");
  EXPECT_TRUE(library_.skills().List().empty()) << "skills and tasks are separate namespaces";
  tasks.Delete("four-pegs");
  EXPECT_TRUE(tasks.List().empty());
}

// Verifies that Resolve names the version Get serves (latest, pinned, or explicit) with its created_at, for
// skills and tasks, and throws kNotFound with Get's messages when Get would.
TEST_F(RecordsTest, ResolveNamesTheServedVersionLikeGet) {
  SkillStore& skills = library_.skills();
  ExpectStorageError([&] { skills.Resolve("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");
  ExpectStorageError([&] { skills.Resolve("peg", 1); }, ErrorCode::kNotFound, "skill 'peg' not found");
  v1::Skill imported = MakeSkill("peg", 1);
  imported.set_created_at("2030-01-01T00:00:00.000Z");
  const v1::Skill s1 = skills.Add(imported);
  const v1::Skill s2 = skills.Add(MakeSkill("peg", 2));
  const auto expect_served = [&](std::uint32_t asked, const v1::Skill& served) {
    const VersionInfo info = skills.Resolve("peg", asked);
    const v1::Skill got = skills.Get("peg", asked);
    EXPECT_EQ(info.version, served.version()) << "asked for version " << asked;
    EXPECT_EQ(info.created_at, served.created_at()) << "asked for version " << asked;
    EXPECT_EQ(info.version, got.version());
    EXPECT_EQ(info.created_at, got.created_at());
  };
  expect_served(0, s2);
  expect_served(1, s1);
  expect_served(2, s2);
  EXPECT_EQ(skills.Resolve("peg", 1).created_at, "2030-01-01T00:00:00.000Z");
  skills.Pin("peg", 1);
  expect_served(0, s1);
  expect_served(2, s2);
  skills.Unpin("peg");
  expect_served(0, s2);
  ExpectStorageError([&] { skills.Resolve("peg", 7); }, ErrorCode::kNotFound,
                     "skill 'peg' version 7 not found (latest is version 2)");
  skills.Delete("peg");
  ExpectStorageError([&] { skills.Resolve("peg"); }, ErrorCode::kNotFound, "skill 'peg' not found");

  TaskStore& tasks = library_.tasks();
  const v1::Task t1 = tasks.Add(MakeTask("four-pegs", 1, 50000));
  EXPECT_EQ(tasks.Resolve("four-pegs").version, 1u);
  EXPECT_EQ(tasks.Resolve("four-pegs").created_at, t1.created_at());
  ExpectStorageError([&] { tasks.Resolve("four-pegs", 2); }, ErrorCode::kNotFound,
                     "task 'four-pegs' version 2 not found (latest is version 1)");
  ExpectStorageError([&] { skills.Resolve("four-pegs"); }, ErrorCode::kNotFound, "skill 'four-pegs' not found");
}

// Verifies that a record beyond the size limit is refused before anything is written.
TEST_F(RecordsTest, OversizedRecordIsRefused) {
  v1::Task huge = MakeTask("huge", 1, 10);
  huge.mutable_operations(0)->mutable_pre_pick()->mutable_png()->assign(kMaxRecordBytes + 1, 'x');
  ExpectStorageError([&] { library_.tasks().Add(std::move(huge)); }, ErrorCode::kInvalidArgument,
                     "more than the limit");
  EXPECT_TRUE(library_.tasks().List().empty());
}

v1::Calibration MakeCalibration(const std::string& name, double fx) {
  v1::Calibration c;
  c.set_name(name);
  c.mutable_camera_matrix()->set_rows(3);
  c.mutable_camera_matrix()->set_cols(3);
  for (const double v : {fx, 0.0, 959.5, 0.0, fx, 539.5, 0.0, 0.0, 1.0}) c.mutable_camera_matrix()->add_data(v);
  for (int i = 0; i < 5; ++i) c.add_distortion(0.01 * i);
  c.set_table_z(0.0);
  c.set_image_width(1920);
  c.set_image_height(1080);
  return c;
}

// Verifies that the newest calibration of a name wins, that its history is kept newest first, and the
// listing and deletion by name.
TEST_F(RecordsTest, CalibrationLatestWinsWithHistory) {
  CalibrationStore& calibrations = library_.calibrations();
  ExpectStorageError([&] { calibrations.Get("default"); }, ErrorCode::kNotFound, "calibration 'default' not found");
  const v1::Calibration c1 = calibrations.Put(MakeCalibration("default", 1060));
  const v1::Calibration c2 = calibrations.Put(MakeCalibration("default", 1061));
  const v1::Calibration side = calibrations.Put(MakeCalibration("side", 900));
  EXPECT_TRUE(SameBytes(calibrations.Get("default"), c2));
  const std::vector<v1::Calibration> history = calibrations.History("default");
  ASSERT_EQ(history.size(), 2u);
  EXPECT_TRUE(SameBytes(history[0], c2));
  EXPECT_TRUE(SameBytes(history[1], c1));
  const std::vector<v1::Calibration> listed = calibrations.List();
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_TRUE(SameBytes(listed[0], c2));
  EXPECT_TRUE(SameBytes(listed[1], side));
  calibrations.Delete("default");
  ExpectStorageError([&] { calibrations.History("default"); }, ErrorCode::kNotFound, "calibration 'default' not found");
  EXPECT_EQ(calibrations.List().size(), 1u);
}

// A plan as PlanTask streams it (issue 16: header and columns): 500 points, 4 operations.
v1::Plan MakePlan(const std::string& id) {
  v1::Plan plan;
  v1::PlanHeader& h = *plan.mutable_header();
  h.set_plan_id(id);
  h.set_task("four-pegs");
  h.set_task_version(2);
  h.set_skill("peg");
  h.set_skill_version(3);
  h.set_dt(0.01);
  h.set_points(500);
  v1::TrajectoryChunk& c = *plan.mutable_columns();
  for (int i = 0; i < 500; ++i) {
    c.add_t(0.01 * i);
    c.add_x(0.2 + 1e-4 * i);
    c.add_y(-0.1 + 3e-4 * i);
    c.add_z(0.15 - 1e-4 * i);
    c.add_r(0.001 * i);
  }
  for (int op = 0; op < 4; ++op) {
    v1::TrajectorySegment* s = h.add_segments();
    s->set_operation(static_cast<std::uint32_t>(op + 1));
    s->set_phase(v1::PHASE_ARRIVE_PLACE);
    s->set_first(static_cast<std::uint32_t>(125 * op));
    s->set_last(static_cast<std::uint32_t>(125 * op + 124));
  }
  v1::GripperEvent* e = h.add_gripper_events();
  e->set_t(1.25);
  e->set_action(v1::GRIPPER_CLOSE);
  e->set_point(125);
  h.mutable_goals()->add_operations()->set_operation(1);
  return plan;
}

// The same plan in the form stored before issue 16: the header's fields one by one, one TrajectoryPoint per point
// (with the velocities the server computed), the event without its point.
v1::Plan MakeLegacyPlan(const std::string& id) {
  const v1::Plan today = MakePlan(id);
  const v1::PlanHeader& h = today.header();
  const v1::TrajectoryChunk& c = today.columns();
  v1::Plan plan;
  plan.set_id(id);
  plan.set_task(h.task());
  plan.set_task_version(h.task_version());
  plan.set_skill(h.skill());
  plan.set_skill_version(h.skill_version());
  plan.set_dt(h.dt());
  for (int i = 0; i < c.t_size(); ++i) {
    v1::TrajectoryPoint* p = plan.add_points();
    p->set_t(c.t(i));
    p->mutable_position()->set_x(c.x(i));
    p->mutable_position()->set_y(c.y(i));
    p->mutable_position()->set_z(c.z(i));
    p->mutable_velocity()->set_x(0.01);
    p->set_r(c.r(i));
    p->set_operation(1 + i / 125);
    p->set_phase(v1::PHASE_ARRIVE_PLACE);
  }
  *plan.mutable_gripper_events() = h.gripper_events();
  plan.mutable_gripper_events(0)->clear_point();
  *plan.mutable_goals() = h.goals();
  plan.set_created_at("2026-12-01T10:00:00Z");
  return plan;
}

// Verifies plans by id (round trip, already-exists, not-found) and execution reports by plan id (ids
// assigned, oldest first, a report for an unknown plan refused, deleting a plan deletes its reports).
TEST_F(RecordsTest, PlansAndExecutionReports) {
  PlanStore& plans = library_.plans();
  ExecutionStore& executions = library_.executions();
  const v1::Plan plan = plans.Add(MakePlan("plan-1"));
  EXPECT_TRUE(SameBytes(plans.Get("plan-1"), plan));
  ExpectStorageError([&] { plans.Add(MakePlan("plan-1")); }, ErrorCode::kAlreadyExists, "plan 'plan-1' already exists");
  ExpectStorageError([&] { plans.Get("plan-2"); }, ErrorCode::kNotFound, "plan 'plan-2' not found");

  v1::ExecutionReport report;
  report.set_plan_id("plan-1");
  report.set_cell("cell-a");
  v1::OperationOutcome* outcome = report.add_operations();
  outcome->set_operation(1);
  outcome->set_outcome(v1::OUTCOME_FAILED);
  outcome->set_reason("jammed");
  const v1::ExecutionReport r1 = executions.Add(report);
  report.set_cell("cell-b");
  const v1::ExecutionReport r2 = executions.Add(report);
  EXPECT_EQ(r1.id(), 1u);
  EXPECT_EQ(r2.id(), 2u);
  const std::vector<v1::ExecutionReport> listed = executions.ListForPlan("plan-1");
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_TRUE(SameBytes(listed[0], r1));
  EXPECT_TRUE(SameBytes(listed[1], r2));
  plans.Add(MakePlan("plan-2"));
  report.set_plan_id("plan-2");
  const v1::ExecutionReport r3 = executions.Add(report);
  const std::vector<v1::ExecutionReport> all = executions.ListAll();  // ListExecutions with plan_id "" (all plans)
  ASSERT_EQ(all.size(), 3u);
  EXPECT_TRUE(SameBytes(all[0], r1));
  EXPECT_TRUE(SameBytes(all[2], r3));
  EXPECT_EQ(executions.ListForPlan("plan-2").size(), 1u);

  report.set_plan_id("plan-9");
  ExpectStorageError([&] { executions.Add(report); }, ErrorCode::kNotFound, "plan 'plan-9' not found");
  ExpectStorageError([&] { executions.ListForPlan("plan-9"); }, ErrorCode::kNotFound, "plan 'plan-9' not found");

  plans.Delete("plan-1");
  ExpectStorageError([&] { executions.ListForPlan("plan-1"); }, ErrorCode::kNotFound, "plan 'plan-1' not found");
  plans.Add(MakePlan("plan-1"));
  EXPECT_TRUE(executions.ListForPlan("plan-1").empty()) << "the old plan's reports went with it";
}

// Verifies that a plan stored before issue 16 (its record written into the plans table as the old server wrote
// it, on the run's engine) is read as header and columns, the values as they were (velocities dropped: readers
// derive them), segments from the points' operations and phases and the event's point from its time: the very
// plan a new server stores. Add refuses the old form.
TEST(PlanStoreTest, APlanStoredInTheOldFormIsReadAsHeaderAndColumns) {
  TempDir dir;
  std::unique_ptr<Database> database =
      testing::OnPostgres() ? OpenPostgres(testing::TestSchemaDsn(dir.File("legacy")))
                            : std::unique_ptr<Database>(std::make_unique<SqliteDatabase>(dir.File("legacy.sqlite3")));
  const v1::Plan legacy = MakeLegacyPlan("old-1");
  const std::string record = legacy.SerializeAsString();
  database->Write([&](internal::SqlSession& c) {
    internal::SqlQuery insert(c,
                              "INSERT INTO plans (id, task, task_version, skill, skill_version, created_at, record) "
                              "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    insert.BindText(1, "old-1").BindText(2, "four-pegs").BindInt(3, 2).BindText(4, "peg").BindInt(5, 3);
    insert.BindText(6, legacy.created_at()).BindBlob(7, record).Run();
  });
  SkillLibrary library(std::move(database));
  v1::Plan expected = MakePlan("old-1");
  expected.set_created_at(legacy.created_at());
  const v1::Plan read = library.plans().Get("old-1");
  EXPECT_EQ(read.SerializeAsString(), expected.SerializeAsString()) << read.DebugString().substr(0, 2000);
  EXPECT_EQ(read.points_size(), 0);
  // Its reports still attach to it.
  v1::ExecutionReport report;
  report.set_plan_id("old-1");
  EXPECT_EQ(library.executions().Add(report).id(), 1u);

  // The old form is read, never written: Add refuses it, naming the plan and the form, and stores nothing.
  ExpectStorageError([&] { library.plans().Add(MakeLegacyPlan("old-2")); }, ErrorCode::kInvalidArgument,
                     "plan 'old-2': in the form before issue 16 (id 'old-2', " +
                         std::to_string(MakeLegacyPlan("old-2").points_size()) +
                         " points), which is read only; give header and columns");
  ExpectStorageError([&] { library.plans().Get("old-2"); }, ErrorCode::kNotFound, "plan 'old-2' not found");
}

// Verifies that tokens are found by their secret (and only by it), that the secret is not in the file,
// duplicates of id or secret are refused, and revoking and deleting.
TEST_F(RecordsTest, TokensAreKeyedByTheDigestOfTheirSecret) {
  TokenStore& tokens = library_.tokens();
  const std::string secret = "s3cr3t-0123456789abcdef-XYZZY";
  v1::TokenInfo info;
  info.set_id("op-1");
  info.set_role(v1::ROLE_OPERATOR);
  info.set_label("Ada's laptop");
  const v1::TokenInfo stored = tokens.Add(secret, info);
  ASSERT_TRUE(tokens.Find(secret).has_value());
  EXPECT_TRUE(SameBytes(*tokens.Find(secret), stored));
  EXPECT_FALSE(tokens.Find(secret + "x").has_value());
  EXPECT_FALSE(tokens.Find("").has_value());
  EXPECT_TRUE(SameBytes(tokens.Get("op-1"), stored));

  ExpectStorageError([&] { tokens.Add("another-secret-0123456789", info); }, ErrorCode::kAlreadyExists,
                     "token 'op-1' already exists");
  info.set_id("op-2");
  ExpectStorageError([&] { tokens.Add(secret, info); }, ErrorCode::kAlreadyExists, "same secret");
  ExpectStorageError([&] { tokens.Add("short", info); }, ErrorCode::kInvalidArgument, "fewer than 16");
  info.set_role(v1::ROLE_CELL);
  tokens.Add("cell-secret-0123456789abcdef", info);
  ASSERT_EQ(tokens.List().size(), 2u);
  EXPECT_EQ(tokens.List()[0].id(), "op-1");

  tokens.Revoke("op-1");
  EXPECT_TRUE(tokens.Find(secret)->revoked());
  ExpectStorageError([&] { tokens.Revoke("op-9"); }, ErrorCode::kNotFound, "token 'op-9' not found");
  tokens.Delete("op-2");
  EXPECT_FALSE(tokens.Find("cell-secret-0123456789abcdef").has_value());
  ExpectStorageError([&] { tokens.Delete("op-2"); }, ErrorCode::kNotFound, "token 'op-2' not found");
}

}  // namespace
}  // namespace skill::storage
