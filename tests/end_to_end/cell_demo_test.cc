// The whole product end to end, as the README's main job runs it (issue 5, acceptance 6): skill-demo starts the
// real skill-server and scara-sim processes, learns the skill and the task through skillctl, and robot-agent
// assembles the experiments; the simulator's truth judges every subtask. Kinematic mode for all six
// experiments, physics (MuJoCo) for one, within the CI budget.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "client/process.h"

namespace skill {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("skill_cell_demo_test_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::string Tail(const fs::path& path) {
  std::ifstream f(path);
  std::string all((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  return all.size() > 3000 ? all.substr(all.size() - 3000) : all;
}

// Runs skill-demo with `args` into a fresh directory and returns its summary.json.
nlohmann::json RunDemo(const std::string& name, std::vector<std::string> args, int* exit_code,
                       int expected_code = 0) {
  const fs::path out = TempDir(name);
  std::vector<std::string> argv = {std::string(SKILL_BINARY_DIR) + "/client/skill-demo", "--out", out.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  *exit_code = client::RunToEnd(argv, out / "demo.out", out / "demo.err", std::chrono::seconds(900));
  std::ifstream f(out / "summary.json");
  EXPECT_TRUE(f.good()) << "no summary.json; stdout:\n" << Tail(out / "demo.out") << "\nstderr:\n" << Tail(out / "demo.err");
  if (!f.good()) return nlohmann::json::object();
  nlohmann::json summary = nlohmann::json::parse(f);
  if (!::testing::Test::HasFailure() && *exit_code == expected_code) fs::remove_all(out);
  else std::fprintf(stderr, "kept %s for inspection\n%s\n", out.c_str(), Tail(out / "demo.out").c_str());
  return summary;
}

int CountSucceeded(const nlohmann::json& summary, int* total) {
  int ok = 0;
  *total = 0;
  for (const auto& e : summary["experiments"]) {
    for (const auto& s : e["subtasks"]) {
      ++*total;
      ok += s["success"].get<bool>() ? 1 : 0;
      if (!s["success"].get<bool>()) {
        ADD_FAILURE() << "experiment " << e["experiment"] << " subtask " << s["operation"] << ": "
                      << s.value("reason", std::string("?"));
      }
    }
  }
  return ok;
}

TEST(CellDemoTest, KinematicModeAssemblesAllSixExperiments) {
  int code = -1;
  const nlohmann::json summary = RunDemo("kinematic", {"--mode", "kinematic", "--seed", "1", "--speed", "0"}, &code);
  EXPECT_EQ(code, 0);
  ASSERT_EQ(summary["experiments"].size(), 6u);
  int total = 0;
  EXPECT_EQ(CountSucceeded(summary, &total), 24);
  EXPECT_EQ(total, 24);
  EXPECT_DOUBLE_EQ(summary["success_rate"].get<double>(), 1.0);
  // Similarity (eq. 13, normalised (1 + cos) / 2) of each subtask's concatenated phases against the skill's
  // concatenated GMR reference: every operation starts at P_initial (paper Algorithm 2), as the demonstrations
  // did, so every subtask resembles the demonstration (measured 0.81-0.96; the paper 0.885-0.918), and the
  // quintic baseline is smoother.
  for (const auto& e : summary["experiments"]) {
    for (const auto& s : e["subtasks"]) {
      ASSERT_TRUE(s["similarity"].is_number());
      const double similarity = s["similarity"].get<double>();
      EXPECT_GT(similarity, 0.75) << "experiment " << e["experiment"] << " subtask " << s["operation"];
      EXPECT_LE(similarity, 1.0);
      EXPECT_DOUBLE_EQ(similarity, 0.5 * (1.0 + s["similarity_raw"].get<double>()));
      EXPECT_GT(s["smoothness"].get<double>(), s["quintic_smoothness"].get<double>());
    }
  }
}

TEST(CellDemoTest, PhysicsModeAssemblesOneExperiment) {
  int code = -1;
  const nlohmann::json summary = RunDemo("physics", {"--mode", "physics", "--seed", "1", "--experiments", "3", "--speed", "3"}, &code);
  EXPECT_EQ(code, 0);
  ASSERT_EQ(summary["experiments"].size(), 1u);
  int total = 0;
  EXPECT_EQ(CountSucceeded(summary, &total), 4);
  EXPECT_EQ(total, 4);
}

TEST(CellDemoTest, TheAgentRecoversFromAFaultAndGoesOnWithTheOperationsLeft) {
  // An obstacle hits the arm as soon as it holds peg 1 (operation 2): the controller faults, and robot-agent
  // --recover faults resets it, lets go, lifts, captures the scene again and executes operations 3 and 4.
  // And (issue 13, in the same run to keep the suite short) the agent's first capture does not show peg 2
  // (operation 3's pick): the first plan skips operation 3, and the capture after the recovery, which shows it,
  // plans it with operation 4.
  int code = -1;
  const nlohmann::json summary =
      RunDemo("recover", {"--mode", "kinematic", "--seed", "1", "--experiments", "1", "--speed", "3", "--recover",
                          "faults", "--collide-when-held", "1", "--hide-from-agent", "2"},
              &code, 3);
  EXPECT_EQ(code, 3);  // a subtask failed
  ASSERT_EQ(summary["experiments"].size(), 1u);
  EXPECT_EQ(summary["experiments"][0].value("recoveries", -1), 1) << summary["experiments"][0].dump();
  EXPECT_EQ(summary["experiments"][0].value("recaptures", -1), 1) << summary["experiments"][0].dump();
  const auto& subtasks = summary["experiments"][0]["subtasks"];
  ASSERT_EQ(subtasks.size(), 4u);
  for (const auto& s : subtasks) {
    const int op = s["operation"].get<int>();
    if (op == 2) {
      EXPECT_FALSE(s["success"].get<bool>());
      EXPECT_NE(s.value("reason", "").find("FAULT_COLLISION"), std::string::npos) << s.dump();
    } else {
      EXPECT_TRUE(s["success"].get<bool>()) << s.dump();
    }
  }
}

}  // namespace
}  // namespace skill
