#include "sim/top_camera.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

#include "vision/camera.h"
#include "sim/cell.h"
#include "tests/test_util.h"

namespace skill::sim {
namespace {

using ::skill::testing::ExpectThrowNaming;
using ::skill::testing::MatrixNear;

// The simulated camera with a small lens distortion, so that every test also exercises undistortion.
learning::CameraCalibration DistortedCalibration() {
  learning::CameraCalibration c = sim::SimulatedCameraCalibration();
  return c;
}

// One camera for the whole program: making one caches 40 MB of rays and shading.
const TopCamera& Camera() {
  static const TopCamera camera(DistortedCalibration());
  return camera;
}

CellScene Quiet(CellScene s) {
  s.lighting = Lighting();
  s.lighting.noise_sigma = 0.0;
  return s;
}

struct Moments {
  double area = 0.0;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  int partial = 0;  // pixels with 0 < coverage < 1
};

Moments Measure(const cv::Mat& coverage) {
  Moments m;
  double su = 0.0, sv = 0.0;
  for (int v = 0; v < coverage.rows; ++v) {
    const float* row = coverage.ptr<float>(v);
    for (int u = 0; u < coverage.cols; ++u) {
      if (row[u] <= 0.0f) continue;
      m.area += row[u];
      su += row[u] * u;
      sv += row[u] * v;
      if (row[u] < 1.0f) ++m.partial;
    }
  }
  if (m.area > 0.0) m.centroid = Eigen::Vector2d(su / m.area, sv / m.area);
  return m;
}

// Mean and standard deviation of the albedo (per channel, then averaged) where `mask` (coverage) is 1.
void AlbedoStats(const cv::Mat& albedo, const cv::Mat& coverage, cv::Vec3d* mean, double* stddev) {
  cv::Mat full = coverage >= 1.0f;
  cv::Scalar m, s;
  cv::meanStdDev(albedo, m, s, full);
  *mean = cv::Vec3d(m[0], m[1], m[2]);
  *stddev = (s[0] + s[1] + s[2]) / 3.0;
}

TEST(TopCameraTest, CachedRaysAgreeWithTheCameraModel) {
  // Verifies the per-pixel rays (Newton-undistorted) against learning::PixelToTable and ProjectToPixel, at the
  // corners, the centre and random pixels of the distorted camera.
  const learning::CameraCalibration c = DistortedCalibration();
  std::vector<std::pair<int, int>> pixels{{0, 0}, {1919, 0}, {0, 1079}, {1919, 1079}, {959, 539}, {960, 540}};
  std::mt19937_64 rng(5);
  for (int k = 0; k < 40; ++k) pixels.emplace_back(static_cast<int>(rng() % 1920), static_cast<int>(rng() % 1080));
  for (const auto& [u, v] : pixels) {
    const Eigen::Vector2d t = Camera().TablePoint(u, v);
    const Eigen::Vector3d expected = learning::PixelToTable(c, Eigen::Vector2d(u, v));
    EXPECT_TRUE(MatrixNear(t, expected.head<2>(), 2e-7)) << "pixel " << u << ", " << v;
    EXPECT_TRUE(MatrixNear(learning::ProjectToPixel(c, Eigen::Vector3d(t.x(), t.y(), 0.0)), Eigen::Vector2d(u, v), 2e-3))
        << "pixel " << u << ", " << v;
  }
  ExpectThrowNaming([] { Camera().TablePoint(1920, 0); }, "outside");
}

TEST(TopCameraTest, RejectsACalibrationItCannotRender) {
  // Verifies the camera's preconditions: a table at z = 0 and a camera above the cell.
  learning::CameraCalibration c = sim::TopDownKinectCalibration();
  c.table_z = 0.1;
  ExpectThrowNaming([&] { TopCamera camera(c); }, "table_z");
  c = sim::TopDownKinectCalibration(0.25, 0.0, 0.2);
  ExpectThrowNaming([&] { TopCamera camera(c); }, "above the cell");
}

TEST(TopCameraTest, PegTopRegionsAreCentredOnTheTruthPixel) {
  // Verifies that the rendered top face of every peg (its anti-aliased coverage) is centred on the truth pixel
  // to < 0.2 px and has the area perspective gives it, on the table, seated, carried high and in moved scenes.
  const learning::CameraCalibration c = DistortedCalibration();
  const std::vector<CellScene> demo = DemonstrationStates(NominalScene(), DefaultTask());
  CellScene held = demo[1];
  held.pegs[0] = PegHeld(PlanarPose{0.33, 0.05, 0.7}, 0.15);
  const std::vector<CellScene> scenes{NominalScene(), demo[8], held, ExperimentScene(6, 3), RandomScene(11)};
  const double camera_z = c.base_T_camera.translation().z();
  double worst = 0.0;
  for (std::size_t k = 0; k < scenes.size(); ++k) {
    const CellScene& s = scenes[k];
    const SceneTruth truth = ComputeTruth(s, c, {});
    for (int i = 0; i < kPegCount; ++i) {
      if (!truth.pegs[i].visible) continue;
      SCOPED_TRACE("scene " + std::to_string(k) + ", peg " + std::to_string(i));
      const Moments m = Measure(Camera().Coverage(s, Surface::kPegTop, i));
      const double error = (m.centroid - truth.pegs[i].pixel).norm();
      worst = std::max(worst, error);
      EXPECT_LT(error, 0.2) << "centroid " << m.centroid.transpose() << ", truth " << truth.pegs[i].pixel.transpose();
      const double side_px = 0.05 * 1060.0 / (camera_z - truth.pegs[i].top_centre.z());
      EXPECT_NEAR(m.area / (side_px * side_px), 1.0, 0.04);
      if (std::abs(std::sin(2.0 * truth.pegs[i].pose.yaw)) > 0.1) {
        EXPECT_GT(m.partial, 100);  // the edges of a turned peg are anti-aliased all along
      }
    }
  }
  std::printf("worst peg-top centroid error: %.4f px\n", worst);
}

TEST(TopCameraTest, ACarriedPegLooksLargerThanOneOnTheTable) {
  // Verifies perspective: the same peg at the same place covers ((1 - 0.05) / (1 - 0.15))^2 times more pixels
  // with its top at 0.15 m than on the table (top at 0.05 m).
  CellScene s = NominalScene();
  const Moments low = Measure(Camera().Coverage(s, Surface::kPegTop, 2));
  s.pegs[2] = PegHeld(s.pegs[2].pose, 0.15);
  const Moments high = Measure(Camera().Coverage(s, Surface::kPegTop, 2));
  EXPECT_NEAR(high.area / low.area, std::pow(0.95 / 0.85, 2.0), 0.005);
}

TEST(TopCameraTest, WhatChangesBetweenKeyframesIsExactlyThePegTop) {
  // Verifies that lifting a peg away, and seating it, changes the image only inside that peg's top face, and
  // that the top has a deliberately low-contrast part (5-20% of it within 15 grey levels of what it covers).
  const std::vector<CellScene> states = DemonstrationStates(Quiet(NominalScene()), DefaultTask());
  for (int op = 0; op < 2; ++op) {
    SCOPED_TRACE("operation " + std::to_string(op));
    const cv::Mat before = Camera().Render(states[2 * op]);
    const cv::Mat lifted = Camera().Render(states[2 * op + 1]);
    const cv::Mat seated = Camera().Render(states[2 * op + 2]);
    const cv::Mat on_table = Camera().Coverage(states[2 * op], Surface::kPegTop, op);
    const cv::Mat in_hole = Camera().Coverage(states[2 * op + 2], Surface::kPegTop, op);
    const cv::Mat* pairs[2][3] = {{&before, &lifted, &on_table}, {&lifted, &seated, &in_hole}};
    for (int change = 0; change < 2; ++change) {
      SCOPED_TRACE(change == 0 ? "lift" : "seat");
      const cv::Mat& coverage = *pairs[change][2];
      cv::Mat diff;
      cv::absdiff(*pairs[change][0], *pairs[change][1], diff);
      std::vector<cv::Mat> channels;
      cv::split(diff, channels);
      const cv::Mat largest = cv::max(cv::max(channels[0], channels[1]), channels[2]);
      const cv::Mat changed = largest > 0;
      const cv::Mat outside = coverage <= 0.0f;
      EXPECT_EQ(cv::countNonZero(changed & outside), 0);
      const cv::Mat full = coverage >= 1.0f;
      const double faint = cv::countNonZero((largest < 15) & full) / static_cast<double>(cv::countNonZero(full));
      if (change == 0) {  // against the table
        EXPECT_GT(faint, 0.05);
        EXPECT_LT(faint, 0.20);
      }
    }
  }
}

TEST(TopCameraTest, SameSceneGivesTheSameBytes) {
  // Verifies determinism: the same scene renders byte-identical images, also from another camera made from the
  // same calibration; another noise draw gives other bytes.
  const CellScene s = ExperimentScene(4, 9);
  const cv::Mat a = Camera().Render(s);
  const cv::Mat b = Camera().Render(s);
  ASSERT_EQ(a.type(), CV_8UC3);
  ASSERT_EQ(a.size(), cv::Size(1920, 1080));
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  const TopCamera other(DistortedCalibration());
  EXPECT_EQ(cv::norm(a, other.Render(s), cv::NORM_INF), 0.0);
  CellScene reseeded = s;
  reseeded.lighting.noise_seed += 1;
  EXPECT_GT(cv::norm(a, Camera().Render(reseeded), cv::NORM_INF), 0.0);
}

TEST(TopCameraTest, SensorNoiseIsGaussianWithTheRequestedSigma) {
  // Verifies the noise: zero mean and a standard deviation of 2 grey levels (plus rounding) per channel.
  CellScene s = NominalScene();
  s.lighting.noise_sigma = 2.0;
  const cv::Mat noisy = Camera().Render(s);
  s.lighting.noise_sigma = 0.0;
  const cv::Mat clean = Camera().Render(s);
  cv::Mat diff;
  cv::subtract(noisy, clean, diff, cv::noArray(), CV_32F);
  cv::Scalar mean, stddev;
  cv::meanStdDev(diff.reshape(1), mean, stddev);
  EXPECT_NEAR(mean[0], 0.0, 0.02);
  EXPECT_NEAR(stddev[0], std::sqrt(4.0 + 1.0 / 6.0), 0.05);
}

TEST(TopCameraTest, LightingScalesTheImageByGainAndGradient) {
  // Verifies the exposure model: value = 255 albedo gain (1 + gradient . (p - (0.25, 0))).
  CellScene s = Quiet(NominalScene());
  const cv::Mat flat = Camera().Render(s);
  s.lighting.gain = 1.1;
  s.lighting.gradient_per_m = Eigen::Vector2d(0.2, -0.1);
  const cv::Mat lit = Camera().Render(s);
  for (const auto& [u, v] : std::vector<std::pair<int, int>>{{100, 100}, {1800, 900}, {960, 200}, {300, 1000}}) {
    const Eigen::Vector2d p = Camera().TablePoint(u, v);
    const double expected = 1.1 * (1.0 + 0.2 * (p.x() - 0.25) - 0.1 * p.y());
    const double ratio = static_cast<double>(lit.at<cv::Vec3b>(v, u)[1]) / flat.at<cv::Vec3b>(v, u)[1];
    EXPECT_NEAR(ratio, expected, 0.006) << "pixel " << u << ", " << v;
  }
}

TEST(TopCameraTest, AppearanceGivesFeaturesOnObjectsOnly) {
  // Verifies the appearance the goal learner relies on: dark empty holes, a richly textured base top and peg
  // tops in their colour families, a nearly uniform table; and SIFT finding plenty of features on the objects
  // and next to none on the table.
  const CellScene s = NominalScene();
  const cv::Mat albedo = Camera().RenderAlbedo(s);
  cv::Vec3d mean;
  double stddev = 0.0;
  AlbedoStats(albedo, Camera().Coverage(s, Surface::kHoleInterior), &mean, &stddev);
  EXPECT_LT(std::max({mean[0], mean[1], mean[2]}), 0.12);
  AlbedoStats(albedo, Camera().Coverage(s, Surface::kBaseTop), &mean, &stddev);
  EXPECT_GT(stddev, 0.12);
  const cv::Rect table_patch(1300, 100, 400, 300);
  cv::Scalar table_mean, table_std;
  cv::meanStdDev(albedo(table_patch), table_mean, table_std);
  EXPECT_GT(table_mean[1], 0.7);
  EXPECT_LT(table_std[1], 0.02);
  std::array<cv::Vec3d, kPegCount> peg_mean;  // BGR
  for (int i = 0; i < kPegCount; ++i) {
    AlbedoStats(albedo, Camera().Coverage(s, Surface::kPegTop, i), &peg_mean[i], &stddev);
    EXPECT_GT(stddev, 0.12) << "peg " << i;
  }
  EXPECT_GT(peg_mean[0][0], peg_mean[0][2] + 0.1);  // blue
  EXPECT_GT(peg_mean[1][2], peg_mean[1][0] + 0.2);  // orange: red over blue, green between
  EXPECT_GT(peg_mean[1][1], peg_mean[1][0]);
  EXPECT_GT(peg_mean[2][1], std::max(peg_mean[2][0], peg_mean[2][2]) + 0.05);  // green
  EXPECT_GT(peg_mean[3][2], std::max(peg_mean[3][0], peg_mean[3][1]) + 0.15);  // red

  const cv::Mat image = Camera().Render(s);
  const SceneTruth truth = ComputeTruth(s, DistortedCalibration());
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  auto count = [&](const cv::Rect& r) {
    std::vector<cv::KeyPoint> keypoints;
    sift->detect(image(r), keypoints);
    return static_cast<int>(keypoints.size());
  };
  const Eigen::Vector2d base_px = learning::ProjectToPixel(DistortedCalibration(), Eigen::Vector3d(0.25, 0.12, 0.03));
  const int base_features = count(cv::Rect(static_cast<int>(base_px.x()) - 150, static_cast<int>(base_px.y()) - 150, 300, 300));
  EXPECT_GT(base_features, 300);
  for (int i = 0; i < kPegCount; ++i) {
    const Eigen::Vector2d p = truth.pegs[i].pixel;
    EXPECT_GE(count(cv::Rect(static_cast<int>(p.x()) - 60, static_cast<int>(p.y()) - 60, 120, 120)), 25) << "peg " << i;
  }
  EXPECT_LE(count(table_patch), 3);
}

TEST(TopCameraTest, AHalfTurnOfTheBaseShows) {
  // Verifies that the base's print is asymmetric: turned by 180 degrees about its centre it looks different.
  CellScene s = NominalScene();
  const cv::Mat a = Camera().RenderAlbedo(s);
  const cv::Mat both_before = Camera().Coverage(s, Surface::kBaseTop) >= 1.0f;
  s.base.yaw = 3.14159265358979323846;
  const cv::Mat b = Camera().RenderAlbedo(s);
  const cv::Mat both = both_before & (Camera().Coverage(s, Surface::kBaseTop) >= 1.0f);
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  EXPECT_GT(cv::mean(diff, both)[1], 0.1);
}

TEST(DemonstrationTest, KeyframesAreTheStatesUnderTheirOwnExposure) {
  // Verifies the 2n + 1 keyframes: each is its state rendered with its own small lighting and noise draw.
  Demonstration demo(Camera(), DemonstrationScene(4));
  ASSERT_EQ(demo.keyframe_count(), 9);
  for (int k : {0, 3, 8}) {
    CellScene s = demo.states()[k];
    s.lighting = demo.keyframe_lighting(k);
    EXPECT_EQ(cv::norm(demo.Keyframe(k), Camera().Render(s), cv::NORM_INF), 0.0) << "keyframe " << k;
    EXPECT_NE(demo.keyframe_lighting(k).noise_seed, demo.keyframe_lighting(k + (k < 8 ? 1 : -1)).noise_seed);
    EXPECT_NEAR(demo.keyframe_lighting(k).gain, demo.states()[0].lighting.gain, 0.016 * demo.states()[0].lighting.gain);
  }
  const SceneTruth truth = demo.Truth();
  ASSERT_EQ(truth.operations.size(), 4u);
  EXPECT_TRUE(MatrixNear(truth.operations[2].pick_point, PegTopCentre(demo.states()[0], 2), 0.0));
  ExpectThrowNaming([&] { demo.Keyframe(9); }, "keyframe index");
}

TEST(DemonstrationTest, VideoShowsTheHandAsARealRecordingWould) {
  // Verifies the video's truth: hand-free pauses at the start, between operations and at the end; each
  // operation's phases in order; a static, visible hand while grasping; and never a hand-free frame between a
  // peg's lift and its seating.
  Demonstration demo(Camera(), DemonstrationScene(4));
  const std::vector<VideoFrameTruth>& frames = demo.frames();
  ASSERT_GT(demo.frame_count(), 200);
  EXPECT_NEAR(frames.back().time_s, (demo.frame_count() - 1) / 10.0, 1e-12);
  EXPECT_EQ(frames.front().phase, VideoPhase::kIdle);
  EXPECT_EQ(frames.back().phase, VideoPhase::kIdle);
  EXPECT_EQ(frames.back().background_state, 8);
  int last_operation = -1;
  VideoPhase last_phase = VideoPhase::kIdle;
  std::array<int, 4> grasp_run{}, idle_before{};
  int idle_run = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const VideoFrameTruth& f = frames[i];
    EXPECT_EQ(f.index, static_cast<int>(i));
    if (f.phase == VideoPhase::kIdle) {
      EXPECT_FALSE(f.hand_visible) << "frame " << i;
      ++idle_run;
    } else {
      if (f.operation != last_operation) {
        ASSERT_EQ(f.operation, last_operation + 1) << "frame " << i;
        idle_before[f.operation] = idle_run;
        last_operation = f.operation;
        last_phase = VideoPhase::kReach;
      }
      EXPECT_GE(static_cast<int>(f.phase), static_cast<int>(last_phase)) << "frame " << i;
      last_phase = f.phase;
      idle_run = 0;
    }
    if (f.background_state % 2 == 1) {
      EXPECT_TRUE(f.hand_visible && f.peg_carried) << "frame " << i << ": a hand-free frame between lift and seat";
    }
    if (f.phase == VideoPhase::kGrasp) {
      EXPECT_TRUE(f.hand_visible);
      if (i > 0 && frames[i - 1].phase == VideoPhase::kGrasp) {
        EXPECT_TRUE(MatrixNear(f.grasp_point, frames[i - 1].grasp_point, 0.0)) << "frame " << i;
      }
      ++grasp_run[f.operation];
    }
  }
  EXPECT_EQ(last_operation, 3);
  EXPECT_GE(idle_run, 8);  // the end pause
  for (int op = 0; op < 4; ++op) {
    EXPECT_GE(grasp_run[op], 4) << "operation " << op;
    EXPECT_GE(idle_before[op], 6) << "operation " << op;
  }
  ExpectThrowNaming([&] { demo.Frame(demo.frame_count()); }, "video frame index");
}

TEST(DemonstrationTest, VideoFramesDifferOnlyByNoiseWhileTheHandRests) {
  // Verifies the rendered video: consecutive frames of the grasp pause differ by sensor noise only, frames of
  // the reach by much more, and the last frame shows the finished assembly.
  Demonstration demo(Camera(), DemonstrationScene(4));
  const std::vector<VideoFrameTruth>& frames = demo.frames();
  int grasp = -1, reach = -1;
  for (int i = 0; i + 1 < demo.frame_count(); ++i) {
    if (grasp < 0 && frames[i].phase == VideoPhase::kGrasp && frames[i + 1].phase == VideoPhase::kGrasp) grasp = i;
    if (reach < 0 && frames[i].phase == VideoPhase::kReach && frames[i].hand_visible) reach = i + 2;
  }
  ASSERT_GE(grasp, 0);
  ASSERT_GE(reach, 0);
  const double resting = cv::norm(demo.Frame(grasp), demo.Frame(grasp + 1), cv::NORM_INF);
  EXPECT_LE(resting, 20.0);  // two draws of at most 4.3 sigma each, sigma = 2
  EXPECT_GT(cv::norm(demo.Frame(reach), demo.Frame(reach + 1), cv::NORM_INF), 60.0);
  CellScene finished = demo.states()[8];
  finished.lighting = demo.states()[0].lighting;
  cv::Mat diff;
  cv::absdiff(demo.Frame(demo.frame_count() - 1), Camera().Render(finished), diff);
  EXPECT_LT(cv::mean(diff)[1], 3.0);
  EXPECT_LE(cv::norm(diff, cv::NORM_INF), 20.0);
}

}  // namespace
}  // namespace skill::sim
