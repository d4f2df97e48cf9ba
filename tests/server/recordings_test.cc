// Recordings through the server (issue 15): a multi-operation recording uploaded once and learned from as its
// operations, duplicates recognised by content, the up axis checked against the data, and the quality report
// stored with the skill.
#include <cmath>

#include <gtest/gtest.h>

#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

class RecordingsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    server_ = std::make_unique<ServerProcess>(dir_ / "data");
    stub_ = server_->Stub();
  }
  void TearDown() override {
    server_.reset();
    std::filesystem::remove_all(dir_);
  }

  grpc::Status Upload(const std::string& skill, const learning::Trajectory& tr, v1::DemonstrationInfo* info,
                      const Eigen::Vector3d* up = nullptr) {
    auto messages = testing::UploadMessages(skill, testing::ToSamples(tr), 200, skill + ".csv");
    if (up != nullptr) {
      messages.front().mutable_header()->mutable_up()->set_x(up->x());
      messages.front().mutable_header()->mutable_up()->set_y(up->y());
      messages.front().mutable_header()->mutable_up()->set_z(up->z());
    }
    return testing::Upload(*stub_, server_->operator_token(), messages, info);
  }

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<v1::SkillService::Stub> stub_;
};

// Verifies that one recording of five operations is stored as one demonstration that the server reports as
// five operations, that LearnSkill learns from its operations (each traced to the recording and its sample
// range in the report), and that the same content uploaded again is answered with the stored id and the
// duplicate flag, storing nothing and leaving the next learning unchanged.
TEST_F(RecordingsTest, MultiOperationRecordingLearnedAndDuplicateRecognised) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(5, 21);
  v1::DemonstrationInfo first;
  ASSERT_TRUE(Upload("assembly", rec.trajectory, &first).ok());
  EXPECT_FALSE(first.duplicate());
  EXPECT_EQ(first.operations(), 5u);
  EXPECT_EQ(first.content_sha256().size(), 64u);
  EXPECT_TRUE(first.warnings().empty()) << first.warnings(0);

  v1::Skill learned;
  const grpc::Status s = testing::LearnSkill(*stub_, server_->operator_token(), "assembly", &learned);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_EQ(learned.report().verdicts_size(), 5);
  int used = 0;
  for (const v1::DemonstrationVerdict& v : learned.report().verdicts()) {
    EXPECT_EQ(v.demonstration(), first.id());
    EXPECT_LT(v.first_sample(), v.last_sample());
    EXPECT_NE(v.source().find("operation"), std::string::npos) << v.source();
    used += v.used() ? 1 : 0;
  }
  EXPECT_GE(used, 4);
  EXPECT_EQ(learned.report().demonstrations(), static_cast<std::uint32_t>(used));

  v1::DemonstrationInfo again;
  ASSERT_TRUE(Upload("assembly", rec.trajectory, &again).ok());
  EXPECT_TRUE(again.duplicate());
  EXPECT_EQ(again.id(), first.id());
  v1::ListDemonstrationsRequest list;
  list.set_skill("assembly");
  v1::ListDemonstrationsResponse listed;
  ASSERT_TRUE(stub_->ListDemonstrations(Authorized(server_->operator_token()).get(), list, &listed).ok());
  EXPECT_EQ(listed.demonstrations_size(), 1);
  v1::Skill relearned;
  ASSERT_TRUE(testing::LearnSkill(*stub_, server_->operator_token(), "assembly", &relearned).ok());
  for (int p = 0; p < 3; ++p) {
    EXPECT_EQ(relearned.primitives(p).report().chosen_k(), learned.primitives(p).report().chosen_k());
  }
  // The same samples under another skill are that skill's own demonstration.
  v1::DemonstrationInfo other;
  ASSERT_TRUE(Upload("other", rec.trajectory, &other).ok());
  EXPECT_FALSE(other.duplicate());
  EXPECT_NE(other.id(), first.id());
}

// Verifies the clear answers of acceptance 4 on the server: a recording uploaded with the wrong up axis is
// stored with a warning naming the axis the data suggests; an up of (0,0,0), not known, is estimated from the
// data with a warning naming it; a single operation is one operation; a header up that is not finite is refused
// naming the field; a demonstration with a 20 cm tracking jump is left out
// of learning with its reason while learning goes on with the others.
TEST_F(RecordingsTest, WrongUpSingleOperationAndJump) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(4, 22);
  const Eigen::Vector3d sideways(1.0, 0.0, 0.0);
  v1::DemonstrationInfo info;
  ASSERT_TRUE(Upload("wrong-up", rec.trajectory, &info, &sideways).ok());
  ASSERT_FALSE(info.warnings().empty());
  EXPECT_NE(info.warnings(0).find("+z"), std::string::npos) << info.warnings(0);

  // An up of (0,0,0) is "not known": the server estimates it from the data's lifts, says so, and splits by it.
  const sim::SimulatedRecording other = sim::SimulateRecording(4, 24);
  const Eigen::Vector3d zero(0.0, 0.0, 0.0);
  ASSERT_TRUE(Upload("unknown-up", other.trajectory, &info, &zero).ok());
  EXPECT_EQ(info.operations(), 4u);
  ASSERT_FALSE(info.warnings().empty());
  EXPECT_NE(info.warnings(0).find("estimated from the data"), std::string::npos) << info.warnings(0);
  EXPECT_NE(info.warnings(0).find("about +z"), std::string::npos) << info.warnings(0);
  const Eigen::Vector3d not_finite(0.0, std::nan(""), 1.0);
  const grpc::Status refused = Upload("wrong-up", rec.trajectory, &info, &not_finite);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(refused.error_message().find("header.up"), std::string::npos) << refused.error_message();

  const std::vector<sim::SimulatedDemo> demos = sim::SimulateDemonstrations(4, 23);
  for (std::size_t k = 0; k < demos.size(); ++k) {
    learning::Trajectory tr = demos[k].trajectory;
    if (k == 2) {
      for (Eigen::Index i = tr.size() / 2; i < tr.size(); ++i) tr.x(i, 1) += 0.20;  // the tracker jumps 20 cm
    }
    ASSERT_TRUE(Upload("single", tr, &info).ok());
    EXPECT_EQ(info.operations(), 1u);
  }
  v1::Skill learned;
  const grpc::Status s = testing::LearnSkill(*stub_, server_->operator_token(), "single", &learned);
  ASSERT_TRUE(s.ok()) << s.error_message();
  ASSERT_EQ(learned.report().verdicts_size(), 4);
  EXPECT_FALSE(learned.report().verdicts(2).used());
  EXPECT_NE(learned.report().verdicts(2).reason().find("tracking jump"), std::string::npos)
      << learned.report().verdicts(2).reason();
  EXPECT_EQ(learned.report().demonstrations(), 3u);
}

}  // namespace
}  // namespace skill
