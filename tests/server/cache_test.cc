// The server keeps what every call looks up (the caller of a token, the version serving a skill or task name) in
// memory while the store it came from is not written. These tests verify, against the real skill-server process,
// that each write that can change such an answer (token create and revoke; skill and task import, pin, unpin,
// delete) counts from the very next call; and, in-process, the cache's generation rule.
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "vision/camera.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "codec/plan_codec.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "server/generation_cache.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

// A skill learned in-process from `count` simulated demonstrations drawn with `seed`, as ImportSkill's JSON.
std::string SkillJson(int count, std::uint64_t seed) {
  std::vector<learning::Trajectory> trajectories;
  for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(count, seed)) trajectories.push_back(d.trajectory);
  return codec::ToJson(codec::EncodeSkill(learning::LearnSkill(trajectories), "any", {}));
}

// A plan's outcome: the status, and the plan when it succeeded.
struct Planned {
  grpc::Status status;
  v1::Plan plan;
};

class CacheTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    skill_a_ = new std::string(SkillJson(6, 5));
    skill_b_ = new std::string(SkillJson(5, 11));
    const learning::CameraCalibration calibration = sim::TopDownKinectCalibration();
    const sim::TopCamera camera(calibration);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    std::vector<cv::Mat> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
    const learning::TaskModel model = learning::LearnGoals(keyframes, {}, calibration);
    task_ = new std::string(codec::ToJson(codec::EncodeTask(model, "any")));
    // Explicit goals: the demonstration's change centres back-projected, with the task's offsets.
    goals_ = new v1::ExplicitGoals();
    const learning::GoalLearningParams& p = model.params;
    for (const learning::LearnedOperation& op : model.operations) {
      v1::ExplicitGoal* g = goals_->add_operations();
      const Eigen::Vector3d pick =
          learning::PixelToTable(calibration, {op.pick_px.x, op.pick_px.y}, p.pick_surface_m) + p.pick_offset;
      const Eigen::Vector3d place =
          learning::PixelToTable(calibration, {op.place_px.x, op.place_px.y}, p.place_surface_m) + p.peg_offset;
      *g->mutable_pick() = codec::ToVector3(pick);
      *g->mutable_place() = codec::ToVector3(place);
      g->set_gripper_rotation_rad(op.transport_rotation_rad);
    }
  }
  static void TearDownTestSuite() {
    delete skill_a_;
    delete skill_b_;
    delete task_;
    delete goals_;
  }

  void SetUp() override {
    dir_ = testing::TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(dir_ / "data");
    stub_ = server_->Stub();
    op_ = server_->operator_token();
    cell_ = testing::CreateToken(*stub_, op_, v1::ROLE_CELL, &cell_id_);
    ASSERT_FALSE(cell_.empty());
    ASSERT_EQ(ImportSkill(*skill_a_).error_code(), StatusCode::OK);
    ASSERT_EQ(ImportTask().error_code(), StatusCode::OK);
  }
  void TearDown() override {
    stub_.reset();  // its channel's open connection would hold the server's graceful shutdown to its deadline
    server_.reset();
    std::filesystem::remove_all(dir_);
  }

  grpc::Status ImportSkill(const std::string& json) {
    v1::ImportSkillRequest req;
    req.set_json(json);
    req.set_rename("peg");
    v1::Skill resp;
    auto ctx = Authorized(op_);
    return stub_->ImportSkill(ctx.get(), req, &resp);
  }
  grpc::Status ImportTask() {
    v1::ImportTaskRequest req;
    req.set_json(*task_);
    req.set_rename("pegs");
    v1::Task resp;
    auto ctx = Authorized(op_);
    return stub_->ImportTask(ctx.get(), req, &resp);
  }
  grpc::Status PinSkill(std::uint32_t version) {
    v1::PinRequest req;
    req.set_name("peg");
    req.set_version(version);
    v1::SkillSummary resp;
    auto ctx = Authorized(op_);
    return stub_->PinSkill(ctx.get(), req, &resp);
  }
  grpc::Status PinTask(std::uint32_t version) {
    v1::PinRequest req;
    req.set_name("pegs");
    req.set_version(version);
    v1::TaskSummary resp;
    auto ctx = Authorized(op_);
    return stub_->PinTask(ctx.get(), req, &resp);
  }

  // Plans the task with the explicit goals as `token` (the cell's by default), skill version `skill_version`.
  Planned Plan(std::uint32_t skill_version = 0, const std::string& token = "", bool store = false) {
    v1::PlanTaskRequest req;
    req.set_store(store);
    req.set_task("pegs");
    req.set_skill("peg");
    req.set_skill_version(skill_version);
    req.set_dt(0.02);
    *req.mutable_explicit_goals() = *goals_;
    auto ctx = Authorized(token.empty() ? cell_ : token);
    auto reader = stub_->PlanTask(ctx.get(), req);
    codec::PlanAssembler assembler;
    v1::PlanChunk chunk;
    std::string malformed;
    while (reader->Read(&chunk)) {
      try {
        assembler.Add(chunk);
      } catch (const std::exception& e) {
        malformed = e.what();
      }
    }
    Planned out;
    out.status = reader->Finish();
    if (!out.status.ok()) return out;
    try {
      if (malformed.empty()) out.plan = assembler.Finish();
    } catch (const std::exception& e) {
      malformed = e.what();
    }
    EXPECT_EQ(malformed, "") << "a malformed plan stream";
    return out;
  }

  // Plans twice (the second from the cache when nothing changed) and checks both agree; returns the first.
  Planned PlanTwice(std::uint32_t skill_version = 0) {
    const Planned first = Plan(skill_version);
    const Planned second = Plan(skill_version);
    EXPECT_EQ(first.status.error_code(), second.status.error_code()) << second.status.error_message();
    EXPECT_TRUE(first.plan.SerializeAsString() == second.plan.SerializeAsString()) << "two plans of one request differ";
    return first;
  }

  static std::string* skill_a_;
  static std::string* skill_b_;
  static std::string* task_;
  static v1::ExplicitGoals* goals_;
  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<v1::SkillService::Stub> stub_;
  std::string op_, cell_, cell_id_;
};

std::string* CacheTest::skill_a_ = nullptr;
std::string* CacheTest::skill_b_ = nullptr;
std::string* CacheTest::task_ = nullptr;
v1::ExplicitGoals* CacheTest::goals_ = nullptr;

// Whether two plans have the same points, bit for bit.
bool SamePoints(const v1::Plan& a, const v1::Plan& b) {
  return a.columns().t_size() > 0 && a.columns().SerializeAsString() == b.columns().SerializeAsString();
}

TEST_F(CacheTest, VerifiesThatARevokedTokenIsRefusedOnTheVeryNextCall) {
  ASSERT_EQ(PlanTwice().status.error_code(), StatusCode::OK);
  {
    v1::RevokeTokenRequest req;
    req.set_id(cell_id_);
    v1::TokenInfo resp;
    auto ctx = Authorized(op_);
    ASSERT_TRUE(stub_->RevokeToken(ctx.get(), req, &resp).ok());
  }
  const Planned refused = Plan();
  EXPECT_EQ(refused.status.error_code(), StatusCode::UNAUTHENTICATED) << refused.status.error_message();
  {
    v1::GetSkillRequest req;
    req.set_skill("peg");
    v1::Skill resp;
    auto ctx = Authorized(cell_);
    EXPECT_EQ(stub_->GetSkill(ctx.get(), req, &resp).error_code(), StatusCode::UNAUTHENTICATED);
  }
  // A token created now works at once, and the operator's (cached before) still does.
  const std::string demonstrator = testing::CreateToken(*stub_, op_, v1::ROLE_DEMONSTRATOR);
  ASSERT_FALSE(demonstrator.empty());
  EXPECT_EQ(Plan(0, demonstrator).status.error_code(), StatusCode::PERMISSION_DENIED);
  const std::string cell = testing::CreateToken(*stub_, op_, v1::ROLE_CELL);
  ASSERT_FALSE(cell.empty());
  EXPECT_EQ(Plan(0, cell).status.error_code(), StatusCode::OK);
  EXPECT_EQ(Plan(0, op_).status.error_code(), StatusCode::OK);
  // Revoked stays revoked: the refusal is not a one-off.
  EXPECT_EQ(Plan().status.error_code(), StatusCode::UNAUTHENTICATED);
}

TEST_F(CacheTest, VerifiesThatSkillImportPinUnpinAndDeleteCountOnTheVeryNextPlan) {
  const Planned a = PlanTwice();
  ASSERT_TRUE(a.status.ok()) << a.status.error_message();
  EXPECT_EQ(a.plan.header().skill_version(), 1u);

  // Relearning (an import here) adds version 2, which serves from the next call on.
  ASSERT_EQ(ImportSkill(*skill_b_).error_code(), StatusCode::OK);
  const Planned b = PlanTwice();
  ASSERT_TRUE(b.status.ok()) << b.status.error_message();
  EXPECT_EQ(b.plan.header().skill_version(), 2u);
  EXPECT_FALSE(SamePoints(b.plan, a.plan)) << "two different skills planned the same points";

  // Pinning version 1 serves it again, with its own points; unpinning serves the latest.
  ASSERT_EQ(PinSkill(1).error_code(), StatusCode::OK);
  const Planned pinned = PlanTwice();
  EXPECT_EQ(pinned.plan.header().skill_version(), 1u);
  EXPECT_TRUE(SamePoints(pinned.plan, a.plan)) << "the pinned version planned another skill's points";
  EXPECT_EQ(PlanTwice(2).plan.header().skill_version(), 2u) << "an explicit version is served whatever is pinned";
  ASSERT_EQ(PinSkill(0).error_code(), StatusCode::OK);
  const Planned unpinned = PlanTwice();
  EXPECT_EQ(unpinned.plan.header().skill_version(), 2u);
  EXPECT_TRUE(SamePoints(unpinned.plan, b.plan)) << "the latest version planned another skill's points";

  // Deleting the name: the next plan does not find it. Imported again, it goes on at version 3 (issue 19: a number
  // is never reused, so a stored plan's "version 1" keeps meaning the model it was made with), with the new content
  // (not the deleted version's points, which an answer cached by name and version would give).
  {
    v1::DeleteSkillRequest req;
    req.set_skill("peg");
    v1::DeleteResponse resp;
    auto ctx = Authorized(op_);
    ASSERT_TRUE(stub_->DeleteSkill(ctx.get(), req, &resp).ok());
  }
  const Planned gone = Plan();
  EXPECT_EQ(gone.status.error_code(), StatusCode::NOT_FOUND) << gone.status.error_message();
  EXPECT_EQ(Plan(1).status.error_code(), StatusCode::NOT_FOUND);
  ASSERT_EQ(ImportSkill(*skill_a_).error_code(), StatusCode::OK);
  const Planned again = PlanTwice();
  ASSERT_TRUE(again.status.ok()) << again.status.error_message();
  EXPECT_EQ(again.plan.header().skill_version(), 3u);
  EXPECT_TRUE(SamePoints(again.plan, a.plan)) << "the new version 3 planned another skill's points";
  EXPECT_EQ(Plan(1).status.error_code(), StatusCode::NOT_FOUND) << "a deleted version number came back";
  EXPECT_EQ(Plan(2).status.error_code(), StatusCode::NOT_FOUND) << "a deleted version number came back";
}

// Verifies (issue 19, finding 10) that DeleteSkill while plans are in flight lets each of them end cleanly (a
// whole, well-formed plan or NOT_FOUND; never a torn stream or another status), and that a plan stored before the
// deletion stays usable: execution reports against it are accepted and listed, naming the deleted version.
TEST_F(CacheTest, VerifiesThatDeleteSkillWhilePlanningEndsEveryPlanCleanly) {
  const Planned stored = Plan(0, "", /*store=*/true);
  ASSERT_TRUE(stored.status.ok()) << stored.status.error_message();
  ASSERT_FALSE(stored.plan.header().plan_id().empty());
  constexpr int kPlanners = 4;
  std::vector<std::thread> planners;
  std::vector<int> ok(kPlanners, 0), gone(kPlanners, 0), other(kPlanners, 0);
  std::atomic<bool> deleted{false};
  for (int i = 0; i < kPlanners; ++i) {
    planners.emplace_back([&, i] {
      // Plans until one after the deletion has been refused (bounded in time, not in rounds: how many plans fit
      // before the deletion depends on the machine and on the plan path's speed).
      const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
      while (std::chrono::steady_clock::now() < give_up) {
        const bool after = deleted.load();
        const Planned p = Plan();
        if (p.status.ok()) {
          ++ok[i];
          EXPECT_EQ(p.plan.columns().t_size(), stored.plan.columns().t_size()) << "a plan in flight came back torn";
        } else if (p.status.error_code() == StatusCode::NOT_FOUND) {
          ++gone[i];
          if (after) return;
        } else {
          ++other[i];
          ADD_FAILURE() << "plan during DeleteSkill: " << testing::StatusName(p.status.error_code()) << ": "
                        << p.status.error_message();
        }
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  {
    v1::DeleteSkillRequest req;
    req.set_skill("peg");
    v1::DeleteResponse resp;
    auto ctx = Authorized(op_);
    ASSERT_TRUE(stub_->DeleteSkill(ctx.get(), req, &resp).ok());
  }
  deleted = true;
  for (std::thread& t : planners) t.join();
  int total_ok = 0, total_gone = 0;
  for (int i = 0; i < kPlanners; ++i) {
    total_ok += ok[i];
    total_gone += gone[i];
    EXPECT_EQ(other[i], 0);
    EXPECT_GE(gone[i], 1) << "planner " << i << " never saw the deletion";
  }
  std::printf("plans during DeleteSkill: %d whole, %d NOT_FOUND, 0 other\n", total_ok, total_gone);
  EXPECT_GE(total_ok, kPlanners) << "no plan was in flight when the skill was deleted";

  v1::ExecutionReport report;
  report.set_plan_id(stored.plan.header().plan_id());
  report.set_cell("cell-1");
  report.add_operations()->set_outcome(v1::OUTCOME_SUCCEEDED);
  v1::ExecutionReport reported;
  {
    auto ctx = Authorized(cell_);
    const grpc::Status s = stub_->ReportExecution(ctx.get(), report, &reported);
    ASSERT_TRUE(s.ok()) << "a plan of a deleted skill no longer takes reports: " << s.error_message();
  }
  v1::ListExecutionsRequest list;
  list.set_plan_id(stored.plan.header().plan_id());
  v1::ListExecutionsResponse listed;
  {
    auto ctx = Authorized(op_);
    ASSERT_TRUE(stub_->ListExecutions(ctx.get(), list, &listed).ok());
  }
  ASSERT_EQ(listed.executions_size(), 1);
  EXPECT_EQ(listed.executions(0).plan_id(), stored.plan.header().plan_id());
  EXPECT_EQ(stored.plan.header().skill_version(), 1u);
  ASSERT_EQ(ImportSkill(*skill_b_).error_code(), StatusCode::OK);
  EXPECT_EQ(Plan().plan.header().skill_version(), 2u) << "the stored plan's version 1 would now name another model";
}

TEST_F(CacheTest, VerifiesThatTaskImportPinAndDeleteCountOnTheVeryNextPlan) {
  ASSERT_EQ(PlanTwice().plan.header().task_version(), 1u);
  ASSERT_EQ(ImportTask().error_code(), StatusCode::OK);
  EXPECT_EQ(PlanTwice().plan.header().task_version(), 2u);
  ASSERT_EQ(PinTask(1).error_code(), StatusCode::OK);
  EXPECT_EQ(PlanTwice().plan.header().task_version(), 1u);
  ASSERT_EQ(PinTask(0).error_code(), StatusCode::OK);
  EXPECT_EQ(PlanTwice().plan.header().task_version(), 2u);
  {
    v1::DeleteTaskRequest req;
    req.set_task("pegs");
    v1::DeleteResponse resp;
    auto ctx = Authorized(op_);
    ASSERT_TRUE(stub_->DeleteTask(ctx.get(), req, &resp).ok());
  }
  const Planned gone = Plan();
  EXPECT_EQ(gone.status.error_code(), StatusCode::NOT_FOUND) << gone.status.error_message();
}

TEST(GenerationCacheTest, VerifiesThatAnswersLiveOnlyAsLongAsTheirGeneration) {
  server::GenerationCache<int> cache;
  cache.Put("a", 3, 1);
  ASSERT_TRUE(cache.Find("a", 3).has_value());
  EXPECT_EQ(*cache.Find("a", 3), 1);
  EXPECT_FALSE(cache.Find("b", 3).has_value());
  EXPECT_FALSE(cache.Find("a", 4).has_value()) << "an answer survived a write of its store";
  // A reader that read the store before a write (generation 3) and finishes after another reader saw the write
  // (generation 4) must not bring its answer back, nor drop the newer ones.
  cache.Put("a", 4, 2);
  cache.Put("a", 3, 1);
  cache.Put("b", 3, 1);
  EXPECT_EQ(cache.Find("a", 4).value_or(-1), 2);
  EXPECT_FALSE(cache.Find("b", 4).has_value());
  EXPECT_FALSE(cache.Find("a", 3).has_value());
  // Bounded: past kMaxEntries it starts again empty (and keeps working).
  for (std::size_t i = 0; i <= server::GenerationCache<int>::kMaxEntries; ++i) cache.Put(std::to_string(i), 4, 7);
  EXPECT_FALSE(cache.Find("a", 4).has_value());
  EXPECT_EQ(cache.Find(std::to_string(server::GenerationCache<int>::kMaxEntries), 4).value_or(-1), 7);
}

}  // namespace
}  // namespace skill
