// Goal generalisation (paper 2.5, Algorithm 2) on the simulated top camera's 1920 x 1080 images: a 4-operation
// task learned from the rendered demonstration, generalised to experiment 6 (pegs and base moved). The bar is
// <= 300 ms median on this project's 2-core machine, scene features included.
#include <cstdlib>
#include <ctime>
#include <memory>

#include <benchmark/benchmark.h>

#include "core/allocator_tuning.h"
#include "vision/camera.h"
#include "vision/goal_generalisation.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/photo_scenes.h"
#include "sim/top_camera.h"

namespace {

using namespace skill;

struct Fixture {
  learning::CameraCalibration calibration;
  std::unique_ptr<sim::TopCamera> camera;
  std::unique_ptr<learning::GoalGeneraliser> generaliser;
  std::vector<cv::Mat> keyframes;
  cv::Mat image;

  Fixture() {
    calibration = sim::SimulatedCameraCalibration();
    camera = std::make_unique<sim::TopCamera>(calibration);
    const sim::Demonstration demonstration(*camera, sim::DemonstrationScene(1));
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
    generaliser = std::make_unique<learning::GoalGeneraliser>(learning::LearnGoals(keyframes, {}, calibration));
    image = camera->Render(sim::ExperimentScene(6, 1));
  }
};

Fixture& Shared() {
  static Fixture f;
  return f;
}

// The photographic style: the task learned from its demonstration (the automatic change threshold), the
// image of experiment 6 with every fault (its own camera height, flicker, blur, JPEG, a distractor).
struct PhotoFixture {
  learning::CameraCalibration nominal, calibration;
  std::unique_ptr<learning::GoalGeneraliser> generaliser;
  cv::Mat image;

  PhotoFixture() {
    nominal = sim::SimulatedCameraCalibration();
    const sim::CameraLook look{sim::SceneStyle::kPhoto, 1u << 3};
    const sim::TopCamera camera(nominal, look);
    const sim::PhotoShot demo = sim::PhotoDemonstrationShot(1, nominal);
    sim::DemonstrationOptions o;
    o.faults = demo.faults;
    o.keyframe_gain_spread = 0.0;
    const sim::Demonstration demonstration(camera, demo.scene, sim::DefaultTask(), o);
    std::vector<cv::Mat> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
    generaliser = std::make_unique<learning::GoalGeneraliser>(learning::LearnGoals(keyframes, {}, nominal));
    const sim::PhotoShot shot = sim::PhotoShotOf(sim::ExperimentScene(6, 1), 1000003ULL + 900006ULL, nominal);
    calibration = shot.calibration;
    image = sim::TopCamera(shot.calibration, look).Render(shot.scene, shot.faults);
  }
};

PhotoFixture& SharedPhoto() {
  static PhotoFixture f;
  return f;
}

// CPU seconds of the whole process (every thread: the scene SIFT runs on two). Benchmark's "CPU" column is the
// main thread's only; on a loaded machine the wall time measures the scheduler, so this is the figure that
// says what a quiet 2-core machine would take (wall >= process CPU / 2).
double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// Runs the generalisation timed loop, with the process CPU per iteration as a counter (ms).
void TimeGeneralise(benchmark::State& state, const learning::GoalGeneraliser& g, const cv::Mat& image,
                    const learning::CameraCalibration& calibration) {
  int found = 0;
  const double cpu0 = ProcessCpuSeconds();
  for (auto _ : state) {
    const auto goals = g.Generalise(image, calibration);
    found = 0;
    for (const auto& goal : goals) found += goal.pick.found + goal.place.found;
    benchmark::DoNotOptimize(goals);
  }
  const double cpu = ProcessCpuSeconds() - cpu0;
  state.counters["goals_found"] = found;
  state.counters["process_cpu_ms"] = state.iterations() ? 1000.0 * cpu / static_cast<double>(state.iterations()) : 0.0;
}

void BM_GeneraliseFourOperations1080pPhoto(benchmark::State& state) {
  PhotoFixture& f = SharedPhoto();
  TimeGeneralise(state, *f.generaliser, f.image, f.calibration);
}
BENCHMARK(BM_GeneraliseFourOperations1080pPhoto)->Unit(benchmark::kMillisecond)->UseRealTime();

// The whole generalisation of a 4-operation task: scene SIFT in the workspace region (2 threads), 8 matches, MSAC,
// refinement, back-projection.
void BM_GeneraliseFourOperations1080p(benchmark::State& state) {
  Fixture& f = Shared();
  TimeGeneralise(state, *f.generaliser, f.image, f.calibration);
}
BENCHMARK(BM_GeneraliseFourOperations1080p)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same with the whole image searched (no workspace region): what the region saves.
void BM_GeneraliseFourOperations1080pWholeImage(benchmark::State& state) {
  Fixture& f = Shared();
  learning::GeneralisationParams params;
  params.workspace_radius_m = 0.0;
  const learning::GoalGeneraliser whole(f.generaliser->task(), params);
  for (auto _ : state) benchmark::DoNotOptimize(whole.Generalise(f.image, f.calibration));
}
BENCHMARK(BM_GeneraliseFourOperations1080pWholeImage)->Unit(benchmark::kMillisecond)->UseRealTime();

// Learning the goals from the 9 keyframes (change detection, patches, transport rotation).
void BM_LearnGoalsFromNineKeyframes(benchmark::State& state) {
  Fixture& f = Shared();
  for (auto _ : state) benchmark::DoNotOptimize(learning::LearnGoals(f.keyframes, {}, f.calibration));
}
BENCHMARK(BM_LearnGoalsFromNineKeyframes)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  if (std::getenv("SKILL_DEFAULT_MALLOC") == nullptr) skill::learning::TuneAllocatorForVision();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
