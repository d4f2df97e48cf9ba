// skillctl's offline commands, run as the real program: their output contracts and their answers to bad
// input (one clear message naming the file, the line and the value, and a non-zero exit).
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;

struct Result {
  int exit_code;
  std::string out;
  std::string err;
};

class SkillctlTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("skillctl_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::string Write(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name), std::ios::binary) << text;
    return Path(name);
  }

  Result Run(const std::string& args) const {
    const std::string out = Path("stdout"), err = Path("stderr");
    const std::string cmd = std::string(SKILL_BINARY_DIR) + "/client/skillctl " + args + " >" + out + " 2>" + err;
    const int status = std::system(cmd.c_str());
    auto slurp = [](const std::string& p) {
      std::ifstream f(p);
      return std::string(std::istreambuf_iterator<char>(f), {});
    };
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(out), slurp(err)};
  }

  fs::path dir_;
};

// Verifies the contract of simulate demos, segment --json, learn and rollout --csv end to end.
TEST_F(SkillctlTest, OfflinePipelineContracts) {
  ASSERT_EQ(Run("simulate demos --count 6 --seed 3 --out " + Path("demos")).exit_code, 0);
  ASSERT_TRUE(fs::exists(Path("demos/truth.json")));
  std::ifstream first(Path("demos/demo_000.csv"));
  std::string header;
  std::getline(first, header);
  EXPECT_EQ(header, "t,x,y,z");
  const nlohmann::json truth = nlohmann::json::parse(std::ifstream(Path("demos/truth.json")));
  ASSERT_EQ(truth["demos"].size(), 6u);

  std::string files;
  for (int i = 0; i < 6; ++i) files += " " + Path("demos/demo_00" + std::to_string(i) + ".csv");
  const Result seg = Run("segment" + files + " --rate 15 --json");
  ASSERT_EQ(seg.exit_code, 0) << seg.err;
  const nlohmann::json j = nlohmann::json::parse(seg.out);
  ASSERT_EQ(j["demos"].size(), 6u);
  for (std::size_t d = 0; d < 6; ++d) {
    const auto& demo = j["demos"][d];
    EXPECT_EQ(demo["source"], Path("demos/demo_00" + std::to_string(d) + ".csv"));
    const std::array<const char*, 3> names = {"approach-pick", "arrive-place", "withdraw"};
    for (int p = 0; p < 3; ++p) {
      const auto& phase = demo["phases"][p];
      EXPECT_EQ(phase["name"], names[p]);
      EXPECT_LT(phase["start_index"].get<int>(), phase["end_index"].get<int>());
      EXPECT_LE(phase["end_index"].get<int>(), 99);
      EXPECT_LT(phase["start_s"].get<double>(), phase["end_s"].get<double>());
    }
    // The truth's boundaries, for the record: within 3 steps (the bar of 2 is measured on 200 in learning_tests).
    for (int b = 0; b < 4; ++b) {
      const int found = b == 0 ? demo["phases"][0]["end_index"].get<int>()
                        : b == 1 ? demo["phases"][1]["start_index"].get<int>()
                        : b == 2 ? demo["phases"][1]["end_index"].get<int>()
                                 : demo["phases"][2]["start_index"].get<int>();
      EXPECT_NEAR(found, truth["demos"][d]["boundaries_index"][b].get<double>(), 3.0) << "demo " << d << " b" << b;
    }
  }

  const Result learn = Run("learn" + files + " --out " + Path("skill.json"));
  ASSERT_EQ(learn.exit_code, 0) << learn.err;
  const nlohmann::json skill = nlohmann::json::parse(std::ifstream(Path("skill.json")));
  ASSERT_EQ(skill["primitives"].size(), 3u);
  EXPECT_EQ(skill["primitives"][0]["phase"], "PHASE_APPROACH_PICK");

  const Result roll = Run("rollout " + Path("skill.json") +
                          " --phase arrive-place --start 0.3,-0.14,0.03 --goal 0.28,0.15,0.05 --csv");
  ASSERT_EQ(roll.exit_code, 0) << roll.err;
  EXPECT_EQ(roll.out.substr(0, 8), "t,x,y,z\n");
  EXPECT_GE(std::count(roll.out.begin(), roll.out.end(), '\n'), 20);

  const Result task = Run("task " + Path("skill.json") +
                          " --initial 0.15,-0.3,0.15 --pick 0.3,-0.14,0.03 --place 0.28,0.15,0.05 --pick 0.32,-0.1,0.03"
                          " --place 0.26,0.12,0.05 --final 0.15,0.3,0.15 --json");
  ASSERT_EQ(task.exit_code, 0) << task.err;
  const nlohmann::json tj = nlohmann::json::parse(task.out);
  EXPECT_EQ(tj["segments"].size(), 6u);
  EXPECT_EQ(tj["gripper"].size(), 4u);
}

// Verifies that every kind of bad input gets one clear message naming the file, the line and the value,
// and a non-zero exit, and that a learned skill file that is not one is refused.
TEST_F(SkillctlTest, BadInputsNameFileLineAndValue) {
  struct Case {
    const char* name;
    std::string content;
    std::vector<std::string> expect;  // substrings of stderr
  };
  const std::string h = "t,x,y,z\n";
  const std::vector<Case> cases = {
      {"empty.csv", "", {"empty.csv", "empty"}},
      {"one.csv", h + "0,0.1,0.2,0.3\n", {"one.csv", "1 sample"}},
      {"nan.csv", h + "0,0.1,0.2,0.3\n0.1,nan,0.2,0.3\n", {"nan.csv:3:", "'nan'"}},
      {"inf.csv", h + "0,0.1,0.2,0.3\n0.1,0.1,inf,0.3\n", {"inf.csv:3:", "'inf'"}},
      {"back.csv", h + "0,0.1,0.2,0.3\n0.2,0.1,0.2,0.3\n0.1,0.1,0.2,0.3\n", {"back.csv:4:", "0.1"}},
      {"short.csv", h + "0,0.1,0.2,0.3\n0.1,0.1,0.2\n", {"short.csv:3:"}},
      {"junk.csv", h + "0,0.1,0.2,0.3\n0.1,0.1,abc,0.3\n", {"junk.csv:3:", "'abc'"}},
      {"header.csv", "time,x,y,z\n0,0.1,0.2,0.3\n", {"header.csv:1:"}},
  };
  for (const Case& c : cases) {
    const std::string path = Write(c.name, c.content);
    for (const std::string& cmd : {std::string("segment "), "learn --out " + Path("x.json") + " "}) {
      const Result r = Run(cmd + path);
      EXPECT_NE(r.exit_code, 0) << c.name;
      for (const std::string& e : c.expect) EXPECT_NE(r.err.find(e), std::string::npos) << c.name << ": " << r.err;
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << c.name << ": " << r.err;
    }
  }
  // Missing file.
  Result r = Run("segment " + Path("absent.csv"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("absent.csv"), std::string::npos) << r.err;
  // A valid file that is too short to hold three phases: 20 samples of a single reach.
  std::string reach = h;
  for (int i = 0; i < 20; ++i) {
    reach += std::to_string(i / 15.0) + "," + std::to_string(0.1 + 0.3 * i / 19.0) + ",0.2,0.1\n";
  }
  r = Run("segment " + Write("reach.csv", reach));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("reach.csv"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cannot segment"), std::string::npos) << r.err;
  // Rollout: a skill file that is not JSON, a bad phase, a bad vector.
  r = Run("rollout " + Write("bad.json", "{not json") + " --phase withdraw --start 0,0,0 --goal 0,0,0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("bad.json"), std::string::npos) << r.err;
  ASSERT_EQ(Run("simulate demos --count 3 --seed 4 --out " + Path("d")).exit_code, 0);
  ASSERT_EQ(Run("learn " + Path("d/demo_000.csv") + " " + Path("d/demo_001.csv") + " " + Path("d/demo_002.csv") +
                " --out " + Path("s.json"))
                .exit_code,
            0);
  r = Run("rollout " + Path("s.json") + " --phase grasp --start 0,0,0 --goal 0,0,0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("'grasp'"), std::string::npos) << r.err;
  r = Run("rollout " + Path("s.json") + " --phase withdraw --start 0,x,0 --goal 0,0,0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--start"), std::string::npos) << r.err;
}

}  // namespace
