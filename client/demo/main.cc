// skill-demo: the main job of the README, the whole product end to end on the simulated cell (issue 5).
// It starts the real processes and drives them the way their users would:
//   1. skill-server on 127.0.0.1 (a fresh SQLite library), a cell token made with skillctl;
//   2. 10 simulated human demonstrations uploaded with skillctl and learned into the skill (paper 2.1-2.4);
//   3. the simulated top camera's calibration stored, and the task's goal configurations learned from the
//      simulated demonstration video (paper 2.5, improved VSL);
//   4. scara-sim (physics by default: MuJoCo, pegs really have to go into holes); for each of the paper's six
//      experiments the scene is loaded and robot-agent captures, plans, checks, streams and reports;
//   5. the simulator's truth judges every subtask (peg seated in its hole): the paper's Table 7; each subtask's
//      trajectory (its three phases concatenated, from P_initial as paper Algorithm 2 plans it) is measured
//      against the skill's concatenated GMR reference (eq. 13, eq. 14) beside the quintic baseline: Tables 2-6
//      (judge.cc).
// With --out DIR it writes DIR/summary.json; every process it started is stopped at the end, also on Ctrl-C.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "core/angles.h"
#include "cli/conventions.h"
#include "client/process.h"
#include "learning/evaluation.h"
#include "client/paper_tables.h"
#include "learning/skill_learner.h"
#include "vision/vsl.h"
#include "client/demo/judge.h"
#include "codec/skill_codec.h"
#include "scara/sim/v1/scenario.grpc.pb.h"
#include "scara/v1/controller.grpc.pb.h"
#include "skill/v1/service.grpc.pb.h"

namespace {

using namespace skill;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using client::ChildProcess;

constexpr const char* kSkill = "peg";
constexpr const char* kTask = "peg-in-hole";

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

std::atomic<bool> g_interrupted{false};

void OnSignal(int) { g_interrupted = true; }

void CheckInterrupted() {
  if (g_interrupted) throw std::runtime_error("interrupted");
}

struct Options {
  std::string out;
  std::uint64_t seed = 1;
  std::string mode = "physics";
  std::string scenes = "rendered";  // how the top camera sees the cell (scara-sim --scenes)
  double speed = 3.0;  // scara-sim runs 3x faster than real time: 500 Hz control, headless
  std::string bin_dir;
  std::vector<int> experiments{1, 2, 3, 4, 5, 6};
  bool keep = false;
  int random = 0;
  int random_first = 0;  // the first random scene's k
  std::string recover;    // robot-agent's --recover, if given
  int collide_when_held = -1;  // for the test of recovery: inject a collision when this peg is first held
  int hide_from_agent = -1;    // for the test of capturing again: the agent's first capture does not show this peg
  int hidden_captures = 1;     // ... nor its next ones, up to this many captures in all
  double limit_fraction = -1.0;  // robot-agent's --limit-fraction; < 0: 0.5 in physics, 1 in kinematic mode
  bool chain_operations = false;  // the task's chain_operations: operations 2-4 from P_final (beyond the paper)
};

std::string ReadFile(const fs::path& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string LastLines(const fs::path& path, int lines) {
  const std::string text = ReadFile(path);
  std::vector<std::string> all;
  std::stringstream s(text);
  for (std::string line; std::getline(s, line);) all.push_back(line);
  std::string out;
  for (std::size_t i = all.size() > static_cast<std::size_t>(lines) ? all.size() - lines : 0; i < all.size(); ++i) {
    out += "    " + all[i] + "\n";
  }
  return out;
}

class Demo {
 public:
  explicit Demo(Options o) : o_(std::move(o)) {
    bin_ = o_.bin_dir.empty() ? client::DefaultBinDir() : fs::path(o_.bin_dir);
    work_ = o_.out.empty() ? fs::temp_directory_path() / ("skill-demo-" + std::to_string(getpid()))
                           : fs::path(o_.out) / "run";
    fs::remove_all(work_);
    fs::create_directories(work_);
    logs_ = work_ / "logs";
    fs::create_directories(logs_);
  }
  ~Demo() {
    agent_.reset();
    sim_.reset();
    server_.reset();
    if (o_.out.empty() && !o_.keep) {
      std::error_code ec;
      fs::remove_all(work_, ec);
    }
  }

  int Run();

 private:
  // Runs skillctl with the operator token; stdout to `out` (a file in the work dir). Throws with its error.
  void Skillctl(const std::string& step, std::vector<std::string> args, const fs::path& out = {}) {
    CheckInterrupted();
    std::vector<std::string> argv = {(bin_ / "client/skillctl").string(), "--server", server_address_,
                                     "--token-file", (work_ / "var/operator.token").string()};
    argv.insert(argv.end(), args.begin(), args.end());
    const fs::path stdout_file = out.empty() ? logs_ / (step + ".out") : out;
    const fs::path stderr_file = logs_ / (step + ".err");
    const int code = client::RunToEnd(argv, stdout_file, stderr_file, std::chrono::seconds(600));
    if (code != 0) {
      throw std::runtime_error("skillctl " + args[0] + " " + (args.size() > 1 ? args[1] : "") + " failed (exit " +
                               std::to_string(code) + "):\n" + LastLines(stderr_file, 5));
    }
  }
  // skillctl's offline commands (no server).
  void SkillctlOffline(const std::string& step, std::vector<std::string> args) {
    CheckInterrupted();
    std::vector<std::string> argv = {(bin_ / "client/skillctl").string()};
    argv.insert(argv.end(), args.begin(), args.end());
    const fs::path err = logs_ / (step + ".err");
    const int code = client::RunToEnd(argv, logs_ / (step + ".out"), err, std::chrono::seconds(600));
    if (code != 0) {
      throw std::runtime_error("skillctl " + args[0] + " failed (exit " + std::to_string(code) + "):\n" +
                               LastLines(err, 5));
    }
  }

  std::unique_ptr<grpc::ClientContext> Context(int deadline_s = 60) {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->AddMetadata("authorization", "Bearer " + operator_token_);
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
    return ctx;
  }

  static void Check(const grpc::Status& s, const std::string& what) {
    if (!s.ok()) throw std::runtime_error(what + ": " + s.error_message());
  }

  // Loads `load` (experiment, or 0 with a random scene), lets the agent execute the task, judges it.
  nlohmann::json RunScene(const scara::sim::v1::LoadScenarioRequest& load, const std::string& label,
                          const learning::SkillModel& skill, const learning::GoalLearningParams& params);

  Options o_;
  fs::path bin_, work_, logs_;
  std::unique_ptr<ChildProcess> server_, sim_, agent_;
  std::string server_address_, sim_address_, operator_token_;
  std::unique_ptr<v1::SkillService::Stub> skill_stub_;
  std::unique_ptr<scara::sim::v1::Scenario::Stub> scenario_stub_;
  std::unique_ptr<scara::v1::Controller::Stub> controller_stub_;
};

nlohmann::json Demo::RunScene(const scara::sim::v1::LoadScenarioRequest& load, const std::string& label,
                              const learning::SkillModel& skill, const learning::GoalLearningParams& params) {
  CheckInterrupted();
  const auto t0 = Clock::now();
  // A previous scene's motion may still be braking (an agent that ended on a fault): stop, wait, reset.
  for (int i = 0; i < 500; ++i) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    scara::v1::ControllerState st;
    Check(controller_stub_->GetState(&ctx, scara::v1::GetStateRequest(), &st), "scara-sim: state");
    if (st.mode() == scara::v1::MODE_IDLE && st.rate_scale() == 0.0) break;
    grpc::ClientContext again;
    again.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    if (st.mode() == scara::v1::MODE_RUNNING) {
      scara::v1::StopRequest stop;
      controller_stub_->Stop(&again, stop, &st);
    } else if (st.mode() != scara::v1::MODE_IDLE) {
      controller_stub_->Reset(&again, scara::v1::ResetRequest(), &st);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  scara::sim::v1::WorldState before;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    Check(scenario_stub_->LoadScenario(&ctx, load, &before), "scara-sim: load " + label);
  }

  // What the agent will see: the goals in the same picture (for Tables 2-3 and the report).
  scara::v1::CaptureResponse picture;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    Check(controller_stub_->Capture(&ctx, scara::v1::CaptureRequest(), &picture), "scara-sim: capture");
  }
  std::ofstream(work_ / (label + ".png"), std::ios::binary) << picture.png();
  v1::GeneralizeGoalsRequest greq;
  greq.set_task(kTask);
  greq.set_image(picture.png());
  v1::GeneralizedGoals goals;
  Check(skill_stub_->GeneralizeGoals(Context().get(), greq, &goals), "skill-server: generalize goals");

  // The test of capturing again: the agent's first captures (the next ones) show the cell without that peg.
  if (o_.hide_from_agent >= 0) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    scara::sim::v1::InjectFaultRequest fault;
    fault.set_hidden_captures(static_cast<std::uint32_t>(o_.hidden_captures));
    fault.set_hidden_peg(static_cast<std::uint32_t>(o_.hide_from_agent));
    scara::sim::v1::InjectFaultResponse none;
    Check(scenario_stub_->InjectFault(&ctx, fault, &none), "scara-sim: hide a peg from the next capture");
    std::printf("    (peg %d hidden from the agent's first %d capture(s))\n", o_.hide_from_agent, o_.hidden_captures);
  }
  // The agent: capture, plan, check, stream, report.
  const fs::path agent_out = logs_ / ("agent_" + label + ".json");
  const fs::path agent_err = logs_ / ("agent_" + label + ".err");
  // In physics the pegs are carried by friction alone and must arrive within half the clearance of where they
  // were grasped: the cell runs its joints within half their limits there (--limit-fraction).
  std::vector<std::string> agent_args = {(bin_ / "client/robot_agent/robot-agent").string(), "--server", server_address_,
                                         "--controller", sim_address_, "--task", kTask, "--skill", kSkill,
                                         "--token-file", (work_ / "cell.token").string(), "--cell", "sim-" + o_.mode,
                                         "--json", "--limit-fraction", std::to_string(o_.limit_fraction)};
  if (!o_.recover.empty()) {
    agent_args.push_back("--recover");
    agent_args.push_back(o_.recover);
  }
  agent_ = std::make_unique<ChildProcess>(agent_args, agent_out, agent_err);
  int code = -1;
  bool injected = o_.collide_when_held < 0;
  nlohmann::json executed = nlohmann::json::array();  // the measured tool point, for Figure 10
  while (!agent_->Poll(&code)) {
    {
      grpc::ClientContext ctx;
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
      scara::v1::ControllerState st;
      if (controller_stub_->GetState(&ctx, scara::v1::GetStateRequest(), &st).ok() &&
          st.mode() == scara::v1::MODE_RUNNING) {
        executed.push_back({st.tool_x(), st.tool_y(), st.tool_z()});
      }
    }
    if (!injected) {  // the test of recovery: an obstacle hits the arm as soon as it holds that peg
      grpc::ClientContext ctx;
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
      scara::sim::v1::WorldState world;
      if (scenario_stub_->GetWorld(&ctx, scara::sim::v1::GetWorldRequest(), &world).ok()) {
        for (const scara::sim::v1::PegTruth& peg : world.pegs()) {
          if (static_cast<int>(peg.peg()) != o_.collide_when_held || !peg.held()) continue;
          grpc::ClientContext inject;
          inject.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
          scara::sim::v1::InjectFaultRequest fault;
          fault.set_collision(true);
          scara::sim::v1::InjectFaultResponse none;
          Check(scenario_stub_->InjectFault(&inject, fault, &none), "scara-sim: inject a collision");
          std::printf("    (a collision injected while peg %d was held)\n", o_.collide_when_held);
          injected = true;
        }
      }
    }
    if (g_interrupted || Seconds(t0, Clock::now()) > 600) {
      agent_->Stop();  // SIGTERM: the agent stops the arm in a controlled way and reports ABORTED
      throw std::runtime_error(g_interrupted ? "interrupted" : "robot-agent ran over 10 minutes");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  agent_.reset();
  nlohmann::json agent;
  try {
    agent = nlohmann::json::parse(ReadFile(agent_out));
  } catch (const std::exception&) {
    agent = nlohmann::json::object();
  }

  scara::sim::v1::WorldState after;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    Check(scenario_stub_->GetWorld(&ctx, scara::sim::v1::GetWorldRequest(), &after), "scara-sim: world");
  }
  const auto t1 = Clock::now();

  // The truth judges each subtask (Table 7) and measures its trajectory (Tables 2-6): judge.cc.
  const demo::JudgedScene judged = demo::JudgeScene(goals, after, agent, skill, params, o_.chain_operations);
  const nlohmann::json& subtasks = judged.subtasks;
  const nlohmann::json& planned = judged.planned_path;
  nlohmann::json thinned = nlohmann::json::array();  // at most ~2000 points of the measured path
  const std::size_t every = std::max<std::size_t>(1, executed.size() / 2000);
  for (std::size_t k = 0; k < executed.size(); k += every) thinned.push_back(executed[k]);
  nlohmann::json result = {{"subtasks", subtasks},
                           {"planned_path", planned},
                           {"executed_path", thinned},
                           {"seconds", Seconds(t0, t1)},
                           {"agent_exit", code},
                           {"collisions", after.collisions()}};
  if (agent.contains("lateness_p99_ms")) result["lateness_p99_ms"] = agent["lateness_p99_ms"];
  if (agent.contains("plan_id")) result["plan_id"] = agent["plan_id"];
  for (const char* key : {"recoveries", "recaptures"}) {
    if (agent.contains(key)) result[key] = agent[key];
  }
  if (load.scene_case() == scara::sim::v1::LoadScenarioRequest::kExperiment) {
    result["experiment"] = load.experiment();
  } else {
    result["random_seed"] = load.random_seed();
  }
  return result;
}

int Demo::Run() {
  const auto t_start = Clock::now();
  std::printf("skill-demo: the whole cell on the simulator (seed %llu, %s mode, %s scenes); work directory %s\n",
              static_cast<unsigned long long>(o_.seed), o_.mode.c_str(), o_.scenes.c_str(), work_.c_str());
  std::fflush(stdout);

  // 1. The skill server and a cell token.
  server_ = std::make_unique<ChildProcess>(
      std::vector<std::string>{(bin_ / "server/skill-server").string(), "--data-dir", (work_ / "var").string(),
                               "--listen", "127.0.0.1:0"},
      logs_ / "skill-server.out", logs_ / "skill-server.log");
  server_address_ = server_->WaitForListening(std::chrono::seconds(30));
  for (int i = 0; i < 100 && operator_token_.empty(); ++i) {
    std::ifstream(work_ / "var/operator.token") >> operator_token_;
    if (operator_token_.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (operator_token_.empty()) throw std::runtime_error("skill-server wrote no operator.token");
  auto channel = grpc::CreateChannel(server_address_, grpc::InsecureChannelCredentials());
  skill_stub_ = v1::SkillService::NewStub(channel);
  Skillctl("token", {"token", "create", "cell", "--label", "skill-demo robot-agent"}, work_ / "cell.token");
  fs::permissions(work_ / "cell.token", fs::perms::owner_read | fs::perms::owner_write, fs::perm_options::replace);
  std::printf("  skill-server at %s (library %s)\n", server_address_.c_str(), (work_ / "var").c_str());

  // 2. Demonstrations and the skill.
  const auto t_learn0 = Clock::now();
  SkillctlOffline("simulate-demos", {"simulate", "demos", "--count", "10", "--seed", std::to_string(o_.seed), "--out",
                                     (work_ / "demos").string()});
  std::vector<std::string> upload = {"demo", "upload", kSkill};
  for (int i = 0; i < 10; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "demo_%03d.csv", i);
    upload.push_back((work_ / "demos" / name).string());
  }
  Skillctl("demo-upload", upload);
  Skillctl("skill-learn", {"skill", "learn", kSkill});
  const auto t_learn1 = Clock::now();
  std::printf("  learned skill '%s' from 10 simulated demonstrations in %.1f s\n", kSkill, Seconds(t_learn0, t_learn1));

  // 3. The camera's calibration and the task from the demonstration video.
  SkillctlOffline("simulate-scenes", {"simulate", "scenes", "--seed", std::to_string(o_.seed), "--quality", "60",
                                      "--style", o_.scenes, "--out", (work_ / "scenes").string()});
  Skillctl("calibration-put", {"calibration", "put", (work_ / "scenes/calibration.yaml").string()});
  std::vector<std::string> task_learn = {"task", "learn", kTask, "--video", (work_ / "scenes/demo.avi").string()};
  if (o_.chain_operations) task_learn.push_back("--chain-operations");
  // Both styles with the default, automatic change threshold (GoalLearningParams::change_threshold).
  Skillctl("task-learn", task_learn);
  const auto t_task = Clock::now();
  std::printf("  learned task '%s' from the demonstration video in %.1f s\n", kTask, Seconds(t_learn1, t_task));

  v1::GetSkillRequest sreq;
  sreq.set_skill(kSkill);
  v1::Skill skill_message;
  Check(skill_stub_->GetSkill(Context().get(), sreq, &skill_message), "skill-server: get skill");
  const learning::SkillModel skill = codec::DecodeSkill(skill_message);
  const learning::GoalLearningParams params;  // the task's defaults (initial and final points)

  // 4. The cell.
  std::vector<std::string> sim_args = {(bin_ / "sim/scara_sim/scara-sim").string(), "--listen", "127.0.0.1:0",
                                       "--mode", o_.mode, "--speed", std::to_string(o_.speed), "--scenes", o_.scenes};
  sim_ = std::make_unique<ChildProcess>(sim_args, logs_ / "scara-sim.out", logs_ / "scara-sim.log");
  sim_address_ = sim_->WaitForListening(std::chrono::seconds(30));
  auto sim_channel = grpc::CreateChannel(sim_address_, grpc::InsecureChannelCredentials());
  scenario_stub_ = scara::sim::v1::Scenario::NewStub(sim_channel);
  controller_stub_ = scara::v1::Controller::NewStub(sim_channel);
  std::printf("  scara-sim (%s) at %s\n\n", o_.mode.c_str(), sim_address_.c_str());
  std::fflush(stdout);

  nlohmann::json experiments = nlohmann::json::array();
  int succeeded = 0, total = 0;
  const auto run = [&](const scara::sim::v1::LoadScenarioRequest& load, const std::string& label) {
    nlohmann::json r = RunScene(load, label, skill, params);
    int ok = 0;
    for (const auto& s : r["subtasks"]) ok += s["success"].get<bool>() ? 1 : 0;
    succeeded += ok;
    total += static_cast<int>(r["subtasks"].size());
    std::printf("  %s: %d of %zu subtasks succeeded in %.1f s\n", label.c_str(), ok, r["subtasks"].size(),
                r["seconds"].get<double>());
    for (const auto& s : r["subtasks"]) {
      if (!s["success"].get<bool>()) {
        std::printf("    subtask %d failed: %s\n", s["operation"].get<int>(), s.value("reason", "").c_str());
      }
    }
    std::fflush(stdout);
    return r;
  };
  if (o_.random > 0) {
    nlohmann::json scenes = nlohmann::json::array();
    for (int k = o_.random_first; k < o_.random_first + o_.random; ++k) {
      scara::sim::v1::LoadScenarioRequest load;
      load.set_random_seed(o_.seed * 1000 + static_cast<std::uint64_t>(k));
      char label[32];
      std::snprintf(label, sizeof label, "random_%03d", k);
      scenes.push_back(run(load, label));
    }
    const auto t_end = Clock::now();
    const double rate = total > 0 ? static_cast<double>(succeeded) / total : 0.0;
    std::printf("\n%d random scenes (%s mode, %s scenes): %d of %d subtasks succeeded (%.2f%%) in %.1f s\n",
                o_.random, o_.mode.c_str(), o_.scenes.c_str(), succeeded, total, 100.0 * rate, Seconds(t_task, t_end));
    if (!o_.out.empty()) {
      nlohmann::json summary = {{"random_scenes", scenes}, {"success_rate", rate}, {"seed", o_.seed},
                                {"mode", o_.mode}, {"scenes", o_.scenes}, {"seconds", Seconds(t_start, t_end)}};
      std::ofstream(fs::path(o_.out) / "summary.json") << summary.dump(2) << "\n";
      std::printf("Wrote %s/summary.json\n", o_.out.c_str());
    }
    return succeeded == total ? 0 : 3;
  }
  for (int e : o_.experiments) {
    scara::sim::v1::LoadScenarioRequest load;
    load.set_experiment(static_cast<std::uint32_t>(e));
    load.set_seed(o_.seed);
    experiments.push_back(run(load, "exp" + std::to_string(e)));
  }

  // 5. The paper's tables for this run.
  std::printf("\nTable 7: success per subtask and experiment (%s mode, %s scenes, clearance 2 mm)\n", o_.mode.c_str(),
              o_.scenes.c_str());
  std::printf("  %-12s", "subtask");
  for (const auto& r : experiments) std::printf("  exp %d", r["experiment"].get<int>());
  std::printf("\n");
  for (int op = 0; op < 4; ++op) {
    std::printf("  %-12d", op + 1);
    for (const auto& r : experiments) {
      const auto& subs = r["subtasks"];
      std::printf("  %5s", op < static_cast<int>(subs.size()) ? (subs[op]["success"].get<bool>() ? "yes" : "NO") : "-");
    }
    std::printf("\n");
  }
  const double rate = total > 0 ? static_cast<double>(succeeded) / total : 0.0;
  std::printf("  success: %d of %d (%.1f%%; the paper: 20 of 24)\n", succeeded, total, 100.0 * rate);

  paper::PrintTables2To6(experiments, o_.chain_operations, stdout);
  const auto t_end = Clock::now();
  std::printf("\nTimings: learn skill %.1f s, learn task %.1f s, experiments %.1f s, total %.1f s\n",
              Seconds(t_learn0, t_learn1), Seconds(t_learn1, t_task), Seconds(t_task, t_end), Seconds(t_start, t_end));

  if (!o_.out.empty()) {
    nlohmann::json summary = {{"experiments", experiments},
                              {"success_rate", rate},
                              {"seed", o_.seed},
                              {"mode", o_.mode},
                              {"scenes", o_.scenes},
                              {"chain_operations", o_.chain_operations},
                              {"similarity_normalisation", learning::kSimilarityNormalisation},
                              {"smoothness_unit", learning::kSmoothnessUnit},
                              {"tables_2_6", paper::Tables2To6Json(experiments)},
                              {"seconds", Seconds(t_start, t_end)}};
    std::ofstream(fs::path(o_.out) / "summary.json") << summary.dump(2) << "\n";
    Skillctl("skill-export", {"skill", "export", kSkill, "--out", (fs::path(o_.out) / "skill.json").string()});
    std::printf("Wrote %s/summary.json and skill.json (logs in %s)\n", o_.out.c_str(), logs_.c_str());
  }
  return succeeded == total ? 0 : 3;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"skill-demo: the whole product on the simulated cell: learn from simulated demonstrations, then "
               "let the robot agent assemble the paper's six experiments in the simulator"};
  Options o;
  skill::cli::Prepare(app, "skill-demo");
  app.add_option("--out", o.out, "directory for summary.json, skill.json and the run's files (run/)");
  app.add_option("--seed", o.seed, "seed of the demonstrations, the lighting and experiments 2-6's scenes")
      ->capture_default_str();
  app.add_option("--mode", o.mode, "scara-sim mode")->check(CLI::IsMember({"physics", "kinematic"}))->capture_default_str();
  app.add_option("--scenes", o.scenes,
                 "how the top camera sees the cell: rendered, or photo (textures from real photographs and a real "
                 "camera's faults, in the demonstration video and in every scene; skillctl simulate scenes --style, "
                 "scara-sim --scenes)")
      ->check(CLI::IsMember({"rendered", "photo"}))
      ->capture_default_str();
  app.add_option("--speed", o.speed, "scara-sim's clock against wall time (0: as fast as it computes)")
      ->capture_default_str();
  app.add_option("--experiments", o.experiments, "which experiments, 1..6")->check(CLI::Range(1, 6))->expected(1, 6);
  app.add_option("--bin-dir", o.bin_dir, "the build directory holding server/, sim/ and client/ (default: this "
                                         "program's)");
  app.add_option("--random", o.random, "instead of the six experiments, this many seeded random scenes (the "
                                      "scenes' seeds: 1000 * seed + k)")
      ->check(CLI::Range(0, 100000));
  app.add_option("--random-first", o.random_first, "the first random scene's k (to rerun scene k alone: --random 1 "
                                                  "--random-first k)")
      ->check(CLI::Range(0, 999))
      ->capture_default_str();
  app.add_flag("--chain-operations", o.chain_operations,
               "learn the task with chained operations: operations 2-4 start at P_final, where the previous one "
               "ended (beyond the paper; default: paper Algorithm 2, every operation from P_initial, a transfer "
               "move P_final -> P_initial between operations)");
  app.add_flag("--keep", o.keep, "keep the temporary work directory (without --out)");
  app.add_option("--limit-fraction", o.limit_fraction, "robot-agent's joint speed and acceleration fraction of the "
                                                     "limits (default: 0.5 in physics, 1 in kinematic mode)");
  app.add_option("--recover", o.recover, "robot-agent's --recover (none, jams or faults; default: the agent's, jams)")
      ->check(CLI::IsMember({"none", "jams", "faults"}));
  app.add_option("--hide-from-agent", o.hide_from_agent, "for tests: the agent's first capture of each scene does "
                 "not show this peg (0..3), as if a hand covered it")
      ->check(CLI::Range(0, 3));
  app.add_option("--hidden-captures", o.hidden_captures, "for tests: with --hide-from-agent, this many of the agent's "
                 "captures in each scene do not show the peg")
      ->capture_default_str()
      ->check(CLI::Range(1, 10));
  app.add_option("--collide-when-held", o.collide_when_held, "for tests: make an obstacle hit the arm as soon as it "
                                                             "holds this peg (0..3), in every scene")
      ->check(CLI::Range(0, 3));
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;
  if (o.limit_fraction < 0.0) o.limit_fraction = o.mode == "physics" ? 0.5 : 1.0;
  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  try {
    if (!o.out.empty()) std::filesystem::create_directories(o.out);
    Demo demo(o);
    return demo.Run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-demo: error: %s\n", e.what());
    return g_interrupted ? 130 : 1;
  }
}
