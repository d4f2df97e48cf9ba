// Finding a stored observation in a new camera image: the FindBestMatch, FindPickPoint and FindPlacePoint steps of
// the improved VSL algorithm (paper 2.5, Algorithm 2). The paper matched SURF features and rejected outliers with
// MSAC; Debian's OpenCV has no SURF, so this uses SIFT (localised to ~0.1-0.4 px), a FLANN KD-tree with Lowe's
// ratio test, an MSAC homography (cv::findHomography with UsacParams), a least-squares refinement on the inliers,
// and plausibility checks that turn an unreliable match into a rejection with a reason rather than a wrong goal.
//
// Scene features are detected once per camera image (in the region of interest, in parallel tiles, optionally at
// half size; see FeatureParams) and matched by every observation of the task.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace cv::flann {
class Index;
}  // namespace cv::flann

namespace skill::learning {

/// How SIFT features are detected, in scenes and in observations.
///
/// The defaults meet the goal-generalisation bar (4 pre-pick + 4 peg-in-hole observations on a 1920 x 1080
/// image in <= 300 ms on 2 cores, scene detection included) with margin and sub-pixel accuracy: ~80 ms median
/// for a 900 x 900 workspace roi or the whole frame on the synthetic cell, centres within 0.1-0.25 px
/// (bench/bench_vision.cc measures every option, with its accuracy).
///
/// Keypoint positions are corrected for OpenCV 4.6's SIFT shift of +0.25 px in x and y (its doubled image is
/// resampled with the pixel-centre convention, its positions halved without it), which otherwise costs up to
/// 0.7 px at the centre of a turned part.
struct FeatureParams {
  // cv::SIFT::create arguments (Lowe's values are OpenCV's defaults).
  int octave_layers = 3;            ///< scales per octave
  double contrast_threshold = 0.04; ///< DoG contrast threshold (OpenCV divides it by octave_layers)
  double edge_threshold = 10.0;     ///< principal-curvature ratio bound that rejects edge responses
  double sigma = 1.6;               ///< blur of the first octave's base level
  /// Keep only the strongest N keypoints by response (0 = all). Applied to the whole image after the tiles are
  /// merged, with a deterministic tie-break, so the cap does not depend on the tiling.
  int max_features = 0;

  /// Largest scale at which scene images are detected, in [0.125, 1]. OpenCV 4.6's SIFT always upsamples its
  /// input x2 for its first octave, which holds about half the keypoints and costs ~3/4 of the time. At 0.5 the
  /// scene is shrunk to half size (area averaging), so the doubled octave lies on the native pixel grid:
  /// ~4x faster, but the native doubled octave's keypoints (sigma < ~1.6 px) are lost, which costs small
  /// patches most of their matches (graf 120 px patches: 7 of 88 grid locations found instead of 40).
  /// Keypoints are always reported in native pixels. Observations are always detected at native resolution.
  double scene_scale = 1.0;
  /// Pixel budget of a scene detection (0 = none): when the detected region (roi + margin) has more pixels, it
  /// is detected at the scale that fits the budget (never above scene_scale, never below 0.5). This bounds the
  /// cost of a whole-frame roi: 1920 x 1080 is detected at 0.69, a 900 x 900 workspace at native resolution.
  int max_scene_pixels = 1'000'000;
  /// Context kept around the region of interest, native pixels: the scene is detected on the roi grown by this
  /// margin (clipped to the image) and keypoints outside the roi are dropped, so features near the roi's edge
  /// keep their full support.
  int roi_margin_px = 16;
  /// Detection workers for scene images (0 = hardware concurrency). With more than one, the detection image is
  /// split into tiles processed concurrently on OpenCV's thread pool (cv::parallel_for_), so the pool's size
  /// (cv::getNumThreads()) bounds the parallelism, and inside an OpenCV parallel region the tiles run serially;
  /// see tile_overlap_px. With one, SIFT runs whole on the calling thread (with OpenCV's own inner parallelism).
  int threads = 2;
  /// Tiles per thread (load balance against the overlap each tile adds).
  int tiles_per_thread = 1;
  /// Overlap of adjacent tiles, detection pixels; tile origins are aligned to kTileAlignPx so every octave's
  /// pixel grid coincides with the whole image's. Each keypoint is kept only by the tile whose core (the tiles
  /// without overlap, a partition of the image) contains it, and near-identical keypoints across a seam are
  /// merged, so seams neither lose nor duplicate keypoints: tiles and the whole image agree exactly on OpenCV
  /// octaves <= 1 + log2(overlap / 32) (<= 2 at 64: sizes up to ~25 detection px, whose blur, orientation and
  /// descriptor support fits in the overlap). Coarser keypoints near a seam may differ in orientation or be
  /// missed (measured at 64: 4 of 2118 keypoints of a textured 700 x 500 image, all octave >= 3).
  int tile_overlap_px = 64;
  static constexpr int kTileAlignPx = 32;

  int flann_trees = 4;     ///< randomised KD-trees of the scene index
  std::uint64_t seed = 1;  ///< seeds the KD-trees' construction (OpenCV's RNG, restored afterwards)

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// SIFT keypoints + descriptors of one scene image, computed once per image and matched by every observation,
/// with a FLANN KD-tree index built once. Copies share the index (read-only after construction).
class SceneFeatures {
 public:
  SceneFeatures() = default;

  /// Keypoints in native pixels of the whole image (pixel-centre convention, as OpenCV's), in a canonical order
  /// (by y, x, size, angle, response), so the result does not depend on thread scheduling. `size` is in native
  /// pixels; `octave` is OpenCV's packed value relative to the detection image (at detection_scale()).
  const std::vector<cv::KeyPoint>& keypoints() const { return keypoints_; }
  /// CV_32F, one 128-float row per keypoint.
  const cv::Mat& descriptors() const { return descriptors_; }
  cv::Size image_size() const { return image_size_; }
  /// The region actually searched (the requested roi clipped to the image; the whole image if none was given).
  cv::Rect roi() const { return roi_; }
  /// The scale the scene was detected at (see FeatureParams::scene_scale and max_scene_pixels).
  double detection_scale() const { return detection_scale_; }
  bool empty() const { return keypoints_.empty(); }

  /// The two nearest scene descriptors of every row of `queries` (CV_32F, 128 columns): `indices` CV_32S and
  /// `squared_distances` CV_32F, rows x 2, nearest first. Precondition: at least 2 scene keypoints.
  void KnnMatch2(const cv::Mat& queries, int checks, cv::Mat& indices, cv::Mat& squared_distances) const;

 private:
  friend SceneFeatures DetectSceneFeatures(const cv::Mat& image, const cv::Rect& roi, const FeatureParams& params);

  std::vector<cv::KeyPoint> keypoints_;
  cv::Mat descriptors_;
  cv::Size image_size_;
  cv::Rect roi_;
  double detection_scale_ = 1.0;
  std::shared_ptr<cv::flann::Index> index_;  // null when fewer than 2 keypoints
};

/// Detects the SIFT features of a scene image. image: 8-bit BGR or grey. roi: the part of the image worth
/// searching (e.g. the robot's reachable workspace projected by the calibration); an empty rect means the whole
/// image; otherwise it must overlap the image (it is clipped to it). Deterministic: the same inputs and params give
/// the same keypoints, descriptors and order every run, whatever the scheduling (a different tiling, i.e. threads
/// or tiles_per_thread, agrees with it as tile_overlap_px says). Throws LearningError on an empty image, a wrong
/// type, a roi outside the image or bad params.
SceneFeatures DetectSceneFeatures(const cv::Mat& image, const cv::Rect& roi, const FeatureParams& params = {});

/// A stored observation: a BGR (or grey) patch (e.g. 120x120 pre-pick, 300x300 peg-in-hole), an optional CV_8U
/// mask of the same size (nonzero = pixels whose features may be used; empty = all), and the goal's pixel centre
/// in patch coordinates (sub-pixel, pixel-centre convention: 0 <= x <= cols - 1, 0 <= y <= rows - 1).
struct Observation {
  cv::Mat image;
  cv::Mat mask;
  cv::Point2d centre;
};

/// An observation's own SIFT features, computable once (e.g. when the task is learned) and cached by the caller.
struct ObservationFeatures {
  std::vector<cv::KeyPoint> keypoints;  ///< patch coordinates
  cv::Mat descriptors;                  ///< CV_32F, one row per keypoint
  cv::Size patch_size;
  cv::Point2d centre;                   ///< the goal centre, patch coordinates
};

/// Detects an observation's features at native resolution (with the doubled octave), inside its mask, in the
/// canonical order. Throws LearningError naming the argument on an empty or non-8-bit image, a mask that is not
/// CV_8UC1 of the patch's size, a centre outside the patch or bad params.
ObservationFeatures DetectObservationFeatures(const Observation& observation, const FeatureParams& params = {});

/// How an observation is matched into a scene, and what counts as a plausible match.
struct MatchParams {
  double ratio = 0.75;       ///< Lowe's ratio: nearest / second-nearest descriptor distance must be below it
  int flann_checks = 32;     ///< leaves the KD-tree search visits (more = closer to exact, slower)
  /// Keep at most one correspondence per scene keypoint (the nearest), and one per pair of locations (SIFT gives
  /// several orientations at one location, which would count one point several times).
  bool unique_scene_keypoints = true;
  int min_inliers = 8;                     ///< fewer MSAC inliers than this is a rejection
  /// Fewer matches than min_inliers is a rejection ("too few matches"); with at least this many (>= 4), the
  /// homography is still fitted and kept in the refused match, as for "too few inliers", so that a refinement
  /// can start from it (GoalGeneraliser's ECC alignment of a weak pick, with its own bars). 0: not fitted.
  int min_weak_matches = 5;
  double reprojection_threshold_px = 3.0;  ///< MSAC inlier threshold, scene pixels
  double confidence = 0.999;               ///< MSAC stopping confidence
  int max_iterations = 2000;               ///< MSAC iteration cap (handles inlier ratios down to ~25%)
  bool refine = true;  ///< re-fit by least squares (Levenberg-Marquardt) on the inliers, re-select, repeat
  // Plausibility bounds, checked on the homography's local Jacobian at the centre and on the mapped outline.
  double min_scale = 0.5;         ///< local scale sqrt(det J) at the centre
  double max_scale = 2.0;
  double max_anisotropy = 2.0;    ///< ratio of J's singular values (1 for a similarity)
  /// Largest ratio of the homogeneous coordinate w between two corners of the patch outline (1 for an affine
  /// map; a strong perspective term means the fit extrapolates wildly).
  double max_perspective = 1.5;
  /// Smallest area of the inliers' convex hull, as a fraction of the patch area: a homography fitted to a tight
  /// cluster extrapolates badly to the centre.
  double min_inlier_spread = 0.02;
  /// A second instance among the correspondences MSAC left out (a homography with at least min_inliers and at
  /// least this fraction of the first's inliers, plausible in scale, mapping the centre a quarter of the patch
  /// diagonal or more away) makes the match ambiguous: identical parts split the ratio-test survivors at random.
  /// 0 disables the check.
  double ambiguity_ratio = 0.5;
  std::uint64_t seed = 1;  ///< MSAC's random generator

  /// Throws LearningError naming the field unless every value is in range.
  void CheckInvariants() const;
};

/// The result of matching one observation into a scene.
struct ObservationMatch {
  bool found = false;
  /// Why not found, human readable, naming the figure and the bound, e.g. "too few inliers: 5 < 8",
  /// "implausible homography: scale 3.2 outside [0.5, 2]". Empty when found.
  std::string rejection;
  cv::Point2d centre;       ///< the stored centre mapped into the scene image (pixels)
  int matches = 0;          ///< correspondences that survived the ratio test (and the uniqueness filter)
  int inliers = 0;          ///< MSAC inliers (after refinement)
  double inlier_rms_px = 0; ///< reprojection RMS of the inliers, scene pixels
  /// One figure in [0, 1] for operators: (inliers / matches) * (1 - exp(-inliers / (2 * min_inliers)))
  /// * (1 - inlier_rms_px / reprojection_threshold_px): the share of the evidence that agrees, how much
  /// evidence there is (0.39 at min_inliers, 0.92 at 5x), and how tightly it agrees. 0 when not found.
  double quality = 0;
  /// In-plane rotation of the patch in the scene image (how far the part turned since the observation was
  /// recorded), radians in (-pi, pi], counter-clockwise as seen on screen positive (for a camera looking
  /// straight down this is a positive turn about the table's upward normal). From the polar decomposition
  /// J = R S of the homography's Jacobian J at the centre.
  double rotation_rad = 0;
  double scale = 1;            ///< local scale sqrt(det J) at the centre
  double anisotropy = 1;       ///< ratio of J's singular values at the centre
  cv::Matx33d homography = cv::Matx33d::eye();  ///< observation patch -> scene image (h22 = 1)
  std::vector<cv::Point2f> outline;  ///< the patch's corners mapped into the scene (tl, tr, br, bl), when estimated
  std::vector<cv::Point2f> inlier_points;  ///< the inliers' scene positions, when a homography was estimated
};

/// Matches an observation into a scene: k = 2 FLANN search of the observation's descriptors in the scene's
/// (observation keypoints from octaves finer than the scene's detection scale can hold are left out),
/// Lowe's ratio test, the uniqueness filter, an MSAC homography (seeded, single-threaded: deterministic), the
/// refinement and the plausibility checks; maps the centre through the homography. Rejections are returned
/// (found = false with a reason), never thrown, in this order: "too few observation features", "too few scene
/// features", "too few matches", "no consistent homography", "too few inliers", "implausible homography: ..."
/// (outline behind the horizon, folded or mirrored; scale, anisotropy or perspective out of bounds), "centre
/// maps outside the scene image", "inliers too clustered", "ambiguous: a second instance ...". Throws
/// LearningError only for bad params or observation features whose descriptors do not match their keypoints.
ObservationMatch MatchObservation(const ObservationFeatures& observation, const SceneFeatures& scene,
                                  const MatchParams& params = {});

/// `point` mapped through `homography` (with the perspective division).
cv::Point2d ApplyHomography(const cv::Matx33d& homography, const cv::Point2d& point);

/// Local properties of a homography at a point, from its Jacobian J there (as in ObservationMatch).
struct LocalGeometry {
  double scale = 1;         ///< sqrt(det J)
  double anisotropy = 1;    ///< ratio of J's singular values, >= 1
  double rotation_rad = 0;  ///< rotation of J's polar decomposition, counter-clockwise on screen positive
};
/// The local geometry of `homography` at `point`; nullopt if the point maps to infinity (w <= 0) or J is
/// singular or mirrored (det J <= 0).
std::optional<LocalGeometry> LocalHomographyGeometry(const cv::Matx33d& homography, const cv::Point2d& point);

}  // namespace skill::learning
