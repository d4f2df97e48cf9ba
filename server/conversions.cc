#include "server/conversions.h"

#include <cmath>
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

learning::OperationYaw GripperYaws(const learning::OperationGoals& g) {
  const double pick = std::isfinite(g.pick_yaw_rad) ? g.pick_yaw_rad : g.pick.rotation_rad;
  const double place = std::isfinite(g.place_yaw_rad) ? g.place_yaw_rad : pick + g.gripper_rotation_rad;
  return {pick, place};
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

namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "the wire's doubles are little-endian, as this host's");

std::size_t VarintSize(std::uint64_t v) {
  std::size_t n = 1;
  for (; v >= 0x80; v >>= 7) ++n;
  return n;
}
char* PutVarint(char* p, std::uint64_t v) {
  for (; v >= 0x80; v >>= 7) *p++ = static_cast<char>(v | 0x80);
  *p++ = static_cast<char>(v);
  return p;
}

}  // namespace

grpc::ByteBuffer EncodePlanChunk(const v1::PlanHeader* header, const learning::Trajectory& tr,
                                 const Eigen::VectorXd& yaw, Eigen::Index begin, Eigen::Index end) {
  const std::size_t column = static_cast<std::size_t>(end - begin) * sizeof(double);
  const std::size_t points_size = kColumns * (1 + VarintSize(column) + column);
  const std::size_t header_size = header != nullptr ? header->ByteSizeLong() : 0;
  const std::size_t total =
      (header != nullptr ? 1 + VarintSize(header_size) + header_size : 0) + 1 + VarintSize(points_size) + points_size;
  grpc_slice slice = grpc_slice_malloc(total);
  char* const start = reinterpret_cast<char*>(GRPC_SLICE_START_PTR(slice));
  char* p = start;
  if (header != nullptr) {
    *p++ = 0x0a;  // field 1, length-delimited
    p = PutVarint(p, header_size);
    header->SerializeWithCachedSizesToArray(reinterpret_cast<std::uint8_t*>(p));
    p += header_size;
  }
  *p++ = 0x12;  // field 2, length-delimited
  p = PutVarint(p, points_size);
  constexpr int kFields[kColumns] = {v1::TrajectoryChunk::kTFieldNumber, v1::TrajectoryChunk::kXFieldNumber,
                                     v1::TrajectoryChunk::kYFieldNumber, v1::TrajectoryChunk::kZFieldNumber,
                                     v1::TrajectoryChunk::kRFieldNumber};
  char* columns[kColumns];
  for (int c = 0; c < kColumns; ++c) {
    *p++ = static_cast<char>((kFields[c] << 3) | 2);  // packed
    p = PutVarint(p, column);
    columns[c] = p;
    p += column;
  }
  WriteColumns(tr, yaw, begin, end, columns);
  if (p != start + total) {
    grpc_slice_unref(slice);
    Fail(StatusCode::INTERNAL, "plan encoding: wrote " + std::to_string(p - start) + " of " + std::to_string(total) +
                                   " bytes");
  }
  grpc::Slice owned(slice, grpc::Slice::STEAL_REF);
  return grpc::ByteBuffer(&owned, 1);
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
