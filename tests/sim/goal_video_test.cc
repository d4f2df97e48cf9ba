// Keyframes extracted from the rendered demonstration video (beyond the paper): the hand's pauses are not taken
// for keyframes, and the goals learned from the extracted keyframes match those from the rendered ones.
#include <gtest/gtest.h>

#include "vision/camera.h"
#include "vision/keyframes.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/top_camera.h"

namespace skill::sim {
namespace {

TEST(GoalVideoTest, ExtractsHandFreeKeyframesAndLearnsTheSameGoals) {
  // Verifies that static-scene detection on the video yields 2 * 4 + 1 keyframes, rejects the scenes where the
  // hand rests on a peg, and that the goals learned from them lie within half a pixel of the truth.
  learning::CameraCalibration calibration = sim::SimulatedCameraCalibration();
  const TopCamera camera(calibration);
  Demonstration demonstration(camera, DemonstrationScene(1));
  learning::KeyframeExtractor extractor;
  for (int i = 0; i < demonstration.frame_count(); ++i) extractor.Add(demonstration.Frame(i));
  const learning::ExtractedKeyframes extracted = extractor.Finish();
  ASSERT_EQ(extracted.keyframes.size(), 9u);
  EXPECT_GE(extracted.hand_scenes, 1) << "the hand's grasp and release pauses are static scenes to reject";
  for (std::size_t k = 0; k < extracted.frame_indices.size(); ++k) {
    const VideoFrameTruth& frame = demonstration.frames()[extracted.frame_indices[k]];
    EXPECT_FALSE(frame.hand_visible) << "keyframe " << k << " taken from frame " << frame.index << " shows the hand";
  }
  const learning::TaskModel task = learning::LearnGoals(extracted.keyframes, {}, calibration);
  const SceneTruth truth = demonstration.Truth();
  ASSERT_EQ(task.operations.size(), truth.operations.size());
  for (std::size_t i = 0; i < task.operations.size(); ++i) {
    const learning::LearnedOperation& op = task.operations[i];
    EXPECT_LE((Eigen::Vector2d(op.pick_px.x, op.pick_px.y) - truth.operations[i].pick_pixel).norm(), 0.5)
        << "operation " << i + 1;
    EXPECT_LE((Eigen::Vector2d(op.place_px.x, op.place_px.y) - truth.operations[i].place_pixel).norm(), 0.5)
        << "operation " << i + 1;
  }
}

}  // namespace
}  // namespace skill::sim
