// Malformed requests against the real skill-server process (acceptance 4 of the server issue): a table of
// requests that are wrong in one way each, with the status a demanding API user expects and a piece of the
// message that names the field or the value; after every one the server must still answer its health check.
// One server for the whole table, with low limits from a --config file (max_samples 1000, max_image_mb 8) so
// that the limits can be reached cheaply.
//
// Why this file is over 600 lines (issue 16's rule): it is one table, Table(), of about 90 rows of 3-8 lines each,
// read top to bottom as the list of what a bad client can send; the fixture above it builds the one library every
// row refers to, and the one test below walks the table against one server. Split by noun, the rows would need
// that fixture in a header and the learned library once per file (a server and a learned skill and task per
// part: ~10 s of CI each); adding a row means finding its noun's section here instead.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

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

constexpr int kMaxSamples = 1000;
constexpr int kMaxImageMb = 8;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// `n` samples on a straight line at 15 Hz: strictly increasing times, finite values.
v1::Samples Line(int n) {
  v1::Samples s;
  for (int i = 0; i < n; ++i) {
    s.add_t(i / 15.0);
    s.add_x(0.2 + 0.001 * i);
    s.add_y(-0.1 + 0.0005 * i);
    s.add_z(0.1);
  }
  return s;
}

// The header, then the samples of `s` in one chunk.
std::vector<v1::UploadDemonstrationRequest> OneChunk(const v1::Samples& s, std::uint32_t expected = 0) {
  return {testing::UploadHeader("malformed", expected), testing::SampleChunk(s, 0, s.t_size())};
}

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

void AppendBigEndian(std::uint32_t v, std::string* out) {
  for (int shift = 24; shift >= 0; shift -= 8) out->push_back(static_cast<char>((v >> shift) & 0xff));
}

void AppendChunk(const std::string& type, const std::string& data, std::string* png) {
  AppendBigEndian(static_cast<std::uint32_t>(data.size()), png);
  const std::string body = type + data;
  png->append(body);
  AppendBigEndian(Crc32(body), png);
}

// A decompression bomb's header: a well-formed PNG (signature, IHDR with correct CRC, a small IDAT, IEND)
// claiming width x height 8-bit RGB pixels.
std::string PngBomb(std::uint32_t width, std::uint32_t height) {
  std::string png("\x89PNG\r\n\x1a\n", 8);
  std::string ihdr;
  AppendBigEndian(width, &ihdr);
  AppendBigEndian(height, &ihdr);
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);  // 8 bits, RGB, deflate, no filter, no interlace
  AppendChunk("IHDR", ihdr, &png);
  AppendChunk("IDAT", std::string("\x78\x9c\x03\x00\x00\x00\x00\x01", 8), &png);
  AppendChunk("IEND", "", &png);
  return png;
}

// One row of the table: what is wrong, the status it deserves, a piece of the message, the call.
struct Case {
  std::string request;
  StatusCode expected;
  std::string needle;
  std::function<grpc::Status()> send;
};

class MalformedRequestsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::TempDir("malformed");
    const std::filesystem::path config = dir_ / "limits.yaml";
    std::ofstream(config) << "limits:\n  max_samples: " << kMaxSamples << "\n  max_image_mb: " << kMaxImageMb << "\n";
    server_ = std::make_unique<ServerProcess>(dir_ / "data", "--config " + config.string());
    stub_ = server_->Stub();
    op_ = server_->operator_token();
    cell_ = testing::CreateToken(*stub_, op_, v1::ROLE_CELL);
    ASSERT_FALSE(cell_.empty());
  }
  void TearDown() override {
    server_.reset();
    std::filesystem::remove_all(dir_);
  }

  // What the table's requests refer to: a learned skill, the calibration, a task learned from keyframes.
  void LearnTheLibrary() {
    for (const auto& d : sim::SimulateDemonstrations(6, 5)) {
      ASSERT_LE(d.trajectory.size(), kMaxSamples);
      const grpc::Status s =
          testing::Upload(*stub_, op_, testing::UploadMessages("peg", testing::ToSamples(d.trajectory)));
      ASSERT_TRUE(s.ok()) << s.error_message();
    }
    const grpc::Status learned = testing::LearnSkill(*stub_, op_, "peg");
    ASSERT_TRUE(learned.ok()) << learned.error_message();

    const learning::CameraCalibration calibration = testing::TestCalibration();
    {
      v1::PutCalibrationRequest req;
      *req.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
      v1::Calibration resp;
      auto ctx = Authorized(op_);
      const grpc::Status s = stub_->PutCalibration(ctx.get(), req, &resp);
      ASSERT_TRUE(s.ok()) << s.error_message();
    }
    camera_ = std::make_unique<sim::TopCamera>(calibration);
    const sim::Demonstration demonstration(*camera_, sim::DemonstrationScene(1));
    for (int k = 0; k < demonstration.keyframe_count(); ++k) {
      keyframes_.push_back(testing::Png(demonstration.Keyframe(k)));
    }
    for (const std::string& k : keyframes_) {
      ASSERT_LT(k.size(), static_cast<std::size_t>(kMaxImageMb) << 20) << "a keyframe is over the test's image limit";
    }
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader(
        "pegs", v1::LearnTaskHeader::SOURCE_KEYFRAMES, static_cast<std::uint32_t>(keyframes_.size()))};
    testing::AppendFiles(keyframes_, &messages);
    const grpc::Status s = testing::LearnTask(*stub_, op_, messages);
    ASSERT_TRUE(s.ok()) << s.error_message();
    scene_ = testing::Png(camera_->Render(sim::ExperimentScene(1, 1)));

    // A short MJPEG video of the keyframes at the calibration's size, to be cut short.
    const std::filesystem::path path = dir_ / "demo.avi";
    {
      cv::VideoWriter writer(path.string(), cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0,
                             cv::Size(calibration.width, calibration.height));
      ASSERT_TRUE(writer.isOpened());
      for (int k = 0; k < demonstration.keyframe_count(); ++k) {
        const cv::Mat frame = demonstration.Keyframe(k);
        for (int repeat = 0; repeat < 3; ++repeat) writer.write(frame);
      }
    }
    std::ifstream in(path, std::ios::binary);
    video_.assign(std::istreambuf_iterator<char>(in), {});
    ASSERT_GT(video_.size(), 1000u);
  }

  grpc::Status Upload(const std::vector<v1::UploadDemonstrationRequest>& messages, const std::string& token = "") {
    return testing::Upload(*stub_, token.empty() ? op_ : token, messages);
  }

  grpc::Status Generate(const v1::GenerateTrajectoryRequest& req) {
    auto ctx = Authorized(cell_);
    auto reader = stub_->GenerateTrajectory(ctx.get(), req);
    return testing::ReadAll<v1::TrajectoryChunk>(reader);
  }

  // A well-formed trajectory request to change one field of.
  v1::GenerateTrajectoryRequest Trajectory() const {
    v1::GenerateTrajectoryRequest req;
    req.set_skill("peg");
    req.set_phase(v1::PHASE_APPROACH_PICK);
    *req.mutable_start() = Vec(0.15, -0.30, 0.15);
    *req.mutable_goal() = Vec(0.30, -0.14, 0.03);
    req.set_dt(0.01);
    return req;
  }

  grpc::Status Plan(const v1::PlanTaskRequest& req) {
    auto ctx = Authorized(cell_);
    auto reader = stub_->PlanTask(ctx.get(), req);
    return testing::ReadAll<v1::PlanChunk>(reader);
  }

  // A well-formed plan request with explicit goals, to change one field of.
  v1::PlanTaskRequest Planning() const {
    v1::PlanTaskRequest req;
    req.set_task("pegs");
    req.set_skill("peg");
    req.set_dt(0.02);
    v1::ExplicitGoal* g = req.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = Vec(0.30, -0.14, 0.03);
    *g->mutable_place() = Vec(0.28, 0.15, 0.05);
    return req;
  }

  v1::PlanTaskRequest PlanningInImage(std::string image, const std::string& calibration = "") const {
    v1::PlanTaskRequest req = Planning();
    req.set_image(std::move(image));
    req.set_calibration(calibration);
    return req;
  }

  grpc::Status Generalize(std::string image, const std::string& calibration = "") {
    v1::GeneralizeGoalsRequest req;
    req.set_task("pegs");
    req.set_calibration(calibration);
    req.set_image(std::move(image));
    v1::GeneralizedGoals resp;
    auto ctx = Authorized(cell_);
    return stub_->GeneralizeGoals(ctx.get(), req, &resp);
  }

  // Three keyframes (the header announces 3) of which `replace` gets `bytes`.
  std::vector<v1::LearnTaskRequest> ThreeKeyframes(int replace, const std::string& bytes) const {
    std::vector<std::string> files{keyframes_[0], keyframes_[1], keyframes_[2]};
    files[static_cast<std::size_t>(replace)] = bytes;
    std::vector<v1::LearnTaskRequest> m{testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 3)};
    testing::AppendFiles(files, &m);
    return m;
  }

  std::vector<v1::LearnTaskRequest> Video(const std::string& bytes) const {
    std::vector<v1::LearnTaskRequest> m{testing::TaskHeader("bad-video", v1::LearnTaskHeader::SOURCE_VIDEO, 0)};
    testing::AppendFiles({bytes}, &m);
    return m;
  }

  grpc::Status Task(const std::vector<v1::LearnTaskRequest>& messages) {
    return testing::LearnTask(*stub_, op_, messages);
  }

  std::vector<Case> Table();

  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<v1::SkillService::Stub> stub_;
  std::string op_, cell_;
  std::unique_ptr<sim::TopCamera> camera_;
  std::vector<std::string> keyframes_;
  std::string scene_;
  std::string video_;
};

std::vector<Case> MalformedRequestsTest::Table() {
  std::vector<Case> t;
  const auto add = [&t](std::string request, StatusCode code, std::string needle, std::function<grpc::Status()> send) {
    t.push_back({std::move(request), code, std::move(needle), std::move(send)});
  };
  using v1::UploadDemonstrationRequest;

  // ---- UploadDemonstration ----
  add("upload: empty stream", StatusCode::INVALID_ARGUMENT, "header: missing", [this] { return Upload({}); });
  add("upload: samples before the header", StatusCode::INVALID_ARGUMENT, "before the header", [this] {
    const v1::Samples s = Line(10);
    return Upload({testing::SampleChunk(s, 0, 10), testing::UploadHeader("malformed", 0)});
  });
  add("upload: header twice", StatusCode::INVALID_ARGUMENT, "header: given twice", [this] {
    const v1::Samples s = Line(10);
    return Upload({testing::UploadHeader("malformed", 0), testing::SampleChunk(s, 0, 5),
                   testing::UploadHeader("malformed", 0), testing::SampleChunk(s, 5, 10)});
  });
  add("upload: a message with neither header nor samples", StatusCode::INVALID_ARGUMENT, "neither header nor samples",
      [this] { return Upload({testing::UploadHeader("malformed", 0), UploadDemonstrationRequest()}); });
  add("upload: NaN x in sample 5", StatusCode::INVALID_ARGUMENT, "samples[5]", [this] {
    v1::Samples s = Line(10);
    s.set_x(5, kNaN);
    return Upload(OneChunk(s));
  });
  add("upload: +Inf z in sample 7", StatusCode::INVALID_ARGUMENT, "samples[7]: (", [this] {
    v1::Samples s = Line(10);
    s.set_z(7, kInf);
    return Upload(OneChunk(s));
  });
  add("upload: time going backwards at sample 6", StatusCode::INVALID_ARGUMENT, "samples[6].t", [this] {
    v1::Samples s = Line(10);
    s.set_t(6, s.t(4));
    return Upload(OneChunk(s));
  });
  add("upload: equal times at samples 2 and 3", StatusCode::INVALID_ARGUMENT, "samples[3].t", [this] {
    v1::Samples s = Line(10);
    s.set_t(3, s.t(2));
    return Upload(OneChunk(s));
  });
  add("upload: 10 t, 9 x, 10 y, 10 z", StatusCode::INVALID_ARGUMENT, "10 t, 9 x", [this] {
    UploadDemonstrationRequest chunk;
    *chunk.mutable_samples() = Line(10);
    chunk.mutable_samples()->mutable_x()->RemoveLast();
    return Upload({testing::UploadHeader("malformed", 0), chunk});
  });
  add("upload: expected_samples 5000000 over the limit", StatusCode::RESOURCE_EXHAUSTED,
      "header.expected_samples: 5000000", [this] {
        const v1::Samples s = Line(10);
        return Upload({testing::UploadHeader("malformed", 5000000), testing::SampleChunk(s, 0, 10)});
      });
  add("upload: 1500 samples over max_samples 1000", StatusCode::RESOURCE_EXHAUSTED, "limit of 1000", [this] {
    const v1::Samples s = Line(1500);
    std::vector<UploadDemonstrationRequest> m{testing::UploadHeader("malformed", 0)};
    for (int i = 0; i < 1500; i += 300) m.push_back(testing::SampleChunk(s, i, i + 300));
    return Upload(m);
  });
  add("upload: expected_samples 50, 40 sent", StatusCode::INVALID_ARGUMENT, "the header announced 50",
      [this] { return Upload(OneChunk(Line(40), 50)); });
  add("upload: 2 samples", StatusCode::INVALID_ARGUMENT, "at least 3", [this] { return Upload(OneChunk(Line(2))); });
  add("upload: frame 7 (unknown)", StatusCode::INVALID_ARGUMENT, "header.frame: 7", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_frame(static_cast<v1::Frame>(7));
    return Upload(m);
  });
  add("upload: frame unspecified", StatusCode::INVALID_ARGUMENT, "header.frame: 0", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_frame(v1::FRAME_UNSPECIFIED);
    return Upload(m);
  });
  add("upload: units \"mm\"", StatusCode::INVALID_ARGUMENT, "header.units: 'mm'", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_units("mm");
    return Upload(m);
  });
  add("upload: rate_hz -15", StatusCode::INVALID_ARGUMENT, "header.rate_hz: -15", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_rate_hz(-15.0);
    return Upload(m);
  });
  add("upload: empty skill name", StatusCode::INVALID_ARGUMENT, "header.skill: empty", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_skill("");
    return Upload(m);
  });
  add("upload: 300-character skill name", StatusCode::INVALID_ARGUMENT, "300 characters", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_skill(std::string(300, 'a'));
    return Upload(m);
  });
  add("upload: skill name with a newline", StatusCode::INVALID_ARGUMENT, "non-printable", [this] {
    std::vector<UploadDemonstrationRequest> m = OneChunk(Line(10));
    m[0].mutable_header()->set_skill("peg\nhole");
    return Upload(m);
  });

  // ---- demonstrations and skills ----
  add("GetDemonstration: unknown id 999999", StatusCode::NOT_FOUND, "999999", [this] {
    v1::GetDemonstrationRequest req;
    req.set_id(999999);
    v1::Demonstration resp;
    auto ctx = Authorized(op_);
    return stub_->GetDemonstration(ctx.get(), req, &resp);
  });
  add("DeleteDemonstration: unknown id 999999", StatusCode::NOT_FOUND, "999999", [this] {
    v1::DeleteDemonstrationRequest req;
    req.set_id(999999);
    v1::DeleteResponse resp;
    auto ctx = Authorized(op_);
    return stub_->DeleteDemonstration(ctx.get(), req, &resp);
  });
  add("LearnSkill: unknown skill (0 demonstrations)", StatusCode::FAILED_PRECONDITION, "no-such-skill",
      [this] { return testing::LearnSkill(*stub_, op_, "no-such-skill"); });
  add("LearnSkill: one demonstration only", StatusCode::FAILED_PRECONDITION, "at least 2", [this] {
    const grpc::Status s = Upload(OneChunk(Line(30)));
    if (!s.ok()) return s;
    return testing::LearnSkill(*stub_, op_, "malformed");
  });
  // Debatable: the request is well formed, the stored data is not learnable (FAILED_PRECONDITION would fit
  // too), but the learning library reports parameter and data faults alike; the message names the demonstration.
  add("LearnSkill: stored demonstrations that cannot be segmented", StatusCode::INVALID_ARGUMENT, "cannot segment",
      [this] {
        for (int i = 0; i < 2; ++i) {  // two different lines: the same content twice is one demonstration
          const grpc::Status s = testing::Upload(*stub_, op_, testing::UploadMessages("straight-line", Line(30 + i)));
          if (!s.ok()) return s;
        }
        return testing::LearnSkill(*stub_, op_, "straight-line");
      });
  add("LearnSkill: demonstration 999999 not of the skill", StatusCode::NOT_FOUND, "demonstrations: 999999", [this] {
    v1::LearnSkillRequest req;
    req.set_skill("peg");
    req.add_demonstrations(999999);
    auto ctx = Authorized(op_);
    auto reader = stub_->LearnSkill(ctx.get(), req);
    return testing::ReadAll<v1::LearnSkillEvent>(reader);
  });
  add("LearnSkill: empty skill name", StatusCode::INVALID_ARGUMENT, "skill: empty",
      [this] { return testing::LearnSkill(*stub_, op_, ""); });
  add("GetSkill: unknown skill", StatusCode::NOT_FOUND, "no-such-skill", [this] {
    v1::GetSkillRequest req;
    req.set_skill("no-such-skill");
    v1::Skill resp;
    auto ctx = Authorized(op_);
    return stub_->GetSkill(ctx.get(), req, &resp);
  });
  add("ExportSkill: version 99 of a skill with 1", StatusCode::NOT_FOUND, "99", [this] {
    v1::GetSkillRequest req;
    req.set_skill("peg");
    req.set_version(99);
    v1::ExportResponse resp;
    auto ctx = Authorized(op_);
    return stub_->ExportSkill(ctx.get(), req, &resp);
  });
  add("ImportSkill: invalid JSON", StatusCode::INVALID_ARGUMENT, "json", [this] {
    v1::ImportSkillRequest req;
    req.set_json("{\"name\": \"x\", \"phases\": [");
    v1::Skill resp;
    auto ctx = Authorized(op_);
    return stub_->ImportSkill(ctx.get(), req, &resp);
  });
  add("ImportSkill: valid JSON of an empty skill", StatusCode::INVALID_ARGUMENT, "name", [this] {
    v1::ImportSkillRequest req;
    req.set_json("{}");
    v1::Skill resp;
    auto ctx = Authorized(op_);
    return stub_->ImportSkill(ctx.get(), req, &resp);
  });
  add("DeleteSkill: unknown skill", StatusCode::NOT_FOUND, "no-such-skill", [this] {
    v1::DeleteSkillRequest req;
    req.set_skill("no-such-skill");
    v1::DeleteResponse resp;
    auto ctx = Authorized(op_);
    return stub_->DeleteSkill(ctx.get(), req, &resp);
  });

  // ---- GenerateTrajectory ----
  add("GenerateTrajectory: phase unspecified", StatusCode::INVALID_ARGUMENT, "phase: 0", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.set_phase(v1::PHASE_UNSPECIFIED);
    return Generate(req);
  });
  add("GenerateTrajectory: phase 99", StatusCode::INVALID_ARGUMENT, "phase: 99", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.set_phase(static_cast<v1::Phase>(99));
    return Generate(req);
  });
  add("GenerateTrajectory: start x NaN", StatusCode::INVALID_ARGUMENT, "start: (nan", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.mutable_start()->set_x(kNaN);
    return Generate(req);
  });
  add("GenerateTrajectory: goal missing", StatusCode::INVALID_ARGUMENT, "goal: missing", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.clear_goal();
    return Generate(req);
  });
  add("GenerateTrajectory: start == goal", StatusCode::INVALID_ARGUMENT, "goal: equals start", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    *req.mutable_goal() = req.start();
    return Generate(req);
  });
  add("GenerateTrajectory: dt -0.01", StatusCode::INVALID_ARGUMENT, "dt: -0.01", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.set_dt(-0.01);
    return Generate(req);
  });
  add("GenerateTrajectory: unknown skill", StatusCode::NOT_FOUND, "no-such-skill", [this] {
    v1::GenerateTrajectoryRequest req = Trajectory();
    req.set_skill("no-such-skill");
    return Generate(req);
  });

  // ---- PlanTask and GeneralizeGoals ----
  add("PlanTask: neither image nor explicit goals", StatusCode::INVALID_ARGUMENT, "goals: give an image", [this] {
    v1::PlanTaskRequest req = Planning();
    req.clear_goals();
    return Plan(req);
  });
  add("PlanTask: explicit goals, pick == place", StatusCode::INVALID_ARGUMENT, "pick == place", [this] {
    v1::PlanTaskRequest req = Planning();
    auto* g = req.mutable_explicit_goals()->mutable_operations(0);
    *g->mutable_place() = g->pick();
    return Plan(req);
  });
  add("PlanTask: explicit goals, no operations", StatusCode::INVALID_ARGUMENT, "explicit_goals.operations: empty",
      [this] {
        v1::PlanTaskRequest req = Planning();
        req.mutable_explicit_goals()->clear_operations();
        return Plan(req);
      });
  add("PlanTask: explicit goal without place", StatusCode::INVALID_ARGUMENT, "operations[0].place: missing", [this] {
    v1::PlanTaskRequest req = Planning();
    req.mutable_explicit_goals()->mutable_operations(0)->clear_place();
    return Plan(req);
  });
  add("PlanTask: dt 0", StatusCode::INVALID_ARGUMENT, "dt: 0", [this] {
    v1::PlanTaskRequest req = Planning();
    req.set_dt(0.0);
    return Plan(req);
  });
  add("PlanTask: unknown task", StatusCode::NOT_FOUND, "no-such-task", [this] {
    v1::PlanTaskRequest req = Planning();
    req.set_task("no-such-task");
    return Plan(req);
  });
  add("PlanTask: empty image", StatusCode::INVALID_ARGUMENT, "image: empty",
      [this] { return Plan(PlanningInImage("")); });
  add("PlanTask: bytes that are no image", StatusCode::INVALID_ARGUMENT, "not a PNG or JPEG",
      [this] { return Plan(PlanningInImage("hello, this is not an image")); });
  // Issue 19, finding 10: OpenCV decodes a JPEG cut short (with an end marker appended) half grey, without a word.
  add("GeneralizeGoals: JPEG cut at 2/3 with an end marker appended", StatusCode::INVALID_ARGUMENT,
      "image: truncated or corrupt JPEG data", [this] {
        std::vector<std::uint8_t> jpeg;
        cv::imencode(".jpg", cv::imdecode(std::vector<std::uint8_t>(scene_.begin(), scene_.end()), cv::IMREAD_COLOR),
                     jpeg);
        std::string cut(jpeg.begin(), jpeg.begin() + static_cast<std::ptrdiff_t>(jpeg.size() * 2 / 3));
        cut += "\xff\xd9";
        return Generalize(cut);
      });
  add("PlanTask: corrupt PNG (bytes flipped in the pixel data)", StatusCode::INVALID_ARGUMENT, "corrupt PNG", [this] {
    std::string image = scene_;
    for (std::size_t i = image.size() / 2; i < image.size() / 2 + 64; ++i) image[i] = static_cast<char>(~image[i]);
    return Plan(PlanningInImage(image));
  });
  add("PlanTask: truncated PNG", StatusCode::INVALID_ARGUMENT, "truncated",
      [this] { return Plan(PlanningInImage(scene_.substr(0, scene_.size() / 2))); });
  add("PlanTask: image over max_image_mb", StatusCode::RESOURCE_EXHAUSTED, "over the limit of", [this] {
    return Plan(PlanningInImage(scene_ + std::string((static_cast<std::size_t>(kMaxImageMb) << 20) + 1, '\0')));
  });
  add("PlanTask: PNG header claiming 100000x100000", StatusCode::RESOURCE_EXHAUSTED, "100000x100000",
      [this] { return Plan(PlanningInImage(PngBomb(100000, 100000))); });
  add("PlanTask: 640x480 image, calibration 1920x1080", StatusCode::INVALID_ARGUMENT, "640x480", [this] {
    return Plan(PlanningInImage(testing::Png(cv::Mat(480, 640, CV_8UC3, cv::Scalar(90, 100, 110)))));
  });
  add("PlanTask: calibration 'cam-2' not stored", StatusCode::NOT_FOUND, "cam-2",
      [this] { return Plan(PlanningInImage(scene_, "cam-2")); });
  add("GeneralizeGoals: calibration 'cam-2' not stored", StatusCode::NOT_FOUND, "cam-2",
      [this] { return Generalize(scene_, "cam-2"); });
  add("GeneralizeGoals: PNG header claiming 100000x100000", StatusCode::RESOURCE_EXHAUSTED, "100000x100000",
      [this] { return Generalize(PngBomb(100000, 100000)); });
  add("GeneralizeGoals: no image", StatusCode::INVALID_ARGUMENT, "image: empty", [this] { return Generalize(""); });

  // ---- LearnTask ----
  add("LearnTask: empty stream", StatusCode::INVALID_ARGUMENT, "header: missing", [this] { return Task({}); });
  add("LearnTask: keyframes 4 (not 2 * eta + 1)", StatusCode::INVALID_ARGUMENT, "header.keyframes: 4",
      [this] { return Task({testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 4)}); });
  add("LearnTask: source unspecified", StatusCode::INVALID_ARGUMENT, "header.source: 0", [this] {
    return Task({testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_UNSPECIFIED, 3)});
  });
  add("LearnTask: chunk before the header", StatusCode::INVALID_ARGUMENT, "before the header", [this] {
    return Task({testing::FilePart(0, keyframes_[0], true),
                 testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 3)});
  });
  add("LearnTask: header twice", StatusCode::INVALID_ARGUMENT, "header: given twice", [this] {
    return Task({testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 3),
                 testing::TaskHeader("bad-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, 3)});
  });
  add("LearnTask: file 1 never marked last (truncated)", StatusCode::INVALID_ARGUMENT, "file 1: truncated", [this] {
    std::vector<v1::LearnTaskRequest> m = ThreeKeyframes(0, keyframes_[0]);
    for (auto& part : m) {
      if (part.has_chunk() && part.chunk().index() == 1) part.mutable_chunk()->set_last(false);
    }
    return Task(m);
  });
  add("LearnTask: chunk index 9 of 3 files", StatusCode::INVALID_ARGUMENT, "chunk.index: 9", [this] {
    std::vector<v1::LearnTaskRequest> m = ThreeKeyframes(0, keyframes_[0]);
    m.push_back(testing::FilePart(9, "x", true));
    return Task(m);
  });
  add("LearnTask: chunk for a file already complete", StatusCode::INVALID_ARGUMENT, "already complete", [this] {
    std::vector<v1::LearnTaskRequest> m = ThreeKeyframes(0, keyframes_[0]);
    m.push_back(testing::FilePart(0, "x", true));
    return Task(m);
  });
  add("LearnTask: keyframe 1 is a truncated PNG", StatusCode::INVALID_ARGUMENT, "keyframe 1",
      [this] { return Task(ThreeKeyframes(1, keyframes_[1].substr(0, keyframes_[1].size() / 3))); });
  add("LearnTask: keyframe 2 claims 100000x100000", StatusCode::RESOURCE_EXHAUSTED, "keyframe 2",
      [this] { return Task(ThreeKeyframes(2, PngBomb(100000, 100000))); });
  add("LearnTask: keyframe 0 over max_image_mb", StatusCode::RESOURCE_EXHAUSTED, "over the limit of", [this] {
    return Task(ThreeKeyframes(0, std::string((static_cast<std::size_t>(kMaxImageMb) << 20) + 1, 'x')));
  });
  add("LearnTask: calibration 'cam-2' not stored", StatusCode::NOT_FOUND, "cam-2", [this] {
    std::vector<v1::LearnTaskRequest> m = ThreeKeyframes(0, keyframes_[0]);
    m[0].mutable_header()->set_calibration("cam-2");
    return Task(m);
  });
  add("LearnTask: truncated video (first 40% of an AVI)", StatusCode::INVALID_ARGUMENT, "video",
      [this] { return Task(Video(video_.substr(0, video_.size() * 2 / 5))); });
  add("LearnTask: video of garbage bytes", StatusCode::INVALID_ARGUMENT, "video",
      [this] { return Task(Video(std::string(100000, 'v'))); });

  // ---- calibration ----
  add("PutCalibration: 2x3 camera matrix", StatusCode::INVALID_ARGUMENT, "camera_matrix", [this] {
    v1::PutCalibrationRequest req;
    *req.mutable_calibration() = codec::EncodeCalibration(testing::TestCalibration(), "bad");
    v1::Matrix* k = req.mutable_calibration()->mutable_camera_matrix();
    k->set_rows(2);
    k->set_cols(3);
    k->mutable_data()->Truncate(6);
    v1::Calibration resp;
    auto ctx = Authorized(op_);
    return stub_->PutCalibration(ctx.get(), req, &resp);
  });
  add("PutCalibration: principal point outside the image", StatusCode::INVALID_ARGUMENT, "calibration.", [this] {
    v1::PutCalibrationRequest req;
    *req.mutable_calibration() = codec::EncodeCalibration(testing::TestCalibration(), "bad");
    req.mutable_calibration()->mutable_camera_matrix()->set_data(2, 5000.0);
    v1::Calibration resp;
    auto ctx = Authorized(op_);
    return stub_->PutCalibration(ctx.get(), req, &resp);
  });
  add("GetCalibration: 'cam-2' not stored", StatusCode::NOT_FOUND, "cam-2", [this] {
    v1::GetCalibrationRequest req;
    req.set_name("cam-2");
    v1::Calibration resp;
    auto ctx = Authorized(op_);
    return stub_->GetCalibration(ctx.get(), req, &resp);
  });

  // ---- tokens and roles ----
  add("ListSkills: wrong token", StatusCode::UNAUTHENTICATED, "unknown or revoked token", [this] {
    v1::ListSkillsResponse resp;
    auto ctx = Authorized("not-a-token");
    return stub_->ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp);
  });
  add("ListSkills: missing token", StatusCode::UNAUTHENTICATED, "missing token", [this] {
    v1::ListSkillsResponse resp;
    auto ctx = Authorized("");
    return stub_->ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp);
  });
  add("ListSkills: 'Basic' authorization instead of 'Bearer'", StatusCode::UNAUTHENTICATED, "Bearer", [this] {
    v1::ListSkillsResponse resp;
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", "Basic " + op_);
    return stub_->ListSkills(&ctx, v1::ListSkillsRequest(), &resp);
  });
  add("upload: wrong token", StatusCode::UNAUTHENTICATED, "unknown or revoked token",
      [this] { return Upload(OneChunk(Line(10)), "not-a-token"); });
  add("DeleteSkill: cell token (wrong role)", StatusCode::PERMISSION_DENIED, "role cell may not call DeleteSkill",
      [this] {
        v1::DeleteSkillRequest req;
        req.set_skill("peg");
        v1::DeleteResponse resp;
        auto ctx = Authorized(cell_);
        return stub_->DeleteSkill(ctx.get(), req, &resp);
      });
  add("upload: cell token (wrong role)", StatusCode::PERMISSION_DENIED, "may not call UploadDemonstration",
      [this] { return Upload(OneChunk(Line(10)), cell_); });
  add("CreateToken: ROLE_UNSPECIFIED", StatusCode::INVALID_ARGUMENT, "role: 0", [this] {
    v1::CreateTokenRequest req;
    v1::CreateTokenResponse resp;
    auto ctx = Authorized(op_);
    return stub_->CreateToken(ctx.get(), req, &resp);
  });
  add("CreateToken: role 42", StatusCode::INVALID_ARGUMENT, "role: 42", [this] {
    v1::CreateTokenRequest req;
    req.set_role(static_cast<v1::Role>(42));
    v1::CreateTokenResponse resp;
    auto ctx = Authorized(op_);
    return stub_->CreateToken(ctx.get(), req, &resp);
  });
  add("RevokeToken: unknown id", StatusCode::NOT_FOUND, "no-such-token", [this] {
    v1::RevokeTokenRequest req;
    req.set_id("no-such-token");
    v1::TokenInfo resp;
    auto ctx = Authorized(op_);
    return stub_->RevokeToken(ctx.get(), req, &resp);
  });

  // ---- executions ----
  add("ReportExecution: unknown plan", StatusCode::NOT_FOUND, "no-such-plan", [this] {
    v1::ExecutionReport req;
    req.set_plan_id("no-such-plan");
    req.set_cell("cell-1");
    v1::ExecutionReport resp;
    auto ctx = Authorized(cell_);
    return stub_->ReportExecution(ctx.get(), req, &resp);
  });
  add("ReportExecution: empty plan id", StatusCode::INVALID_ARGUMENT, "plan_id: empty", [this] {
    v1::ExecutionReport req;
    v1::ExecutionReport resp;
    auto ctx = Authorized(cell_);
    return stub_->ReportExecution(ctx.get(), req, &resp);
  });
  add("ListExecutions: unknown plan", StatusCode::NOT_FOUND, "no-such-plan", [this] {
    v1::ListExecutionsRequest req;
    req.set_plan_id("no-such-plan");
    v1::ListExecutionsResponse resp;
    auto ctx = Authorized(cell_);
    return stub_->ListExecutions(ctx.get(), req, &resp);
  });
  return t;
}

// Verifies that every malformed request of the table gets the status it deserves, with a message naming the
// field or value at fault, and that the server answers its health check after each one.
TEST_F(MalformedRequestsTest, EveryMalformedRequestGetsItsStatusAndTheServerStaysUp) {
  LearnTheLibrary();
  if (HasFatalFailure()) return;
  const std::vector<Case> table = Table();
  EXPECT_GE(table.size(), 25u);
  int passed = 0;
  for (const Case& c : table) {
    SCOPED_TRACE(c.request);
    const grpc::Status status = c.send();
    const bool code_ok = status.error_code() == c.expected;
    const bool message_ok = status.error_message().find(c.needle) != std::string::npos;
    EXPECT_EQ(testing::StatusName(status.error_code()), std::string(testing::StatusName(c.expected)))
        << "message: " << status.error_message();
    EXPECT_TRUE(message_ok) << "message \"" << status.error_message() << "\" does not contain \"" << c.needle << "\"";
    passed += code_ok && message_ok;
    std::cout << "  " << c.request << " -> " << testing::StatusName(status.error_code()) << ": "
              << status.error_message().substr(0, 110) << "\n";
    ASSERT_TRUE(server_->Healthy()) << "the server stopped answering after: " << c.request;
  }
  std::cout << passed << " of " << table.size() << " malformed requests got their expected status\n";
}

}  // namespace
}  // namespace skill
