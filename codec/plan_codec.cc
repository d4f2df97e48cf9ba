#include "codec/plan_codec.h"

#include <algorithm>
#include <string>

#include "core/error.h"

namespace skill::codec {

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

namespace {

/// Checks that every column of `chunk` has one value per t (r: none, or one per t); returns whether it has yaw.
bool CheckColumns(const v1::TrajectoryChunk& chunk) {
  const int n = chunk.t_size();
  const auto check = [n](const char* name, int size) {
    SKILL_THROW_UNLESS(size == n, "trajectory chunk: " << size << " values of " << name << " for " << n << " of t");
  };
  check("x", chunk.x_size());
  check("y", chunk.y_size());
  check("z", chunk.z_size());
  const bool yaw = chunk.r_size() > 0;
  if (yaw) check("r", chunk.r_size());
  return yaw;
}

}  // namespace

void AppendPoints(const v1::TrajectoryChunk& chunk,
                  const google::protobuf::RepeatedPtrField<v1::TrajectorySegment>& segments,
                  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>* points) {
  const int n = chunk.t_size();
  const bool yaw = CheckColumns(chunk);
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

std::array<std::vector<double>, 3> Velocities(const v1::TrajectoryChunk& columns) {
  const int n = columns.t_size();
  SKILL_THROW_UNLESS(columns.x_size() == n && columns.y_size() == n && columns.z_size() == n,
                     "trajectory: " << columns.x_size() << ", " << columns.y_size() << " and " << columns.z_size()
                                    << " values of x, y and z for " << n << " of t");
  std::array<std::vector<double>, 3> v;
  for (std::vector<double>& axis : v) axis.resize(static_cast<std::size_t>(n));
  const double* const x[3] = {columns.x().data(), columns.y().data(), columns.z().data()};
  double* const out[3] = {v[0].data(), v[1].data(), v[2].data()};
  CentralDifferences(columns.t().data(), x, n, out);
  return v;
}

void AppendColumns(const v1::TrajectoryChunk& chunk, v1::TrajectoryChunk* all) {
  const int n = chunk.t_size();
  const bool yaw = CheckColumns(chunk);
  if (n == 0) return;
  const int before = all->t_size();
  SKILL_THROW_UNLESS(before == 0 || yaw == (all->r_size() > 0),
                     "trajectory chunk: " << (yaw ? "yaw (r) for points " : "no yaw (r) for points ") << before
                                          << ".." << before + n - 1 << " although the points before "
                                          << (yaw ? "had none" : "had it"));
  const auto append = [n](const google::protobuf::RepeatedField<double>& from,
                          google::protobuf::RepeatedField<double>* to) {
    to->Reserve(to->size() + n);
    to->Add(from.begin(), from.end());
  };
  append(chunk.t(), all->mutable_t());
  append(chunk.x(), all->mutable_x());
  append(chunk.y(), all->mutable_y());
  append(chunk.z(), all->mutable_z());
  if (yaw) append(chunk.r(), all->mutable_r());
}

void PlanAssembler::Add(const v1::PlanChunk& chunk) {
  if (chunk.has_header()) {
    SKILL_THROW_UNLESS(!have_header_, "plan stream: a second header");
    have_header_ = true;
    *plan_.mutable_header() = chunk.header();
  }
  if (!chunk.has_points()) return;
  SKILL_THROW_UNLESS(have_header_, "plan stream: points before the header");
  AppendColumns(chunk.points(), plan_.mutable_columns());
}

v1::Plan PlanAssembler::Finish() {
  SKILL_THROW_UNLESS(have_header_, "plan stream: no header");
  const v1::PlanHeader& header = plan_.header();
  const std::uint64_t received = static_cast<std::uint64_t>(plan_.columns().t_size());
  SKILL_THROW_UNLESS(header.points() == received, "plan stream: the header announced " << header.points()
                                                                                       << " points, " << received
                                                                                       << " came");
  // The segments hold every point once, in order.
  std::uint64_t next = 0;
  for (int k = 0; k < header.segments_size(); ++k) {
    const v1::TrajectorySegment& s = header.segments(k);
    SKILL_THROW_UNLESS(s.first() == next && s.last() >= s.first(),
                       "plan stream: segment " << k << " holds points " << s.first() << ".." << s.last()
                                               << ", expected from point " << next);
    next = static_cast<std::uint64_t>(s.last()) + 1;
  }
  SKILL_THROW_UNLESS(header.segments().empty() || next == received,
                     "plan stream: the segments end at point " << next - 1 << " of " << received);
  for (int k = 0; k < header.gripper_events_size(); ++k) {
    const v1::GripperEvent& e = header.gripper_events(k);
    SKILL_THROW_UNLESS(!e.has_point() || e.point() < received,
                       "plan stream: gripper event " << k << " at point " << e.point() << " of " << received);
  }
  have_header_ = false;
  return std::move(plan_);
}

std::vector<v1::PlanChunk> PlanMessages(const v1::Plan& plan, int points_per_message) {
  SKILL_THROW_UNLESS(points_per_message > 0, "plan messages: " << points_per_message << " points per message");
  const v1::TrajectoryChunk& all = plan.columns();
  const int n = all.t_size();
  const bool yaw = all.r_size() > 0;
  std::vector<v1::PlanChunk> messages;
  messages.reserve(static_cast<std::size_t>(n / points_per_message + 1));
  int begin = 0;
  do {
    v1::PlanChunk& m = messages.emplace_back();
    if (begin == 0) *m.mutable_header() = plan.header();
    const int end = std::min(n, begin + points_per_message);
    if (end > begin) {
      v1::TrajectoryChunk* c = m.mutable_points();
      const auto copy = [begin, end](const google::protobuf::RepeatedField<double>& from,
                                     google::protobuf::RepeatedField<double>* to) {
        to->Reserve(end - begin);
        to->Add(from.begin() + begin, from.begin() + end);
      };
      copy(all.t(), c->mutable_t());
      copy(all.x(), c->mutable_x());
      copy(all.y(), c->mutable_y());
      copy(all.z(), c->mutable_z());
      if (yaw) copy(all.r(), c->mutable_r());
    }
    begin = end;
  } while (begin < n);
  return messages;
}

}  // namespace skill::codec
