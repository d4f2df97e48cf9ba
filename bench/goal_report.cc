// goal-report: the accuracy figures of the vision side (paper 2.5, Algorithm 2, Figure 9), measured on the
// simulated top camera against its ground truth, in either style (sim::SceneStyle).
//   demonstration: change centres of the keyframes, this algorithm and the naive thresholded centroid
//   experiments 1-6 and random scenes: found rate, pick/place pixel error (median, max), 3D point error,
//   rotation error, goals reported far from the truth (> 2 px, > 5 px), rejections with their reasons;
//   plain-coloured pegs' picks counted apart.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/allocator_tuning.h"
#include "core/angles.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/top_camera.h"

namespace {

using namespace skill;

struct Errors {
  std::vector<double> px, mm, deg, yaw;  // yaw: the absolute yaw the gripper aligns with, folded, deg
  int goals = 0, rejected = 0, min_inliers = 1 << 30, over2 = 0, over5 = 0, scenes = 0, scenes_complete = 0;
  double seconds = 0.0;
  std::vector<double> times;
  std::map<std::string, int> reasons;

  void Add(const Errors& o) {
    px.insert(px.end(), o.px.begin(), o.px.end());
    mm.insert(mm.end(), o.mm.begin(), o.mm.end());
    deg.insert(deg.end(), o.deg.begin(), o.deg.end());
    yaw.insert(yaw.end(), o.yaw.begin(), o.yaw.end());
    times.insert(times.end(), o.times.begin(), o.times.end());
    goals += o.goals;
    rejected += o.rejected;
    over2 += o.over2;
    over5 += o.over5;
    scenes += o.scenes;
    scenes_complete += o.scenes_complete;
    min_inliers = std::min(min_inliers, o.min_inliers);
    seconds += o.seconds;
    for (const auto& [k, v] : o.reasons) reasons[k] += v;
  }
};

double Max(const std::vector<double>& v) { return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()); }
double Mean(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / v.size();
}
double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// The reason without its figures ("too few inliers: 4 < 8" -> "too few inliers"), to count kinds.
std::string Kind(const std::string& reason) { return reason.substr(0, reason.find(':')); }

struct Setup {
  bool photo = false;
  unsigned plain_pegs = 0;
  learning::CameraCalibration nominal;
  std::unique_ptr<sim::TopCamera> camera;  // the nominal camera (demonstration, rendered style)
};

// One scene: textured goals into `e`, the plain pegs' picks into `plain`.
void Check(const learning::GoalGeneraliser& g, const Setup& s, const sim::CellScene& layout, std::uint64_t shot_seed,
           const sim::SceneTruth& demo, bool verbose, Errors* e, Errors* plain) {
  sim::CellScene scene = layout;
  learning::CameraCalibration c = s.nominal;
  cv::Mat image;
  if (s.photo) {
    const sim::PhotoShot shot = sim::PhotoShotOf(layout, shot_seed, s.nominal);
    const sim::TopCamera camera(shot.calibration, s.camera->look());
    scene = shot.scene;
    c = shot.calibration;
    image = camera.Render(shot.scene, shot.faults);
  } else {
    image = s.camera->Render(scene);
  }
  const sim::SceneTruth truth = sim::ComputeTruth(scene, c);
  const auto start = std::chrono::steady_clock::now();
  const auto goals = g.Generalise(image, c);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  e->seconds += seconds;
  e->times.push_back(seconds);
  ++e->scenes;
  bool complete = true;
  const learning::GoalLearningParams& p = g.task().params;
  for (std::size_t i = 0; i < goals.size(); ++i) {
    const sim::OperationTruth& t = truth.operations[i];
    const learning::GoalResult* r[2] = {&goals[i].pick, &goals[i].place};
    const Eigen::Vector2d tpx[2] = {t.pick_pixel, t.place_pixel};
    const Eigen::Vector3d tm[2] = {t.pick_point + p.pick_offset, t.place_point + p.peg_offset};
    const double tyaw[2] = {t.pick_yaw - demo.operations[i].pick_yaw, t.place_yaw - demo.operations[i].place_yaw};
    for (int k = 0; k < 2; ++k) {
      Errors* into = (k == 0 && ((s.plain_pegs >> t.operation.peg) & 1u)) ? plain : e;
      ++into->goals;
      if (!r[k]->found) {
        ++into->rejected;
        ++into->reasons[Kind(r[k]->rejection)];
        complete = false;
        if (verbose) {
          std::printf("    rejected: operation %zu %s (truth at %.1f, %.1f): %s\n", i + 1, k ? "place" : "pick", tpx[k].x(),
                      tpx[k].y(), r[k]->rejection.c_str());
        }
        continue;
      }
      const double err = (Eigen::Vector2d(r[k]->pixel.x, r[k]->pixel.y) - tpx[k]).norm();
      into->px.push_back(err);
      into->over2 += err > 2.0;
      into->over5 += err > 5.0;
      if (err > 2.0) {
        complete = false;
        std::printf("    FAR: operation %zu %s %.2f px from the truth (%d inliers)\n", i + 1, k ? "place" : "pick", err,
                    r[k]->inliers);
      }
      into->mm.push_back(1000.0 * (r[k]->point - tm[k]).norm());
      // A plain square's turn is known modulo a quarter turn only (its colour and outline look the same).
      const double turn_error = r[k]->method == "colour" ? learning::FoldQuarterTurn(r[k]->rotation_rad - tyaw[k])
                                                         : sim::WrapAngle(r[k]->rotation_rad - tyaw[k]);
      into->deg.push_back(std::abs(turn_error) * 180.0 / core::kPi);
      // The yaw the gripper aligns with (modulo a quarter turn): what a 2 mm clearance is sensitive to.
      const double yaw = k == 0 ? goals[i].pick_yaw_rad : goals[i].place_yaw_rad;
      const double true_yaw = k == 0 ? t.pick_yaw : t.place_yaw;
      if (verbose && std::isfinite(yaw)) {
        std::printf("    operation %zu %s yaw %.3f deg (truth %.3f, folded error %.3f) via %s\n", i + 1, k ? "place" : "pick",
                    yaw * 180.0 / core::kPi, true_yaw * 180.0 / core::kPi,
                    learning::FoldQuarterTurn(yaw - true_yaw) * 180.0 / core::kPi, r[k]->method.c_str());
      }
      if (std::isfinite(yaw)) {
        into->yaw.push_back(std::abs(learning::FoldQuarterTurn(yaw - true_yaw)) * 180.0 / core::kPi);
      }
      into->min_inliers = std::min(into->min_inliers, r[k]->inliers);
    }
  }
  e->scenes_complete += complete;
}

void Print(const char* label, const Errors& e) {
  const int found = e.goals - e.rejected;
  std::printf("  %-16s goals %4d, found %4d (%.2f%%) | px median %.3f max %.3f | > 2 px %d, > 5 px %d | mm max %.3f "
              "mean %.3f | deg max %.3f | yaw deg median %.3f max %.3f | min inliers %d",
              label, e.goals, found, e.goals ? 100.0 * found / e.goals : 0.0, Median(e.px), Max(e.px), e.over2, e.over5,
              Max(e.mm), Mean(e.mm), Max(e.deg), Median(e.yaw), Max(e.yaw), found ? e.min_inliers : 0);
  if (e.scenes > 0) {
    std::printf(" | scenes complete %d of %d | ms median %.0f", e.scenes_complete, e.scenes, 1000.0 * Median(e.times));
  }
  std::printf("\n");
  for (const auto& [reason, count] : e.reasons) std::printf("      %4d x %s\n", count, reason.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  skill::learning::TuneAllocatorForVision();  // SIFT's pyramids stay on the heap between images
  CLI::App app{"goal-report: goal learning and generalisation accuracy on the simulated top camera"};
  std::uint64_t seed = 1;
  int random = 20;
  std::string style = "rendered";
  std::vector<int> plain_pegs{3};
  bool verbose = false;
  learning::GoalLearningParams learning_params;
  app.add_option("--seed", seed, "seed of the demonstration's lighting and of experiments 2-6")->capture_default_str();
  app.add_option("--random", random, "random scenes to generalise to")->capture_default_str();
  app.add_option("--style", style, "rendered or photo (sim::SceneStyle, with the photographic faults)")
      ->check(CLI::IsMember({"rendered", "photo"}))
      ->capture_default_str();
  app.add_option("--plain-pegs", plain_pegs, "photo style: pegs with a plain top (counted apart)")->capture_default_str();
  app.add_flag("--verbose", verbose, "print every rejection");
  app.add_option("--change-threshold", learning_params.change_threshold,
                 "goal learning's change threshold, grey levels (0: automatic, per keyframe pair)")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  Setup s;
  s.photo = style == "photo";
  sim::CameraLook look;
  if (s.photo) {
    look.style = sim::SceneStyle::kPhoto;
    for (int p : plain_pegs) {
      if (p < 0 || p >= sim::kPegCount) {
        std::fprintf(stderr, "--plain-pegs: %d is not a peg 0..3\n", p);
        return 2;
      }
      look.plain_pegs |= 1u << p;
    }
    s.plain_pegs = look.plain_pegs;
  }
  s.nominal = sim::SimulatedCameraCalibration();
  s.camera = std::make_unique<sim::TopCamera>(s.nominal, look);
  const learning::CameraCalibration& c = s.nominal;
  sim::DemonstrationOptions demo_options;
  demo_options.seed = seed;
  sim::CellScene initial = sim::DemonstrationScene(seed);
  if (s.photo) {
    const sim::PhotoShot shot = sim::PhotoDemonstrationShot(seed, c);
    initial = shot.scene;
    demo_options.faults = shot.faults;
    demo_options.keyframe_gain_spread = 0.0;
  }
  const sim::Demonstration demonstration(*s.camera, initial, sim::DefaultTask(), demo_options);
  std::vector<cv::Mat> keyframes;
  for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
  const sim::SceneTruth demo = demonstration.Truth();
  const learning::TaskModel task = learning::LearnGoals(keyframes, {}, c, learning_params);

  std::printf("Style %s; demonstration (seed %llu): change centres against the truth, px\n", style.c_str(),
              static_cast<unsigned long long>(seed));
  std::printf("  change thresholds per keyframe pair, grey levels%s:", learning_params.change_threshold > 0.0 ? "" : " (automatic)");
  for (std::size_t k = 1; k < keyframes.size(); ++k) {
    std::printf(" %.1f", learning::ChangeThresholdFor(keyframes[k - 1], keyframes[k], learning_params));
  }
  std::printf("\n");
  for (std::size_t i = 0; i < task.operations.size(); ++i) {
    const auto& op = task.operations[i];
    const auto naive = learning::FindChanges(keyframes[2 * i], keyframes[2 * i + 1], task.params).front().naive_centroid;
    const auto region = learning::FindChanges(keyframes[2 * i + 1], keyframes[2 * i + 2], task.params).front().centre;
    std::printf("  operation %zu: pick %.3f (naive centroid %.3f), place %.3f (change region's centre %.3f)\n", i + 1,
                (Eigen::Vector2d(op.pick_px.x, op.pick_px.y) - demo.operations[i].pick_pixel).norm(),
                (Eigen::Vector2d(naive.x, naive.y) - demo.operations[i].pick_pixel).norm(),
                (Eigen::Vector2d(op.place_px.x, op.place_px.y) - demo.operations[i].place_pixel).norm(),
                (Eigen::Vector2d(region.x, region.y) - demo.operations[i].place_pixel).norm());
    constexpr double kDeg = 180.0 / 3.14159265358979323846;
    std::printf("               yaw error: pick %.3f deg, seated %.3f deg; the transport turn %.3f deg (truth %.3f)\n",
                learning::FoldQuarterTurn(op.pick_yaw_rad - demo.operations[i].pick_yaw) * kDeg,
                learning::FoldQuarterTurn(op.place_yaw_rad - demo.operations[i].place_yaw) * kDeg,
                op.transport_rotation_rad * kDeg, (demo.operations[i].place_yaw - demo.operations[i].pick_yaw) * kDeg);
  }

  const learning::GoalGeneraliser generaliser(task);
  std::printf("Generalisation (bars: found >= 99.5%%, median <= 0.5 px, max <= 2 px, 3D <= 2 mm, none > 5 px):\n");
  Errors all, all_plain;
  for (int e = 1; e <= 6; ++e) {
    Errors err, plain;
    Check(generaliser, s, sim::ExperimentScene(e, seed), sim::ExperimentShotSeed(e, seed),
          demo, true, &err, &plain);
    char label[32];
    std::snprintf(label, sizeof label, "experiment %d", e);
    Print(label, err);
    if (plain.goals > 0) Print("  plain picks", plain);
    all.Add(err);
    all_plain.Add(plain);
  }
  Print("experiments", all);
  if (all_plain.goals > 0) Print("  plain picks", all_plain);
  Errors randoms, randoms_plain;
  for (int r = 0; r < random; ++r) {
    const std::uint64_t scene_seed = seed * 1000 + r;
    Check(generaliser, s, s.photo ? sim::PhotoRandomLayout(scene_seed) : sim::RandomScene(scene_seed), scene_seed, demo,
          verbose, &randoms, &randoms_plain);
  }
  char label[32];
  std::snprintf(label, sizeof label, "%d random", random);
  Print(label, randoms);
  if (randoms_plain.goals > 0) Print("  plain picks", randoms_plain);
  return 0;
}
