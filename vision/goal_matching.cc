// Why this file is over 600 lines (issue 16's rule): it is one idea, finding an observation in an image, in
// sections that depend on each other's details: tiled SIFT detection with exact seams ("Tiles", "Scene"), the
// observation's features, and MatchObservation's four stages (ratio test, MSAC homography, plausibility,
// support and ambiguity). The split the review proposes (vision/scene_features.cc for the detection,
// vision/homography.cc for estimation and refinement, each stage of MatchObservation a function returning its
// rejection) is the next step; ECC refinement already lives apart (vision/ecc_alignment.cc).
#include "vision/goal_matching.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <iomanip>
#include <limits>
#include <numeric>
#include <sstream>
#include <thread>
#include <tuple>
#include <utility>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace skill::learning {
namespace {

// Keypoints found by two tiles near their common seam are the same keypoint when they agree to these
// tolerances (the tiles' pyramids agree to float rounding away from their borders).
constexpr float kSeamBandPx = 0.25f;
constexpr float kSameKeypointPx = 0.05f;
constexpr float kSameKeypointSizeRatio = 0.01f;
constexpr float kSameKeypointAngleDeg = 1.0f;

// The pixel budget never shrinks a scene below this scale (below it the doubled octave is coarser than native
// pixels and small patches find almost nothing).
constexpr double kMinBudgetScale = 0.5;

// Three significant digits: rejection reasons are read by operators.
std::string Fmt(double v) {
  std::ostringstream s;
  s << std::setprecision(3) << v;
  return s.str();
}

cv::Mat ToGrey(const cv::Mat& image, const char* what) {
  SKILL_THROW_UNLESS(!image.empty(), what << " must not be empty");
  SKILL_THROW_UNLESS(image.depth() == CV_8U && (image.channels() == 1 || image.channels() == 3),
                     what << " must be 8-bit BGR or grey (CV_8UC3 or CV_8UC1), got " << cv::typeToString(image.type()));
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  return grey;
}

cv::Ptr<cv::SIFT> MakeSift(const FeatureParams& p) {
  return cv::SIFT::create(0, p.octave_layers, p.contrast_threshold, p.edge_threshold, p.sigma);
}

int UnpackOctave(const cv::KeyPoint& k) {
  const int o = k.octave & 255;
  return o < 128 ? o : o - 256;
}

bool CanonicalLess(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  return std::tie(a.pt.y, a.pt.x, a.size, a.angle, a.response, a.octave, a.class_id) <
         std::tie(b.pt.y, b.pt.x, b.size, b.angle, b.response, b.octave, b.class_id);
}

struct Detection {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;  // CV_32F, one row per keypoint
};

// Keeps the keypoints (and their descriptor rows) whose index is listed, in the listed order.
Detection Gather(const Detection& d, const std::vector<int>& order) {
  Detection out;
  out.keypoints.reserve(order.size());
  out.descriptors.create(static_cast<int>(order.size()), d.descriptors.cols, CV_32F);
  for (std::size_t i = 0; i < order.size(); ++i) {
    out.keypoints.push_back(d.keypoints[order[i]]);
    d.descriptors.row(order[i]).copyTo(out.descriptors.row(static_cast<int>(i)));
  }
  return out;
}

// Sorts keypoints into the canonical order (OpenCV's SIFT gathers its keypoints from per-thread buffers).
Detection Canonical(const Detection& d) {
  std::vector<int> order(d.keypoints.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return CanonicalLess(d.keypoints[a], d.keypoints[b]); });
  return Gather(d, order);
}

// OpenCV 4.6's SIFT reports positions shifted by +0.25 px in x and y: it doubles the image with INTER_LINEAR
// (doubled pixel j lies at input j / 2 - 0.25, pixel-centre convention) but scales positions back by 1/2 alone.
// Measured: keypoints of an image and of its exact 180-degree rotation give x + x' - (W - 1) = 0.494 (2 x 0.247)
// over 2356 matches of graf1. The shift cancels for a pure translation but not under rotation (error (I - R) b,
// 0.71 px at 180 degrees), nor between images detected at different scales.
constexpr float kSiftPositionBiasPx = 0.25f;

Detection RunSift(const FeatureParams& p, const cv::Mat& grey, const cv::Mat& mask) {
  Detection d;
  MakeSift(p)->detectAndCompute(grey, mask, d.keypoints, d.descriptors);
  for (cv::KeyPoint& k : d.keypoints) k.pt -= cv::Point2f(kSiftPositionBiasPx, kSiftPositionBiasPx);
  if (d.descriptors.empty()) d.descriptors.create(0, 128, CV_32F);
  SKILL_DEMAND(d.descriptors.rows == static_cast<int>(d.keypoints.size()));
  SKILL_DEMAND(d.descriptors.type() == CV_32F);
  return d;
}

// ---- Tiles -----------------------------------------------------------------------------------------------------

struct Tile {
  cv::Rect core;    // a cell of the partition of the detection image
  cv::Rect window;  // the core grown by the overlap, clipped to the image; origin aligned to kTileAlignPx
};

// Boundaries 0 = b0 < b1 < ... < bn = length, inner ones multiples of `align`, as even as that allows. Fewer
// cells than asked when the length is too short for cells of at least two alignment units.
std::vector<int> Cuts(int length, int cells, int align) {
  cells = std::max(1, std::min(cells, length / (2 * align)));
  std::vector<int> b{0};
  for (int i = 1; i < cells; ++i) {
    const int cut = static_cast<int>(std::lround(static_cast<double>(length) * i / cells / align)) * align;
    if (cut > b.back() && cut < length) b.push_back(cut);
  }
  b.push_back(length);
  return b;
}

std::vector<Tile> MakeTiles(cv::Size size, int count, int overlap) {
  const int align = FeatureParams::kTileAlignPx;
  // The factorisation cols x rows = count whose cells are closest to square (least seam length).
  int best_cols = 1;
  double best_score = std::numeric_limits<double>::infinity();
  for (int cols = 1; cols <= count; ++cols) {
    if (count % cols != 0) continue;
    const int rows = count / cols;
    const double aspect = (static_cast<double>(size.width) / cols) / (static_cast<double>(size.height) / rows);
    const double score = std::abs(std::log(aspect));
    if (score < best_score) {
      best_score = score;
      best_cols = cols;
    }
  }
  const std::vector<int> xs = Cuts(size.width, best_cols, align);
  const std::vector<int> ys = Cuts(size.height, count / best_cols, align);
  std::vector<Tile> tiles;
  for (std::size_t r = 0; r + 1 < ys.size(); ++r) {
    for (std::size_t c = 0; c + 1 < xs.size(); ++c) {
      Tile t;
      t.core = cv::Rect(cv::Point(xs[c], ys[r]), cv::Point(xs[c + 1], ys[r + 1]));
      const int x0 = std::max(0, (t.core.x - overlap) / align * align);
      const int y0 = std::max(0, (t.core.y - overlap) / align * align);
      const int x1 = std::min(size.width, t.core.br().x + overlap);
      const int y1 = std::min(size.height, t.core.br().y + overlap);
      t.window = cv::Rect(cv::Point(x0, y0), cv::Point(x1, y1));
      tiles.push_back(t);
    }
  }
  return tiles;
}

// Whether a keypoint at continuous coordinate v (pixel-centre convention) lies in the cells [lo, hi) of an axis
// of length n, grown by `band` on inner sides (outer sides are open: the image edge is not a seam).
bool InCells(float v, int lo, int hi, int n, float band) {
  const float a = lo == 0 ? -std::numeric_limits<float>::infinity() : static_cast<float>(lo) - 0.5f - band;
  const float b = hi == n ? std::numeric_limits<float>::infinity() : static_cast<float>(hi) - 0.5f + band;
  return v >= a && v < b;
}

// Whether p lies on the pixels of r (pixel-centre convention: pixel i covers [i - 0.5, i + 0.5)).
bool InsidePixels(const cv::Point2f& p, const cv::Rect& r) {
  return p.x >= r.x - 0.5f && p.x < r.br().x - 0.5f && p.y >= r.y - 0.5f && p.y < r.br().y - 0.5f;
}

bool SameKeypoint(const cv::KeyPoint& a, const cv::KeyPoint& b) {
  float dangle = std::abs(a.angle - b.angle);
  dangle = std::min(dangle, 360.0f - dangle);
  return std::abs(a.pt.x - b.pt.x) < kSameKeypointPx && std::abs(a.pt.y - b.pt.y) < kSameKeypointPx &&
         std::abs(a.size - b.size) < kSameKeypointSizeRatio * std::max(a.size, b.size) &&
         dangle < kSameKeypointAngleDeg;
}

// SIFT on each tile's window; keypoints in detection-image coordinates, each kept by the tile whose core
// contains it (plus a thin band across the seams, merged afterwards so float rounding at a seam neither drops
// nor doubles a keypoint). Tiles are processed by `threads` workers pulling from a shared counter; results are
// merged in tile order, so the outcome does not depend on scheduling.
Detection DetectTiled(const cv::Mat& grey, const FeatureParams& p, int threads) {
  const int tile_count = threads == 1 ? 1 : threads * p.tiles_per_thread;
  const std::vector<Tile> tiles = MakeTiles(grey.size(), tile_count, p.tile_overlap_px);
  if (tiles.size() == 1) return RunSift(p, grey, cv::Mat());

  std::vector<Detection> results(tiles.size());
  std::vector<std::exception_ptr> errors(tiles.size());
  std::atomic<std::size_t> next{0};
  auto work = [&]() {
    for (std::size_t i = next++; i < tiles.size(); i = next++) {
      try {
        const Tile& t = tiles[i];
        Detection d = RunSift(p, grey(t.window), cv::Mat());
        std::vector<int> keep;
        for (int k = 0; k < static_cast<int>(d.keypoints.size()); ++k) {
          cv::KeyPoint& kp = d.keypoints[k];
          kp.pt += cv::Point2f(static_cast<float>(t.window.x), static_cast<float>(t.window.y));
          if (InCells(kp.pt.x, t.core.x, t.core.br().x, grey.cols, kSeamBandPx) &&
              InCells(kp.pt.y, t.core.y, t.core.br().y, grey.rows, kSeamBandPx)) {
            keep.push_back(k);
          }
        }
        results[i] = Gather(d, keep);
      } catch (...) {
        errors[i] = std::current_exception();
      }
    }
  };
  // OpenCV's pool (TBB here) rather than fresh std::threads: a fresh thread's malloc arena hands the pyramid's
  // ~100 MB back to the kernel after every call and faults it in again (measured: 220 ms instead of 60 ms for a
  // 900 x 900 roi on 2 tiles). SIFT's own parallel loops run serially inside ours (OpenCV does not nest them).
  const int workers = std::min<int>(threads, static_cast<int>(tiles.size()));
  cv::parallel_for_(
      cv::Range(0, workers),
      [&](const cv::Range& r) {
        for (int w = r.start; w < r.end; ++w) work();
      },
      workers);
  for (const std::exception_ptr& e : errors) {
    if (e) std::rethrow_exception(e);
  }

  // Merge in tile order. A keypoint in a seam band that an earlier tile also found is dropped; one only this
  // tile found is kept even outside its core (its neighbour lost it to float rounding at the cut).
  Detection all;
  std::vector<int> tile_of;
  for (std::size_t i = 0; i < results.size(); ++i) {
    all.keypoints.insert(all.keypoints.end(), results[i].keypoints.begin(), results[i].keypoints.end());
    tile_of.insert(tile_of.end(), results[i].keypoints.size(), static_cast<int>(i));
  }
  std::vector<cv::Mat> rows;
  for (const Detection& r : results) rows.push_back(r.descriptors);
  cv::vconcat(rows, all.descriptors);

  std::vector<int> banded;  // keypoints outside their own core, or within the band inside it
  for (int k = 0; k < static_cast<int>(all.keypoints.size()); ++k) {
    const cv::Rect& core = tiles[tile_of[k]].core;
    const cv::Point2f& pt = all.keypoints[k].pt;
    const cv::Rect inner(core.x + 1, core.y + 1, std::max(0, core.width - 2), std::max(0, core.height - 2));
    if (!InsidePixels(pt, inner)) banded.push_back(k);
  }
  std::vector<char> drop(all.keypoints.size(), 0);
  for (std::size_t a = 0; a < banded.size(); ++a) {
    for (std::size_t b = a + 1; b < banded.size(); ++b) {
      const int i = banded[a];
      const int j = banded[b];
      if (drop[i] || drop[j] || tile_of[i] == tile_of[j]) continue;
      if (SameKeypoint(all.keypoints[i], all.keypoints[j])) drop[std::max(i, j)] = 1;  // later tile's copy
    }
  }
  std::vector<int> keep;
  for (int k = 0; k < static_cast<int>(all.keypoints.size()); ++k) {
    if (!drop[k]) keep.push_back(k);
  }
  return Gather(all, keep);
}

// Saves OpenCV's per-thread RNG and restores it on scope exit: FLANN's randomised KD-trees draw from it.
class ScopedRngState {
 public:
  explicit ScopedRngState(std::uint64_t seed) : saved_(cv::theRNG().state) {
    cv::theRNG() = cv::RNG(static_cast<std::uint64_t>(seed));
  }
  ~ScopedRngState() { cv::theRNG().state = saved_; }
  ScopedRngState(const ScopedRngState&) = delete;
  ScopedRngState& operator=(const ScopedRngState&) = delete;

 private:
  std::uint64_t saved_;
};

// The homogeneous coordinate of H * (x, y, 1).
double W(const cv::Matx33d& h, double x, double y) { return h(2, 0) * x + h(2, 1) * y + h(2, 2); }


double Residual(const cv::Matx33d& h, const cv::Point2f& src, const cv::Point2f& dst) {
  const cv::Point2d m = ApplyHomography(h, cv::Point2d(src));
  return std::hypot(m.x - dst.x, m.y - dst.y);
}

// Inliers of `h` among the correspondences (residual below the threshold).
std::vector<char> Inliers(const cv::Matx33d& h, const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst,
                          double threshold) {
  std::vector<char> in(src.size());
  for (std::size_t i = 0; i < src.size(); ++i) in[i] = W(h, src[i].x, src[i].y) > 0 && Residual(h, src[i], dst[i]) < threshold;
  return in;
}

int Count(const std::vector<char>& mask) { return static_cast<int>(std::count(mask.begin(), mask.end(), 1)); }

bool ToMatx(const cv::Mat& m, cv::Matx33d& out) {
  if (m.empty() || m.rows != 3 || m.cols != 3) return false;
  cv::Mat d;
  m.convertTo(d, CV_64F);
  out = cv::Matx33d(d.ptr<double>());
  if (std::abs(out(2, 2)) < 1e-12) return false;
  out *= 1.0 / out(2, 2);
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(out.val[i])) return false;
  }
  return true;
}

// MSAC (seeded, single-threaded) on the correspondences, then, if asked, least squares (DLT + Levenberg-Marquardt
// on the reprojection error) on the inliers and re-selection until the inlier set is stable: the MSAC model
// comes from a minimal sample and its local optimisation, the refined one from every inlier. False (with the
// reason) when no model is found.
bool EstimateHomography(const std::vector<cv::Point2f>& src, const std::vector<cv::Point2f>& dst, const MatchParams& p,
                        cv::Matx33d& h, std::vector<char>& in, std::string& failure) {
  cv::UsacParams usac;
  usac.score = cv::SCORE_METHOD_MSAC;
  usac.sampler = cv::SAMPLING_UNIFORM;
  usac.loMethod = cv::LOCAL_OPTIM_INNER_LO;
  usac.threshold = p.reprojection_threshold_px;
  usac.confidence = p.confidence;
  usac.maxIterations = p.max_iterations;
  usac.isParallel = false;
  usac.randomGeneratorState = static_cast<int>(p.seed & 0x7fffffffu);
  try {
    cv::Mat mask;
    if (!ToMatx(cv::findHomography(src, dst, mask, usac), h)) {
      failure = "no consistent homography";
      return false;
    }
  } catch (const cv::Exception& e) {
    failure = "homography estimation failed (" + e.err + ")";
    return false;
  }
  in = Inliers(h, src, dst, p.reprojection_threshold_px);
  if (!p.refine) return true;
  for (int iteration = 0; iteration < 5 && Count(in) >= 4; ++iteration) {
    std::vector<cv::Point2f> s;
    std::vector<cv::Point2f> t;
    for (std::size_t i = 0; i < src.size(); ++i) {
      if (in[i]) {
        s.push_back(src[i]);
        t.push_back(dst[i]);
      }
    }
    cv::Matx33d fitted;
    try {
      if (!ToMatx(cv::findHomography(s, t, 0), fitted)) break;
    } catch (const cv::Exception&) {
      break;
    }
    std::vector<char> next = Inliers(fitted, src, dst, p.reprojection_threshold_px);
    if (Count(next) < 4) break;
    h = fitted;
    const bool stable = next == in;
    in = std::move(next);
    if (stable) break;
  }
  return true;
}

ObservationMatch Reject(ObservationMatch m, std::string reason) {
  m.found = false;
  m.quality = 0;
  m.rejection = std::move(reason);
  return m;
}

}  // namespace

cv::Point2d ApplyHomography(const cv::Matx33d& h, const cv::Point2d& p) {
  const double w = W(h, p.x, p.y);
  return {(h(0, 0) * p.x + h(0, 1) * p.y + h(0, 2)) / w, (h(1, 0) * p.x + h(1, 1) * p.y + h(1, 2)) / w};
}

// ---- Parameters ------------------------------------------------------------------------------------------------

void FeatureParams::CheckInvariants() const {
  SKILL_THROW_UNLESS(octave_layers >= 1 && octave_layers <= 10, "FeatureParams.octave_layers must be in [1, 10], got "
                                                                    << octave_layers);
  SKILL_THROW_UNLESS(std::isfinite(contrast_threshold) && contrast_threshold >= 0.0,
                     "FeatureParams.contrast_threshold must be finite and >= 0, got " << contrast_threshold);
  SKILL_THROW_UNLESS(std::isfinite(edge_threshold) && edge_threshold > 0.0,
                     "FeatureParams.edge_threshold must be finite and > 0, got " << edge_threshold);
  SKILL_THROW_UNLESS(std::isfinite(sigma) && sigma > 0.0, "FeatureParams.sigma must be finite and > 0, got " << sigma);
  SKILL_THROW_UNLESS(max_features >= 0, "FeatureParams.max_features must be >= 0 (0 = all), got " << max_features);
  SKILL_THROW_UNLESS(std::isfinite(scene_scale) && scene_scale >= 0.125 && scene_scale <= 1.0,
                     "FeatureParams.scene_scale must be in [0.125, 1], got " << scene_scale);
  SKILL_THROW_UNLESS(max_scene_pixels >= 0, "FeatureParams.max_scene_pixels must be >= 0 (0 = no budget), got "
                                                 << max_scene_pixels);
  SKILL_THROW_UNLESS(roi_margin_px >= 0, "FeatureParams.roi_margin_px must be >= 0, got " << roi_margin_px);
  SKILL_THROW_UNLESS(threads >= 0 && threads <= 256, "FeatureParams.threads must be in [0, 256] (0 = hardware), got "
                                                         << threads);
  SKILL_THROW_UNLESS(tiles_per_thread >= 1 && tiles_per_thread <= 16,
                     "FeatureParams.tiles_per_thread must be in [1, 16], got " << tiles_per_thread);
  SKILL_THROW_UNLESS(tile_overlap_px >= 0, "FeatureParams.tile_overlap_px must be >= 0, got " << tile_overlap_px);
  SKILL_THROW_UNLESS(flann_trees >= 1 && flann_trees <= 16, "FeatureParams.flann_trees must be in [1, 16], got "
                                                                << flann_trees);
}

void MatchParams::CheckInvariants() const {
  SKILL_THROW_UNLESS(std::isfinite(ratio) && ratio > 0.0 && ratio <= 1.0,
                     "MatchParams.ratio must be in (0, 1], got " << ratio);
  SKILL_THROW_UNLESS(flann_checks >= 1, "MatchParams.flann_checks must be >= 1, got " << flann_checks);
  SKILL_THROW_UNLESS(min_inliers >= 4, "MatchParams.min_inliers must be >= 4 (a homography needs 4), got "
                                           << min_inliers);
  SKILL_THROW_UNLESS(min_weak_matches == 0 || min_weak_matches >= 4,
                     "MatchParams.min_weak_matches must be 0 or >= 4 (a homography needs 4), got " << min_weak_matches);
  SKILL_THROW_UNLESS(std::isfinite(reprojection_threshold_px) && reprojection_threshold_px > 0.0,
                     "MatchParams.reprojection_threshold_px must be finite and > 0, got " << reprojection_threshold_px);
  SKILL_THROW_UNLESS(std::isfinite(confidence) && confidence > 0.0 && confidence < 1.0,
                     "MatchParams.confidence must be in (0, 1), got " << confidence);
  SKILL_THROW_UNLESS(max_iterations >= 1, "MatchParams.max_iterations must be >= 1, got " << max_iterations);
  SKILL_THROW_UNLESS(std::isfinite(min_scale) && std::isfinite(max_scale) && min_scale > 0.0 && min_scale <= max_scale,
                     "MatchParams.min_scale and max_scale must be finite with 0 < min_scale <= max_scale, got ["
                         << min_scale << ", " << max_scale << "]");
  SKILL_THROW_UNLESS(std::isfinite(max_anisotropy) && max_anisotropy >= 1.0,
                     "MatchParams.max_anisotropy must be finite and >= 1, got " << max_anisotropy);
  SKILL_THROW_UNLESS(std::isfinite(max_perspective) && max_perspective >= 1.0,
                     "MatchParams.max_perspective must be finite and >= 1, got " << max_perspective);
  SKILL_THROW_UNLESS(std::isfinite(min_inlier_spread) && min_inlier_spread >= 0.0 && min_inlier_spread <= 1.0,
                     "MatchParams.min_inlier_spread must be in [0, 1], got " << min_inlier_spread);
  SKILL_THROW_UNLESS(std::isfinite(ambiguity_ratio) && ambiguity_ratio >= 0.0,
                     "MatchParams.ambiguity_ratio must be finite and >= 0 (0 = no check), got " << ambiguity_ratio);
}

// ---- Scene -----------------------------------------------------------------------------------------------------

void SceneFeatures::KnnMatch2(const cv::Mat& queries, int checks, cv::Mat& indices, cv::Mat& squared_distances) const {
  SKILL_THROW_UNLESS(index_ != nullptr, "scene has " << keypoints_.size() << " keypoints; a 2-nearest search needs 2");
  SKILL_THROW_UNLESS(queries.type() == CV_32F && queries.cols == descriptors_.cols,
                     "queries must be CV_32F with " << descriptors_.cols << " columns, got "
                                                    << cv::typeToString(queries.type()) << " with " << queries.cols);
  index_->knnSearch(queries, indices, squared_distances, 2, cv::flann::SearchParams(checks));
}

SceneFeatures DetectSceneFeatures(const cv::Mat& image, const cv::Rect& roi, const FeatureParams& params) {
  params.CheckInvariants();
  const cv::Mat grey = ToGrey(image, "scene image");
  const cv::Rect whole(0, 0, grey.cols, grey.rows);
  SKILL_THROW_UNLESS(roi.width >= 0 && roi.height >= 0,
                     "scene roi must have a non-negative size, got " << roi.width << " x " << roi.height);
  const cv::Rect searched = roi.area() == 0 ? whole : (roi & whole);
  SKILL_THROW_UNLESS(searched.area() > 0, "scene roi " << roi << " does not overlap the " << grey.cols << " x "
                                                       << grey.rows << " image");

  const int m = params.roi_margin_px;
  const cv::Rect detected = cv::Rect(searched.x - m, searched.y - m, searched.width + 2 * m, searched.height + 2 * m) &
                            whole;
  cv::Mat work = grey(detected);
  double scale = params.scene_scale;
  if (params.max_scene_pixels > 0 && detected.area() * scale * scale > params.max_scene_pixels) {
    scale = std::max(kMinBudgetScale, std::sqrt(static_cast<double>(params.max_scene_pixels) / detected.area()));
  }
  double sx = 1.0;
  double sy = 1.0;
  if (scale < 1.0) {
    const cv::Size small(std::max(1, static_cast<int>(std::lround(detected.width * scale))),
                         std::max(1, static_cast<int>(std::lround(detected.height * scale))));
    cv::Mat resized;
    cv::resize(work, resized, small, 0, 0, cv::INTER_AREA);
    work = resized;
    sx = static_cast<double>(small.width) / detected.width;
    sy = static_cast<double>(small.height) / detected.height;
  }

  const int threads =
      params.threads == 0 ? std::max(1, static_cast<int>(std::thread::hardware_concurrency())) : params.threads;
  Detection d = DetectTiled(work, params, threads);

  // Back to native pixels of the whole image (INTER_AREA maps pixel centres: x = (x' + 0.5) / s - 0.5), keeping
  // what lies in the searched region.
  std::vector<int> keep;
  for (int k = 0; k < static_cast<int>(d.keypoints.size()); ++k) {
    cv::KeyPoint& kp = d.keypoints[k];
    kp.pt.x = static_cast<float>(detected.x + (kp.pt.x + 0.5) / sx - 0.5);
    kp.pt.y = static_cast<float>(detected.y + (kp.pt.y + 0.5) / sy - 0.5);
    kp.size = static_cast<float>(kp.size / std::sqrt(sx * sy));
    if (InsidePixels(kp.pt, searched)) keep.push_back(k);
  }
  d = Canonical(Gather(d, keep));

  if (params.max_features > 0 && static_cast<int>(d.keypoints.size()) > params.max_features) {
    std::vector<int> order(d.keypoints.size());
    std::iota(order.begin(), order.end(), 0);
    // The strongest first; the canonical order (the index) breaks ties.
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return d.keypoints[a].response > d.keypoints[b].response; });
    order.resize(params.max_features);
    std::sort(order.begin(), order.end());
    d = Gather(d, order);
  }

  SceneFeatures s;
  s.keypoints_ = std::move(d.keypoints);
  s.descriptors_ = d.descriptors;
  s.image_size_ = grey.size();
  s.roi_ = searched;
  s.detection_scale_ = std::sqrt(sx * sy);
  if (s.keypoints_.size() >= 2) {
    const ScopedRngState rng(params.seed);
    s.index_ = std::make_shared<cv::flann::Index>();
    s.index_->build(s.descriptors_, cv::flann::KDTreeIndexParams(params.flann_trees), cvflann::FLANN_DIST_L2);
  }
  return s;
}

// ---- Observation -----------------------------------------------------------------------------------------------

ObservationFeatures DetectObservationFeatures(const Observation& observation, const FeatureParams& params) {
  params.CheckInvariants();
  const cv::Mat grey = ToGrey(observation.image, "observation image");
  if (!observation.mask.empty()) {
    SKILL_THROW_UNLESS(observation.mask.type() == CV_8UC1,
                       "observation mask must be CV_8UC1, got " << cv::typeToString(observation.mask.type()));
    SKILL_THROW_UNLESS(observation.mask.size() == grey.size(), "observation mask is " << observation.mask.size()
                                                                   << " but the image is " << grey.size());
  }
  const cv::Point2d& c = observation.centre;
  SKILL_THROW_UNLESS(std::isfinite(c.x) && std::isfinite(c.y) && c.x >= 0.0 && c.y >= 0.0 && c.x <= grey.cols - 1 &&
                         c.y <= grey.rows - 1,
                     "observation centre " << c << " lies outside the " << grey.cols << " x " << grey.rows
                                           << " patch (0 <= x <= " << grey.cols - 1 << ", 0 <= y <= "
                                           << grey.rows - 1 << ")");

  Detection d = Canonical(RunSift(params, grey, observation.mask));
  ObservationFeatures o;
  o.keypoints = std::move(d.keypoints);
  o.descriptors = d.descriptors;
  o.patch_size = grey.size();
  o.centre = c;
  return o;
}

// ---- Matching --------------------------------------------------------------------------------------------------

std::optional<LocalGeometry> LocalHomographyGeometry(const cv::Matx33d& h, const cv::Point2d& p) {
  const double w = W(h, p.x, p.y);
  if (!(w > 0.0)) return std::nullopt;
  const cv::Point2d q = ApplyHomography(h, p);
  // d(u, v) / d(x, y) of u = (h0 . p~) / w, v = (h1 . p~) / w.
  const double a = (h(0, 0) - q.x * h(2, 0)) / w;
  const double b = (h(0, 1) - q.x * h(2, 1)) / w;
  const double c = (h(1, 0) - q.y * h(2, 0)) / w;
  const double d = (h(1, 1) - q.y * h(2, 1)) / w;
  const double det = a * d - b * c;
  if (!(det > 0.0)) return std::nullopt;
  // Singular values of a 2x2 matrix: sqrt of the eigenvalues of J^T J.
  const double f = a * a + b * b + c * c + d * d;
  const double disc = std::sqrt(std::max(0.0, f * f - 4.0 * det * det));
  const double s1 = std::sqrt((f + disc) / 2.0);
  const double s2 = det / s1;
  LocalGeometry g;
  g.scale = std::sqrt(det);
  g.anisotropy = s1 / s2;
  // For det J > 0 the rotation of the polar decomposition turns by atan2(c - b, a + d) from the image's +x towards
  // its +y axis, which points down the screen: clockwise as seen. Negate for counter-clockwise positive.
  g.rotation_rad = -std::atan2(c - b, a + d);
  if (g.rotation_rad <= -M_PI) g.rotation_rad += 2.0 * M_PI;
  return g;
}

ObservationMatch MatchObservation(const ObservationFeatures& o, const SceneFeatures& scene, const MatchParams& p) {
  p.CheckInvariants();
  SKILL_THROW_UNLESS(o.descriptors.rows == static_cast<int>(o.keypoints.size()),
                     "observation features have " << o.keypoints.size() << " keypoints but " << o.descriptors.rows
                                                  << " descriptor rows");
  SKILL_THROW_UNLESS(o.keypoints.empty() || o.descriptors.type() == CV_32F,
                     "observation descriptors must be CV_32F, got " << cv::typeToString(o.descriptors.type()));
  SKILL_THROW_UNLESS(o.patch_size.width > 0 && o.patch_size.height > 0,
                     "observation patch size must be positive, got " << o.patch_size);

  ObservationMatch m;
  // Observation keypoints finer than the scene's finest octave have no counterpart there: the scene's doubled
  // octave at detection scale s sits at native octave -1 + log2(1 / s).
  const int min_octave = -1 + static_cast<int>(std::floor(std::log2(1.0 / scene.detection_scale()) + 1e-6));
  std::vector<int> usable;
  for (int k = 0; k < static_cast<int>(o.keypoints.size()); ++k) {
    if (UnpackOctave(o.keypoints[k]) >= min_octave) usable.push_back(k);
  }
  if (static_cast<int>(usable.size()) < p.min_inliers) {
    std::string reason = "too few observation features: " + std::to_string(usable.size()) + " < " +
                         std::to_string(p.min_inliers);
    if (usable.size() < o.keypoints.size()) {
      reason += " (of " + std::to_string(o.keypoints.size()) + ", octaves >= " + std::to_string(min_octave) +
                " at scene scale " + Fmt(scene.detection_scale()) + ")";
    }
    return Reject(m, reason);
  }
  if (scene.keypoints().size() < 2) {
    return Reject(m, "too few scene features: " + std::to_string(scene.keypoints().size()) + " < 2");
  }
  cv::Mat queries = o.descriptors;
  if (usable.size() < o.keypoints.size()) {
    queries.create(static_cast<int>(usable.size()), o.descriptors.cols, CV_32F);
    for (std::size_t i = 0; i < usable.size(); ++i) o.descriptors.row(usable[i]).copyTo(queries.row(static_cast<int>(i)));
  }

  // Nearest two scene descriptors of each observation descriptor; FLANN's L2 distances are squared.
  cv::Mat nn;
  cv::Mat dist;
  scene.KnnMatch2(queries, p.flann_checks, nn, dist);
  struct Candidate {
    int obs;
    int scene;
    float d;
  };
  std::vector<Candidate> candidates;
  const float ratio2 = static_cast<float>(p.ratio * p.ratio);
  for (int i = 0; i < nn.rows; ++i) {
    const int j0 = nn.at<int>(i, 0);
    const int j1 = nn.at<int>(i, 1);
    if (j0 < 0 || j1 < 0) continue;
    if (dist.at<float>(i, 0) < ratio2 * dist.at<float>(i, 1)) candidates.push_back({usable[i], j0, dist.at<float>(i, 0)});
  }
  if (p.unique_scene_keypoints) {
    // Nearest correspondence per scene keypoint, then one per pair of locations.
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& a, const Candidate& b) { return std::tie(a.scene, a.d, a.obs) < std::tie(b.scene, b.d, b.obs); });
    candidates.erase(std::unique(candidates.begin(), candidates.end(),
                                 [](const Candidate& a, const Candidate& b) { return a.scene == b.scene; }),
                     candidates.end());
    auto key = [&](const Candidate& c) {
      const cv::Point2f& s = o.keypoints[c.obs].pt;
      const cv::Point2f& t = scene.keypoints()[c.scene].pt;
      return std::make_tuple(s.x, s.y, t.x, t.y);
    };
    std::sort(candidates.begin(), candidates.end(), [&](const Candidate& a, const Candidate& b) {
      return std::make_tuple(key(a), a.d, a.obs) < std::make_tuple(key(b), b.d, b.obs);
    });
    candidates.erase(std::unique(candidates.begin(), candidates.end(),
                                 [&](const Candidate& a, const Candidate& b) { return key(a) == key(b); }),
                     candidates.end());
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& a, const Candidate& b) { return a.obs < b.obs; });
  m.matches = static_cast<int>(candidates.size());
  const bool too_few_matches = m.matches < p.min_inliers;
  const std::string too_few = "too few matches: " + std::to_string(m.matches) + " < " + std::to_string(p.min_inliers);
  if (too_few_matches && (p.min_weak_matches == 0 || m.matches < p.min_weak_matches)) return Reject(m, too_few);

  std::vector<cv::Point2f> src;
  std::vector<cv::Point2f> dst;
  for (const Candidate& c : candidates) {
    src.push_back(o.keypoints[c.obs].pt);
    dst.push_back(scene.keypoints()[c.scene].pt);
  }

  cv::Matx33d h;
  std::vector<char> in;
  std::string failure;
  if (!EstimateHomography(src, dst, p, h, in, failure)) {
    return Reject(m, too_few_matches ? too_few : failure + " on " + std::to_string(m.matches) + " matches");
  }
  m.homography = h;
  m.inliers = Count(in);
  double sum2 = 0.0;
  std::vector<cv::Point2f> inlier_src;
  for (std::size_t i = 0; i < src.size(); ++i) {
    if (!in[i]) continue;
    const double r = Residual(h, src[i], dst[i]);
    sum2 += r * r;
    inlier_src.push_back(src[i]);
    m.inlier_points.push_back(dst[i]);
  }
  m.inlier_rms_px = m.inliers > 0 ? std::sqrt(sum2 / m.inliers) : 0.0;
  if (too_few_matches) return Reject(m, too_few);  // the weak homography kept for a refinement
  if (m.inliers < p.min_inliers) {
    return Reject(m, "too few inliers: " + std::to_string(m.inliers) + " < " + std::to_string(p.min_inliers));
  }

  // The patch outline: in front of the camera (w > 0), convex and with the patch's orientation (not folded or
  // mirrored).
  const double wmax = o.patch_size.width - 1.0;
  const double hmax = o.patch_size.height - 1.0;
  const cv::Point2d corners[4] = {{0, 0}, {wmax, 0}, {wmax, hmax}, {0, hmax}};
  double w_lo = std::numeric_limits<double>::infinity();
  double w_hi = 0.0;
  for (const cv::Point2d& c : corners) {
    const double w = W(h, c.x, c.y);
    if (!(w > 0.0)) return Reject(m, "implausible homography: the patch outline crosses the horizon (w = " + Fmt(w) + ")");
    w_lo = std::min(w_lo, w);
    w_hi = std::max(w_hi, w);
  }
  cv::Point2d mapped[4];
  for (int i = 0; i < 4; ++i) {
    mapped[i] = ApplyHomography(h, corners[i]);
    m.outline.emplace_back(mapped[i]);
  }
  for (int i = 0; i < 4; ++i) {
    const cv::Point2d e1 = mapped[(i + 1) % 4] - mapped[i];
    const cv::Point2d e2 = mapped[(i + 2) % 4] - mapped[(i + 1) % 4];
    if (!(e1.cross(e2) > 0.0)) {
      return Reject(m, "implausible homography: the mapped patch outline is folded, mirrored or not convex");
    }
  }
  const std::optional<LocalGeometry> g = LocalHomographyGeometry(h, o.centre);
  if (!g) return Reject(m, "implausible homography: singular or mirrored at the centre");
  m.scale = g->scale;
  m.anisotropy = g->anisotropy;
  m.rotation_rad = g->rotation_rad;
  m.centre = ApplyHomography(h, o.centre);
  if (g->scale < p.min_scale || g->scale > p.max_scale) {
    return Reject(m, "implausible homography: scale " + Fmt(g->scale) + " outside [" + Fmt(p.min_scale) + ", " +
                         Fmt(p.max_scale) + "]");
  }
  if (g->anisotropy > p.max_anisotropy) {
    return Reject(m, "implausible homography: anisotropy " + Fmt(g->anisotropy) + " > " + Fmt(p.max_anisotropy));
  }
  const double perspective = w_hi / w_lo;
  if (perspective > p.max_perspective) {
    return Reject(m, "implausible homography: perspective " + Fmt(perspective) + " > " + Fmt(p.max_perspective) +
                         " (ratio of w across the patch outline)");
  }
  const cv::Size& image = scene.image_size();
  if (!(m.centre.x >= -0.5 && m.centre.y >= -0.5 && m.centre.x < image.width - 0.5 && m.centre.y < image.height - 0.5)) {
    std::ostringstream s;
    s << "centre maps outside the scene image: (" << Fmt(m.centre.x) << ", " << Fmt(m.centre.y) << ") not in "
      << image.width << " x " << image.height;
    return Reject(m, s.str());
  }
  std::vector<cv::Point2f> hull;
  cv::convexHull(inlier_src, hull);
  const double spread = cv::contourArea(hull) / (static_cast<double>(o.patch_size.width) * o.patch_size.height);
  if (spread < p.min_inlier_spread) {
    return Reject(m, "inliers too clustered: their hull covers " + Fmt(spread) + " of the patch < " +
                         Fmt(p.min_inlier_spread));
  }

  if (p.ambiguity_ratio > 0.0) {
    // A second instance among the remaining correspondences (an identical part elsewhere): the ratio test cannot
    // tell the copies apart, so each keeps a random share of the matches and the larger share wins by chance.
    std::vector<cv::Point2f> rest_src;
    std::vector<cv::Point2f> rest_dst;
    for (std::size_t i = 0; i < src.size(); ++i) {
      if (!in[i]) {
        rest_src.push_back(src[i]);
        rest_dst.push_back(dst[i]);
      }
    }
    const double needed = std::max<double>(p.min_inliers, p.ambiguity_ratio * m.inliers);
    // MSAC never stops early when no model exists (the usual case), so give it only the iterations that find a
    // model of `needed` inliers among the rest with the stopping confidence.
    MatchParams second = p;
    const double share = std::min(1.0, needed / std::max<std::size_t>(1, rest_src.size()));
    second.max_iterations = std::clamp(
        static_cast<int>(std::ceil(std::log(1.0 - p.confidence) / std::log1p(-std::pow(share, 4) + 1e-12))), 1,
        p.max_iterations);
    cv::Matx33d h2;
    std::vector<char> in2;
    std::string ignored;
    if (static_cast<double>(rest_src.size()) >= needed &&
        EstimateHomography(rest_src, rest_dst, second, h2, in2, ignored) && Count(in2) >= needed) {
      const std::optional<LocalGeometry> g2 = LocalHomographyGeometry(h2, o.centre);
      const double separation = 0.25 * g->scale * std::hypot(o.patch_size.width, o.patch_size.height);
      if (g2 && g2->scale >= p.min_scale && g2->scale <= p.max_scale) {
        const cv::Point2d other = ApplyHomography(h2, o.centre);
        if (cv::norm(other - m.centre) > separation) {
          std::ostringstream r;
          r << "ambiguous: a second instance with " << Count(in2) << " inliers (>= " << Fmt(p.ambiguity_ratio)
            << " x " << m.inliers << ") maps the centre to (" << Fmt(other.x) << ", " << Fmt(other.y) << ")";
          return Reject(m, r.str());
        }
      }
    }
  }

  m.found = true;
  const double fraction = static_cast<double>(m.inliers) / m.matches;
  const double support = 1.0 - std::exp(-m.inliers / (2.0 * p.min_inliers));
  const double precision = std::max(0.0, 1.0 - m.inlier_rms_px / p.reprojection_threshold_px);
  m.quality = std::clamp(fraction * support * precision, 0.0, 1.0);
  return m;
}

}  // namespace skill::learning
