// Issue 14 through the real skill-server process: the cell's arm is part of the plan and of the task.
//  - Acceptance 4: one plan whose explicit goals hold a pick just outside the reach, one inside the reach but beyond
//    J1's range on both branches (behind the base), one at the singular stretched arm, one that would need an elbow
//    switch while holding the peg, and good ones: each bad one refused before motion with its reason in the plan
//    header's arm_checks, the good ones planned and feasible, with their points and gripper events.
//  - Home points at learning time: LearnTask refuses a home the arm cannot reach (INVALID_ARGUMENT naming the
//    field) and warns of one near a joint limit (the answer's "skill-warning" trailing metadata).
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "learning/skill_learner.h"
#include "robot/scara.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

class ArmChecksTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(testing::TempDir("arm_checks"));
    const std::filesystem::path config = *dir_ / "config.yaml";
    // Six operations in one plan (the default allows 4); the arm as in physics mode (half its speed limits).
    std::ofstream(config) << "limits:\n  max_plan_operations: 8\nrobot:\n  model: zarm-2140\n  limit_fraction: 0.5\n";
    server_ = new ServerProcess(*dir_ / "data", "--config " + config.string());
    stub_ = server_->Stub().release();
    op_ = new std::string(server_->operator_token());
    cell_ = new std::string(testing::CreateToken(*stub_, *op_, v1::ROLE_CELL));

    // The skill, learned in-process from 8 simulated demonstrations, imported.
    std::vector<learning::Trajectory> demos;
    for (const sim::SimulatedDemo& d : sim::SimulateDemonstrations(8, 1)) demos.push_back(d.trajectory);
    v1::ImportSkillRequest skill;
    skill.set_json(codec::ToJson(codec::EncodeSkill(learning::LearnSkill(demos), "peg", {})));
    v1::Skill skill_resp;
    auto ctx = Authorized(*op_);
    const grpc::Status s = stub_->ImportSkill(ctx.get(), skill, &skill_resp);
    ASSERT_TRUE(s.ok()) << s.error_message();

    // The calibration, and the demonstration's keyframes for LearnTask.
    const learning::CameraCalibration calibration = testing::TestCalibration();
    v1::PutCalibrationRequest creq;
    *creq.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
    v1::Calibration cresp;
    auto cctx = Authorized(*op_);
    const grpc::Status c = stub_->PutCalibration(cctx.get(), creq, &cresp);
    ASSERT_TRUE(c.ok()) << c.error_message();
    const sim::TopCamera camera(calibration);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    keyframes_ = new std::vector<std::string>;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes_->push_back(testing::Png(demonstration.Keyframe(k)));
  }
  static void TearDownTestSuite() {
    delete stub_;
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete op_;
    delete cell_;
    delete keyframes_;
  }

  // LearnTask of `name` from the demonstration's keyframes, with these home points (none given: the defaults);
  // `warnings` gets the answer's "skill-warning" trailing metadata.
  static grpc::Status Learn(const std::string& name, const Eigen::Vector3d* initial, const Eigen::Vector3d* final_point,
                            v1::Task* task, std::vector<std::string>* warnings = nullptr) {
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader(
        name, v1::LearnTaskHeader::SOURCE_KEYFRAMES, static_cast<std::uint32_t>(keyframes_->size()))};
    if (initial != nullptr || final_point != nullptr) {
      learning::GoalLearningParams p;
      if (initial != nullptr) p.initial_point = *initial;
      if (final_point != nullptr) p.final_point = *final_point;
      *messages[0].mutable_header()->mutable_parameters() = codec::EncodeGoalParameters(p);
    }
    testing::AppendFiles(*keyframes_, &messages);
    auto ctx = Authorized(*op_);
    auto writer = stub_->LearnTask(ctx.get(), task);
    for (const v1::LearnTaskRequest& m : messages) {
      if (!writer->Write(m)) break;
    }
    writer->WritesDone();
    const grpc::Status status = writer->Finish();
    if (warnings != nullptr) {
      warnings->clear();
      for (auto [it, end] = ctx->GetServerTrailingMetadata().equal_range("skill-warning"); it != end; ++it) {
        warnings->emplace_back(it->second.data(), it->second.size());
      }
    }
    return status;
  }

  static std::filesystem::path* dir_;
  static ServerProcess* server_;
  static v1::SkillService::Stub* stub_;
  static std::string* op_;
  static std::string* cell_;
  static std::vector<std::string>* keyframes_;
};

std::filesystem::path* ArmChecksTest::dir_ = nullptr;
ServerProcess* ArmChecksTest::server_ = nullptr;
v1::SkillService::Stub* ArmChecksTest::stub_ = nullptr;
std::string* ArmChecksTest::op_ = nullptr;
std::string* ArmChecksTest::cell_ = nullptr;
std::vector<std::string>* ArmChecksTest::keyframes_ = nullptr;

TEST_F(ArmChecksTest, HomePointsAreCheckedAgainstTheArmWhenTheTaskIsLearned) {
  // The defaults: learned, no warning.
  v1::Task task;
  std::vector<std::string> warnings;
  grpc::Status s = Learn("pegs", nullptr, nullptr, &task, &warnings);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(task.operations_size(), 4);
  EXPECT_TRUE(warnings.empty()) << warnings.front();

  // A final point behind the base (J1 beyond its range on both branches): refused, naming the field and why.
  const Eigen::Vector3d behind(-0.25, -0.05, 0.15);
  s = Learn("behind", nullptr, &behind, &task);
  EXPECT_EQ(s.error_code(), StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_EQ(s.error_message().rfind("parameters.final_point (-0.25, -0.05, 0.15) m: ", 0), 0u) << s.error_message();
  EXPECT_NE(s.error_message().find("no elbow branch reaches it"), std::string::npos) << s.error_message();
  EXPECT_NE(s.error_message().find("(robot zarm-2140)"), std::string::npos) << s.error_message();
  // Beyond the reach.
  const Eigen::Vector3d far(0.41, 0.0, 0.15);
  s = Learn("far", &far, nullptr, &task);
  EXPECT_EQ(s.error_code(), StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_NE(s.error_message().find("parameters.initial_point"), std::string::npos) << s.error_message();
  EXPECT_NE(s.error_message().find("beyond the arm's reach"), std::string::npos) << s.error_message();
  // Neither was stored.
  v1::GetTaskRequest get;
  get.set_task("behind");
  v1::Task got;
  auto ctx = Authorized(*op_);
  EXPECT_EQ(stub_->GetTask(ctx.get(), get, &got).error_code(), StatusCode::NOT_FOUND);

  // An initial point with J1 3 deg inside its range on the only branch reaching it: learned, with the warning.
  const learning::ToolPose near = learning::ForwardKinematics(
      {87.0 * learning::kScaraRadPerDeg, 60.0 * learning::kScaraRadPerDeg, 0.15, 0.0}, learning::ScaraLimits{});
  const Eigen::Vector3d near_limit(near.x, near.y, near.z);
  s = Learn("near", &near_limit, nullptr, &task, &warnings);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(task.name(), "near");
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0].rfind("parameters.initial_point (", 0), 0u) << warnings[0];
  EXPECT_NE(warnings[0].find("right elbow: J1 = 87 deg, 3 deg inside its range +-90 deg"), std::string::npos)
      << warnings[0];
}

TEST_F(ArmChecksTest, GoalsTheArmCannotReachAreRefusedBeforeMotionWithTheirReasonsAndTheOthersPlanned) {
  v1::Task task;
  grpc::Status s = Learn("plan-pegs", nullptr, nullptr, &task);
  ASSERT_TRUE(s.ok()) << s.error_message();

  struct Goal {
    Eigen::Vector3d pick, place;
    const char* reason;  // "" for a good one
  };
  const std::vector<Goal> goals = {
      {{0.30, -0.10, 0.05}, {0.28, 0.08, 0.055}, ""},
      {{0.405, 0.0, 0.05}, {0.25, 0.05, 0.055}, "pick (0.405, 0, 0.05) m: 0.405 m from the base, beyond the arm's reach 0.4 m"},
      {{0.25, 0.12, 0.05}, {0.32, -0.05, 0.055}, ""},
      {{0.30, 0.0, 0.05}, {-0.25, -0.05, 0.055}, "place (-0.25, -0.05, 0.055) m: no elbow branch reaches it"},
      {{0.3995, 0.0, 0.05}, {0.30, 0.10, 0.055}, "within 2 mm of the reach: the arm stretched (J2 = 0) is singular"},
      {{0.10, 0.30, 0.05}, {0.10, -0.30, 0.055}, "the operation would need an elbow switch while holding the object"},
      {{0.22, -0.15, 0.05}, {0.34, 0.02, 0.055}, ""},
  };
  v1::PlanTaskRequest req;
  req.set_task("plan-pegs");
  req.set_skill("peg");
  req.set_dt(0.02);
  for (const Goal& g : goals) {
    v1::ExplicitGoal* e = req.mutable_explicit_goals()->add_operations();
    *e->mutable_pick() = codec::ToVector3(g.pick);
    *e->mutable_place() = codec::ToVector3(g.place);
  }
  auto ctx = Authorized(*cell_);
  auto reader = stub_->PlanTask(ctx.get(), req);
  v1::PlanChunk chunk;
  v1::PlanHeader header;
  bool have_header = false;
  while (reader->Read(&chunk)) {
    if (chunk.has_header()) {
      header = chunk.header();
      have_header = true;
    }
  }
  s = reader->Finish();
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_TRUE(have_header);
  EXPECT_EQ(header.robot_model(), "zarm-2140");
  ASSERT_EQ(header.arm_checks_size(), static_cast<int>(goals.size()));
  std::set<std::uint32_t> planned;
  for (std::size_t i = 0; i < goals.size(); ++i) {
    const v1::OperationArmCheck& c = header.arm_checks(static_cast<int>(i));
    EXPECT_EQ(c.operation(), i + 1);
    std::string all;
    for (const std::string& v : c.violations()) all += "\n  " + v;
    if (*goals[i].reason == '\0') {
      EXPECT_TRUE(c.planned() && c.feasible()) << "operation " << i + 1 << all;
      EXPECT_TRUE(c.elbow() == "left" || c.elbow() == "right") << c.elbow();
      EXPECT_GE(c.slowdown(), 1.0);
      EXPECT_LE(c.slowdown(), 5.0);
      planned.insert(c.operation());
      continue;
    }
    EXPECT_FALSE(c.feasible()) << "operation " << i + 1;
    ASSERT_GT(c.violations_size(), 0) << "operation " << i + 1;
    EXPECT_NE(c.violations(0).find(goals[i].reason), std::string::npos) << "operation " << i + 1 << all;
    if (i + 1 == 6) {
      // Each goal is reachable alone: planned, checked on both branches, refused with both reasons.
      EXPECT_TRUE(c.planned());
      EXPECT_NE(all.find("right elbow: "), std::string::npos) << all;
      EXPECT_NE(all.find("left elbow: "), std::string::npos) << all;
      planned.insert(c.operation());
    } else {
      EXPECT_FALSE(c.planned()) << "operation " << i + 1 << " was planned although out of reach";
    }
  }
  // Only the planned operations have points and gripper events: the ones out of reach never reach the arm.
  std::set<std::uint32_t> in_segments, in_events;
  for (const v1::TrajectorySegment& seg : header.segments()) in_segments.insert(seg.operation());
  for (const v1::GripperEvent& e : header.gripper_events()) in_events.insert(e.operation());
  EXPECT_EQ(in_segments, planned);
  EXPECT_EQ(in_events, planned);
  EXPECT_EQ(header.gripper_events_size(), 2 * static_cast<int>(planned.size()));
  EXPECT_GT(header.points(), 0u);
}


// Verifies the operations filter (issue 16: a recovery plans what is left through the same path): the named
// operations of the given goals are planned, and their points are the very doubles of a plan of those goals alone
// (only the numbering differs); 0, a number given twice and one beyond the task's operations are refused with
// INVALID_ARGUMENT naming the field and the value.
TEST_F(ArmChecksTest, TheOperationsFilterPlansTheNamedOperationsOnlyAndRefusesBadNumbers) {
  v1::Task task;
  grpc::Status s = Learn("filter-pegs", nullptr, nullptr, &task);
  ASSERT_TRUE(s.ok()) << s.error_message();
  const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> goals = {
      {{0.30, -0.10, 0.05}, {0.28, 0.08, 0.055}},
      {{0.25, 0.12, 0.05}, {0.32, -0.05, 0.055}},
      {{0.22, -0.15, 0.05}, {0.34, 0.02, 0.055}},
  };
  const auto request = [&](const std::vector<std::size_t>& which, const std::vector<std::uint32_t>& operations) {
    v1::PlanTaskRequest req;
    req.set_task("filter-pegs");
    req.set_skill("peg");
    req.set_dt(0.02);
    for (std::size_t i : which) {
      v1::ExplicitGoal* e = req.mutable_explicit_goals()->add_operations();
      *e->mutable_pick() = codec::ToVector3(goals[i].first);
      *e->mutable_place() = codec::ToVector3(goals[i].second);
    }
    for (std::uint32_t op : operations) req.add_operations(op);
    return req;
  };
  const auto plan = [&](const v1::PlanTaskRequest& req, v1::PlanChunk* first) {
    auto ctx = Authorized(*cell_);
    auto reader = stub_->PlanTask(ctx.get(), req);
    v1::PlanChunk chunk;
    int messages = 0;
    while (reader->Read(&chunk)) {
      if (messages++ == 0) *first = chunk;
    }
    return reader->Finish();
  };
  v1::PlanChunk filtered, alone;
  s = plan(request({0, 1, 2}, {3, 1}), &filtered);
  ASSERT_TRUE(s.ok()) << s.error_message();
  s = plan(request({0, 2}, {}), &alone);
  ASSERT_TRUE(s.ok()) << s.error_message();
  std::set<std::uint32_t> in_segments, in_checks;
  for (const v1::TrajectorySegment& seg : filtered.header().segments()) in_segments.insert(seg.operation());
  for (const v1::OperationArmCheck& c : filtered.header().arm_checks()) in_checks.insert(c.operation());
  EXPECT_EQ(in_segments, (std::set<std::uint32_t>{1, 3}));
  EXPECT_EQ(in_checks, (std::set<std::uint32_t>{1, 3}));
  EXPECT_EQ(filtered.header().gripper_events_size(), 4);
  EXPECT_EQ(filtered.header().goals().operations_size(), 3) << "every given operation's goals, as given";
  ASSERT_GT(filtered.header().points(), 0u);
  EXPECT_EQ(filtered.header().points(), alone.header().points());
  EXPECT_EQ(filtered.points().SerializeAsString(), alone.points().SerializeAsString());
  ASSERT_EQ(filtered.header().segments_size(), alone.header().segments_size());
  for (int k = 0; k < alone.header().segments_size(); ++k) {
    const v1::TrajectorySegment& a = alone.header().segments(k);
    const v1::TrajectorySegment& f = filtered.header().segments(k);
    EXPECT_EQ(f.operation(), a.operation() == 1 ? 1u : 3u);
    EXPECT_EQ(f.first(), a.first());
    EXPECT_EQ(f.last(), a.last());
  }
  for (int k = 0; k < alone.header().gripper_events_size(); ++k) {
    EXPECT_EQ(filtered.header().gripper_events(k).point(), alone.header().gripper_events(k).point());
    EXPECT_EQ(filtered.header().gripper_events(k).t(), alone.header().gripper_events(k).t());
  }

  const auto refused = [&](const v1::PlanTaskRequest& req, const std::string& message) {
    v1::PlanChunk ignored;
    const grpc::Status status = plan(req, &ignored);
    EXPECT_EQ(status.error_code(), StatusCode::INVALID_ARGUMENT) << status.error_message();
    EXPECT_EQ(status.error_message(), message);
  };
  refused(request({0, 1, 2}, {0}), "operations[0]: 0, operations are numbered from 1");
  refused(request({0, 1, 2}, {2, 3, 2}), "operations[2]: 2 given twice (also operations[0])");
  refused(request({0, 1, 2}, {1, 4}), "operations[1]: 4, beyond the 3 operations of explicit_goals");
  v1::PlanTaskRequest image = request({}, {5});
  image.set_image("checked after the filter");
  refused(image, "operations[0]: 5, beyond the 4 operations of task 'filter-pegs'");
}

}  // namespace
}  // namespace skill
