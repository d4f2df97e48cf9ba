// The real human-assembly recordings (tests/data/human-assembly, MIT licence, see NOTICE.md there) through
// the whole trajectory front end: read, split into pick-and-place operations, segment each operation.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "client/trajectory_io.h"
#include "learning/operations.h"
#include "learning/preprocess.h"
#include "learning/segment.h"

namespace skill {
namespace {

// Issue 15, acceptance 1. Verifies, on every one of the 20 real trials, right wrist then left wrist: no error,
// no NaN anywhere in the speed or the preprocessed trajectory, operations found (a LEGO assembly holds
// several), every operation inside the recording and in order, and every operation written out as `split --out`
// writes it (CSV, read back) segmented by Algorithm 1 exactly as the split segmented it: split and segment
// agree. Prints the counts per trial (the report of the acceptance) and requires 95% of the operations that
// move segmented into three phases. An operation whose hand never moves faster than min_motion_speed_mps (with
// the paper's 0.33 s windows, as a 30 Hz recording now gets, a simulated hand at rest peaks at 0.044 m/s) is
// refused as at rest, and counted apart: with 5-sample windows at 30 Hz the same resting hand peaked at
// 0.059 m/s and such operations were cut into phases of tracker noise.
TEST(HumanAssemblyTest, EveryTrialSplitsAndSplitAgreesWithSegment) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "human_assembly_test";
  std::filesystem::create_directories(dir);
  int total_operations = 0, total_segmented = 0, total_agree = 0, total_at_rest = 0;
  for (const char* column : {"right-wrist", "left-wrist"}) {
    std::printf("  %s:\n", column);
    for (int task = 1; task <= 5; ++task) {
      for (int human = 1; human <= 2; ++human) {
        for (int trial = 1; trial <= 2; ++trial) {
          const std::string rel = "Task" + std::to_string(task) + "/Human" + std::to_string(human) + "/trial" +
                                  std::to_string(trial) + ".txt";
          SCOPED_TRACE(rel + " " + column);
          client::ReadOptions options;
          options.format = client::ReadOptions::Format::kHumanAssembly;
          options.column = column;
          options.rate_hz = 30.0;  // not stated by the data set; a RealSense D415 streams at 30 Hz
          const learning::Trajectory tr =
              client::ReadTrajectory(std::string(SKILL_TEST_DATA_DIR) + "/human-assembly/" + rel, options);
          learning::OperationSplitParams params;
          params.segmentation.rate_hz = 30.0;
          // Camera frame: the camera's tilt differs between the two people's sessions, so no one up axis fits;
          // every pause counts (the README's worked example).
          params.up = Eigen::Vector3d::Zero();
          const learning::OperationSplit split = learning::SplitOperations(tr, params);
          ASSERT_TRUE(split.speed.allFinite());
          ASSERT_TRUE(learning::Preprocess(tr).x.allFinite());
          EXPECT_GE(split.operations.size(), 2u);
          int segmented = 0, agree = 0, at_rest = 0;
          Eigen::Index previous_end = 0;
          for (std::size_t k = 0; k < split.operations.size(); ++k) {
            const learning::Operation& op = split.operations[k];
            EXPECT_GE(op.first_sample, previous_end);
            EXPECT_LT(op.first_sample, op.last_sample);
            EXPECT_LT(op.last_sample, tr.size());
            EXPECT_LT(op.pick_pause_s[1], op.place_pause_s[0]);
            previous_end = op.first_sample;
            const std::string file = (dir / ("op" + std::to_string(k + 1) + ".csv")).string();
            client::WriteTrajectoryCsv(file, learning::OperationSamples(tr, op));
            const learning::Segmentation alone = learning::Segment(client::ReadTrajectory(file), params.segmentation);
            bool same = alone.ok == op.segmentation.ok;
            for (int p = 0; same && op.segmentation.ok && p < 3; ++p) {
              same = alone.phases[p].start_index == op.segmentation.phases[p].start_index &&
                     alone.phases[p].end_index == op.segmentation.phases[p].end_index &&
                     alone.phases[p].start_s == op.segmentation.phases[p].start_s &&
                     alone.phases[p].end_s == op.segmentation.phases[p].end_s;
            }
            EXPECT_TRUE(same) << "operation " << k + 1;
            agree += same ? 1 : 0;
            if (op.segmentation.ok) {
              ++segmented;
              EXPECT_TRUE(op.segmentation.speed.allFinite());
            } else {
              double peak = 0.0;
              learning::NormalisedSquaredSpeed(learning::OperationSamples(tr, op), params.segmentation, &peak);
              at_rest += std::sqrt(peak) < params.segmentation.min_motion_speed_mps ? 1 : 0;
            }
          }
          total_operations += static_cast<int>(split.operations.size());
          total_segmented += segmented;
          total_agree += agree;
          total_at_rest += at_rest;
          std::printf("    %s: %lld samples, %zu operations, %d segmented, %d at rest, %d segmented the same "
                      "standalone\n",
                      rel.c_str(), static_cast<long long>(tr.size()), split.operations.size(), segmented, at_rest,
                      agree);
        }
      }
    }
  }
  std::filesystem::remove_all(dir);
  std::printf("  all trials, both wrists: %d operations, %d segmented into three phases, %d refused as at rest, "
              "%d agree standalone\n",
              total_operations, total_segmented, total_at_rest, total_agree);
  EXPECT_EQ(total_agree, total_operations);
  EXPECT_GE(total_segmented, 0.95 * (total_operations - total_at_rest));
  EXPECT_LE(total_at_rest, 0.1 * total_operations);
}

}  // namespace
}  // namespace skill
