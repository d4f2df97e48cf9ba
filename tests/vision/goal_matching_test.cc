#include "vision/goal_matching.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "tests/test_util.h"
#include "tests/vision/synthetic_images.h"

namespace skill::learning {
namespace {

using skill::testing::ExpectThrowNaming;
using skill::testing::Texture;

const std::string kSamples = SKILL_TEST_DATA_DIR "/opencv-samples/";

cv::Point2d Apply(const cv::Matx33d& h, const cv::Point2d& p) {
  const cv::Vec3d q = h * cv::Vec3d(p.x, p.y, 1.0);
  return {q[0] / q[2], q[1] / q[2]};
}

// ---- Synthetic scenes ------------------------------------------------------------------------------------------

// A plain table of `size` with copies of `part` drawn through `part_to_image` and Gaussian sensor noise.
cv::Mat Table(cv::Size size, const cv::Mat& part, const std::vector<cv::Matx33d>& part_to_image,
              std::uint64_t noise_seed, double noise_sigma = 3.0) {
  cv::Mat image(size, CV_8UC3, cv::Scalar(150, 160, 172));
  for (const cv::Matx33d& h : part_to_image) {
    cv::warpPerspective(part, image, h, size, cv::INTER_LINEAR, cv::BORDER_TRANSPARENT);
  }
  skill::testing::AddNoise(image, noise_seed, noise_sigma);
  return image;
}

// The similarity that turns by `theta` counter-clockwise on screen and scales by `scale` about the part's centre,
// then puts that centre at `at`.
cv::Matx33d Similarity(cv::Size part, double theta, double scale, const cv::Point2d& at) {
  const double c = scale * std::cos(theta);
  const double s = scale * std::sin(theta);
  const double cx = (part.width - 1) / 2.0;
  const double cy = (part.height - 1) / 2.0;
  // Screen counter-clockwise is image clockwise-negative (y points down): u = c x + s y, v = -s x + c y.
  return cv::Matx33d(c, s, at.x - c * cx - s * cy, -s, c, at.y + s * cx - c * cy, 0, 0, 1);
}

cv::Matx33d Translation(double x, double y) { return cv::Matx33d(1, 0, x, 0, 1, y, 0, 0, 1); }

// An observation cut around a part from a demonstration image, and the scene the part moved to; `truth` maps
// patch coordinates into the scene.
struct SyntheticCase {
  Observation observation;
  cv::Mat scene;
  cv::Matx33d truth;
};

SyntheticCase MakeCase(const cv::Mat& part, int side, const cv::Matx33d& part_to_scene, cv::Size scene_size,
                       std::uint64_t seed) {
  const cv::Size demo_size(side + 80, side + 80);
  const cv::Matx33d part_to_demo = Similarity(part.size(), 0.0, 1.0, {demo_size.width / 2.0 - 0.3, demo_size.height / 2.0 + 0.2});
  const cv::Mat demo = Table(demo_size, part, {part_to_demo}, seed);
  const cv::Point tl(40, 40);
  SyntheticCase c;
  c.observation.image = demo(cv::Rect(tl, cv::Size(side, side))).clone();
  c.observation.centre = Apply(part_to_demo, {(part.cols - 1) / 2.0, (part.rows - 1) / 2.0}) - cv::Point2d(tl);
  c.scene = Table(scene_size, part, {part_to_scene}, seed + 1);
  c.truth = part_to_scene * part_to_demo.inv() * Translation(tl.x, tl.y);
  return c;
}

double CentreError(const SyntheticCase& c, const ObservationMatch& m) {
  return cv::norm(m.centre - Apply(c.truth, c.observation.centre));
}

// ---- Real images -----------------------------------------------------------------------------------------------

cv::Mat Read(const std::string& name) {
  cv::Mat image = cv::imread(kSamples + name, cv::IMREAD_COLOR);
  EXPECT_FALSE(image.empty()) << "cannot read " << kSamples + name;
  return image;
}

cv::Matx33d GrafH13() {
  cv::FileStorage fs(kSamples + "H1to3p.xml", cv::FileStorage::READ);
  cv::Mat h;
  fs["H13"] >> h;
  EXPECT_EQ(h.size(), cv::Size(3, 3));
  return cv::Matx33d(h);
}

// graf3's features with the default (native-resolution) detection, computed once for the graf tests.
const SceneFeatures& Graf3() {
  static const SceneFeatures s = DetectSceneFeatures(Read("graf3.png"), cv::Rect());
  return s;
}

struct GrafResult {
  ObservationMatch match;
  double error_px;
};

GrafResult MatchGraf(cv::Point centre_in_graf1, int side, const SceneFeatures& scene, const FeatureParams& params) {
  static const cv::Mat graf1 = Read("graf1.png");
  const cv::Rect cut(centre_in_graf1.x - side / 2, centre_in_graf1.y - side / 2, side, side);
  Observation o;
  o.image = graf1(cut).clone();
  o.centre = {side / 2.0 - 0.5 + 0.25, side / 2.0 - 0.5 - 0.4};  // sub-pixel on purpose
  const ObservationMatch m = MatchObservation(DetectObservationFeatures(o, params), scene);
  const cv::Point2d truth = Apply(GrafH13(), o.centre + cv::Point2d(cut.tl()));
  return {m, cv::norm(m.centre - truth)};
}

// ---- Real pairs ------------------------------------------------------------------------------------------------

TEST(GoalMatchingTest, GrafPatchesOf300PxMapWithin2PxOfTheGroundTruthAtEveryLocation) {
  // Verifies bar 1 for the peg-in-hole size: 300 x 300 patches of graf1 at spread locations land within 2 px of
  // where H13 maps their centres in graf3, with the default detection and with the half-size one.
  FeatureParams half;
  half.scene_scale = 0.5;
  const SceneFeatures graf3_half = DetectSceneFeatures(Read("graf3.png"), cv::Rect(), half);
  double worst = 0, worst_half = 0;
  for (const cv::Point c : {cv::Point(200, 200), cv::Point(400, 320), cv::Point(560, 260), cv::Point(300, 440),
                            cv::Point(480, 460), cv::Point(600, 400)}) {
    SCOPED_TRACE("centre in graf1 " + std::to_string(c.x) + ", " + std::to_string(c.y));
    const GrafResult r = MatchGraf(c, 300, Graf3(), FeatureParams());
    ASSERT_TRUE(r.match.found) << r.match.rejection;
    EXPECT_LT(r.error_px, 2.0);
    EXPECT_GE(r.match.inliers, 20);
    const GrafResult h = MatchGraf(c, 300, graf3_half, half);
    ASSERT_TRUE(h.match.found) << h.match.rejection;
    EXPECT_LT(h.error_px, 2.0);
    worst = std::max(worst, r.error_px);
    worst_half = std::max(worst_half, h.error_px);
  }
  // The figures, for comparing runs (acceptance 2 of issue 13: no regression).
  std::cout << "graf 300 px, 6 locations: max error " << worst << " px (half-size detection " << worst_half
            << " px)\n";
}

TEST(GoalMatchingTest, GrafPatchesOf120PxMapWithin2PxOfTheGroundTruthAtTexturedLocations) {
  // Verifies bar 1 for the pre-pick size: 120 x 120 patches at textured locations of graf1 land within 2 px of
  // H13's mapping. (On a 60 px grid over graf1, 39 of 88 locations are found, all within 1.7 px, measured on
  // 2026-12-18 with the next test's loop at a 60 px step; the "40 of 88, within 1.5 px" first written here came
  // from the first version of the matcher. The rest are rejected, mostly for too few matches, since graf3 is a
  // strong viewpoint change; none is found wrongly.)
  for (const cv::Point c : {cv::Point(260, 200), cv::Point(380, 260), cv::Point(440, 260), cv::Point(80, 320),
                            cv::Point(320, 380), cv::Point(500, 500)}) {
    const GrafResult r = MatchGraf(c, 120, Graf3(), FeatureParams());
    SCOPED_TRACE("centre in graf1 " + std::to_string(c.x) + ", " + std::to_string(c.y));
    ASSERT_TRUE(r.match.found) << r.match.rejection;
    EXPECT_LT(r.error_px, 2.0);
  }
}

TEST(GoalMatchingTest, GrafPatchesOf120PxAreFoundRightOrRejectedOnAGrid) {
  // Verifies that on a grid of 120 px patches over graf1 a match is never found in the wrong place: every
  // location is either within 2 px of H13's mapping or rejected with a reason.
  int found = 0;
  int total = 0;
  double worst = 0;
  for (int y = 80; y + 60 < 620; y += 120) {
    for (int x = 80; x + 60 < 780; x += 120) {
      const GrafResult r = MatchGraf({x, y}, 120, Graf3(), FeatureParams());
      ++total;
      if (r.match.found) {
        ++found;
        worst = std::max(worst, r.error_px);
        EXPECT_LT(r.error_px, 2.0) << "at " << x << ", " << y;
      } else {
        EXPECT_FALSE(r.match.rejection.empty());
      }
    }
  }
  EXPECT_GE(found, total / 3) << found << " of " << total << " found";
  std::cout << "graf 120 px grid: " << found << " of " << total << " found, max error " << worst << " px\n";
}

TEST(GoalMatchingTest, BoxIsFoundInTheClutteredScene) {
  // Verifies bar 2: the real box is found in box_in_scene.png, where it appears at about half its size, turned
  // and partly covered. There is no ground truth, so the mapped outline must be a convex quadrilateral of
  // plausible area with the centre inside it, in the part of the scene where the box lies.
  const cv::Mat box = Read("box.png");
  const cv::Mat scene_image = Read("box_in_scene.png");
  Observation o;
  o.image = box;
  o.centre = {(box.cols - 1) / 2.0, (box.rows - 1) / 2.0};
  const FeatureParams fp;
  MatchParams mp;
  mp.min_scale = 0.3;  // the box is photographed from farther away than alone
  const ObservationMatch m =
      MatchObservation(DetectObservationFeatures(o, fp), DetectSceneFeatures(scene_image, cv::Rect(), fp), mp);
  ASSERT_TRUE(m.found) << m.rejection;
  EXPECT_GE(m.inliers, 20);
  ASSERT_EQ(m.outline.size(), 4u);
  EXPECT_TRUE(cv::isContourConvex(m.outline));
  const double area = cv::contourArea(m.outline);
  const double box_area = static_cast<double>(box.cols) * box.rows;
  EXPECT_GT(area, 0.1 * box_area);
  EXPECT_LT(area, 0.6 * box_area);
  EXPECT_GT(cv::pointPolygonTest(m.outline, cv::Point2f(m.centre), false), 0);
  // The box lies in the left half of the scene, below its top third.
  EXPECT_GT(m.centre.x, 80);
  EXPECT_LT(m.centre.x, 280);
  EXPECT_GT(m.centre.y, 150);
  EXPECT_LT(m.centre.y, 320);
  EXPECT_GT(m.quality, 0.0);
  EXPECT_LE(m.quality, 1.0);
  std::cout << "box in scene: " << m.inliers << " of " << m.matches << " matches inliers, " << m.inlier_rms_px
            << " px rms, centre (" << m.centre.x << ", " << m.centre.y << ")\n";
}

// ---- Synthetic accuracy ----------------------------------------------------------------------------------------

TEST(GoalMatchingTest, SimilarityMovedPartIsLocatedWellBelowAPixel) {
  // Verifies bar 3 with the default parameters: a 120 x 120 pre-pick patch of a ~70 px textured part, moved,
  // turned by 0.6 rad and scaled by 1.05 in a noisy 640 x 480 image: the centre within 0.3 px, rotation and
  // scale recovered.
  const cv::Mat part = Texture({70, 70}, 3);
  const cv::Matx33d to_scene = Similarity(part.size(), 0.6, 1.05, {401.3, 222.7});
  const SyntheticCase c = MakeCase(part, 120, to_scene, {640, 480}, 10);
  const ObservationMatch m = MatchObservation(DetectObservationFeatures(c.observation),
                                              DetectSceneFeatures(c.scene, cv::Rect()));
  ASSERT_TRUE(m.found) << m.rejection;
  EXPECT_LT(CentreError(c, m), 0.3);
  EXPECT_NEAR(m.rotation_rad, 0.6, 0.01);
  EXPECT_NEAR(m.scale, 1.05, 0.01);
  EXPECT_LT(m.anisotropy, 1.02);
  EXPECT_GT(m.quality, 0.3);
}

TEST(GoalMatchingTest, PerspectiveMovedBaseIsLocatedWellBelowAPixel) {
  // Verifies bar 3 for a 300 x 300 peg-in-hole patch whose part moved under a homography with a perspective
  // term: the centre within 0.3 px.
  const cv::Mat part = Texture({340, 120}, 4);
  const cv::Matx33d perspective(1, 0, 0, 0, 1, 0, 1.5e-4, -1.0e-4, 1);
  const cv::Matx33d to_scene = Similarity(part.size(), -0.25, 0.95, {520.4, 380.6}) * perspective;
  const SyntheticCase c = MakeCase(part, 300, to_scene, {1000, 800}, 20);
  const ObservationMatch m = MatchObservation(DetectObservationFeatures(c.observation),
                                              DetectSceneFeatures(c.scene, cv::Rect()));
  ASSERT_TRUE(m.found) << m.rejection;
  EXPECT_LT(CentreError(c, m), 0.3);
  EXPECT_GE(m.inliers, 30);
}

TEST(GoalMatchingTest, HalfSizeDetectionStaysWellBelowAPixel) {
  // Verifies the accuracy cost of the half-size scene detection (scene_scale 0.5): the moved part is still
  // located within 0.3 px.
  const cv::Mat part = Texture({70, 70}, 5);
  const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), -1.1, 1.0, {300.6, 260.2}), {640, 480}, 30);
  FeatureParams half;
  half.scene_scale = 0.5;
  const SceneFeatures scene = DetectSceneFeatures(c.scene, cv::Rect(), half);
  EXPECT_EQ(scene.detection_scale(), 0.5);
  const ObservationMatch m = MatchObservation(DetectObservationFeatures(c.observation, half), scene);
  ASSERT_TRUE(m.found) << m.rejection;
  EXPECT_LT(CentreError(c, m), 0.3);
  EXPECT_NEAR(m.rotation_rad, -1.1, 0.01);
}

TEST(GoalMatchingTest, PixelBudgetBoundsAWholeFrameDetection) {
  // Verifies the pixel budget: a whole 1920 x 1080 frame is detected at the scale that fits 1 Mpx (0.69), a
  // 900 x 900 workspace at native resolution, and keypoints come back in native pixels either way.
  const cv::Mat part = Texture({70, 70}, 19);
  const cv::Matx33d to_scene = Similarity(part.size(), 0.3, 1.0, {1100.4, 500.7});
  const SyntheticCase c = MakeCase(part, 120, to_scene, {1920, 1080}, 110);
  const ObservationFeatures f = DetectObservationFeatures(c.observation);
  const SceneFeatures whole = DetectSceneFeatures(c.scene, cv::Rect());
  EXPECT_NEAR(whole.detection_scale(), std::sqrt(1e6 / (1920.0 * 1080.0)), 0.002);
  const SceneFeatures workspace = DetectSceneFeatures(c.scene, cv::Rect(700, 100, 900, 900));
  EXPECT_EQ(workspace.detection_scale(), 1.0);
  for (const SceneFeatures* s : {&whole, &workspace}) {
    const ObservationMatch m = MatchObservation(f, *s);
    ASSERT_TRUE(m.found) << m.rejection;
    EXPECT_LT(CentreError(c, m), 0.3);
  }
}

TEST(GoalMatchingTest, RotationIsCounterClockwiseOnScreenAndCoversTheCircle) {
  // Verifies the sign and range of rotation_rad: parts turned counter-clockwise on screen give positive
  // angles, clockwise negative, and turns near +-pi come back in (-pi, pi].
  const cv::Mat part = Texture({70, 70}, 6);
  for (const double theta : {0.3, -0.8, 2.9, -2.9}) {
    const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), theta, 1.0, {320, 240}), {640, 480}, 40);
    const ObservationMatch m = MatchObservation(DetectObservationFeatures(c.observation),
                                                DetectSceneFeatures(c.scene, cv::Rect()));
    SCOPED_TRACE("theta " + std::to_string(theta));
    ASSERT_TRUE(m.found) << m.rejection;
    EXPECT_NEAR(m.rotation_rad, theta, 0.01);
    EXPECT_LT(CentreError(c, m), 0.5);
  }
}

TEST(GoalMatchingTest, LocalGeometryOfKnownMaps) {
  // Verifies the Jacobian analysis: a similarity gives its scale and counter-clockwise turn with anisotropy 1;
  // a stretch gives its anisotropy; a mirror and a point behind the horizon give nullopt.
  const cv::Matx33d sim = Similarity({11, 11}, 0.7, 1.3, {50, 60});
  const std::optional<LocalGeometry> g = LocalHomographyGeometry(sim, {3, 4});
  ASSERT_TRUE(g);
  EXPECT_NEAR(g->scale, 1.3, 1e-12);
  EXPECT_NEAR(g->rotation_rad, 0.7, 1e-12);
  EXPECT_NEAR(g->anisotropy, 1.0, 1e-9);
  const std::optional<LocalGeometry> stretch = LocalHomographyGeometry(cv::Matx33d(2, 0, 0, 0, 0.5, 0, 0, 0, 1), {1, 1});
  ASSERT_TRUE(stretch);
  EXPECT_NEAR(stretch->anisotropy, 4.0, 1e-9);
  EXPECT_NEAR(stretch->scale, 1.0, 1e-12);
  EXPECT_FALSE(LocalHomographyGeometry(cv::Matx33d(-1, 0, 0, 0, 1, 0, 0, 0, 1), {1, 1}));
  EXPECT_FALSE(LocalHomographyGeometry(cv::Matx33d(1, 0, 0, 0, 1, 0, -0.01, 0, 1), {200, 0}));
}

// ---- Rejections ------------------------------------------------------------------------------------------------

TEST(GoalMatchingTest, PatchOfADifferentTextureIsRejectedWithAReason) {
  // Verifies that an observation of a part that is not in the scene is rejected (found = false) with a reason
  // naming the figure and its bound, not matched somewhere.
  const cv::Mat part = Texture({70, 70}, 7);
  const cv::Mat other = Texture({70, 70}, 8);
  const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), 0.2, 1.0, {320, 240}), {640, 480}, 50);
  const SyntheticCase absent = MakeCase(other, 120, Similarity(other.size(), 0.0, 1.0, {0, 0}), {640, 480}, 60);
  const ObservationMatch m = MatchObservation(DetectObservationFeatures(absent.observation),
                                              DetectSceneFeatures(c.scene, cv::Rect()));
  EXPECT_FALSE(m.found);
  EXPECT_NE(m.rejection.find(" < "), std::string::npos) << m.rejection;
  EXPECT_EQ(m.quality, 0.0);
}

TEST(GoalMatchingTest, FlatPatchIsRejectedForTooFewFeatures) {
  // Verifies that a textureless patch (table and noise only) is rejected for too few observation features.
  const SyntheticCase c = MakeCase(Texture({70, 70}, 9), 120, Similarity({70, 70}, 0, 1, {320, 240}), {640, 480}, 70);
  Observation flat;
  flat.image = Table({120, 120}, cv::Mat(), {}, 71);
  flat.centre = {60, 60};
  const ObservationFeatures f = DetectObservationFeatures(flat);
  const ObservationMatch m = MatchObservation(f, DetectSceneFeatures(c.scene, cv::Rect()));
  EXPECT_FALSE(m.found);
  EXPECT_EQ(m.rejection, "too few observation features: " + std::to_string(f.keypoints.size()) + " < 8");
}

TEST(GoalMatchingTest, ImplausibleScaleIsRejectedNamingTheBound) {
  // Verifies the plausibility check on scale: the part seen 2.6x larger (a wrong object, or the wrong camera)
  // matches geometrically but is rejected, naming the scale and the allowed range.
  const cv::Mat part = Texture({70, 70}, 11);
  const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), 0.1, 2.6, {320, 240}), {640, 480}, 80);
  const ObservationFeatures f = DetectObservationFeatures(c.observation);
  const SceneFeatures scene = DetectSceneFeatures(c.scene, cv::Rect());
  const ObservationMatch m = MatchObservation(f, scene);
  EXPECT_FALSE(m.found);
  EXPECT_NE(m.rejection.find("implausible homography: scale 2.6"), std::string::npos) << m.rejection;
  EXPECT_NE(m.rejection.find("outside [0.5, 2]"), std::string::npos) << m.rejection;
  MatchParams wide;
  wide.max_scale = 3.0;
  const ObservationMatch accepted = MatchObservation(f, scene, wide);
  ASSERT_TRUE(accepted.found) << accepted.rejection;
  EXPECT_NEAR(accepted.scale, 2.6, 0.03);
}

TEST(GoalMatchingTest, TwoIdenticalPartsAreRejectedAsAmbiguous) {
  // Verifies that with two identical copies of the part in the scene the observation is rejected as ambiguous
  // rather than matched to one copy by chance: Lowe's ratio test drops most matches (each descriptor has two
  // equally good neighbours), and the survivors split between the copies.
  const cv::Mat part = Texture({70, 70}, 12);
  const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), 0.3, 1.0, {200, 240}), {640, 480}, 90);
  const cv::Mat twice = Table({640, 480}, part,
                              {Similarity(part.size(), 0.3, 1.0, {200, 240}), Similarity(part.size(), 0.3, 1.0, {460, 240})}, 91);
  const ObservationFeatures f = DetectObservationFeatures(c.observation);
  const SceneFeatures scene = DetectSceneFeatures(twice, cv::Rect());
  const ObservationMatch m = MatchObservation(f, scene);
  EXPECT_FALSE(m.found);
  EXPECT_NE(m.rejection.find("ambiguous: a second instance"), std::string::npos) << m.rejection;
  // Without the check one copy wins by chance.
  MatchParams unchecked;
  unchecked.ambiguity_ratio = 0.0;
  EXPECT_TRUE(MatchObservation(f, scene, unchecked).found);
  // With one copy the same observation is found.
  EXPECT_TRUE(MatchObservation(f, DetectSceneFeatures(c.scene, cv::Rect())).found);
}

// ---- Masks, roi, tiles, determinism ----------------------------------------------------------------------------

TEST(GoalMatchingTest, MaskLimitsTheObservationFeatures) {
  // Verifies that observation features come only from the mask's nonzero pixels, and none from an empty mask.
  Observation o;
  o.image = Texture({120, 120}, 13);
  o.centre = {59.5, 59.5};
  o.mask = cv::Mat::zeros(120, 120, CV_8U);
  EXPECT_TRUE(DetectObservationFeatures(o).keypoints.empty());
  o.mask(cv::Rect(0, 0, 60, 120)).setTo(255);
  const ObservationFeatures f = DetectObservationFeatures(o);
  ASSERT_FALSE(f.keypoints.empty());
  for (const cv::KeyPoint& k : f.keypoints) EXPECT_LT(k.pt.x, 60.0f);
  EXPECT_EQ(f.descriptors.rows, static_cast<int>(f.keypoints.size()));
  EXPECT_EQ(f.patch_size, cv::Size(120, 120));
}

TEST(GoalMatchingTest, RoiLimitsTheSceneKeypoints) {
  // Verifies that scene keypoints lie inside the region of interest (clipped to the image), that an empty
  // roi means the whole image, and that keypoints are in whole-image coordinates.
  const cv::Mat image = Texture({640, 480}, 14);
  const SceneFeatures whole = DetectSceneFeatures(image, cv::Rect());
  EXPECT_EQ(whole.roi(), cv::Rect(0, 0, 640, 480));
  const SceneFeatures part = DetectSceneFeatures(image, cv::Rect(400, 300, 400, 400));
  EXPECT_EQ(part.roi(), cv::Rect(400, 300, 240, 180));
  ASSERT_FALSE(part.empty());
  EXPECT_LT(part.keypoints().size(), whole.keypoints().size());
  for (const cv::KeyPoint& k : part.keypoints()) {
    EXPECT_GE(k.pt.x, 399.5f);
    EXPECT_GE(k.pt.y, 299.5f);
  }
  EXPECT_EQ(part.image_size(), cv::Size(640, 480));
}

// The keypoints of `b` that match `a`'s k-th keypoint (same location, size and orientation to float rounding).
int Copies(const std::vector<cv::KeyPoint>& b, const cv::KeyPoint& k) {
  int n = 0;
  for (const cv::KeyPoint& q : b) {
    if (std::abs(q.pt.x - k.pt.x) < 0.05f && std::abs(q.pt.y - k.pt.y) < 0.05f &&
        std::abs(q.size - k.size) < 0.01f * k.size && std::abs(q.angle - k.angle) < 1.0f) {
      ++n;
    }
  }
  return n;
}

TEST(GoalMatchingTest, TilesNeitherLoseNorDuplicateKeypointsAtSeams) {
  // Verifies the tiled detection (2 x 2 tiles, 64 px overlap) against one whole-image detection: every keypoint
  // of the octaves whose support fits in the overlap (OpenCV octaves <= 2, sizes up to ~25 px) is found exactly
  // as often by the tiles (same location, size and orientation to float rounding), nothing is found twice, and
  // coarser keypoints near seams differ for at most 1% of all keypoints.
  const cv::Mat image = Texture({700, 500}, 15);
  FeatureParams one;
  one.threads = 1;
  FeatureParams tiled = one;
  tiled.threads = 2;
  tiled.tiles_per_thread = 2;
  const SceneFeatures a = DetectSceneFeatures(image, cv::Rect(), one);
  const SceneFeatures b = DetectSceneFeatures(image, cv::Rect(), tiled);
  int checked = 0;
  int coarse_differ = 0;
  for (const cv::KeyPoint& k : a.keypoints()) {
    const int octave = static_cast<signed char>(k.octave & 255);
    const int copies = Copies(a.keypoints(), k);
    if (octave > 2) {
      coarse_differ += Copies(b.keypoints(), k) != copies;
      continue;
    }
    ++checked;
    EXPECT_EQ(Copies(b.keypoints(), k), copies) << "keypoint at " << k.pt << " size " << k.size;
  }
  EXPECT_GT(checked, 1500);
  EXPECT_LE(coarse_differ, static_cast<int>(a.keypoints().size()) / 100);
  for (const cv::KeyPoint& k : b.keypoints()) {
    EXPECT_EQ(Copies(b.keypoints(), k), std::max(1, Copies(a.keypoints(), k))) << "keypoint at " << k.pt;
  }
}

TEST(GoalMatchingTest, ResultsAreIdenticalEveryRunAndForEveryThreadCount) {
  // Verifies determinism: the same inputs give bit-identical keypoints, descriptors and matches every run with
  // tiles on 2 threads, and the tiled result is as accurate as the untiled one.
  const cv::Mat part = Texture({70, 70}, 16);
  const SyntheticCase c = MakeCase(part, 120, Similarity(part.size(), 0.4, 1.0, {500, 300}), {960, 540}, 100);
  const ObservationFeatures f = DetectObservationFeatures(c.observation);
  FeatureParams two;
  two.threads = 2;
  two.tiles_per_thread = 2;
  const SceneFeatures first = DetectSceneFeatures(c.scene, cv::Rect(), two);
  const ObservationMatch reference = MatchObservation(f, first);
  ASSERT_TRUE(reference.found) << reference.rejection;
  for (int run = 0; run < 3; ++run) {
    const SceneFeatures again = DetectSceneFeatures(c.scene, cv::Rect(), two);
    ASSERT_EQ(again.keypoints().size(), first.keypoints().size());
    for (std::size_t i = 0; i < first.keypoints().size(); ++i) {
      EXPECT_EQ(again.keypoints()[i].pt, first.keypoints()[i].pt);
      EXPECT_EQ(again.keypoints()[i].angle, first.keypoints()[i].angle);
    }
    EXPECT_EQ(cv::norm(again.descriptors(), first.descriptors(), cv::NORM_INF), 0.0);
    const ObservationMatch m = MatchObservation(f, again);
    EXPECT_EQ(m.centre, reference.centre);
    EXPECT_EQ(m.inliers, reference.inliers);
    EXPECT_EQ(cv::norm(cv::Mat(m.homography), cv::Mat(reference.homography), cv::NORM_INF), 0.0);
  }
  FeatureParams serial;
  serial.threads = 1;
  const ObservationMatch one_thread = MatchObservation(f, DetectSceneFeatures(c.scene, cv::Rect(), serial));
  ASSERT_TRUE(one_thread.found);
  EXPECT_LT(CentreError(c, one_thread), 0.3);
  EXPECT_LT(CentreError(c, reference), 0.3);
}

TEST(GoalMatchingTest, MaxFeaturesKeepsTheStrongest) {
  // Verifies the cap: exactly max_features keypoints, none weaker than any dropped one.
  const cv::Mat image = Texture({400, 300}, 17);
  FeatureParams p;
  const SceneFeatures all = DetectSceneFeatures(image, cv::Rect(), p);
  ASSERT_GT(all.keypoints().size(), 200u);
  p.max_features = 150;
  const SceneFeatures capped = DetectSceneFeatures(image, cv::Rect(), p);
  ASSERT_EQ(capped.keypoints().size(), 150u);
  float weakest_kept = std::numeric_limits<float>::infinity();
  for (const cv::KeyPoint& k : capped.keypoints()) weakest_kept = std::min(weakest_kept, k.response);
  int stronger = 0;
  for (const cv::KeyPoint& k : all.keypoints()) stronger += k.response > weakest_kept;
  EXPECT_LE(stronger, 150);
}

// ---- Invalid arguments -----------------------------------------------------------------------------------------

TEST(GoalMatchingTest, InvalidArgumentsThrowNamingTheArgument) {
  // Verifies that bad input throws LearningError naming the argument and its value, while rejections do not.
  const cv::Mat image = Texture({200, 200}, 18);
  ExpectThrowNaming([] { DetectSceneFeatures(cv::Mat(), cv::Rect()); }, "scene image must not be empty");
  ExpectThrowNaming([] { DetectSceneFeatures(cv::Mat(10, 10, CV_16UC1), cv::Rect()); }, "CV_16UC1");
  ExpectThrowNaming([&] { DetectSceneFeatures(image, cv::Rect(300, 300, 10, 10)); }, "does not overlap");
  FeatureParams bad;
  bad.scene_scale = 2.0;  // above native
  ExpectThrowNaming([&] { DetectSceneFeatures(image, cv::Rect(), bad); }, "FeatureParams.scene_scale");
  bad = FeatureParams();
  bad.threads = -1;
  ExpectThrowNaming([&] { DetectSceneFeatures(image, cv::Rect(), bad); }, "FeatureParams.threads");

  Observation o;
  ExpectThrowNaming([&] { DetectObservationFeatures(o); }, "observation image must not be empty");
  o.image = image(cv::Rect(0, 0, 120, 120)).clone();
  o.centre = {60, 60};
  o.mask = cv::Mat::zeros(100, 120, CV_8U);
  ExpectThrowNaming([&] { DetectObservationFeatures(o); }, "observation mask is [120 x 100]");
  o.mask = cv::Mat::zeros(120, 120, CV_32F);
  ExpectThrowNaming([&] { DetectObservationFeatures(o); }, "CV_32FC1");
  o.mask = cv::Mat();
  o.centre = {120.5, 10};
  ExpectThrowNaming([&] { DetectObservationFeatures(o); }, "observation centre [120.5, 10] lies outside");

  o.centre = {60, 60};
  const ObservationFeatures f = DetectObservationFeatures(o);
  const SceneFeatures s = DetectSceneFeatures(image, cv::Rect());
  MatchParams mp;
  mp.ratio = 0.0;
  ExpectThrowNaming([&] { MatchObservation(f, s, mp); }, "MatchParams.ratio");
  mp = MatchParams();
  mp.min_inliers = 3;
  ExpectThrowNaming([&] { MatchObservation(f, s, mp); }, "MatchParams.min_inliers");
  mp = MatchParams();
  mp.min_scale = 2.0;
  mp.max_scale = 1.0;
  ExpectThrowNaming([&] { MatchObservation(f, s, mp); }, "min_scale");
  ObservationFeatures broken = f;
  broken.keypoints.pop_back();
  ExpectThrowNaming([&] { MatchObservation(broken, s); }, "descriptor rows");

  // An empty scene is a rejection, not an error.
  const ObservationMatch none = MatchObservation(f, DetectSceneFeatures(cv::Mat(100, 100, CV_8UC1, 128), cv::Rect()));
  EXPECT_FALSE(none.found);
  EXPECT_EQ(none.rejection, "too few scene features: 0 < 2");
}

}  // namespace
}  // namespace skill::learning
