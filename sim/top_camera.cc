// Why this file is over 600 lines (issue 16's rule): it is the renderer of one camera, whose parts share one
// scene model and one per-pixel cache: the lens (its own distortion, kept apart from the vision code it tests),
// the drawn and the photographic textures, the hand, TopCamera's ray casting, shading and exposure (the bulk),
// and the demonstration video (Demonstration, from the "Demonstration" rule below). The review's split
// (sim/render/{lens,textures,hand,top_camera}.cc and sim/demonstration_video.cc) is mechanical and is still to
// do: session time went to the photographic cell (issue 13) first.
#include "sim/top_camera.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <utility>

#include <opencv2/imgcodecs.hpp>  // cv::IMWRITE_JPEG_QUALITY only: the codec is vision/media/media.h
#include <opencv2/imgproc.hpp>

#include "core/angles.h"
#include "core/error.h"
#include "vision/media/media.h"
#include "sim/photo_textures.h"

namespace skill::sim {
namespace {

using skill::core::kPi;
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

// Sub-samples per axis at pixels where surfaces meet.
constexpr int kSuper = 4;
// Pixels of slack around each object's projected corners (distortion bends edges by far less).
constexpr int kRegionMargin = 3;

// Surface identifiers of the ray caster. The anti-aliasing supersamples a pixel whose identifier differs from a
// neighbour's, so every face with a colour of its own has its own identifier.
constexpr int kIdOutside = -3;  // beyond the image (a neighbour that does not count)
constexpr int kIdInvalid = -2;  // the ray misses the table plane
constexpr int kIdMiss = -1;     // the ray meets nothing the model draws (overlays)
constexpr int kIdTable = 0;
constexpr int kIdBaseTop = 1;
constexpr int kIdBaseSide0 = 2;   // + face (0 -x, 1 +x, 2 -y, 3 +y, local)
constexpr int kIdHoleFloor0 = 6;  // + hole
constexpr int kIdHoleWall0 = 10;  // + 4 hole + face
constexpr int kIdPeg0 = 30;       // + peg
constexpr int kIdDistractor = 40;

// Albedo (BGR, 0..1) of the parts without texture.
const cv::Vec3f kHoleFloor(0.055f, 0.055f, 0.060f);  // in the shadow of the walls
const cv::Vec3f kBaseBody(0.30f, 0.33f, 0.37f);      // the base's sides and hole walls
const cv::Vec3f kSkin(0.50f, 0.62f, 0.84f);
const cv::Vec3f kTableColour(0.765f, 0.785f, 0.800f);

// The hand: its grasp point sits this far above the top of the peg it holds.
constexpr double kGraspAboveTop = 0.012;
// Where the demonstrator stands (the hand's forearm points there) and where the hand waits out of view.
const Eigen::Vector2d kBodyPoint(1.05, 0.0);
constexpr double kHomeX = 0.86;
constexpr double kHomeZ = 0.30;

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

std::uint64_t Mix(std::uint64_t a, std::uint64_t b) { return SplitMix64(SplitMix64(a) ^ (b * 0xD1B54A32D192ED03ULL)); }

// ---------------------------------------------------------------------------------------------------------------
// Rays

// OpenCV's distortion model (k1 k2 p1 p2 k3) of normalised undistorted (x, y), with its Jacobian.
void Distort(const Eigen::Matrix<double, 5, 1>& d, double x, double y, double* xd, double* yd, double* j) {
  const double k1 = d(0), k2 = d(1), p1 = d(2), p2 = d(3), k3 = d(4);
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);  // d radial / d r2
  *xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  *yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
  j[0] = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;  // d xd / dx
  j[1] = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;           // d xd / dy
  j[2] = j[1];                                                           // d yd / dx
  j[3] = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;  // d yd / dy
}

// Inverts the distortion by Newton's method from `guess` (a neighbouring pixel's answer converges in two or three
// steps). False where the model folds over or does not converge: such pixels see nothing.
bool Undistort(const Eigen::Matrix<double, 5, 1>& d, double xd, double yd, double focal, Eigen::Vector2d* xy) {
  double x = (*xy)(0), y = (*xy)(1);
  for (int iteration = 0; iteration < 50; ++iteration) {
    double fx, fy, j[4];
    Distort(d, x, y, &fx, &fy, j);
    const double rx = fx - xd, ry = fy - yd;
    const double det = j[0] * j[3] - j[1] * j[2];
    if (!(det > 0.0)) return false;
    if ((rx * rx + ry * ry) * (focal * focal) < 1e-20) {  // 1e-10 pixels
      *xy = Eigen::Vector2d(x, y);
      return true;
    }
    x -= (j[3] * rx - j[1] * ry) / det;
    y -= (-j[2] * rx + j[0] * ry) / det;
    if (!std::isfinite(x) || !std::isfinite(y)) return false;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------------------------
// Appearance

// The table: one light colour under a slow, faint shading (a few percent over tens of centimetres), so that it
// offers next to no features of its own.
cv::Vec3f TableAlbedo(double x, double y) {
  constexpr double k2Pi = 2.0 * kPi;
  const double m = 1.0 + 0.012 * std::sin(k2Pi * (1.3 * x + 0.4 * y) + 0.7) +
                   0.008 * std::sin(k2Pi * (-0.6 * x + 1.9 * y) + 2.1) +
                   0.005 * std::sin(k2Pi * (2.7 * x - 1.1 * y) + 4.0);
  const double warm = 0.006 * std::sin(k2Pi * (0.8 * x + 0.9 * y) + 1.0);
  return cv::Vec3f(static_cast<float>(kTableColour[0] * m * (1.0 - warm)), static_cast<float>(kTableColour[1] * m),
                   static_cast<float>(kTableColour[2] * m * (1.0 + warm)));
}

// HSV (hue in degrees) to 8-bit BGR.
cv::Scalar HsvToBgr(double hue_deg, double s, double v) {
  double h = std::fmod(hue_deg, 360.0);
  if (h < 0.0) h += 360.0;
  const double c = v * s;
  const double hp = h / 60.0;
  const double x = c * (1.0 - std::abs(std::fmod(hp, 2.0) - 1.0));
  double r = 0, g = 0, b = 0;
  if (hp < 1) { r = c; g = x; }
  else if (hp < 2) { r = x; g = c; }
  else if (hp < 3) { g = c; b = x; }
  else if (hp < 4) { g = x; b = c; }
  else if (hp < 5) { r = x; b = c; }
  else { r = c; b = x; }
  const double m = v - c;
  return cv::Scalar(255.0 * (b + m), 255.0 * (g + m), 255.0 * (r + m));
}

double Uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

// Textures are drawn on a canvas this many times finer than their texels and area-averaged down, which
// band-limits them: sampled at the camera's resolution they neither shimmer nor alias.
constexpr int kCanvasScale = 4;

// One random mark (disc, ring, bar, rotated box or triangle) of diameter in [min_px, max_px] canvas pixels.
void DrawMark(cv::Mat* canvas, std::mt19937_64& rng, double min_px, double max_px, const cv::Scalar& colour) {
  const cv::Point2d c(Uniform(rng, -0.05, 1.05) * canvas->cols, Uniform(rng, -0.05, 1.05) * canvas->rows);
  const double size = Uniform(rng, min_px, max_px);
  const int kind = static_cast<int>(Uniform(rng, 0.0, 5.0));
  constexpr int kShift = 4;
  auto fixed = [](const cv::Point2d& p) { return cv::Point(cvRound(p.x * 16.0), cvRound(p.y * 16.0)); };
  const double angle = Uniform(rng, 0.0, kPi);
  const cv::Point2d along(std::cos(angle), std::sin(angle)), across(-std::sin(angle), std::cos(angle));
  switch (kind) {
    case 0:
      cv::circle(*canvas, fixed(c), cvRound(size * 8.0), colour, cv::FILLED, cv::LINE_AA, kShift);
      break;
    case 1:
      cv::circle(*canvas, fixed(c), cvRound(size * 8.0), colour, std::max(2, cvRound(size * 0.18)), cv::LINE_AA,
                 kShift);
      break;
    case 2:
      cv::line(*canvas, fixed(c - along * size), fixed(c + along * size), colour, std::max(2, cvRound(size * 0.22)),
               cv::LINE_AA, kShift);
      break;
    case 3: {
      const double a = size * 0.5, b = size * Uniform(rng, 0.15, 0.5);
      const cv::Point corners[4] = {fixed(c - along * a - across * b), fixed(c + along * a - across * b),
                                    fixed(c + along * a + across * b), fixed(c - along * a + across * b)};
      cv::fillConvexPoly(*canvas, corners, 4, colour, cv::LINE_AA, kShift);
      break;
    }
    default: {
      const double r = size * 0.6;
      cv::Point corners[3];
      for (int k = 0; k < 3; ++k) {
        const double t = angle + k * 2.0 * kPi / 3.0 + Uniform(rng, -0.3, 0.3);
        corners[k] = fixed(c + cv::Point2d(std::cos(t), std::sin(t)) * r);
      }
      cv::fillConvexPoly(*canvas, corners, 3, colour, cv::LINE_AA, kShift);
      break;
    }
  }
}

cv::Mat CanvasToTexels(const cv::Mat& canvas, int cols, int rows) {
  cv::Mat small, texels;
  cv::resize(canvas, small, cv::Size(cols, rows), 0.0, 0.0, cv::INTER_AREA);
  small.convertTo(texels, CV_32FC3, 1.0 / 255.0);
  return texels;
}

// The texels per metre of every texture: about two per camera pixel on a peg top.
constexpr double kTexelsPerMetre = 2240.0;

// Peg `peg`'s top: dense marks in its colour family, a few dark and light accents, and one corner in a colour
// close to the table's with only faint marks (the low-contrast part an image-difference threshold misses).
cv::Mat PegTexels(int peg, double side_m) {
  static constexpr double kHue[kPegCount] = {215.0, 28.0, 125.0, 356.0};  // blue, orange, green, red
  const int n = std::max(8, static_cast<int>(std::lround(side_m * kTexelsPerMetre)));
  const int size = n * kCanvasScale;
  const double px_per_mm = size / (side_m * 1000.0);
  std::mt19937_64 rng(0x5045470000ULL + static_cast<std::uint64_t>(peg) * 7919ULL);  // "PEG" + index
  const double hue = kHue[peg];
  cv::Mat canvas(size, size, CV_8UC3, HsvToBgr(hue, 0.75, 0.62));
  const int marks = 110;
  for (int k = 0; k < marks; ++k) {
    cv::Scalar colour;
    const double pick = Uniform(rng, 0.0, 1.0);
    if (pick < 0.08) {
      colour = cv::Scalar::all(Uniform(rng, 10.0, 45.0));
    } else if (pick < 0.14) {
      colour = cv::Scalar::all(Uniform(rng, 225.0, 250.0));
    } else {
      colour = HsvToBgr(hue + Uniform(rng, -12.0, 12.0), Uniform(rng, 0.35, 1.0), Uniform(rng, 0.18, 1.0));
    }
    DrawMark(&canvas, rng, 2.0 * px_per_mm, 10.0 * px_per_mm, colour);
  }
  // The low-contrast corner: a right triangle with legs of 45% of the side at corner `peg` (0 at local (-,-),
  // then counter-clockwise), in the table's colour tinted 4% towards the family, with marks of +-3 grey levels.
  const double leg = 0.45 * size;
  const cv::Point2d corner((peg == 1 || peg == 2) ? size : 0.0, (peg >= 2) ? size : 0.0);
  const cv::Point2d sx(corner.x == 0.0 ? leg : -leg, 0.0), sy(0.0, corner.y == 0.0 ? leg : -leg);
  const cv::Scalar family = HsvToBgr(hue, 0.75, 0.62);
  cv::Scalar pale;
  for (int c = 0; c < 3; ++c) pale[c] = 255.0 * kTableColour[c] * 0.96 + 0.04 * family[c];
  const cv::Point triangle[3] = {cv::Point(cvRound(corner.x * 16), cvRound(corner.y * 16)),
                                 cv::Point(cvRound((corner + sx).x * 16), cvRound((corner + sx).y * 16)),
                                 cv::Point(cvRound((corner + sy).x * 16), cvRound((corner + sy).y * 16))};
  cv::Mat faint(size, size, CV_8UC3, pale);
  for (int k = 0; k < 25; ++k) {
    const double delta = Uniform(rng, -3.0, 3.0);
    DrawMark(&faint, rng, 2.0 * px_per_mm, 8.0 * px_per_mm, pale + cv::Scalar::all(delta));
  }
  cv::Mat mask(size, size, CV_8UC1, cv::Scalar(0));
  cv::fillConvexPoly(mask, triangle, 3, cv::Scalar(255), cv::LINE_8, 4);
  faint.copyTo(canvas, mask);
  return CanvasToTexels(canvas, n, n);
}

// The base's top: a grey print of dense marks in a muted palette, a dark frame, a ring and a digit by each
// hole, an arrow at its +y end and a yellow stripe at its -y end (so that a half turn is plain to see).
cv::Mat BaseTexels(const CellGeometry& g) {
  const int cols = static_cast<int>(std::lround(g.base_width_m * kTexelsPerMetre));
  const int rows = static_cast<int>(std::lround(g.base_length_m * kTexelsPerMetre));
  const int w = cols * kCanvasScale, h = rows * kCanvasScale;
  const double px_per_m = w / g.base_width_m;
  std::mt19937_64 rng(0x42415345ULL);  // "BASE"
  cv::Mat canvas(h, w, CV_8UC3, cv::Scalar(142, 146, 150));
  const cv::Scalar palette[] = {cv::Scalar(60, 62, 66),    cv::Scalar(200, 204, 206), cv::Scalar(40, 120, 190),
                                cv::Scalar(130, 120, 50),  cv::Scalar(50, 80, 120),   cv::Scalar(235, 238, 240),
                                cv::Scalar(25, 25, 28),    cv::Scalar(110, 150, 110), cv::Scalar(90, 70, 140)};
  const int marks = static_cast<int>(1500.0 * g.base_width_m * g.base_length_m / (0.11 * 0.32));
  for (int k = 0; k < marks; ++k) {
    cv::Scalar colour = palette[static_cast<int>(Uniform(rng, 0.0, 9.0)) % 9];
    colour *= Uniform(rng, 0.8, 1.15);
    DrawMark(&canvas, rng, 0.002 * px_per_m, 0.009 * px_per_m, colour);
  }
  auto at = [&](double lx, double ly) {  // local metres to fixed-point canvas pixels (rows along -y)
    return cv::Point(cvRound((lx + g.base_width_m / 2.0) * px_per_m * 16.0),
                     cvRound((g.base_length_m / 2.0 - ly) * px_per_m * 16.0));
  };
  const int line = std::max(2, cvRound(0.0015 * px_per_m));
  cv::rectangle(canvas, at(-g.base_width_m / 2 + 0.003, -g.base_length_m / 2 + 0.003),
                at(g.base_width_m / 2 - 0.003, g.base_length_m / 2 - 0.003), cv::Scalar(30, 30, 34), line,
                cv::LINE_AA, 4);
  const double ring = g.hole_side_m() / 2.0 + 0.003;
  for (int k = 0; k < kHoleCount; ++k) {
    const double y = g.hole_local_y_m[k];
    cv::rectangle(canvas, at(-ring, y - ring), at(ring, y + ring), cv::Scalar(235, 238, 240), line, cv::LINE_AA, 4);
    // The hole's number on a light plate in the margin at local +x.
    const double lx = (ring + g.base_width_m / 2.0) / 2.0;
    cv::rectangle(canvas, at(lx - 0.009, y - 0.008), at(lx + 0.009, y + 0.008), cv::Scalar(225, 230, 232), cv::FILLED,
                  cv::LINE_AA, 4);
    const std::string digit(1, static_cast<char>('1' + k));
    const double scale = 0.011 * px_per_m / 22.0;
    const int thickness = std::max(2, cvRound(0.0022 * px_per_m));
    const cv::Size text = cv::getTextSize(digit, cv::FONT_HERSHEY_SIMPLEX, scale, thickness, nullptr);
    const cv::Point centre((at(lx, y).x >> 4) - text.width / 2, (at(lx, y).y >> 4) + text.height / 2);
    cv::putText(canvas, digit, centre, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(20, 20, 20), thickness, cv::LINE_AA);
  }
  // The +y end: an arrow pointing +y in the margin beyond the last hole.
  const double end = g.base_length_m / 2.0;
  const double last = *std::max_element(g.hole_local_y_m.begin(), g.hole_local_y_m.end()) + ring;
  const double margin = end - last;
  const cv::Point arrow[3] = {at(-0.02, last + 0.2 * margin), at(0.02, last + 0.2 * margin),
                              at(0.0, end - 0.15 * margin)};
  cv::fillConvexPoly(canvas, arrow, 3, cv::Scalar(20, 30, 200), cv::LINE_AA, 4);
  // The -y end: a yellow stripe across.
  const double first = *std::min_element(g.hole_local_y_m.begin(), g.hole_local_y_m.end()) - ring;
  cv::rectangle(canvas, at(-g.base_width_m / 2 + 0.006, -end + 0.35 * (first + end)),
                at(g.base_width_m / 2 - 0.006, -end + 0.65 * (first + end)), cv::Scalar(30, 200, 235), cv::FILLED,
                cv::LINE_AA, 4);
  return CanvasToTexels(canvas, cols, rows);
}

// ---------------------------------------------------------------------------------------------------------------
// The photographic style

cv::Mat ToAlbedo(const cv::Mat& bgr) {
  cv::Mat f;
  bgr.convertTo(f, CV_32FC3, 1.0 / 255.0);
  return f;
}

// The desk photograph with its vignetting and uneven light divided out (its grain kept), so that a tile of it
// repeated over the table shows no seams of brightness.
cv::Mat FlatDeskTexture() {
  const cv::Mat desk = ToAlbedo(PhotoTexture("table_desk"));
  cv::Mat low;
  cv::GaussianBlur(desk, low, cv::Size(0, 0), 24.0, 24.0, cv::BORDER_REFLECT);
  const cv::Scalar mean = cv::mean(desk);
  cv::Mat flat(desk.size(), CV_32FC3);
  for (int v = 0; v < desk.rows; ++v) {
    for (int u = 0; u < desk.cols; ++u) {
      const cv::Vec3f d = desk.at<cv::Vec3f>(v, u), l = low.at<cv::Vec3f>(v, u);
      for (int c = 0; c < 3; ++c) flat.at<cv::Vec3f>(v, u)[c] = static_cast<float>(mean[c] * d[c] / std::max(l[c], 1e-3f));
    }
  }
  return flat;
}

// Metres per texel of the desk photograph on the table (its grain is a few camera pixels long).
constexpr double kDeskMetresPerTexel = 0.0006;

// The desk at table point (x, y): the tile mirrored at its edges (no seams), bilinear.
cv::Vec3f DeskAlbedo(const cv::Mat& desk, double x, double y) {
  auto mirror = [](double t, int n) {
    const double period = 2.0 * (n - 1);
    double m = std::fmod(t, period);
    if (m < 0.0) m += period;
    return m > n - 1 ? period - m : m;
  };
  const double fx = mirror(x / kDeskMetresPerTexel, desk.cols), fy = mirror(y / kDeskMetresPerTexel, desk.rows);
  const int x0 = std::min(static_cast<int>(fx), desk.cols - 2), y0 = std::min(static_cast<int>(fy), desk.rows - 2);
  const float ax = static_cast<float>(fx - x0), ay = static_cast<float>(fy - y0);
  const cv::Vec3f* r0 = desk.ptr<cv::Vec3f>(y0) + x0;
  const cv::Vec3f* r1 = desk.ptr<cv::Vec3f>(y0 + 1) + x0;
  return (r0[0] * (1.0f - ax) + r0[1] * ax) * (1.0f - ay) + (r1[0] * (1.0f - ax) + r1[1] * ax) * ay;
}

// A plain peg top: the apple's smooth skin (its shading and faint pores), tinted to the peg's colour family.
cv::Mat PlainPegTexels(int peg) {
  static constexpr double kHue[kPegCount] = {215.0, 28.0, 125.0, 356.0};
  const cv::Mat skin = ToAlbedo(PhotoTexture("plain_apple"));
  cv::Mat grey;
  cv::cvtColor(skin, grey, cv::COLOR_BGR2GRAY);
  const double mean = cv::mean(grey)[0];
  const cv::Scalar family = HsvToBgr(kHue[peg], 0.70, 0.66) / 255.0;
  cv::Mat out(skin.size(), CV_32FC3);
  for (int v = 0; v < skin.rows; ++v) {
    for (int u = 0; u < skin.cols; ++u) {
      const float k = static_cast<float>(grey.at<float>(v, u) / mean);
      out.at<cv::Vec3f>(v, u) = cv::Vec3f(static_cast<float>(family[0]) * k, static_cast<float>(family[1]) * k,
                                          static_cast<float>(family[2]) * k);
    }
  }
  return out;
}

cv::Mat PhotoPegTexels(int peg) {
  static const char* kNames[kPegCount] = {"peg0_baboon", "peg1_fruits", "peg2_aero", "peg3_butterfly"};
  return ToAlbedo(PhotoTexture(kNames[peg]));
}

// ---------------------------------------------------------------------------------------------------------------
// Sensor noise: a table of the inverse normal CDF indexed by a fast generator (16 bits a sample), which is
// deterministic, exactly N(0, 1) up to a quantisation far below a grey level, and ~1 ns a sample.

const std::vector<float>& GaussianTable() {
  static const std::vector<float> table = [] {
    constexpr int kSize = 1 << 16;
    std::vector<float> t(kSize);
    for (int k = kSize / 2; k < kSize; ++k) {
      const double p = (k + 0.5) / kSize;
      // Newton on Phi(x) = p from 0: Phi is concave for x > 0, so the steps approach the root from below.
      double x = 0.0;
      for (int iteration = 0; iteration < 100; ++iteration) {
        const double phi = 0.5 * std::erfc(-x / std::sqrt(2.0));
        const double density = std::exp(-0.5 * x * x) / std::sqrt(2.0 * kPi);
        const double step = (phi - p) / density;
        x -= step;
        if (std::abs(step) < 1e-12) break;
      }
      t[k] = static_cast<float>(x);
      t[kSize - 1 - k] = static_cast<float>(-x);
    }
    return t;
  }();
  return table;
}

// ---------------------------------------------------------------------------------------------------------------
// The hand: a flat, skin-coloured outline (palm, four fingers, thumb, forearm) at its height over the table,
// projected through the calibration and rasterised anti-aliased.

struct HandOutline {
  std::vector<std::vector<cv::Point>> polygons;  // pixels in 1/16 (drawing shift 4)
  cv::Rect bounds;                               // clipped to the image; empty if the hand is wholly outside
};

HandOutline ProjectHand(const learning::CameraCalibration& c, const Eigen::Vector3d& grasp) {
  Eigen::Vector2d u = kBodyPoint - grasp.head<2>();  // towards the elbow
  u = u.norm() > 1e-9 ? u.normalized() : Eigen::Vector2d(1.0, 0.0);
  const Eigen::Vector2d w(-u.y(), u.x());
  auto point = [&](double a, double b, double dz) {
    const Eigen::Vector2d p = grasp.head<2>() + a * u + b * w;
    return Eigen::Vector3d(p.x(), p.y(), grasp.z() + dz);
  };
  HandOutline out;
  double lo_x = 1e30, lo_y = 1e30, hi_x = -1e30, hi_y = -1e30;
  auto add = [&](const std::vector<Eigen::Vector3d>& points) {
    std::vector<cv::Point> polygon;
    for (const Eigen::Vector3d& p : points) {
      const Eigen::Vector2d px = learning::ProjectToPixel(c, p);
      lo_x = std::min(lo_x, px.x());
      lo_y = std::min(lo_y, px.y());
      hi_x = std::max(hi_x, px.x());
      hi_y = std::max(hi_y, px.y());
      polygon.emplace_back(cvRound(std::clamp(px.x(), -1e6, 1e6) * 16.0), cvRound(std::clamp(px.y(), -1e6, 1e6) * 16.0));
    }
    out.polygons.push_back(std::move(polygon));
  };
  constexpr double kBack = 0.008;  // the back of the hand above the grasp point
  // Palm: an ellipse behind the grasp point, towards the arm.
  std::vector<Eigen::Vector3d> palm;
  for (int k = 0; k < 28; ++k) {
    const double t = 2.0 * kPi * k / 28;
    palm.push_back(point(0.045 + 0.046 * std::cos(t), 0.042 * std::sin(t), kBack));
  }
  add(palm);
  // Fingers curled over the object (seen shortened from above), with gaps between them; the thumb at the side.
  const double finger_b[4] = {-0.033, -0.011, 0.011, 0.033};
  const double finger_len[4] = {0.050, 0.060, 0.058, 0.048};
  auto capsule = [&](double a0, double b0, double a1, double b1, double r, double dz) {
    const double len = std::hypot(a1 - a0, b1 - b0);
    const double da = (a1 - a0) / len, db = (b1 - b0) / len;  // along the capsule
    const double na = -db, nb = da;                            // across it
    std::vector<Eigen::Vector3d> pts{point(a0 + na * r, b0 + nb * r, dz)};
    for (int k = 0; k <= 8; ++k) {  // the rounded tip, from one side over the end to the other
      const double t = kPi * k / 8.0;
      pts.push_back(point(a1 + r * (na * std::cos(t) + da * std::sin(t)), b1 + r * (nb * std::cos(t) + db * std::sin(t)),
                          dz));
    }
    pts.push_back(point(a0 - na * r, b0 - nb * r, dz));
    return pts;
  };
  for (int f = 0; f < 4; ++f) {
    add(capsule(0.03, finger_b[f], 0.03 - finger_len[f] - 0.012, finger_b[f] * 1.12, 0.0085, kBack));
  }
  add(capsule(0.05, 0.035, -0.005, 0.058, 0.011, kBack));
  // Forearm: from the wrist to the elbow, rising towards the body, its long sides sampled densely so that the
  // outline's vertices follow the distortion.
  std::vector<Eigen::Vector3d> arm;
  constexpr int kSteps = 12;
  for (int k = 0; k <= kSteps; ++k) {
    const double s = static_cast<double>(k) / kSteps;
    arm.push_back(point(0.07 + 0.28 * s, -(0.031 + 0.009 * s), kBack + 0.12 * s));
  }
  for (int k = kSteps; k >= 0; --k) {
    const double s = static_cast<double>(k) / kSteps;
    arm.push_back(point(0.07 + 0.28 * s, 0.031 + 0.009 * s, kBack + 0.12 * s));
  }
  add(arm);
  // Vertices far outside the image (the elbow, out of view) are clamped so that the box stays representable.
  auto clamp = [](double x) { return static_cast<int>(std::clamp(x, -1e6, 1e6)); };
  const cv::Rect image(0, 0, c.width, c.height);
  const cv::Rect box(cv::Point(clamp(std::floor(lo_x)) - 2, clamp(std::floor(lo_y)) - 2),
                     cv::Point(clamp(std::ceil(hi_x)) + 3, clamp(std::ceil(hi_y)) + 3));
  out.bounds = box & image;
  return out;
}

// Rasterises the outline's coverage (0..255) into `mask` (CV_8UC1, zero inside the bounds beforehand).
void RasteriseHand(const HandOutline& hand, cv::Mat* mask) {
  if (hand.bounds.empty()) return;
  for (const std::vector<cv::Point>& polygon : hand.polygons) {
    const cv::Point* pts = polygon.data();
    const int n = static_cast<int>(polygon.size());
    cv::fillPoly(*mask, &pts, &n, 1, cv::Scalar(255), cv::LINE_AA, 4);
  }
}

double MinimumJerk(double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------------
// TopCamera

struct TopCamera::SceneModel {
  struct Peg {
    double x, y, c, s, half, f;  // centre, cos and sin of yaw, half side, plane factor of its top
    const Texture* texture;
    int id;
    double top_z;
  };
  double cx = 0, cy = 0;  // camera centre
  bool table = true;
  bool base = true;
  // The base: centre, cos and sin of yaw, half sizes, plane factors of its top and hole floors.
  double bx = 0, by = 0, bc = 1, bs = 0, half_w = 0, half_l = 0, hole_half = 0, f_top = 1, f_floor = 1;
  std::array<double, kHoleCount> hole_y{};
  std::array<double, 4> side_shade{};  // per local face, from its turn towards the light
  const Texture* base_texture = nullptr;
  std::vector<Peg> pegs;  // highest top first
};

namespace {

cv::Vec3f SampleTexture(const cv::Mat& texels, double half_x, double half_y, double lx, double ly) {
  const double fx = std::clamp((lx + half_x) / (2.0 * half_x) * texels.cols - 0.5, 0.0, texels.cols - 1.0);
  const double fy = std::clamp((half_y - ly) / (2.0 * half_y) * texels.rows - 0.5, 0.0, texels.rows - 1.0);
  const int x0 = std::min(static_cast<int>(fx), texels.cols - 2), y0 = std::min(static_cast<int>(fy), texels.rows - 2);
  const float ax = static_cast<float>(fx - x0), ay = static_cast<float>(fy - y0);
  const cv::Vec3f* r0 = texels.ptr<cv::Vec3f>(y0) + x0;
  const cv::Vec3f* r1 = texels.ptr<cv::Vec3f>(y0 + 1) + x0;
  return (r0[0] * (1.0f - ax) + r0[1] * ax) * (1.0f - ay) + (r1[0] * (1.0f - ax) + r1[1] * ax) * ay;
}

}  // namespace

const char* SceneStyleName(SceneStyle style) {
  switch (style) {
    case SceneStyle::kRendered: return "rendered";
    case SceneStyle::kPhoto: return "photo";
  }
  return "unknown";
}

Footprint DistractorFootprint(const Distractor& d) {
  const double c = std::cos(d.pose.yaw), s = std::sin(d.pose.yaw), h = d.side_m / 2.0;
  Footprint f;
  const double corners[4][2] = {{-h, -h}, {h, -h}, {h, h}, {-h, h}};
  for (int k = 0; k < 4; ++k) {
    f[k] = Eigen::Vector2d(d.pose.x + c * corners[k][0] - s * corners[k][1],
                           d.pose.y + s * corners[k][0] + c * corners[k][1]);
  }
  return f;
}

void CameraFaults::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(blur_sigma_px) && blur_sigma_px >= 0.0 && blur_sigma_px <= 5.0,
                     "blur_sigma_px must be in [0, 5], got " << blur_sigma_px);
  SKILL_THROW_UNLESS(jpeg_quality >= 0 && jpeg_quality <= 100, "jpeg_quality must be 0..100, got " << jpeg_quality);
  if (distractor) {
    const Distractor& d = *distractor;
    SKILL_THROW_UNLESS(std::isfinite(d.pose.x) && std::isfinite(d.pose.y) && std::isfinite(d.pose.yaw),
                       "distractor pose must be finite");
    SKILL_THROW_UNLESS(std::isfinite(d.side_m) && d.side_m > 0.0 && d.side_m < 0.3,
                       "distractor side_m must be in (0, 0.3), got " << d.side_m);
    SKILL_THROW_UNLESS(std::isfinite(d.height_m) && d.height_m > 0.0 && d.height_m < 0.3,
                       "distractor height_m must be in (0, 0.3), got " << d.height_m);
  }
}

TopCamera::TopCamera(const learning::CameraCalibration& calibration, const CameraLook& look)
    : calibration_(calibration), look_(look) {
  calibration_.CheckInvariants();
  SKILL_THROW_UNLESS(look.plain_pegs < (1u << kPegCount), "plain_pegs must be a mask of pegs 0..3, got "
                                                               << look.plain_pegs);
  SKILL_THROW_UNLESS(calibration_.table_z == 0.0,
                     "calibration table_z must be 0 (the cell's table plane), got " << calibration_.table_z);
  centre_ = calibration_.base_T_camera.translation();
  SKILL_THROW_UNLESS(centre_.z() > 0.3, "the camera centre must be above the cell (z > 0.3 m), got z = "
                                            << centre_.z());
  const int w = calibration_.width, h = calibration_.height;
  table_points_.create(h, w, CV_32FC2);
  table_albedo_.create(h, w, CV_32FC3);
  const Eigen::Matrix3d& k = calibration_.camera_matrix;
  const Eigen::Matrix3d r = calibration_.base_T_camera.linear();
  const bool distorted = !calibration_.distortion.isZero(0.0);
  Eigen::Vector2d row_start(0.0, 0.0);
  bool have_row_start = false;
  for (int v = 0; v < h; ++v) {
    Eigen::Vector2d guess = row_start;
    bool have_guess = have_row_start;
    cv::Vec2f* points = table_points_.ptr<cv::Vec2f>(v);
    const double yd = (v - k(1, 2)) / k(1, 1);
    for (int u = 0; u < w; ++u) {
      const double xd = (u - k(0, 2) - k(0, 1) * yd) / k(0, 0);
      points[u] = cv::Vec2f(kNaNf, kNaNf);
      Eigen::Vector2d xy(xd, yd);
      if (distorted) {
        if (have_guess) xy = guess;
        bool ok = Undistort(calibration_.distortion, xd, yd, k(0, 0), &xy);
        if (!ok && have_guess) {  // a neighbour's answer may lie across a fold: retry from the distorted point
          xy = Eigen::Vector2d(xd, yd);
          ok = Undistort(calibration_.distortion, xd, yd, k(0, 0), &xy);
        }
        if (!ok) continue;
        guess = xy;
        have_guess = true;
        if (u == 0) {
          row_start = xy;
          have_row_start = true;
        }
      }
      const Eigen::Vector3d direction = r * Eigen::Vector3d(xy.x(), xy.y(), 1.0);
      if (!(direction.z() < 0.0)) continue;
      const double s = -centre_.z() / direction.z();
      points[u] = cv::Vec2f(static_cast<float>(centre_.x() + s * direction.x()),
                            static_cast<float>(centre_.y() + s * direction.y()));
    }
  }
  // The table's shading varies over tens of centimetres: evaluate it on a grid of every 8th pixel and
  // interpolate (to ~1e-5 of its value), directly where a grid cell has a corner whose ray misses the table.
  const bool photo = look_.style == SceneStyle::kPhoto;
  const cv::Mat desk = photo ? FlatDeskTexture() : cv::Mat();
  constexpr int kStep = 8;
  const int gw = (w - 1) / kStep + 2, gh = (h - 1) / kStep + 2;
  std::vector<cv::Vec3f> grid(static_cast<std::size_t>(gw) * gh);
  std::vector<bool> grid_ok(grid.size());
  for (int gy = 0; gy < gh; ++gy) {
    for (int gx = 0; gx < gw; ++gx) {
      const cv::Vec2f p = table_points_.at<cv::Vec2f>(std::min(gy * kStep, h - 1), std::min(gx * kStep, w - 1));
      const std::size_t i = static_cast<std::size_t>(gy) * gw + gx;
      grid_ok[i] = !std::isnan(p[0]) && gy * kStep < h && gx * kStep < w;
      if (grid_ok[i]) grid[i] = TableAlbedo(p[0], p[1]);
    }
  }
  for (int v = 0; v < h; ++v) {
    const cv::Vec2f* points = table_points_.ptr<cv::Vec2f>(v);
    cv::Vec3f* albedo = table_albedo_.ptr<cv::Vec3f>(v);
    const int gy = v / kStep;
    const float ay = static_cast<float>(v - gy * kStep) / kStep;
    for (int u = 0; u < w; ++u) {
      if (std::isnan(points[u][0])) {
        albedo[u] = cv::Vec3f(0.0f, 0.0f, 0.0f);
        continue;
      }
      if (photo) {
        albedo[u] = DeskAlbedo(desk, points[u][0], points[u][1]);
        continue;
      }
      const int gx = u / kStep;
      const std::size_t i = static_cast<std::size_t>(gy) * gw + gx;
      if (grid_ok[i] && grid_ok[i + 1] && grid_ok[i + gw] && grid_ok[i + gw + 1]) {
        const float ax = static_cast<float>(u - gx * kStep) / kStep;
        albedo[u] = (grid[i] * (1.0f - ax) + grid[i + 1] * ax) * (1.0f - ay) +
                    (grid[i + gw] * (1.0f - ax) + grid[i + gw + 1] * ax) * ay;
      } else {
        albedo[u] = TableAlbedo(points[u][0], points[u][1]);
      }
    }
  }
  const CellGeometry geometry;
  for (int peg = 0; peg < kPegCount; ++peg) {
    const cv::Mat texels = !photo                              ? PegTexels(peg, geometry.peg_side_m)
                           : ((look_.plain_pegs >> peg) & 1u) ? PlainPegTexels(peg)
                                                              : PhotoPegTexels(peg);
    peg_textures_.push_back(Texture{texels, geometry.peg_side_m / 2.0, geometry.peg_side_m / 2.0});
  }
  base_texture_ = Texture{photo ? ToAlbedo(PhotoTexture("base_board")) : BaseTexels(geometry),
                          geometry.base_width_m / 2.0, geometry.base_length_m / 2.0};
  // The distractor's texture spans [-0.5, 0.5] and is scaled to its side when drawn.
  distractor_texture_ = Texture{ToAlbedo(PhotoTexture("distractor_leuven")), 0.5, 0.5};
}

Eigen::Vector2d TopCamera::TablePoint(int u, int v) const {
  SKILL_THROW_UNLESS(u >= 0 && u < width() && v >= 0 && v < height(),
                     "pixel (" << u << ", " << v << ") is outside the " << width() << " x " << height() << " image");
  const cv::Vec2f p = table_points_.at<cv::Vec2f>(v, u);
  return Eigen::Vector2d(p[0], p[1]);
}

TopCamera::SceneModel TopCamera::Model(const CellScene& scene, bool table, bool base, int only_peg,
                                       const Distractor* distractor) const {
  scene.CheckInvariants();
  const CellGeometry& g = scene.geometry;
  SceneModel m;
  m.cx = centre_.x();
  m.cy = centre_.y();
  m.table = table;
  m.base = base;
  const double cz = centre_.z();
  auto factor = [cz](double z) { return (cz - z) / cz; };
  m.bx = scene.base.x;
  m.by = scene.base.y;
  m.bc = std::cos(scene.base.yaw);
  m.bs = std::sin(scene.base.yaw);
  m.half_w = g.base_width_m / 2.0;
  m.half_l = g.base_length_m / 2.0;
  m.hole_half = g.hole_side_m() / 2.0;
  m.f_top = factor(g.base_top_z());
  m.f_floor = factor(g.hole_floor_z());
  m.hole_y = g.hole_local_y_m;
  // Faces turned towards the light (from base +x, +y, above) are brighter.
  const Eigen::Vector2d light = Eigen::Vector2d(0.6, 0.4).normalized();
  const Eigen::Vector2d normals[4] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
  for (int f = 0; f < 4; ++f) {
    const Eigen::Vector2d n(m.bc * normals[f].x() - m.bs * normals[f].y(), m.bs * normals[f].x() + m.bc * normals[f].y());
    m.side_shade[f] = 0.62 + 0.30 * n.dot(light);
  }
  m.base_texture = &base_texture_;
  for (int i = 0; i < kPegCount; ++i) {
    if (only_peg >= 0 && i != only_peg) continue;
    if (scene.pegs[i].placement == PegPlacement::kRemoved) continue;
    const Eigen::Vector3d top = PegTopCentre(scene, i);
    SKILL_THROW_UNLESS(top.z() < cz - 0.05, "peg " << i << " top at z = " << top.z()
                                                   << " m is not well below the camera at z = " << cz);
    const double yaw = PegYaw(scene, i);
    m.pegs.push_back(SceneModel::Peg{top.x(), top.y(), std::cos(yaw), std::sin(yaw), g.peg_side_m / 2.0,
                                     factor(top.z()), &peg_textures_[i], kIdPeg0 + i, top.z()});
  }
  if (distractor != nullptr) {
    const Distractor& d = *distractor;
    SKILL_THROW_UNLESS(d.height_m < cz - 0.05, "the distractor's top at z = " << d.height_m
                                                 << " m is not well below the camera at z = " << cz);
    m.pegs.push_back(SceneModel::Peg{d.pose.x, d.pose.y, std::cos(d.pose.yaw), std::sin(d.pose.yaw), d.side_m / 2.0,
                                     factor(d.height_m), &distractor_texture_, kIdDistractor, d.height_m});
  }
  std::stable_sort(m.pegs.begin(), m.pegs.end(),
                   [](const SceneModel::Peg& a, const SceneModel::Peg& b) { return a.top_z > b.top_z; });
  return m;
}

std::vector<cv::Rect> TopCamera::Regions(const CellScene& scene, const SceneModel& model) const {
  std::vector<cv::Rect> out;
  const cv::Rect image(0, 0, width(), height());
  auto region = [&](const Footprint& f, const std::vector<double>& heights) {
    double lo_x = 1e30, lo_y = 1e30, hi_x = -1e30, hi_y = -1e30;
    for (double z : heights) {
      for (const Eigen::Vector2d& corner : f) {
        const Eigen::Vector2d p = learning::ProjectToPixel(calibration_, Eigen::Vector3d(corner.x(), corner.y(), z));
        lo_x = std::min(lo_x, p.x());
        lo_y = std::min(lo_y, p.y());
        hi_x = std::max(hi_x, p.x());
        hi_y = std::max(hi_y, p.y());
      }
    }
    lo_x = std::max(lo_x, -1e6);
    lo_y = std::max(lo_y, -1e6);
    hi_x = std::min(hi_x, 1e6);
    hi_y = std::min(hi_y, 1e6);
    if (hi_x < lo_x || hi_y < lo_y) return;
    const int x0 = static_cast<int>(std::floor(lo_x)) - kRegionMargin;
    const int y0 = static_cast<int>(std::floor(lo_y)) - kRegionMargin;
    const int x1 = static_cast<int>(std::ceil(hi_x)) + kRegionMargin;
    const int y1 = static_cast<int>(std::ceil(hi_y)) + kRegionMargin;
    const cv::Rect r = cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1) & image;
    if (!r.empty()) out.push_back(r);
  };
  if (model.base) region(BaseFootprint(scene), {0.0, scene.geometry.base_top_z()});
  for (const SceneModel::Peg& peg : model.pegs) {
    if (peg.id == kIdDistractor) {
      const double h = peg.half;
      Footprint f;
      const double corners[4][2] = {{-h, -h}, {h, -h}, {h, h}, {-h, h}};
      for (int k = 0; k < 4; ++k) {
        f[k] = Eigen::Vector2d(peg.x + peg.c * corners[k][0] - peg.s * corners[k][1],
                               peg.y + peg.s * corners[k][0] + peg.c * corners[k][1]);
      }
      region(f, {peg.top_z});
    } else {
      region(PegFootprint(scene, peg.id - kIdPeg0), {peg.top_z});
    }
  }
  return out;
}

template <typename Target>
void TopCamera::RenderRegion(const SceneModel& m, const cv::Rect& roi, cv::Mat* albedo, Target target,
                             cv::Mat* coverage) const {
  // Centre samples of the region and a one-pixel ring around it (the neighbours of its border pixels).
  const int x0 = roi.x - 1, y0 = roi.y - 1, w = roi.width + 2, h = roi.height + 2;
  std::vector<int> ids(static_cast<std::size_t>(w) * h, kIdOutside);
  std::vector<cv::Vec3f> colours(static_cast<std::size_t>(w) * h);
  for (int yy = 0; yy < h; ++yy) {
    const int v = y0 + yy;
    if (v < 0 || v >= height()) continue;
    const cv::Vec2f* points = table_points_.ptr<cv::Vec2f>(v);
    const cv::Vec3f* tables = table_albedo_.ptr<cv::Vec3f>(v);
    for (int xx = 0; xx < w; ++xx) {
      const int u = x0 + xx;
      if (u < 0 || u >= width()) continue;
      const std::size_t i = static_cast<std::size_t>(yy) * w + xx;
      ids[i] = std::isnan(points[u][0]) ? kIdInvalid : Shade(m, points[u][0], points[u][1], tables[u], &colours[i]);
    }
  }
  auto point = [this](int u, int v) {
    const cv::Vec2f p = table_points_.at<cv::Vec2f>(v, u);
    return Eigen::Vector2d(p[0], p[1]);
  };
  // The table point's change per pixel along one axis, by differences of the cached neighbours.
  auto derivative = [&](int u, int v, int du, int dv) -> Eigen::Vector2d {
    const int ua = std::max(0, u - du), va = std::max(0, v - dv);
    const int ub = std::min(width() - 1, u + du), vb = std::min(height() - 1, v + dv);
    const int steps = (ub - ua) + (vb - va);
    if (steps == 0) return Eigen::Vector2d::Zero();
    const Eigen::Vector2d d = (point(ub, vb) - point(ua, va)) / steps;
    return d.allFinite() ? d : Eigen::Vector2d::Zero();
  };
  constexpr float kInvSamples = 1.0f / (kSuper * kSuper);
  for (int yy = 1; yy < h - 1; ++yy) {
    const int v = y0 + yy;
    for (int xx = 1; xx < w - 1; ++xx) {
      const int u = x0 + xx;
      const std::size_t i = static_cast<std::size_t>(yy) * w + xx;
      const int id = ids[i];
      if (id == kIdInvalid) continue;
      bool edge = false;
      for (int dy = -1; dy <= 1 && !edge; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int n = ids[i + static_cast<std::ptrdiff_t>(dy) * w + dx];
          if (n != kIdOutside && n != id) {
            edge = true;
            break;
          }
        }
      }
      if (!edge) {
        if (albedo != nullptr && id >= 0) albedo->at<cv::Vec3f>(v, u) = colours[i];
        if (coverage != nullptr) coverage->at<float>(v, u) = target(id) ? 1.0f : 0.0f;
        continue;
      }
      const Eigen::Vector2d t0 = point(u, v);
      const Eigen::Vector2d tu = derivative(u, v, 1, 0), tv = derivative(u, v, 0, 1);
      const cv::Vec3f table = table_albedo_.at<cv::Vec3f>(v, u);
      cv::Vec3f sum(0.0f, 0.0f, 0.0f);
      int hits = 0, covered = 0, same = 0;
      for (int sy = 0; sy < kSuper; ++sy) {
        const double oy = (sy + 0.5) / kSuper - 0.5;
        for (int sx = 0; sx < kSuper; ++sx) {
          const double ox = (sx + 0.5) / kSuper - 0.5;
          const Eigen::Vector2d t = t0 + ox * tu + oy * tv;
          cv::Vec3f c;
          const int sub = Shade(m, t.x(), t.y(), table, &c);
          if (sub >= 0) {
            sum += c;
            ++hits;
          }
          if (target(sub)) ++covered;
          if (sub == id) ++same;
        }
      }
      if (same == kSuper * kSuper) {  // no edge inside after all: keep the centre sample, as a lone pixel has
        sum = colours[i] * static_cast<float>(kSuper * kSuper);
      }
      if (albedo != nullptr) {
        cv::Vec3f& a = albedo->at<cv::Vec3f>(v, u);
        a = a * (1.0f - hits * kInvSamples) + sum * kInvSamples;
      }
      if (coverage != nullptr) coverage->at<float>(v, u) = covered * kInvSamples;
    }
  }
}

int TopCamera::Shade(const SceneModel& m, double tx, double ty, const cv::Vec3f& table, cv::Vec3f* colour) {
  const double dx = tx - m.cx, dy = ty - m.cy;
  for (const SceneModel::Peg& peg : m.pegs) {
    const double rx = m.cx + peg.f * dx - peg.x, ry = m.cy + peg.f * dy - peg.y;
    const double lx = peg.c * rx + peg.s * ry, ly = -peg.s * rx + peg.c * ry;
    if (std::abs(lx) <= peg.half && std::abs(ly) <= peg.half) {
      *colour = peg.id == kIdDistractor
                    ? SampleTexture(peg.texture->texels, 0.5, 0.5, lx / (2.0 * peg.half), ly / (2.0 * peg.half))
                    : SampleTexture(peg.texture->texels, peg.half, peg.half, lx, ly);
      return peg.id;
    }
  }
  if (m.base) {
    auto local = [&m, dx, dy](double f, double* lx, double* ly) {
      const double rx = m.cx + f * dx - m.bx, ry = m.cy + f * dy - m.by;
      *lx = m.bc * rx + m.bs * ry;
      *ly = -m.bs * rx + m.bc * ry;
    };
    double ax, ay;
    local(m.f_top, &ax, &ay);
    if (std::abs(ax) <= m.half_w && std::abs(ay) <= m.half_l) {
      for (int k = 0; k < kHoleCount; ++k) {
        const double hy = ay - m.hole_y[k];
        if (std::abs(ax) > m.hole_half || std::abs(hy) > m.hole_half) continue;
        // Into hole k: the floor if the ray reaches it inside the hole, else the wall it leaves through.
        double bx, by;
        local(m.f_floor, &bx, &by);
        by -= m.hole_y[k];
        if (std::abs(bx) <= m.hole_half && std::abs(by) <= m.hole_half) {
          *colour = kHoleFloor;
          return kIdHoleFloor0 + k;
        }
        double t = 1.0;
        int face = 0;
        const double ends[2][2] = {{ax, bx}, {hy, by}};
        for (int axis = 0; axis < 2; ++axis) {
          const double a = ends[axis][0], b = ends[axis][1];
          if (std::abs(b) <= m.hole_half) continue;
          const double wall = b > 0.0 ? m.hole_half : -m.hole_half;
          const double ta = (wall - a) / (b - a);
          if (ta < t) {
            t = ta;
            face = 2 * axis + (b > 0.0 ? 1 : 0);
          }
        }
        // Walls face inwards: wall `face` is lit like the base's outer face opposite it. Darker with depth.
        const double shade = m.side_shade[face ^ 1] * (1.0 - 0.65 * std::clamp(t, 0.0, 1.0));
        *colour = kBaseBody * static_cast<float>(shade);
        return kIdHoleWall0 + 4 * k + face;
      }
      *colour = SampleTexture(m.base_texture->texels, m.half_w, m.half_l, ax, ay);
      return kIdBaseTop;
    }
    // Past the top's edge: the ray may still meet a side on its way down to the table (Liang-Barsky entry).
    double bx, by;
    local(1.0, &bx, &by);
    const double du = bx - ax, dv = by - ay;
    const double p[4] = {-du, du, -dv, dv};
    const double q[4] = {ax + m.half_w, m.half_w - ax, ay + m.half_l, m.half_l - ay};
    double enter = 0.0, leave = 1.0;
    int face = -1;
    bool hit = true;
    for (int e = 0; e < 4 && hit; ++e) {
      if (p[e] == 0.0) {
        if (q[e] < 0.0) hit = false;
      } else if (p[e] < 0.0) {
        const double t = q[e] / p[e];
        if (t > enter) {
          enter = t;
          face = e;
        }
      } else {
        leave = std::min(leave, q[e] / p[e]);
      }
    }
    if (hit && face >= 0 && enter <= leave) {
      const double shade = m.side_shade[face] * (0.8 + 0.2 * (1.0 - enter));  // darker near the table
      *colour = kBaseBody * static_cast<float>(shade);
      return kIdBaseSide0 + face;
    }
  }
  if (m.table) {
    *colour = table;
    return kIdTable;
  }
  return kIdMiss;
}

cv::Mat TopCamera::RenderAlbedo(const CellScene& scene, const Distractor* distractor) const {
  const SceneModel model = Model(scene, true, true, -1, distractor);
  cv::Mat albedo = table_albedo_.clone();
  for (const cv::Rect& roi : Regions(scene, model)) {
    RenderRegion(model, roi, &albedo, [](int) { return false; }, nullptr);
  }
  return albedo;
}

void TopCamera::CompositePeg(const CellScene& scene, int peg, cv::Mat* albedo) const {
  PegName(peg);  // checks the index
  SKILL_THROW_UNLESS(albedo != nullptr && albedo->type() == CV_32FC3 && albedo->rows == height() &&
                         albedo->cols == width(),
                     "CompositePeg needs a CV_32FC3 albedo image of " << width() << " x " << height());
  const SceneModel model = Model(scene, false, false, peg);
  for (const cv::Rect& roi : Regions(scene, model)) {
    RenderRegion(model, roi, albedo, [](int) { return false; }, nullptr);
  }
}

cv::Mat TopCamera::Coverage(const CellScene& scene, Surface surface, int index) const {
  const SceneModel model = Model(scene, true, true, -1);
  auto in = [index](int id, int first, int count) {
    return index < 0 ? (id >= first && id < first + count) : id == first + index;
  };
  auto target = [surface, index, in](int id) {
    switch (surface) {
      case Surface::kTable: return id == kIdTable;
      case Surface::kBaseTop: return id == kIdBaseTop;
      case Surface::kBaseSide: return in(id, kIdBaseSide0, 4);
      case Surface::kHoleInterior:
        return index < 0 ? (id >= kIdHoleFloor0 && id < kIdHoleWall0 + 16)
                         : (id == kIdHoleFloor0 + index || (id >= kIdHoleWall0 + 4 * index && id < kIdHoleWall0 + 4 * index + 4));
      case Surface::kPegTop: return in(id, kIdPeg0, kPegCount);
    }
    return false;
  };
  cv::Mat coverage(height(), width(), CV_32FC1, cv::Scalar(0.0f));
  if (surface == Surface::kTable) {
    for (int v = 0; v < height(); ++v) {
      const cv::Vec2f* points = table_points_.ptr<cv::Vec2f>(v);
      float* out = coverage.ptr<float>(v);
      for (int u = 0; u < width(); ++u) out[u] = std::isnan(points[u][0]) ? 0.0f : 1.0f;
    }
  }
  for (const cv::Rect& roi : Regions(scene, model)) RenderRegion(model, roi, nullptr, target, &coverage);
  return coverage;
}

cv::Mat TopCamera::Expose(const cv::Mat& albedo, const Lighting& lighting) const {
  SKILL_THROW_UNLESS(albedo.type() == CV_32FC3 && albedo.rows == height() && albedo.cols == width(),
                     "Expose needs a CV_32FC3 albedo image of " << width() << " x " << height() << ", got "
                                                                << albedo.cols << " x " << albedo.rows
                                                                << " of type " << albedo.type());
  SKILL_THROW_UNLESS(std::isfinite(lighting.gain) && lighting.gain > 0.0 && lighting.gradient_per_m.allFinite() &&
                         std::isfinite(lighting.noise_sigma) && lighting.noise_sigma >= 0.0,
                     "lighting must have a finite gain > 0, a finite gradient and a noise sigma >= 0, got gain "
                         << lighting.gain << ", gradient " << lighting.gradient_per_m.transpose() << ", sigma "
                         << lighting.noise_sigma);
  const std::vector<float>& gaussian = GaussianTable();
  const float sigma = static_cast<float>(lighting.noise_sigma);
  const float gain = static_cast<float>(255.0 * lighting.gain);
  const float gx = static_cast<float>(lighting.gradient_per_m.x()), gy = static_cast<float>(lighting.gradient_per_m.y());
  cv::Mat image(height(), width(), CV_8UC3);
  std::uint64_t state = SplitMix64(lighting.noise_seed ^ 0x4E4F495345ULL);  // "NOISE"
  std::uint64_t bits = 0;
  int left = 0;  // 16-bit samples left in `bits`
  auto noise = [&]() {
    if (left == 0) {
      state += 0x9E3779B97F4A7C15ULL;  // splitmix64: a full-period, well-mixed stream
      std::uint64_t z = state;
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
      bits = z ^ (z >> 31);
      left = 4;
    }
    const float g = gaussian[bits & 0xFFFF];
    bits >>= 16;
    --left;
    return g;
  };
  for (int v = 0; v < height(); ++v) {
    const cv::Vec3f* a = albedo.ptr<cv::Vec3f>(v);
    const cv::Vec2f* p = table_points_.ptr<cv::Vec2f>(v);
    cv::Vec3b* out = image.ptr<cv::Vec3b>(v);
    for (int u = 0; u < width(); ++u) {
      if (std::isnan(p[u][0])) {
        out[u] = cv::Vec3b(0, 0, 0);
        continue;
      }
      const float light = gain * (1.0f + gx * (p[u][0] - 0.25f) + gy * p[u][1]);
      for (int ch = 0; ch < 3; ++ch) {
        const float value = std::min(std::max(a[u][ch] * light + sigma * noise(), 0.0f), 255.0f);
        out[u][ch] = static_cast<std::uint8_t>(value + 0.5f);
      }
    }
  }
  return image;
}

cv::Mat TopCamera::Render(const CellScene& scene) const { return Expose(RenderAlbedo(scene), scene.lighting); }

cv::Mat TopCamera::Render(const CellScene& scene, const CameraFaults& faults) const {
  faults.CheckInvariants();
  const Distractor* d = faults.distractor ? &*faults.distractor : nullptr;
  return Expose(RenderAlbedo(scene, d), scene.lighting, faults);
}

cv::Mat TopCamera::Expose(const cv::Mat& albedo, const Lighting& lighting, const CameraFaults& faults) const {
  faults.CheckInvariants();
  cv::Mat image;
  if (faults.blur_sigma_px > 0.0) {
    // The lens blurs the light before the sensor adds its noise. The pixels whose ray misses the table stay black.
    cv::Mat blurred;
    cv::GaussianBlur(albedo, blurred, cv::Size(0, 0), faults.blur_sigma_px, faults.blur_sigma_px, cv::BORDER_REFLECT);
    image = Expose(blurred, lighting);
  } else {
    image = Expose(albedo, lighting);
  }
  if (faults.jpeg_quality > 0) {
    std::vector<std::uint8_t> bytes;
    SKILL_THROW_UNLESS(media::EncodeImage(".jpg", image, &bytes, {cv::IMWRITE_JPEG_QUALITY, faults.jpeg_quality}),
                       "JPEG encoding failed");
    image = media::DecodeImage(bytes, media::kDecodeColor);
  }
  return image;
}

// ---------------------------------------------------------------------------------------------------------------
// Demonstration

const char* VideoPhaseName(VideoPhase phase) {
  switch (phase) {
    case VideoPhase::kIdle: return "idle";
    case VideoPhase::kReach: return "reach";
    case VideoPhase::kGrasp: return "grasp";
    case VideoPhase::kCarry: return "carry";
    case VideoPhase::kRelease: return "release";
    case VideoPhase::kWithdraw: return "withdraw";
  }
  return "unknown";
}

namespace {

// One piece of the hand's motion: a minimum-jerk move (or a rest, from == to) over [t0, t1).
struct Piece {
  double t0 = 0, t1 = 0;
  VideoPhase phase = VideoPhase::kIdle;
  int operation = -1;
  int state = 0;
  bool hand = false;
  bool carried = false;
  Eigen::Vector3d from = Eigen::Vector3d::Zero(), to = Eigen::Vector3d::Zero();
  double yaw_from = 0, yaw_to = 0;  // the carried peg's
};

}  // namespace

Demonstration::Demonstration(const TopCamera& camera, const CellScene& initial, std::vector<Operation> task,
                             const DemonstrationOptions& options)
    : camera_(camera), task_(std::move(task)), options_(options) {
  const DemonstrationOptions& o = options_;
  SKILL_THROW_UNLESS(std::isfinite(o.fps) && o.fps > 0.0, "demonstration fps must be > 0, got " << o.fps);
  const double positive[] = {o.reach_s, o.carry_s, o.withdraw_s};
  const char* positive_names[] = {"reach_s", "carry_s", "withdraw_s"};
  for (int k = 0; k < 3; ++k) {
    SKILL_THROW_UNLESS(std::isfinite(positive[k]) && positive[k] > 0.0,
                       "demonstration " << positive_names[k] << " must be > 0, got " << positive[k]);
  }
  const double non_negative[] = {o.start_pause_s, o.between_pause_s, o.end_pause_s, o.grasp_pause_s,
                                 o.release_pause_s, o.carry_lift_m};
  const char* non_negative_names[] = {"start_pause_s", "between_pause_s", "end_pause_s", "grasp_pause_s",
                                      "release_pause_s", "carry_lift_m"};
  for (int k = 0; k < 6; ++k) {
    SKILL_THROW_UNLESS(std::isfinite(non_negative[k]) && non_negative[k] >= 0.0,
                       "demonstration " << non_negative_names[k] << " must be >= 0, got " << non_negative[k]);
  }
  states_ = DemonstrationStates(initial, task_);

  std::vector<Piece> pieces;
  double t = 0.0;
  auto add = [&](double duration, Piece p) {
    if (duration <= 0.0) return;
    p.t0 = t;
    p.t1 = t + duration;
    t = p.t1;
    pieces.push_back(p);
  };
  auto move = [](VideoPhase phase, int op, int state, const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
    Piece p;
    p.phase = phase;
    p.operation = op;
    p.state = state;
    p.hand = true;
    p.from = from;
    p.to = to;
    return p;
  };
  const Eigen::Vector3d grip(0.0, 0.0, kGraspAboveTop);
  const Eigen::Vector3d above(0.0, 0.0, 0.07);
  for (std::size_t i = 0; i < task_.size(); ++i) {
    const int op = static_cast<int>(i);
    const int before = 2 * op, lifted = 2 * op + 1, seated = 2 * op + 2;
    const Operation& operation = task_[i];
    Piece idle;
    idle.state = before;
    add(i == 0 ? o.start_pause_s : o.between_pause_s, idle);
    const Eigen::Vector3d pick = PegTopCentre(states_[before], operation.peg);
    const double pick_yaw = PegYaw(states_[before], operation.peg);
    const Eigen::Vector3d place = HoleCentre(states_[seated], operation.hole);
    const double place_yaw = states_[seated].base.yaw;
    const double turn = WrapAngle(place_yaw - pick_yaw);
    const Eigen::Vector3d home_in(kHomeX, pick.y(), kHomeZ), home_out(kHomeX, place.y(), kHomeZ);
    const double carry_z = std::max(pick.z(), place.z()) + o.carry_lift_m + kGraspAboveTop;
    add(0.7 * o.reach_s, move(VideoPhase::kReach, op, before, home_in, pick + grip + above));
    add(0.3 * o.reach_s, move(VideoPhase::kReach, op, before, pick + grip + above, pick + grip));
    add(o.grasp_pause_s, move(VideoPhase::kGrasp, op, before, pick + grip, pick + grip));
    const Eigen::Vector3d lift(pick.x(), pick.y(), carry_z), over(place.x(), place.y(), carry_z);
    Piece p = move(VideoPhase::kCarry, op, lifted, pick + grip, lift);
    p.carried = true;
    p.yaw_from = pick_yaw;
    p.yaw_to = pick_yaw + 0.3 * turn;
    add(0.25 * o.carry_s, p);
    p = move(VideoPhase::kCarry, op, lifted, lift, over);
    p.carried = true;
    p.yaw_from = pick_yaw + 0.3 * turn;
    p.yaw_to = pick_yaw + turn;
    add(0.5 * o.carry_s, p);
    p = move(VideoPhase::kCarry, op, lifted, over, place + grip);
    p.carried = true;
    p.yaw_from = p.yaw_to = pick_yaw + turn;
    add(0.25 * o.carry_s, p);
    add(o.release_pause_s, move(VideoPhase::kRelease, op, seated, place + grip, place + grip));
    add(0.3 * o.withdraw_s, move(VideoPhase::kWithdraw, op, seated, place + grip, place + grip + above));
    add(0.7 * o.withdraw_s, move(VideoPhase::kWithdraw, op, seated, place + grip + above, home_out));
  }
  Piece end;
  end.state = static_cast<int>(states_.size()) - 1;
  add(std::max(o.end_pause_s, 1e-9), end);

  const double total = t;
  const int count = static_cast<int>(std::floor(total * o.fps + 1e-9)) + 1;
  cv::Mat scratch(camera_.height(), camera_.width(), CV_8UC1, cv::Scalar(0));
  std::size_t piece = 0;
  for (int i = 0; i < count; ++i) {
    const double time = i / o.fps;
    while (piece + 1 < pieces.size() && time >= pieces[piece].t1) ++piece;
    const Piece& p = pieces[piece];
    const double s = MinimumJerk((time - p.t0) / (p.t1 - p.t0));
    VideoFrameTruth f;
    f.index = i;
    f.time_s = time;
    f.phase = p.phase;
    f.operation = p.operation;
    f.background_state = p.state;
    f.peg_carried = p.carried;
    f.grasp_point = p.from + s * (p.to - p.from);
    if (p.hand) {
      const HandOutline hand = ProjectHand(camera_.calibration(), f.grasp_point);
      if (!hand.bounds.empty()) {
        RasteriseHand(hand, &scratch);
        f.hand_visible = cv::countNonZero(scratch(hand.bounds)) > 0;
        scratch(hand.bounds).setTo(cv::Scalar(0));
      }
    }
    frames_.push_back(f);
    carried_yaw_.push_back(p.yaw_from + s * (p.yaw_to - p.yaw_from));
  }
}

Lighting Demonstration::keyframe_lighting(int k) const {
  SKILL_THROW_UNLESS(k >= 0 && k < keyframe_count(), "keyframe index must be 0.." << keyframe_count() - 1 << ", got "
                                                                                   << k);
  return JitterLighting(states_[0].lighting, Mix(options_.seed, 0x4B455900ULL + static_cast<std::uint64_t>(k)),
                        options_.keyframe_gain_spread, options_.keyframe_gradient_spread_per_m);
}

cv::Mat Demonstration::Keyframe(int k) const {
  const Lighting lighting = keyframe_lighting(k);  // checks k
  CellScene scene = states_[k];
  scene.lighting = lighting;
  return camera_.Render(scene, options_.faults);
}

SceneTruth Demonstration::Truth() const { return ComputeTruth(states_[0], camera_.calibration(), task_); }

cv::Mat Demonstration::FrameAlbedo(int i) {
  const VideoFrameTruth& f = frames_[i];
  if (cached_state_ != f.background_state) {
    cached_albedo_ = camera_.RenderAlbedo(states_[f.background_state],
                                          options_.faults.distractor ? &*options_.faults.distractor : nullptr);
    cached_state_ = f.background_state;
  }
  cv::Mat albedo = cached_albedo_.clone();
  if (f.peg_carried) {
    CellScene scene = states_[f.background_state];
    const int peg = task_[f.operation].peg;
    scene.pegs[peg] = PegHeld(PlanarPose{f.grasp_point.x(), f.grasp_point.y(), carried_yaw_[i]},
                              f.grasp_point.z() - kGraspAboveTop);
    camera_.CompositePeg(scene, peg, &albedo);
  }
  if (f.hand_visible) {
    const HandOutline hand = ProjectHand(camera_.calibration(), f.grasp_point);
    cv::Mat mask(camera_.height(), camera_.width(), CV_8UC1, cv::Scalar(0));
    RasteriseHand(hand, &mask);
    // A soft falloff of brightness towards the outline gives the flat outline some roundness.
    const cv::Rect pad = cv::Rect(hand.bounds.x - 12, hand.bounds.y - 12, hand.bounds.width + 24,
                                  hand.bounds.height + 24) &
                         cv::Rect(0, 0, camera_.width(), camera_.height());
    cv::Mat soft;
    cv::GaussianBlur(mask(pad), soft, cv::Size(0, 0), 4.0);
    for (int v = hand.bounds.y; v < hand.bounds.y + hand.bounds.height; ++v) {
      const std::uint8_t* m = mask.ptr<std::uint8_t>(v);
      const std::uint8_t* sm = soft.ptr<std::uint8_t>(v - pad.y);
      cv::Vec3f* a = albedo.ptr<cv::Vec3f>(v);
      for (int u = hand.bounds.x; u < hand.bounds.x + hand.bounds.width; ++u) {
        if (m[u] == 0) continue;
        const float alpha = m[u] / 255.0f;
        const float shade = 0.72f + 0.28f * (sm[u - pad.x] / 255.0f);
        a[u] = a[u] * (1.0f - alpha) + kSkin * (shade * alpha);
      }
    }
  }
  return albedo;
}

cv::Mat Demonstration::Frame(int i) {
  SKILL_THROW_UNLESS(i >= 0 && i < frame_count(), "video frame index must be 0.." << frame_count() - 1 << ", got "
                                                                                  << i);
  Lighting lighting = states_[0].lighting;
  lighting.noise_seed = Mix(options_.seed ^ 0x564944454FULL, static_cast<std::uint64_t>(i));  // "VIDEO"
  return camera_.Expose(FrameAlbedo(i), lighting, options_.faults);
}

}  // namespace skill::sim
