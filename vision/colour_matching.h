// Finding a plain-coloured object by its colour and silhouette where its texture is too poor for features
// (beyond the paper: real pegs are often plain). The object's colour is learned from its pre-pick observation
// as a chromaticity (R, G) / (R + G + B), which a global brightness change (flicker) or a lighting gradient
// leaves alone; in a new image the regions of that colour are cut out and the one with the object's area and
// square outline is taken, its centre the coverage-weighted centroid of the region (sub-pixel).
#pragma once

#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace skill::learning {

/// What a plain object looks like: its chromaticity and its area in the demonstration.
struct ColourModel {
  cv::Point2d chroma;     ///< mean (r, g) = (R, G) / (R + G + B) over the object's interior
  double spread = 0.0;    ///< RMS distance of the interior's chromaticities from the mean
  double area_px = 0.0;   ///< the object's area in the demonstration image, px
};

/// How colour regions are accepted.
struct ColourParams {
  double min_saturation = 0.06;   ///< chroma distance from grey (1/3, 1/3) below which colour says too little
  double max_spread = 0.035;      ///< an object whose chromaticities spread more is not plain
  double min_threshold = 0.035;   ///< chroma distance accepted as the object's colour: max(this, 3 x spread)
  double min_area_ratio = 0.60;   ///< a region's area over the model's (the camera's height changes it +-20%, the threshold its rim)
  double max_area_ratio = 1.60;
  double min_fill = 0.85;         ///< region area over its minimum-area rectangle's (a square top: ~1)
  double max_aspect = 1.25;       ///< the rectangle's long side over its short side
};

/// The colour model of an object from its observation patch (8-bit BGR) and mask (CV_8U, nonzero on the object
/// and a margin of `margin_px` around it), with its area; nullopt if the object is not plain-coloured enough
/// (saturation below min_saturation, spread above max_spread, or too few interior pixels).
std::optional<ColourModel> LearnColourModel(const cv::Mat& patch, const cv::Mat& mask, int margin_px, double area_px,
                                            const ColourParams& params = {});

struct ColourMatch {
  bool found = false;
  std::string rejection;       ///< why not, e.g. "ambiguous: 2 regions of its colour and size"
  cv::Point2d centre;          ///< image pixels, sub-pixel
  double area_px = 0.0;
  double fill = 0.0;
  cv::RotatedRect box;         ///< the region's minimum-area rectangle
  int candidates = 0;          ///< regions of the colour and size found
};

/// The one region of `image` (8-bit BGR) inside `roi` with the model's colour, size and square outline.
ColourMatch FindColourRegion(const cv::Mat& image, const cv::Rect& roi, const ColourModel& model,
                             const ColourParams& params = {});

}  // namespace skill::learning
