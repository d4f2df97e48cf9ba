// The improved VSL algorithm end to end on the simulated top camera (paper 2.5 and Figure 9): goals learned from
// the keyframes of one rendered demonstration, then found in the six experiments and in seeded random scenes,
// checked against the renderer's ground truth.
#include <cmath>
#include <memory>

#include <gtest/gtest.h>

#include "vision/camera.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/top_camera.h"
#include "tests/test_util.h"

namespace skill::sim {
namespace {

// The acceptance bars of the goal-configuration issue.
constexpr double kPixelBar = 1.0;     // px
constexpr double kPointBar = 0.001;   // m
constexpr double kRotationBar = 1.0 * 3.14159265358979323846 / 180.0;

learning::CameraCalibration Calibration() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

// The difference of two yaws of a square, modulo a quarter turn, rad (NaN compares as a failure).
double QuarterTurnError(double yaw, double truth) {
  const double e = std::abs(learning::FoldQuarterTurn(yaw - truth));
  return std::isfinite(e) ? e : 1e9;
}

class GoalExperimentsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    calibration_ = std::make_unique<learning::CameraCalibration>(Calibration());
    camera_ = std::make_unique<TopCamera>(*calibration_);
    const CellScene initial = DemonstrationScene(1);
    demonstration_ = std::make_unique<Demonstration>(*camera_, initial);
    demo_truth_ = std::make_unique<SceneTruth>(demonstration_->Truth());
    std::vector<cv::Mat> keyframes;
    for (int k = 0; k < demonstration_->keyframe_count(); ++k) keyframes.push_back(demonstration_->Keyframe(k));
    task_ = std::make_unique<learning::TaskModel>(learning::LearnGoals(keyframes, {}, *calibration_));
    generaliser_ = std::make_unique<learning::GoalGeneraliser>(*task_);
  }
  static void TearDownTestSuite() {
    generaliser_.reset();
    task_.reset();
    demo_truth_.reset();
    demonstration_.reset();
    camera_.reset();
    calibration_.reset();
  }

  // Generalises to `scene` and checks every goal against its truth; returns the worst pixel error.
  static double CheckScene(const CellScene& scene, const std::string& label) {
    const SceneTruth truth = ComputeTruth(scene, *calibration_);
    const cv::Mat image = camera_->Render(scene);
    const std::vector<learning::OperationGoals> goals = generaliser_->Generalise(image, *calibration_);
    EXPECT_EQ(goals.size(), truth.operations.size()) << label;
    const learning::GoalLearningParams& p = task_->params;
    double worst = 0.0;
    for (std::size_t i = 0; i < goals.size() && i < truth.operations.size(); ++i) {
      const learning::OperationGoals& g = goals[i];
      const OperationTruth& t = truth.operations[i];
      const OperationTruth& demo = demo_truth_->operations[i];
      const std::string where = label + ", operation " + std::to_string(i + 1);
      EXPECT_TRUE(g.pick.found) << where << " pick: " << g.pick.rejection;
      EXPECT_TRUE(g.place.found) << where << " place: " << g.place.rejection;
      if (!g.pick.found || !g.place.found) continue;
      const double pick_px = (Eigen::Vector2d(g.pick.pixel.x, g.pick.pixel.y) - t.pick_pixel).norm();
      const double place_px = (Eigen::Vector2d(g.place.pixel.x, g.place.pixel.y) - t.place_pixel).norm();
      EXPECT_LE(pick_px, kPixelBar) << where << " pick pixel";
      EXPECT_LE(place_px, kPixelBar) << where << " place pixel";
      EXPECT_LE((g.pick.point - p.pick_offset - t.pick_point).norm(), kPointBar) << where << " pick point";
      EXPECT_LE((g.place.point - p.peg_offset - t.place_point).norm(), kPointBar) << where << " place point";
      EXPECT_LE(std::abs(WrapAngle(g.pick.rotation_rad - (t.pick_yaw - demo.pick_yaw))), kRotationBar)
          << where << " pick rotation " << g.pick.rotation_rad;
      EXPECT_LE(std::abs(WrapAngle(g.place.rotation_rad - (t.place_yaw - demo.place_yaw))), kRotationBar)
          << where << " place rotation " << g.place.rotation_rad;
      // The R axis turns the object from its yaw at the pick to the seated yaw.
      EXPECT_LE(std::abs(WrapAngle(g.gripper_rotation_rad - (t.place_yaw - t.pick_yaw))), 2 * kRotationBar)
          << where << " gripper rotation";
      // The absolute yaws the gripper aligns with, modulo a quarter turn.
      EXPECT_LE(QuarterTurnError(g.pick_yaw_rad, t.pick_yaw), kRotationBar) << where << " pick yaw " << g.pick_yaw_rad;
      EXPECT_LE(QuarterTurnError(g.place_yaw_rad, t.place_yaw), kRotationBar) << where << " place yaw " << g.place_yaw_rad;
      worst = std::max({worst, pick_px, place_px});
    }
    return worst;
  }

  static std::unique_ptr<learning::CameraCalibration> calibration_;
  static std::unique_ptr<TopCamera> camera_;
  static std::unique_ptr<Demonstration> demonstration_;
  static std::unique_ptr<SceneTruth> demo_truth_;
  static std::unique_ptr<learning::TaskModel> task_;
  static std::unique_ptr<learning::GoalGeneraliser> generaliser_;
};

std::unique_ptr<learning::CameraCalibration> GoalExperimentsTest::calibration_;
std::unique_ptr<TopCamera> GoalExperimentsTest::camera_;
std::unique_ptr<Demonstration> GoalExperimentsTest::demonstration_;
std::unique_ptr<SceneTruth> GoalExperimentsTest::demo_truth_;
std::unique_ptr<learning::TaskModel> GoalExperimentsTest::task_;
std::unique_ptr<learning::GoalGeneraliser> GoalExperimentsTest::generaliser_;

TEST_F(GoalExperimentsTest, LearnsTheDemonstrationsCentresToAFractionOfAPixel) {
  // Verifies that the change centres of the rendered keyframes lie on the true pick and place pixels.
  ASSERT_EQ(task_->operations.size(), demo_truth_->operations.size());
  for (std::size_t i = 0; i < task_->operations.size(); ++i) {
    const learning::LearnedOperation& op = task_->operations[i];
    const OperationTruth& t = demo_truth_->operations[i];
    EXPECT_LE((Eigen::Vector2d(op.pick_px.x, op.pick_px.y) - t.pick_pixel).norm(), 0.5) << "operation " << i + 1;
    EXPECT_LE((Eigen::Vector2d(op.place_px.x, op.place_px.y) - t.place_pixel).norm(), 0.5) << "operation " << i + 1;
    // The demonstrator turned each peg from its yaw on the table to the base's.
    EXPECT_LE(std::abs(WrapAngle(op.transport_rotation_rad - (t.place_yaw - t.pick_yaw))), kRotationBar)
        << "operation " << i + 1;
    // The pegs' and the base's own yaws, from the change regions' sides (what the gripper aligns with).
    EXPECT_LE(QuarterTurnError(op.pick_yaw_rad, t.pick_yaw), 0.5 * kRotationBar)
        << "operation " << i + 1 << " pick yaw " << op.pick_yaw_rad << " truth " << t.pick_yaw;
    EXPECT_LE(QuarterTurnError(op.place_yaw_rad, t.place_yaw), kRotationBar)
        << "operation " << i + 1 << " place yaw " << op.place_yaw_rad << " truth " << t.place_yaw;
  }
}

TEST_F(GoalExperimentsTest, FindsEveryGoalOfTheSixExperimentsWithinAPixelAndAMillimetre) {
  // Verifies acceptance item 1: in each of the paper's six experiments every pick and place centre within 1 px of
  // the truth and every 3D point within 1 mm (and the in-plane rotations within 1 degree).
  for (int e = 1; e <= 6; ++e) {
    const double worst = CheckScene(ExperimentScene(e, 1), "experiment " + std::to_string(e));
    RecordProperty("experiment_" + std::to_string(e) + "_worst_px", std::to_string(worst));
  }
}

TEST_F(GoalExperimentsTest, FindsEveryGoalInSeededRandomScenes) {
  // Verifies the same bars on random valid layouts (SKILL_PROPERTY_COUNT scenes from SKILL_PROPERTY_SEED).
  const int count = testing::PropertyCount(3);
  const std::uint64_t seed = testing::PropertySeed(11);
  for (int k = 0; k < count; ++k) CheckScene(RandomScene(seed + k), "random scene " + std::to_string(seed + k));
}

}  // namespace
}  // namespace skill::sim
