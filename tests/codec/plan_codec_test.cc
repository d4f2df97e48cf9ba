// The plan codec: a plan's stream read into the stored form and split back into the same messages (issue 16: one
// form on the wire and in storage), and velocities derived from the positions, whatever the chunking.
#include "codec/plan_codec.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

namespace skill {
namespace {

// Seven points with unequal steps (a phase's last step is shorter) moving on all three axes.
struct Columns {
  std::vector<double> t{0.0, 0.02, 0.04, 0.05, 0.07, 0.09, 0.11};
  std::vector<double> x{0.30, 0.31, 0.33, 0.34, 0.37, 0.37, 0.36};
  std::vector<double> y{-0.1, -0.1, -0.09, -0.07, -0.06, -0.06, -0.06};
  std::vector<double> z{0.20, 0.19, 0.17, 0.16, 0.16, 0.15, 0.15};
};

v1::TrajectoryChunk Slice(const Columns& c, int begin, int end) {
  v1::TrajectoryChunk chunk;
  for (int i = begin; i < end; ++i) {
    chunk.add_t(c.t[i]);
    chunk.add_x(c.x[i]);
    chunk.add_y(c.y[i]);
    chunk.add_z(c.z[i]);
  }
  return chunk;
}

google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> Read(const Columns& c, const std::vector<int>& cuts) {
  google::protobuf::RepeatedPtrField<v1::TrajectorySegment> no_segments;
  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> points;
  int begin = 0;
  for (int end : cuts) {
    codec::AppendPoints(Slice(c, begin, end), no_segments, &points);
    begin = end;
  }
  return points;
}

TEST(PlanCodec, VelocitiesAreCentralDifferencesWhateverTheChunks) {
  // Verifies that AppendPoints gives every point the central difference of its neighbours' positions (one-sided
  // at the ends), the same doubles whether the points came in one chunk or in several (a chunk's last point is
  // recomputed when the next chunk brings its neighbour), and including an empty chunk.
  const Columns c;
  const auto whole = Read(c, {7});
  ASSERT_EQ(whole.size(), 7);
  const int n = 7;
  for (int i = 0; i < n; ++i) {
    const int a = i > 0 ? i - 1 : 0, b = i < n - 1 ? i + 1 : n - 1;
    const double dt = c.t[b] - c.t[a];
    EXPECT_NEAR(whole.Get(i).velocity().x(), (c.x[b] - c.x[a]) / dt, 1e-12) << i;
    EXPECT_NEAR(whole.Get(i).velocity().y(), (c.y[b] - c.y[a]) / dt, 1e-12) << i;
    EXPECT_NEAR(whole.Get(i).velocity().z(), (c.z[b] - c.z[a]) / dt, 1e-12) << i;
    EXPECT_EQ(whole.Get(i).position().x(), c.x[i]);
    EXPECT_EQ(whole.Get(i).t(), c.t[i]);
  }
  EXPECT_NE(whole.Get(3).velocity().y(), 0.0);

  for (const std::vector<int>& cuts : {std::vector<int>{3, 4, 7}, {1, 2, 3, 4, 5, 6, 7}, {6, 6, 7}, {2, 7}}) {
    const auto chunked = Read(c, cuts);
    ASSERT_EQ(chunked.size(), n);
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(chunked.Get(i).velocity().x(), whole.Get(i).velocity().x()) << i << " of chunks ending " << cuts[0];
      EXPECT_EQ(chunked.Get(i).velocity().y(), whole.Get(i).velocity().y()) << i;
      EXPECT_EQ(chunked.Get(i).velocity().z(), whole.Get(i).velocity().z()) << i;
    }
  }
}

TEST(PlanCodec, ColumnVelocitiesAreAppendPointsDoubles) {
  // Verifies that CentralDifferences on columns gives exactly the doubles AppendPoints gives, for 1, 2 and 7
  // points.
  const Columns c;
  for (int n : {1, 2, 7}) {
    const auto points = Read(c, {n});
    std::vector<double> vx(n), vy(n), vz(n);
    const double* const x[3] = {c.x.data(), c.y.data(), c.z.data()};
    double* const v[3] = {vx.data(), vy.data(), vz.data()};
    codec::CentralDifferences(c.t.data(), x, n, v);
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(vx[i], points.Get(i).velocity().x()) << i << " of " << n;
      EXPECT_EQ(vy[i], points.Get(i).velocity().y()) << i << " of " << n;
      EXPECT_EQ(vz[i], points.Get(i).velocity().z()) << i << " of " << n;
    }
  }
}

TEST(PlanCodec, OnePointIsAtRest) {
  // Verifies that a trajectory of one point gets velocity 0 (no neighbour to difference), not NaN.
  const Columns c;
  const auto one = Read(c, {1});
  ASSERT_EQ(one.size(), 1);
  EXPECT_EQ(one.Get(0).velocity().x(), 0.0);
  EXPECT_EQ(one.Get(0).velocity().z(), 0.0);
}

TEST(PlanCodec, ColumnsOfUnequalLengthAreRefusedNamingTheColumn) {
  // Verifies that a chunk whose z column is short is refused with a message naming z and both lengths.
  const Columns c;
  v1::TrajectoryChunk chunk = Slice(c, 0, 4);
  chunk.mutable_z()->RemoveLast();
  google::protobuf::RepeatedPtrField<v1::TrajectorySegment> no_segments;
  google::protobuf::RepeatedPtrField<v1::TrajectoryPoint> points;
  try {
    codec::AppendPoints(chunk, no_segments, &points);
    FAIL() << "accepted a short z column";
  } catch (const std::exception& e) {
    EXPECT_STREQ(e.what(), "trajectory chunk: 3 values of z for 4 of t");
  }
}

// A plan of n points with distinct seeded values, yaw, three segments per operation of `per_operation` points and
// two gripper events per operation, each at its point.
v1::Plan SeededPlan(int n, int per_operation, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  v1::Plan plan;
  v1::PlanHeader& h = *plan.mutable_header();
  h.set_plan_id("p-" + std::to_string(seed));
  h.set_task("pegs");
  h.set_dt(0.001);
  h.set_points(static_cast<std::uint32_t>(n));
  v1::TrajectoryChunk& c = *plan.mutable_columns();
  for (int i = 0; i < n; ++i) {
    c.add_t(0.001 * i + 1e-12 * u(rng));
    c.add_x(u(rng));
    c.add_y(u(rng));
    c.add_z(u(rng));
    c.add_r(u(rng));
  }
  const v1::Phase phases[3] = {v1::PHASE_APPROACH_PICK, v1::PHASE_ARRIVE_PLACE, v1::PHASE_WITHDRAW};
  for (int first = 0, k = 0; first < n; ++k) {
    const int last = std::min(n - 1, first + per_operation / 3 - 1 + (k % 3 == 2 ? per_operation % 3 : 0));
    v1::TrajectorySegment* s = h.add_segments();
    s->set_operation(static_cast<std::uint32_t>(k / 3 + 1));
    s->set_phase(phases[k % 3]);
    s->set_first(static_cast<std::uint32_t>(first));
    s->set_last(static_cast<std::uint32_t>(last));
    if (k % 3 < 2) {
      v1::GripperEvent* e = h.add_gripper_events();
      e->set_t(c.t(last));
      e->set_action(k % 3 == 0 ? v1::GRIPPER_CLOSE : v1::GRIPPER_OPEN);
      e->set_operation(s->operation());
      e->set_point(static_cast<std::uint32_t>(last));
    }
    first = last + 1;
  }
  if (n == 0) plan.clear_columns();  // a plan without points has none (as read from its stream)
  return plan;
}

TEST(PlanCodec, AStreamReadIntoAPlanSplitsBackIntoTheSameMessagesByteForByte) {
  // Verifies that PlanMessages splits a plan as PlanTask streams it (the header with the first 16384 points, then
  // 16384 per message; a plan without points: the header alone), that PlanAssembler reads those messages into
  // the very plan (its bytes), and that splitting the plan read gives the same messages' bytes again: a stored
  // plan streamed by GetPlan is what PlanTask sent.
  for (const int n : {0, 1, 1376, 16384, 16385, 54821}) {
    SCOPED_TRACE(n);
    const v1::Plan plan = SeededPlan(n, 1200, static_cast<std::uint64_t>(n) + 7);
    const std::vector<v1::PlanChunk> messages = codec::PlanMessages(plan);
    ASSERT_EQ(messages.size(), static_cast<std::size_t>(n == 0 ? 1 : (n + 16383) / 16384));
    EXPECT_TRUE(messages[0].has_header());
    EXPECT_EQ(messages[0].points().t_size(), std::min(n, 16384));
    codec::PlanAssembler assembler;
    for (const v1::PlanChunk& m : messages) {
      EXPECT_LT(m.ByteSizeLong(), 4u << 20) << "within gRPC's default receive limit";
      assembler.Add(m);
    }
    const v1::Plan read = assembler.Finish();
    EXPECT_EQ(read.SerializeAsString(), plan.SerializeAsString());
    const std::vector<v1::PlanChunk> again = codec::PlanMessages(read);
    ASSERT_EQ(again.size(), messages.size());
    for (std::size_t k = 0; k < messages.size(); ++k) {
      EXPECT_EQ(again[k].SerializeAsString(), messages[k].SerializeAsString()) << "message " << k;
    }
  }
}

// The message of PlanAssembler's first refusal of `messages`, or "" when it reads them.
std::string Refusal(const std::vector<v1::PlanChunk>& messages) {
  try {
    codec::PlanAssembler assembler;
    for (const v1::PlanChunk& m : messages) assembler.Add(m);
    assembler.Finish();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(PlanCodec, AMalformedStreamIsRefusedNamingWhatIsWrong) {
  // Verifies the stream checks: the count, segments that skip or overlap points, an event off the points, yaw in
  // some chunks only, a second header, points before the header.
  const v1::Plan plan = SeededPlan(100, 30, 3);
  const std::vector<v1::PlanChunk> good = codec::PlanMessages(plan, 40);
  ASSERT_EQ(good.size(), 3u);
  EXPECT_EQ(Refusal(good), "");
  auto changed = [&](auto edit) {
    std::vector<v1::PlanChunk> m = good;
    edit(m);
    return Refusal(m);
  };
  EXPECT_EQ(changed([](auto& m) { m[0].mutable_header()->set_points(101); }),
            "plan stream: the header announced 101 points, 100 came");
  EXPECT_EQ(changed([](auto& m) { m[0].mutable_header()->mutable_segments(1)->set_first(11); }),
            "plan stream: segment 1 holds points 11..19, expected from point 10");
  EXPECT_EQ(changed([](auto& m) { m[0].mutable_header()->mutable_segments()->RemoveLast(); }),
            "plan stream: the segments end at point 89 of 100");
  EXPECT_EQ(changed([](auto& m) { m[0].mutable_header()->mutable_gripper_events(0)->set_point(100); }),
            "plan stream: gripper event 0 at point 100 of 100");
  EXPECT_EQ(changed([](auto& m) { m[1].mutable_points()->clear_r(); }),
            "trajectory chunk: no yaw (r) for points 40..79 although the points before had it");
  EXPECT_EQ(changed([](auto& m) { *m[1].mutable_header() = m[0].header(); }), "plan stream: a second header");
  EXPECT_EQ(changed([](auto& m) { m.erase(m.begin()); }), "plan stream: points before the header");
  EXPECT_EQ(changed([](auto& m) { m[2].mutable_points()->mutable_y()->RemoveLast(); }),
            "trajectory chunk: 19 values of y for 20 of t");
}

TEST(PlanCodec, PrintedVelocitiesAreTheCentralDifferences) {
  // Verifies that Velocities (what skillctl prints) gives CentralDifference's doubles for every point.
  const Columns c;
  const v1::TrajectoryChunk chunk = Slice(c, 0, 7);
  const auto v = codec::Velocities(chunk);
  const auto time = [&c](int j) { return c.t[j]; };
  for (int i = 0; i < 7; ++i) {
    const codec::CentralDifference d(time, i, 7);
    EXPECT_EQ(v[0][i], d([&c](int j) { return c.x[j]; })) << i;
    EXPECT_EQ(v[1][i], d([&c](int j) { return c.y[j]; })) << i;
    EXPECT_EQ(v[2][i], d([&c](int j) { return c.z[j]; })) << i;
  }
}

}  // namespace
}  // namespace skill
