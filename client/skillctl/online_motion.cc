// skillctl's online commands that produce goals and motion: goals generalize (online form), plan, generate.
#include <array>
#include <chrono>
#include <cinttypes>
#include <cstdio>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "client/skillctl/commands.h"
#include "client/skillctl/online.h"
#include "client/trajectory_io.h"
#include "core/angles.h"
#include "core/error.h"
#include "codec/plan_codec.h"
#include "codec/skill_codec.h"
#include "codec/vector3.h"

namespace skill::skillctl::online {
namespace {

using Clock = std::chrono::steady_clock;
using Options = std::shared_ptr<const GlobalOptions>;

using skill::core::kPi;

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

v1::Vector3 ToVector3(const std::string& text, const std::string& flag) {
  return codec::ToVector3(client::ParseVector3(text, flag));
}

std::string ImageBytes(const std::string& path) {
  std::string bytes = ReadBytes(path, "--image");
  if (bytes.empty()) throw client::InputError("--image: " + path + ": empty");
  return bytes;
}

// ---- goals generalize (online form) -------------------------------------------------------------------------

struct GeneralizeOptions {
  std::string task;
  std::string image;
  bool json = false;
};

// The offline command's JSON fields (client/skillctl/goals.cc), from the message.
void AddGoal(const std::string& p, const v1::GoalMatch& g, nlohmann::json* out) {
  (*out)[p + "_found"] = g.found();
  if (g.found()) {
    (*out)[p + "_px"] = {g.pixel().u(), g.pixel().v()};
    (*out)[p + "_m"] = {g.point().x(), g.point().y(), g.point().z()};
  } else {
    (*out)[p + "_px"] = nullptr;
    (*out)[p + "_m"] = nullptr;
    (*out)[p + "_rejection"] = g.rejection();
  }
  (*out)[p + "_inliers"] = g.inliers();
  (*out)[p + "_matches"] = g.matches();
  (*out)[p + "_quality"] = g.quality();
  (*out)[p + "_rms_px"] = g.inlier_rms_px();
  (*out)[p + "_rotation_rad"] = g.rotation_rad();
}

int RunGeneralize(Client& c, const GeneralizeOptions& o) {
  v1::GeneralizeGoalsRequest req;
  req.set_task(o.task);
  req.set_image(ImageBytes(o.image));
  const auto start = Clock::now();
  v1::GeneralizedGoals goals;
  client::CheckStatus(c.stub().GeneralizeGoals(c.Call().get(), req, &goals));
  // The server's own time for the matching, as the offline command reports its own; else the round trip.
  double seconds = Seconds(start);
  for (const v1::Timing& t : goals.timings()) {
    if (t.stage() == "generalise") seconds = t.seconds();
  }

  bool all_found = true;
  nlohmann::json out;
  out["operations"] = nlohmann::json::array();
  for (const v1::OperationGoals& g : goals.operations()) {
    nlohmann::json op;
    op["operation"] = g.operation();
    AddGoal("pick", g.pick(), &op);
    AddGoal("place", g.place(), &op);
    op["gripper_rotation_rad"] = g.gripper_rotation_rad();
    out["operations"].push_back(std::move(op));
    all_found = all_found && g.pick().found() && g.place().found();
  }
  out["seconds"] = seconds;
  if (o.json) {
    std::printf("%s\n", out.dump(2).c_str());
  } else {
    std::printf("%s in %s (%.3f s):\n", o.task.c_str(), o.image.c_str(), seconds);
    for (const v1::OperationGoals& g : goals.operations()) {
      const v1::GoalMatch* parts[2] = {&g.pick(), &g.place()};
      const char* names[2] = {"pick ", "place"};
      for (int k = 0; k < 2; ++k) {
        const v1::GoalMatch& r = *parts[k];
        if (r.found()) {
          std::printf("  operation %u %s: (%8.2f, %8.2f) px -> (%.4f, %.4f, %.4f) m, %u inliers of %u, turn %.1f deg\n",
                      g.operation(), names[k], r.pixel().u(), r.pixel().v(), r.point().x(), r.point().y(),
                      r.point().z(), r.inliers(), r.matches(), r.rotation_rad() * 180.0 / kPi);
        } else {
          std::printf("  operation %u %s: NOT FOUND: %s\n", g.operation(), names[k], r.rejection().c_str());
        }
      }
    }
  }
  if (!all_found) {
    std::fprintf(stderr, "skillctl: error: %s: some goals were not found reliably in %s (see above)\n",
                 o.task.c_str(), o.image.c_str());
    return kExitGoalsRejected;
  }
  return kExitOk;
}

// `goals generalize TASK.json --image F --calibration C` is offline (goals.cc). Without --calibration and with a
// server given, TASK names a task on the server: this form runs instead, as soon as the subcommand is parsed,
// and ends the program before the offline callback would run.
void AttachOnlineGeneralize(CLI::App& app, const Options& g) {
  CLI::App* goals = FindSubcommand(app, "goals");
  CLI::App* gen = goals != nullptr ? FindSubcommand(*goals, "generalize") : nullptr;
  if (gen == nullptr) {
    if (goals == nullptr) {
      goals = app.add_subcommand("goals", "goal configurations on the skill server");
      goals->require_subcommand(1);
    }
    auto o = std::make_shared<GeneralizeOptions>();
    gen = goals->add_subcommand("generalize", "find a task's pick and place points in a new image on the server");
    gen->add_option("task", o->task, "task name")->required();
    gen->add_option("--image", o->image, "the new scene (PNG or JPEG)")->required();
    gen->add_flag("--json", o->json, "print JSON");
    gen->callback(Online(g, [o](Client& c) { return RunGeneralize(c, *o); }));
    return;
  }
  CLI::Option* calibration = gen->get_option("--calibration");
  CLI::Option* task = gen->get_option("task");
  CLI::Option* image = gen->get_option("--image");
  CLI::Option* json = gen->get_option("--json");
  calibration->required(false);
  calibration->description(calibration->get_description() +
                           " (the offline form). Without it, and with --server or $SKILL_SERVER, TASK names a task "
                           "stored on the server, which finds the goals with its stored calibration");
  gen->description(gen->get_description() + ". Online without --calibration");
  gen->parse_complete_callback([gen, g, calibration, task, image, json] {
    if (calibration->count() > 0) return;  // the offline form
    if (client::ServerAddress(g->connection.server).empty()) throw CLI::RequiredError("--calibration");
    if (gen->remaining_size() > 0) throw CLI::ExtrasError(gen->remaining());
    GeneralizeOptions o;
    o.task = task->as<std::string>();
    o.image = image->as<std::string>();
    o.json = json->count() > 0;
    RunOnline(*g, [o](Client& c) { return RunGeneralize(c, o); });
  });
}

// ---- plan -----------------------------------------------------------------------------------------------------

struct PlanOptions {
  std::string task;
  std::string skill;
  std::string image;
  std::vector<std::string> picks, places;
  std::string calibration;
  std::uint32_t task_version = 0;
  std::uint32_t skill_version = 0;
  double dt = 1.0 / 15.0;
  bool store = false;
  bool skip_unfound = false;
  bool json = false;
  bool csv = false;
};

const char* GripperName(v1::GripperAction a) {
  switch (a) {
    case v1::GRIPPER_CLOSE: return "close";
    case v1::GRIPPER_OPEN: return "open";
    default: return "?";
  }
}

// The operation and phase of every one of n points, from segments in order holding each point once (a
// trajectory's points beyond the last segment get the last's).
struct PointLabels {
  std::vector<std::uint32_t> operation;
  std::vector<int> phase;
};
PointLabels LabelPoints(const google::protobuf::RepeatedPtrField<v1::TrajectorySegment>& segments, int n) {
  PointLabels out{std::vector<std::uint32_t>(static_cast<std::size_t>(n), 0),
                  std::vector<int>(static_cast<std::size_t>(n), v1::PHASE_UNSPECIFIED)};
  for (const v1::TrajectorySegment& s : segments) {
    for (std::uint64_t i = s.first(); i <= s.last() && i < static_cast<std::uint64_t>(n); ++i) {
      out.operation[static_cast<std::size_t>(i)] = s.operation();
      out.phase[static_cast<std::size_t>(i)] = s.phase();
    }
  }
  return out;
}

// The one CSV of planned points (plan, generate): t,x,y,z,vx,vy,vz,r,operation,phase, from the trajectory's
// columns (the velocities derived here, where they are printed).
void PrintPointsCsv(const v1::TrajectoryChunk& c, const PointLabels& labels) {
  const std::array<std::vector<double>, 3> v = codec::Velocities(c);
  std::printf("t,x,y,z,vx,vy,vz,r,operation,phase\n");
  for (int i = 0; i < c.t_size(); ++i) {
    const auto k = static_cast<std::size_t>(i);
    std::printf("%.6f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f", c.t(i), c.x(i), c.y(i), c.z(i), v[0][k], v[1][k], v[2][k]);
    // + 0.0 prints a zero turn as 0, not -0.
    const double r = c.r_size() > i ? c.r(i) : 0.0;
    std::printf(",%.9f,%u,%s", r + 0.0, labels.operation[k], PhaseName(labels.phase[k]));
    std::printf("\n");
  }
}

// The points as `plan --json` and `generate --json` print them: one object per point (t, position, velocity, r,
// operation, phase), as the stored plan held them before issue 16.
nlohmann::json PointsJson(const v1::TrajectoryChunk& c, const PointLabels& labels) {
  const std::array<std::vector<double>, 3> v = codec::Velocities(c);
  nlohmann::json points = nlohmann::json::array();
  for (int i = 0; i < c.t_size(); ++i) {
    const auto k = static_cast<std::size_t>(i);
    points.push_back({{"t", c.t(i)},
                      {"position", {c.x(i), c.y(i), c.z(i)}},
                      {"velocity", {v[0][k], v[1][k], v[2][k]}},
                      {"r", c.r_size() > i ? c.r(i) : 0.0},
                      {"operation", labels.operation[k]},
                      {"phase", PhaseName(labels.phase[k])}});
  }
  return points;
}

int RunPlan(Client& c, const PlanOptions& o) {
  v1::PlanTaskRequest req;
  req.set_task(o.task);
  req.set_task_version(o.task_version);
  req.set_skill(o.skill);
  req.set_skill_version(o.skill_version);
  req.set_calibration(o.calibration);
  req.set_dt(o.dt);
  req.set_store(o.store);
  req.set_skip_unfound(o.skip_unfound);
  if (o.image.empty() == o.picks.empty()) {
    throw client::InputError("give the scene (--image FILE) or the goals (--pick X,Y,Z --place X,Y,Z per operation), "
                             "one of them");
  }
  if (!o.image.empty()) {
    req.set_image(ImageBytes(o.image));
  } else {
    if (o.picks.size() != o.places.size()) {
      throw client::InputError("--pick given " + std::to_string(o.picks.size()) + " times but --place " +
                               std::to_string(o.places.size()) + " times; give one of each per operation");
    }
    for (std::size_t i = 0; i < o.picks.size(); ++i) {
      v1::ExplicitGoal* goal = req.mutable_explicit_goals()->add_operations();
      *goal->mutable_pick() = ToVector3(o.picks[i], "--pick");
      *goal->mutable_place() = ToVector3(o.places[i], "--place");
    }
  }
  auto ctx = c.Call();
  auto reader = c.stub().PlanTask(ctx.get(), req);
  const v1::Plan stored = client::ReadPlan(reader.get());
  const v1::PlanHeader& plan = stored.header();
  const v1::TrajectoryChunk& points = stored.columns();
  const PointLabels labels = LabelPoints(plan.segments(), points.t_size());

  if (o.json) {
    // The header's fields, with the points as one object each (the shape `plan --json` has printed since it
    // printed the stored Plan: its id, the points' velocities, operations and phases).
    nlohmann::json j = nlohmann::json::parse(codec::ToJson(plan));
    j.erase("plan_id");
    j["id"] = plan.plan_id();
    j["points"] = PointsJson(points, labels);
    NormaliseJson(j);
    std::printf("%s\n", j.dump(2).c_str());
    return kExitOk;
  }
  if (o.csv) {
    PrintPointsCsv(points, labels);
    return kExitOk;
  }
  const int n = points.t_size();
  const double duration = n > 0 ? points.t(n - 1) : 0.0;
  std::printf("plan of task %s v%u with skill %s v%u: %d operations, %d points over %.2f s at dt %.4f s\n",
              plan.task().c_str(), plan.task_version(), plan.skill().c_str(), plan.skill_version(),
              plan.goals().operations_size(), n, duration, plan.dt());
  for (const v1::OperationGoals& g : plan.goals().operations()) {
    std::printf("  operation %u: pick (%.4f, %.4f, %.4f) m, place (%.4f, %.4f, %.4f) m, gripper turn %.1f deg\n",
                g.operation(), g.pick().point().x(), g.pick().point().y(), g.pick().point().z(), g.place().point().x(),
                g.place().point().y(), g.place().point().z(), g.gripper_rotation_rad() * 180.0 / kPi);
  }
  std::printf("  gripper:");
  for (int i = 0; i < plan.gripper_events_size(); ++i) {
    const v1::GripperEvent& e = plan.gripper_events(i);
    std::printf("%s %s at %.2f s (op %u)", i ? "," : "", GripperName(e.action()), e.t(), e.operation());
  }
  std::printf("\n");
  if (!plan.plan_id().empty()) std::printf("  stored as plan %s\n", plan.plan_id().c_str());
  std::printf("  (--csv prints the points, --json everything)\n");
  return kExitOk;
}

// ---- generate -------------------------------------------------------------------------------------------------

struct GenerateOptions {
  std::string skill;
  std::uint32_t version = 0;
  std::string phase;
  std::string start, goal;
  double dt = 1.0 / 15.0;
  bool json = false;
  bool csv = false;
};

v1::Phase ParsePhase(const std::string& name) {
  for (v1::Phase p : {v1::PHASE_APPROACH_PICK, v1::PHASE_ARRIVE_PLACE, v1::PHASE_WITHDRAW}) {
    if (name == PhaseName(p)) return p;
  }
  throw client::InputError("--phase: '" + name + "', expected approach-pick, arrive-place or withdraw");
}

int RunGenerate(Client& c, const GenerateOptions& o) {
  v1::GenerateTrajectoryRequest req;
  req.set_skill(o.skill);
  req.set_skill_version(o.version);
  req.set_phase(ParsePhase(o.phase));
  *req.mutable_start() = ToVector3(o.start, "--start");
  *req.mutable_goal() = ToVector3(o.goal, "--goal");
  req.set_dt(o.dt);
  auto ctx = c.Call();
  auto reader = c.stub().GenerateTrajectory(ctx.get(), req);
  // One phase of operation 1: every point is the request's.
  google::protobuf::RepeatedPtrField<v1::TrajectorySegment> phase;
  v1::TrajectorySegment* only = phase.Add();
  only->set_operation(1);
  only->set_phase(req.phase());
  only->set_last(std::numeric_limits<std::uint32_t>::max());
  v1::TrajectoryChunk all;  // the columns of every chunk
  std::string malformed;
  v1::TrajectoryChunk chunk;
  while (reader->Read(&chunk)) {
    if (!malformed.empty()) continue;
    try {
      codec::AppendColumns(chunk, &all);
    } catch (const learning::LearningError& e) {
      malformed = e.what();
    }
  }
  client::CheckStatus(reader->Finish());
  if (!malformed.empty()) client::CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS, malformed));
  const int n = all.t_size();
  const PointLabels labels = LabelPoints(phase, n);
  if (o.json) {
    // {"points": [...]}, each point as plan --json has it.
    nlohmann::json out{{"points", PointsJson(all, labels)}};
    NormaliseJson(out);
    std::printf("%s\n", out.dump(2).c_str());
  } else if (o.csv) {
    PrintPointsCsv(all, labels);
  } else {
    const double duration = n > 0 ? all.t(n - 1) : 0.0;
    std::printf("skill %s %s from (%s) to (%s): %d points over %.3f s\n", o.skill.c_str(), o.phase.c_str(),
                o.start.c_str(), o.goal.c_str(), n, duration);
    for (int i = 0; i < n; ++i) {
      std::printf("%9.4f s  %10.5f %10.5f %10.5f m\n", all.t(i), all.x(i), all.y(i), all.z(i));
    }
  }
  return kExitOk;
}

}  // namespace

void AddMotionCommands(CLI::App& app, const Options& g) {
  AttachOnlineGeneralize(app, g);

  auto p = std::make_shared<PlanOptions>();
  CLI::App* plan = app.add_subcommand(
      "plan", "Plan a whole task on the skill server: its goals found in --image (or given with --pick/--place), then per "
              "operation approach-pick, arrive-place and withdraw with the gripper events");
  plan->add_option("task", p->task, "task name")->required();
  plan->add_option("--skill", p->skill, "skill name")->required();
  plan->add_option("--image", p->image, "the scene (PNG or JPEG, the calibration's size)");
  plan->add_option("--pick", p->picks, "explicit pick point X,Y,Z in m, once per operation (instead of --image)");
  plan->add_option("--place", p->places, "explicit place point X,Y,Z in m, once per operation");
  plan->add_option("--calibration", p->calibration, "name of the stored calibration (default: \"default\")");
  plan->add_option("--task-version", p->task_version, "task version (default: the pinned, else the latest)");
  plan->add_option("--skill-version", p->skill_version, "skill version (default: the pinned, else the latest)");
  plan->add_option("--dt", p->dt, "seconds between points")->capture_default_str();
  plan->add_flag("--store", p->store, "keep the plan on the server (for execution reports); prints its id");
  plan->add_flag("--skip-unfound", p->skip_unfound, "with --image: plan the operations whose goals were found and "
                                                    "leave out the others (default: fail naming the first)");
  CLI::Option* json = plan->add_flag("--json", p->json, "print the skill.v1.Plan as JSON (goals, gripper events, points: "
                                                   "{\"t\", \"position\": [x, y, z], \"velocity\", \"r\", \"operation\", "
                                                   "\"phase\": \"approach-pick\"})");
  plan->add_flag("--csv", p->csv, "print the points as CSV t,x,y,z,vx,vy,vz,r,operation,phase")->excludes(json);
  plan->callback(Online(g, [p](Client& c) { return RunPlan(c, *p); }));

  auto o = std::make_shared<GenerateOptions>();
  CLI::App* gen = app.add_subcommand("generate", "Generate one phase of a skill on the skill server from a start to "
                                                 "a goal");
  gen->add_option("skill", o->skill, "skill name")->required();
  gen->add_option("--version", o->version, "skill version (default: the pinned, else the latest)");
  gen->add_option("--phase", o->phase, "approach-pick, arrive-place or withdraw")->required();
  gen->add_option("--start", o->start, "start X,Y,Z in m")->required();
  gen->add_option("--goal", o->goal, "goal X,Y,Z in m")->required();
  gen->add_option("--dt", o->dt, "seconds between points (0: the skill's own 100 steps)")->capture_default_str();
  CLI::Option* gjson = gen->add_flag("--json", o->json, "print {\"points\": [{\"t\", \"position\": [x, y, z], \"velocity\", "
                                                        "\"r\", \"operation\", \"phase\"}]}, as plan --json");
  gen->add_flag("--csv", o->csv, "print CSV t,x,y,z,vx,vy,vz,r,operation,phase, as plan --csv")->excludes(gjson);
  gen->callback(Online(g, [o](Client& c) { return RunGenerate(c, *o); }));
}

}  // namespace skill::skillctl::online
