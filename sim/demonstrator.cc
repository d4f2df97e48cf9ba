#include "sim/demonstrator.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "core/angles.h"
#include "core/error.h"

namespace skill::sim {
namespace {

using learning::Positions;
using learning::Trajectory;

using skill::core::kPi;
constexpr int kQuiverComponents = 3;
// Of a sample period: keeps jittered sample times strictly increasing.
constexpr double kMaxJitterFraction = 0.25;
// Exponent of the lift bump at its ends: tau^3 gives zero velocity and acceleration there, like the reach itself.
constexpr double kBumpEndExponent = 3.0;
// Attempts to draw a pick and a place point far enough apart before the region is declared too small.
constexpr int kMaxPointDraws = 1000;

// Uniform and normal draws with fixed algorithms: the std distributions are implementation-defined, and a seed
// should give the same demonstrations with every standard library.
class Draws {
 public:
  explicit Draws(std::mt19937_64& rng) : rng_(rng) {}

  double Uniform01() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform01(); }
  double Uniform(const UniformRange& range) { return Uniform(range.min, range.max); }
  bool Bernoulli(double p) { return Uniform01() < p; }

  // Box-Muller; the second value of each pair is kept for the next call.
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double radius = std::sqrt(-2.0 * std::log(1.0 - Uniform01()));  // 1 - u in (0, 1]
    const double angle = 2.0 * kPi * Uniform01();
    spare_ = radius * std::sin(angle);
    has_spare_ = true;
    return radius * std::cos(angle);
  }

  Eigen::Vector3d UnitVector() {
    for (;;) {
      const Eigen::Vector3d v(Normal(), Normal(), Normal());
      const double norm = v.norm();
      if (norm > 1e-9) return v / norm;
    }
  }

  Eigen::Vector3d Displacement(double xy_std, double z_std) {
    const double x = Normal(), y = Normal(), z = Normal();
    return Eigen::Vector3d(xy_std * x, xy_std * y, z_std * z);
  }

 private:
  std::mt19937_64& rng_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

double MinimumJerk(double tau) { return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)); }

// tau^p (1 - tau)^q peaks at p / (p + q); the smaller exponent is held at kBumpEndExponent.
struct Bump {
  double p = kBumpEndExponent;
  double q = kBumpEndExponent;
  double scale = 64.0;

  static Bump WithApex(double apex) {
    Bump bump;
    if (apex <= 0.5) {
      bump.q = kBumpEndExponent * (1.0 - apex) / apex;
    } else {
      bump.p = kBumpEndExponent * apex / (1.0 - apex);
    }
    bump.scale = 1.0 / (std::pow(apex, bump.p) * std::pow(1.0 - apex, bump.q));
    return bump;
  }

  double At(double tau) const { return scale * std::pow(tau, p) * std::pow(1.0 - tau, q); }
};

using QuiverMatrix = Eigen::Matrix<double, 3, kQuiverComponents>;  // row: axis, column: sinusoid

// A stretch of the clean motion: a minimum-jerk reach or a rest with quiver.
struct Piece {
  double begin_s = 0.0;
  double end_s = 0.0;
  Eigen::Vector3d from = Eigen::Vector3d::Zero();
  Eigen::Vector3d to = Eigen::Vector3d::Zero();
  bool rest = false;
  // Reach.
  double lift_m = 0.0;
  Bump bump;
  // Rest.
  double ramp_in_s = 0.0;
  double ramp_out_s = 0.0;
  QuiverMatrix quiver_amplitude = QuiverMatrix::Zero();
  QuiverMatrix quiver_angular_frequency = QuiverMatrix::Zero();
  QuiverMatrix quiver_phase = QuiverMatrix::Zero();
};

double RaisedCosine(double r) { return 0.5 * (1.0 - std::cos(kPi * std::clamp(r, 0.0, 1.0))); }

Eigen::Vector3d PositionAt(const Piece& piece, double t) {
  if (!piece.rest) {
    const double tau = std::clamp((t - piece.begin_s) / (piece.end_s - piece.begin_s), 0.0, 1.0);
    Eigen::Vector3d x = piece.from + (piece.to - piece.from) * MinimumJerk(tau);
    x.z() += piece.lift_m * piece.bump.At(tau);
    return x;
  }
  const double u = std::max(t - piece.begin_s, 0.0);
  double envelope = 1.0;
  if (piece.ramp_in_s > 0.0 && u < piece.ramp_in_s) envelope = RaisedCosine(u / piece.ramp_in_s);
  const double to_end = piece.end_s - t;
  if (piece.ramp_out_s > 0.0 && to_end < piece.ramp_out_s) {
    envelope = std::min(envelope, RaisedCosine(to_end / piece.ramp_out_s));
  }
  if (envelope <= 0.0) return piece.from;
  Eigen::Vector3d quiver;
  for (int axis = 0; axis < 3; ++axis) {
    double sum = 0.0;
    for (int k = 0; k < kQuiverComponents; ++k) {
      sum += piece.quiver_amplitude(axis, k) *
             std::sin(piece.quiver_angular_frequency(axis, k) * u + piece.quiver_phase(axis, k));
    }
    quiver(axis) = sum;
  }
  return piece.from + envelope * quiver;
}

// Lays the clean motion out piece after piece, drawing each piece's random shape as it goes.
class MotionBuilder {
 public:
  MotionBuilder(const DemonstratorParams& params, Draws& draws, const Eigen::Vector3d& start)
      : params_(params), draws_(draws), here_(start) {}

  double now() const { return now_; }
  const Eigen::Vector3d& here() const { return here_; }

  void Reach(const Eigen::Vector3d& to, const UniformRange& duration_s, const UniformRange& lift_m,
             const UniformRange& apex_fraction) {
    Piece piece;
    piece.begin_s = now_;
    piece.end_s = now_ + draws_.Uniform(duration_s);
    piece.from = here_;
    piece.to = to;
    piece.lift_m = draws_.Uniform(lift_m);
    piece.bump = Bump::WithApex(draws_.Uniform(apex_fraction));
    Append(std::move(piece));
  }

  // A rest fades its quiver in after arriving (ramp_in) and out before leaving (ramp_out); the recording's first
  // rest has nothing before it and its last nothing after, so they skip that fade.
  void Rest(double duration_s, bool ramp_in, bool ramp_out) {
    Piece piece;
    piece.rest = true;
    piece.begin_s = now_;
    piece.end_s = now_ + duration_s;
    piece.from = here_;
    piece.to = here_;
    const double ramp_limit = (ramp_in && ramp_out) ? 0.5 * duration_s : duration_s;
    const double ramp = std::min(params_.quiver_ramp_s, ramp_limit);
    piece.ramp_in_s = ramp_in ? ramp : 0.0;
    piece.ramp_out_s = ramp_out ? ramp : 0.0;
    // Equal amplitudes with independent phases: the RMS of the sum is quiver_std_m.
    const double amplitude = params_.quiver_std_m * std::sqrt(2.0 / kQuiverComponents);
    for (int axis = 0; axis < 3; ++axis) {
      for (int k = 0; k < kQuiverComponents; ++k) {
        piece.quiver_amplitude(axis, k) = amplitude;
        piece.quiver_angular_frequency(axis, k) = 2.0 * kPi * draws_.Uniform(params_.quiver_frequency_hz);
        piece.quiver_phase(axis, k) = draws_.Uniform(0.0, 2.0 * kPi);
      }
    }
    Append(std::move(piece));
  }

  // One pick-and-place operation from here; fills the truth except its span.
  DemoTruth Operation(const Eigen::Vector3d& pick, const Eigen::Vector3d& place, const Eigen::Vector3d& final_point) {
    DemoTruth truth;
    truth.initial = here_;
    truth.pick = pick;
    truth.place = place;
    truth.final_point = final_point;
    truth.motion_start_s = now_;
    Reach(pick, params_.approach_duration_s, params_.approach_lift_m, params_.approach_apex_fraction);
    truth.boundaries_s[DemoTruth::kApproachPickEnd] = now_;
    Rest(draws_.Uniform(params_.grasp_pause_s), true, true);
    truth.boundaries_s[DemoTruth::kArrivePlaceStart] = now_;
    Reach(place, params_.transport_duration_s, params_.transport_lift_m, params_.transport_apex_fraction);
    truth.boundaries_s[DemoTruth::kArrivePlaceEnd] = now_;
    Rest(draws_.Uniform(params_.release_pause_s), true, true);
    truth.boundaries_s[DemoTruth::kWithdrawStart] = now_;
    Reach(final_point, params_.withdraw_duration_s, params_.withdraw_lift_m, params_.withdraw_apex_fraction);
    truth.motion_end_s = now_;
    return truth;
  }

  std::vector<Piece> TakePieces() { return std::move(pieces_); }

 private:
  void Append(Piece piece) {
    now_ = piece.end_s;
    here_ = piece.to;
    pieces_.push_back(std::move(piece));
  }

  const DemonstratorParams& params_;
  Draws& draws_;
  double now_ = 0.0;
  Eigen::Vector3d here_;
  std::vector<Piece> pieces_;
};

struct Sampled {
  Trajectory noisy;
  Trajectory clean;
  std::vector<Eigen::Index> glitch_samples;
};

// Samples the clean motion at the tracker's instants, then adds AR(1) noise and glitches.
Sampled Sample(const std::vector<Piece>& pieces, const DemonstratorParams& params, Draws& draws) {
  SKILL_DEMAND(!pieces.empty());
  const double period = 1.0 / params.rate_hz;
  const double max_jitter = params.timestamp_jitter_s > 0.0 ? kMaxJitterFraction * period : 0.0;
  // Enough samples that even a jittered last sample is at or after the end of the motion.
  const double end_s = pieces.back().end_s + max_jitter;
  const Eigen::Index n = static_cast<Eigen::Index>(std::ceil(end_s * params.rate_hz - 1e-9)) + 1;

  Sampled out;
  out.clean.t.resize(n);
  out.clean.x.resize(n, 3);
  out.clean.t(0) = 0.0;
  for (Eigen::Index i = 1; i < n; ++i) {
    double jitter = 0.0;
    if (max_jitter > 0.0) jitter = std::clamp(params.timestamp_jitter_s * draws.Normal(), -max_jitter, max_jitter);
    out.clean.t(i) = static_cast<double>(i) * period + jitter;
  }
  std::size_t piece = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double t = out.clean.t(i);
    while (piece + 1 < pieces.size() && t >= pieces[piece].end_s) ++piece;
    out.clean.x.row(i) = PositionAt(pieces[piece], t).transpose();
  }

  out.noisy = out.clean;
  const double rho = params.tracker_noise_correlation;
  const double innovation_std = params.tracker_noise_std_m * std::sqrt(1.0 - rho * rho);
  Eigen::Vector3d noise(draws.Normal(), draws.Normal(), draws.Normal());
  noise *= params.tracker_noise_std_m;  // the stationary distribution, so the first sample is like the rest
  for (Eigen::Index i = 0; i < n; ++i) {
    if (i > 0) {
      const double x = draws.Normal(), y = draws.Normal(), z = draws.Normal();
      noise = rho * noise + innovation_std * Eigen::Vector3d(x, y, z);
    }
    out.noisy.x.row(i) += noise.transpose();
    if (draws.Bernoulli(params.glitch_probability)) {
      const double magnitude = draws.Uniform(params.glitch_magnitude_m);
      out.noisy.x.row(i) += magnitude * draws.UnitVector().transpose();
      out.glitch_samples.push_back(i);
    }
  }
  return out;
}

struct OperationPoints {
  Eigen::Vector3d pick;
  Eigen::Vector3d place;
  Eigen::Vector3d final_point;
};

SimulatedRecording SimulateOperations(const Eigen::Vector3d& initial, const std::vector<OperationPoints>& points,
                                      const DemonstratorParams& params, Draws& draws) {
  MotionBuilder builder(params, draws, initial);
  if (draws.Bernoulli(params.initial_rest_probability)) {
    builder.Rest(draws.Uniform(params.initial_rest_s), false, true);
  }
  SimulatedRecording recording;
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (k > 0 && draws.Bernoulli(params.between_rest_probability)) {
      builder.Rest(draws.Uniform(params.between_rest_s), true, true);
    }
    DemoTruth truth = builder.Operation(points[k].pick, points[k].place, points[k].final_point);
    truth.span_start_s = k == 0 ? 0.0 : recording.operations.back().motion_end_s;
    truth.span_end_s = truth.motion_end_s;
    recording.operations.push_back(truth);
  }
  if (draws.Bernoulli(params.final_rest_probability)) {
    builder.Rest(draws.Uniform(params.final_rest_s), true, false);
  }
  Sampled sampled = Sample(builder.TakePieces(), params, draws);
  recording.operations.back().span_end_s = sampled.clean.t(sampled.clean.size() - 1);
  recording.trajectory = std::move(sampled.noisy);
  recording.clean = std::move(sampled.clean);
  recording.glitch_samples = std::move(sampled.glitch_samples);
  return recording;
}

void CheckRange(const char* name, const UniformRange& range, double lowest, double highest) {
  SKILL_THROW_UNLESS(std::isfinite(range.min) && std::isfinite(range.max) && lowest <= range.min &&
                         range.min <= range.max && range.max <= highest,
                     "DemonstratorParams::" << name << " must satisfy " << lowest << " <= min <= max <= " << highest
                                            << ", got [" << range.min << ", " << range.max << "]");
}

void CheckValue(const char* name, double value, double lowest, double highest) {
  SKILL_THROW_UNLESS(std::isfinite(value) && lowest <= value && value <= highest,
                     "DemonstratorParams::" << name << " must lie in [" << lowest << ", " << highest << "], got "
                                            << value);
}

void CheckPoint(const char* name, const Eigen::Vector3d& point, double reach_m) {
  SKILL_THROW_UNLESS(point.allFinite() && point.head<2>().norm() <= reach_m,
                     "DemonstratorParams::" << name << " must be finite with xy within reach_m = " << reach_m
                                            << " m of the base, got (" << point.x() << ", " << point.y() << ", "
                                            << point.z() << ")");
}

}  // namespace

void DemonstratorParams::Validate() const {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  constexpr double kMinReach = 0.1;  // s; shorter is not a human reach and makes the bump ill-conditioned
  SKILL_THROW_UNLESS(std::isfinite(rate_hz) && rate_hz > 0.0,
                     "DemonstratorParams::rate_hz must be positive, got " << rate_hz);
  CheckValue("timestamp_jitter_s", timestamp_jitter_s, 0.0, kInf);
  SKILL_THROW_UNLESS(std::isfinite(reach_m) && reach_m > 0.0,
                     "DemonstratorParams::reach_m must be positive, got " << reach_m);
  CheckPoint("initial", initial, reach_m);
  CheckPoint("pick", pick, reach_m);
  CheckPoint("place", place, reach_m);
  CheckPoint("final_point", final_point, reach_m);
  CheckValue("point_xy_std_m", point_xy_std_m, 0.0, kInf);
  CheckValue("point_z_std_m", point_z_std_m, 0.0, kInf);
  CheckRange("approach_duration_s", approach_duration_s, kMinReach, kInf);
  CheckRange("grasp_pause_s", grasp_pause_s, 0.0, kInf);
  CheckRange("transport_duration_s", transport_duration_s, kMinReach, kInf);
  CheckRange("release_pause_s", release_pause_s, 0.0, kInf);
  CheckRange("withdraw_duration_s", withdraw_duration_s, kMinReach, kInf);
  CheckValue("initial_rest_probability", initial_rest_probability, 0.0, 1.0);
  CheckRange("initial_rest_s", initial_rest_s, 0.0, kInf);
  CheckValue("final_rest_probability", final_rest_probability, 0.0, 1.0);
  CheckRange("final_rest_s", final_rest_s, 0.0, kInf);
  CheckRange("transport_lift_m", transport_lift_m, 0.0, kInf);
  CheckRange("transport_apex_fraction", transport_apex_fraction, 0.1, 0.9);
  CheckRange("approach_lift_m", approach_lift_m, 0.0, kInf);
  CheckRange("approach_apex_fraction", approach_apex_fraction, 0.1, 0.9);
  CheckRange("withdraw_lift_m", withdraw_lift_m, 0.0, kInf);
  CheckRange("withdraw_apex_fraction", withdraw_apex_fraction, 0.1, 0.9);
  CheckValue("quiver_std_m", quiver_std_m, 0.0, kInf);
  CheckRange("quiver_frequency_hz", quiver_frequency_hz, 0.0, kInf);
  CheckValue("quiver_ramp_s", quiver_ramp_s, 0.0, kInf);
  CheckValue("tracker_noise_std_m", tracker_noise_std_m, 0.0, kInf);
  SKILL_THROW_UNLESS(std::isfinite(tracker_noise_correlation) && tracker_noise_correlation >= 0.0 &&
                         tracker_noise_correlation < 1.0,
                     "DemonstratorParams::tracker_noise_correlation must lie in [0, 1), got "
                         << tracker_noise_correlation);
  CheckValue("glitch_probability", glitch_probability, 0.0, 1.0);
  CheckRange("glitch_magnitude_m", glitch_magnitude_m, 0.0, kInf);
  CheckRange("workspace_radius_m", workspace_radius_m, 0.0, reach_m);
  CheckRange("workspace_angle_rad", workspace_angle_rad, -kPi, kPi);
  CheckValue("min_pick_place_distance_m", min_pick_place_distance_m, 0.0, kInf);
  CheckRange("retreat_height_m", retreat_height_m, -kInf, kInf);
  CheckValue("between_rest_probability", between_rest_probability, 0.0, 1.0);
  CheckRange("between_rest_s", between_rest_s, 0.0, kInf);
}

double DemoTruth::NormalisedTime(double t_s, int steps) const {
  SKILL_THROW_UNLESS(steps >= 2, "NormalisedTime: steps must be >= 2, got " << steps);
  SKILL_THROW_UNLESS(span_end_s > span_start_s, "NormalisedTime: empty span [" << span_start_s << ", "
                                                                               << span_end_s << "] s");
  return (t_s - span_start_s) / (span_end_s - span_start_s) * static_cast<double>(steps - 1);
}

double DemoTruth::NormalisedBoundary(int i, int steps) const {
  SKILL_THROW_UNLESS(i >= 0 && i < static_cast<int>(boundaries_s.size()),
                     "NormalisedBoundary: boundary index must lie in [0, 3], got " << i);
  return NormalisedTime(boundaries_s[static_cast<std::size_t>(i)], steps);
}

SimulatedDemo SimulateDemonstration(const DemonstratorParams& params, std::mt19937_64& rng) {
  params.Validate();
  Draws draws(rng);
  const auto varied = [&](const Eigen::Vector3d& nominal) {
    return Eigen::Vector3d(nominal + draws.Displacement(params.point_xy_std_m, params.point_z_std_m));
  };
  const Eigen::Vector3d initial = varied(params.initial);
  OperationPoints points;
  points.pick = varied(params.pick);
  points.place = varied(params.place);
  points.final_point = varied(params.final_point);
  SimulatedRecording recording = SimulateOperations(initial, {points}, params, draws);
  SimulatedDemo demo;
  demo.trajectory = std::move(recording.trajectory);
  demo.clean = std::move(recording.clean);
  demo.glitch_samples = std::move(recording.glitch_samples);
  demo.truth = recording.operations.front();
  return demo;
}

std::vector<SimulatedDemo> SimulateDemonstrations(int count, std::uint64_t seed, const DemonstratorParams& params) {
  SKILL_THROW_UNLESS(count >= 0, "SimulateDemonstrations: count must be >= 0, got " << count);
  params.Validate();
  std::mt19937_64 rng(seed);
  std::vector<SimulatedDemo> demos;
  demos.reserve(static_cast<std::size_t>(count));
  for (int i = 0; i < count; ++i) demos.push_back(SimulateDemonstration(params, rng));
  return demos;
}

SimulatedRecording SimulateRecording(int operations, std::uint64_t seed, const DemonstratorParams& params) {
  SKILL_THROW_UNLESS(operations >= 1, "SimulateRecording: operations must be >= 1, got " << operations);
  params.Validate();
  std::mt19937_64 rng(seed);
  Draws draws(rng);
  const auto in_region = [&](double z) {
    const double radius = draws.Uniform(params.workspace_radius_m);
    const double angle = draws.Uniform(params.workspace_angle_rad);
    return Eigen::Vector3d(radius * std::cos(angle), radius * std::sin(angle), z);
  };
  const Eigen::Vector3d initial =
      params.initial + draws.Displacement(params.point_xy_std_m, params.point_z_std_m);
  std::vector<OperationPoints> points(static_cast<std::size_t>(operations));
  for (int k = 0; k < operations; ++k) {
    OperationPoints& op = points[static_cast<std::size_t>(k)];
    int attempts = 0;
    do {
      SKILL_THROW_UNLESS(++attempts <= kMaxPointDraws,
                         "SimulateRecording: no pick and place points min_pick_place_distance_m = "
                             << params.min_pick_place_distance_m << " m apart in the workspace region after "
                             << kMaxPointDraws << " draws");
      op.pick = in_region(params.pick.z() + params.point_z_std_m * draws.Normal());
      op.place = in_region(params.place.z() + params.point_z_std_m * draws.Normal());
    } while ((op.pick - op.place).head<2>().norm() < params.min_pick_place_distance_m);
    op.final_point = k + 1 < operations
                         ? in_region(draws.Uniform(params.retreat_height_m))
                         : Eigen::Vector3d(params.final_point +
                                           draws.Displacement(params.point_xy_std_m, params.point_z_std_m));
  }
  return SimulateOperations(initial, points, params, draws);
}

}  // namespace skill::sim
