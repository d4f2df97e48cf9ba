// skillctl's online commands, run as the real program against a real skill-server process: their output
// contracts (JSON listings as one object, CSV headers), the token and role answers, exit status 2 with the
// server's status code name for a refused call and 1 for a local input error.
#include <sys/wait.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "tests/server/server_harness.h"

namespace skill {
namespace {

namespace fs = std::filesystem;

struct Result {
  int exit_code;
  std::string out;
  std::string err;
};

std::string Slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream s(text);
  for (std::string line; std::getline(s, line);) lines.push_back(line);
  return lines;
}

std::vector<double> CsvRow(const std::string& line) {
  std::vector<double> values;
  std::istringstream s(line);
  for (std::string field; std::getline(s, field, ',');) values.push_back(std::strtod(field.c_str(), nullptr));
  return values;
}

// One server and the simulated demonstrations for the whole suite; the scenes (~10 s to render) only for the test
// that needs them, once (ctest runs each test in a process of its own).
class SkillctlOnlineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(testing::TempDir("skillctl_online"));
    server_ = new testing::ServerProcess(*dir_ / "server");
    const Result demos = Run("simulate demos --count 6 --seed 2 --out " + Path("demos"));
    ready_ = demos.exit_code == 0;
    if (!ready_) std::fprintf(stderr, "simulate demos failed: %s\n", demos.err.c_str());
  }

  /// Renders the keyframes k0..k8.png, exp1..6.png and calibration.yaml into cell/ unless done already.
  static void RenderScenes() {
    static bool rendered = false;
    if (rendered) return;
    const Result scenes = Run("simulate scenes --seed 1 --out " + Path("cell") + " --quality 60");
    ASSERT_EQ(scenes.exit_code, 0) << scenes.err;
    rendered = true;
  }
  static void TearDownTestSuite() {
    delete server_;
    server_ = nullptr;
    fs::remove_all(*dir_);
    delete dir_;
  }
  void SetUp() override { ASSERT_TRUE(ready_) << "the simulated demonstrations could not be written"; }

  static std::string Path(const std::string& name) { return (*dir_ / name).string(); }
  static const std::string& OperatorToken() { return server_->operator_token(); }

  /// Runs skillctl with `args` in an environment without SKILL_SERVER and SKILL_TOKEN plus `env` ("A=b C=d").
  static Result Run(const std::string& args, const std::string& env = "") {
    static std::atomic<int> counter{0};
    const int n = counter++;
    const fs::path out = *dir_ / ("stdout." + std::to_string(n)), err = *dir_ / ("stderr." + std::to_string(n));
    const std::string cmd = "env -u SKILL_SERVER -u SKILL_TOKEN " + env + " " + std::string(SKILL_BINARY_DIR) +
                            "/client/skillctl " + args + " >" + out.string() + " 2>" + err.string() + " </dev/null";
    const int status = std::system(cmd.c_str());
    Result r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, Slurp(out), Slurp(err)};
    fs::remove(out);
    fs::remove(err);
    return r;
  }

  /// Runs an online command against the suite's server with `token` (the operator's by default).
  static Result Online(const std::string& args, const std::string& token = "") {
    return Run("--server " + server_->address() + " --token " + (token.empty() ? OperatorToken() : token) + " " +
               args);
  }

  static std::string DemoFiles() {
    std::string files;
    for (int i = 0; i < 6; ++i) files += " " + Path("demos/demo_00" + std::to_string(i) + ".csv");
    return files;
  }

  /// Uploads the six demonstrations as `skill` and learns it.
  static void UploadAndLearn(const std::string& skill) {
    const Result up = Online("demo upload " + skill + DemoFiles());
    ASSERT_EQ(up.exit_code, 0) << up.err;
    const Result learn = Online("skill learn " + skill);
    ASSERT_EQ(learn.exit_code, 0) << learn.err;
  }

  static fs::path* dir_;
  static testing::ServerProcess* server_;
  static bool ready_;
};

fs::path* SkillctlOnlineTest::dir_ = nullptr;
testing::ServerProcess* SkillctlOnlineTest::server_ = nullptr;
bool SkillctlOnlineTest::ready_ = false;

// Verifies demo upload (one stored id a file), demo list --json ({"demonstrations": [...]}), skill learn's summary,
// skill list --json ({"skills": [...]}), generate --csv (header, start and goal), pin, and export then import.
TEST_F(SkillctlOnlineTest, UploadsListsLearnsGeneratesExportsAndImports) {
  const Result up = Online("demo upload online-peg" + DemoFiles());
  ASSERT_EQ(up.exit_code, 0) << up.err;
  const std::vector<std::string> uploaded = Lines(up.out);
  ASSERT_EQ(uploaded.size(), 6u) << up.out;
  std::vector<std::string> ids;
  for (std::size_t i = 0; i < uploaded.size(); ++i) {
    unsigned long long id = 0;
    ASSERT_EQ(std::sscanf(uploaded[i].c_str(), "demonstration %llu:", &id), 1) << uploaded[i];
    ids.push_back(std::to_string(id));
    EXPECT_NE(uploaded[i].find("demo_00" + std::to_string(i) + ".csv"), std::string::npos) << uploaded[i];
  }

  const Result list = Online("demo list online-peg --json");
  ASSERT_EQ(list.exit_code, 0) << list.err;
  const nlohmann::json demos = nlohmann::json::parse(list.out);
  ASSERT_EQ(demos.size(), 1u);
  ASSERT_EQ(demos["demonstrations"].size(), 6u);
  for (std::size_t i = 0; i < 6; ++i) {
    const auto& d = demos["demonstrations"][i];
    EXPECT_EQ(d["id"], ids[i]);  // protobuf's JSON mapping writes uint64 as a string
    EXPECT_EQ(d["skill"], "online-peg");
    EXPECT_EQ(d["frame"], "FRAME_BASE");
    EXPECT_EQ(d["source"], Path("demos/demo_00" + std::to_string(i) + ".csv"));
    EXPECT_GT(d["samples"].get<int>(), 50);
  }

  const Result learn = Online("skill learn online-peg");
  ASSERT_EQ(learn.exit_code, 0) << learn.err;
  EXPECT_NE(learn.out.find("skill online-peg version 1"), std::string::npos) << learn.out;
  EXPECT_NE(learn.out.find("learned from 6 demonstrations"), std::string::npos) << learn.out;
  for (const char* phase : {"approach-pick", "arrive-place", "withdraw"}) {
    EXPECT_NE(learn.out.find(phase), std::string::npos) << learn.out;
  }
  EXPECT_TRUE(learn.err.empty()) << "no progress line without a terminal: " << learn.err;

  const Result skills = Online("skill list --json");
  ASSERT_EQ(skills.exit_code, 0) << skills.err;
  const nlohmann::json listed = nlohmann::json::parse(skills.out);
  bool found = false;
  for (const auto& s : listed["skills"]) {
    if (s["name"] != "online-peg") continue;
    found = true;
    EXPECT_EQ(s["latest_version"], 1);
    EXPECT_EQ(s["demonstrations"], 6);
  }
  EXPECT_TRUE(found) << skills.out;

  const Result gen = Online("generate online-peg --phase approach-pick --start 0.15,-0.30,0.15 --goal 0.30,0,0.05 "
                            "--dt 0.02 --csv");
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  const std::vector<std::string> rows = Lines(gen.out);
  ASSERT_GE(rows.size(), 20u);
  // The columns of plan --csv (README, "JSON output"): one operation, one phase.
  EXPECT_EQ(rows[0], "t,x,y,z,vx,vy,vz,r,operation,phase");
  EXPECT_NE(rows[1].find(",1,approach-pick"), std::string::npos) << rows[1];
  const auto numbers = [](const std::string& row) { return CsvRow(row.substr(0, row.rfind(','))); };
  const std::vector<double> first = numbers(rows[1]), last = numbers(rows.back());
  ASSERT_EQ(first.size(), 9u);
  EXPECT_NEAR(first[0], 0.0, 1e-12);
  EXPECT_NEAR(first[1], 0.15, 1e-9);
  EXPECT_NEAR(first[2], -0.30, 1e-9);
  EXPECT_NEAR(first[3], 0.15, 1e-9);
  EXPECT_NEAR(numbers(rows[2])[0], 0.02, 1e-6);
  EXPECT_NEAR(last[1], 0.30, 2e-3);
  EXPECT_NEAR(last[2], 0.0, 2e-3);
  EXPECT_NEAR(last[3], 0.05, 2e-3);

  const Result show = Online("skill show online-peg --json");
  ASSERT_EQ(show.exit_code, 0) << show.err;
  const nlohmann::json skill = nlohmann::json::parse(show.out);
  EXPECT_EQ(skill["name"], "online-peg");
  EXPECT_EQ(skill["primitives"].size(), 3u);

  // Relearning adds version 2; pinning version 1 makes it the one served.
  ASSERT_EQ(Online("skill learn online-peg").exit_code, 0);
  const Result pin = Online("skill pin online-peg 1");
  ASSERT_EQ(pin.exit_code, 0) << pin.err;
  EXPECT_EQ(pin.out, "skill online-peg: version 1 pinned (latest 2)\n");
  const Result pinned = Online("skill show online-peg --json");
  ASSERT_EQ(pinned.exit_code, 0) << pinned.err;
  EXPECT_EQ(nlohmann::json::parse(pinned.out)["version"], 1);

  ASSERT_EQ(Online("skill export online-peg --out " + Path("online-peg.json")).exit_code, 0);
  const Result imported = Online("skill import " + Path("online-peg.json") + " --rename online-peg-copy");
  ASSERT_EQ(imported.exit_code, 0) << imported.err;
  EXPECT_NE(imported.out.find("skill online-peg-copy version 1"), std::string::npos) << imported.out;
  const Result again = Online("generate online-peg-copy --phase approach-pick --start 0.15,-0.30,0.15 --goal "
                              "0.30,0,0.05 --dt 0.02 --csv");
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(again.out, gen.out) << "the imported skill generates the same trajectory";
}

// Verifies token create (the secret alone on stdout), that a cell token may read but not upload
// (PERMISSION_DENIED, exit 2), that a wrong token gets UNAUTHENTICATED, and the other ways to give server and token.
TEST_F(SkillctlOnlineTest, TokensAndRolesDecideWhoMayCall) {
  const Result created = Online("token create cell --label online-test");
  ASSERT_EQ(created.exit_code, 0) << created.err;
  const std::vector<std::string> lines = Lines(created.out);
  ASSERT_EQ(lines.size(), 1u) << created.out;
  const std::string cell = lines[0];
  EXPECT_GE(cell.size(), 20u);
  EXPECT_NE(created.err.find("role cell"), std::string::npos) << created.err;

  const Result read = Online("skill list --json", cell);
  EXPECT_EQ(read.exit_code, 0) << read.err;
  EXPECT_TRUE(nlohmann::json::parse(read.out).contains("skills"));

  const Result upload = Online("demo upload denied " + Path("demos/demo_000.csv"), cell);
  EXPECT_EQ(upload.exit_code, 2);
  EXPECT_EQ(upload.err.rfind("skillctl: error: PERMISSION_DENIED: ", 0), 0u) << upload.err;
  EXPECT_NE(upload.err.find("UploadDemonstration"), std::string::npos) << upload.err;

  const Result wrong = Online("skill list", "not-a-token");
  EXPECT_EQ(wrong.exit_code, 2);
  EXPECT_EQ(wrong.err.rfind("skillctl: error: UNAUTHENTICATED: ", 0), 0u) << wrong.err;

  // --token-file (first line) and the environment variables.
  std::ofstream(Path("cell.token")) << cell << "\nignored second line\n";
  const Result from_file = Run("--server " + server_->address() + " --token-file " + Path("cell.token") + " skill list");
  EXPECT_EQ(from_file.exit_code, 0) << from_file.err;
  const Result from_env = Run("token list --json", "SKILL_SERVER=" + server_->address() + " SKILL_TOKEN=" + OperatorToken());
  ASSERT_EQ(from_env.exit_code, 0) << from_env.err;
  bool listed = false;
  const nlohmann::json tokens = nlohmann::json::parse(from_env.out);
  for (const auto& t : tokens["tokens"]) {
    listed = listed || (t["role"] == "ROLE_CELL" && t["label"] == "online-test");
  }
  EXPECT_TRUE(listed) << from_env.out;
  const Result cell_lists_tokens = Run("token list", "SKILL_SERVER=" + server_->address() + " SKILL_TOKEN=" + cell);
  EXPECT_EQ(cell_lists_tokens.exit_code, 2);
  EXPECT_EQ(cell_lists_tokens.err.rfind("skillctl: error: PERMISSION_DENIED: ", 0), 0u) << cell_lists_tokens.err;

  const Result no_token = Run("skill list", "SKILL_SERVER=" + server_->address());
  EXPECT_EQ(no_token.exit_code, 2);
  EXPECT_NE(no_token.err.find("UNAUTHENTICATED"), std::string::npos) << no_token.err;
}

// Verifies calibration put and get (the YAML comes back byte for byte), task learn from rendered keyframes,
// task list --json, the online goals generalize (the offline command's JSON fields and values), and plan --json
// and --csv on an experiment image.
TEST_F(SkillctlOnlineTest, LearnsATaskFromKeyframesAndPlansIt) {
  ASSERT_NO_FATAL_FAILURE(RenderScenes());
  ASSERT_NO_FATAL_FAILURE(UploadAndLearn("plan-peg"));

  const Result put = Online("calibration put " + Path("cell/calibration.yaml"));
  ASSERT_EQ(put.exit_code, 0) << put.err;
  EXPECT_NE(put.out.find("1920x1080"), std::string::npos) << put.out;
  ASSERT_EQ(Online("calibration get --out " + Path("calibration-back.yaml")).exit_code, 0);
  EXPECT_EQ(Slurp(Path("calibration-back.yaml")), Slurp(Path("cell/calibration.yaml")));

  std::string keyframes;
  for (int k = 0; k <= 8; ++k) keyframes += " " + Path("cell/k" + std::to_string(k) + ".png");
  const Result learn = Online("task learn pegs --keyframes" + keyframes);
  ASSERT_EQ(learn.exit_code, 0) << learn.err;
  EXPECT_NE(learn.out.find("task pegs version 1"), std::string::npos) << learn.out;
  EXPECT_NE(learn.out.find("4 operations from keyframes"), std::string::npos) << learn.out;

  const Result tasks = Online("task list --json");
  ASSERT_EQ(tasks.exit_code, 0) << tasks.err;
  const nlohmann::json listed = nlohmann::json::parse(tasks.out);
  ASSERT_EQ(listed["tasks"].size(), 1u) << tasks.out;
  EXPECT_EQ(listed["tasks"][0]["name"], "pegs");
  EXPECT_EQ(listed["tasks"][0]["operations"], 4);

  // goals generalize: online (no --calibration) and offline (the exported task, the YAML) agree field by field.
  const std::string image = Path("cell/exp1.png");
  const Result online = Online("goals generalize pegs --image " + image + " --json");
  ASSERT_EQ(online.exit_code, 0) << online.err;
  ASSERT_EQ(Online("task export pegs --out " + Path("pegs.json")).exit_code, 0);
  const Result offline = Run("goals generalize " + Path("pegs.json") + " --image " + image + " --calibration " +
                             Path("cell/calibration.yaml") + " --json");
  ASSERT_EQ(offline.exit_code, 0) << offline.err;
  nlohmann::json a = nlohmann::json::parse(online.out), b = nlohmann::json::parse(offline.out);
  ASSERT_EQ(a["operations"].size(), 4u);
  EXPECT_GT(a["seconds"].get<double>(), 0.0);
  a.erase("seconds");
  b.erase("seconds");
  EXPECT_EQ(a, b) << "online:\n" << a.dump(1) << "\noffline:\n" << b.dump(1);

  const Result plan = Online("plan pegs --skill plan-peg --image " + image + " --dt 0.05 --json");
  ASSERT_EQ(plan.exit_code, 0) << plan.err;
  const nlohmann::json p = nlohmann::json::parse(plan.out);
  EXPECT_EQ(p["task"], "pegs");
  EXPECT_EQ(p["skill"], "plan-peg");
  EXPECT_EQ(p["goals"]["operations"].size(), 4u);
  EXPECT_EQ(p["gripper_events"].size(), 8u);
  ASSERT_GT(p["points"].size(), 100u);
  EXPECT_NEAR(p["points"][1]["t"].get<double>(), 0.05, 1e-9);
  for (std::size_t i = 0; i < 4; ++i) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_DOUBLE_EQ(p["goals"]["operations"][i]["pick"]["point"][k].get<double>(),
                       a["operations"][i]["pick_m"][k].get<double>());
    }
  }

  const Result csv = Online("plan pegs --skill plan-peg --image " + image + " --dt 0.05 --csv");
  ASSERT_EQ(csv.exit_code, 0) << csv.err;
  const std::vector<std::string> rows = Lines(csv.out);
  EXPECT_EQ(rows[0], "t,x,y,z,vx,vy,vz,r,operation,phase");
  EXPECT_EQ(rows.size(), p["points"].size() + 1);
  EXPECT_NE(rows[1].find(",1,approach-pick"), std::string::npos) << rows[1];
  EXPECT_NE(rows.back().find(",4,withdraw"), std::string::npos) << rows.back();

  // A scene without the blue peg (keyframe 1: lifted out of view): the plan fails naming operation 1, unless
  // --skip-unfound plans the other three.
  const std::string no_blue = Path("cell/k1.png");
  const Result refused = Online("plan pegs --skill plan-peg --image " + no_blue + " --dt 0.05 --json");
  EXPECT_EQ(refused.exit_code, 2) << refused.out;
  EXPECT_NE(refused.err.find("FAILED_PRECONDITION"), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("operation 1: pick not found"), std::string::npos) << refused.err;
  const Result skipped = Online("plan pegs --skill plan-peg --image " + no_blue + " --dt 0.05 --skip-unfound --json");
  ASSERT_EQ(skipped.exit_code, 0) << skipped.err;
  const nlohmann::json q = nlohmann::json::parse(skipped.out);
  ASSERT_EQ(q["goals"]["operations"].size(), 4u);
  EXPECT_FALSE(q["goals"]["operations"][0]["pick"].value("found", false)) << q["goals"]["operations"][0].dump();
  EXPECT_EQ(q["gripper_events"].size(), 6u);
  std::set<int> planned;
  for (const auto& point : q["points"]) planned.insert(point["operation"].get<int>());
  EXPECT_EQ(planned, (std::set<int>{2, 3, 4}));
}

// Verifies the exit statuses: 2 with "CODE: message" for what the server refuses or cannot be reached, 1 for a
// local input error before anything is sent.
TEST_F(SkillctlOnlineTest, ServerErrorsExitTwoAndLocalErrorsExitOne) {
  const Result missing = Online("skill show no-such-skill");
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_EQ(missing.err, "skillctl: error: NOT_FOUND: skill 'no-such-skill' not found\n");

  // The task is looked up before the image is decoded: any bytes do.
  const Result unknown_task = Online("plan no-such-task --skill no-such-skill --image " + Path("demos/demo_000.csv"));
  EXPECT_EQ(unknown_task.exit_code, 2);
  EXPECT_EQ(unknown_task.err.rfind("skillctl: error: NOT_FOUND: ", 0), 0u) << unknown_task.err;

  const Result bad_file = Online("demo upload x " + Path("no-such.csv"));
  EXPECT_EQ(bad_file.exit_code, 1);
  EXPECT_NE(bad_file.err.find("no-such.csv"), std::string::npos) << bad_file.err;

  const Result bad_phase = Online("generate x --phase sideways --start 0,0,0 --goal 1,1,1");
  EXPECT_EQ(bad_phase.exit_code, 1);
  EXPECT_NE(bad_phase.err.find("--phase: 'sideways'"), std::string::npos) << bad_phase.err;

  const Result no_server = Run("skill list");
  EXPECT_EQ(no_server.exit_code, 1);
  EXPECT_NE(no_server.err.find("SKILL_SERVER"), std::string::npos) << no_server.err;

  // A port nobody listens on: the server cannot be reached.
  const Result unreachable = Run("--server 127.0.0.1:1 --token x skill list");
  EXPECT_EQ(unreachable.exit_code, 2);
  EXPECT_EQ(unreachable.err.rfind("skillctl: error: UNAVAILABLE: ", 0), 0u) << unreachable.err;
}

// Verifies that backup streams a complete SQLite file and refuses to overwrite an existing one.
TEST_F(SkillctlOnlineTest, BackupWritesTheLibraryAndNeverOverwrites) {
  const std::string out = Path("library-backup.sqlite3");
  const Result backup = Online("backup --out " + out);
  ASSERT_EQ(backup.exit_code, 0) << backup.err;
  const std::string bytes = Slurp(out);
  ASSERT_GE(bytes.size(), 4096u);
  EXPECT_EQ(bytes.substr(0, 16), std::string("SQLite format 3\0", 16));
  EXPECT_FALSE(fs::exists(out + ".partial"));

  const Result again = Online("backup --out " + out);
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("exists"), std::string::npos) << again.err;
  EXPECT_EQ(Slurp(out), bytes) << "the existing file is untouched";
}

}  // namespace
}  // namespace skill
