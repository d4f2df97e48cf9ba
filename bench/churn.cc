// skill-churn: the model cache's figure (issue 16, acceptance 4): a server that relearns and imports 1000 times
// holds its memory flat. It starts a skill-server, then per round imports a skill and a task (each a new version
// of its name, or of one of --names names in turn) and plans with both (the plan loads them: the skill decoded and
// its rollouts prepared, the task's observation patches decoded and their SIFT features computed); every
// --relearn-every rounds the skill is relearnt on the server (LearnSkill) instead of imported. It reports the
// server's resident memory every --every rounds and checks that, after the first --warmup rounds, it stays within
// --rss-tolerance of its value at the end of the warm-up.
//
//   skill-churn [--rounds 1000] [--warmup 100] [--every 50] [--names 1] [--relearn-every 100]
//               [--rss-tolerance 0.10] [--model-cache-mb 0 (the server's default)]
//
// Exit status 0 when every call succeeded and the RSS stayed within the tolerance.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>

#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "learning/skill_learner.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"
#include "vision/camera.h"
#include "vision/vsl.h"

namespace {

using namespace skill;
using Clock = std::chrono::steady_clock;

long RssKiB(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

std::unique_ptr<grpc::ClientContext> Authorized(const std::string& token, int seconds) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->AddMetadata("authorization", "Bearer " + token);
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

void Check(const grpc::Status& status, const std::string& what) {
  if (!status.ok()) {
    throw std::runtime_error(what + ": " + testing::StatusName(status.error_code()) + " " + status.error_message());
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"skill-churn: import, relearn and plan N rounds against a skill-server; its RSS over time"};
  int rounds = 1000, warmup = 100, every = 50, names = 1, relearn_every = 100, cache_mb = 0;
  double tolerance = 0.10;
  app.add_option("--rounds", rounds, "rounds of import skill + import task + plan")->capture_default_str()->check(CLI::Range(1, 1000000));
  app.add_option("--warmup", warmup, "rounds before the RSS reference is taken")->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--every", every, "report the RSS every this many rounds")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--names", names, "skill and task names used in turn")->capture_default_str()->check(CLI::Range(1, 10000));
  app.add_option("--relearn-every", relearn_every, "every this many rounds LearnSkill instead of ImportSkill (0: never)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--rss-tolerance", tolerance, "RSS growth allowed after the warm-up")->capture_default_str();
  app.add_option("--model-cache-mb", cache_mb, "the server's limits.model_cache_mb (0: its default)")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (warmup >= rounds) warmup = rounds / 2;

  try {
    const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                      ("skill-churn-" + std::to_string(getpid()));
    std::filesystem::create_directories(dir);
    std::string args;
    if (cache_mb > 0) {
      std::ofstream(dir / "churn.yaml") << "limits:\n  model_cache_mb: " << cache_mb << "\n";
      args = "--config " + (dir / "churn.yaml").string();
    }
    testing::ServerProcess server(dir / "data", args);
    auto stub = server.Stub();
    const std::string& token = server.operator_token();

    // The skill: learned here and imported; its demonstrations uploaded too, for the relearning rounds.
    std::vector<learning::Trajectory> demos;
    for (const auto& d : sim::SimulateDemonstrations(6, 5)) {
      demos.push_back(d.trajectory);
      if (relearn_every > 0) {
        for (int n = 0; n < names; ++n) {
          Check(testing::Upload(*stub, token, testing::UploadMessages("churn-skill-" + std::to_string(n),
                                                                      testing::ToSamples(d.trajectory))),
                "UploadDemonstration");
        }
      }
    }
    const std::string skill_json = codec::ToJson(codec::EncodeSkill(learning::LearnSkill(demos), "churn-skill", {}));
    const learning::CameraCalibration calibration = sim::TopDownKinectCalibration();
    const sim::TopCamera camera(calibration);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    std::vector<cv::Mat> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
    const learning::TaskModel task = learning::LearnGoals(keyframes, {}, calibration);
    const std::string task_json = codec::ToJson(codec::EncodeTask(task, "churn-task"));
    v1::PlanTaskRequest plan;
    plan.set_dt(0.02);
    const learning::GoalLearningParams& p = task.params;
    for (const learning::LearnedOperation& op : task.operations) {
      v1::ExplicitGoal* g = plan.mutable_explicit_goals()->add_operations();
      *g->mutable_pick() = codec::ToVector3(
          learning::PixelToTable(calibration, {op.pick_px.x, op.pick_px.y}, p.pick_surface_m) + p.pick_offset);
      *g->mutable_place() = codec::ToVector3(
          learning::PixelToTable(calibration, {op.place_px.x, op.place_px.y}, p.place_surface_m) + p.peg_offset);
    }
    std::printf("skill-churn: %d rounds (%d names, LearnSkill every %d), skill JSON %zu B, task JSON %zu B\n", rounds,
                names, relearn_every, skill_json.size(), task_json.size());
    std::printf("%8s %10s %10s %10s\n", "round", "rss_MiB", "elapsed_s", "plan_ms");

    const auto start = Clock::now();
    long reference = -1, peak_after = 0, first = RssKiB(server.pid());
    double plan_ms_window = 0.0;
    int relearns = 0;
    for (int round = 1; round <= rounds; ++round) {
      const std::string n = std::to_string(round % names);
      const std::string skill_name = "churn-skill-" + n, task_name = "churn-task-" + n;
      if (relearn_every > 0 && round % relearn_every == 0) {
        Check(testing::LearnSkill(*stub, token, skill_name, nullptr), "LearnSkill round " + std::to_string(round));
        ++relearns;
      } else {
        v1::ImportSkillRequest req;
        req.set_json(skill_json);
        req.set_rename(skill_name);
        v1::Skill resp;
        Check(stub->ImportSkill(Authorized(token, 60).get(), req, &resp), "ImportSkill round " + std::to_string(round));
      }
      {
        v1::ImportTaskRequest req;
        req.set_json(task_json);
        req.set_rename(task_name);
        v1::Task resp;
        Check(stub->ImportTask(Authorized(token, 60).get(), req, &resp), "ImportTask round " + std::to_string(round));
      }
      plan.set_skill(skill_name);
      plan.set_task(task_name);
      const auto t0 = Clock::now();
      {
        auto ctx = Authorized(token, 60);
        auto reader = stub->PlanTask(ctx.get(), plan);
        Check(testing::ReadAll<v1::PlanChunk>(reader), "PlanTask round " + std::to_string(round));
      }
      plan_ms_window += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      const long rss = RssKiB(server.pid());
      if (round == warmup) reference = rss;
      if (round > warmup) peak_after = std::max(peak_after, rss);
      if (round % every == 0 || round == rounds) {
        const int in_window = round % every == 0 ? every : round % every;
        std::printf("%8d %10.1f %10.1f %10.2f\n", round, rss / 1024.0,
                    std::chrono::duration<double>(Clock::now() - start).count(), plan_ms_window / in_window);
        std::fflush(stdout);
        plan_ms_window = 0.0;
      }
    }
    const bool healthy = server.Healthy();
    server.Stop();
    std::filesystem::remove_all(dir);
    if (reference <= 0) reference = first;
    const double growth = static_cast<double>(peak_after - reference) / static_cast<double>(reference);
    const bool flat = peak_after <= 0 || growth <= tolerance;
    std::printf("RSS at start %.1f MiB, after %d warm-up rounds %.1f MiB, peak after %.1f MiB: %+.1f%% (tolerance "
                "%.0f%%) %s; %d relearns; server %s\n",
                first / 1024.0, warmup, reference / 1024.0, peak_after / 1024.0, 100.0 * growth, 100.0 * tolerance,
                flat ? "flat" : "NOT flat", relearns, healthy ? "healthy" : "NOT healthy");
    return flat && healthy ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-churn: %s\n", e.what());
    return 1;
  }
}
