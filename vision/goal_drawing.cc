#include "vision/goal_drawing.h"

#include <algorithm>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

cv::Point Fixed(const cv::Point2d& p) { return {cvRound(p.x * 16.0), cvRound(p.y * 16.0)}; }  // shift 4

// Text on a dark box, kept inside the image.
void Label(cv::Mat* out, const std::string& text, cv::Point2d at, const cv::Scalar& colour, double scale = 0.55) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
  cv::Point origin(cvRound(at.x), cvRound(at.y));
  origin.x = std::clamp(origin.x, 2, std::max(2, out->cols - size.width - 2));
  origin.y = std::clamp(origin.y, size.height + 2, std::max(size.height + 2, out->rows - baseline - 2));
  cv::rectangle(*out, cv::Rect(origin.x - 2, origin.y - size.height - 2, size.width + 4, size.height + baseline + 4),
                cv::Scalar(20, 20, 20), cv::FILLED);
  cv::putText(*out, text, origin, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

void Cross(cv::Mat* out, const cv::Point2d& c, const cv::Scalar& colour) {
  constexpr double kArm = 9.0;
  cv::line(*out, Fixed(c - cv::Point2d(kArm, 0)), Fixed(c + cv::Point2d(kArm, 0)), cv::Scalar(0, 0, 0), 4, cv::LINE_AA, 4);
  cv::line(*out, Fixed(c - cv::Point2d(0, kArm)), Fixed(c + cv::Point2d(0, kArm)), cv::Scalar(0, 0, 0), 4, cv::LINE_AA, 4);
  cv::line(*out, Fixed(c - cv::Point2d(kArm, 0)), Fixed(c + cv::Point2d(kArm, 0)), colour, 2, cv::LINE_8, 4);
  cv::line(*out, Fixed(c - cv::Point2d(0, kArm)), Fixed(c + cv::Point2d(0, kArm)), colour, 2, cv::LINE_8, 4);
  // The centre pixel carries the colour exactly (a test reads it back).
  const cv::Point p(cvRound(c.x), cvRound(c.y));
  if (p.x >= 0 && p.y >= 0 && p.x < out->cols && p.y < out->rows) {
    out->at<cv::Vec3b>(p) = cv::Vec3b(static_cast<uchar>(colour[0]), static_cast<uchar>(colour[1]),
                                      static_cast<uchar>(colour[2]));
  }
}

void Goal(cv::Mat* out, const GoalResult& g, const cv::Point2d& demo_px, const std::string& name,
          const cv::Scalar& colour) {
  for (const cv::Point2f& p : g.inlier_points) cv::circle(*out, Fixed(p), 2 * 16, DrawingColours::Match(), cv::FILLED, cv::LINE_AA, 4);
  if (g.outline.size() == 4) {
    std::vector<cv::Point> poly;
    for (const cv::Point2f& p : g.outline) poly.push_back(Fixed(p));
    cv::polylines(*out, poly, true, g.found ? DrawingColours::Outline() : DrawingColours::Rejected(), 1, cv::LINE_AA, 4);
  }
  if (g.found) {
    Cross(out, g.pixel, colour);
    Label(out, name, g.pixel + cv::Point2d(11, -8), colour);
    return;
  }
  cv::Point2d where = demo_px;
  if (g.outline.size() == 4) {
    where = cv::Point2d(0, 0);
    for (const cv::Point2f& p : g.outline) where += cv::Point2d(p) * 0.25;
  }
  cv::drawMarker(*out, cv::Point(cvRound(where.x), cvRound(where.y)), DrawingColours::Rejected(), cv::MARKER_TILTED_CROSS,
                 16, 2);
  Label(out, name + " refused: " + g.rejection, where + cv::Point2d(10, 18), DrawingColours::Rejected(), 0.5);
}

}  // namespace

cv::Mat DrawGeneralisation(const cv::Mat& image, const TaskModel& task, const std::vector<OperationGoals>& goals) {
  SKILL_THROW_UNLESS(!image.empty() && image.depth() == CV_8U && (image.channels() == 3 || image.channels() == 1),
                     "DrawGeneralisation needs an 8-bit BGR or grey image");
  SKILL_THROW_UNLESS(goals.size() == task.operations.size(), "DrawGeneralisation: " << goals.size() << " goals for "
                                                                  << task.operations.size() << " operations");
  cv::Mat out;
  if (image.channels() == 1) {
    cv::cvtColor(image, out, cv::COLOR_GRAY2BGR);
  } else {
    out = image.clone();
  }
  // The task order first, under everything else: pick 1 -> place 1 -> pick 2 -> ... between found goals.
  std::vector<cv::Point2d> path;
  for (const OperationGoals& g : goals) {
    if (g.pick.found) path.push_back(g.pick.pixel);
    if (g.place.found) path.push_back(g.place.pixel);
  }
  for (std::size_t i = 0; i + 1 < path.size(); ++i) {
    const cv::Point2d d = path[i + 1] - path[i];
    const double len = cv::norm(d);
    if (len < 30.0) continue;
    const cv::Point2d a = path[i] + d * (14.0 / len), b = path[i + 1] - d * (14.0 / len);
    cv::arrowedLine(out, Fixed(a), Fixed(b), cv::Scalar(0, 0, 0), 4, cv::LINE_AA, 4, 18.0 / len);
    cv::arrowedLine(out, Fixed(a), Fixed(b), DrawingColours::Order(), 2, cv::LINE_AA, 4, 18.0 / len);
  }
  for (std::size_t i = 0; i < goals.size(); ++i) {
    const OperationGoals& g = goals[i];
    const LearnedOperation& op = task.operations[i];
    Goal(&out, g.pick, op.pick_px, "P" + std::to_string(g.operation), DrawingColours::Pick());
    Goal(&out, g.place, op.place_px, "H" + std::to_string(g.operation), DrawingColours::Place());
  }
  // The crosses last, so that no match dot or label of another goal covers one, and then every centre pixel
  // once more, so that no neighbour's cross covers it either.
  for (const OperationGoals& g : goals) {
    if (g.pick.found) Cross(&out, g.pick.pixel, DrawingColours::Pick());
    if (g.place.found) Cross(&out, g.place.pixel, DrawingColours::Place());
  }
  auto centre = [&out](const cv::Point2d& c, const cv::Scalar& colour) {
    const cv::Point p(cvRound(c.x), cvRound(c.y));
    if (p.x >= 0 && p.y >= 0 && p.x < out.cols && p.y < out.rows) {
      out.at<cv::Vec3b>(p) = cv::Vec3b(static_cast<uchar>(colour[0]), static_cast<uchar>(colour[1]),
                                       static_cast<uchar>(colour[2]));
    }
  };
  for (const OperationGoals& g : goals) {
    if (g.pick.found) centre(g.pick.pixel, DrawingColours::Pick());
    if (g.place.found) centre(g.place.pixel, DrawingColours::Place());
  }
  return out;
}

}  // namespace skill::learning
