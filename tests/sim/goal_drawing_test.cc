// The generalisation picture (vision/goal_drawing.h) on the simulated camera's images.
#include "vision/goal_drawing.h"

#include <gtest/gtest.h>

#include <memory>

#include <opencv2/imgproc.hpp>

#include "vision/camera.h"
#include "core/error.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/top_camera.h"

namespace skill::sim {
namespace {

TEST(GoalDrawingTest, ThePictureHasTheImagesSizeAndMarksEveryFoundCentre) {
  // Verifies the picture of experiment 6 (rendered): the image's size, every found centre's pixel in its pick or
  // place colour, and that the drawing changed the image elsewhere only where it draws (most pixels kept).
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  const TopCamera camera(c);
  const Demonstration demo(camera, DemonstrationScene(1));
  std::vector<cv::Mat> keyframes;
  for (int k = 0; k < demo.keyframe_count(); ++k) keyframes.push_back(demo.Keyframe(k));
  const learning::GoalGeneraliser generaliser(learning::LearnGoals(keyframes, {}, c));
  const cv::Mat image = camera.Render(ExperimentScene(6, 1));
  const auto goals = generaliser.Generalise(image, c);
  const cv::Mat picture = learning::DrawGeneralisation(image, generaliser.task(), goals);
  ASSERT_EQ(picture.size(), image.size());
  ASSERT_EQ(picture.type(), CV_8UC3);
  int found = 0;
  auto colour = [&](const cv::Point2d& p) { return picture.at<cv::Vec3b>(cvRound(p.y), cvRound(p.x)); };
  for (const learning::OperationGoals& g : goals) {
    if (g.pick.found) {
      ++found;
      EXPECT_EQ(colour(g.pick.pixel), cv::Vec3b(255, 0, 255)) << "operation " << g.operation << " pick";
    }
    if (g.place.found) {
      ++found;
      EXPECT_EQ(colour(g.place.pixel), cv::Vec3b(0, 255, 255)) << "operation " << g.operation << " place";
    }
  }
  EXPECT_EQ(found, 8);
  cv::Mat diff;
  cv::absdiff(picture, image, diff);
  cv::cvtColor(diff, diff, cv::COLOR_BGR2GRAY);
  const double changed = cv::countNonZero(diff) / static_cast<double>(diff.total());
  EXPECT_GT(changed, 0.001);
  EXPECT_LT(changed, 0.2);

  // A scene without the pegs: every pick is refused, and each refusal is written in red on the picture.
  CellScene empty = ExperimentScene(6, 1);
  for (int i = 0; i < kPegCount; ++i) empty.pegs[i] = PegRemoved();
  const cv::Mat bare = camera.Render(empty);
  const auto refused = generaliser.Generalise(bare, c);
  const cv::Mat why = learning::DrawGeneralisation(bare, generaliser.task(), refused);
  int red = 0;
  for (int v = 0; v < why.rows; ++v) {
    for (int u = 0; u < why.cols; ++u) red += why.at<cv::Vec3b>(v, u) == cv::Vec3b(0, 0, 255);
  }
  for (const learning::OperationGoals& g : refused) EXPECT_FALSE(g.pick.found);
  EXPECT_GT(red, 150);
  EXPECT_THROW(learning::DrawGeneralisation(bare, generaliser.task(), {}), learning::LearningError);
}

}  // namespace
}  // namespace skill::sim
