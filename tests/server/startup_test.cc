// skill-server's start-up: the first operator token, what it refuses to start with, and relearning with pinning.
#include <sys/stat.h>

#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "vision/camera.h"
#include "learning/skill_learner.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

struct RunResult {
  int exit_code;
  std::string err;
};

RunResult RunServer(const std::string& args, const std::filesystem::path& dir) {
  const std::string err = (dir / "err.txt").string();
  // Under `timeout`: a server that starts when it should have refused is stopped (exit 124), not waited for.
  const std::string cmd =
      "timeout 20 " + std::string(SKILL_BINARY_DIR) + "/server/skill-server " + args + " >/dev/null 2>" + err;
  const int status = std::system(cmd.c_str());
  std::ifstream f(err);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, std::string(std::istreambuf_iterator<char>(f), {})};
}

class StartupTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name()); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(StartupTest, CreatesTheFirstOperatorTokenReadableByItsOwnerOnly) {
  // Verifies that an empty data directory gets DIR/operator.token with mode 0600, that the token works, that a
  // restart keeps it (and writes no second one), and that the log says where it is.
  {
    ServerProcess server(dir_ / "data");
    struct stat st {};
    ASSERT_EQ(::stat((dir_ / "data" / "operator.token").c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600);
    auto stub = server.Stub();
    v1::ListSkillsResponse resp;
    auto ctx = Authorized(server.operator_token());
    EXPECT_TRUE(stub->ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp).ok());
  }
  std::ifstream log(dir_ / "data" / "server.log");
  const std::string text((std::istreambuf_iterator<char>(log)), {});
  EXPECT_NE(text.find("operator.token"), std::string::npos) << text;
  const std::string token = [&] {
    std::ifstream f(dir_ / "data" / "operator.token");
    std::string t;
    f >> t;
    return t;
  }();
  ServerProcess again(dir_ / "data");
  EXPECT_EQ(again.operator_token(), token);
  auto stub = again.Stub();
  v1::ListTokensResponse tokens;
  auto ctx = Authorized(token);
  ASSERT_TRUE(stub->ListTokens(ctx.get(), v1::ListTokensRequest(), &tokens).ok());
  EXPECT_EQ(tokens.tokens_size(), 1);
}

TEST_F(StartupTest, RefusesPlaintextOnTheNetworkAndABadConfigurationWithTheReason) {
  // Verifies exit status 2 and a message naming the problem for a non-loopback listen without TLS, an unknown
  // configuration key, and a configuration file that does not exist.
  const std::string data = " --data-dir " + (dir_ / "d").string();
  RunResult r = RunServer("--listen 0.0.0.0:0" + data, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not a loopback address and TLS is off"), std::string::npos) << r.err;

  const std::string config = (dir_ / "bad.yaml").string();
  std::ofstream(config) << "listen: 127.0.0.1:0\nlimitz:\n  max_samples: 5\n";
  r = RunServer("--config " + config + data, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown key 'limitz'"), std::string::npos) << r.err;

  r = RunServer("--config " + (dir_ / "none.yaml").string() + data, dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("none.yaml: cannot open"), std::string::npos) << r.err;
}

TEST_F(StartupTest, RefusesAPortAnotherServerListensOn) {
  // Verifies that a second server on the first one's address exits non-zero naming the address, instead of
  // sharing the port (gRPC's default SO_REUSEPORT), before it creates a data directory or a token (issue 18), and
  // that the first one still serves.
  ServerProcess first(dir_ / "first");
  const RunResult second = RunServer("--data-dir " + (dir_ / "second").string() + " --listen " + first.address(), dir_);
  EXPECT_EQ(second.exit_code, 2) << second.err;
  EXPECT_NE(second.err.find("listen " + first.address() + ": address already in use"), std::string::npos) << second.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "second")) << "the refused server created its data directory";
  auto stub = first.Stub();
  v1::ListSkillsResponse resp;
  auto ctx = Authorized(first.operator_token());
  EXPECT_TRUE(stub->ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp).ok());
}

TEST_F(StartupTest, RelearningAddsAVersionAndAPinnedVersionServes) {
  // Verifies that learning twice gives versions 1 and 2, that the latest serves, that PinSkill makes version 1 serve
  // and that unpinning restores the latest.
  ServerProcess server(dir_ / "data");
  auto stub = server.Stub();
  const std::string token = server.operator_token();
  for (const auto& d : sim::SimulateDemonstrations(3, 9)) {
    auto ctx = Authorized(token);
    v1::DemonstrationInfo info;
    auto writer = stub->UploadDemonstration(ctx.get(), &info);
    v1::UploadDemonstrationRequest header;
    header.mutable_header()->set_skill("s");
    header.mutable_header()->set_frame(v1::FRAME_BASE);
    writer->Write(header);
    v1::UploadDemonstrationRequest chunk;
    for (Eigen::Index i = 0; i < d.trajectory.size(); ++i) {
      chunk.mutable_samples()->add_t(d.trajectory.t(i));
      chunk.mutable_samples()->add_x(d.trajectory.x(i, 0));
      chunk.mutable_samples()->add_y(d.trajectory.x(i, 1));
      chunk.mutable_samples()->add_z(d.trajectory.x(i, 2));
    }
    writer->Write(chunk);
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
  }
  for (int round = 1; round <= 2; ++round) {
    v1::LearnSkillRequest req;
    req.set_skill("s");
    auto ctx = Authorized(token);
    auto reader = stub->LearnSkill(ctx.get(), req);
    v1::LearnSkillEvent e;
    std::uint32_t version = 0;
    while (reader->Read(&e)) {
      if (e.has_skill()) version = e.skill().version();
    }
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_EQ(version, static_cast<std::uint32_t>(round));
  }
  const auto served = [&] {
    v1::GetSkillRequest req;
    req.set_skill("s");
    v1::Skill skill;
    auto ctx = Authorized(token);
    EXPECT_TRUE(stub->GetSkill(ctx.get(), req, &skill).ok());
    return skill.version();
  };
  EXPECT_EQ(served(), 2u);
  v1::PinRequest pin;
  pin.set_name("s");
  pin.set_version(1);
  v1::SkillSummary summary;
  auto ctx = Authorized(token);
  ASSERT_TRUE(stub->PinSkill(ctx.get(), pin, &summary).ok());
  EXPECT_EQ(summary.pinned_version(), 1u);
  EXPECT_EQ(served(), 1u);
  pin.set_version(0);
  auto ctx2 = Authorized(token);
  ASSERT_TRUE(stub->PinSkill(ctx2.get(), pin, &summary).ok());
  EXPECT_EQ(served(), 2u);
  pin.set_version(7);
  auto ctx3 = Authorized(token);
  const grpc::Status status = stub->PinSkill(ctx3.get(), pin, &summary);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND) << status.error_message();
}

TEST_F(StartupTest, LearnsCameraFrameDemonstrationsThroughTheStoredCalibration) {
  // Verifies paper 2.1's first step on the server: demonstrations uploaded in the camera frame are mapped into the
  // base frame with base_T_camera before learning (the same skill as from base-frame uploads, to 1e-6 m), and
  // learning them without a stored calibration is a FAILED_PRECONDITION naming the demonstration.
  ServerProcess server(dir_ / "data");
  auto stub = server.Stub();
  const std::string token = server.operator_token();
  learning::CameraCalibration calibration = sim::TopDownKinectCalibration();
  const auto demos = sim::SimulateDemonstrations(3, 4);
  const auto upload = [&](const std::string& skill, const learning::Trajectory& tr, v1::Frame frame) {
    auto ctx = Authorized(token);
    v1::DemonstrationInfo info;
    auto writer = stub->UploadDemonstration(ctx.get(), &info);
    v1::UploadDemonstrationRequest header;
    header.mutable_header()->set_skill(skill);
    header.mutable_header()->set_frame(frame);
    writer->Write(header);
    v1::UploadDemonstrationRequest chunk;
    for (Eigen::Index i = 0; i < tr.size(); ++i) {
      Eigen::Vector3d p = tr.x.row(i).transpose();
      if (frame == v1::FRAME_CAMERA) p = calibration.base_T_camera.inverse() * p;
      chunk.mutable_samples()->add_t(tr.t(i));
      chunk.mutable_samples()->add_x(p.x());
      chunk.mutable_samples()->add_y(p.y());
      chunk.mutable_samples()->add_z(p.z());
    }
    writer->Write(chunk);
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
  };
  for (const auto& d : demos) {
    upload("base", d.trajectory, v1::FRAME_BASE);
    upload("camera", d.trajectory, v1::FRAME_CAMERA);
  }
  const auto learn = [&](const std::string& skill, v1::Skill* out) {
    v1::LearnSkillRequest req;
    req.set_skill(skill);
    auto ctx = Authorized(token);
    auto reader = stub->LearnSkill(ctx.get(), req);
    v1::LearnSkillEvent e;
    while (reader->Read(&e)) {
      if (e.has_skill()) *out = e.skill();
    }
    return reader->Finish();
  };
  v1::Skill skill;
  grpc::Status status = learn("camera", &skill);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();
  EXPECT_NE(status.error_message().find("camera frame"), std::string::npos) << status.error_message();

  v1::PutCalibrationRequest put;
  *put.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
  v1::Calibration stored;
  auto ctx = Authorized(token);
  ASSERT_TRUE(stub->PutCalibration(ctx.get(), put, &stored).ok());
  v1::Skill from_camera, from_base;
  ASSERT_TRUE(learn("camera", &from_camera).ok());
  ASSERT_TRUE(learn("base", &from_base).ok());
  const learning::SkillModel a = codec::DecodeSkill(from_camera), b = codec::DecodeSkill(from_base);
  const Eigen::Vector3d start(0.15, -0.3, 0.15), goal(0.3, -0.14, 0.03);
  const learning::Trajectory ra = learning::GeneratePhase(a, learning::Phase::kApproachPick, start, goal, 0.02);
  const learning::Trajectory rb = learning::GeneratePhase(b, learning::Phase::kApproachPick, start, goal, 0.02);
  ASSERT_EQ(ra.size(), rb.size());
  EXPECT_LE((ra.x - rb.x).cwiseAbs().maxCoeff(), 1e-6);
}

}  // namespace
}  // namespace skill
