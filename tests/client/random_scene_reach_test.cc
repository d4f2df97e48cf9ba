// Verifies that the cell's random scenes (sim::RandomScene, the layouts of the main job's --random runs) give
// plans the arm can follow: every point of the whole task's trajectory, planned from the scene's true goals with
// the skill the main job learns (seed 1), has an inverse kinematics solution on the left elbow branch within
// every joint range, for the plan as given or turned by the robot agent's quarter turns (client/robot_agent:
// square pegs and holes grasp and seat the same a quarter turn on). The layouts' leg rule (sim::Workspace::
// leg_j1_margin_rad) is what keeps the skill's paths between far-apart points inside J1's range.
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "client/robot_agent/execution.h"
#include "learning/camera.h"
#include "learning/scara.h"
#include "learning/skill_learner.h"
#include "learning/vsl.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"

namespace skill {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// The first point of the plan (tool yaw turned by `quarter` quarter turns) with no left-branch solution within
// the joint ranges, as "point i: reason"; empty if every point has one. R follows the previous point's R.
std::string FirstUnreachable(const learning::TaskTrajectory& task, const Eigen::VectorXd& yaw, int quarter,
                             const learning::ScaraLimits& limits, double* max_abs_j1) {
  double r_near = 0.0;
  for (Eigen::Index i = 0; i < task.trajectory.size(); ++i) {
    const learning::ToolPose pose{task.trajectory.x(i, 0), task.trajectory.x(i, 1), task.trajectory.x(i, 2),
                                  yaw(i) + quarter * 0.5 * kPi};
    const learning::IkSolution ik = learning::InverseKinematics(pose, learning::Elbow::kLeft, limits, r_near);
    if (!ik.ok()) return "point " + std::to_string(i) + ": " + ik.reason;
    *max_abs_j1 = std::max(*max_abs_j1, std::abs(ik.joints.j1));
    r_near = ik.joints.r;
  }
  return "";
}

TEST(RandomSceneReachTest, VerifiesThatEveryRandomScenesPlanIsReachableOnTheLeftBranch) {
  std::vector<learning::Trajectory> demos;
  for (const auto& d : sim::SimulateDemonstrations(10, 1)) demos.push_back(d.trajectory);
  const learning::SkillModel skill = learning::LearnSkill(demos);
  const learning::GoalLearningParams params;
  const sim::Workspace workspace;
  ASSERT_EQ(workspace.initial_home, params.initial_point.head<2>());  // the layouts' legs start where plans do
  ASSERT_EQ(workspace.final_home, params.final_point.head<2>());
  const learning::CameraCalibration calibration = learning::TopDownKinectCalibration();
  const learning::ScaraLimits limits;
  constexpr std::uint64_t kFirst = 1000, kScenes = 2000;
  int turned = 0;
  double max_abs_j1 = 0.0;
  for (std::uint64_t seed = kFirst; seed < kFirst + kScenes; ++seed) {
    const sim::CellScene scene = sim::RandomScene(seed);
    const sim::SceneTruth truth = sim::ComputeTruth(scene, calibration);
    learning::TaskPoints points;
    points.initial = params.initial_point;
    points.final_point = params.final_point;
    points.approach_clearance_m = params.approach_clearance_m;
    std::vector<learning::OperationYaw> yaws;
    for (const sim::OperationTruth& op : truth.operations) {
      points.operations.emplace_back(op.pick_point, op.place_point);
      yaws.push_back({op.pick_yaw, op.place_yaw});
    }
    const learning::TaskTrajectory task = learning::GenerateTask(skill, points, 0.02);
    const Eigen::VectorXd yaw = learning::ToolYawProfile(task, yaws);
    std::string first;
    bool reachable = false;
    for (int quarter : robot_agent::kQuarterTurns) {
      const std::string why = FirstUnreachable(task, yaw, quarter, limits, &max_abs_j1);
      if (why.empty()) {
        reachable = true;
        turned += quarter != 0;
        break;
      }
      if (first.empty()) first = why;
    }
    EXPECT_TRUE(reachable) << "random scene " << seed << ": " << first;
  }
  std::printf("%llu random scenes: every plan reachable on the left branch (%d after a quarter turn), max |J1| "
              "%.2f deg\n",
              static_cast<unsigned long long>(kScenes), turned, max_abs_j1 / kDeg);
}

}  // namespace
}  // namespace skill
