#include "vision/ecc_alignment.h"

#include <cmath>

#include <opencv2/core.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/angles.h"
#include "core/error.h"

namespace skill::learning {

std::optional<EuclideanAlignment> AlignEuclidean(const cv::Mat& templ, const cv::Mat& input, double angle_rad,
                                                 const cv::Point2d& centre, int iterations) {
  SKILL_THROW_UNLESS(!templ.empty() && templ.rows == templ.cols && templ.type() == CV_32FC1,
                     "ECC alignment: the template must be a square CV_32FC1, got " << templ.cols << "x" << templ.rows);
  SKILL_THROW_UNLESS(!input.empty() && input.type() == CV_32FC1, "ECC alignment: the input must be CV_32FC1");
  constexpr double kQuarter = core::kPi / 2.0;
  const double c = (templ.cols - 1) / 2.0;
  const int q = static_cast<int>(std::lround(angle_rad / kQuarter));
  const double rest = angle_rad - q * kQuarter;
  const int turns = ((q % 4) + 4) % 4;  // quarter turns from +x towards +y (clockwise on screen)
  cv::Mat turned = templ;
  if (turns == 1) cv::rotate(templ, turned, cv::ROTATE_90_CLOCKWISE);
  if (turns == 2) cv::rotate(templ, turned, cv::ROTATE_180);
  if (turns == 3) cv::rotate(templ, turned, cv::ROTATE_90_COUNTERCLOCKWISE);
  const double cq = turns == 0 ? 1.0 : turns == 2 ? -1.0 : 0.0;
  const double sq = turns == 1 ? 1.0 : turns == 3 ? -1.0 : 0.0;
  // The exact quarter turn about the centre: template -> turned template.
  const cv::Matx33d quarter(cq, -sq, c - (cq * c - sq * c), sq, cq, c - (sq * c + cq * c), 0, 0, 1);
  const double ca = std::cos(rest), sa = std::sin(rest);
  cv::Mat warp = (cv::Mat_<float>(2, 3) << ca, -sa, centre.x - (ca * c - sa * c), sa, ca, centre.y - (sa * c + ca * c));
  EuclideanAlignment a;
  try {
    a.rho = cv::findTransformECC(turned, input, warp, cv::MOTION_EUCLIDEAN,
                                 cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, iterations, 1e-5),
                                 cv::noArray(), 3);
  } catch (const cv::Exception&) {
    return std::nullopt;  // did not converge from this start
  }
  const cv::Matx33d rigid(warp.at<float>(0, 0), warp.at<float>(0, 1), warp.at<float>(0, 2), warp.at<float>(1, 0),
                          warp.at<float>(1, 1), warp.at<float>(1, 2), 0, 0, 1);
  a.template_to_input = rigid * quarter;
  const cv::Vec3d m = a.template_to_input * cv::Vec3d(c, c, 1.0);
  a.centre = cv::Point2d(m[0], m[1]);
  a.angle_rad = core::WrapAngle(std::atan2(a.template_to_input(1, 0), a.template_to_input(0, 0)));
  return a;
}

}  // namespace skill::learning
