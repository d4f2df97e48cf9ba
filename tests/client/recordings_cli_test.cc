// skillctl with recordings of several operations (issue 15), run as the real program: segment --json's
// operations[], split --out, learn from a multi-operation recording with its report, and the frame flags.
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "client/trajectory_io.h"
#include "sim/demonstrator.h"

namespace {

namespace fs = std::filesystem;
using namespace skill;

struct Result {
  int exit_code;
  std::string out;
  std::string err;
};

class RecordingsCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("recordings_cli_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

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

// Verifies on a 4-operation simulated recording: segment --json lists 4 operations with their sample ranges
// and phases (seconds from the recording's first sample); split --out writes rec_op01..04.csv (t,x,y,z), and
// segment on each written file gives the same phases as the split; learn takes the recording itself and
// reports each operation as a demonstration.
TEST_F(RecordingsCliTest, MultiOperationRecordingSegmentSplitLearn) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(4, 81);
  client::WriteTrajectoryCsv(Path("rec.csv"), rec.trajectory);
  const Result seg = Run("segment " + Path("rec.csv") + " --json");
  ASSERT_EQ(seg.exit_code, 0) << seg.err;
  const nlohmann::json demo = nlohmann::json::parse(seg.out)["demos"][0];
  ASSERT_EQ(demo["operations"].size(), 4u);
  EXPECT_TRUE(demo["phases"].empty());
  for (std::size_t k = 0; k < 4; ++k) {
    const nlohmann::json& op = demo["operations"][k];
    EXPECT_EQ(op["operation"], k + 1);
    ASSERT_EQ(op["phases"].size(), 3u) << op.dump();
    EXPECT_GE(op["phases"][0]["start_s"].get<double>(), op["start_s"].get<double>() - 1e-9);
    EXPECT_LE(op["phases"][2]["end_s"].get<double>(), op["end_s"].get<double>() + 1e-9);
    // Within 0.5 s of the truth's place arrival, on the recording's clock.
    EXPECT_NEAR(op["phases"][1]["end_s"].get<double>(), rec.operations[k].boundaries_s[2], 0.5);
  }

  const Result split = Run("split " + Path("rec.csv") + " --out " + Path("ops"));
  ASSERT_EQ(split.exit_code, 0) << split.err;
  for (std::size_t k = 0; k < 4; ++k) {
    const std::string file = Path("ops/rec_op0" + std::to_string(k + 1) + ".csv");
    ASSERT_TRUE(fs::exists(file)) << file;
    std::ifstream in(file);
    std::string header;
    std::getline(in, header);
    EXPECT_EQ(header, "t,x,y,z");
    const Result alone = Run("segment " + file + " --json");
    ASSERT_EQ(alone.exit_code, 0) << alone.err;
    const nlohmann::json a = nlohmann::json::parse(alone.out)["demos"][0];
    ASSERT_EQ(a["phases"].size(), 3u);
    for (int p = 0; p < 3; ++p) {
      EXPECT_EQ(a["phases"][p]["start_index"], demo["operations"][k]["phases"][p]["start_index"]);
      EXPECT_EQ(a["phases"][p]["end_index"], demo["operations"][k]["phases"][p]["end_index"]);
    }
  }

  const Result learn = Run("learn " + Path("rec.csv") + " --out " + Path("skill.json") + " --json");
  ASSERT_EQ(learn.exit_code, 0) << learn.err;
  const nlohmann::json report = nlohmann::json::parse(learn.out);
  ASSERT_EQ(report["verdicts"].size(), 4u);
  EXPECT_NE(report["verdicts"][0]["source"].get<std::string>().find("rec.csv operation 1 (samples 0.."),
            std::string::npos)
      << report["verdicts"][0].dump();
}

// Verifies the frame flags: --frame camera needs a calibration (a precise error), and a recording in a
// camera-like frame read with the default up gets a warning naming the data's own up axis, and splits into its
// operations once --up says it.
TEST_F(RecordingsCliTest, FrameAndUpAxis) {
  const sim::SimulatedRecording rec = sim::SimulateRecording(4, 82);
  learning::Trajectory camera = rec.trajectory;
  for (Eigen::Index i = 0; i < camera.size(); ++i) {
    camera.x(i, 1) = -rec.trajectory.x(i, 2);  // base z up -> camera -y
    camera.x(i, 2) = rec.trajectory.x(i, 1) + 0.8;
  }
  client::WriteTrajectoryCsv(Path("cam.csv"), camera);
  Result r = Run("split " + Path("cam.csv") + " --frame camera");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--calibration"), std::string::npos) << r.err;
  r = Run("split " + Path("cam.csv") + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("about -y"), std::string::npos) << r.err;
  r = Run("split " + Path("cam.csv") + " --up 0,-1,0 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  EXPECT_EQ(nlohmann::json::parse(r.out)["recordings"][0]["operations"].size(), 4u);
}

}  // namespace
