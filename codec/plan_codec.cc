#include "codec/plan_codec.h"

#include <string>

#include "core/error.h"

namespace skill::codec {

void AppendPoints(const v1::TrajectoryChunk& chunk,
                  const google::protobuf::RepeatedPtrField<v1::TrajectorySegment>& segments,
                  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>* points) {
  const int n = chunk.t_size();
  const auto check = [n](const char* name, int size) {
    SKILL_THROW_UNLESS(size == n, "trajectory chunk: " << size << " values of " << name << " for " << n << " of t");
  };
  check("x", chunk.x_size());
  check("y", chunk.y_size());
  check("z", chunk.z_size());
  const bool yaw = chunk.r_size() > 0;
  if (yaw) check("r", chunk.r_size());
  const std::uint64_t first = static_cast<std::uint64_t>(points->size());
  points->Reserve(points->size() + n);
  int segment = 0;
  for (int k = 0; k < n; ++k) {
    const std::uint64_t index = first + static_cast<std::uint64_t>(k);
    v1::TrajectoryPoint* p = points->Add();
    p->set_t(chunk.t(k));
    v1::Vector3* position = p->mutable_position();
    position->set_x(chunk.x(k));
    position->set_y(chunk.y(k));
    position->set_z(chunk.z(k));
    if (yaw) p->set_r(chunk.r(k));
    if (segments.empty()) continue;
    while (segment < segments.size() && segments.Get(segment).last() < index) ++segment;
    SKILL_THROW_UNLESS(segment < segments.size() && segments.Get(segment).first() <= index,
                       "trajectory chunk: point " << index << " lies in no segment");
    p->set_operation(segments.Get(segment).operation());
    p->set_phase(segments.Get(segment).phase());
  }
  // The velocities of the new points and of the one before them, which had no next point until now.
  const int total = points->size();
  const auto time = [points](int j) { return points->Get(j).t(); };
  const auto px = [points](int j) { return points->Get(j).position().x(); };
  const auto py = [points](int j) { return points->Get(j).position().y(); };
  const auto pz = [points](int j) { return points->Get(j).position().z(); };
  for (int i = first > 0 ? static_cast<int>(first) - 1 : 0; i < total; ++i) {
    const CentralDifference d(time, i, total);
    v1::Vector3* velocity = points->Mutable(i)->mutable_velocity();
    velocity->set_x(d(px));
    velocity->set_y(d(py));
    velocity->set_z(d(pz));
  }
}

void CentralDifferences(const double* t, const double* const x[3], int n, double* const v[3]) {
  if (n <= 0) return;
  const auto time = [t](int j) { return t[j]; };
  const CentralDifference first(time, 0, n), last(time, n - 1, n);
  double* rate = v[2];
  for (int i = 1; i + 1 < n; ++i) rate[i] = 1.0 / (t[i + 1] - t[i - 1]);
  for (int axis = 0; axis < 3; ++axis) {  // z last: its velocities overwrite the rates, each after its last use
    const double* p = x[axis];
    double* out = v[axis];
    for (int i = 1; i + 1 < n; ++i) out[i] = (p[i + 1] - p[i - 1]) * rate[i];
    const auto position = [p](int j) { return p[j]; };
    out[0] = first(position);
    out[n - 1] = last(position);
  }
}

void PlanAssembler::Add(const v1::PlanChunk& chunk) {
  if (chunk.has_header()) {
    SKILL_THROW_UNLESS(!have_header_, "plan stream: a second header");
    have_header_ = true;
    header_ = chunk.header();
  }
  if (!chunk.has_points()) return;
  SKILL_THROW_UNLESS(have_header_, "plan stream: points before the header");
  AppendPoints(chunk.points(), header_.segments(), plan_.mutable_points());
}

v1::Plan PlanAssembler::Finish() {
  SKILL_THROW_UNLESS(have_header_, "plan stream: no header");
  const std::uint64_t received = static_cast<std::uint64_t>(plan_.points_size());
  SKILL_THROW_UNLESS(header_.points() == received, "plan stream: the header announced " << header_.points()
                                                                                       << " points, " << received
                                                                                       << " came");
  if (!header_.segments().empty()) {
    const v1::TrajectorySegment& last = header_.segments(header_.segments_size() - 1);
    SKILL_THROW_UNLESS(static_cast<std::uint64_t>(last.last()) + 1 == received,
                       "plan stream: the segments end at point " << last.last() << " of " << received);
  }
  plan_.set_id(header_.plan_id());
  plan_.set_task(header_.task());
  plan_.set_task_version(header_.task_version());
  plan_.set_skill(header_.skill());
  plan_.set_skill_version(header_.skill_version());
  *plan_.mutable_goals() = header_.goals();
  plan_.set_dt(header_.dt());
  *plan_.mutable_gripper_events() = header_.gripper_events();
  plan_.set_robot_model(header_.robot_model());
  *plan_.mutable_arm_checks() = header_.arm_checks();
  return std::move(plan_);
}

}  // namespace skill::codec
