#include "learning/segment.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"
#include "learning/boundary_fit.h"
#include "learning/preprocess.h"

namespace skill::learning {
namespace {

struct Crossing {
  Eigen::Index index;  // rounded position of the crossing (paper: "rounded off")
  bool rising;         // speed goes from below to above the threshold
};

// Threshold crossings of v, with their direction, at the rounded linear-interpolated position.
std::vector<Crossing> FindCrossings(const Eigen::VectorXd& v, double threshold) {
  std::vector<Crossing> out;
  for (Eigen::Index i = 0; i + 1 < v.size(); ++i) {
    const bool below_now = v(i) < threshold;
    const bool below_next = v(i + 1) < threshold;
    if (below_now == below_next) continue;
    const double f = (threshold - v(i)) / (v(i + 1) - v(i));
    out.push_back({static_cast<Eigen::Index>(std::lround(static_cast<double>(i) + f)), below_now});
  }
  return out;
}

// Beyond the paper: an excursion above the threshold shorter than min_steps is not a movement.
void DropShortExcursions(std::vector<Crossing>* crossings, Eigen::Index min_steps) {
  std::vector<Crossing> kept;
  for (std::size_t i = 0; i < crossings->size(); ++i) {
    const Crossing& c = (*crossings)[i];
    if (c.rising && i + 1 < crossings->size() && (*crossings)[i + 1].index - c.index < min_steps) {
      ++i;  // skip the rising crossing and its falling partner
      continue;
    }
    kept.push_back(c);
  }
  *crossings = std::move(kept);
}

// Beyond the paper: a stretch below the threshold whose lowest speed stays above `depth` times the lower peak
// of the two movements around it is a slow-down inside one movement, not a pause (see
// SegmentationParams::max_pause_depth). Its two crossings are dropped; the stretches dropped are returned.
//
// With the positions on the same timeline (`travel` > 0), also a stretch across which the hand moves on: its net
// speed from one crossing to the other (the positions' displacement over the stretch's duration, `step_s` a step)
// is above `travel` times the slower neighbouring movement's peak speed (each from the positions' central
// differences). At a pause the hand stays: a few millimetres over half a second against reaches of decimetres a
// second, a few percent of the peak. At the top of a carry's arc it slows down vertically but goes on along the
// table, at about half its peak speed; the squared speed alone cannot tell a short pause from that dip.
std::vector<std::pair<Eigen::Index, Eigen::Index>> MergeShallowPauses(const Eigen::VectorXd& v,
                                                                      std::vector<Crossing>* crossings, double depth,
                                                                      const Positions* positions, double travel,
                                                                      double step_s) {
  std::vector<std::pair<Eigen::Index, Eigen::Index>> merged;
  const bool by_travel = positions != nullptr && travel > 0.0 && step_s > 0.0;
  if (!(depth > 0.0) && !by_travel) return merged;
  const auto peak_speed = [&](Eigen::Index a, Eigen::Index b) {
    double best = 0.0;
    for (Eigen::Index j = std::max<Eigen::Index>(a, 1); j <= std::min<Eigen::Index>(b, v.size() - 2); ++j) {
      best = std::max(best, (positions->row(j + 1) - positions->row(j - 1)).norm() / (2.0 * step_s));
    }
    return best;
  };
  const Eigen::Index m = v.size();
  std::vector<Crossing>& c = *crossings;
  for (std::size_t i = 0; i + 1 < c.size();) {
    if (c[i].rising || !c[i + 1].rising) {
      ++i;
      continue;
    }
    // c[i] falls, c[i + 1] rises: a stretch below the threshold between two movements.
    const Eigen::Index lo = c[i].index, hi = c[i + 1].index;
    const Eigen::Index before = i > 0 ? c[i - 1].index : 0;
    const Eigen::Index after = i + 2 < c.size() ? c[i + 2].index : m - 1;
    const double low = v.segment(lo, hi - lo + 1).minCoeff();
    const double peak_before = v.segment(before, lo - before + 1).maxCoeff();
    const double peak_after = v.segment(hi, after - hi + 1).maxCoeff();
    bool moves_on = false;
    if (by_travel && hi > lo) {
      const double net = (positions->row(hi) - positions->row(lo)).norm() / (static_cast<double>(hi - lo) * step_s);
      moves_on = net > travel * std::min(peak_speed(before, lo), peak_speed(hi, after));
    }
    if ((depth > 0.0 && low > depth * std::min(peak_before, peak_after)) || moves_on) {
      merged.emplace_back(lo, hi);
      c.erase(c.begin() + static_cast<std::ptrdiff_t>(i), c.begin() + static_cast<std::ptrdiff_t>(i) + 2);
      continue;  // the merged movement may hold another shallow stretch: test from the same place
    }
    ++i;
  }
  // Then, while more than two stretches between movements remain (an operation needs only its pick and its place
  // pause), the shallowest of them, when its lowest squared speed is above kExtraPauseDepth of the lower
  // neighbouring peak: a slow-down inside a movement (the top of a carry's arc) that the test above let through.
  // Where a hand really stops, the squared speed falls to well under 1% of the movements' peaks (simulated pauses
  // 0.1-0.4%), while the carry's arcs that split an operation wrongly dipped to 6-55%; 0.05 is about 22% of the
  // peak speed. Applied only to a surplus, it never takes an operation's last two pauses: on the real
  // human-assembly recordings, where a tracked hand's pauses are often shallow, no operation loses its
  // segmentation (HumanAssemblyTest), while recording-report --count 200 gains 16 operations at 30 Hz and 25 at
  // 15 Hz (93.4% -> 94.8%, 75.4% -> 77.5%). With max_pause_depth 0 (the paper's rule) it is off too.
  constexpr double kExtraPauseDepth = 0.05;
  while (depth > 0.0) {
    std::size_t shallowest = c.size();
    double ratio = 0.0;
    int stretches = 0;
    for (std::size_t i = 0; i + 1 < c.size(); ++i) {
      if (c[i].rising || !c[i + 1].rising) continue;
      ++stretches;
      const Eigen::Index lo = c[i].index, hi = c[i + 1].index;
      const Eigen::Index before = i > 0 ? c[i - 1].index : 0;
      const Eigen::Index after = i + 2 < c.size() ? c[i + 2].index : m - 1;
      const double lower_peak =
          std::min(v.segment(before, lo - before + 1).maxCoeff(), v.segment(hi, after - hi + 1).maxCoeff());
      const double r = v.segment(lo, hi - lo + 1).minCoeff() / lower_peak;
      if (r > ratio) {
        ratio = r;
        shallowest = i;
      }
    }
    if (stretches <= 2 || shallowest == c.size() || !(ratio > kExtraPauseDepth)) break;
    merged.emplace_back(c[shallowest].index, c[shallowest + 1].index);
    c.erase(c.begin() + static_cast<std::ptrdiff_t>(shallowest), c.begin() + static_cast<std::ptrdiff_t>(shallowest) + 2);
  }
  return merged;
}

// Where the speed crosses `level` between steps `from` and `to` (either order), searched from `from`;
// fractional by linear interpolation. Returns `fallback` if it stays above.
double LevelCrossing(const Eigen::VectorXd& v, Eigen::Index from, Eigen::Index to, double level, double fallback) {
  const Eigen::Index step = to >= from ? 1 : -1;
  if (v(from) < level) return static_cast<double>(from);
  for (Eigen::Index i = from; i != to; i += step) {
    const Eigen::Index j = i + step;
    if (v(j) < level) {
      const double f = (v(i) - level) / (v(i) - v(j));
      return static_cast<double>(i) + static_cast<double>(step) * f;
    }
  }
  return fallback;
}

// Moves each of the four internal boundaries from the chosen minimum to the edge of the rest band of its
// pause (see SegmentationParams::refine_boundaries). Boundary k belongs to crossing k: 0 and 2 are the
// hand arriving (falling crossings), 1 and 3 leaving (rising crossings); pause 1 lies between crossings 0
// and 1, pause 2 between 2 and 3. The band is relative to the adjacent movement's own peak, so that a
// slow reach is judged like a fast one.
void RefineBoundaries(const Eigen::VectorXd& v, const std::vector<Crossing>& c, double rest_fraction,
                      std::array<double, 4>* boundaries) {
  const Eigen::Index m = v.size();
  const Eigen::Index end_of_withdraw = c.size() >= 5 ? c[4].index : m - 1;
  // The movement each boundary ends or starts: approach, transport (twice), withdraw.
  const std::array<std::pair<Eigen::Index, Eigen::Index>, 4> movement = {
      std::make_pair(Eigen::Index{0}, c[0].index), std::make_pair(c[1].index, c[2].index),
      std::make_pair(c[1].index, c[2].index), std::make_pair(c[3].index, end_of_withdraw)};
  for (int k = 0; k < 4; ++k) {
    const auto [lo, hi] = movement[k];
    const double level = rest_fraction * v.segment(lo, hi - lo + 1).maxCoeff();
    const bool arriving = k % 2 == 0;
    // Arriving: from the falling crossing forward into the pause; leaving: from the rising crossing back.
    const Eigen::Index from = c[k].index;
    const Eigen::Index to = arriving ? c[k + 1].index : c[k - 1].index;
    (*boundaries)[k] = LevelCrossing(v, from, to, level, (*boundaries)[k]);
  }
  // The two boundaries of one pause never cross.
  for (int k : {0, 2}) {
    if ((*boundaries)[k] > (*boundaries)[k + 1]) {
      const double mid = 0.5 * ((*boundaries)[k] + (*boundaries)[k + 1]);
      (*boundaries)[k] = (*boundaries)[k + 1] = mid;
    }
  }
}

PhaseSpan MakeSpan(Phase phase, Eigen::Index start, Eigen::Index end, const Eigen::VectorXd& timeline_s) {
  return PhaseSpan{phase, start, end, timeline_s(start), timeline_s(end)};
}

}  // namespace

const char* PhaseName(Phase phase) {
  switch (phase) {
    case Phase::kApproachPick: return "approach-pick";
    case Phase::kArrivePlace: return "arrive-place";
    case Phase::kWithdraw: return "withdraw";
  }
  return "unknown";
}

Phase ParsePhase(const std::string& name) {
  for (Phase p : kPhases) {
    if (name == PhaseName(p)) return p;
  }
  SKILL_THROW_UNLESS(false, "unknown phase '" << name << "' (expected approach-pick, arrive-place or withdraw)");
  return Phase::kApproachPick;
}

std::pair<int, int> SegmentationWindows(const Trajectory& demonstration, const SegmentationParams& params) {
  SKILL_THROW_UNLESS(params.first_window >= 1 && params.second_window >= 1,
                     "segmentation: windows " << params.first_window << " and " << params.second_window
                                              << ", must be >= 1");
  SKILL_THROW_UNLESS(std::isfinite(params.window_rate_hz) && params.window_rate_hz >= 0.0,
                     "segmentation: window rate " << params.window_rate_hz << " Hz, must be >= 0 (0: samples)");
  const Eigen::Index n = demonstration.size();
  if (params.window_rate_hz == 0.0 || n < 2) return {params.first_window, params.second_window};
  // The recorded rate: one over the median time step (robust to a dropped frame or a jittered stamp).
  std::vector<double> dt(static_cast<std::size_t>(n - 1));
  for (Eigen::Index i = 0; i + 1 < n; ++i) dt[static_cast<std::size_t>(i)] = demonstration.t(i + 1) - demonstration.t(i);
  const auto mid = dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2);
  std::nth_element(dt.begin(), mid, dt.end());
  if (!(*mid > 0.0)) return {params.first_window, params.second_window};
  const double scale = 1.0 / (*mid * params.window_rate_hz);
  const auto scaled = [&](int window) {
    return static_cast<int>(std::clamp(std::lround(window * scale), 1L, static_cast<long>(std::max<Eigen::Index>(n, 1))));
  };
  return {scaled(params.first_window), scaled(params.second_window)};
}

namespace {

void CheckSpeedParams(const Trajectory& demonstration, const SegmentationParams& params) {
  ValidateTrajectory(demonstration, 4, "segmentation");
  SKILL_THROW_UNLESS(params.steps >= 10, "segmentation: steps " << params.steps << ", must be >= 10");
  SKILL_THROW_UNLESS(params.threshold > 0.0 && params.threshold < 1.0,
                     "segmentation: threshold " << params.threshold << ", must be in (0, 1)");
  SKILL_THROW_UNLESS(std::isfinite(params.max_fit_shift_s) && params.max_fit_shift_s >= 0.0,
                     "segmentation: max_fit_shift_s " << params.max_fit_shift_s << ", must be >= 0");
}

// The positions the speed is computed from: single-frame glitches removed, tracking jumps stitched out.
Positions CleanPositions(const Trajectory& demonstration, const SegmentationParams& params) {
  Positions x = params.remove_glitches ? RemoveGlitches(demonstration.x) : demonstration.x;
  if (params.max_speed_mps > 0.0) x = StitchJumps(demonstration.t, x, params.max_speed_mps);
  return x;
}

// Lines 3-6 of Algorithm 1 on the cleaned positions `x` of `demonstration`.
Eigen::VectorXd SquaredSpeedOf(const Trajectory& demonstration, const Positions& x, const SegmentationParams& params,
                               double* peak_squared_speed) {
  const Eigen::Index n = demonstration.size();
  const Eigen::VectorXd& t = demonstration.t;
  // Line 3: velocities by differences. Central differences belong to the sample instant itself (a forward
  // difference belongs to the midpoint between two samples and would shift every boundary by half a
  // sample); one-sided at the two ends.
  Eigen::MatrixXd velocity(n, 3);
  velocity.row(0) = (x.row(1) - x.row(0)) / (t(1) - t(0));
  velocity.row(n - 1) = (x.row(n - 1) - x.row(n - 2)) / (t(n - 1) - t(n - 2));
  for (Eigen::Index i = 1; i + 1 < n; ++i) velocity.row(i) = (x.row(i + 1) - x.row(i - 1)) / (t(i + 1) - t(i - 1));
  // Line 4: moving average twice (centred, see MovingAverage), spline-normalised to `steps`. The windows
  // keep smoothing at the two ends: an unsmoothed end difference is noisy enough to cross the threshold.
  // The windows last as long as the paper's at 15 Hz, whatever the rate (SegmentationParams::window_rate_hz).
  const auto [first_window, second_window] = SegmentationWindows(demonstration, params);
  const Eigen::MatrixXd smoothed =
      MovingAverage(MovingAverage(velocity, first_window, FilterEdges::kTruncate), second_window,
                    FilterEdges::kTruncate);
  const CubicSpline spline(t, smoothed);
  Eigen::MatrixXd resampled;
  spline.EvaluateInto(UniformTimeline(t(0), t(n - 1), params.steps), &resampled);
  // Line 6: squared speed, normalised to [0, 1] by its maximum (zero speed stays zero).
  Eigen::VectorXd v = resampled.rowwise().squaredNorm();
  const double peak = v.maxCoeff();
  if (peak > 0.0) v /= peak;
  if (peak_squared_speed != nullptr) *peak_squared_speed = peak;
  return v;
}

// The cleaned positions smoothed like the velocities' first window and interpolated (linearly) at the `steps`
// normalised steps, for MergeShallowPauses' travel test.
Positions PositionsAtSteps(const Trajectory& demonstration, const Positions& x, const SegmentationParams& params,
                           Eigen::Index steps) {
  const Eigen::MatrixXd smooth =
      MovingAverage(x, SegmentationWindows(demonstration, params).first, FilterEdges::kTruncate);
  const Eigen::VectorXd& t = demonstration.t;
  const Eigen::VectorXd at = UniformTimeline(t(0), t(t.size() - 1), steps);
  Positions out(steps, 3);
  Eigen::Index j = 0;
  for (Eigen::Index i = 0; i < steps; ++i) {
    while (j + 2 < t.size() && t(j + 1) < at(i)) ++j;
    const double f = std::clamp((at(i) - t(j)) / (t(j + 1) - t(j)), 0.0, 1.0);
    out.row(i) = (1.0 - f) * smooth.row(j) + f * smooth.row(j + 1);
  }
  return out;
}

// The phases of `s` from its refined boundaries and the approach's start and withdraw's end (steps); false, and
// `s` unchanged, when they are out of order.
bool SetPhases(Segmentation* s, Eigen::Index approach_start, Eigen::Index withdraw_end) {
  std::array<Eigen::Index, 4> b{};
  for (int k = 0; k < 4; ++k) b[k] = static_cast<Eigen::Index>(std::lround(s->refined[k]));
  if (!(approach_start < b[0] && b[0] <= b[1] && b[1] < b[2] && b[2] <= b[3] && b[3] < withdraw_end)) return false;
  s->phases[0] = MakeSpan(Phase::kApproachPick, approach_start, b[0], s->timeline_s);
  s->phases[1] = MakeSpan(Phase::kArrivePlace, b[1], b[2], s->timeline_s);
  s->phases[2] = MakeSpan(Phase::kWithdraw, b[3], withdraw_end, s->timeline_s);
  return true;
}

// Beyond the paper (SegmentationParams::fit_boundaries): each internal boundary moved from the rest band's edge
// to the instant the fitted minimum-jerk profile of its movement comes to rest or sets off
// (learning/boundary_fit.h). The window: from the pause's far end across the flank to the movement's fastest
// point nearest the boundary (a local maximum of the speed of at least half the movement's peak), and on beyond
// it until the speed has fallen to kFlankExtent of that maximum. Farther from the rest the
// path's shape (the lift of a carry, a reach via a retreat point) departs from a straight minimum-jerk reach and
// biases the fit; nearer, too few samples hold it against the tracker's noise. On recording-report (200 simulated
// recordings, 30 Hz) 0.45-0.8 gave 92.9-95.0% of operations within 2 of 100 steps, stopping at the maximum 85.8%.
void FitBoundaries(const Trajectory& demonstration, const Positions& x, const SegmentationParams& params,
                   Segmentation* s) {
  constexpr double kFlankExtent = 0.55;
  const Eigen::VectorXd& v = s->speed;
  const Eigen::Index m = v.size();
  const double t0 = demonstration.t(0);
  const double step_s = demonstration.duration() / static_cast<double>(m - 1);
  const auto time_of = [&](double step) { return t0 + step * step_s; };
  const Eigen::Index approach_start = s->phases[0].start_index, withdraw_end = s->phases[2].end_index;
  const std::array<double, 4> speed_based = s->refined;
  std::array<double, 4> fitted = speed_based;
  for (int k = 0; k < 4; ++k) {
    const bool arriving = k % 2 == 0;
    const double rest_end = arriving ? speed_based[k + 1] : speed_based[k - 1];
    // Into the movement, away from the pause, as far as `limit`: the approach (k = 0), the transport (1, 2), the
    // withdraw (3).
    const Eigen::Index dir = arriving ? -1 : 1;
    const Eigen::Index limit = k == 0   ? 0
                               : k == 1 ? std::lround(speed_based[3])
                               : k == 2 ? std::lround(speed_based[0])
                                        : m - 1;
    Eigen::Index i = std::clamp<Eigen::Index>(std::lround(speed_based[k]), 0, m - 1);
    if (arriving ? i <= limit : i >= limit) continue;
    double peak = 0.0;
    for (Eigen::Index j = i; j != limit + dir; j += dir) peak = std::max(peak, v(j));
    while (i != limit && !(v(i + dir) < v(i) && v(i) >= 0.5 * peak)) i += dir;
    const Eigen::Index fastest = i;
    while (i != limit && v(i) >= kFlankExtent * v(fastest)) i += dir;
    const double guess_s = time_of(speed_based[k]);
    const FlankFit f = FitFlank(demonstration.t, x, time_of(static_cast<double>(i)), time_of(rest_end), guess_s,
                                time_of(rest_end), 2.0 * std::abs(guess_s - time_of(static_cast<double>(fastest))),
                                params.max_fit_shift_s);
    if (f.ok) fitted[k] = (f.boundary_s - t0) / step_s;
  }
  // The two boundaries of one pause never cross.
  for (int k : {0, 2}) {
    if (fitted[k] > fitted[k + 1]) fitted[k] = fitted[k + 1] = 0.5 * (fitted[k] + fitted[k + 1]);
  }
  s->refined = fitted;
  if (!SetPhases(s, approach_start, withdraw_end)) {
    s->refined = speed_based;  // the fit would reorder the phases: the speed's boundaries stand
    return;
  }
  s->boundaries_fitted = true;
}

}  // namespace

Eigen::VectorXd NormalisedSquaredSpeed(const Trajectory& demonstration, const SegmentationParams& params,
                                       double* peak_squared_speed) {
  CheckSpeedParams(demonstration, params);
  return SquaredSpeedOf(demonstration, CleanPositions(demonstration, params), params, peak_squared_speed);
}

Segmentation Segment(const Trajectory& demonstration, const SegmentationParams& params) {
  CheckSpeedParams(demonstration, params);
  const Positions x = CleanPositions(demonstration, params);
  double peak = 0.0;
  const Eigen::VectorXd v = SquaredSpeedOf(demonstration, x, params, &peak);
  const Positions at_steps = PositionsAtSteps(demonstration, x, params, v.size());
  const Positions* travel = params.max_pause_travel > 0.0 ? &at_steps : nullptr;
  Segmentation s = SegmentSpeed(v, demonstration.duration(), params, travel);
  if (s.ok && std::sqrt(peak) < params.min_motion_speed_mps) {
    // Normalised to [0, 1], tracker noise looks like movement; a hand that never goes faster is at rest.
    std::ostringstream why;
    why << "the hand never moves faster than " << std::sqrt(peak) << " m/s (a movement reaches "
        << params.min_motion_speed_mps << " m/s): a recording at rest";
    s.ok = false;
    s.problem = why.str();
    return s;
  }
  const bool fit = params.refine_boundaries && params.fit_boundaries;
  if (s.ok || !(params.local_window_s > 0.0) || !(demonstration.duration() > 0.0) || !(peak > 0.0)) {
    if (s.ok && fit) FitBoundaries(demonstration, x, params, &s);
    return s;
  }
  const double floor = std::max(params.local_floor, params.min_motion_speed_mps * params.min_motion_speed_mps / peak);
  // Normalised to the local peak (see SegmentationParams::local_window_s).
  const Eigen::Index m = v.size();
  const double step_s = demonstration.duration() / static_cast<double>(m - 1);
  const auto w = static_cast<Eigen::Index>(std::ceil(params.local_window_s / step_s));
  Eigen::VectorXd local(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    const Eigen::Index lo = std::max<Eigen::Index>(0, i - w), hi = std::min<Eigen::Index>(m - 1, i + w);
    local(i) = v(i) / std::max(v.segment(lo, hi - lo + 1).maxCoeff(), floor);
  }
  Segmentation retry = SegmentSpeed(local, demonstration.duration(), params, travel);
  if (!retry.ok) return s;
  retry.locally_normalised = true;
  if (fit) FitBoundaries(demonstration, x, params, &retry);
  return retry;
}

Segmentation SegmentSpeed(const Eigen::VectorXd& speed, double duration_s, const SegmentationParams& params,
                          const Positions* positions) {
  SKILL_THROW_UNLESS(speed.size() >= 10 && speed.allFinite(),
                     "segmentation: a speed profile of " << speed.size() << " finite steps, at least 10 needed");
  SKILL_THROW_UNLESS(positions == nullptr || positions->rows() == speed.size(),
                     "segmentation: " << positions->rows() << " positions for a speed profile of " << speed.size()
                                      << " steps");
  Segmentation s;
  s.speed = speed;
  const Eigen::VectorXd& v = s.speed;
  const Eigen::Index m = v.size();
  s.timeline_s = UniformTimeline(0.0, duration_s, m);

  // Line 8: local minima (interior; the first sample of a flat bottom).
  for (Eigen::Index i = 1; i + 1 < m; ++i) {
    if (v(i) < v(i - 1) && v(i) <= v(i + 1)) s.local_minima.push_back(i);
  }
  // Line 9: eliminate minima above the threshold (hand quiver during a movement, not a switch).
  for (Eigen::Index i : s.local_minima) {
    (v(i) < params.threshold ? s.minima : s.eliminated_minima).push_back(i);
  }
  // Line 10: threshold intersections, rounded.
  std::vector<Crossing> crossings = FindCrossings(v, params.threshold);
  if (params.min_motion_steps > 0) DropShortExcursions(&crossings, params.min_motion_steps);
  // A minimum inside a slow-down that is no pause is no phase switch (line 9 eliminates it like one above theta).
  const double step_s = duration_s / static_cast<double>(m - 1);
  for (const auto& [lo, hi] : MergeShallowPauses(v, &crossings, params.max_pause_depth, positions,
                                                 params.max_pause_travel, step_s)) {
    std::vector<Eigen::Index> kept;
    for (Eigen::Index mi : s.minima) (mi >= lo && mi <= hi ? s.eliminated_minima : kept).push_back(mi);
    s.minima = std::move(kept);
  }
  for (const Crossing& c : crossings) s.intersections.push_back(c.index);

  auto fail = [&](const std::string& why) {
    s.ok = false;
    s.problem = why;
    return s;
  };
  if (s.minima.empty()) return fail("the hand never comes to rest (no speed minimum below the threshold)");
  if (crossings.empty()) return fail("the speed never crosses the threshold");

  // Lines 11-12. Paper: delete the first intersection when it lies closer to t_start than to the first
  // local minimum, i.e. when it is the onset of the approach movement rather than its arrival at the pick
  // point. Read literally, the test fails on a demonstration that starts at rest (the first minimum then
  // lies in the initial rest, next to t_start). The reading that segments correctly tests what the rule
  // means: the first intersection is deleted when it is a rising one (the hand sets off), so the start
  // point stays the first segment point; a recording that starts in motion keeps its first (falling) one.
  Eigen::Index onset = -1;  // the deleted rising intersection: the hand sets off from its initial rest
  if (crossings.front().rising) {
    onset = crossings.front().index;
    crossings.erase(crossings.begin());
    s.first_intersection_deleted = true;
  }

  // Line 14: for each intersection the nearest remaining local minimum. Taken on the side of the pause:
  // after a falling intersection (the hand is coming to rest), before a rising one (it sets off); the
  // paper's plain nearest minimum where that side has none.
  auto nearest = [&](const Crossing& c, bool side_only) {
    Eigen::Index best = -1;
    for (Eigen::Index mi : s.minima) {
      const bool on_side = c.rising ? mi <= c.index : mi >= c.index;
      if ((on_side || !side_only) && (best < 0 || std::abs(mi - c.index) < std::abs(best - c.index))) best = mi;
    }
    return best;
  };
  for (const Crossing& c : crossings) {
    const Eigen::Index best = nearest(c, true);
    s.chosen.push_back(best >= 0 ? best : nearest(c, false));
  }
  if (s.chosen.size() < 4) {
    std::ostringstream why;
    why << "found " << s.chosen.size() << " phase switches, 4 needed for three phases (is the recording "
        << "too short, or does it hold no complete pick and place?)";
    return fail(why.str());
  }
  // Lines 15-25.
  std::array<Eigen::Index, 4> b = {s.chosen[0], s.chosen[1], s.chosen[2], s.chosen[3]};
  for (int k = 0; k < 4; ++k) s.refined[k] = static_cast<double>(b[k]);
  if (params.refine_boundaries) {
    RefineBoundaries(v, crossings, params.rest_fraction, &s.refined);
    for (int k = 0; k < 4; ++k) b[k] = static_cast<Eigen::Index>(std::lround(s.refined[k]));
  }
  const Eigen::Index first = b[0], second = b[1], third = b[2], fourth = b[3];
  Eigen::Index withdraw_end = m - 1;
  if (s.chosen.size() >= 5) {
    const Eigen::Index int_last = crossings.back().index, index_last = s.chosen.back();
    withdraw_end = int_last > index_last ? int_last : index_last;
  }
  Eigen::Index approach_start = 0;
  if (params.refine_boundaries) {
    // A rest before the approach or after the withdraw is no part of either movement: the phases start
    // where the hand sets off and end where it comes to rest, like the internal boundaries.
    auto level = [&](Eigen::Index lo, Eigen::Index hi) {
      return params.rest_fraction * v.segment(lo, hi - lo + 1).maxCoeff();
    };
    if (onset >= 0) {
      approach_start = static_cast<Eigen::Index>(
          std::lround(LevelCrossing(v, onset, 0, level(onset, crossings[0].index), 0.0)));
    }
    if (crossings.size() >= 5 && !crossings[4].rising) {
      withdraw_end = static_cast<Eigen::Index>(std::lround(LevelCrossing(
          v, crossings[4].index, m - 1, level(crossings[3].index, crossings[4].index), static_cast<double>(withdraw_end))));
    }
  }
  // A pause may be a single step (the hand turns round at once): then one phase ends where the next starts.
  if (!(approach_start < first && first <= second && second < third && third <= fourth && fourth < withdraw_end)) {
    std::ostringstream why;
    why << "phase switches out of order (" << first << ", " << second << ", " << third << ", " << fourth
        << ", end " << withdraw_end << ")";
    return fail(why.str());
  }
  s.phases[0] = MakeSpan(Phase::kApproachPick, approach_start, first, s.timeline_s);
  s.phases[1] = MakeSpan(Phase::kArrivePlace, second, third, s.timeline_s);
  s.phases[2] = MakeSpan(Phase::kWithdraw, fourth, withdraw_end, s.timeline_s);
  s.ok = true;
  return s;
}

Segmentation SegmentOrThrow(const Trajectory& demonstration, const SegmentationParams& params, const char* what) {
  Segmentation s = Segment(demonstration, params);
  SKILL_THROW_UNLESS(s.ok, what << ": cannot segment into approach-pick, arrive-place and withdraw: " << s.problem);
  return s;
}

ZcvSegmentation SegmentZcv(const Trajectory& demonstration, const SegmentationParams& params) {
  ZcvSegmentation z;
  z.speed = NormalisedSquaredSpeed(demonstration, params);
  const Eigen::VectorXd& v = z.speed;
  const Eigen::Index m = v.size();
  for (Eigen::Index i = 0; i + 1 < m; ++i) {
    const bool on = v(i) >= params.threshold, next_on = v(i + 1) >= params.threshold;
    if (!on && next_on) z.rising_edges.push_back(i);
    if (on && !next_on) z.falling_edges.push_back(i);
  }
  const Eigen::VectorXd timeline = UniformTimeline(0.0, demonstration.duration(), m);
  // Walk the edges in time order: falling (end of a movement), then the next rising (start of the next).
  auto next_after = [](const std::vector<Eigen::Index>& edges, Eigen::Index after) -> Eigen::Index {
    for (Eigen::Index e : edges) {
      if (e > after) return e;
    }
    return -1;
  };
  const Eigen::Index f1 = next_after(z.falling_edges, -1);
  const Eigen::Index r2 = f1 < 0 ? -1 : next_after(z.rising_edges, f1);
  const Eigen::Index f2 = r2 < 0 ? -1 : next_after(z.falling_edges, r2);
  const Eigen::Index r3 = f2 < 0 ? -1 : next_after(z.rising_edges, f2);
  if (r3 < 0) {
    z.problem = "fewer than three movements above the threshold";
    return z;
  }
  const Eigen::Index f3 = next_after(z.falling_edges, r3);
  z.phases[0] = MakeSpan(Phase::kApproachPick, 0, f1, timeline);
  z.phases[1] = MakeSpan(Phase::kArrivePlace, r2, f2, timeline);
  z.phases[2] = MakeSpan(Phase::kWithdraw, r3, f3 < 0 ? m - 1 : f3, timeline);
  z.ok = true;
  return z;
}

Trajectory ExtractPhase(const Trajectory& preprocessed, const PhaseSpan& span) {
  SKILL_THROW_UNLESS(span.start_index >= 0 && span.end_index < preprocessed.size() &&
                         span.end_index > span.start_index,
                     "phase " << PhaseName(span.phase) << ": steps " << span.start_index << ".." << span.end_index
                              << " do not fit a trajectory of " << preprocessed.size() << " steps");
  const Eigen::Index len = span.end_index - span.start_index + 1;
  return Trajectory{preprocessed.t.segment(span.start_index, len), preprocessed.x.middleRows(span.start_index, len)};
}

}  // namespace skill::learning
