// Conversions between the wire's messages and the domain's values (internal to the server): phases, trajectory
// columns, plan segments, uploaded samples; and the listing row after a pin.
#pragma once

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "learning/skill_learner.h"
#include "server/status.h"
#include "skill/v1/service.pb.h"
#include "storage/skill_library.h"
#include "vision/goal_generalisation.h"

namespace skill::server {

/// A phase on the wire as the learner's (INVALID_ARGUMENT for any other value).
learning::Phase PhaseFromProto(v1::Phase p);
v1::Phase PhaseToProto(learning::Phase p);

// Points begin..end-1 of a trajectory into the columns of a TrajectoryChunk, in field order (t, x, y, z, r), each
// at columns[c] (by memcpy: a wire buffer's columns need not be aligned); `yaw` (one per row) fills r, or
// columns[4] is null and r is left out. No velocities: the readers derive them (TrajectoryChunk).
constexpr int kColumns = 5;
void WriteColumns(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                  char* const columns[kColumns]);

// Points begin..end-1 of a trajectory into the columns of `chunk` (empty); `yaw` (empty, or one per row) fills r.
void FillPoints(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                v1::TrajectoryChunk* chunk);

// The points of a trajectory as column chunks of at most `points_per_chunk` (FillPoints), each handed to `push`.
template <typename Push>
void StreamPoints(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, int points_per_chunk, Push push) {
  for (Eigen::Index begin = 0; begin < tr.size(); begin += points_per_chunk) {
    v1::TrajectoryChunk chunk;
    FillPoints(tr, yaw, begin, std::min<Eigen::Index>(tr.size(), begin + points_per_chunk), &chunk);
    push(std::move(chunk));
  }
}

// The plan's segments as its stream's header carries them, each point in one: a phase's first row, which repeats
// the previous phase's last (learning::TaskSegment), stays with the previous phase. `operation_numbers` (empty, or
// one per planned operation) renumbers the 1-based operations as the task's (when operations whose goals were not
// found were left out).
void AddSegments(const std::vector<learning::TaskSegment>& segments, const std::vector<std::uint32_t>& operation_numbers,
                 google::protobuf::RepeatedPtrField<v1::TrajectorySegment>* out);

/// Uploaded samples as a trajectory (t, x, y, z).
learning::Trajectory ToTrajectory(const v1::Samples& s);

// The up direction a demonstration's positions were uploaded with, +z when unset, zero when uploaded as zero (not
// known: estimated from the data when it is split, see learning::ResolveUp).
Eigen::Vector3d UpOf(const v1::DemonstrationInfo& info);

// The listing row of one name after a pin (or unpin).
template <typename Store>
storage::VersionSummary PinAndSummarise(Store& store, const v1::PinRequest& req) {
  if (req.version() == 0) {
    store.Unpin(req.name());
  } else {
    store.Pin(req.name(), req.version());
  }
  for (const storage::VersionSummary& s : store.List()) {
    if (s.name == req.name()) return s;
  }
  Fail(grpc::StatusCode::NOT_FOUND, "'" + req.name() + "' not found");
}

}  // namespace skill::server
