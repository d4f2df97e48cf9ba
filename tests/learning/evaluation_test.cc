// Tests of the paper's Tables 2-6 measures (learning/evaluation.h) and of the task composition of paper
// Algorithm 2, line 12 (every operation from P_initial, a transfer move between operations).
#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "learning/evaluation.h"
#include "learning/metrics.h"
#include "learning/quintic.h"
#include "learning/skill_learner.h"
#include "sim/demonstrator.h"
#include "tests/test_util.h"

namespace skill::learning {
namespace {

using skill::testing::MatrixNear;

const SkillModel& Learned() {
  static const SkillModel skill = [] {
    std::vector<Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(10, 1001)) demos.push_back(d.trajectory);
    return LearnSkill(demos);
  }();
  return skill;
}

TaskPoints FourOperations() {
  TaskPoints points;
  points.initial = Eigen::Vector3d(0.25, -0.25, 0.15);
  points.final_point = Eigen::Vector3d(0.25, 0.25, 0.15);
  for (int i = 0; i < 4; ++i) {
    points.operations.emplace_back(Eigen::Vector3d(0.30 + 0.01 * i, -0.14 + 0.02 * i, 0.05),
                                   Eigen::Vector3d(0.28 - 0.01 * i, 0.15 + 0.01 * i, 0.055));
  }
  return points;
}

// Verifies the default composition (paper Algorithm 2 line 12): every approach-pick starts at P_initial, the
// withdraw of every operation but the last ends back there after a transfer move, the last ends at P_final;
// and that chaining (beyond the paper) starts operations 2-4 at P_final with fewer rows.
TEST(EvaluationTest, EveryOperationStartsAtInitialUnlessChained) {
  for (double dt : {0.02, 0.0}) {
    const TaskPoints points = FourOperations();
    const TaskTrajectory task = GenerateTask(Learned(), points, dt);
    ASSERT_EQ(task.segments.size(), 12u);
    const Positions& x = task.trajectory.x;
    for (int i = 0; i < 4; ++i) {
      const TaskSegment& approach = task.segments[3 * i];
      const TaskSegment& withdraw = task.segments[3 * i + 2];
      EXPECT_TRUE(MatrixNear(x.row(approach.first_row).transpose(), points.initial, 1e-9)) << "operation " << i + 1;
      const Eigen::Vector3d end = i < 3 ? points.initial : points.final_point;
      EXPECT_LT((x.row(withdraw.last_row).transpose() - end).norm(), 1e-3) << "operation " << i + 1;
      if (i < 3) {  // the transfer passes P_final on its way
        double nearest = 1.0;
        for (Eigen::Index r = withdraw.first_row; r <= withdraw.last_row; ++r) {
          nearest = std::min(nearest, (x.row(r).transpose() - points.final_point).norm());
        }
        EXPECT_LT(nearest, 1e-3) << "operation " << i + 1;
      }
    }
    for (Eigen::Index r = 1; r < task.trajectory.size(); ++r) {
      EXPECT_GT(task.trajectory.t(r), task.trajectory.t(r - 1)) << "row " << r;
      EXPECT_LT((x.row(r) - x.row(r - 1)).norm(), 0.02) << "row " << r << " jumps";
    }
    TaskPoints chained = points;
    chained.chain_operations = true;
    const TaskTrajectory chain = GenerateTask(Learned(), chained, dt);
    EXPECT_LT(chain.trajectory.size(), task.trajectory.size());
    EXPECT_LT((chain.trajectory.x.row(chain.segments[3].first_row).transpose() - points.final_point).norm(), 1e-3);
  }
}

// Verifies that a subtask is measured over its concatenated phases: the DMP and quintic rows start and end at
// the subtask's points, the reference is the GMR means back to back, and the measures equal eq. 13-14 applied
// to those concatenations; the normalisation is (1 + cos) / 2.
TEST(EvaluationTest, SubtaskIsMeasuredOverItsConcatenatedPhases) {
  const SkillModel& skill = Learned();
  const Eigen::Vector3d from(0.25, -0.25, 0.15), pick(0.31, -0.12, 0.11), place(0.27, 0.16, 0.115),
      to(0.25, 0.25, 0.15);
  const SubtaskEvaluation e = EvaluateSubtask(skill, from, pick, place, to);
  Eigen::Index rows = 0;
  for (Phase p : kPhases) rows += skill.primitive(p).gmr.mean.rows();
  ASSERT_EQ(e.steps, rows - 2);
  ASSERT_EQ(e.dmp.rows(), e.steps);
  EXPECT_TRUE(MatrixNear(e.dmp.row(0).transpose(), from, 1e-9));
  EXPECT_LT((e.dmp.bottomRows(1).transpose() - to).norm(), 1e-3);
  EXPECT_TRUE(MatrixNear(e.quintic.row(0).transpose(), from, 1e-12));
  EXPECT_TRUE(MatrixNear(e.quintic.bottomRows(1).transpose(), to, 1e-12));
  const Positions& r0 = skill.primitive(Phase::kApproachPick).gmr.mean;
  EXPECT_TRUE(MatrixNear(e.reference.topRows(r0.rows()), r0, 0.0));
  EXPECT_DOUBLE_EQ(e.similarity, Similarity(e.dmp, e.reference));
  EXPECT_DOUBLE_EQ(e.quintic_smoothness, Smoothness(e.quintic));
  EXPECT_DOUBLE_EQ(e.reference_smoothness, Smoothness(e.reference));
  EXPECT_DOUBLE_EQ(e.normalised_similarity(), 0.5 * (1.0 + e.similarity));
  // As the paper found: the DMP resembles the demonstration more than the quintic does.
  EXPECT_GT(e.similarity, e.quintic_similarity);
  EXPECT_GT(e.similarity, 0.8);
  EXPECT_THROW(EvaluateSubtask(skill, from, pick, Eigen::Vector3d(std::nan(""), 0, 0), to), LearningError);
}

// Verifies Table 6's statistics: the mean and the sample standard deviation (n - 1).
TEST(EvaluationTest, MeanAndSampleStandardDeviation) {
  const MeanSd m = MeanAndSd({1.0, 2.0, 3.0, 4.0});
  EXPECT_DOUBLE_EQ(m.mean, 2.5);
  EXPECT_NEAR(m.sd, 1.2909944487358056, 1e-12);
  EXPECT_EQ(m.count, 4);
  EXPECT_DOUBLE_EQ(MeanAndSd({5.0}).sd, 0.0);
  EXPECT_EQ(MeanAndSd({}).count, 0);
}

}  // namespace
}  // namespace skill::learning
