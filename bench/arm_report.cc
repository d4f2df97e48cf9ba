// arm-report: do the plans of learned skills fit the arm? (issue 14, acceptance 3: a fast kinematic test.)
//
// For each skill seed: the skill learned from that seed's 10 simulated demonstrations; for each of --scenes
// seeded random layouts (sim::RandomScene: reachable, non-overlapping goals), the whole task planned from the
// layout's true goals (learning::GenerateTask, the cell's homes and clearance, the tool yaw profile), then the
// robot agent's own pre-motion checks (robot_agent::PrepareExecution, as robot-agent runs them at the
// controller's 500 Hz with --limit-fraction) of every operation alone, on the elbow branches and quarter turns
// the agent tries. Prints per seed how many operations pass, the reasons of those that do not (by kind: joint
// range, slow-down, ...), and with --verbose each failing operation's message. No physics: seconds, not hours.
// The agent's checks (at 500 Hz, every stream built) take ~90% of the time, ~45 ms of CPU per scene against
// ~0.3 ms for the planner's: --agent-every N runs them on every Nth scene only (the planner's on every scene),
// for the 2000-scene runs of acceptance 3.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/angles.h"
#include "client/robot_agent/execution.h"
#include "client/robot_agent/plan.h"
#include "robot/arm_check.h"
#include "vision/camera.h"
#include "robot/scara.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"

namespace {

using namespace skill;

constexpr double kQuarter = 0.5 * core::kPi;

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::llround(q * static_cast<double>(v.size() - 1)))];
}

// A short class of a refusal, for the tally.
std::string Kind(const std::string& message) {
  if (message.find("slowed down") != std::string::npos) return "needs more slow-down than allowed";
  if (message.find("J1 = ") != std::string::npos) return "J1 range";
  if (message.find("J2 = ") != std::string::npos) return "J2 range or branch";
  if (message.find("R = ") != std::string::npos) return "R range";
  if (message.find("Z = ") != std::string::npos) return "Z range";
  if (message.find("unreachable") != std::string::npos) return "unreachable";
  if (message.find("jumps off the path") != std::string::npos) return "jump";
  if (message.find("leaves the planned path") != std::string::npos || message.find("discontinu") != std::string::npos)
    return "discontinuity";
  return "other";
}

struct Attempt {
  bool ok = false;
  learning::Elbow elbow = learning::Elbow::kLeft;
  double slowdown = 1.0;
  std::string why;  // the first refusal's message
};

// The agent's checks of `plan` starting at rest at its first point: each elbow, each quarter turn.
Attempt Check(const robot_agent::TaskPlan& plan, const robot_agent::ExecutionOptions& base,
              const std::vector<learning::Elbow>& elbows) {
  Attempt a;
  for (learning::Elbow elbow : elbows) {
    robot_agent::ExecutionOptions eo = base;
    eo.elbow = elbow;
    for (int quarter : robot_agent::kQuarterTurns) {
      robot_agent::TaskPlan turned = plan;
      turned.tool.pose.col(3).array() += quarter * kQuarter;
      const learning::IkSolution ik = learning::InverseKinematics(
          {turned.tool.pose(0, 0), turned.tool.pose(0, 1), turned.tool.pose(0, 2), turned.tool.pose(0, 3)}, elbow,
          eo.limits);
      try {
        const robot_agent::PreparedExecution ex = robot_agent::PrepareExecution(turned, ik.joints, eo);
        a.ok = true;
        a.elbow = elbow;
        a.slowdown = ex.slowdown;
        return a;
      } catch (const robot_agent::PlanError& e) {
        if (a.why.empty()) a.why = std::string(learning::ElbowName(elbow)) + " elbow: " + e.what();
        if (std::string(e.what()).find(": R = ") == std::string::npos) break;  // turning would not help
      }
    }
  }
  return a;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"arm-report: the agent's pre-motion checks of learned skills' plans over random scenes"};
  std::vector<std::uint64_t> seeds{1, 77};
  std::uint64_t scenes = 100, first_scene = 5000, agent_every = 1;
  double limit_fraction = 0.5, max_slowdown = 5.0, dt = 0.02;
  bool verbose = false, whole = false, uniform = false, raw = false;
  app.add_option("--seeds", seeds, "skill seeds (demonstrations of sim::SimulateDemonstrations(10, seed))")->delimiter(',');
  app.add_option("--scenes", scenes, "random scenes per seed")->capture_default_str();
  app.add_option("--first-scene", first_scene, "the first scene's seed")->capture_default_str();
  app.add_option("--agent-every", agent_every,
                 "run the agent's checks (at the controller's rate, ~90% of the time) on every Nth scene only; the "
                 "planner's check runs on every scene")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--limit-fraction", limit_fraction, "the agent's --limit-fraction (0.5 physics, 1 kinematic)")
      ->capture_default_str();
  app.add_option("--max-slowdown", max_slowdown, "the agent's --max-slowdown")->capture_default_str();
  app.add_option("--dt", dt, "plan resolution, s")->capture_default_str();
  app.add_flag("--whole", whole, "also check each whole plan on one elbow, as robot-agent did before issue 14");
  app.add_flag("--uniform", uniform, "slow stretches down uniformly, as robot-agent did before issue 14");
  app.add_flag("--raw", raw, "skip the planner's arm check and shaping (the plans as before issue 14)");
  app.add_flag("--verbose", verbose, "print every failing operation");
  CLI11_PARSE(app, argc, argv);

  const learning::GoalLearningParams homes;
  const learning::CameraCalibration calibration = sim::TopDownKinectCalibration();
  robot_agent::ExecutionOptions eo;
  eo.limit_fraction = limit_fraction;
  eo.max_slowdown = max_slowdown;
  eo.local_retiming = !uniform;
  learning::RobotProfile profile = learning::RobotProfileForModel("zarm-2140");
  profile.limit_fraction = limit_fraction;
  profile.max_slowdown = max_slowdown;
  int total_ops = 0, total_ok = 0;
  for (std::uint64_t seed : seeds) {
    std::vector<learning::Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(10, seed)) demos.push_back(d.trajectory);
    const learning::SkillModel skill = learning::LearnSkill(demos);
    const learning::TaskRollouts rollouts = learning::PrepareTaskRollouts(skill, dt);  // once per skill, as the server
    int ops = 0, ok = 0, whole_ok = 0, left = 0, switches = 0, planner_ops = 0, planner_ok = 0, shaped = 0;
    double max_shift = 0.0;
    std::array<std::vector<double>, 3> similarity;
    std::vector<double> plan_seconds;
    double worst_slowdown = 1.0;
    std::map<std::string, int> kinds;
    for (std::uint64_t k = first_scene; k < first_scene + scenes; ++k) {
      const sim::SceneTruth truth = sim::ComputeTruth(sim::RandomScene(k), calibration);
      learning::TaskPoints points;
      points.initial = homes.initial_point;
      points.final_point = homes.final_point;
      points.approach_clearance_m = homes.approach_clearance_m;
      std::vector<learning::OperationYaw> yaws;
      for (const sim::OperationTruth& op : truth.operations) {
        points.operations.emplace_back(op.pick_point, op.place_point);
        yaws.push_back({op.pick_yaw, op.place_yaw});
      }
      learning::TaskTrajectory task = learning::GenerateTask(skill, points, rollouts);
      task.yaw = learning::ToolYawProfile(task, yaws);
      const Eigen::VectorXd& yaw = task.yaw;
      if (!raw) {
        // The planner's step, as skill-server and skillctl take it: each operation checked, shaped if need be.
        // CPU time of this thread: the machine is shared, wall time says more about the neighbours.
        const double start = ThreadCpuSeconds();
        const std::vector<learning::OperationArmCheck> checks = learning::PlanTaskOnArm(&task, yaw, profile);
        plan_seconds.push_back(ThreadCpuSeconds() - start);
        for (const learning::OperationArmCheck& c : checks) {
          ++planner_ops;
          planner_ok += c.feasible;
          if (!c.feasible && verbose) {
            std::printf("  seed %llu scene %llu op %d: the planner: %s\n", static_cast<unsigned long long>(seed),
                        static_cast<unsigned long long>(k), c.operation, c.reason().c_str());
          }
          if (!c.shaped) continue;
          ++shaped;
          max_shift = std::max(max_shift, c.max_shift_m);
          for (int ph = 0; ph < 3; ++ph) similarity[ph].push_back(c.similarity[static_cast<std::size_t>(ph)]);
        }
      }
      if ((k - first_scene) % agent_every != 0) continue;
      const robot_agent::TaskPlan plan = robot_agent::TaskPlanFromTask(task, "scene-" + std::to_string(k));
      if (whole) whole_ok += Check(plan, eo, {learning::Elbow::kRight, learning::Elbow::kLeft}).ok;
      // As robot-agent runs it: from the controller's home (the arm stretched along +x at Z = 0.15 m), each
      // operation on its own branch.
      const std::vector<robot_agent::OperationExecution> prepared = robot_agent::PrepareOperations(
          plan, learning::JointState{0.0, 0.0, 0.15, 0.0}, eo, {learning::Elbow::kRight, learning::Elbow::kLeft});
      for (const robot_agent::OperationExecution& p : prepared) {
        ++ops;
        if (p.feasible) {
          ++ok;
          left += p.elbow == learning::Elbow::kLeft;
          worst_slowdown = std::max(worst_slowdown, p.ex.slowdown);
          switches += p.moves.size() == 2;
          continue;
        }
        ++kinds[Kind(p.refusal)];
        if (verbose) std::printf("  seed %llu scene %llu op %d: %s\n", static_cast<unsigned long long>(seed),
                                 static_cast<unsigned long long>(k), p.operation, p.refusal.c_str());
      }
    }
    std::printf("seed %llu: %d of %d operations pass the agent's checks (%d on the left elbow), worst slow-down "
                "%.2fx, %d elbow switches", static_cast<unsigned long long>(seed), ok, ops, left, worst_slowdown, switches);
    if (agent_every > 1) std::printf(" (every %llu. scene)", static_cast<unsigned long long>(agent_every));
    if (whole) std::printf("; whole plans on one elbow: %d of %llu", whole_ok, static_cast<unsigned long long>(scenes));
    std::printf("\n");
    for (const auto& [kind, count] : kinds) std::printf("  refused: %s: %d\n", kind.c_str(), count);
    if (!raw) {
      std::printf("  planner: %d of %d operations feasible on the arm, %d shaped (largest shift %.1f mm); check and "
                  "shaping per plan (CPU): median %.3f ms, worst %.3f ms\n", planner_ok, planner_ops, shaped, 1000.0 * max_shift,
                  1000.0 * Quantile(plan_seconds, 0.5), 1000.0 * Quantile(plan_seconds, 1.0));
      for (int ph = 0; ph < 3; ++ph) {
        if (similarity[ph].empty()) continue;
        std::printf("  similarity (eq. 13) of the shaped %s legs to the unconstrained ones: median %.4f, worst %.4f\n",
                    learning::PhaseName(static_cast<learning::Phase>(ph)), Quantile(similarity[ph], 0.5),
                    Quantile(similarity[ph], 0.0));
      }
    }
    total_ops += ops + planner_ops;
    total_ok += ok + planner_ok;
  }
  std::printf("all: %d of %d operation checks pass (the agent's and the planner's)\n", total_ok, total_ops);
  return total_ok == total_ops ? 0 : 1;
}
