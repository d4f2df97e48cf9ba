#include "learning/kmeans.h"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <random>
#include <set>
#include <string>

#include <gtest/gtest.h>

#include "tests/test_util.h"

#include "core/error.h"

namespace skill::learning {
namespace {

using skill::testing::PropertyCount;
using skill::testing::PropertySeed;
using skill::testing::MatrixNear;
using skill::testing::ExpectThrowNaming;

// Rows drawn around `centers` (one row of centers per cluster) with isotropic noise `sigma`, cluster c
// holding rows [c * per_cluster, (c + 1) * per_cluster).
Eigen::MatrixXd Blobs(const Eigen::MatrixXd& centers, int per_cluster, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  Eigen::MatrixXd data(centers.rows() * per_cluster, centers.cols());
  for (Eigen::Index c = 0; c < centers.rows(); ++c) {
    for (int i = 0; i < per_cluster; ++i) {
      for (Eigen::Index d = 0; d < centers.cols(); ++d) data(c * per_cluster + i, d) = centers(c, d) + noise(rng);
    }
  }
  return data;
}

// Verifies that k-means puts every row of each of three well-separated blobs in one cluster of its own and
// puts the centres at the blob means.
TEST(KMeansTest, RecoversWellSeparatedClusters) {
  Eigen::MatrixXd truth(3, 2);
  truth << 0.0, 0.0, 10.0, 0.0, 0.0, 10.0;
  const int per_cluster = 60;
  const Eigen::MatrixXd data = Blobs(truth, per_cluster, 0.5, 7);
  const KMeansResult result = KMeans(data, 3, 11);

  std::set<int> labels_seen;
  for (int c = 0; c < 3; ++c) {
    const int label = result.labels[static_cast<std::size_t>(c * per_cluster)];
    labels_seen.insert(label);
    Eigen::RowVector2d mean = Eigen::RowVector2d::Zero();
    for (int i = 0; i < per_cluster; ++i) {
      EXPECT_EQ(result.labels[static_cast<std::size_t>(c * per_cluster + i)], label) << "blob " << c << " row " << i;
      mean += data.row(c * per_cluster + i);
    }
    mean /= per_cluster;
    EXPECT_TRUE(MatrixNear(result.centers.row(label), mean, 1e-12)) << "blob " << c;
    EXPECT_TRUE(MatrixNear(result.centers.row(label), truth.row(c), 0.3)) << "blob " << c;
  }
  EXPECT_EQ(labels_seen.size(), 3u);

  double inertia = 0.0;
  for (Eigen::Index i = 0; i < data.rows(); ++i) {
    inertia += (data.row(i) - result.centers.row(result.labels[static_cast<std::size_t>(i)])).squaredNorm();
  }
  EXPECT_NEAR(result.inertia, inertia, 1e-9 * inertia);
  EXPECT_GE(result.iterations, 1);
}

// Verifies that the same seed gives bit-identical results.
TEST(KMeansTest, SameSeedGivesIdenticalResult) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  Eigen::MatrixXd data(200, 4);
  for (Eigen::Index i = 0; i < data.size(); ++i) data(i) = uniform(rng);
  const KMeansResult a = KMeans(data, 6, 42);
  const KMeansResult b = KMeans(data, 6, 42);
  EXPECT_EQ(a.labels, b.labels);
  EXPECT_TRUE(a.centers == b.centers);
  EXPECT_EQ(a.inertia, b.inertia);
  EXPECT_EQ(a.iterations, b.iterations);
}

// Verifies, on seeded random data sets, that a converged result is a Lloyd fixed point: every row is
// labelled with its nearest centre, every centre is the mean of its rows, and no cluster is empty.
TEST(KMeansTest, ConvergedResultIsLloydFixedPoint) {
  const std::uint64_t seed = PropertySeed(20240611u);
  std::mt19937_64 rng(seed);
  for (int trial = 0; trial < PropertyCount(20); ++trial) {
    const int n = 20 + static_cast<int>(rng() % 200);
    const int dims = 1 + static_cast<int>(rng() % 5);
    const int k = 1 + static_cast<int>(rng() % 8);
    Eigen::MatrixXd data(n, dims);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (Eigen::Index i = 0; i < data.size(); ++i) data(i) = normal(rng) + 4.0 * static_cast<double>(rng() % 3);
    const KMeansResult result = KMeans(data, k, rng(), 1000);
    SCOPED_TRACE(::testing::Message() << "seed " << seed << " trial " << trial << " n " << n << " dims " << dims
                                      << " k " << k);
    ASSERT_LT(result.iterations, 1000);
    ASSERT_EQ(result.centers.rows(), k);
    std::vector<int> counts(static_cast<std::size_t>(k), 0);
    Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(k, dims);
    for (int i = 0; i < n; ++i) {
      const int label = result.labels[static_cast<std::size_t>(i)];
      ASSERT_GE(label, 0);
      ASSERT_LT(label, k);
      ++counts[static_cast<std::size_t>(label)];
      sums.row(label) += data.row(i);
      const double own = (data.row(i) - result.centers.row(label)).squaredNorm();
      for (int j = 0; j < k; ++j) {
        EXPECT_LE(own, (data.row(i) - result.centers.row(j)).squaredNorm() + 1e-12) << "row " << i << " centre " << j;
      }
    }
    for (int j = 0; j < k; ++j) {
      ASSERT_GT(counts[static_cast<std::size_t>(j)], 0) << "cluster " << j << " is empty";
      EXPECT_TRUE(MatrixNear(result.centers.row(j), sums.row(j) / counts[static_cast<std::size_t>(j)], 1e-9));
    }
  }
}

// Verifies that with duplicated rows (fewer distinct points than clusters would like) every cluster still
// keeps a row and nothing becomes NaN, and that k = N puts every distinct row in its own cluster.
TEST(KMeansTest, DuplicatesAndOneRowPerCluster) {
  Eigen::MatrixXd duplicates(6, 2);
  duplicates << 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 5, 5;
  const KMeansResult few = KMeans(duplicates, 3, 5);
  EXPECT_TRUE(few.centers.allFinite());
  EXPECT_EQ(std::set<int>(few.labels.begin(), few.labels.end()).size(), 3u);

  Eigen::MatrixXd distinct(4, 1);
  distinct << 0.0, 1.0, 2.0, 3.0;
  const KMeansResult each = KMeans(distinct, 4, 9);
  EXPECT_EQ(std::set<int>(each.labels.begin(), each.labels.end()).size(), 4u);
  EXPECT_EQ(each.inertia, 0.0);
}

// Verifies that invalid input throws LearningError naming the offending value.
TEST(KMeansTest, RejectsBadInput) {
  const Eigen::MatrixXd data = Eigen::MatrixXd::Random(5, 2);
  ExpectThrowNaming([&] { KMeans(data, 0, 1); }, "got 0");
  ExpectThrowNaming([&] { KMeans(data, 6, 1); }, "k = 6 exceeds the number of rows N = 5");
  ExpectThrowNaming([&] { KMeans(data, 2, 1, -1); }, "max_iterations must be >= 0, got -1");
  ExpectThrowNaming([&] { KMeans(Eigen::MatrixXd(3, 0), 1, 1); }, "0 columns");
  Eigen::MatrixXd bad = data;
  bad(3, 1) = std::nan("");
  ExpectThrowNaming([&] { KMeans(bad, 2, 1); }, "row 3 column 1 is not finite");
}

}  // namespace
}  // namespace skill::learning
