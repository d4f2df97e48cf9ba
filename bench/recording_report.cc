// recording-report: long multi-operation recordings, as a markerless tracker delivers them, split into their
// operations and each operation segmented (issue 15, acceptance 3). Each simulated recording holds 4-8
// pick-and-place operations with the real data's troubles added: single-frame tracking jumps of 3-12 cm,
// repeated (frozen) samples, rests between operations, a 30 Hz tracker and the camera's frame (a camera in
// front of the table, tilted by a random angle, so that "up" is about -y of the data). The pipeline is given
// the camera's up axis, as a user passes --up. An operation counts as correct when the splitter finds it (one
// operation spans its pick and place) and Algorithm 1 puts all four phase switches within `--tolerance` of the
// 100 normalised steps of the truth, on the operation's own timeline.
// --histogram prints each boundary's signed error distribution, --errors FILE every operation's errors, and each
// fault can be set or turned off (--glitches, --frozen, --rests, --jitter, --camera, --noise, --quiver; --clean
// turns off all but the tracker noise and quiver) to see which costs what; --dump N prints recording N's pauses,
// rests and operations against its truth.
//   recording-report [--count 200] [--seed 1] [--rate 30] [--tolerance 2] [--min-fraction 0] [--histogram]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <Eigen/Geometry>

#include "core/angles.h"
#include "learning/operations.h"
#include "sim/demonstrator.h"

namespace {

using namespace skill;

struct CameraRecording {
  learning::Trajectory trajectory;  // camera frame
  Eigen::Vector3d up;               // the base's +z in the camera frame
  std::vector<sim::DemoTruth> truth;
};

// A recording of `operations` in the camera frame of a camera looking at the table from the front. Each fault
// can be set (0 turns it off) to see which one costs what.
double g_rate_hz = 30.0, g_frozen = 0.02, g_glitches = 0.01, g_rests = 0.7, g_jitter = 0.002;
double g_noise_m = 0.002, g_quiver_m = 0.001;
bool g_camera = true;

CameraRecording Simulate(int operations, std::uint64_t seed) {
  std::mt19937_64 rng(seed * 7919 + 17);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  sim::DemonstratorParams params;
  params.rate_hz = g_rate_hz;
  params.timestamp_jitter_s = g_jitter;
  params.glitch_probability = g_glitches;
  params.glitch_magnitude_m = {0.03, 0.12};
  params.between_rest_probability = g_rests;
  params.tracker_noise_std_m = g_noise_m;
  params.quiver_std_m = g_quiver_m;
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
  const double tilt = (20.0 + 40.0 * unit(rng)) * core::kPi / 180.0;
  const double yaw = (unit(rng) - 0.5) * 0.6;
  Eigen::Matrix3d camera_R_base;
  camera_R_base << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // base z up -> camera -y; base y -> camera z (forward)
  camera_R_base = Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()).toRotationMatrix() * camera_R_base *
                  Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  if (!g_camera) camera_R_base.setIdentity();
  Eigen::Isometry3d camera_T_base = Eigen::Isometry3d::Identity();
  camera_T_base.linear() = camera_R_base;
  if (g_camera) camera_T_base.translation() = Eigen::Vector3d(-0.1, 0.2, 0.9);
  CameraRecording out;
  out.trajectory = learning::Transformed(tr, learning::RigidTransform{camera_T_base});
  out.up = camera_R_base * Eigen::Vector3d::UnitZ();
  out.truth = rec.operations;
  return out;
}

// Signed errors of one boundary, in steps of 100 (ours minus the truth), and their distribution.
struct ErrorStats {
  std::vector<double> errors;
  void Print(const char* name, double tolerance) const {
    if (errors.empty()) return;
    std::vector<double> e = errors;
    std::sort(e.begin(), e.end());
    const auto q = [&](double f) { return e[static_cast<std::size_t>(f * static_cast<double>(e.size() - 1))]; };
    double mean = 0.0;
    int within = 0;
    for (double x : e) {
      mean += x / static_cast<double>(e.size());
      within += std::abs(x) <= tolerance ? 1 : 0;
    }
    // Histogram: < -4, [-4, -2), [-2, -1), [-1, 0), [0, 1), [1, 2), [2, 4), >= 4 (the tolerance band is [-2, 2]).
    const double edges[] = {-4, -2, -1, 0, 1, 2, 4};
    int bins[8] = {};
    for (double x : e) bins[std::upper_bound(std::begin(edges), std::end(edges), x) - std::begin(edges)]++;
    std::printf("  %-22s mean %+6.2f  p5 %+6.2f  median %+6.2f  p95 %+6.2f  within %5.1f%% |", name, mean, q(0.05),
                q(0.5), q(0.95), 100.0 * within / static_cast<double>(e.size()));
    for (int b : bins) std::printf(" %5d", b);
    std::printf("\n");
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"recording-report: multi-operation recordings split and segmented, against the simulator's truth"};
  int count = 200;
  std::uint64_t seed = 1;
  double tolerance = 2.0, min_fraction = 0.0, contact_band_m = 0.0;
  bool verbose = false, histogram = false, clean = false, estimate_up = false;
  std::string errors_csv;
  app.add_option("--count", count, "recordings")->capture_default_str();
  app.add_option("--seed", seed, "seed")->capture_default_str();
  app.add_option("--tolerance", tolerance, "steps of 100 a boundary may miss the truth by")->capture_default_str();
  app.add_option("--min-fraction", min_fraction, "exit 1 if fewer operations than this fraction are correct")
      ->capture_default_str();
  app.add_flag("--verbose", verbose, "print every recording");
  app.add_option("--contact-band", contact_band_m, "the splitter's contact band, m (0: its default)");
  app.add_option("--rate", g_rate_hz, "tracker rate, Hz")->capture_default_str();
  app.add_option("--frozen", g_frozen, "chance per sample of a frozen (repeated) stretch")->capture_default_str();
  app.add_option("--glitches", g_glitches, "chance per sample of a single-frame tracking jump of 3-12 cm")
      ->capture_default_str();
  app.add_option("--rests", g_rests, "chance of a rest before each operation but the first")->capture_default_str();
  app.add_option("--jitter", g_jitter, "timestamp jitter, s")->capture_default_str();
  app.add_option("--camera", g_camera, "the recording in a tilted camera's frame (else the robot base's)")
      ->capture_default_str();
  app.add_option("--noise", g_noise_m, "tracker noise per axis, m (the simulator's default)")->capture_default_str();
  app.add_option("--quiver", g_quiver_m, "hand quiver at rest, RMS per axis, m")->capture_default_str();
  app.add_flag("--clean", clean, "no glitches, frozen samples, rests between operations or jitter; base frame");
  app.add_flag("--estimate-up", estimate_up, "do not give the pipeline the camera's up axis: it estimates it");
  app.add_flag("--histogram", histogram, "print each boundary's error distribution (steps of 100, ours - truth)");
  app.add_option("--errors", errors_csv, "write every operation's boundary errors to this CSV file");
  int dump = -1;
  app.add_option("--dump", dump, "print recording N's pauses, rests and operations against its truth (seconds)");
  CLI11_PARSE(app, argc, argv);
  if (clean) {
    g_frozen = g_glitches = g_rests = g_jitter = 0.0;
    g_camera = false;
  }
  std::FILE* csv = errors_csv.empty() ? nullptr : std::fopen(errors_csv.c_str(), "w");
  if (!errors_csv.empty() && csv == nullptr) {
    std::fprintf(stderr, "recording-report: error: cannot write %s\n", errors_csv.c_str());
    return 2;
  }
  if (csv != nullptr) std::fprintf(csv, "recording,operation,found,segmented,local,span_s,e0,e1,e2,e3,approach_s,transport_s,withdraw_s\n");

  int correct_fractional = 0, up_estimated = 0;
  double worst_up_deg = 0.0;
  int operations = 0, found = 0, segmented = 0, correct = 0, recordings_exact = 0, up_warnings = 0;
  double worst = 0.0;
  ErrorStats stats[4];
  for (int r = 0; r < count; ++r) {
    const int ops = 4 + r % 5;  // 4..8
    const CameraRecording rec = Simulate(ops, seed + static_cast<std::uint64_t>(r));
    learning::OperationSplitParams params;
    params.segmentation.rate_hz = g_rate_hz;
    params.up = rec.up;
    if (contact_band_m > 0.0) params.contact_band_m = contact_band_m;
    if (estimate_up) {
      const learning::ResolvedUp up = learning::ResolveUp(rec.trajectory, Eigen::Vector3d::Zero(), params);
      params.up = up.up;
      if (up.estimated) {
        ++up_estimated;
        worst_up_deg = std::max(worst_up_deg, std::acos(std::clamp(up.up.normalized().dot(rec.up), -1.0, 1.0)) * 57.29577951308232);
      }
    }
    const learning::RecordingOperations split = learning::FindOperations(rec.trajectory, params);
    if (!learning::CheckUp(rec.trajectory, rec.up, params).empty()) ++up_warnings;
    if (r == dump) {
      const auto& t = rec.trajectory.t;
      const auto height = [&](Eigen::Index i) { return rec.trajectory.x.row(i).dot(rec.up); };
      for (const auto& [a, b] : split.details.pauses) {
        std::printf("  pause %7.3f - %7.3f s, height %.3f m\n", t(a), t(b), height((a + b) / 2));
      }
      for (const auto& [a, b] : split.details.rests) {
        std::printf("  rest  %7.3f - %7.3f s, height %.3f m\n", t(a), t(b), height((a + b) / 2));
      }
      for (const learning::Operation& op : split.operations) {
        std::printf("  operation %7.3f - %7.3f s, %s", op.start_s, op.end_s,
                    op.segmentation.ok ? "segmented:" : op.segmentation.problem.c_str());
        for (const learning::PhaseSpan& p : op.segmentation.phases) {
          if (op.segmentation.ok) std::printf(" %7.3f - %7.3f", op.start_s + p.start_s, op.start_s + p.end_s);
        }
        std::printf("\n");
      }
      for (const sim::DemoTruth& truth : rec.truth) {
        std::printf("  truth: motion %7.3f, pick %7.3f - %7.3f, place %7.3f - %7.3f, end %7.3f s\n",
                    truth.motion_start_s, truth.boundaries_s[0], truth.boundaries_s[1], truth.boundaries_s[2],
                    truth.boundaries_s[3], truth.motion_end_s);
      }
    }
    if (static_cast<int>(split.operations.size()) == ops) ++recordings_exact;
    int rec_correct = 0;
    const double t0 = rec.trajectory.t(0);
    for (std::size_t k = 0; k < rec.truth.size(); ++k) {
      const sim::DemoTruth& truth = rec.truth[k];
      ++operations;
      // The operation found that spans this one's pick and place (leaving the pick, reaching the place).
      const learning::Operation* match = nullptr;
      for (const learning::Operation& op : split.operations) {
        if (op.start_s <= truth.boundaries_s[1] - t0 && op.end_s >= truth.boundaries_s[2] - t0) match = &op;
      }
      if (match == nullptr) {
        if (csv != nullptr) std::fprintf(csv, "%d,%zu,0,0,0,,,,,\n", r, k);
        continue;
      }
      ++found;
      if (!match->segmentation.ok) {
        if (csv != nullptr) std::fprintf(csv, "%d,%zu,1,0,0,%.4f,,,,\n", r, k, match->end_s - match->start_s);
        continue;
      }
      ++segmented;
      const auto& ph = match->segmentation.phases;
      const double ours[4] = {ph[0].end_s, ph[1].start_s, ph[1].end_s, ph[2].start_s};
      const double span = match->end_s - match->start_s;
      bool ok = true;
      double e[4];
      for (int b = 0; b < 4; ++b) {
        e[b] = (ours[b] + match->start_s - (truth.boundaries_s[b] - t0)) / span * 99.0;
        stats[b].errors.push_back(e[b]);
        worst = std::max(worst, std::abs(e[b]));
        ok = ok && std::abs(e[b]) <= tolerance;
      }
      if (csv != nullptr) {
        std::fprintf(csv, "%d,%zu,1,1,%d,%.4f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f\n", r, k,
                     match->segmentation.locally_normalised ? 1 : 0, span, e[0], e[1], e[2], e[3],
                     truth.boundaries_s[0] - truth.motion_start_s, truth.boundaries_s[2] - truth.boundaries_s[1],
                     truth.motion_end_s - truth.boundaries_s[3]);
      }
      if (ok) {
        ++correct;
        ++rec_correct;
      }
      // The same with the refined boundaries before they are rounded to the 100-step grid (diagnostic).
      bool ok_fractional = true;
      const double step_s = span / static_cast<double>(match->segmentation.speed.size() - 1);
      for (int b = 0; b < 4; ++b) {
        const double at = match->segmentation.refined[b] * step_s;
        ok_fractional = ok_fractional && std::abs(at + match->start_s - (truth.boundaries_s[b] - t0)) / span * 99.0 <= tolerance;
      }
      correct_fractional += ok_fractional ? 1 : 0;
    }
    if (verbose) {
      std::printf("recording %3d: %d operations, %zu found, %d correct\n", r, ops, split.operations.size(), rec_correct);
    }
  }
  if (csv != nullptr) std::fclose(csv);
  const double fraction = operations > 0 ? static_cast<double>(correct) / operations : 0.0;
  std::printf("%d simulated recordings of 4-8 operations (%g Hz, %s frame, glitches %g, frozen %g, rests %g, "
              "jitter %g s):\n",
              count, g_rate_hz, g_camera ? "camera" : "base", g_glitches, g_frozen, g_rests, g_jitter);
  std::printf("  recordings with exactly their operation count: %d of %d\n", recordings_exact, count);
  std::printf("  operations: %d; found by the splitter %d; segmented %d; all four boundaries within %.0f of 100 "
              "steps: %d (%.2f%%)\n",
              operations, found, segmented, tolerance, correct, 100.0 * fraction);
  std::printf("  largest boundary error of a segmented operation: %.2f steps; up-axis warnings (false alarms): %d\n",
              worst, up_warnings);
  if (estimate_up) {
    std::printf("  up axis not given: estimated for %d of %d recordings, at most %.1f deg off the camera's\n",
                up_estimated, count, worst_up_deg);
  }
  if (histogram) {
    std::printf("  (before rounding to the 100-step grid: %d, %.2f%%)\n", correct_fractional,
                100.0 * correct_fractional / std::max(operations, 1));
    std::printf("  boundary errors, steps of 100 (ours - truth); bins <-4 -4..-2 -2..-1 -1..0 0..1 1..2 2..4 >=4:\n");
    const char* names[4] = {"approach-pick end", "arrive-place start", "arrive-place end", "withdraw start"};
    for (int b = 0; b < 4; ++b) stats[b].Print(names[b], tolerance);
  }
  return fraction >= min_fraction ? 0 : 1;
}
