// recording-report: long multi-operation recordings, as a markerless tracker delivers them, split into their
// operations and each operation segmented (issue 15, acceptance 3). Each simulated recording holds 4-8
// pick-and-place operations with the real data's troubles added: single-frame tracking jumps of 3-12 cm,
// repeated (frozen) samples, rests between operations, a 30 Hz tracker and the camera's frame (a camera in
// front of the table, tilted by a random angle, so that "up" is about -y of the data). The pipeline is given
// the camera's up axis, as a user passes --up. An operation counts as correct when the splitter finds it (one
// operation spans its pick and place) and Algorithm 1 puts all four phase switches within `--tolerance` of the
// 100 normalised steps of the truth, on the operation's own timeline.
//   recording-report [--count 200] [--seed 1] [--tolerance 2] [--min-fraction 0] [--verbose]
#include <cmath>
#include <cstdio>
#include <random>

#include <CLI/CLI.hpp>
#include <Eigen/Geometry>

#include "learning/operations.h"
#include "sim/demonstrator.h"

namespace {

using namespace skill;

struct CameraRecording {
  learning::Trajectory trajectory;  // camera frame
  Eigen::Vector3d up;               // the base's +z in the camera frame
  std::vector<sim::DemoTruth> truth;
};

// A recording of `operations` in the camera frame of a camera looking at the table from the front.
double g_rate_hz = 30.0, g_frozen = 0.02;

CameraRecording Simulate(int operations, std::uint64_t seed) {
  std::mt19937_64 rng(seed * 7919 + 17);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  sim::DemonstratorParams params;
  params.rate_hz = g_rate_hz;
  params.timestamp_jitter_s = 0.002;
  params.glitch_probability = 0.01;
  params.glitch_magnitude_m = {0.03, 0.12};
  params.between_rest_probability = 0.7;
  sim::SimulatedRecording rec = sim::SimulateRecording(operations, seed, params);
  // Frozen samples: the tracker repeats its previous output for 1-3 frames, at about 2% of the samples.
  learning::Trajectory& tr = rec.trajectory;
  for (Eigen::Index i = 1; i < tr.size(); ++i) {
    if (unit(rng) < g_frozen) {
      const int repeat = 1 + static_cast<int>(3.0 * unit(rng));
      for (int k = 0; k < repeat && i < tr.size(); ++k, ++i) tr.x.row(i) = tr.x.row(i - 1);
    }
  }
  // camera_T_base: the camera's y axis points down (image rows), z into the scene, tilted 20-60 deg down.
  const double tilt = (20.0 + 40.0 * unit(rng)) * 3.14159265358979323846 / 180.0;
  const double yaw = (unit(rng) - 0.5) * 0.6;
  Eigen::Matrix3d camera_R_base;
  camera_R_base << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // base z up -> camera -y; base y -> camera z (forward)
  camera_R_base = Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()).toRotationMatrix() * camera_R_base *
                  Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Eigen::Isometry3d camera_T_base = Eigen::Isometry3d::Identity();
  camera_T_base.linear() = camera_R_base;
  camera_T_base.translation() = Eigen::Vector3d(-0.1, 0.2, 0.9);
  CameraRecording out;
  out.trajectory = learning::Transformed(tr, learning::RigidTransform{camera_T_base});
  out.up = camera_R_base * Eigen::Vector3d::UnitZ();
  out.truth = rec.operations;
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"recording-report: multi-operation recordings split and segmented, against the simulator's truth"};
  int count = 200;
  std::uint64_t seed = 1;
  double tolerance = 2.0, min_fraction = 0.0;
  bool verbose = false;
  app.add_option("--count", count, "recordings")->capture_default_str();
  app.add_option("--seed", seed, "seed")->capture_default_str();
  app.add_option("--tolerance", tolerance, "steps of 100 a boundary may miss the truth by")->capture_default_str();
  app.add_option("--min-fraction", min_fraction, "exit 1 if fewer operations than this fraction are correct")
      ->capture_default_str();
  app.add_flag("--verbose", verbose, "print every recording");
  app.add_option("--rate", g_rate_hz, "tracker rate, Hz")->capture_default_str();
  app.add_option("--frozen", g_frozen, "chance per sample of a frozen (repeated) stretch")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  int operations = 0, found = 0, segmented = 0, correct = 0, recordings_exact = 0, up_warnings = 0;
  double worst = 0.0;
  for (int r = 0; r < count; ++r) {
    const int ops = 4 + r % 5;  // 4..8
    const CameraRecording rec = Simulate(ops, seed + static_cast<std::uint64_t>(r));
    learning::OperationSplitParams params;
    params.segmentation.rate_hz = g_rate_hz;
    params.up = rec.up;
    const learning::RecordingOperations split = learning::FindOperations(rec.trajectory, params);
    if (!learning::CheckUp(rec.trajectory, rec.up, params).empty()) ++up_warnings;
    if (static_cast<int>(split.operations.size()) == ops) ++recordings_exact;
    int rec_correct = 0;
    const double t0 = rec.trajectory.t(0);
    for (const sim::DemoTruth& truth : rec.truth) {
      ++operations;
      // The operation found that spans this one's pick and place (leaving the pick, reaching the place).
      const learning::Operation* match = nullptr;
      for (const learning::Operation& op : split.operations) {
        if (op.start_s <= truth.boundaries_s[1] - t0 && op.end_s >= truth.boundaries_s[2] - t0) match = &op;
      }
      if (match == nullptr) continue;
      ++found;
      if (!match->segmentation.ok) continue;
      ++segmented;
      const auto& ph = match->segmentation.phases;
      const double ours[4] = {ph[0].end_s, ph[1].start_s, ph[1].end_s, ph[2].start_s};
      const double span = match->end_s - match->start_s;
      bool ok = true;
      for (int b = 0; b < 4; ++b) {
        const double error = std::abs(ours[b] + match->start_s - (truth.boundaries_s[b] - t0)) / span * 99.0;
        worst = std::max(worst, error);
        ok = ok && error <= tolerance;
      }
      if (ok) {
        ++correct;
        ++rec_correct;
      }
    }
    if (verbose) {
      std::printf("recording %3d: %d operations, %zu found, %d correct\n", r, ops, split.operations.size(), rec_correct);
    }
  }
  const double fraction = operations > 0 ? static_cast<double>(correct) / operations : 0.0;
  std::printf("%d simulated recordings of 4-8 operations (30 Hz, camera frame, glitches, frozen samples, rests):\n",
              count);
  std::printf("  recordings with exactly their operation count: %d of %d\n", recordings_exact, count);
  std::printf("  operations: %d; found by the splitter %d; segmented %d; all four boundaries within %.0f of 100 "
              "steps: %d (%.2f%%)\n",
              operations, found, segmented, tolerance, correct, 100.0 * fraction);
  std::printf("  largest boundary error of a segmented operation: %.2f steps; up-axis warnings (false alarms): %d\n",
              worst, up_warnings);
  return fraction >= min_fraction ? 0 : 1;
}
