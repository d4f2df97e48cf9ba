// Goals in the photographic style (sim::SceneStyle::kPhoto) where the feature match alone is too weak: the
// coarse-to-fine refinement of a weak pick match (a few inliers, then ECC on the object's appearance).
#include <cmath>
#include <cstdint>
#include <vector>

#include <gtest/gtest.h>

#include "core/angles.h"
#include "vision/camera.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/top_camera.h"

namespace skill::learning {
namespace {

// A task learned from photo seed `seed`'s demonstration keyframes, with the demonstration's truth.
struct PhotoTask {
  TaskModel task;
  sim::SceneTruth demo_truth;
};

const sim::CameraLook& PhotoLook() {
  static const sim::CameraLook look{sim::SceneStyle::kPhoto, 1u << 3};
  return look;
}

PhotoTask LearnPhotoTask(std::uint64_t seed) {
  const CameraCalibration nominal = sim::SimulatedCameraCalibration();
  const sim::TopCamera camera(nominal, PhotoLook());
  const sim::PhotoShot demo_shot = sim::PhotoDemonstrationShot(seed, nominal);
  sim::DemonstrationOptions options;
  options.seed = seed;
  options.faults = demo_shot.faults;
  options.keyframe_gain_spread = 0.0;
  const sim::Demonstration demonstration(camera, demo_shot.scene, sim::DefaultTask(), options);
  std::vector<cv::Mat> keyframes;
  for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
  // The default change threshold: automatic (GoalLearningParams::change_threshold).
  return {LearnGoals(keyframes, {}, nominal), demonstration.Truth()};
}

// Verifies that every object's yaw, where it stood and where it was seated, is learned from the photographic
// demonstration within a degree (a 2 mm clearance on a 50 mm peg leaves about 1.1 deg at half the clearance).
// Photo seed 1 has both cases that were off: the plain peg (no features: its turn while carrying unknown, and the
// seated yaw was the mean of its pick yaw and its seated region's, 2.4 deg off) and the orange slice (its seated
// region lost part of the top; its few matches turned it 1.8 deg wrong, so 1.6 deg off).
TEST(PhotoGoalsTest, EveryPickAndSeatedYawOfThePhotographicDemonstrationIsLearnedWithinADegree) {
  const PhotoTask learned = LearnPhotoTask(1);
  ASSERT_EQ(learned.task.operations.size(), learned.demo_truth.operations.size());
  constexpr double kBar = 1.0 * core::kPi / 180.0;
  for (std::size_t i = 0; i < learned.task.operations.size(); ++i) {
    const LearnedOperation& op = learned.task.operations[i];
    const sim::OperationTruth& t = learned.demo_truth.operations[i];
    EXPECT_LE(std::abs(FoldQuarterTurn(op.pick_yaw_rad - t.pick_yaw)), kBar) << "operation " << i + 1 << " pick yaw";
    EXPECT_LE(std::abs(FoldQuarterTurn(op.place_yaw_rad - t.place_yaw)), kBar) << "operation " << i + 1 << " seated yaw";
    EXPECT_LE(std::abs(FoldQuarterTurn(op.transport_rotation_rad - (t.place_yaw - t.pick_yaw))), kBar)
        << "operation " << i + 1 << " turn while carrying";
  }
}

// Verifies that a weak pick match turned more than a quarter turn is refined and found at the truth. Photo seed
// 2, experiment 6: the orange slice's pick has 7 feature inliers (< 8), at the right place and turned 130 deg;
// OpenCV's Euclidean ECC folds a start beyond +-90 deg (its angle is asin of the warp's sine), so before the
// template was turned by whole quarter turns this pick was refused ("too few inliers: 7 < 8").
TEST(PhotoGoalsTest, AWeakPickMatchTurnedMoreThanAQuarterTurnIsRefinedToTheTruth) {
  constexpr std::uint64_t kSeed = 2;
  const CameraCalibration nominal = sim::SimulatedCameraCalibration();
  const PhotoTask learned = LearnPhotoTask(kSeed);
  const TaskModel& task = learned.task;
  const sim::SceneTruth& demo_truth = learned.demo_truth;
  const sim::PhotoShot shot = sim::PhotoShotOf(sim::ExperimentScene(6, kSeed), sim::ExperimentShotSeed(6, kSeed), nominal);
  const sim::TopCamera shot_camera(shot.calibration, PhotoLook());
  const cv::Mat image = shot_camera.Render(shot.scene, shot.faults);
  const sim::SceneTruth truth = sim::ComputeTruth(shot.scene, shot.calibration);
  const std::vector<OperationGoals> goals = GoalGeneraliser(task).Generalise(image, shot.calibration);
  ASSERT_EQ(goals.size(), 4u);

  const GoalResult& pick = goals[1].pick;  // operation 2: the orange slice
  ASSERT_TRUE(pick.found) << pick.rejection;
  EXPECT_EQ(pick.method, "features+ecc");
  EXPECT_LT(pick.inliers, 8);  // still the weak match this test is about
  const sim::OperationTruth& t = truth.operations[1];
  EXPECT_LE((Eigen::Vector2d(pick.pixel.x, pick.pixel.y) - t.pick_pixel).norm(), 0.5);
  const double turn = t.pick_yaw - demo_truth.operations[1].pick_yaw;
  EXPECT_GT(std::abs(core::WrapAngle(turn)), core::kPi / 2.0) << "the scene no longer turns the slice far enough";
  EXPECT_LE(std::abs(core::WrapAngle(pick.rotation_rad - turn)), 1.0 * core::kPi / 180.0) << pick.rotation_rad;
  // Every other goal of the scene is found as well.
  for (const OperationGoals& g : goals) {
    EXPECT_TRUE(g.pick.found) << "operation " << g.operation << " pick: " << g.pick.rejection;
    EXPECT_TRUE(g.place.found) << "operation " << g.operation << " place: " << g.place.rejection;
  }
}

// Verifies that a pick with too few feature matches for a homography of its own (fewer than min_inliers) is still
// refined from the weak homography of those matches and found at the truth. Photo seed 7, experiment 2: the orange
// slice's pick has 7 matches (< 8); before MatchParams::min_weak_matches no homography was fitted to them, so the
// ECC refinement had no start and the pick was refused ("too few matches: 7 < 8"), the one goal of 48 missing.
TEST(PhotoGoalsTest, APickWithTooFewMatchesIsRefinedFromTheirWeakHomography) {
  constexpr std::uint64_t kSeed = 7;
  const CameraCalibration nominal = sim::SimulatedCameraCalibration();
  const PhotoTask learned = LearnPhotoTask(kSeed);
  const sim::PhotoShot shot = sim::PhotoShotOf(sim::ExperimentScene(2, kSeed), sim::ExperimentShotSeed(2, kSeed), nominal);
  const cv::Mat image = sim::TopCamera(shot.calibration, PhotoLook()).Render(shot.scene, shot.faults);
  const sim::SceneTruth truth = sim::ComputeTruth(shot.scene, shot.calibration);
  const std::vector<OperationGoals> goals = GoalGeneraliser(learned.task).Generalise(image, shot.calibration);
  ASSERT_EQ(goals.size(), 4u);

  const GoalResult& pick = goals[1].pick;  // operation 2: the orange slice
  ASSERT_TRUE(pick.found) << pick.rejection;
  EXPECT_EQ(pick.method, "features+ecc");
  EXPECT_LT(pick.matches, 8);  // still the case this test is about: too few matches for min_inliers
  EXPECT_LE((Eigen::Vector2d(pick.pixel.x, pick.pixel.y) - truth.operations[1].pick_pixel).norm(), 0.5);

  // Without the weak homography it is the old refusal.
  GeneralisationParams no_weak;
  no_weak.match.min_weak_matches = 0;
  const std::vector<OperationGoals> refused = GoalGeneraliser(learned.task, no_weak).Generalise(image, shot.calibration);
  EXPECT_FALSE(refused[1].pick.found);
  EXPECT_NE(refused[1].pick.rejection.find("too few matches"), std::string::npos) << refused[1].pick.rejection;
}

}  // namespace
}  // namespace skill::learning
