#include "vision/colour_matching.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

// Pixels darker than this (sum of the three channels) have no reliable chromaticity.
constexpr float kMinSum = 45.0f;

// Chroma distance of every pixel of `bgr` to `chroma` (CV_32F); dark pixels get a large distance.
cv::Mat ChromaDistance(const cv::Mat& bgr, const cv::Point2d& chroma) {
  cv::Mat d(bgr.size(), CV_32F);
  const float cr = static_cast<float>(chroma.x), cg = static_cast<float>(chroma.y);
  for (int v = 0; v < bgr.rows; ++v) {
    const cv::Vec3b* p = bgr.ptr<cv::Vec3b>(v);
    float* out = d.ptr<float>(v);
    for (int u = 0; u < bgr.cols; ++u) {
      const float b = p[u][0], g = p[u][1], r = p[u][2];
      const float s = b + g + r;
      if (s < kMinSum) {
        out[u] = 1.0f;
        continue;
      }
      const float dr = r / s - cr, dg = g / s - cg;
      out[u] = std::sqrt(dr * dr + dg * dg);
    }
  }
  return d;
}

std::string Fmt(double v) {
  std::ostringstream s;
  s.precision(3);
  s << v;
  return s.str();
}

}  // namespace

std::optional<ColourModel> LearnColourModel(const cv::Mat& patch, const cv::Mat& mask, int margin_px, double area_px,
                                            const ColourParams& params) {
  SKILL_THROW_UNLESS(!patch.empty() && patch.type() == CV_8UC3, "colour model: the patch must be 8-bit BGR");
  SKILL_THROW_UNLESS(mask.size() == patch.size() && mask.type() == CV_8UC1,
                     "colour model: the mask must be CV_8UC1 of the patch's size");
  // The object's interior: the mask less its margin and two pixels more (its anti-aliased edge).
  const int k = 2 * (margin_px + 2) + 1;
  cv::Mat interior;
  cv::erode(mask, interior, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k)));
  double sr = 0, sg = 0;
  int n = 0;
  std::vector<cv::Point2d> samples;
  for (int v = 0; v < patch.rows; ++v) {
    for (int u = 0; u < patch.cols; ++u) {
      if (!interior.at<uchar>(v, u)) continue;
      const cv::Vec3b p = patch.at<cv::Vec3b>(v, u);
      const double s = p[0] + p[1] + p[2];
      if (s < kMinSum) continue;
      samples.emplace_back(p[2] / s, p[1] / s);
      sr += p[2] / s;
      sg += p[1] / s;
      ++n;
    }
  }
  if (n < 50) return std::nullopt;
  ColourModel m;
  m.chroma = cv::Point2d(sr / n, sg / n);
  double s2 = 0;
  for (const cv::Point2d& c : samples) s2 += (c.x - m.chroma.x) * (c.x - m.chroma.x) + (c.y - m.chroma.y) * (c.y - m.chroma.y);
  m.spread = std::sqrt(s2 / n);
  m.area_px = area_px;
  const double saturation = std::hypot(m.chroma.x - 1.0 / 3.0, m.chroma.y - 1.0 / 3.0);
  if (saturation < params.min_saturation || m.spread > params.max_spread) return std::nullopt;
  return m;
}

ColourMatch FindColourRegion(const cv::Mat& image, const cv::Rect& roi, const ColourModel& model,
                             const ColourParams& params) {
  SKILL_THROW_UNLESS(!image.empty() && image.type() == CV_8UC3, "colour matching needs an 8-bit BGR image");
  const cv::Rect r = roi.area() == 0 ? cv::Rect(0, 0, image.cols, image.rows) : (roi & cv::Rect(0, 0, image.cols, image.rows));
  ColourMatch out;
  const cv::Mat d = ChromaDistance(image(r), model.chroma);
  const double threshold = std::max(params.min_threshold, 3.0 * model.spread);
  cv::Mat binary = d < threshold;
  cv::morphologyEx(binary, binary, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(binary, labels, stats, centroids, 8, CV_32S);
  std::vector<int> accepted;
  std::vector<cv::RotatedRect> boxes;
  std::vector<double> fills;
  std::string nearest;
  double nearest_score = 1e9;
  for (int i = 1; i < count; ++i) {
    const double area = stats.at<int>(i, cv::CC_STAT_AREA);
    const double ratio = area / model.area_px;
    if (ratio < 0.3) continue;  // specks: not worth a reason
    const cv::Rect box(stats.at<int>(i, cv::CC_STAT_LEFT), stats.at<int>(i, cv::CC_STAT_TOP),
                       stats.at<int>(i, cv::CC_STAT_WIDTH), stats.at<int>(i, cv::CC_STAT_HEIGHT));
    std::vector<cv::Point> points;
    for (int v = box.y; v < box.br().y; ++v) {
      for (int u = box.x; u < box.br().x; ++u) {
        if (labels.at<int>(v, u) == i) points.emplace_back(u, v);
      }
    }
    const cv::RotatedRect rect = cv::minAreaRect(points);
    const double rect_area = std::max(1.0, static_cast<double>((rect.size.width + 1) * (rect.size.height + 1)));
    const double fill = area / rect_area;
    const double aspect = std::max(rect.size.width, rect.size.height) / std::max(1.0f, std::min(rect.size.width, rect.size.height));
    const bool ok = ratio >= params.min_area_ratio && ratio <= params.max_area_ratio && fill >= params.min_fill &&
                    aspect <= params.max_aspect;
    if (ok) {
      accepted.push_back(i);
      boxes.push_back(rect);
      fills.push_back(fill);
    } else {
      const double score = std::abs(std::log(ratio));
      if (score < nearest_score) {
        nearest_score = score;
        nearest = "area " + Fmt(ratio) + " x the object's, fill " + Fmt(fill) + ", aspect " + Fmt(aspect);
      }
    }
  }
  out.candidates = static_cast<int>(accepted.size());
  if (accepted.empty()) {
    out.rejection = "plain object: no region of its colour and size" + (nearest.empty() ? "" : " (nearest: " + nearest + ")");
    return out;
  }
  if (accepted.size() > 1) {
    out.rejection = "plain object ambiguous: " + std::to_string(accepted.size()) + " regions of its colour and size";
    return out;
  }
  // The centre: the centroid of a soft coverage (1 well inside the colour, 0 well outside, linear between) over
  // the region grown by a few pixels, so that its anti-aliased rim counts by how much of the object it shows.
  const int label = accepted.front();
  cv::Mat region = labels == label;
  cv::dilate(region, region, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7)));
  const double lo = 0.5 * threshold, hi = 1.5 * threshold;
  double sw = 0, su = 0, sv = 0;
  for (int v = 0; v < region.rows; ++v) {
    const uchar* m = region.ptr<uchar>(v);
    const float* dv = d.ptr<float>(v);
    for (int u = 0; u < region.cols; ++u) {
      if (!m[u]) continue;
      const double w = std::clamp((hi - dv[u]) / (hi - lo), 0.0, 1.0);
      sw += w;
      su += w * u;
      sv += w * v;
    }
  }
  out.found = true;
  out.centre = cv::Point2d(r.x + su / sw, r.y + sv / sw);
  out.area_px = sw;
  out.fill = fills.front();
  out.box = boxes.front();
  out.box.center += cv::Point2f(static_cast<float>(r.x), static_cast<float>(r.y));
  return out;
}

}  // namespace skill::learning
