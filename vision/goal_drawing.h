// The picture of a goal generalisation, for operators and users (the paper's Figure 9, with the reasons):
// what was matched where, what was found, in which order the task visits it, and why a goal was refused.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "vision/goal_generalisation.h"
#include "vision/vsl.h"

namespace skill::learning {

/// The colours of the picture (BGR), for tests and legends.
struct DrawingColours {
  static cv::Scalar Pick() { return {255, 0, 255}; }       ///< a found pick: magenta
  static cv::Scalar Place() { return {0, 255, 255}; }      ///< a found place: yellow
  static cv::Scalar Match() { return {0, 200, 0}; }        ///< an inlier match: green dot
  static cv::Scalar Outline() { return {255, 160, 0}; }    ///< a mapped observation outline: light blue
  static cv::Scalar Order() { return {255, 255, 255}; }    ///< the task order arrows: white
  static cv::Scalar Rejected() { return {0, 0, 255}; }     ///< a rejection's reason: red
};

/// `image` (8-bit BGR or grey, the size the goals were found in) as a BGR picture of the same size with: every
/// observation's inlier matches (dots), its mapped patch outline, each found centre as a cross (pick: "Pi",
/// place: "Hi") whose centre pixel has exactly the pick or place colour, arrows in task order (pick 1 -> place 1
/// -> pick 2 ...) between found goals, and each rejected goal's reason written where it happened: at its mapped
/// outline if a homography was estimated, else at the goal's pixel in the demonstration. Throws LearningError if
/// the task and the goals disagree in the number of operations or the image is empty.
cv::Mat DrawGeneralisation(const cv::Mat& image, const TaskModel& task, const std::vector<OperationGoals>& goals);

}  // namespace skill::learning
