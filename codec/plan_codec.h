// A plan's one form (issue 16): the PlanTask stream's header and its points as columns (TrajectoryChunk), on the
// wire, in storage (v1::Plan) and in the readers, which decode the columns straight into their trajectories. Here:
// reading a stream into a Plan (PlanAssembler), splitting a Plan into the stream's messages (PlanMessages, which
// PlanTask and GetPlan both send), and the velocities that printers derive from the positions.
#pragma once

#include <array>
#include <vector>

#include <google/protobuf/repeated_field.h>

#include "skill/v1/service.pb.h"

namespace skill::codec {

/// Points per message of a plan's stream (PlanTask, GetPlan): 16384 points are 640 KiB (5 columns), under a sixth
/// of gRPC's default receive limit (4 MiB), so a plan (a four-operation plan at 50 Hz has 900 points without the
/// approach clearance, 1400 with it) is one message, header included: one write, one read.
constexpr int kPlanPointsPerMessage = 16384;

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

/// CentralDifferences of a whole trajectory's columns: vx, vy, vz (each columns.t_size() long). For printers.
std::array<std::vector<double>, 3> Velocities(const v1::TrajectoryChunk& columns);

/// Appends the points of `chunk` to the columns `all` (its r too when the chunk carries yaw). Throws
/// learning::LearningError naming the column and its length when the chunk's columns differ in length, or when
/// the chunk carries yaw and the points before it did not (or the other way round).
void AppendColumns(const v1::TrajectoryChunk& chunk, v1::TrajectoryChunk* all);

/// Appends the points of `chunk` to `points`, one TrajectoryPoint each (r left 0 when the chunk carries no yaw),
/// the per-point form a plan was stored in before issue 16 (Plan.points), for readers that want points (tests,
/// printers). The chunk's first point is point
/// points->size() of the whole trajectory; each point gets the operation and phase of the segment holding it (none
/// given: operation 0, PHASE_UNSPECIFIED). Velocities are the CentralDifference of the points so far. Throws
/// learning::LearningError naming the column and its length when the columns differ in length, or the point when
/// no segment holds it.
void AppendPoints(const v1::TrajectoryChunk& chunk,
                  const google::protobuf::RepeatedPtrField<v1::TrajectorySegment>& segments,
                  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>* points);

/// Reads a PlanTask (or GetPlan) stream into the Plan it is: the header, and the points of its message and of the
/// messages that follow it, as one set of columns. Add each message in order, then take the plan.
class PlanAssembler {
 public:
  /// Throws learning::LearningError for a second header, points before the header (a message with points and
  /// without a header before any header), or what AppendColumns throws.
  void Add(const v1::PlanChunk& chunk);
  /// The plan (header and points). Throws learning::LearningError when no header came, the points received
  /// differ from the header's count, the segments do not hold every point once in order, or a gripper event's
  /// point is not one of the plan's.
  v1::Plan Finish();

 private:
  bool have_header_ = false;
  v1::Plan plan_;
};

/// The stream of `plan` (PlanTask and GetPlan send the same): the header with the first `points_per_message`
/// points, then the others, that many per message. A plan without points is the header alone.
std::vector<v1::PlanChunk> PlanMessages(const v1::Plan& plan, int points_per_message = kPlanPointsPerMessage);

}  // namespace skill::codec
