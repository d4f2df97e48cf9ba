// The trajectory stream's column chunks (TrajectoryChunk, with the plan header's segments) and the one-message-per-
// point form that a stored or exported Plan keeps (TrajectoryPoint): the readers of GenerateTrajectory and PlanTask
// (skillctl, the robot agent, tests) turn the first into the second here.
#pragma once

#include <google/protobuf/repeated_field.h>

#include "skill/v1/service.pb.h"

namespace skill::codec {

/// The velocity of point i of a trajectory's n points: along an axis with positions x, the central difference
/// (x[b] - x[a]) * rate with a = max(0, i - 1), b = min(n - 1, i + 1) and rate = 1 / (t[b] - t[a]), or 0 for a
/// single point. The wire's chunks carry no velocities (TrajectoryChunk): this is how readers get them.
struct CentralDifference {
  /// Point i's neighbours and rate, from the times t(j).
  template <typename Time>
  CentralDifference(Time t, int i, int n)
      : a(i > 0 ? i - 1 : 0), b(i + 1 < n ? i + 1 : n - 1), rate(b > a ? 1.0 / (t(b) - t(a)) : 0.0) {}
  /// The velocity along the axis with positions x(j).
  template <typename Position>
  double operator()(Position x) const {
    return (x(b) - x(a)) * rate;
  }
  int a, b;
  double rate;
};

/// The velocities of n points from their columns (t, x, y, z, each n long) into v[0..2] (each n long), the same
/// doubles as CentralDifference's, in loops the compiler vectorises (v[2] holds the inner points' rates until
/// z's turn).
void CentralDifferences(const double* t, const double* const x[3], int n, double* const v[3]);

/// Appends the points of `chunk` to `points`, one TrajectoryPoint each (r left 0 when the chunk carries no yaw).
/// The chunk's first point is point points->size() of the whole trajectory; each point gets the operation and
/// phase of the segment holding it (none given: operation 0, PHASE_UNSPECIFIED). Velocities are the
/// CentralDifference of the points so far: the last one's is one-sided until the next chunk's first point comes,
/// which also recomputes it. Throws learning::LearningError naming the column and its length when the columns
/// differ in length, or the point when no segment holds it.
void AppendPoints(const v1::TrajectoryChunk& chunk,
                  const google::protobuf::RepeatedPtrField<v1::TrajectorySegment>& segments,
                  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>* points);

/// Reads a PlanTask stream into the stored form: the header's fields and the points of its message and of the
/// messages that follow it (AppendPoints with the header's segments). Add each message in order, then take the
/// plan.
class PlanAssembler {
 public:
  /// Throws learning::LearningError for a second header, points before the header (a message with points and
  /// without a header before any header), or what AppendPoints throws.
  void Add(const v1::PlanChunk& chunk);
  /// The plan with id, names, versions, goals, dt, gripper events and points. Throws learning::LearningError
  /// when no header came, or the points received differ from the header's count or its segments' extent.
  v1::Plan Finish();

 private:
  bool have_header_ = false;
  v1::PlanHeader header_;
  v1::Plan plan_;
};

}  // namespace skill::codec
