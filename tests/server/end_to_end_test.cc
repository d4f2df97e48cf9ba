// The skill server end to end, through the running process only (acceptance 1 of the server issue): upload 10
// simulated demonstrations, learn the skill, put the calibration, learn the task from keyframes, plan the task in
// each of the six simulated experiment images; the plans equal what the learning library computes directly
// from the same inputs. Then export skill and task, import them into a fresh server: identical plans.
// On the PostgreSQL run (issue 20, acceptance 2) three replicas share the library and each step (the uploads,
// learning, calibration, the task, each plan) goes to the next replica; the fresh server is then a single server
// on SQLite, so its plans, equal byte for byte, are the single-server SQLite ones.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "vision/goal_generalisation.h"
#include "vision/image_codec.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "codec/plan_codec.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "storage/database.h"
#include "storage/skill_library.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

// The server's library opened beside the running server, on the engine the server uses.
std::unique_ptr<storage::SkillLibrary> OpenLibraryOf(const std::filesystem::path& data_dir) {
  if (testing::OnPostgres()) {
    return std::make_unique<storage::SkillLibrary>(storage::OpenPostgres(testing::LibraryDsnFor(data_dir)));
  }
  return std::make_unique<storage::SkillLibrary>(storage::SkillLibrary::PathIn(data_dir.string()));
}

std::string Png(const cv::Mat& image) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".png", image, bytes);
  return std::string(bytes.begin(), bytes.end());
}

learning::CameraCalibration Calibration() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

v1::DemonstrationInfo Upload(v1::SkillService::Stub& stub, const std::string& token, const std::string& skill,
                             const learning::Trajectory& tr) {
  auto ctx = Authorized(token);
  v1::DemonstrationInfo info;
  auto writer = stub.UploadDemonstration(ctx.get(), &info);
  v1::UploadDemonstrationRequest header;
  header.mutable_header()->set_skill(skill);
  header.mutable_header()->set_frame(v1::FRAME_BASE);
  header.mutable_header()->set_units("m");
  header.mutable_header()->set_rate_hz(15.0);
  header.mutable_header()->set_expected_samples(static_cast<std::uint32_t>(tr.size()));
  EXPECT_TRUE(writer->Write(header));
  for (Eigen::Index start = 0; start < tr.size(); start += 40) {
    v1::UploadDemonstrationRequest chunk;
    for (Eigen::Index i = start; i < std::min<Eigen::Index>(tr.size(), start + 40); ++i) {
      chunk.mutable_samples()->add_t(tr.t(i));
      chunk.mutable_samples()->add_x(tr.x(i, 0));
      chunk.mutable_samples()->add_y(tr.x(i, 1));
      chunk.mutable_samples()->add_z(tr.x(i, 2));
    }
    if (!writer->Write(chunk)) break;
  }
  writer->WritesDone();
  const grpc::Status status = writer->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  return info;
}

struct PlanResult {
  v1::PlanHeader header;
  std::vector<v1::TrajectoryPoint> points;
  v1::Plan plan;  // the stream read into one (codec::PlanAssembler)
};

PlanResult Plan(v1::SkillService::Stub& stub, const std::string& token, const std::string& image, double dt) {
  v1::PlanTaskRequest req;
  req.set_task("pegs");
  req.set_skill("peg-in-hole");
  req.set_image(image);
  req.set_dt(dt);
  auto ctx = Authorized(token);
  auto reader = stub.PlanTask(ctx.get(), req);
  PlanResult out;
  codec::PlanAssembler assembler;
  v1::PlanChunk chunk;
  while (reader->Read(&chunk)) {
    if (chunk.has_header()) out.header = chunk.header();
    assembler.Add(chunk);
  }
  const grpc::Status status = reader->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  if (!status.ok()) return out;
  const v1::Plan plan = assembler.Finish();
  // One TrajectoryPoint per point (with the velocities readers derive) for the comparisons below.
  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> points;
  codec::AppendPoints(plan.columns(), plan.header().segments(), &points);
  out.points.assign(points.begin(), points.end());
  return out;
}

// PlanTask with `req` as given.
PlanResult PlanWith(v1::SkillService::Stub& stub, const std::string& token, const v1::PlanTaskRequest& req) {
  auto ctx = Authorized(token);
  auto reader = stub.PlanTask(ctx.get(), req);
  PlanResult out;
  codec::PlanAssembler assembler;
  v1::PlanChunk chunk;
  while (reader->Read(&chunk)) {
    if (chunk.has_header()) out.header = chunk.header();
    assembler.Add(chunk);
  }
  const grpc::Status status = reader->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  if (!status.ok()) return out;
  out.plan = assembler.Finish();
  // One TrajectoryPoint per point (with the velocities readers derive) for the comparisons below.
  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> points;
  codec::AppendPoints(out.plan.columns(), out.plan.header().segments(), &points);
  out.points.assign(points.begin(), points.end());
  return out;
}

// PlanTask with explicit goals (planned on the RPC thread, written from one arena).
PlanResult PlanExplicit(v1::SkillService::Stub& stub, const std::string& token, const learning::TaskPoints& points,
                        double dt) {
  v1::PlanTaskRequest req;
  req.set_task("pegs");
  req.set_skill("peg-in-hole");
  req.set_dt(dt);
  for (const auto& [pick, place] : points.operations) {
    v1::ExplicitGoal* g = req.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = codec::ToVector3(pick);
    *g->mutable_place() = codec::ToVector3(place);
  }
  auto ctx = Authorized(token);
  auto reader = stub.PlanTask(ctx.get(), req);
  PlanResult out;
  codec::PlanAssembler assembler;
  v1::PlanChunk chunk;
  int messages = 0;
  while (reader->Read(&chunk)) {
    ++messages;
    if (chunk.has_header()) out.header = chunk.header();
    assembler.Add(chunk);
  }
  const grpc::Status status = reader->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  if (!status.ok()) return out;
  // 16384 points per message at most: a longer plan comes in several.
  EXPECT_EQ(messages, static_cast<int>((out.header.points() + 16383) / 16384));
  const v1::Plan plan = assembler.Finish();
  // One TrajectoryPoint per point (with the velocities readers derive) for the comparisons below.
  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> points;
  codec::AppendPoints(plan.columns(), plan.header().segments(), &points);
  out.points.assign(points.begin(), points.end());
  return out;
}

// The largest difference between a plan's points and the library's trajectory, m (and times within 1e-9 s, and
// velocities within 1e-6 m/s of the central differences of the library's positions: the wire carries none).
double WorstDifference(const PlanResult& plan, const learning::TaskTrajectory& direct) {
  double worst = 0.0;
  const auto& tr = direct.trajectory;
  const Eigen::Index n = tr.size();
  EXPECT_EQ(static_cast<Eigen::Index>(plan.points.size()), n);
  for (std::size_t i = 0; i < plan.points.size() && static_cast<Eigen::Index>(i) < n; ++i) {
    const auto& p = plan.points[i].position();
    const auto row = static_cast<Eigen::Index>(i);
    worst = std::max(worst, (Eigen::Vector3d(p.x(), p.y(), p.z()) - tr.x.row(row).transpose()).cwiseAbs().maxCoeff());
    EXPECT_NEAR(plan.points[i].t(), tr.t(row), 1e-9);
    const Eigen::Index a = std::max<Eigen::Index>(0, row - 1), b = std::min<Eigen::Index>(n - 1, row + 1);
    const Eigen::Vector3d v = b > a ? Eigen::Vector3d((tr.x.row(b) - tr.x.row(a)).transpose() / (tr.t(b) - tr.t(a)))
                                    : Eigen::Vector3d::Zero();
    const auto& got = plan.points[i].velocity();
    EXPECT_LE((Eigen::Vector3d(got.x(), got.y(), got.z()) - v).cwiseAbs().maxCoeff(), 1e-6) << "point " << i;
  }
  return worst;
}

class EndToEndTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name()); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(EndToEndTest, PlansThroughTheServerEqualTheLibrarysAndSurviveExportAndImport) {
  std::vector<std::unique_ptr<ServerProcess>> replicas;
  replicas.push_back(std::make_unique<ServerProcess>(dir_ / "a"));
  ServerProcess& server = *replicas.front();
  if (testing::OnPostgres()) {
    for (const char* name : {"a2", "a3"}) {
      std::filesystem::create_directories(dir_ / name);
      std::filesystem::copy_file(dir_ / "a" / "postgres.dsn", dir_ / name / "postgres.dsn");
      replicas.push_back(std::make_unique<ServerProcess>(dir_ / name));
    }
  }
  std::size_t step = 0;
  const auto next_replica = [&] { return replicas[step++ % replicas.size()]->Stub(); };
  auto stub = server.Stub();
  const std::string token = server.operator_token();

  // Demonstrations, then the skill.
  const auto demos = sim::SimulateDemonstrations(10, 5);
  std::vector<learning::Trajectory> trajectories;
  for (const auto& d : demos) {
    trajectories.push_back(d.trajectory);
    stub = next_replica();
    const v1::DemonstrationInfo info = Upload(*stub, token, "peg-in-hole", d.trajectory);
    EXPECT_EQ(info.samples(), static_cast<std::uint32_t>(d.trajectory.size()));
  }
  {
    stub = next_replica();
    v1::LearnSkillRequest req;
    req.set_skill("peg-in-hole");
    auto ctx = Authorized(token);
    auto reader = stub->LearnSkill(ctx.get(), req);
    v1::LearnSkillEvent event;
    int progress = 0;
    bool learned = false;
    while (reader->Read(&event)) {
      progress += event.has_progress();
      learned = learned || event.has_skill();
    }
    const grpc::Status status = reader->Finish();
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_TRUE(learned);
    EXPECT_GE(progress, 2);
  }

  // Calibration and the task from the rendered keyframes.
  const learning::CameraCalibration calibration = Calibration();
  const sim::TopCamera camera(calibration);
  const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
  std::vector<std::string> keyframes;
  for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(Png(demonstration.Keyframe(k)));
  {
    stub = next_replica();
    v1::PutCalibrationRequest req;
    *req.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
    v1::Calibration resp;
    auto ctx = Authorized(token);
    const grpc::Status status = stub->PutCalibration(ctx.get(), req, &resp);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  {
    stub = next_replica();
    auto ctx = Authorized(token);
    v1::Task task;
    auto writer = stub->LearnTask(ctx.get(), &task);
    v1::LearnTaskRequest header;
    header.mutable_header()->set_task("pegs");
    header.mutable_header()->set_source(v1::LearnTaskHeader::SOURCE_KEYFRAMES);
    header.mutable_header()->set_keyframes(static_cast<std::uint32_t>(keyframes.size()));
    ASSERT_TRUE(writer->Write(header));
    for (std::size_t k = 0; k < keyframes.size(); ++k) {
      for (std::size_t at = 0; at < keyframes[k].size(); at += 1 << 20) {
        v1::LearnTaskRequest chunk;
        chunk.mutable_chunk()->set_index(static_cast<std::uint32_t>(k));
        chunk.mutable_chunk()->set_data(keyframes[k].substr(at, 1 << 20));
        chunk.mutable_chunk()->set_last(at + (1 << 20) >= keyframes[k].size());
        ASSERT_TRUE(writer->Write(chunk));
      }
    }
    writer->WritesDone();
    const grpc::Status status = writer->Finish();
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(task.operations_size(), 4);
  }

  // The same computed directly by the library, from the same inputs.
  const learning::SkillModel skill = learning::LearnSkill(trajectories, {}, {});
  std::vector<cv::Mat> decoded;
  for (const std::string& k : keyframes) decoded.push_back(learning::DecodeImage(std::vector<std::uint8_t>(k.begin(), k.end()), "k"));
  const learning::GoalGeneraliser generaliser(learning::LearnGoals(decoded, {}, calibration));
  const double dt = 1.0 / 50.0;

  std::vector<PlanResult> first;
  for (int e = 1; e <= 6; ++e) {
    const std::string image = Png(camera.Render(sim::ExperimentScene(e, 1)));
    stub = next_replica();
    const PlanResult plan = Plan(*stub, token, image, dt);
    first.push_back(plan);

    const auto goals = generaliser.Generalise(learning::DecodeImage(std::vector<std::uint8_t>(image.begin(), image.end()), "i"),
                                              calibration);
    learning::TaskPoints points;
    points.initial = generaliser.task().params.initial_point;
    points.final_point = generaliser.task().params.final_point;
    points.approach_clearance_m = generaliser.task().params.approach_clearance_m;  // as the server plans
    for (const auto& g : goals) points.operations.emplace_back(g.pick.point, g.place.point);
    const learning::TaskTrajectory direct = learning::GenerateTask(skill, points, dt);
    ASSERT_EQ(plan.points.size(), static_cast<std::size_t>(direct.trajectory.size())) << "experiment " << e;
    EXPECT_LE(WorstDifference(plan, direct), 1e-9) << "experiment " << e;
    EXPECT_EQ(plan.header.gripper_events_size(), 8) << "experiment " << e;
    // Each point carries its phase's operation and phase; a phase's first row (the previous one's last) stays
    // with the previous phase.
    Eigen::Index row = 0;
    for (const learning::TaskSegment& s : direct.segments) {
      for (; row <= s.last_row; ++row) {
        const v1::TrajectoryPoint& p = plan.points[static_cast<std::size_t>(row)];
        ASSERT_EQ(p.operation(), static_cast<std::uint32_t>(s.operation)) << "experiment " << e << ", point " << row;
        ASSERT_EQ(static_cast<int>(p.phase()), static_cast<int>(s.phase) + 1) << "experiment " << e << ", point " << row;
      }
    }
  }

  // Issue 16: experiment 1's image, stored, through planning::PlanTask; and explicit goals' header carries the
  // yaws the plan used.
  {
    const std::string image = Png(camera.Render(sim::ExperimentScene(1, 1)));
    v1::PlanTaskRequest req;
    req.set_task("pegs");
    req.set_skill("peg-in-hole");
    req.set_image(image);
    req.set_dt(dt);
    req.set_store(true);
    const PlanResult plan = PlanWith(*stub, token, req);
    const auto goals = generaliser.Generalise(
        learning::DecodeImage(std::vector<std::uint8_t>(image.begin(), image.end()), "i"), calibration);
    ASSERT_EQ(goals.size(), 4u);
    EXPECT_EQ(plan.header.arm_checks_size(), 4);
    EXPECT_FALSE(plan.header.plan_id().empty());
    // Stored as streamed: the library's record (read beside the running server) is the stream's header and
    // columns, the same bytes (so every double to the last bit), each gripper event at its point.
    {
      const v1::Plan stored = OpenLibraryOf(server.data_dir())->plans().Get(plan.header.plan_id());
      EXPECT_EQ(stored.header().SerializeAsString(), plan.plan.header().SerializeAsString());
      EXPECT_EQ(stored.columns().SerializeAsString(), plan.plan.columns().SerializeAsString());
      EXPECT_EQ(stored.columns().t_size(), static_cast<int>(plan.header.points()));
      EXPECT_EQ(stored.points_size(), 0);
      EXPECT_TRUE(stored.id().empty());
      EXPECT_FALSE(stored.created_at().empty());
      ASSERT_GE(stored.header().gripper_events_size(), 2);
      for (const v1::GripperEvent& e : stored.header().gripper_events()) {
        ASSERT_TRUE(e.has_point());
        ASSERT_LT(e.point(), static_cast<std::uint32_t>(stored.columns().t_size()));
        EXPECT_EQ(stored.columns().t(static_cast<int>(e.point())), e.t()) << "the event's time is its point's";
      }
    }

    // Explicit goals: the header's goals carry the yaws the plan used (pick, and pick + the carrying turn).
    v1::PlanTaskRequest given;
    given.set_task("pegs");
    given.set_skill("peg-in-hole");
    given.set_dt(dt);
    v1::ExplicitGoal* g = given.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = codec::ToVector3(goals[0].pick.point);
    *g->mutable_place() = codec::ToVector3(goals[0].place.point);
    g->set_pick_yaw_rad(0.3);
    g->set_gripper_rotation_rad(0.2);
    const PlanResult yawed = PlanWith(*stub, token, given);
    ASSERT_EQ(yawed.header.goals().operations_size(), 1);
    EXPECT_DOUBLE_EQ(yawed.header.goals().operations(0).pick_yaw_rad(), 0.3);
    EXPECT_DOUBLE_EQ(yawed.header.goals().operations(0).place_yaw_rad(), 0.5);
    EXPECT_DOUBLE_EQ(yawed.header.goals().operations(0).gripper_rotation_rad(), 0.2);
  }

  // Explicit goals: experiment 6's eight picks and places, twice over, at 400 Hz (more points than one
  // message holds).
  {
    const std::string image = Png(camera.Render(sim::ExperimentScene(6, 1)));
    const auto goals = generaliser.Generalise(
        learning::DecodeImage(std::vector<std::uint8_t>(image.begin(), image.end()), "i"), calibration);
    learning::TaskPoints points;
    points.initial = generaliser.task().params.initial_point;
    points.final_point = generaliser.task().params.final_point;
    points.approach_clearance_m = generaliser.task().params.approach_clearance_m;
    for (int round = 0; round < 2; ++round) {
      for (const auto& g : goals) points.operations.emplace_back(g.pick.point, g.place.point);
    }
    const double fine = 0.0025;
    const PlanResult plan = PlanExplicit(*stub, token, points, fine);
    const learning::TaskTrajectory direct = learning::GenerateTask(skill, points, fine);
    ASSERT_EQ(plan.points.size(), static_cast<std::size_t>(direct.trajectory.size()));
    EXPECT_GT(plan.points.size(), 16384u);
    EXPECT_LE(WorstDifference(plan, direct), 1e-9);
    EXPECT_EQ(plan.header.goals().operations_size(), 2 * static_cast<int>(goals.size()));
  }

  // Export both, import into a fresh server, plan again: identical.
  std::string skill_json, task_json;
  {
    v1::GetSkillRequest req;
    req.set_skill("peg-in-hole");
    v1::ExportResponse resp;
    auto ctx = Authorized(token);
    ASSERT_TRUE(stub->ExportSkill(ctx.get(), req, &resp).ok());
    skill_json = resp.json();
    v1::GetTaskRequest treq;
    treq.set_task("pegs");
    auto ctx2 = Authorized(token);
    ASSERT_TRUE(stub->ExportTask(ctx2.get(), treq, &resp).ok());
    task_json = resp.json();
  }
  v1::Calibration stored_calibration;
  {
    v1::GetCalibrationRequest req;
    auto ctx = Authorized(token);
    ASSERT_TRUE(stub->GetCalibration(ctx.get(), req, &stored_calibration).ok());
  }
  stub.reset();
  for (auto& replica : replicas) replica->Stop();

  ServerProcess fresh(dir_ / "b", testing::OnPostgres() ? "--storage-engine sqlite" : "");
  auto stub2 = fresh.Stub();
  const std::string token2 = fresh.operator_token();
  {
    v1::ImportSkillRequest req;
    req.set_json(skill_json);
    v1::Skill resp;
    auto ctx = Authorized(token2);
    const grpc::Status status = stub2->ImportSkill(ctx.get(), req, &resp);
    ASSERT_TRUE(status.ok()) << status.error_message();
    v1::ImportTaskRequest treq;
    treq.set_json(task_json);
    v1::Task tresp;
    auto ctx2 = Authorized(token2);
    const grpc::Status tstatus = stub2->ImportTask(ctx2.get(), treq, &tresp);
    ASSERT_TRUE(tstatus.ok()) << tstatus.error_message();
    v1::PutCalibrationRequest creq;
    *creq.mutable_calibration() = stored_calibration;
    v1::Calibration cresp;
    auto ctx3 = Authorized(token2);
    ASSERT_TRUE(stub2->PutCalibration(ctx3.get(), creq, &cresp).ok());
  }
  for (int e = 1; e <= 6; ++e) {
    const std::string image = Png(camera.Render(sim::ExperimentScene(e, 1)));
    const PlanResult again = Plan(*stub2, token2, image, dt);
    ASSERT_EQ(again.points.size(), first[e - 1].points.size());
    for (std::size_t i = 0; i < again.points.size(); ++i) {
      ASSERT_EQ(again.points[i].SerializeAsString(), first[e - 1].points[i].SerializeAsString())
          << "experiment " << e << " point " << i;
    }
  }
}

}  // namespace
}  // namespace skill
