// The real human-assembly recordings (tests/data/human-assembly, MIT licence, see NOTICE.md there) through
// the whole trajectory front end: read, split into pick-and-place operations, segment each operation.
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "client/trajectory_io.h"
#include "learning/operations.h"
#include "learning/preprocess.h"
#include "learning/segment.h"

namespace skill {
namespace {

// Verifies, on every one of the 20 real trials: no error, no NaN anywhere in the speed or the
// preprocessed trajectory, operations found (a LEGO assembly holds several), every operation inside the
// recording and in order, and at least one operation per trial segmented into its three phases.
TEST(HumanAssemblyTest, EveryTrialSplitsIntoOperations) {
  int total_operations = 0, total_segmented = 0;
  for (int task = 1; task <= 5; ++task) {
    for (int human = 1; human <= 2; ++human) {
      for (int trial = 1; trial <= 2; ++trial) {
        const std::string rel = "Task" + std::to_string(task) + "/Human" + std::to_string(human) + "/trial" +
                                std::to_string(trial) + ".txt";
        SCOPED_TRACE(rel);
        client::ReadOptions options;
        options.format = client::ReadOptions::Format::kHumanAssembly;
        options.column = "right-wrist";
        options.rate_hz = 30.0;  // not stated by the data set; a RealSense D415 streams at 30 Hz
        const learning::Trajectory tr =
            client::ReadTrajectory(std::string(SKILL_TEST_DATA_DIR) + "/human-assembly/" + rel, options);
        learning::OperationSplitParams params;
        params.up = Eigen::Vector3d::Zero();  // camera frame: no known up direction
        const learning::OperationSplit split = learning::SplitOperations(tr, params);
        ASSERT_TRUE(split.speed.allFinite());
        ASSERT_TRUE(learning::Preprocess(tr).x.allFinite());
        EXPECT_GE(split.operations.size(), 2u);
        int segmented = 0;
        Eigen::Index previous_end = 0;
        for (const learning::Operation& op : split.operations) {
          EXPECT_GE(op.first_sample, previous_end);
          EXPECT_LT(op.first_sample, op.last_sample);
          EXPECT_LT(op.last_sample, tr.size());
          EXPECT_LT(op.pick_pause_s[1], op.place_pause_s[0]);
          previous_end = op.first_sample;
          if (op.segmentation.ok) {
            ++segmented;
            EXPECT_TRUE(op.segmentation.speed.allFinite());
          }
        }
        EXPECT_GE(segmented, 1);
        total_operations += static_cast<int>(split.operations.size());
        total_segmented += segmented;
        std::printf("  %s: %lld samples, %zu operations, %d segmented\n", rel.c_str(),
                    static_cast<long long>(tr.size()), split.operations.size(), segmented);
      }
    }
  }
  std::printf("  all trials: %d operations, %d segmented into three phases\n", total_operations, total_segmented);
}

}  // namespace
}  // namespace skill
