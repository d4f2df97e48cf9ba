// The checks that keep a wrong goal from being reported (beyond the paper): the appearance check of a feature
// match (GeneralisationParams::min_pick_ncc), which must refuse a match on a distractor that shares some of the
// object's print, and the colour and silhouette matcher for plain objects (FindColourRegion), which must find the
// one region of the object's colour, size and square outline and refuse when there is none or more than one.
// Synthetic scenes with exact truth; each test also runs its control (the check off, or the scene without the
// trap) to show that the scene really exercises the check.
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "vision/camera.h"
#include "vision/colour_matching.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "tests/vision/synthetic_images.h"

namespace skill::learning {
namespace {

using skill::testing::AddNoise;
using skill::testing::Texture;

const cv::Scalar kTable(150, 160, 172);

// A camera 1 m straight above the table looking down, 640 x 480 (only the pixels matter here).
CameraCalibration DownCamera() {
  CameraCalibration c;
  c.camera_matrix << 1000, 0, 319.5, 0, 1000, 239.5, 0, 0, 1;
  c.width = 640;
  c.height = 480;
  c.base_T_camera.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
  c.base_T_camera.translation() = Eigen::Vector3d(0.25, 0.0, 1.0);
  return c;
}

// ---- The appearance check against a distractor -----------------------------------------------------------------

constexpr int kObject = 80;        // the object's top, px
constexpr int kPickFrame = 120;    // F_pick
constexpr int kPlaceFrame = 300;   // F_peg
const cv::Point kBaseAt(320, 90);  // the base's top-left corner in every scene

// One operation learned by hand: the object's pre-pick observation (its print on the table, the mask the object
// and a 4 px margin) and the base's peg-in-hole observation.
TaskModel OneOperationTask(const cv::Mat& object, const cv::Mat& base) {
  LearnedOperation op;
  op.operation = 1;
  cv::Mat pick(kPickFrame, kPickFrame, CV_8UC3, kTable);
  const int o = (kPickFrame - kObject) / 2;
  object.copyTo(pick(cv::Rect(o, o, kObject, kObject)));
  AddNoise(pick, 1, 2.0);
  op.pre_pick.image = pick;
  op.pre_pick.mask = cv::Mat::zeros(pick.size(), CV_8U);
  op.pre_pick.mask(cv::Rect(o - 4, o - 4, kObject + 8, kObject + 8)).setTo(255);
  op.pre_pick.centre = cv::Point2d((kPickFrame - 1) / 2.0, (kPickFrame - 1) / 2.0);
  op.pick_px = op.pre_pick.centre + cv::Point2d(40, 40);
  op.pre_pick.origin = cv::Point(40, 40);
  op.pick_area_px = kObject * kObject;
  cv::Mat place = base.clone();
  AddNoise(place, 2, 2.0);
  op.peg_in_hole.image = place;
  op.peg_in_hole.mask = cv::Mat(place.size(), CV_8U, cv::Scalar(255));
  op.peg_in_hole.centre = cv::Point2d((kPlaceFrame - 1) / 2.0, (kPlaceFrame - 1) / 2.0);
  op.peg_in_hole.origin = kBaseAt;
  op.peg_in_hole.keyframe = 2;
  op.place_px = op.peg_in_hole.centre + cv::Point2d(kBaseAt);
  op.place_area_px = kObject * kObject;
  TaskModel task;
  task.operations.push_back(op);
  task.image_size = cv::Size(640, 480);
  return task;
}

struct DistractorScene {
  cv::Mat object, base, distractor;
  cv::Point2d object_centre{99.5, 99.5};       // where the object stands when it is there
  cv::Point2d distractor_centre{99.5, 379.5};  // where the distractor stands
};

// The distractor carries the object's print on its left 35% (a shared label) and a print of its own elsewhere:
// enough of the object's features for a homography, not its appearance.
DistractorScene MakeDistractorScene() {
  DistractorScene s;
  s.object = Texture(cv::Size(kObject, kObject), 101);
  s.base = Texture(cv::Size(kPlaceFrame, kPlaceFrame), 202);
  s.distractor = Texture(cv::Size(kObject, kObject), 303);
  const int shared = static_cast<int>(0.35 * kObject);
  s.object(cv::Rect(0, 0, shared, kObject)).copyTo(s.distractor(cv::Rect(0, 0, shared, kObject)));
  return s;
}

cv::Mat Compose(const DistractorScene& s, bool with_object, bool with_distractor) {
  cv::Mat image(480, 640, CV_8UC3, kTable);
  s.base.copyTo(image(cv::Rect(kBaseAt, s.base.size())));
  const auto put = [&](const cv::Mat& m, const cv::Point2d& centre) {
    const cv::Point tl(static_cast<int>(centre.x - (kObject - 1) / 2.0), static_cast<int>(centre.y - (kObject - 1) / 2.0));
    m.copyTo(image(cv::Rect(tl, m.size())));
  };
  if (with_object) put(s.object, s.object_centre);
  if (with_distractor) put(s.distractor, s.distractor_centre);
  AddNoise(image, 7, 3.0);
  return image;
}

GeneralisationParams WholeImage() {
  GeneralisationParams p;
  p.workspace_radius_m = 0.0;  // the synthetic camera's workspace is the whole frame
  return p;
}

TEST(GoalChecksTest, AMatchOnADistractorSharingTheObjectsPrintIsRefusedByTheAppearanceCheck) {
  // Verifies that with the object absent and a distractor carrying part of its print present, the pick is
  // refused by the appearance check rather than reported on the distractor; the controls show that the feature
  // match alone, and the correlation over the whole mask alone, would have reported the distractor's position.
  const DistractorScene s = MakeDistractorScene();
  const CameraCalibration camera = DownCamera();
  const cv::Mat image = Compose(s, /*with_object=*/false, /*with_distractor=*/true);

  GeneralisationParams off = WholeImage();
  off.min_pick_ncc = 0.0;
  off.colour_fallback = false;
  const std::vector<OperationGoals> unchecked = GoalGeneraliser(OneOperationTask(s.object, s.base), off).Generalise(image, camera);
  ASSERT_EQ(unchecked.size(), 1u);
  ASSERT_TRUE(unchecked[0].pick.found) << "control: the distractor must pass the feature match alone ("
                                       << unchecked[0].pick.rejection << ")";
  EXPECT_LT(cv::norm(unchecked[0].pick.pixel - s.distractor_centre), 30.0) << "control: reported on the distractor";
  // A correlation over the whole mask alone is fooled too: the shared side and the table margin carry it.
  GeneralisationParams whole_only = WholeImage();
  whole_only.pick_ncc_by_quadrant = false;
  whole_only.colour_fallback = false;
  const std::vector<OperationGoals> whole =
      GoalGeneraliser(OneOperationTask(s.object, s.base), whole_only).Generalise(image, camera);
  ASSERT_EQ(whole.size(), 1u);
  EXPECT_TRUE(whole[0].pick.found) << "control: the whole-mask correlation passes it (" << whole[0].pick.rejection << ")";
  EXPECT_GT(whole[0].pick.appearance_ncc, 0.5);

  const std::vector<OperationGoals> checked =
      GoalGeneraliser(OneOperationTask(s.object, s.base), WholeImage()).Generalise(image, camera);
  ASSERT_EQ(checked.size(), 1u);
  EXPECT_FALSE(checked[0].pick.found) << "reported at " << checked[0].pick.pixel << ", correlation "
                                      << checked[0].pick.appearance_ncc;
  EXPECT_NE(checked[0].pick.rejection.find("appearance check failed"), std::string::npos) << checked[0].pick.rejection;
  EXPECT_LT(checked[0].pick.appearance_ncc, 0.5);
  // The base is there: its place is found, and passes its own check.
  EXPECT_TRUE(checked[0].place.found) << checked[0].place.rejection;
  EXPECT_LT(cv::norm(checked[0].place.pixel - (cv::Point2d(kBaseAt) + cv::Point2d(149.5, 149.5))), 0.5);
}

TEST(GoalChecksTest, TheObjectIsFoundBesideTheDistractorAndPassesTheAppearanceCheck) {
  // Verifies that the check does not refuse the true object when the distractor stands beside it: the pick is
  // reported on the object, to a fraction of a pixel, with a high correlation.
  const DistractorScene s = MakeDistractorScene();
  const CameraCalibration camera = DownCamera();
  const cv::Mat image = Compose(s, /*with_object=*/true, /*with_distractor=*/true);
  const std::vector<OperationGoals> goals =
      GoalGeneraliser(OneOperationTask(s.object, s.base), WholeImage()).Generalise(image, camera);
  ASSERT_EQ(goals.size(), 1u);
  ASSERT_TRUE(goals[0].pick.found) << goals[0].pick.rejection;
  EXPECT_LT(cv::norm(goals[0].pick.pixel - s.object_centre), 0.5) << goals[0].pick.pixel;
  EXPECT_GT(goals[0].pick.appearance_ncc, 0.8);
}

// ---- The colour and silhouette matcher for plain objects -------------------------------------------------------

const cv::Scalar kRed(40, 50, 200);
constexpr double kSide = 60.0;  // the plain object's top, px

// A grey print (no chromaticity to confuse the colour with) on which squares are drawn.
cv::Mat GreyTable(cv::Size size, std::uint64_t seed) {
  cv::Mat grey;
  cv::cvtColor(Texture(size, seed), grey, cv::COLOR_BGR2GRAY);
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

// A filled square (or a bar of `aspect`) of `side` px turned by `turn_rad`, centred on `centre` (sub-pixel, the
// pixel-centre convention), blended in by its exact coverage: drawn 16 times larger in a window around it (a
// coarse pixel u spans fine pixels 16u .. 16u + 15, its centre at 16u + 7.5) and averaged back down.
void DrawSquare(cv::Mat& image, const cv::Point2d& centre, double side, double turn_rad, const cv::Scalar& colour,
                double aspect = 1.0) {
  constexpr int kFine = 16, kShift = 4;
  const int half = static_cast<int>(std::ceil(side * aspect)) + 2;
  const cv::Rect window = cv::Rect(static_cast<int>(centre.x) - half, static_cast<int>(centre.y) - half, 2 * half, 2 * half) &
                          cv::Rect(0, 0, image.cols, image.rows);
  cv::Mat fine = cv::Mat::zeros(window.height * kFine, window.width * kFine, CV_8U);
  const double c = std::cos(turn_rad), s = std::sin(turn_rad);
  const double hx = side * aspect / 2.0, hy = side / 2.0;
  std::vector<cv::Point> corners;
  for (const cv::Point2d& k : {cv::Point2d(-hx, -hy), cv::Point2d(hx, -hy), cv::Point2d(hx, hy), cv::Point2d(-hx, hy)}) {
    const cv::Point2d p = centre - cv::Point2d(window.tl()) + cv::Point2d(c * k.x - s * k.y, s * k.x + c * k.y);
    // Fine coordinates of p (OpenCV's fill covers a fine pixel when its centre is inside).
    const cv::Point2d q = kFine * p + cv::Point2d(7.5, 7.5);
    corners.emplace_back(static_cast<int>(std::lround(q.x * (1 << kShift))), static_cast<int>(std::lround(q.y * (1 << kShift))));
  }
  cv::fillConvexPoly(fine, corners, cv::Scalar(255), cv::LINE_8, kShift);
  cv::Mat alpha;
  cv::resize(fine, alpha, window.size(), 0, 0, cv::INTER_AREA);
  cv::Mat part = image(window);
  for (int v = 0; v < part.rows; ++v) {
    for (int u = 0; u < part.cols; ++u) {
      const double a = alpha.at<uchar>(v, u) / 255.0;
      if (part.channels() == 1) {
        part.at<uchar>(v, u) = cv::saturate_cast<uchar>(a * colour[0] + (1 - a) * part.at<uchar>(v, u));
        continue;
      }
      cv::Vec3b& px = part.at<cv::Vec3b>(v, u);
      for (int ch = 0; ch < 3; ++ch) px[ch] = cv::saturate_cast<uchar>(a * colour[ch] + (1 - a) * px[ch]);
    }
  }
}

// The model learned from a demonstration patch: the plain square on the table, the mask it and a 4 px margin.
ColourModel PlainModel() {
  cv::Mat patch(120, 120, CV_8UC3, kTable);
  DrawSquare(patch, {59.5, 59.5}, kSide, 0.1, kRed);
  AddNoise(patch, 3, 2.0);
  cv::Mat mask = cv::Mat::zeros(patch.size(), CV_8U);
  DrawSquare(mask, {59.5, 59.5}, kSide + 8, 0.1, cv::Scalar(255));
  const std::optional<ColourModel> m = LearnColourModel(patch, mask, 4, kSide * kSide);
  if (!m) throw std::runtime_error("the plain square gave no colour model");
  return *m;
}

TEST(GoalChecksTest, AColourModelIsLearnedOnlyFromAPlainColouredObject) {
  // Verifies that the red square gives a model of its chromaticity, and that a printed object or a grey one
  // gives none (they are left to the feature match).
  const ColourModel m = PlainModel();
  EXPECT_NEAR(m.chroma.x, 200.0 / 290.0, 0.02);
  EXPECT_NEAR(m.chroma.y, 50.0 / 290.0, 0.02);
  EXPECT_LT(m.spread, 0.02);
  cv::Mat mask = cv::Mat::zeros(120, 120, CV_8U);
  mask(cv::Rect(20, 20, 80, 80)).setTo(255);
  cv::Mat printed(120, 120, CV_8UC3, kTable);
  Texture(cv::Size(80, 80), 5).copyTo(printed(cv::Rect(20, 20, 80, 80)));
  EXPECT_FALSE(LearnColourModel(printed, mask, 4, 6400).has_value());
  cv::Mat grey(120, 120, CV_8UC3, cv::Scalar(128, 128, 128));
  EXPECT_FALSE(LearnColourModel(grey, mask, 4, 6400).has_value());
}

TEST(GoalChecksTest, TheOnePlainObjectIsFoundToAFractionOfAPixelAtAnyTurnAndUnderFlicker) {
  // Verifies that a plain square of the model's colour is found at its centre (within 0.4 px) at several turns
  // and sub-pixel positions, also when the whole image is 20% darker (flicker), and that beside it a square of
  // the colour but 2.25 times the area and a bar of aspect 3 are not taken for it.
  const ColourModel model = PlainModel();
  const std::vector<std::pair<cv::Point2d, double>> cases = {
      {{180.3, 140.7}, 0.0}, {{420.55, 300.25}, 0.5}, {{250.8, 360.4}, -0.3}, {{500.1, 120.9}, 0.78}};
  for (const auto& [centre, turn] : cases) {
    for (const double gain : {1.0, 0.8}) {
      cv::Mat image = GreyTable(cv::Size(640, 480), 9);
      DrawSquare(image, centre, kSide, turn, kRed);
      DrawSquare(image, {90, 400}, 1.5 * kSide, 0.2, kRed);           // too big
      DrawSquare(image, {560, 400}, kSide / 1.7, 0.0, kRed, 3.0);     // a bar
      image.convertTo(image, CV_8UC3, gain);
      AddNoise(image, 11, 3.0);
      const ColourMatch m = FindColourRegion(image, cv::Rect(), model);
      const std::string where = "square at " + std::to_string(centre.x) + ", " + std::to_string(centre.y) +
                                " turned " + std::to_string(turn) + ", gain " + std::to_string(gain);
      ASSERT_TRUE(m.found) << where << ": " << m.rejection;
      EXPECT_EQ(m.candidates, 1) << where;
      // 0.4 px, not less: the centroid's weights ramp over a chroma distance far smaller than the object's from
      // the table, so a rim pixel counts all or nothing rather than by its coverage, and an edge parallel to
      // the pixel grid biases the centre by up to 0.37 px (measured; the 500 photo scenes' plain max: 0.38 px).
      EXPECT_LT(cv::norm(m.centre - centre), 0.4) << where << ": found at " << m.centre;
    }
  }
}

TEST(GoalChecksTest, NoPlainObjectOfTheColourIsRefusedNamingTheNearestRegion) {
  // Verifies that with no square of the model's colour (a green one of the right size, and a red one far too
  // big) the matcher refuses, saying there is no region, and names the nearest near-miss.
  const ColourModel model = PlainModel();
  cv::Mat image = GreyTable(cv::Size(640, 480), 9);
  DrawSquare(image, {200, 200}, kSide, 0.3, cv::Scalar(60, 190, 60));
  DrawSquare(image, {450, 300}, 1.6 * kSide, 0.0, kRed);
  AddNoise(image, 12, 3.0);
  const ColourMatch m = FindColourRegion(image, cv::Rect(), model);
  EXPECT_FALSE(m.found) << "found at " << m.centre;
  EXPECT_EQ(m.candidates, 0);
  EXPECT_NE(m.rejection.find("no region of its colour and size"), std::string::npos) << m.rejection;
  EXPECT_NE(m.rejection.find("nearest: area 2."), std::string::npos) << m.rejection;
}

TEST(GoalChecksTest, TwoPlainObjectsOfTheColourAreRefusedAsAmbiguous) {
  // Verifies that two squares of the model's colour and size are refused as ambiguous rather than one of them
  // reported, and that the region of interest decides: the same image with one of them outside it gives that one.
  const ColourModel model = PlainModel();
  cv::Mat image = GreyTable(cv::Size(640, 480), 9);
  DrawSquare(image, {150.4, 200.6}, kSide, 0.2, kRed);
  DrawSquare(image, {470.2, 260.1}, kSide, -0.4, kRed);
  AddNoise(image, 13, 3.0);
  const ColourMatch both = FindColourRegion(image, cv::Rect(), model);
  EXPECT_FALSE(both.found) << "found at " << both.centre;
  EXPECT_EQ(both.candidates, 2);
  EXPECT_NE(both.rejection.find("ambiguous: 2 regions"), std::string::npos) << both.rejection;
  const ColourMatch left = FindColourRegion(image, cv::Rect(0, 0, 320, 480), model);
  ASSERT_TRUE(left.found) << left.rejection;
  EXPECT_LT(cv::norm(left.centre - cv::Point2d(150.4, 200.6)), 0.25) << left.centre;
}

}  // namespace
}  // namespace skill::learning
