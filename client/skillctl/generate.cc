// skillctl's offline generation commands: `rollout` (one phase of a learned skill to a new start and goal, the
// paper's DMP of section 2.4) and `task` (a whole multi-operation task trajectory, optionally checked against the
// robot in joint space). Split from trajectory.cc (segment, split, learn), which registers these after its own.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/skillctl/commands.h"
#include "client/skillctl/text_files.h"
#include "client/trajectory_io.h"
#include "robot/arm_check.h"
#include "core/error.h"
#include "learning/skill_learner.h"
#include "codec/skill_codec.h"

namespace skill::skillctl {
namespace {

using learning::Phase;
using learning::PhaseName;

learning::SkillModel LoadSkill(const std::string& path) {
  v1::Skill proto;
  codec::ParseJson(ReadFile(path), &proto, path);
  try {
    return codec::DecodeSkill(proto);
  } catch (const learning::LearningError& e) {
    throw client::InputError(path + ": " + e.what());
  }
}

void PrintTrajectory(const learning::Trajectory& tr, bool csv) {
  if (csv) std::printf("t,x,y,z\n");
  for (Eigen::Index i = 0; i < tr.size(); ++i) {
    if (csv) {
      std::printf("%.6f,%.9f,%.9f,%.9f\n", tr.t(i), tr.x(i, 0), tr.x(i, 1), tr.x(i, 2));
    } else {
      std::printf("%9.4f s  %10.5f %10.5f %10.5f m\n", tr.t(i), tr.x(i, 0), tr.x(i, 1), tr.x(i, 2));
    }
  }
}

// ---- rollout ----------------------------------------------------------------------------------------

struct RolloutOptions {
  std::string skill;
  std::string phase;
  std::string start, goal;
  double dt = 1.0 / 15.0;
  double duration = 0.0;
  bool csv = false;
};

void RunRollout(const RolloutOptions& o) {
  const learning::SkillModel m = LoadSkill(o.skill);
  const Phase phase = learning::ParsePhase(o.phase);
  if (!(o.dt > 0.0)) throw client::InputError("--dt: " + std::to_string(o.dt) + ", must be > 0");
  const learning::Trajectory tr = learning::GeneratePhase(m, phase, client::ParseVector3(o.start, "--start"),
                                                          client::ParseVector3(o.goal, "--goal"), o.dt, o.duration);
  PrintTrajectory(tr, o.csv);
}

// ---- task -------------------------------------------------------------------------------------------

struct TaskOptions {
  std::string skill;
  std::string initial, final_point;
  std::vector<std::string> picks, places;
  double dt = 1.0 / 15.0;
  bool csv = false;
  bool json = false;
  std::string robot;            // issue 14: check (and shape) the plan against this robot model
  double limit_fraction = 1.0;  // ... within this fraction of its limits
};

void RunTask(const TaskOptions& o) {
  const learning::SkillModel m = LoadSkill(o.skill);
  if (o.picks.size() != o.places.size()) {
    throw client::InputError("--pick given " + std::to_string(o.picks.size()) + " times but --place " +
                             std::to_string(o.places.size()) + " times; give one of each per operation");
  }
  if (!(o.dt > 0.0)) throw client::InputError("--dt: " + std::to_string(o.dt) + ", must be > 0");
  learning::TaskPoints pts;
  pts.initial = client::ParseVector3(o.initial, "--initial");
  pts.final_point = client::ParseVector3(o.final_point, "--final");
  for (std::size_t i = 0; i < o.picks.size(); ++i) {
    pts.operations.emplace_back(client::ParseVector3(o.picks[i], "--pick"), client::ParseVector3(o.places[i], "--place"));
  }
  learning::TaskTrajectory task = learning::GenerateTask(m, pts, o.dt);
  nlohmann::json arm = nlohmann::json::array();
  if (!o.robot.empty()) {
    learning::RobotProfile profile;
    try {
      profile = learning::RobotProfileForModel(o.robot);
      profile.limit_fraction = o.limit_fraction;
      profile.CheckInvariants();
    } catch (const learning::LearningError& e) {
      throw client::InputError(std::string("--robot/--limit-fraction: ") + e.what());
    }
    std::vector<learning::OperationYaw> yaws(pts.operations.size());
    const Eigen::VectorXd yaw = learning::ToolYawProfile(task, yaws);
    for (const learning::OperationArmCheck& c : learning::PlanTaskOnArm(&task, yaw, profile)) {
      nlohmann::json one{{"operation", c.operation}, {"feasible", c.feasible}, {"shaped", c.shaped}};
      if (c.feasible) {
        one["elbow"] = learning::ElbowName(c.elbow);
        one["quarter_turns"] = c.quarter_turns;
        one["slowdown"] = c.slowdown;
      }
      if (c.shaped) {
        one["similarity"] = c.similarity;
        one["max_shift_m"] = c.max_shift_m;
      }
      if (!c.feasible) one["violations"] = c.violations;
      arm.push_back(one);
      if (!o.json) {
        std::fprintf(stderr, "skillctl: operation %d on the %s: %s\n", c.operation, o.robot.c_str(),
                     c.feasible ? (std::string("feasible on the ") + learning::ElbowName(c.elbow) + " elbow" +
                                   (c.shaped ? ", shaped" : "")).c_str()
                                : ("NOT feasible: " + c.reason()).c_str());
      }
    }
  }
  if (o.json) {
    nlohmann::json j;
    if (!o.robot.empty()) {
      j["robot"] = o.robot;
      j["arm_checks"] = arm;
    }
    j["points"] = nlohmann::json::array();
    for (Eigen::Index i = 0; i < task.trajectory.size(); ++i) {
      j["points"].push_back({{"t", task.trajectory.t(i)},
                             {"position", {task.trajectory.x(i, 0), task.trajectory.x(i, 1), task.trajectory.x(i, 2)}}});
    }
    j["segments"] = nlohmann::json::array();
    for (const auto& s : task.segments) {
      j["segments"].push_back({{"operation", s.operation}, {"phase", PhaseName(s.phase)}, {"first_row", s.first_row},
                               {"last_row", s.last_row}});
    }
    j["gripper"] = nlohmann::json::array();
    for (const auto& g : task.gripper) {
      j["gripper"].push_back({{"t", g.t}, {"action", g.action == learning::GripperAction::kClose ? "close" : "open"},
                              {"operation", g.operation}});
    }
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  PrintTrajectory(task.trajectory, o.csv);
}

}  // namespace

void AddGenerationCommands(CLI::App& app) {
  auto roll = std::make_shared<RolloutOptions>();
  CLI::App* r = app.add_subcommand("rollout", "Generate one phase of a learned skill to a new start and goal");
  r->add_option("skill", roll->skill, "SKILL.json")->required();
  r->add_option("--phase", roll->phase, "approach-pick, arrive-place or withdraw")->required();
  r->add_option("--start", roll->start, "start X,Y,Z in metres")->required();
  r->add_option("--goal", roll->goal, "goal X,Y,Z in metres")->required();
  r->add_option("--dt", roll->dt, "sample period in seconds")->capture_default_str();
  r->add_option("--duration", roll->duration, "duration in seconds (default: as demonstrated)");
  r->add_flag("--csv", roll->csv, "print CSV t,x,y,z");
  r->callback([roll] { RunRollout(*roll); });

  auto task = std::make_shared<TaskOptions>();
  CLI::App* t = app.add_subcommand("task", "Generate a whole multi-operation task trajectory");
  t->add_option("skill", task->skill, "SKILL.json")->required();
  t->add_option("--initial", task->initial, "initial point X,Y,Z")->required();
  t->add_option("--pick", task->picks, "pick point X,Y,Z, once per operation")->required();
  t->add_option("--place", task->places, "place point X,Y,Z, once per operation")->required();
  t->add_option("--final", task->final_point, "final point X,Y,Z")->required();
  t->add_option("--dt", task->dt, "sample period in seconds")->capture_default_str();
  t->add_flag("--csv", task->csv, "print CSV t,x,y,z");
  t->add_flag("--json", task->json, "print points, segments and gripper events as JSON");
  t->add_option("--robot", task->robot, "check each operation against this robot (zarm-2140) in joint space, "
                                        "shaping legs that leave its feasible region (\"arm_checks\" in --json)");
  t->add_option("--limit-fraction", task->limit_fraction, "with --robot: the fraction of its joint limits")
      ->capture_default_str();
  t->callback([task] { RunTask(*task); });
}

}  // namespace skill::skillctl
