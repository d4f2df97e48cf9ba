// A service that adapts (issue 16): the one model cache bounded by bytes (in-process, against a real skill library:
// LRU eviction under the budget, eviction on delete and on a newer version, rollouts dropped with their skill, the
// store's generation rule), and the worker queues bounded (against the real skill-server: a full compute queue
// answers RESOURCE_EXHAUSTED naming the queue and its bound, and the server stays healthy).
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "learning/skill_learner.h"
#include "server/model_cache.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "storage/skill_library.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"
#include "vision/camera.h"
#include "vision/vsl.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

class AdaptiveTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::vector<learning::Trajectory> trajectories;
    for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(6, 5)) trajectories.push_back(d.trajectory);
    skill_ = new v1::Skill(codec::EncodeSkill(learning::LearnSkill(trajectories), "peg", {}));
    calibration_ = new learning::CameraCalibration(sim::TopDownKinectCalibration());
    const sim::TopCamera camera(*calibration_);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    std::vector<cv::Mat> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
    model_ = new learning::TaskModel(learning::LearnGoals(keyframes, {}, *calibration_));
    task_ = new v1::Task(codec::EncodeTask(*model_, "pegs"));
  }
  static void TearDownTestSuite() {
    delete skill_;
    delete task_;
    delete model_;
    delete calibration_;
  }
  void SetUp() override {
    dir_ = testing::TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    library_ = std::make_unique<storage::SkillLibrary>(storage::SkillLibrary::PathIn(dir_.string()));
  }
  void TearDown() override {
    library_.reset();
    std::filesystem::remove_all(dir_);
  }
  std::uint32_t AddSkill(const std::string& name) {
    v1::Skill s = *skill_;
    s.set_name(name);
    return library_->skills().Add(std::move(s)).version();
  }
  std::uint32_t AddTask(const std::string& name) {
    v1::Task t = *task_;
    t.set_name(name);
    return library_->tasks().Add(std::move(t)).version();
  }

  static v1::Skill* skill_;
  static v1::Task* task_;
  static learning::TaskModel* model_;
  static learning::CameraCalibration* calibration_;
  std::filesystem::path dir_;
  std::unique_ptr<storage::SkillLibrary> library_;
};
v1::Skill* AdaptiveTest::skill_ = nullptr;
v1::Task* AdaptiveTest::task_ = nullptr;
learning::TaskModel* AdaptiveTest::model_ = nullptr;
learning::CameraCalibration* AdaptiveTest::calibration_ = nullptr;

// Verifies that a task's estimated bytes are dominated by what it decodes (patches and SIFT features: at least
// the raw patches' pixels), and that with a budget of two and a half tasks, the least recently used of three is
// evicted (a hit returns the same model, an evicted one is decoded anew) and the bytes stay within the budget.
TEST_F(AdaptiveTest, TasksAreEvictedLeastRecentlyUsedWithinTheBudget) {
  const learning::GoalGeneraliser decoded(codec::DecodeTask(*task_));
  std::size_t patch_bytes = 0;
  for (const learning::LearnedOperation& op : model_->operations) {
    patch_bytes += op.pre_pick.image.total() * op.pre_pick.image.elemSize() +
                   op.peg_in_hole.image.total() * op.peg_in_hole.image.elemSize();
  }
  const std::size_t task_bytes = decoded.MemoryBytes();
  ASSERT_GT(task_bytes, patch_bytes);
  for (const char* name : {"a", "b", "c"}) AddTask(name);
  server::ModelCache cache(*library_, task_bytes * 5 / 2);
  const auto a = cache.Task("a", 0, nullptr);
  const auto b = cache.Task("b", 0, nullptr);
  EXPECT_EQ(cache.Task("a", 0, nullptr), a) << "a hit";
  EXPECT_EQ(cache.stats().tasks, 2u);
  const auto c = cache.Task("c", 0, nullptr);  // over the budget: b, the least recently used, goes
  const server::ModelCache::Stats s = cache.stats();
  EXPECT_EQ(s.tasks, 2u);
  EXPECT_EQ(s.evictions, 1u);
  EXPECT_LE(s.bytes, s.budget_bytes);
  EXPECT_EQ(cache.Task("a", 0, nullptr), a);
  EXPECT_EQ(cache.Task("c", 0, nullptr), c);
  EXPECT_NE(cache.Task("b", 0, nullptr), b) << "b was evicted: decoded anew";

  server::ModelCache tiny(*library_, task_bytes / 2);
  const auto served = tiny.Task("a", 0, nullptr);
  ASSERT_NE(served, nullptr) << "a model over the whole budget is served";
  EXPECT_EQ(tiny.stats().tasks, 0u) << "but not kept";
}

// Verifies eviction on delete and on a newer version, that rollouts live and die with their skill's entry, and
// the generation rule: a version stored or pinned serves from the next call on.
TEST_F(AdaptiveTest, DeleteAndNewerVersionsEvict) {
  server::ModelCache cache(*library_, 256u << 20);
  EXPECT_EQ(AddSkill("peg"), 1u);
  server::ServedVersion served;
  const auto v1 = cache.Skill("peg", 0, &served);
  EXPECT_EQ(served.version, 1u);
  const auto rollouts = cache.Rollouts(v1, 0.02);
  EXPECT_EQ(cache.Rollouts(v1, 0.02), rollouts) << "kept with the skill";
  EXPECT_EQ(cache.stats().rollouts, 1u);
  const std::size_t with_rollouts = cache.stats().bytes;
  EXPECT_GT(with_rollouts, server::EstimateBytes(*rollouts));

  EXPECT_EQ(AddSkill("peg"), 2u);
  const auto v2 = cache.Skill("peg", 0, &served);
  EXPECT_EQ(served.version, 2u) << "the generation rule: a version stored serves from the next call";
  EXPECT_NE(v2, v1);
  EXPECT_EQ(cache.stats().skills, 2u);
  cache.StoredSkill("peg", 2);  // what the server does after ImportSkill or LearnSkill
  EXPECT_EQ(cache.stats().skills, 1u) << "the older version is dropped";
  EXPECT_EQ(cache.stats().rollouts, 0u) << "with its rollouts";
  EXPECT_NE(cache.Rollouts(v1, 0.02), rollouts) << "a skill no longer cached: made anew";
  EXPECT_EQ(cache.stats().rollouts, 0u) << "and not kept";
  EXPECT_EQ(cache.Skill("peg", 0, nullptr), v2);
  EXPECT_NE(cache.Skill("peg", 1, &served), v1) << "asked for again: decoded once more";
  EXPECT_EQ(served.version, 1u);

  library_->skills().Delete("peg");
  cache.ForgetSkill("peg");  // what the server does after DeleteSkill
  EXPECT_EQ(cache.stats().skills, 0u);
  EXPECT_EQ(cache.stats().bytes, 0u);
  EXPECT_THROW(cache.Skill("peg", 0, nullptr), storage::StorageError);

  AddTask("pegs");
  EXPECT_NE(cache.Task("pegs", 0, nullptr), nullptr);
  EXPECT_EQ(cache.stats().tasks, 1u);
  cache.ForgetTask("pegs");
  EXPECT_EQ(cache.stats().tasks, 0u);
}

// The real server with one compute worker and room for one job in its queue.
class QueueTest : public AdaptiveTest {};

// Verifies that a compute queue that is full answers RESOURCE_EXHAUSTED naming the queue and its bound: eight
// plans fine enough to go to the compute pool (dt 0.1 ms: ~10^5 points each), sent at once to a server with one
// compute worker and max_queued_jobs 1; some are refused, the others succeed, and the server stays healthy (a plan
// afterwards succeeds).
TEST_F(QueueTest, AFullComputeQueueAnswersResourceExhausted) {
  std::ofstream(dir_ / "queues.yaml") << "compute:\n  threads: 1\nlimits:\n  max_queued_jobs: 1\n";
  library_.reset();
  ServerProcess server(dir_ / "data", "--config " + (dir_ / "queues.yaml").string());
  auto stub = server.Stub();
  const std::string op = server.operator_token();
  for (const auto& [json, rename, is_task] :
       {std::tuple{codec::ToJson(*skill_), "peg", false}, std::tuple{codec::ToJson(*task_), "pegs", true}}) {
    auto ctx = Authorized(op);
    grpc::Status status;
    if (is_task) {
      v1::ImportTaskRequest req;
      req.set_json(json);
      v1::Task resp;
      status = stub->ImportTask(ctx.get(), req, &resp);
    } else {
      v1::ImportSkillRequest req;
      req.set_json(json);
      v1::Skill resp;
      status = stub->ImportSkill(ctx.get(), req, &resp);
    }
    ASSERT_TRUE(status.ok()) << rename << ": " << status.error_message();
  }
  v1::PlanTaskRequest plan;
  plan.set_skill("peg");
  plan.set_task("pegs");
  const learning::GoalLearningParams& p = model_->params;
  for (const learning::LearnedOperation& op_ : model_->operations) {
    v1::ExplicitGoal* g = plan.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = codec::ToVector3(
        learning::PixelToTable(*calibration_, {op_.pick_px.x, op_.pick_px.y}, p.pick_surface_m) + p.pick_offset);
    *g->mutable_place() = codec::ToVector3(
        learning::PixelToTable(*calibration_, {op_.place_px.x, op_.place_px.y}, p.place_surface_m) + p.peg_offset);
  }
  const auto run_plan = [&](double dt) {
    v1::PlanTaskRequest req = plan;
    req.set_dt(dt);
    auto ctx = Authorized(op);
    auto reader = stub->PlanTask(ctx.get(), req);
    return testing::ReadAll<v1::PlanChunk>(reader);
  };
  ASSERT_TRUE(run_plan(0.02).ok()) << "the models load";

  int ok = 0, refused = 0, other = 0;
  std::string refusal, unexpected;
  for (int burst = 0; burst < 3 && refused == 0; ++burst) {
    std::mutex mutex;
    std::vector<std::thread> calls;
    for (int i = 0; i < 8; ++i) {
      calls.emplace_back([&] {
        const grpc::Status status = run_plan(1e-4);
        std::lock_guard<std::mutex> lock(mutex);
        if (status.ok()) {
          ++ok;
        } else if (status.error_code() == StatusCode::RESOURCE_EXHAUSTED) {
          ++refused;
          refusal = status.error_message();
        } else {
          ++other;
          unexpected = testing::StatusName(status.error_code()) + std::string(" ") + status.error_message();
        }
      });
    }
    for (std::thread& t : calls) t.join();
  }
  EXPECT_GT(refused, 0) << "eight fine plans at once must overflow one worker and one queued job";
  EXPECT_GT(ok, 0);
  EXPECT_EQ(other, 0) << unexpected;
  EXPECT_NE(refusal.find("compute queue is full: max_queued_jobs = 1"), std::string::npos) << refusal;
  EXPECT_NE(refusal.find("1 worker(s)"), std::string::npos) << refusal;
  EXPECT_TRUE(server.Healthy());
  EXPECT_TRUE(run_plan(1e-4).ok()) << "the queue drains: a plan afterwards succeeds";
}

// Verifies that the compute pool's size and the model cache's budget are range-checked at start.
TEST_F(QueueTest, ComputeThreadsAndCacheBudgetAreRangeChecked) {
  library_.reset();
  for (const auto& [text, expected] : {std::pair{"compute:\n  threads: 0\n", "compute.threads: 0 is not in [1, 256]"},
                                       std::pair{"limits:\n  model_cache_mb: 8\n", "limits.model_cache_mb: 8"}}) {
    std::ofstream(dir_ / "bad.yaml") << text;
    const std::string cmd = std::string(SKILL_BINARY_DIR) + "/server/skill-server --config " +
                            (dir_ / "bad.yaml").string() + " --data-dir " + (dir_ / "bad").string() +
                            " --listen 127.0.0.1:0 >/dev/null 2>" + (dir_ / "err").string();
    const int rc = std::system(cmd.c_str());
    std::ifstream in(dir_ / "err");
    const std::string err(std::istreambuf_iterator<char>(in), {});
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 2) << text << err;
    EXPECT_NE(err.find(expected), std::string::npos) << err;
  }
}

}  // namespace
}  // namespace skill
