// Benchmarks of the learning core, the figures of the acceptance (median on one core):
//   segmentation of one 100-sample demonstration, preprocessing included  <= 20 us   (paper: 0.266 s)
//   learning a skill from 10 demonstrations                                <= 50 ms
//   one 100-step DMP rollout                                               <= 10 us
//   one whole 4-operation task trajectory                                  <= 1 ms
//   splitting and segmenting a 30 s, 30 Hz multi-operation recording       <= 1 ms   (issue 15)
// Run: build/release/bench/bench_learning --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include "learning/operations.h"
#include "robot/arm_check.h"
#include "learning/preprocess.h"
#include "learning/segment.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"

namespace {

using namespace skill;

// Simulated demonstrations resampled to exactly 100 samples at their own rate, as the paper's are.
std::vector<learning::Trajectory> Demos(int count) {
  std::vector<learning::Trajectory> out;
  for (const auto& d : sim::SimulateDemonstrations(count, 7)) out.push_back(d.trajectory);
  return out;
}

learning::Trajectory HundredSamples() {
  // A demonstration cut or padded to 100 samples would change its content; resample it instead.
  learning::Trajectory d = Demos(1).front();
  return learning::Resample(d, 100);
}

void BM_SegmentWithPreprocessing(benchmark::State& state) {
  const learning::Trajectory demo = HundredSamples();
  for (auto _ : state) {
    learning::Trajectory pre = learning::Preprocess(demo);
    learning::Segmentation s = learning::Segment(demo);
    benchmark::DoNotOptimize(pre);
    benchmark::DoNotOptimize(s);
  }
}
BENCHMARK(BM_SegmentWithPreprocessing)->Unit(benchmark::kMicrosecond);

void BM_Segment(benchmark::State& state) {
  const learning::Trajectory demo = HundredSamples();
  for (auto _ : state) benchmark::DoNotOptimize(learning::Segment(demo));
}
BENCHMARK(BM_Segment)->Unit(benchmark::kMicrosecond);

void BM_SegmentZcv(benchmark::State& state) {
  const learning::Trajectory demo = HundredSamples();
  for (auto _ : state) benchmark::DoNotOptimize(learning::SegmentZcv(demo));
}
BENCHMARK(BM_SegmentZcv)->Unit(benchmark::kMicrosecond);

void BM_LearnSkill10(benchmark::State& state) {
  const std::vector<learning::Trajectory> demos = Demos(10);
  for (auto _ : state) benchmark::DoNotOptimize(learning::LearnSkill(demos));
}
BENCHMARK(BM_LearnSkill10)->Unit(benchmark::kMillisecond);

const learning::SkillModel& Skill() {
  static const learning::SkillModel skill = learning::LearnSkill(Demos(10));
  return skill;
}

void BM_DmpRollout100(benchmark::State& state) {
  const learning::DmpModel& dmp = Skill().primitive(learning::Phase::kArrivePlace).dmp;
  const Eigen::Vector3d start(0.31, -0.12, 0.04), goal(0.27, 0.17, 0.05);
  learning::Positions out(100, 3);
  for (auto _ : state) {
    learning::RolloutInto(dmp, start, goal, 100, dmp.tau, &out);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_DmpRollout100)->Unit(benchmark::kMicrosecond);

// A task of four operations about the demonstrated cell.
learning::TaskPoints FourOperations() {
  learning::TaskPoints pts;
  pts.initial = Eigen::Vector3d(0.25, -0.22, 0.15);
  pts.final_point = Eigen::Vector3d(0.22, 0.22, 0.15);
  for (int i = 0; i < 4; ++i) {
    pts.operations.emplace_back(Eigen::Vector3d(0.30 + 0.01 * i, -0.14 + 0.02 * i, 0.03),
                                Eigen::Vector3d(0.28 - 0.01 * i, 0.15 + 0.01 * i, 0.05));
  }
  return pts;
}

void BM_TaskTrajectory4(benchmark::State& state) {
  const learning::TaskPoints pts = FourOperations();
  for (auto _ : state) benchmark::DoNotOptimize(learning::GenerateTask(Skill(), pts, 0.01));
}
BENCHMARK(BM_TaskTrajectory4)->Unit(benchmark::kMicrosecond);

// The same with the phases' rollouts prepared once (PrepareTaskRollouts), as the server plans: no per-call
// lookup of the shared rollouts (a hash and a field-by-field comparison of each phase's model).
void BM_TaskTrajectory4Prepared(benchmark::State& state) {
  const learning::TaskPoints pts = FourOperations();
  const learning::TaskRollouts rollouts = learning::PrepareTaskRollouts(Skill(), 0.01);
  for (auto _ : state) benchmark::DoNotOptimize(learning::GenerateTask(Skill(), pts, rollouts));
}
BENCHMARK(BM_TaskTrajectory4Prepared)->Unit(benchmark::kMicrosecond);

// Issue 14: the same plan at the server's dt (0.02 s) with the feasibility step: every operation checked on the
// Z-Arm 2140 in joint space (and shaped where it fails), as skill-server does before returning a plan.
//   a 4-operation plan with the feasibility step                                <= 5 ms
void BM_TaskTrajectory4ArmChecked(benchmark::State& state) {
  const learning::TaskPoints pts = FourOperations();
  const learning::TaskRollouts rollouts = learning::PrepareTaskRollouts(Skill(), 0.02);
  const learning::RobotProfile profile = learning::RobotProfileForModel("zarm-2140");
  std::vector<learning::OperationYaw> yaws(pts.operations.size(), learning::OperationYaw{0.1, 0.2});
  for (auto _ : state) {
    learning::TaskTrajectory task = learning::GenerateTask(Skill(), pts, rollouts);
    const Eigen::VectorXd yaw = learning::ToolYawProfile(task, yaws);
    benchmark::DoNotOptimize(learning::PlanTaskOnArm(&task, yaw, profile));
  }
}
BENCHMARK(BM_TaskTrajectory4ArmChecked)->Unit(benchmark::kMicrosecond);

}  // namespace

// A 30 Hz recording of 5 operations cut to its first 30 s (900 samples): split into operations, each operation
// segmented by Algorithm 1 (FindOperations, what segment, learn and the server do with a recording).
void BM_SplitAndSegment30s30Hz(benchmark::State& state) {
  sim::DemonstratorParams params;
  params.rate_hz = 30.0;
  const sim::SimulatedRecording rec = sim::SimulateRecording(5, 11, params);
  Eigen::Index n = 0;
  while (n < rec.trajectory.size() && rec.trajectory.t(n) <= 30.0) ++n;
  const learning::Trajectory recording{rec.trajectory.t.head(n), rec.trajectory.x.topRows(n)};
  learning::OperationSplitParams split;
  split.segmentation.rate_hz = 30.0;
  for (auto _ : state) {
    learning::RecordingOperations ops = learning::FindOperations(recording, split);
    benchmark::DoNotOptimize(ops);
  }
  state.counters["samples"] = static_cast<double>(n);
  state.counters["operations"] = static_cast<double>(learning::FindOperations(recording, split).operations.size());
}
BENCHMARK(BM_SplitAndSegment30s30Hz)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
