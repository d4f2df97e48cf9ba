// The limits table (README, "Limits") against the real skill-server process: every limit of a request is enforced
// before the work it bounds and answered RESOURCE_EXHAUSTED or INVALID_ARGUMENT naming the limit and its value; every
// limit's range is checked at start. One server with low limits from a --config file for the request limits.
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "codec/skill_codec.h"
#include "server/config.h"
#include "codec/task_codec.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

// The limits of the server under test (well below the defaults, so that a test reaches them cheaply).
constexpr int kMaxOperations = 4;
constexpr int kMaxPoints = 10000;
constexpr int kMaxCoordinate = 2;
constexpr int kMaxSteps = 200;
constexpr int kMaxK = 12;
constexpr int kMaxEm = 500;
constexpr int kMaxTau = 30;
constexpr int kMaxKnots = 5000;
constexpr int kMaxObservation = 512;
constexpr int kMaxVideoFrames = 10;
constexpr int kMaxVideoMb = 8;  // above the fixture's demonstration video, so that its frames are what is refused

v1::Vector3 Vec(double x, double y, double z) {
  v1::Vector3 v;
  v.set_x(x);
  v.set_y(y);
  v.set_z(z);
  return v;
}

std::uint32_t Crc32(const std::string& bytes) {
  std::uint32_t crc = 0xffffffffu;
  for (unsigned char c : bytes) {
    crc ^= c;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

void BigEndian(std::uint32_t v, std::string* out) {
  for (int shift = 24; shift >= 0; shift -= 8) out->push_back(static_cast<char>((v >> shift) & 0xff));
}

// A small PNG that declares `w` x `h` (an IHDR, one tiny IDAT, IEND): decoding it would allocate the declared size.
std::string PngDeclaring(std::uint32_t w, std::uint32_t h) {
  std::string png("\x89PNG\r\n\x1a\n", 8);
  const auto chunk = [&png](const std::string& type, const std::string& data) {
    BigEndian(static_cast<std::uint32_t>(data.size()), &png);
    png += type + data;
    BigEndian(Crc32(type + data), &png);
  };
  std::string ihdr;
  BigEndian(w, &ihdr);
  BigEndian(h, &ihdr);
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);
  chunk("IHDR", ihdr);
  chunk("IDAT", std::string("\x78\x9c\x03\x00\x00\x00\x00\x01", 8));
  chunk("IEND", "");
  return png;
}

// Runs skill-server with `config_text` as its --config and returns its exit status and stderr (it must refuse to
// start, so it does not wait for a signal).
std::pair<int, std::string> StartWithConfig(const std::filesystem::path& dir, const std::string& config_text) {
  const std::filesystem::path config = dir / "config.yaml";
  std::ofstream(config) << config_text;
  const std::filesystem::path err = dir / "stderr.txt";
  const std::string cmd = "timeout 20 " + std::string(SKILL_BINARY_DIR) + "/server/skill-server --config " +
                          config.string() + " --data-dir " + (dir / "data").string() +
                          " --listen 127.0.0.1:0 >/dev/null 2>" + err.string();
  const int rc = std::system(cmd.c_str());
  std::ifstream in(err);
  return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, std::string(std::istreambuf_iterator<char>(in), {})};
}

// Verifies that a configuration value out of its range is refused at start, naming the key and the range: the
// issue's max_message_mb 2048 (became gRPC's 4 MiB default) and 4096 (refused every call), a negative
// max_image_mb, and one value past each end of every other limit's range.
TEST(LimitsConfigTest, EveryLimitsRangeIsCheckedAtStart) {
  const std::filesystem::path dir = testing::TempDir("limits_config");
  for (const char* const bad_text : {"max_message_mb: 2048", "max_message_mb: 4096", "max_image_mb: -1",
                                 "max_plan_operations: 0", "max_points_per_request: 1e300", "max_coordinate_m: 0.5",
                                 "max_learning_steps: 4000000000"}) {
    const std::string bad = bad_text;
    const auto [rc, err] = StartWithConfig(dir, "limits:\n  " + bad + "\n");
    const std::string key = bad.substr(0, bad.find(':'));
    EXPECT_EQ(rc, 2) << bad << ": " << err;
    EXPECT_NE(err.find("limits." + key), std::string::npos) << bad << ": " << err;
    EXPECT_NE(err.find("is not an integer in ["), std::string::npos) << bad << ": " << err;
    EXPECT_FALSE(std::filesystem::exists(dir / "data" / "skill_library.sqlite3")) << bad;
  }
  std::filesystem::remove_all(dir);
}

class LimitsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(testing::TempDir("limits"));
    const std::filesystem::path config = *dir_ / "limits.yaml";
    std::ofstream(config) << "limits:\n"
                          << "  max_plan_operations: " << kMaxOperations << "\n"
                          << "  max_points_per_request: " << kMaxPoints << "\n"
                          << "  max_coordinate_m: " << kMaxCoordinate << "\n"
                          << "  max_learning_steps: " << kMaxSteps << "\n"
                          << "  max_learning_k: " << kMaxK << "\n"
                          << "  max_em_iterations: " << kMaxEm << "\n"
                          << "  max_dmp_tau_s: " << kMaxTau << "\n"
                          << "  max_dmp_knots: " << kMaxKnots << "\n"
                          << "  max_observation_px: " << kMaxObservation << "\n"
                          << "  max_video_frames: " << kMaxVideoFrames << "\n"
                          << "  max_video_mb: " << kMaxVideoMb << "\n"
                          << "  max_concurrent_streams: 7\n";
    server_ = new ServerProcess(*dir_ / "data", "--config " + config.string());
    stub_ = server_->Stub().release();
    op_ = new std::string(server_->operator_token());
    cell_ = new std::string(testing::CreateToken(*stub_, *op_, v1::ROLE_CELL));

    for (const auto& d : sim::SimulateDemonstrations(6, 5)) {
      ASSERT_TRUE(testing::Upload(*stub_, *op_, testing::UploadMessages("peg", testing::ToSamples(d.trajectory))).ok());
    }
    skill_ = new v1::Skill;
    ASSERT_TRUE(testing::LearnSkill(*stub_, *op_, "peg", skill_).ok());
    const learning::CameraCalibration calibration = testing::TestCalibration();
    {
      v1::PutCalibrationRequest req;
      *req.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
      v1::Calibration resp;
      auto ctx = Authorized(*op_);
      ASSERT_TRUE(stub_->PutCalibration(ctx.get(), req, &resp).ok());
    }
    sim::TopCamera camera(calibration);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    std::vector<std::string> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(testing::Png(demonstration.Keyframe(k)));
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader(
        "pegs", v1::LearnTaskHeader::SOURCE_KEYFRAMES, static_cast<std::uint32_t>(keyframes.size()))};
    testing::AppendFiles(keyframes, &messages);
    task_ = new v1::Task;
    ASSERT_TRUE(testing::LearnTask(*stub_, *op_, messages, task_).ok());

    const std::filesystem::path path = *dir_ / "demo.avi";
    {
      cv::VideoWriter writer(path.string(), cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0,
                             cv::Size(calibration.width, calibration.height));
      ASSERT_TRUE(writer.isOpened());
      for (int k = 0; k < demonstration.keyframe_count(); ++k) {
        for (int repeat = 0; repeat < 3; ++repeat) writer.write(demonstration.Keyframe(k));
      }
    }
    std::ifstream in(path, std::ios::binary);
    video_ = new std::string(std::istreambuf_iterator<char>(in), {});
  }
  static void TearDownTestSuite() {
    delete stub_;
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
  }
  void TearDown() override { EXPECT_TRUE(server_->Healthy()) << "the server must stay up after every refusal"; }

  static grpc::Status Plan(const v1::PlanTaskRequest& req, int* points = nullptr) {
    auto ctx = Authorized(*cell_);
    auto reader = stub_->PlanTask(ctx.get(), req);
    v1::PlanChunk chunk;
    int n = 0;
    while (reader->Read(&chunk)) n += chunk.points().t_size();
    if (points) *points = n;
    return reader->Finish();
  }
  // A plan of `operations` explicit operations at dt.
  static v1::PlanTaskRequest Planning(int operations, double dt = 0.02) {
    v1::PlanTaskRequest req;
    req.set_task("pegs");
    req.set_skill("peg");
    req.set_dt(dt);
    for (int i = 0; i < operations; ++i) {
      auto* g = req.mutable_explicit_goals()->add_operations();
      *g->mutable_pick() = Vec(0.30, -0.14 + 0.01 * i, 0.03);
      *g->mutable_place() = Vec(0.28, 0.15 - 0.01 * i, 0.05);
    }
    return req;
  }
  static grpc::Status Generate(const v1::GenerateTrajectoryRequest& req) {
    auto ctx = Authorized(*cell_);
    auto reader = stub_->GenerateTrajectory(ctx.get(), req);
    return testing::ReadAll<v1::TrajectoryChunk>(reader);
  }
  static v1::GenerateTrajectoryRequest Trajectory(double dt) {
    v1::GenerateTrajectoryRequest req;
    req.set_skill("peg");
    req.set_phase(v1::PHASE_APPROACH_PICK);
    *req.mutable_start() = Vec(0.15, -0.30, 0.15);
    *req.mutable_goal() = Vec(0.30, -0.14, 0.03);
    req.set_dt(dt);
    return req;
  }
  static grpc::Status Learn(const v1::LearningParameters& p) {
    v1::LearnSkillRequest req;
    req.set_skill("peg");
    *req.mutable_parameters() = p;
    auto ctx = Authorized(*op_);
    auto reader = stub_->LearnSkill(ctx.get(), req);
    return testing::ReadAll<v1::LearnSkillEvent>(reader);
  }
  static grpc::Status ImportSkill(const v1::Skill& skill) {
    v1::ImportSkillRequest req;
    req.set_json(codec::ToJson(skill));
    req.set_rename("imported");
    v1::Skill resp;
    auto ctx = Authorized(*op_);
    return stub_->ImportSkill(ctx.get(), req, &resp);
  }
  static grpc::Status ImportTask(const v1::Task& task) {
    v1::ImportTaskRequest req;
    req.set_json(codec::ToJson(task));
    req.set_rename("imported");
    v1::Task resp;
    auto ctx = Authorized(*op_);
    return stub_->ImportTask(ctx.get(), req, &resp);
  }
  static grpc::Status LearnFromVideo(const std::string& video) {
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader("from-video", v1::LearnTaskHeader::SOURCE_VIDEO, 0)};
    testing::AppendFiles({video}, &messages);
    return testing::LearnTask(*stub_, *op_, messages);
  }

  static std::filesystem::path* dir_;
  static ServerProcess* server_;
  static v1::SkillService::Stub* stub_;
  static std::string* op_;
  static std::string* cell_;
  static v1::Skill* skill_;
  static v1::Task* task_;
  static std::string* video_;
};
std::filesystem::path* LimitsTest::dir_ = nullptr;
ServerProcess* LimitsTest::server_ = nullptr;
v1::SkillService::Stub* LimitsTest::stub_ = nullptr;
std::string* LimitsTest::op_ = nullptr;
std::string* LimitsTest::cell_ = nullptr;
v1::Skill* LimitsTest::skill_ = nullptr;
v1::Task* LimitsTest::task_ = nullptr;
std::string* LimitsTest::video_ = nullptr;

#define EXPECT_REFUSED(status, code, needle)                                                            \
  do {                                                                                                  \
    const grpc::Status s_ = (status);                                                                   \
    EXPECT_EQ(s_.error_code(), code) << testing::StatusName(s_.error_code()) << ": " << s_.error_message(); \
    EXPECT_NE(s_.error_message().find(needle), std::string::npos) << s_.error_message();              \
  } while (0)

// Verifies max_plan_operations: 3000 operations (the 10.7 M points) and one over the limit are refused
// naming the cap; the limit itself is served.
TEST_F(LimitsTest, OperationsPerPlan) {
  EXPECT_TRUE(Plan(Planning(kMaxOperations)).ok());
  EXPECT_REFUSED(Plan(Planning(kMaxOperations + 1)), StatusCode::RESOURCE_EXHAUSTED,
                 "explicit_goals.operations: 5, over max_plan_operations = 4");
  EXPECT_REFUSED(Plan(Planning(3000, 1e-4)), StatusCode::RESOURCE_EXHAUSTED, "over max_plan_operations = 4");
}

// Verifies max_points_per_request for plans and trajectories: estimated from the skill's durations and dt before
// any point is made; a plan under it is served with about the estimated number of points.
TEST_F(LimitsTest, PointsPerRequest) {
  int points = 0;
  ASSERT_TRUE(Plan(Planning(1, 0.002), &points).ok());
  EXPECT_LE(points, kMaxPoints);
  EXPECT_REFUSED(Plan(Planning(1, 1e-4)), StatusCode::RESOURCE_EXHAUSTED, "over max_points_per_request = 10000");
  EXPECT_TRUE(Generate(Trajectory(0.01)).ok());
  EXPECT_REFUSED(Generate(Trajectory(1e-4)), StatusCode::RESOURCE_EXHAUSTED, "over max_points_per_request = 10000");
}

// Verifies a plan near the points cap streams whole without stalls (issue 19, finding 4: large plans written from
// the compute pool took 10-33 s, in steps of about 10 s, while gRPC's default executor was switched inline; the
// server now uses supported API only, tests/deps/supported_api_test.py). Its messages are larger than HTTP/2's
// initial flow-control window, so the stream must be resumed from the pool several times.
TEST_F(LimitsTest, APlanNearThePointsCapStreamsWithoutStalls) {
  double slowest = 0.0;
  for (int round = 0; round < 3; ++round) {
    int points = 0;
    const auto start = std::chrono::steady_clock::now();
    ASSERT_TRUE(Plan(Planning(1, 0.002), &points).ok());
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    slowest = std::max(slowest, seconds);
    EXPECT_GT(points, 1000);
    std::printf("plan of %d points (%.0f KiB of columns): %.3f s\n", points, points * 7 * 8 / 1024.0, seconds);
  }
  EXPECT_LT(slowest, 3.0);
  RecordProperty("slowest_plan_s", std::to_string(slowest));
}

// Verifies max_coordinate_m: a goal 1e300 m away (accepted before) and one just past the bound are refused.
TEST_F(LimitsTest, GoalCoordinatesFiniteAndBounded) {
  v1::PlanTaskRequest far = Planning(1);
  *far.mutable_explicit_goals()->mutable_operations(0)->mutable_pick() = Vec(1e300, 0.0, 0.0);
  EXPECT_REFUSED(Plan(far), StatusCode::INVALID_ARGUMENT, "operations[0].pick: (1000000");
  EXPECT_REFUSED(Plan(far), StatusCode::INVALID_ARGUMENT, "beyond max_coordinate_m = 2 m");
  *far.mutable_explicit_goals()->mutable_operations(0)->mutable_pick() = Vec(0.3, -2.5, 0.0);
  EXPECT_REFUSED(Plan(far), StatusCode::INVALID_ARGUMENT, "beyond max_coordinate_m = 2 m");
  v1::GenerateTrajectoryRequest t = Trajectory(0.01);
  *t.mutable_goal() = Vec(0.0, 0.0, -1e300);
  EXPECT_REFUSED(Generate(t), StatusCode::INVALID_ARGUMENT, "goal:");
  EXPECT_REFUSED(Generate(t), StatusCode::INVALID_ARGUMENT, "max_coordinate_m");
}

// Verifies the LearnSkill parameter limits: steps = 4e9 (std::bad_alloc before), k_max, EM iterations, windows.
TEST_F(LimitsTest, LearningParameters) {
  const v1::LearningParameters defaults = skill_->parameters();
  v1::LearningParameters p = defaults;
  p.set_steps(4000000000u);
  EXPECT_REFUSED(Learn(p), StatusCode::RESOURCE_EXHAUSTED, "parameters.steps: 4000000000, over max_learning_steps = 200");
  p = defaults;
  p.set_k_max(50);
  EXPECT_REFUSED(Learn(p), StatusCode::RESOURCE_EXHAUSTED, "parameters.k_max: 50, over max_learning_k = 12");
  p = defaults;
  p.set_em_max_iterations(1000000);
  EXPECT_REFUSED(Learn(p), StatusCode::RESOURCE_EXHAUSTED, "over max_em_iterations = 500");
  p = defaults;
  p.set_first_window(100000);
  EXPECT_REFUSED(Learn(p), StatusCode::RESOURCE_EXHAUSTED, "parameters.first_window: 100000");
  p = defaults;
  p.mutable_dmp()->set_max_basis_count(1u << 30);
  EXPECT_REFUSED(Learn(p), StatusCode::RESOURCE_EXHAUSTED, "parameters.dmp.max_basis_count");
  EXPECT_TRUE(Learn(defaults).ok()) << "the skill's own parameters stay within the limits";
}

// Verifies the imported DMP limits: a tau of 19000 s (9.5 M points a rollout before) and a tiny width (CPU as
// 1 / width, 6 s a call before) are refused before the skill is decoded, quickly.
TEST_F(LimitsTest, ImportedDmpWidthsAndTaus) {
  ASSERT_TRUE(ImportSkill(*skill_).ok());
  v1::Skill s = *skill_;
  s.mutable_primitives(1)->mutable_dmp()->set_tau(19000.0);
  EXPECT_REFUSED(ImportSkill(s), StatusCode::RESOURCE_EXHAUSTED, "json.primitives[1].dmp.tau: 19000");
  EXPECT_REFUSED(ImportSkill(s), StatusCode::RESOURCE_EXHAUSTED, "over max_dmp_tau_s = 30 s");
  s = *skill_;
  s.mutable_primitives(2)->mutable_dmp()->set_widths(0, 1e-7);
  const auto start = std::chrono::steady_clock::now();
  EXPECT_REFUSED(ImportSkill(s), StatusCode::RESOURCE_EXHAUSTED, "over max_dmp_knots = 5000");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 1.0);
}

// Verifies image pixels are checked from the header before decoding: an imported task's observation PNG of a
// few hundred bytes declaring 30000 x 30000 (+1.3 GiB when decoded before), and a plan's image declaring another
// size than the calibration's (an 8192 x 8192 PNG was decoded in full before its size was compared).
TEST_F(LimitsTest, ImagePixelsBeforeDecoding) {
  v1::Task t = *task_;
  t.mutable_operations(0)->mutable_pre_pick()->set_png(PngDeclaring(30000, 30000));
  EXPECT_REFUSED(ImportTask(t), StatusCode::RESOURCE_EXHAUSTED,
                 "json.operations[0].pre_pick.png: declared size 30000x30000 over max_observation_px = 512");
  v1::PlanTaskRequest req = Planning(1);
  req.clear_explicit_goals();
  req.set_image(PngDeclaring(8192, 8192));
  EXPECT_REFUSED(Plan(req), StatusCode::INVALID_ARGUMENT, "image: 8192x8192 (from its header)");
}

// Verifies the video limits: the container is checked before FFmpeg sees the file (an HLS playlist naming a
// local file is refused without opening it), and the frames decoded are capped.
TEST_F(LimitsTest, VideoFormatsAndFrames) {
  const std::string playlist = "#EXTM3U\n#EXT-X-TARGETDURATION:10\n#EXTINF:10,\nfile://" + (*dir_ / "demo.avi").string() +
                               "\n#EXT-X-ENDLIST\n";
  EXPECT_REFUSED(LearnFromVideo(playlist), StatusCode::INVALID_ARGUMENT, "video: not an AVI, MP4/QuickTime or Matroska");
  EXPECT_REFUSED(LearnFromVideo("ffconcat version 1.0\nfile '/etc/hostname'\n"), StatusCode::INVALID_ARGUMENT,
                 "first bytes 6666636f6e636174");
  EXPECT_REFUSED(LearnFromVideo(*video_), StatusCode::RESOURCE_EXHAUSTED, "video: more than max_video_frames = 10");
}

// Verifies the limits of names (max_name_length, default 128), keyframes (max_keyframes, default 41), an image's
// declared size (max_image_width/height, default 8192) and a video's bytes (max_video_mb): each refused before the
// work it bounds, naming the field, the value and the limit.
TEST_F(LimitsTest, NamesKeyframesImageSizeAndVideoBytes) {
  {
    v1::LearnSkillRequest req;
    req.set_skill(std::string(129, 'n'));
    auto ctx = Authorized(*op_);
    auto reader = stub_->LearnSkill(ctx.get(), req);
    EXPECT_REFUSED(testing::ReadAll<v1::LearnSkillEvent>(reader), StatusCode::INVALID_ARGUMENT,
                   "skill: 'nnnnnnnnnnnnnnnnnnnnnnnnnnnnnnnn...' is 129 characters, the limit is 128");
  }
  v1::Skill renamed = *skill_;
  v1::ImportSkillRequest import;
  import.set_json(codec::ToJson(renamed));
  import.set_rename(std::string(128, 'n'));
  {
    v1::Skill resp;
    auto ctx = Authorized(*op_);
    EXPECT_TRUE(stub_->ImportSkill(ctx.get(), import, &resp).ok()) << "a name of exactly the limit is served";
  }
  std::vector<v1::LearnTaskRequest> many{testing::TaskHeader("many", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 43)};
  EXPECT_REFUSED(testing::LearnTask(*stub_, *op_, many), StatusCode::INVALID_ARGUMENT,
                 "header.keyframes: 43, expected 2 * eta + 1 in [3, 41]");

  v1::GeneralizeGoalsRequest goals;
  goals.set_task("pegs");
  goals.set_image(PngDeclaring(9000, 100));
  {
    v1::GeneralizedGoals resp;
    auto ctx = Authorized(*cell_);
    EXPECT_REFUSED(stub_->GeneralizeGoals(ctx.get(), goals, &resp), StatusCode::RESOURCE_EXHAUSTED,
                   "image: declared size 9000x100 over the limit of 8192x8192 (refused before decoding)");
  }
  goals.set_image(PngDeclaring(100, 9000));
  {
    v1::GeneralizedGoals resp;
    auto ctx = Authorized(*cell_);
    EXPECT_REFUSED(stub_->GeneralizeGoals(ctx.get(), goals, &resp), StatusCode::RESOURCE_EXHAUSTED,
                   "declared size 100x9000 over the limit");
  }
  // An AVI-looking upload one byte over max_video_mb: refused as it arrives, before any of it is decoded.
  std::string video = *video_;
  video.resize((static_cast<std::size_t>(kMaxVideoMb) << 20) + 1, '\0');
  EXPECT_REFUSED(LearnFromVideo(video), StatusCode::RESOURCE_EXHAUSTED,
                 "over the limit of " + std::to_string(kMaxVideoMb << 20) + " bytes");
}

// The README's limits table: the backquoted keys of the rows of the "### Limits" section.
std::vector<std::string> ReadmeLimitKeys() {
  std::ifstream in(std::string(SKILL_TEST_DATA_DIR) + "/../../README.md");
  std::vector<std::string> keys;
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("### ", 0) == 0) in_section = line == "### Limits";
    if (!in_section || line.rfind("| `", 0) != 0) continue;
    const std::string first = line.substr(0, line.find(" |", 2));  // the key column: `a` or `a`, `b`
    std::size_t at = first.find('`');
    while (at != std::string::npos) {
      const std::size_t end = first.find('`', at + 1);
      if (end == std::string::npos) break;
      keys.push_back(first.substr(at + 1, end - at - 1));
      at = first.find('`', end + 1);
    }
  }
  return keys;
}

// Verifies (issue 19, acceptance 4) that the README's limits table and the server's LimitTable() name the same
// keys, and that every key has a test of this program that enforces it against the real process (looked up in
// the registry of this binary, so a renamed or deleted test fails here). The one gRPC setting no test here
// reaches (the memory quota of all connections) is listed apart, checked at start only.
TEST(LimitsTableTest, EveryLimitOfTheReadmeTableIsEnforcedByATest) {
  const std::map<std::string, std::vector<std::string>> enforced_by = {
      {"max_message_mb", {"HardeningTest.UnauthenticatedLargeCallsAreRefusedBeforeTheirMessageIsRead",
                          "LimitsConfigTest.EveryLimitsRangeIsCheckedAtStart"}},
      {"max_samples", {"MalformedRequestsTest.EveryMalformedRequestGetsItsStatusAndTheServerStaysUp"}},
      {"max_image_width", {"LimitsTest.NamesKeyframesImageSizeAndVideoBytes"}},
      {"max_image_height", {"LimitsTest.NamesKeyframesImageSizeAndVideoBytes"}},
      {"max_image_mb", {"MalformedRequestsTest.EveryMalformedRequestGetsItsStatusAndTheServerStaysUp"}},
      {"max_observation_px", {"LimitsTest.ImagePixelsBeforeDecoding"}},
      {"max_video_mb", {"LimitsTest.NamesKeyframesImageSizeAndVideoBytes"}},
      {"max_video_frames", {"LimitsTest.VideoFormatsAndFrames"}},
      {"max_keyframes", {"LimitsTest.NamesKeyframesImageSizeAndVideoBytes"}},
      {"max_name_length", {"LimitsTest.NamesKeyframesImageSizeAndVideoBytes"}},
      {"max_plan_operations", {"LimitsTest.OperationsPerPlan"}},
      {"max_points_per_request", {"LimitsTest.PointsPerRequest"}},
      {"max_coordinate_m", {"LimitsTest.GoalCoordinatesFiniteAndBounded"}},
      {"max_learning_steps", {"LimitsTest.LearningParameters"}},
      {"max_learning_k", {"LimitsTest.LearningParameters"}},
      {"max_em_iterations", {"LimitsTest.LearningParameters"}},
      {"max_dmp_tau_s", {"LimitsTest.ImportedDmpWidthsAndTaus"}},
      {"max_dmp_knots", {"LimitsTest.ImportedDmpWidthsAndTaus"}},
      {"max_token_lifetime_s", {"RolesTest.ExpiredTokenIsUnauthenticatedNamingItsExpiry"}},
      {"max_concurrent_streams", {"ConnectionsTest.StreamsPerConnectionAndIdleConnectionsAreBounded"}},
      {"max_connection_idle_s", {"ConnectionsTest.StreamsPerConnectionAndIdleConnectionsAreBounded"}},
      {"handshake_timeout_s", {"ConnectionsTest.SilentAndHalfSentConnectionsAreClosed"}},
      {"max_open_files", {"ConnectionsTest.FdExhaustionEndsInAnsweringOrExitingForARestart"}},
      {"watchdog_s", {"ConnectionsTest.FdExhaustionEndsInAnsweringOrExitingForARestart"}},
      {"max_connection_age_s", {"ConnectionsTest.ConnectionsAreAskedToGoAwayAtTheirMaximumAge"}},
      {"keepalive_s", {"ConnectionsTest.KeepalivePingsComeEveryKeepaliveSeconds"}},
      {"max_queued_jobs", {"QueueTest.AFullComputeQueueAnswersResourceExhausted"}},
      {"model_cache_mb", {"AdaptiveTest.TasksAreEvictedLeastRecentlyUsedWithinTheBudget"}},
  };
  // gRPC's resource quota of all connections' buffers (at least 64 MiB of buffers in flight at once to reach it; no
  // test here establishes what gRPC 1.51 does then): its range is checked at start only.
  const std::set<std::string> range_only = {"max_memory_mb"};

  std::set<std::string> registered_tests;
  const ::testing::UnitTest& unit = *::testing::UnitTest::GetInstance();
  for (int i = 0; i < unit.total_test_suite_count(); ++i) {
    const ::testing::TestSuite& suite = *unit.GetTestSuite(i);
    for (int j = 0; j < suite.total_test_count(); ++j) {
      registered_tests.insert(std::string(suite.name()) + "." + suite.GetTestInfo(j)->name());
    }
  }
  const std::vector<std::string> readme = ReadmeLimitKeys();
  ASSERT_GE(readme.size(), 25u) << "the README's limits table was not found";
  std::set<std::string> table_keys;
  for (const server::LimitSpec& spec : server::LimitTable()) table_keys.insert(spec.key);
  EXPECT_EQ(std::set<std::string>(readme.begin(), readme.end()), table_keys)
      << "the README's table and LimitTable() differ";
  int tested = 0;
  for (const std::string& key : readme) {
    SCOPED_TRACE(key);
    if (range_only.count(key) != 0) continue;
    const auto named = enforced_by.find(key);
    ASSERT_TRUE(named != enforced_by.end()) << "no test enforces " << key;
    for (const std::string& test : named->second) {
      EXPECT_EQ(registered_tests.count(test), 1u) << test << " is not a test of this program";
    }
    ++tested;
  }
  std::printf("limits: %d of %zu README keys enforced by a named test, %zu checked at start only\n", tested,
              readme.size(), range_only.size());
}

}  // namespace
}  // namespace skill
