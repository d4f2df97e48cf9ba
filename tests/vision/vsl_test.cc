// Goal learning from keyframes (paper 2.5, Algorithm 2, demonstration half) on synthetic images with known
// truth: change centres, observation patches and masks, and the errors for keyframes that do not fit.
#include "vision/vsl.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "sim/cell.h"
#include "vision/camera.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::sim::TopDownKinectCalibration;

constexpr int kWidth = 640;
constexpr int kHeight = 480;
const cv::Scalar kTable(190, 195, 200);

// A plain table with mild sensor noise.
cv::Mat Table(std::uint64_t seed) {
  cv::Mat image(kHeight, kWidth, CV_8UC3, kTable);
  cv::Mat noise(image.size(), CV_16SC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 2);
  cv::Mat out;
  image.convertTo(out, CV_16SC3);
  out += noise;
  out.convertTo(image, CV_8UC3);
  return image;
}

// A textured square of side `side` px centred at `centre`, turned by `angle_deg`, drawn 4x supersampled so its
// edges are anti-aliased. One corner quadrant has the table's colour (a low-contrast part).
void DrawObject(cv::Mat* image, cv::Point2d centre, double side, double angle_deg, std::uint64_t texture_seed,
                bool low_contrast_corner) {
  constexpr int kSuper = 4;
  const int tex = 64;
  cv::Mat texture(tex, tex, CV_8UC3);
  cv::RNG rng(texture_seed);
  texture.setTo(cv::Scalar(40, 90, 200));
  for (int k = 0; k < 40; ++k) {
    const cv::Point p(rng.uniform(0, tex), rng.uniform(0, tex));
    cv::circle(texture, p, rng.uniform(2, 8), cv::Scalar(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 120)),
               cv::FILLED);
  }
  if (low_contrast_corner) texture(cv::Rect(0, 0, tex / 3, tex / 3)).setTo(kTable + cv::Scalar(6, 6, 6));
  const double a = angle_deg * CV_PI / 180.0;
  const cv::Rect box(static_cast<int>(centre.x - side), static_cast<int>(centre.y - side), static_cast<int>(2 * side),
                     static_cast<int>(2 * side));
  for (int y = box.y; y < box.y + box.height; ++y) {
    for (int x = box.x; x < box.x + box.width; ++x) {
      cv::Vec3d sum(0, 0, 0);
      int inside = 0;
      for (int sy = 0; sy < kSuper; ++sy) {
        for (int sx = 0; sx < kSuper; ++sx) {
          const double px = x - 0.5 + (sx + 0.5) / kSuper - centre.x;
          const double py = y - 0.5 + (sy + 0.5) / kSuper - centre.y;
          const double lx = std::cos(a) * px + std::sin(a) * py;
          const double ly = -std::sin(a) * px + std::cos(a) * py;
          if (std::abs(lx) > side / 2 || std::abs(ly) > side / 2) continue;
          const int tx = std::min(tex - 1, static_cast<int>((lx / side + 0.5) * tex));
          const int ty = std::min(tex - 1, static_cast<int>((ly / side + 0.5) * tex));
          sum += cv::Vec3d(texture.at<cv::Vec3b>(ty, tx));
          ++inside;
        }
      }
      if (inside == 0) continue;
      const double w = static_cast<double>(inside) / (kSuper * kSuper);
      cv::Vec3b& dst = image->at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) dst[c] = cv::saturate_cast<uchar>((1 - w) * dst[c] + sum[c] / (kSuper * kSuper));
    }
  }
}

CameraCalibration SmallCamera() {
  CameraCalibration c = TopDownKinectCalibration(0.25, 0.0, 1.0);
  c.width = kWidth;
  c.height = kHeight;
  c.camera_matrix(0, 2) = (kWidth - 1) / 2.0;
  c.camera_matrix(1, 2) = (kHeight - 1) / 2.0;
  return c;
}

TEST(VslTest, ChangeCentreIsExactDespiteALowContrastCorner) {
  // Verifies that the centre of a removed object is found to a small fraction of a pixel although a corner of it
  // has the table's colour, where the naive thresholded centroid is pulled away by more than a pixel.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> pos(150.0, 450.0), angle(-40.0, 40.0), frac(0.0, 1.0);
  double worst = 0.0, worst_naive_bias = 0.0;
  for (int trial = 0; trial < 8; ++trial) {
    const cv::Point2d centre(pos(rng) + frac(rng), pos(rng) * 0.7 + frac(rng));
    const cv::Mat after = Table(100 + trial);
    cv::Mat before = Table(200 + trial);
    DrawObject(&before, centre, 56.0, angle(rng), 3, true);
    const std::vector<ChangeRegion> changes = FindChanges(before, after, GoalLearningParams{});
    ASSERT_EQ(changes.size(), 1u) << "trial " << trial;
    const double error = std::hypot(changes[0].centre.x - centre.x, changes[0].centre.y - centre.y);
    const double naive = std::hypot(changes[0].naive_centroid.x - centre.x, changes[0].naive_centroid.y - centre.y);
    worst = std::max(worst, error);
    worst_naive_bias = std::max(worst_naive_bias, naive);
  }
  EXPECT_LT(worst, 0.35) << "worst centre error, px";
  EXPECT_GT(worst_naive_bias, 1.0) << "the naive centroid should be visibly biased here";
}

TEST(VslTest, FindsSeveralChangesLargestFirstAndIgnoresALightingDrift) {
  // Verifies that two separate changes come back as two regions, largest first, and that a 10% lighting change of
  // the whole scene is not a change.
  cv::Mat before = Table(1);
  cv::Mat after = Table(2);
  DrawObject(&before, {150.5, 200.25}, 60.0, 10.0, 5, false);
  DrawObject(&after, {450.0, 300.0}, 40.0, 0.0, 6, false);
  after.convertTo(after, CV_8UC3, 1.1);
  const std::vector<ChangeRegion> changes = FindChanges(before, after, GoalLearningParams{});
  ASSERT_EQ(changes.size(), 2u);
  EXPECT_GT(changes[0].area_px, changes[1].area_px);
  EXPECT_NEAR(changes[0].centre.x, 150.5, 0.5);
  EXPECT_NEAR(changes[1].centre.x, 450.0, 0.5);

  EXPECT_TRUE(FindChanges(before, before * 1.1, GoalLearningParams{}).empty());
}

// A plain table with sensor noise of `sigma` grey levels.
cv::Mat NoisyTable(std::uint64_t seed, double sigma) {
  cv::Mat noise(kHeight, kWidth, CV_16SC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, sigma);
  cv::Mat out(kHeight, kWidth, CV_16SC3, kTable);
  out += noise;
  cv::Mat image;
  out.convertTo(image, CV_8UC3);
  return image;
}

TEST(VslTest, TheAutomaticChangeThresholdRisesWithTheNoiseBetweenItsBounds) {
  // Verifies the automatic threshold (change_threshold 0, the default): the floor for a quiet camera, higher for a
  // noisy one (4 times the difference's 99th percentile), the ceiling for a very noisy one, and a fixed threshold
  // used as given. The quiet pair's object is still found with the default.
  const GoalLearningParams automatic;
  ASSERT_EQ(automatic.change_threshold, 0.0);
  cv::Mat before = Table(1);
  const cv::Mat after = Table(2);
  EXPECT_EQ(ChangeThresholdFor(before, after, automatic), kAutoThresholdMin);
  DrawObject(&before, {300.0, 200.0}, 56.0, 10.0, 3, false);
  EXPECT_EQ(FindChanges(before, after, automatic).size(), 1u);

  const double noisy = ChangeThresholdFor(NoisyTable(3, 5.0), NoisyTable(4, 5.0), automatic);
  EXPECT_GT(noisy, kAutoThresholdMin);
  EXPECT_LT(noisy, kAutoThresholdMax);
  EXPECT_EQ(ChangeThresholdFor(NoisyTable(5, 20.0), NoisyTable(6, 20.0), automatic), kAutoThresholdMax);

  GoalLearningParams fixed;
  fixed.change_threshold = 17.0;
  EXPECT_EQ(ChangeThresholdFor(NoisyTable(5, 20.0), NoisyTable(6, 20.0), fixed), 17.0);
  fixed.change_threshold = -1.0;
  EXPECT_THROW(fixed.CheckInvariants(), LearningError);
}

// k0..k4 of a two-operation demonstration: object A at a, B at b; hole h1, h2 on a textured base.
struct Demo {
  std::vector<cv::Mat> keyframes;
  cv::Point2d picks[2], places[2];
};

Demo TwoOperationDemo() {
  Demo d;
  d.picks[0] = {140.3, 150.6};
  d.picks[1] = {150.8, 330.1};
  d.places[0] = {430.2, 200.4};
  d.places[1] = {440.6, 330.9};
  // The base: a textured block with dark holes.
  cv::Mat scene = Table(10);
  cv::RNG rng(99);
  const cv::Rect base(360, 120, 160, 300);
  scene(base).setTo(cv::Scalar(120, 160, 140));
  for (int k = 0; k < 150; ++k) {
    cv::circle(scene, {base.x + rng.uniform(0, base.width), base.y + rng.uniform(0, base.height)}, rng.uniform(2, 6),
               cv::Scalar(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 255)), cv::FILLED);
  }
  for (const cv::Point2d& h : d.places) cv::rectangle(scene, cv::Rect(int(h.x) - 31, int(h.y) - 31, 62, 62), cv::Scalar(25, 25, 25), cv::FILLED);
  cv::Mat state = scene.clone();
  DrawObject(&state, d.picks[0], 56.0, 15.0, 11, true);
  DrawObject(&state, d.picks[1], 56.0, -20.0, 12, true);
  d.keyframes.push_back(state.clone());
  for (int op = 0; op < 2; ++op) {
    // Lift: repaint the table where the object was.
    cv::Mat lifted = state.clone();
    const cv::Rect r(int(d.picks[op].x) - 45, int(d.picks[op].y) - 45, 90, 90);
    scene(r).copyTo(lifted(r));
    d.keyframes.push_back(lifted.clone());
    DrawObject(&lifted, d.places[op], 56.0, 0.0, 11 + op, true);
    d.keyframes.push_back(lifted.clone());
    state = lifted;
  }
  return d;
}

TEST(VslTest, LearnsCentresPatchesAndMasksOfATwoOperationDemonstration) {
  // Verifies that LearnGoals recovers each operation's pick and place centre, cuts 120 and 300 px patches around
  // them from the right keyframes, masks the pre-pick patch to the object and the peg-in-hole patch to what never
  // changed, and keeps the task order.
  const Demo d = TwoOperationDemo();
  const TaskModel task = LearnGoals(d.keyframes, {}, SmallCamera());
  ASSERT_EQ(task.operations.size(), 2u);
  for (int op = 0; op < 2; ++op) {
    const LearnedOperation& o = task.operations[op];
    EXPECT_EQ(o.operation, op + 1);
    EXPECT_LT(cv::norm(o.pick_px - d.picks[op]), 0.35) << "operation " << op + 1;
    EXPECT_LT(cv::norm(o.place_px - d.places[op]), 0.35) << "operation " << op + 1;
    EXPECT_EQ(o.pre_pick.image.size(), cv::Size(120, 120));
    // 300 px, cut where the keyframe's edge is nearer than 150 px.
    const cv::Rect place_frame = cv::Rect(cv::Point(cvRound(o.place_px.x - 150), cvRound(o.place_px.y - 150)),
                                          cv::Size(300, 300)) & cv::Rect(0, 0, kWidth, kHeight);
    EXPECT_EQ(o.peg_in_hole.image.size(), place_frame.size());
    EXPECT_EQ(o.pre_pick.keyframe, 2 * op);
    EXPECT_EQ(o.peg_in_hole.keyframe, 2 * op + 2);
    EXPECT_LT(cv::norm(o.pre_pick.centre + cv::Point2d(o.pre_pick.origin) - o.pick_px), 1e-9);
    // The object mask covers the object's middle but not the patch's corners.
    EXPECT_EQ(o.pre_pick.mask.at<uchar>(cv::Point(o.pre_pick.centre)), 255);
    EXPECT_EQ(o.pre_pick.mask.at<uchar>(0, 0), 0);
    // The static mask excludes the seated object itself.
    EXPECT_EQ(o.peg_in_hole.mask.at<uchar>(cv::Point(o.peg_in_hole.centre)), 0);
    EXPECT_GT(cv::countNonZero(o.peg_in_hole.mask), 0);
  }
  EXPECT_NO_THROW(task.CheckInvariants());
}

TEST(VslTest, RefusesKeyframesThatDoNotFitADemonstration) {
  // Verifies the errors for a count that is not 2 * eta + 1, a pair with no change, a pair with two changes and a
  // size that differs, each naming the keyframes at fault.
  const Demo d = TwoOperationDemo();
  const CameraCalibration camera = SmallCamera();
  const std::vector<std::string> names{"a.png", "b.png", "c.png", "d.png", "e.png"};
  testing::ExpectThrowNaming([&] { LearnGoals({d.keyframes[0], d.keyframes[1]}, names, camera); }, "expected 2 * eta + 1");
  std::vector<cv::Mat> same = d.keyframes;
  same[2] = same[1].clone();
  testing::ExpectThrowNaming([&] { LearnGoals(same, names, camera); }, "b.png -> c.png: no change");
  std::vector<cv::Mat> two = d.keyframes;
  two[1] = d.keyframes[3].clone();  // the first object lifted and the second too
  DrawObject(&two[1], {300, 420}, 40, 0, 77, false);
  testing::ExpectThrowNaming([&] { LearnGoals(two, names, camera); }, "a.png -> b.png: 4 separate changes");
  std::vector<cv::Mat> sizes = d.keyframes;
  cv::resize(sizes[3], sizes[3], cv::Size(320, 240));
  testing::ExpectThrowNaming([&] { LearnGoals(sizes, names, camera); }, "d.png: size 320x240");
}

}  // namespace
}  // namespace skill::learning
