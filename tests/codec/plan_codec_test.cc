// The plan codec's reading of trajectory chunks: velocities derived from the positions, whatever the chunking.
#include "codec/plan_codec.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace skill
