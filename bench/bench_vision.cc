// Benchmarks of goal generalisation (paper 2.5, Algorithm 2, FindBestMatch): SIFT scene features, observation
// matching, and the whole 4-operation task on a 1920 x 1080 image. Bar (DESIGN.md): <= 300 ms median on this
// 2-core machine for 4 pre-pick (120 x 120) + 4 peg-in-hole (300 x 300) observations, scene features included,
// with centre errors <= 1 px. Every option of FeatureParams is measured here, with the accuracy it costs as
// counters (err_max_px: the largest centre error of the 8 observations; found: how many were found).
//
// The scene is synthetic but shaped like the cell: a plain table with a gentle illumination field, four
// textured ~55 x 55 px objects and a textured ~340 x 120 px base with four holes, plus sensor noise. The
// observations are cut from a "demonstration" image with the objects elsewhere, with feature masks of the part
// (as the goal learning makes them); the scene has every object moved and turned, so the truth of each centre
// is known. The worst case adds a table textured everywhere (the same in both images: static clutter).
//
// Run: taskset -c 0,1 build/release/bench/bench_vision --benchmark_repetitions=5
//        --benchmark_report_aggregates_only=true
// (with the allocator settings of main(); see there).
//
// Medians measured on the 2-core AMD EPYC 2.1 GHz VM (taskset -c 0,1 unless said), with the allocator settings:
//   GeneraliseTaskDefaults, 900 x 900 workspace roi            82 ms   (1 core: 121 ms)  centre error <= 0.09 px
//   GeneraliseTaskDefaults, whole 1920 x 1080 frame (at 0.69)   81 ms   (1 core: 142 ms)  centre error <= 0.23 px
//   GeneraliseTaskUncached (observation features detected too) 140 ms
//   TexturedTable, whole frame, defaults                       218 ms                     centre error <= 0.21 px
//   SceneFeatures roi native: 1 worker 75 ms, 2 workers x 1 tile 60 ms, x 2 tiles 64 ms, x 4 tiles 157 ms
//   SceneFeatures roi half size (scene_scale 0.5): 1 worker 25 ms, 2 workers 30 ms (half size costs the
//     pre-pick patches 2/3 of their matches: 10-17 instead of 30-53; centre error <= 0.16 px)
//   MatchObservations (8 matches on cached scene features)      22 ms
// With glibc's default allocator settings the same defaults take 100-440 ms, depending on the process's history.
#include <malloc.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/allocator_tuning.h"
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "vision/goal_matching.h"

namespace {

using namespace skill::learning;

const cv::Size kFrame(1920, 1080);
const cv::Rect kWorkspace(510, 90, 900, 900);  // the robot's reachable workspace as the camera sees it

struct Pose {
  double x, y, theta;  // centre (pixels) and counter-clockwise on-screen turn (radians)
};

// Random rectangles, discs and strokes of random colours on a coloured ground, slightly blurred (printed labels,
// wood grain, moulding marks: what gives real parts their SIFT features).
cv::Mat Texture(cv::Size size, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> grey(0, 255);
  cv::Mat t(size, CV_8UC3, cv::Scalar(grey(rng), grey(rng), grey(rng)));
  std::uniform_int_distribution<int> x(0, size.width - 1);
  std::uniform_int_distribution<int> y(0, size.height - 1);
  std::uniform_int_distribution<int> extent(2, std::max(3, std::min(size.width, size.height) / 5));
  const int shapes = size.area() / 50;
  for (int i = 0; i < shapes; ++i) {
    const cv::Scalar colour(grey(rng), grey(rng), grey(rng));
    switch (i % 3) {
      case 0: cv::rectangle(t, cv::Rect(x(rng), y(rng), extent(rng), extent(rng)), colour, cv::FILLED, cv::LINE_AA); break;
      case 1: cv::circle(t, {x(rng), y(rng)}, extent(rng) / 2 + 1, colour, cv::FILLED, cv::LINE_AA); break;
      default: cv::line(t, {x(rng), y(rng)}, {x(rng), y(rng)}, colour, 1 + i % 2, cv::LINE_AA); break;
    }
  }
  cv::GaussianBlur(t, t, cv::Size(0, 0), 0.7);
  return t;
}

// Maps the texture's centre to pose (x, y) turned by theta counter-clockwise on screen.
cv::Matx23d Placement(cv::Size texture, const Pose& p) {
  const double c = std::cos(p.theta);
  const double s = std::sin(p.theta);
  const double cx = (texture.width - 1) / 2.0;
  const double cy = (texture.height - 1) / 2.0;
  // Screen counter-clockwise is image-clockwise-negative: u = c x + s y, v = -s x + c y about the centre.
  return cv::Matx23d(c, s, p.x - c * cx - s * cy, -s, c, p.y + s * cx - c * cy);
}

cv::Point2d Map(const cv::Matx23d& a, const cv::Point2d& q) {
  return {a(0, 0) * q.x + a(0, 1) * q.y + a(0, 2), a(1, 0) * q.x + a(1, 1) * q.y + a(1, 2)};
}

struct Cell {
  std::array<cv::Mat, 4> objects;
  cv::Mat base;
  std::array<cv::Point2d, 4> holes;  // in base texture coordinates
};

Cell MakeCell(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  Cell cell;
  for (cv::Mat& o : cell.objects) o = Texture({55, 55}, rng);
  cell.base = Texture({340, 120}, rng);
  for (int i = 0; i < 4; ++i) {
    cell.holes[i] = {42.5 + 85.0 * i, 59.5};
    cv::circle(cell.base, cv::Point(static_cast<int>(cell.holes[i].x), static_cast<int>(cell.holes[i].y)), 16,
               cv::Scalar(25, 25, 25), cv::FILLED, cv::LINE_AA);
  }
  return cell;
}

constexpr std::uint64_t kTableSeed = 303;

struct Arrangement {
  std::array<Pose, 4> objects;
  Pose base;
};

// The table with the parts at `a`, with an illumination field and sensor noise of its own seed.
cv::Mat Render(const Cell& cell, const Arrangement& a, std::uint64_t noise_seed, bool textured_table = false) {
  cv::Mat frame(kFrame, CV_8UC3, cv::Scalar(150, 160, 172));
  cv::RNG rng(noise_seed);
  cv::Mat field(5, 8, CV_32F);
  rng.fill(field, cv::RNG::UNIFORM, -10, 10);
  cv::resize(field, field, kFrame, 0, 0, cv::INTER_CUBIC);
  cv::Mat field3;
  cv::merge(std::vector<cv::Mat>{field, field, field}, field3);
  cv::Mat f;
  frame.convertTo(f, CV_32FC3);
  f += field3;
  f.convertTo(frame, CV_8UC3);
  if (textured_table) {
    std::mt19937_64 t(kTableSeed);  // the same table in every image: static clutter
    Texture(kFrame, t).copyTo(frame);
  }
  const auto place = [&](const cv::Mat& texture, const Pose& p) {
    cv::warpAffine(texture, frame, Placement(texture.size(), p), kFrame, cv::INTER_LINEAR, cv::BORDER_TRANSPARENT);
  };
  place(cell.base, a.base);
  for (int i = 0; i < 4; ++i) place(cell.objects[i], a.objects[i]);
  cv::Mat noise(kFrame, CV_16SC3);
  rng.fill(noise, cv::RNG::NORMAL, 0, 3);
  cv::Mat s;
  frame.convertTo(s, CV_16SC3);
  s += noise;
  s.convertTo(frame, CV_8UC3);
  return frame;
}

struct Task {
  std::vector<Observation> observations;  // 4 pre-pick, then 4 peg-in-hole
  std::vector<cv::Point2d> truth;         // each observation's centre in the scene
  cv::Mat scene;
};

// The part's footprint at pose p, grown by 3 px: the feature mask of its observation (as the goal learning
// masks the object that changed, so a static table behind it does not vote).
cv::Mat Footprint(cv::Size texture, const Pose& p) {
  cv::Mat mask(kFrame, CV_8U, cv::Scalar(0));
  cv::warpAffine(cv::Mat(texture, CV_8U, cv::Scalar(255)), mask, Placement(texture, p), kFrame, cv::INTER_NEAREST,
                 cv::BORDER_TRANSPARENT);
  cv::dilate(mask, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, {7, 7}));
  return mask;
}

Observation Cut(const cv::Mat& image, const cv::Mat& mask, const cv::Point2d& centre, int side) {
  const cv::Point tl(static_cast<int>(std::lround(centre.x)) - side / 2, static_cast<int>(std::lround(centre.y)) - side / 2);
  const cv::Rect r(tl, cv::Size(side, side));
  Observation o;
  o.image = image(r).clone();
  o.mask = mask(r).clone();
  o.centre = centre - cv::Point2d(tl);
  return o;
}

Task MakeTask(bool textured_table = false) {
  const Cell cell = MakeCell(11);
  Arrangement demo;
  Arrangement scene;
  for (int i = 0; i < 4; ++i) {
    demo.objects[i] = {700.0 + 170.0 * i + 0.3, 300.4, 0.1 * i};
    scene.objects[i] = {640.0 + 190.0 * i + 0.7, 260.0 + 40.0 * (i % 2) + 0.2, -0.3 + 0.25 * i};
  }
  demo.base = {960.2, 700.6, 0.0};
  scene.base = {935.5, 730.3, 0.2};
  const cv::Mat demo_image = Render(cell, demo, 101, textured_table);
  Task task;
  task.scene = Render(cell, scene, 202, textured_table);
  for (int i = 0; i < 4; ++i) {
    const cv::Mat mask = Footprint(cell.objects[i].size(), demo.objects[i]);
    task.observations.push_back(Cut(demo_image, mask, {demo.objects[i].x, demo.objects[i].y}, 120));
    task.truth.emplace_back(scene.objects[i].x, scene.objects[i].y);
  }
  const cv::Mat base_mask = Footprint(cell.base.size(), demo.base);
  for (int i = 0; i < 4; ++i) {
    const cv::Point2d hole_demo = Map(Placement(cell.base.size(), demo.base), cell.holes[i]);
    task.observations.push_back(Cut(demo_image, base_mask, hole_demo, 300));
    task.truth.push_back(Map(Placement(cell.base.size(), scene.base), cell.holes[i]));
  }
  return task;
}

const Task& SharedTask() {
  static const Task task = MakeTask();
  return task;
}

const Task& TexturedTask() {
  static const Task task = MakeTask(true);
  return task;
}

std::vector<ObservationFeatures> Features(const Task& task, const FeatureParams& params) {
  std::vector<ObservationFeatures> out;
  for (const Observation& o : task.observations) out.push_back(DetectObservationFeatures(o, params));
  return out;
}

// Records how many of the 8 observations were found and the largest centre error among them.
void Accuracy(benchmark::State& state, const Task& task, const std::vector<ObservationMatch>& matches) {
  double worst = 0.0;
  int found = 0;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    if (!matches[i].found) continue;
    ++found;
    worst = std::max(worst, cv::norm(matches[i].centre - task.truth[i]));
  }
  state.counters["found"] = found;
  state.counters["err_max_px"] = worst;
}

// Arguments: scene_scale x 100, threads, tiles per thread, whole frame (1) or workspace roi (0).
FeatureParams Params(const benchmark::State& state) {
  FeatureParams p;
  p.scene_scale = state.range(0) / 100.0;
  p.threads = static_cast<int>(state.range(1));
  p.tiles_per_thread = static_cast<int>(state.range(2));
  return p;
}

cv::Rect Roi(const benchmark::State& state) { return state.range(3) != 0 ? cv::Rect() : kWorkspace; }

void SceneArgs(benchmark::internal::Benchmark* b) {
  b->ArgNames({"scale%", "threads", "tiles/thr", "whole"});
  for (int whole : {0, 1}) {
    for (int scale : {100, 50}) {
      b->Args({scale, 1, 1, whole});
      for (int tiles : {1, 2, 4}) b->Args({scale, 2, tiles, whole});
    }
  }
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}

// Scene features alone (detection + KD-tree), per option.
void BM_SceneFeatures(benchmark::State& state) {
  const Task& task = SharedTask();
  const FeatureParams params = Params(state);
  std::size_t keypoints = 0;
  for (auto _ : state) {
    SceneFeatures s = DetectSceneFeatures(task.scene, Roi(state), params);
    keypoints = s.keypoints().size();
    benchmark::DoNotOptimize(s);
  }
  state.counters["keypoints"] = static_cast<double>(keypoints);
}
BENCHMARK(BM_SceneFeatures)->Apply(SceneArgs);

// The bar: the whole 4-operation task (scene features + 8 matches; observation features cached, as a learned
// task caches them), per option, with the accuracy each option costs.
void BM_GeneraliseTask(benchmark::State& state) {
  const Task& task = SharedTask();
  const FeatureParams params = Params(state);
  const std::vector<ObservationFeatures> observations = Features(task, params);
  std::vector<ObservationMatch> matches;
  for (auto _ : state) {
    const SceneFeatures scene = DetectSceneFeatures(task.scene, Roi(state), params);
    matches.clear();
    for (const ObservationFeatures& o : observations) matches.push_back(MatchObservation(o, scene));
    benchmark::DoNotOptimize(matches);
  }
  Accuracy(state, task, matches);
}
BENCHMARK(BM_GeneraliseTask)->Apply(SceneArgs);

// The bar with the default FeatureParams and MatchParams (native resolution, 2 tile workers, 1 Mpx budget), for
// the workspace roi and the whole frame.
void BM_GeneraliseTaskDefaults(benchmark::State& state) {
  const Task& task = SharedTask();
  const std::vector<ObservationFeatures> observations = Features(task, FeatureParams());
  std::vector<ObservationMatch> matches;
  for (auto _ : state) {
    const SceneFeatures scene = DetectSceneFeatures(task.scene, state.range(0) != 0 ? cv::Rect() : kWorkspace);
    matches.clear();
    for (const ObservationFeatures& o : observations) matches.push_back(MatchObservation(o, scene));
    benchmark::DoNotOptimize(matches);
  }
  Accuracy(state, task, matches);
}
BENCHMARK(BM_GeneraliseTaskDefaults)->ArgName("whole")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same with the default FeatureParams, observation features detected inside the loop too (a task whose
// features were not cached).
void BM_GeneraliseTaskUncached(benchmark::State& state) {
  const Task& task = SharedTask();
  const FeatureParams params;
  std::vector<ObservationMatch> matches;
  for (auto _ : state) {
    const SceneFeatures scene = DetectSceneFeatures(task.scene, state.range(0) != 0 ? cv::Rect() : kWorkspace, params);
    matches.clear();
    for (const Observation& o : task.observations) {
      matches.push_back(MatchObservation(DetectObservationFeatures(o, params), scene));
    }
    benchmark::DoNotOptimize(matches);
  }
  Accuracy(state, task, matches);
}
BENCHMARK(BM_GeneraliseTaskUncached)->ArgName("whole")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// Worst case: a table textured everywhere (every pixel a feature source), whole frame, default params.
void BM_GeneraliseTaskTexturedTable(benchmark::State& state) {
  const Task& task = TexturedTask();
  const FeatureParams params = Params(state);
  const std::vector<ObservationFeatures> observations = Features(task, params);
  std::vector<ObservationMatch> matches;
  std::size_t keypoints = 0;
  for (auto _ : state) {
    const SceneFeatures scene = DetectSceneFeatures(task.scene, Roi(state), params);
    keypoints = scene.keypoints().size();
    matches.clear();
    for (const ObservationFeatures& o : observations) matches.push_back(MatchObservation(o, scene));
    benchmark::DoNotOptimize(matches);
  }
  Accuracy(state, task, matches);
  state.counters["keypoints"] = static_cast<double>(keypoints);
}
BENCHMARK(BM_GeneraliseTaskTexturedTable)
    ->ArgNames({"scale%", "threads", "tiles/thr", "whole"})
    ->Args({100, 2, 1, 0})
    ->Args({50, 2, 1, 0})
    ->Args({100, 2, 1, 1})
    ->Args({50, 2, 1, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Observation features of the 8 observations (paid once when a task is learned).
void BM_ObservationFeatures(benchmark::State& state) {
  const Task& task = SharedTask();
  const FeatureParams params;
  for (auto _ : state) benchmark::DoNotOptimize(Features(task, params));
}
BENCHMARK(BM_ObservationFeatures)->Unit(benchmark::kMillisecond);

// The 8 matches alone against precomputed scene features (FLANN search, MSAC, refinement, checks).
void BM_MatchObservations(benchmark::State& state) {
  const Task& task = SharedTask();
  const FeatureParams params;
  const std::vector<ObservationFeatures> observations = Features(task, params);
  const SceneFeatures scene = DetectSceneFeatures(task.scene, kWorkspace, params);
  std::vector<ObservationMatch> matches;
  for (auto _ : state) {
    matches.clear();
    for (const ObservationFeatures& o : observations) matches.push_back(MatchObservation(o, scene));
    benchmark::DoNotOptimize(matches);
  }
  Accuracy(state, task, matches);
}
BENCHMARK(BM_MatchObservations)->Unit(benchmark::kMillisecond);

}  // namespace

// SIFT allocates and frees ~100 MB of pyramid per scene. With glibc's default (dynamic) thresholds part of it is
// handed back to the kernel after every call and faulted in again, at ~10 us per 4 KiB page on this VM, which
// makes a detection cost 80-470 ms depending on what the process allocated before. The service should run with
// the settings below (mallopt in main, or GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:
// glibc.malloc.trim_threshold=536870912 in its unit); SKILL_DEFAULT_MALLOC=1 measures glibc's defaults instead.
int main(int argc, char** argv) {
  if (std::getenv("SKILL_DEFAULT_MALLOC") == nullptr) {
    skill::learning::TuneAllocatorForVision();
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
