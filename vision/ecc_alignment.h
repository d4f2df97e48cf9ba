// A Euclidean alignment of a square template by ECC (Evangelidis and Psarakis' enhanced correlation coefficient,
// cv::findTransformECC) from any starting turn. OpenCV 4.6's Euclidean ECC keeps its angle as asin of the warp's
// sine (modules/video/src/ecc.cpp, update_warping_matrix_ECC), so a start turned more than a quarter turn is
// folded into (-90, 90) deg on its first step and the alignment diverges. Here the template is first turned
// exactly by the whole quarter turns nearest the start (cv::rotate keeps a square's centre at (m - 1) / 2), and
// ECC aligns only the remaining +-45 deg.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

namespace skill::learning {

struct EuclideanAlignment {
  cv::Matx33d template_to_input = cv::Matx33d::eye();  ///< the template's pixels -> the input's (a rigid motion)
  double rho = -1.0;                                    ///< ECC's correlation coefficient at the end
  cv::Point2d centre;                                   ///< where the template's centre ((m - 1) / 2) landed
  double angle_rad = 0.0;  ///< the template's turn in the input, image angle from +x towards +y, (-pi, pi]
};

/// Aligns `templ` (CV_32F, square) onto `input` (CV_32F), starting with the template turned by `angle_rad`
/// (image angle from +x towards +y) and its centre at `centre` (input pixels), with at most `iterations` ECC
/// steps. Nothing when ECC does not converge (it throws inside OpenCV); the caller judges rho and the result.
std::optional<EuclideanAlignment> AlignEuclidean(const cv::Mat& templ, const cv::Mat& input, double angle_rad,
                                                 const cv::Point2d& centre, int iterations = 60);

}  // namespace skill::learning
