#include "server/conversions.h"

#include <cstring>
#include <string>

namespace skill::server {

using grpc::StatusCode;

learning::Phase PhaseFromProto(v1::Phase p) {
  switch (p) {
    case v1::PHASE_APPROACH_PICK: return learning::Phase::kApproachPick;
    case v1::PHASE_ARRIVE_PLACE: return learning::Phase::kArrivePlace;
    case v1::PHASE_WITHDRAW: return learning::Phase::kWithdraw;
    default: InvalidArgument("phase: " + std::to_string(static_cast<int>(p)) +
                             " is not PHASE_APPROACH_PICK, PHASE_ARRIVE_PLACE or PHASE_WITHDRAW");
  }
}

v1::Phase PhaseToProto(learning::Phase p) {
  switch (p) {
    case learning::Phase::kApproachPick: return v1::PHASE_APPROACH_PICK;
    case learning::Phase::kArrivePlace: return v1::PHASE_ARRIVE_PLACE;
    case learning::Phase::kWithdraw: return v1::PHASE_WITHDRAW;
  }
  return v1::PHASE_UNSPECIFIED;
}

void WriteColumns(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                  char* const columns[kColumns]) {
  const std::size_t bytes = static_cast<std::size_t>(end - begin) * sizeof(double);
  std::memcpy(columns[0], tr.t.data() + begin, bytes);
  for (int axis = 0; axis < 3; ++axis) std::memcpy(columns[1 + axis], tr.x.col(axis).data() + begin, bytes);
  if (columns[4] != nullptr) std::memcpy(columns[4], yaw.data() + begin, bytes);
}

void FillPoints(const learning::Trajectory& tr, const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end,
                v1::TrajectoryChunk* chunk) {
  const bool with_yaw = yaw.size() == tr.size();
  const int count = static_cast<int>(end - begin);
  google::protobuf::RepeatedField<double>* fields[kColumns] = {chunk->mutable_t(), chunk->mutable_x(),
                                                               chunk->mutable_y(), chunk->mutable_z(),
                                                               chunk->mutable_r()};
  char* columns[kColumns] = {};
  for (int c = 0; c < (with_yaw ? kColumns : kColumns - 1); ++c) {
    fields[c]->Reserve(count);
    // Left uninitialised: WriteColumns writes every value.
    columns[c] = reinterpret_cast<char*>(fields[c]->AddNAlreadyReserved(count));
  }
  WriteColumns(tr, yaw, begin, end, columns);
}

void AddSegments(const std::vector<learning::TaskSegment>& segments, const std::vector<std::uint32_t>& operation_numbers,
                 google::protobuf::RepeatedPtrField<v1::TrajectorySegment>* out) {
  Eigen::Index next = 0;
  for (const learning::TaskSegment& s : segments) {
    v1::TrajectorySegment* w = out->Add();
    w->set_operation(operation_numbers.empty() ? static_cast<std::uint32_t>(s.operation)
                                               : operation_numbers[static_cast<std::size_t>(s.operation - 1)]);
    w->set_phase(PhaseToProto(s.phase));
    w->set_first(static_cast<std::uint32_t>(next));
    w->set_last(static_cast<std::uint32_t>(s.last_row));
    next = s.last_row + 1;
  }
}

learning::Trajectory ToTrajectory(const v1::Samples& s) {
  learning::Trajectory tr;
  tr.t.resize(s.t_size());
  tr.x.resize(s.t_size(), 3);
  for (int i = 0; i < s.t_size(); ++i) {
    tr.t(i) = s.t(i);
    tr.x(i, 0) = s.x(i);
    tr.x(i, 1) = s.y(i);
    tr.x(i, 2) = s.z(i);
  }
  return tr;
}

Eigen::Vector3d UpOf(const v1::DemonstrationInfo& info) {
  if (!info.has_up()) return Eigen::Vector3d::UnitZ();
  return Eigen::Vector3d(info.up().x(), info.up().y(), info.up().z());
}

}  // namespace skill::server
