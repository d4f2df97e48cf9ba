#include "learning/operations.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "core/angles.h"
#include "core/error.h"
#include "learning/preprocess.h"

namespace skill::learning {
namespace {

Trajectory Slice(const Trajectory& r, Eigen::Index first, Eigen::Index last) {
  const Eigen::Index n = last - first + 1;
  return Trajectory{r.t.segment(first, n), r.x.middleRows(first, n)};
}

}  // namespace

OperationSplit SplitOperations(const Trajectory& recording, const OperationSplitParams& params) {
  ValidateTrajectory(recording, 4, "recording");
  SKILL_THROW_UNLESS(params.peak_quantile > 0.5 && params.peak_quantile <= 1.0,
                     "operation split: peak quantile " << params.peak_quantile << ", must be in (0.5, 1]");
  SKILL_THROW_UNLESS(params.peak_window_s > 0.0, "operation split: peak window " << params.peak_window_s
                                                                                 << " s, must be > 0");
  OperationSplit out;
  const Eigen::Index n = recording.size();
  // The speed at the recording's own resolution (one step a sample).
  SegmentationParams speed_params = params.segmentation;
  speed_params.steps = std::max<Eigen::Index>(n, 10);
  Eigen::VectorXd v = NormalisedSquaredSpeed(recording, speed_params);
  std::vector<double> sorted(v.data(), v.data() + v.size());
  const auto q = static_cast<std::size_t>(params.peak_quantile * static_cast<double>(sorted.size() - 1));
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(q), sorted.end());
  const Eigen::VectorXd timeline = UniformTimeline(0.0, recording.duration(), v.size());
  const double step_s = timeline(1) - timeline(0);
  const double floor = params.floor_fraction * sorted[q];
  if (floor > 0.0) {
    const auto w = static_cast<Eigen::Index>(std::ceil(params.peak_window_s / step_s));
    Eigen::VectorXd local(v.size());
    for (Eigen::Index i = 0; i < v.size(); ++i) {
      const Eigen::Index lo = std::max<Eigen::Index>(0, i - w), hi = std::min<Eigen::Index>(v.size() - 1, i + w);
      local(i) = v(i) / std::max(v.segment(lo, hi - lo + 1).maxCoeff(), floor);
    }
    v = local;
  }

  // Intervals below the threshold; short excursions above it are merged into the pause around them.
  std::vector<std::pair<Eigen::Index, Eigen::Index>> low;
  for (Eigen::Index i = 0; i < v.size();) {
    if (v(i) >= speed_params.threshold) {
      ++i;
      continue;
    }
    Eigen::Index j = i;
    while (j + 1 < v.size() && v(j + 1) < speed_params.threshold) ++j;
    if (!low.empty() && static_cast<double>(i - low.back().second - 1) * step_s < params.min_motion_s) {
      low.back().second = j;
    } else {
      low.emplace_back(i, j);
    }
    i = j + 1;
  }
  // Pauses: long enough, and not the rest before the first or after the last movement.
  std::vector<std::pair<Eigen::Index, Eigen::Index>> pauses;
  for (const auto& [a, b] : low) {
    if (a == 0 || b == v.size() - 1) continue;
    if (static_cast<double>(b - a + 1) * step_s >= params.min_pause_s) pauses.emplace_back(a, b);
  }
  // Pick and place pauses are the ones at the work surface (speed steps and samples share indices here,
  // one step a sample).
  const bool by_height = params.up.norm() > 0.0;
  const Eigen::Vector3d up = by_height ? params.up.normalized() : Eigen::Vector3d::Zero();
  // A pause's height is where the hand rests in it: the mean of its slowest quarter of samples. A slow end of a
  // movement below the threshold (a carry slowed down by its descent onto the place) joins the pause it ends in,
  // and the whole stretch's mean would lie above the surface.
  // The median of those samples' heights, not their mean: the speed is taken from positions cleaned of glitches, so
  // a glitch (a jump of several centimetres, perhaps frozen for frames) can lie among the slowest samples, and in
  // a mean it lowered a pause by centimetres, so that the next place pause fell out of the contact band.
  std::vector<double> height;
  for (const auto& [a, b] : pauses) {
    std::vector<double> speeds(v.data() + a, v.data() + b + 1);
    const auto quarter = speeds.begin() + static_cast<std::ptrdiff_t>(speeds.size() / 4);
    std::nth_element(speeds.begin(), quarter, speeds.end());
    std::vector<double> heights;
    for (Eigen::Index i = a; i <= b; ++i) {
      if (v(i) <= *quarter) heights.push_back(recording.x.row(i).dot(up));
    }
    const auto middle = heights.begin() + static_cast<std::ptrdiff_t>(heights.size() / 2);
    std::nth_element(heights.begin(), middle, heights.end());
    height.push_back(*middle);
  }
  const double lowest = height.empty() ? 0.0 : *std::min_element(height.begin(), height.end());
  for (std::size_t i = 0; i < pauses.size(); ++i) {
    (!by_height || height[i] <= lowest + params.contact_band_m ? out.pauses : out.rests).push_back(pauses[i]);
  }
  out.speed = v;
  const std::size_t count = out.pauses.size() / 2;
  for (std::size_t k = 0; k < count; ++k) {
    const auto& pick = out.pauses[2 * k];
    const auto& place = out.pauses[2 * k + 1];
    Operation op{};
    op.first_sample = k == 0 ? 0 : (out.pauses[2 * k - 1].second + pick.first) / 2;
    op.last_sample = k + 1 == count ? n - 1 : (place.second + out.pauses[2 * k + 2].first) / 2;
    op.start_s = recording.t(op.first_sample) - recording.t(0);
    op.end_s = recording.t(op.last_sample) - recording.t(0);
    op.pick_pause_s[0] = timeline(pick.first);
    op.pick_pause_s[1] = timeline(pick.second);
    op.place_pause_s[0] = timeline(place.first);
    op.place_pause_s[1] = timeline(place.second);
    // Algorithm 1 on the operation's samples as they stand, exactly what segmenting them on their own gives
    // (a locally normalised speed here segmented operations that then failed standalone: split and segment
    // disagreed about the same samples).
    const Trajectory piece = Slice(recording, op.first_sample, op.last_sample);
    if (piece.size() >= 4) {
      op.segmentation = Segment(piece, params.segmentation);
    } else {
      op.segmentation.problem = "operation has fewer than 4 samples";
    }
    out.operations.push_back(std::move(op));
  }
  return out;
}

Trajectory OperationSamples(const Trajectory& recording, const Operation& operation) {
  SKILL_THROW_UNLESS(operation.first_sample >= 0 && operation.first_sample < operation.last_sample &&
                         operation.last_sample < recording.size(),
                     "operation: samples " << operation.first_sample << ".." << operation.last_sample
                                           << " do not fit a recording of " << recording.size());
  return Slice(recording, operation.first_sample, operation.last_sample);
}

RecordingOperations FindOperations(const Trajectory& recording, const OperationSplitParams& params) {
  RecordingOperations out;
  out.details = SplitOperations(recording, params);
  if (out.details.operations.size() >= 2) {
    out.split = true;
    out.operations = out.details.operations;
    return out;
  }
  Operation whole{};
  whole.first_sample = 0;
  whole.last_sample = recording.size() - 1;
  whole.start_s = 0.0;
  whole.end_s = recording.duration();
  if (out.details.operations.size() == 1) {
    const Operation& found = out.details.operations.front();
    std::copy(std::begin(found.pick_pause_s), std::end(found.pick_pause_s), std::begin(whole.pick_pause_s));
    std::copy(std::begin(found.place_pause_s), std::end(found.place_pause_s), std::begin(whole.place_pause_s));
  }
  whole.segmentation = Segment(recording, params.segmentation);
  out.operations.push_back(std::move(whole));
  return out;
}

GravityEstimate EstimateUp(const Trajectory& recording, const OperationSplitParams& params) {
  OperationSplitParams every = params;
  every.up = Eigen::Vector3d::Zero();  // every pause, whatever its height
  const OperationSplit split = SplitOperations(recording, every);
  // The positions as the segmentation sees them: single-frame glitches out, lightly smoothed.
  const Positions x = MovingAverage(StitchJumps(recording.t, RemoveGlitches(recording.x), 3.0), 4);
  GravityEstimate g;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k + 1 < split.pauses.size(); ++k) {
    const auto [a0, a1] = split.pauses[k];
    const auto [b0, b1] = split.pauses[k + 1];
    if (b0 - a1 < 3) continue;
    const Eigen::Vector3d from = x.middleRows(a0, a1 - a0 + 1).colwise().mean().transpose();
    const Eigen::Vector3d to = x.middleRows(b0, b1 - b0 + 1).colwise().mean().transpose();
    const double t0 = recording.t(a1), t1 = recording.t(b0);
    // The movement's largest deviation from the straight line between its two pauses (uniform in time).
    Eigen::Vector3d widest = Eigen::Vector3d::Zero();
    for (Eigen::Index i = a1; i <= b0; ++i) {
      const double f = (recording.t(i) - t0) / (t1 - t0);
      const Eigen::Vector3d d = x.row(i).transpose() - (from + f * (to - from));
      if (d.norm() > widest.norm()) widest = d;
    }
    sum += widest;
    ++g.movements;
  }
  if (g.movements < 2 || sum.norm() == 0.0) return g;
  g.up = sum.normalized();
  g.bulge_m = sum.norm() / g.movements;
  return g;
}

namespace {

std::string AxisName(const Eigen::Vector3d& v) {
  Eigen::Index axis = 0;
  v.cwiseAbs().maxCoeff(&axis);
  return std::string(v(axis) < 0 ? "-" : "+") + "xyz"[axis];
}

}  // namespace

std::string CheckUp(const Trajectory& recording, const Eigen::Vector3d& given, const OperationSplitParams& params,
                    double max_angle_deg) {
  if (!(given.norm() > 0.0)) return "";
  const GravityEstimate g = EstimateUp(recording, params);
  if (g.movements < 2 || g.bulge_m < 0.01) return "";  // too few movements, or too flat to tell
  const double angle = std::acos(std::clamp(g.up.dot(given.normalized()), -1.0, 1.0)) * 180.0 / core::kPi;
  if (angle <= max_angle_deg) return "";
  std::ostringstream w;
  w.precision(3);
  w << "the up direction given (" << given.x() << "," << given.y() << "," << given.z() << ") disagrees with the data's "
    << "gravity axis by " << static_cast<int>(std::lround(angle)) << " deg: its " << g.movements
    << " movements between pauses bulge (lift) towards (" << g.up.x() << "," << g.up.y() << "," << g.up.z()
    << "), about " << AxisName(g.up) << "; is the recording in the camera frame (give its up axis, or the "
    << "camera-to-base calibration)?";
  return w.str();
}

ResolvedUp ResolveUp(const Trajectory& recording, const Eigen::Vector3d& given, const OperationSplitParams& params) {
  ResolvedUp out;
  if (given.norm() > 0.0) {
    out.up = given;
    out.warning = CheckUp(recording, given, params);
    return out;
  }
  GravityEstimate g = EstimateUp(recording, params);
  std::ostringstream w;
  w.precision(3);
  // The height test needs the axis within a few degrees (a 20 degree tilt raises one side of a 30 cm table by
  // 10 cm, twice the contact band), so only clear lifts decide it: a hand carrying parts lifts them by several cm.
  if (g.movements >= 2 && g.bulge_m >= 0.02) {
    // The lifts give up within 10-20 degrees (a reach via a retreat point bulges sideways too). The pick and place
    // pauses lie on the work surface: its normal, fitted to the pauses the height test keeps (a plane through
    // their mean positions, the smallest principal axis), refines it, while they spread over the table in two
    // directions (else the lifts' estimate stands).
    Eigen::Vector3d up = g.up;
    for (int iteration = 0; iteration < 3; ++iteration) {
      OperationSplitParams by = params;
      by.up = up;
      const OperationSplit split = SplitOperations(recording, by);
      if (split.pauses.size() < 4) break;
      Eigen::MatrixXd points(static_cast<Eigen::Index>(split.pauses.size()), 3);
      for (std::size_t k = 0; k < split.pauses.size(); ++k) {
        const auto [a, b] = split.pauses[k];
        points.row(static_cast<Eigen::Index>(k)) = recording.x.middleRows(a, b - a + 1).colwise().mean();
      }
      const Eigen::MatrixXd centred = points.rowwise() - points.colwise().mean();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(centred.transpose() * centred);
      const Eigen::Vector3d spread = eig.eigenvalues();  // increasing
      if (!(spread(1) > 16.0 * spread(0))) break;      // not a plane: the pauses lie along a line
      Eigen::Vector3d normal = eig.eigenvectors().col(0);
      if (normal.dot(up) < 0.0) normal = -normal;
      if (normal.dot(g.up) < std::cos(30.0 * core::kPi / 180.0)) break;  // not the lifts' up
      up = normal;
    }
    g.up = up;
    out.up = g.up;
    out.estimated = true;
    w << "up direction not given: estimated from the data as (" << g.up.x() << "," << g.up.y() << "," << g.up.z()
      << "), about " << AxisName(g.up) << " (its " << g.movements << " movements between pauses lift by "
      << 100.0 * g.bulge_m << " cm on average); give the up axis if you know it";
  } else {
    w << "up direction not given and the data cannot tell it (" << g.movements << " movements between pauses"
      << (g.movements >= 2 ? ", too flat" : "") << "): every pause counts as a pick or place";
  }
  out.warning = w.str();
  return out;
}

}  // namespace skill::learning
