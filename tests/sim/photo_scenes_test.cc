// The photographic style (sim::SceneStyle::kPhoto) and its faults (sim/photo_scenes.h).
#include "sim/photo_scenes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>

#include <opencv2/imgproc.hpp>

#include "core/angles.h"
#include "vision/camera.h"
#include "core/error.h"
#include "sim/cell.h"
#include "sim/top_camera.h"

namespace skill::sim {
namespace {

using skill::core::kPi;

learning::CameraCalibration Nominal() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

const TopCamera& PhotoCamera() {
  static const TopCamera camera(Nominal(), CameraLook{SceneStyle::kPhoto, 1u << 3});
  return camera;
}

// Coverage-weighted centroid of a CV_32FC1 coverage patch, in the patch's own pixel coordinates.
cv::Point2d Centroid(const cv::Mat& coverage) {
  double a = 0, su = 0, sv = 0;
  for (int v = 0; v < coverage.rows; ++v) {
    for (int u = 0; u < coverage.cols; ++u) {
      const float w = coverage.at<float>(v, u);
      a += w;
      su += w * u;
      sv += w * v;
    }
  }
  return {su / a, sv / a};
}

TEST(PhotoScenesTest, APatchCentredOnTheTruthHasItsCentreAtHalfOfNMinusOne) {
  // Verifies the pixel-centre convention: pixel (u, v) is the sample at its centre, so an n x n patch cut with
  // its origin at truth - (n - 1) / 2 has the peg top's coverage centroid at ((n - 1) / 2, (n - 1) / 2), for
  // odd and even n (a corner convention would put it half a pixel off).
  CellScene s = NominalScene();
  const SceneTruth truth = ComputeTruth(s, Nominal(), {});
  for (int peg = 0; peg < kPegCount; ++peg) {
    const cv::Mat coverage = PhotoCamera().Coverage(s, Surface::kPegTop, peg);
    for (int n : {81, 80}) {
      const double half = (n - 1) / 2.0;
      const Eigen::Vector2d t = truth.pegs[peg].pixel;
      const cv::Point origin(static_cast<int>(std::lround(t.x() - half)), static_cast<int>(std::lround(t.y() - half)));
      const cv::Mat patch = coverage(cv::Rect(origin.x, origin.y, n, n));
      const cv::Point2d c = Centroid(patch);
      // Where the truth lies in the patch: (n - 1) / 2 plus the rounding of the origin.
      const cv::Point2d expected(t.x() - origin.x, t.y() - origin.y);
      EXPECT_NEAR(c.x, expected.x, 0.15) << "peg " << peg << ", n " << n;
      EXPECT_NEAR(c.y, expected.y, 0.15) << "peg " << peg << ", n " << n;
      EXPECT_LE(std::abs(expected.x - half), 0.5 + 1e-9);
      EXPECT_LE(std::abs(expected.y - half), 0.5 + 1e-9);
    }
  }
}

TEST(PhotoScenesTest, ThePhotographicStyleIsTexturedAndItsPlainPegIsNot) {
  // Verifies that the photographic textures are used (the table, base and textured pegs show real detail) and
  // that a plain peg's top has far less texture than a photographed one.
  CellScene s = NominalScene();
  s.lighting.noise_sigma = 0.0;
  const cv::Mat albedo = PhotoCamera().RenderAlbedo(s);
  auto texture = [&](int peg) {
    const cv::Mat full = PhotoCamera().Coverage(s, Surface::kPegTop, peg) >= 1.0f;
    cv::Mat grey;
    cv::cvtColor(albedo, grey, cv::COLOR_BGR2GRAY);
    cv::Scalar mean, sd;
    cv::meanStdDev(grey, mean, sd, full);
    return sd[0];
  };
  for (int peg = 0; peg < 3; ++peg) EXPECT_GT(texture(peg), 0.08) << "peg " << peg;
  EXPECT_LT(texture(3), 0.04);
  // The rendered style is untouched by the new code path: the same bytes as a camera made without a look.
  const TopCamera rendered(Nominal(), CameraLook{});
  const TopCamera plain_default(Nominal());
  const cv::Mat a = rendered.Render(NominalScene()), b = plain_default.Render(NominalScene());
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
}

TEST(PhotoScenesTest, ShotsAreSeededAndTheirFaultsStayInTheirRanges) {
  // Verifies determinism and the ranges: flicker, blur, JPEG quality, camera height, the distractor clear of
  // the base and the pegs, and the random layouts' base turn within +-30 deg.
  const PhotoFaultRanges r;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    const CellScene layout = PhotoRandomLayout(seed);
    EXPECT_LE(std::abs(layout.base.yaw), r.max_base_yaw_rad + 1e-12);
    EXPECT_TRUE(LayoutViolations(layout).empty());
    const PhotoShot a = PhotoShotOf(layout, seed, Nominal()), b = PhotoShotOf(layout, seed, Nominal());
    EXPECT_EQ(a.scene.lighting.gain, b.scene.lighting.gain);
    EXPECT_EQ(a.faults.jpeg_quality, b.faults.jpeg_quality);
    EXPECT_EQ(a.camera_height_factor, b.camera_height_factor);
    EXPECT_GE(a.scene.lighting.gain, 1.0 - r.flicker);
    EXPECT_LE(a.scene.lighting.gain, 1.0 + r.flicker);
    EXPECT_GE(a.faults.blur_sigma_px, r.blur_min_px);
    EXPECT_LE(a.faults.blur_sigma_px, r.blur_max_px);
    EXPECT_GE(a.faults.jpeg_quality, r.jpeg_min_quality);
    EXPECT_LE(a.faults.jpeg_quality, r.jpeg_max_quality);
    EXPECT_NEAR(a.camera_height_factor, 1.0, r.camera_height_spread + 1e-12);
    EXPECT_NEAR(a.calibration.base_T_camera.translation().z(),
                Nominal().base_T_camera.translation().z() * a.camera_height_factor, 1e-12);
    ASSERT_TRUE(a.faults.distractor.has_value());
    const Footprint d = DistractorFootprint(*a.faults.distractor);
    EXPECT_GE(FootprintGap(d, BaseFootprint(layout)), 0.02 - 1e-12);
    for (int i = 0; i < kPegCount; ++i) EXPECT_GE(FootprintGap(d, PegFootprint(layout, i)), 0.02 - 1e-12);
  }
  const PhotoShot one = PhotoShotOf(NominalScene(), 1, Nominal()), two = PhotoShotOf(NominalScene(), 2, Nominal());
  EXPECT_NE(one.scene.lighting.gain, two.scene.lighting.gain);
}

TEST(PhotoScenesTest, FaultsChangeTheImageAsACameraWould) {
  // Verifies the faults' effects on one scene: the same shot renders the same bytes; JPEG and blur change it a
  // little (not a lot); the distractor appears where it stands; flicker scales the brightness.
  const PhotoShot shot = PhotoShotOf(NominalScene(), 7, Nominal());
  const TopCamera camera(shot.calibration, PhotoCamera().look());
  const cv::Mat image = camera.Render(shot.scene, shot.faults);
  EXPECT_EQ(cv::norm(image, camera.Render(shot.scene, shot.faults), cv::NORM_INF), 0.0);
  CameraFaults clean = shot.faults;
  clean.blur_sigma_px = 0.0;
  clean.jpeg_quality = 0;
  const cv::Mat sharp = camera.Render(shot.scene, clean);
  const double mean_change = cv::norm(image, sharp, cv::NORM_L1) / (3.0 * image.total());
  EXPECT_GT(mean_change, 0.3);
  EXPECT_LT(mean_change, 6.0);
  // The distractor's top: its pixels differ from the scene without it.
  CameraFaults none = clean;
  none.distractor.reset();
  const cv::Mat without = camera.Render(shot.scene, none);
  const Distractor& d = *shot.faults.distractor;
  const Eigen::Vector2d px = learning::ProjectToPixel(shot.calibration, {d.pose.x, d.pose.y, d.height_m});
  const cv::Rect box(static_cast<int>(px.x()) - 10, static_cast<int>(px.y()) - 10, 20, 20);
  EXPECT_GT(cv::norm(sharp(box), without(box), cv::NORM_L1) / (3.0 * 400), 10.0);
  // Flicker: a brighter gain, a brighter image.
  CellScene bright = shot.scene;
  bright.lighting.gain *= 1.15;
  EXPECT_GT(cv::mean(camera.Render(bright, none))[1], cv::mean(without)[1] * 1.08);
  // A fault out of range is refused with its field named.
  CameraFaults bad = clean;
  bad.jpeg_quality = 101;
  EXPECT_THROW(camera.Render(shot.scene, bad), learning::LearningError);
}

TEST(PhotoScenesTest, ADemonstrationKeepsOneFlickerDrawWhileItIsFilmed) {
  // Verifies that the photographic demonstration's keyframes share one gain (the flicker is between scenes).
  const PhotoShot shot = PhotoDemonstrationShot(3, Nominal());
  DemonstrationOptions o;
  o.faults = shot.faults;
  o.keyframe_gain_spread = 0.0;
  const Demonstration demo(PhotoCamera(), shot.scene, DefaultTask(), o);
  for (int k = 1; k < demo.keyframe_count(); ++k) {
    EXPECT_EQ(demo.keyframe_lighting(k).gain, demo.keyframe_lighting(0).gain);
  }
  EXPECT_FALSE(shot.faults.distractor.has_value());
  EXPECT_GT(shot.faults.jpeg_quality, 0);
}

}  // namespace
}  // namespace skill::sim
