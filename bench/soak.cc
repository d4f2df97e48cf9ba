// skill-soak: N clients mixing the server's calls for T seconds against a skill-server it starts itself, with the
// figures a factory asks of a long-running service: calls and errors by status (expected refusals apart), the
// server's resident memory and open files over time, and latency percentiles per window. With --kill-at S the
// server is SIGKILLed S seconds in and restarted on the same data directory; every upload acknowledged before
// (or after) must be in the library at the end.
//
//   skill-soak [--clients 64] [--seconds 600] [--window 10] [--kill-at 0] [--seed 1] [--heavy-share 0.004] [--no-video]
//
// The mix per client call: health 20%, PlanTask with explicit goals 30%, GenerateTrajectory 10%, ListSkills and
// GetSkill 10%, UploadDemonstration 10% (each acknowledged id remembered), ReportExecution 5%, a call without a
// token 5% (expects UNAUTHENTICATED), an over-limit plan 5% (expects RESOURCE_EXHAUSTED), a malformed trajectory
// request 5% (expects INVALID_ARGUMENT). Before that draw, a small share of the calls (--heavy-share, 0.4%: 0.1% each)
// are the heavy ones: LearnSkill (relearning the soak skill), ImportSkill and ImportTask (the soak's own exports, as new versions) and
// LearnTask from an MJPEG video, at most one of each kind in flight (a client that draws a busy kind makes an
// ordinary call instead); they are counted as learn:, import-skill:, import-task: and video: statuses. Exit status 0 when there were no unexpected errors, the RSS after warm-up
// stayed within --rss-tolerance of its first window, the open files did not grow by more than 16, and nothing
// acknowledged was lost.
#include <signal.h>
#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>
#include <opencv2/videoio.hpp>

#include "grpc/health/v1/health.grpc.pb.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace {

using namespace skill;
using Clock = std::chrono::steady_clock;
using grpc::StatusCode;

long ProcStatusKiB(pid_t pid, const char* key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(key, 0) == 0) return std::stol(line.substr(std::strlen(key)));
  }
  return -1;
}

long OpenFiles(pid_t pid) {
  std::error_code ec;
  long n = 0;
  for (auto it = std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
       !ec && it != std::filesystem::directory_iterator(); it.increment(ec)) {
    ++n;
  }
  return n;
}

v1::Vector3 Vec(double x, double y, double z) {
  v1::Vector3 v;
  v.set_x(x);
  v.set_y(y);
  v.set_z(z);
  return v;
}

struct Window {
  std::vector<double> latencies_ms;
  std::map<std::string, long> statuses;  // "OK", "expected UNAUTHENTICATED", "UNAVAILABLE" ...
  long unexpected = 0;
};

class Soak {
 public:
  Soak(testing::ServerProcess& server, int clients, std::uint64_t seed, double heavy_share, bool video)
      : server_(server), clients_(clients), seed_(seed), heavy_share_(heavy_share), video_calls_(video) {}

  void SetUp() {
    auto stub = server_.Stub();
    op_ = server_.operator_token();
    cell_ = testing::CreateToken(*stub, op_, v1::ROLE_CELL);
    for (const auto& d : sim::SimulateDemonstrations(4, seed_)) {
      if (!testing::Upload(*stub, op_, testing::UploadMessages("soak", testing::ToSamples(d.trajectory))).ok()) {
        throw std::runtime_error("cannot upload the soak's demonstrations");
      }
    }
    v1::Skill skill;
    if (!testing::LearnSkill(*stub, op_, "soak", &skill).ok()) throw std::runtime_error("cannot learn the soak skill");
    skill_json_ = codec::ToJson(skill);
    // A task for PlanTask: the learned skill's task made from explicit goals needs a stored task; learn one from
    // the test camera's keyframes.
    const learning::CameraCalibration calibration = testing::TestCalibration();
    v1::PutCalibrationRequest put;
    *put.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
    v1::Calibration stored;
    auto ctx = testing::Authorized(op_);
    if (!stub->PutCalibration(ctx.get(), put, &stored).ok()) throw std::runtime_error("cannot put the calibration");
    sim::TopCamera camera(calibration);
    sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));  // not const: Frame caches
    std::vector<std::string> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(testing::Png(demonstration.Keyframe(k)));
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader(
        "soak-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, static_cast<std::uint32_t>(keyframes.size()))};
    testing::AppendFiles(keyframes, &messages);
    v1::Task task;
    if (!testing::LearnTask(*stub, op_, messages, &task).ok()) throw std::runtime_error("cannot learn the soak task");
    task_json_ = codec::ToJson(task);
    // The same demonstration as its video with the moving hand (MJPEG in AVI, OpenCV's writer) for LearnTask: about
    // a minute to render and learn once, so --no-video (the CI smoke run) leaves it out.
    if (!video_calls_) return;
    const std::filesystem::path video = testing::TempDir("soak-video") / "demo.avi";
    {
      cv::VideoWriter writer(video.string(), cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                             demonstration.fps(), cv::Size(calibration.width, calibration.height));
      if (!writer.isOpened()) throw std::runtime_error("cannot write the soak's video");
      writer.set(cv::VIDEOWRITER_PROP_QUALITY, 40);  // at OpenCV's default of 95 the video is 87 MB
      for (int i = 0; i < demonstration.frame_count(); ++i) writer.write(demonstration.Frame(i));
    }
    std::ifstream in(video, std::ios::binary);
    video_.assign(std::istreambuf_iterator<char>(in), {});
    std::filesystem::remove_all(video.parent_path());
    std::printf("video: %d frames, %.1f MB\n", demonstration.frame_count(), video_.size() / 1e6);
    const grpc::Status from_video = testing::LearnTask(*stub, op_, VideoMessages());
    if (!from_video.ok()) throw std::runtime_error("cannot learn from the video: " + from_video.error_message());
  }

  void Run(double seconds, double window_s, double kill_at) {
    stop_ = false;
    const auto start = Clock::now();
    std::vector<std::thread> threads;
    for (int c = 0; c < clients_; ++c) threads.emplace_back([this, c] { Client(c); });
    int index = 0;
    bool killed = false;
    std::printf("window  t_s  calls  unexpected  p50_ms  p99_ms  rss_mib  fds  statuses\n");
    while (Clock::now() - start < std::chrono::duration<double>(seconds)) {
      std::this_thread::sleep_for(std::chrono::duration<double>(window_s));
      const double t = std::chrono::duration<double>(Clock::now() - start).count();
      if (kill_at > 0 && !killed && t >= kill_at) {
        killed = true;
        std::printf("SIGKILL at %.1f s, restarting\n", t);
        restarted_ = true;  // from here on, UNAVAILABLE is the kill's
        std::lock_guard<std::mutex> lock(server_mutex_);
        server_.Kill();
        server_.Start();
      }
      Window w;
      {
        std::lock_guard<std::mutex> lock(window_mutex_);
        std::swap(w, window_);
      }
      long rss = -1, fds = -1;
      {
        std::lock_guard<std::mutex> lock(server_mutex_);
        rss = ProcStatusKiB(server_.pid(), "VmRSS:");
        fds = OpenFiles(server_.pid());
      }
      std::sort(w.latencies_ms.begin(), w.latencies_ms.end());
      const auto pct = [&w](double q) {
        return w.latencies_ms.empty() ? 0.0 : w.latencies_ms[static_cast<std::size_t>(q * (w.latencies_ms.size() - 1))];
      };
      std::string statuses;
      for (const auto& [k, v] : w.statuses) statuses += k + "=" + std::to_string(v) + " ";
      std::printf("%6d %5.0f %6zu %10ld %7.2f %7.2f %8.1f %4ld  %s\n", index, t, w.latencies_ms.size(), w.unexpected,
                  pct(0.5), pct(0.99), rss / 1024.0, fds, statuses.c_str());
      std::fflush(stdout);
      windows_.push_back({t, static_cast<double>(w.latencies_ms.size()), static_cast<double>(w.unexpected), pct(0.5),
                          pct(0.99), rss / 1024.0, static_cast<double>(fds), killed && index > 0});
      for (const auto& [k, v] : w.statuses) totals_[k] += v;
      ++index;
    }
    stop_ = true;
    for (std::thread& t : threads) t.join();
  }

  // The figures and the verdict.
  int Report(double rss_tolerance, double idle_s) {
    if (idle_s > 0) {  // the server's RSS once it has been idle (malloc_trim after a burst)
      const long busy = ProcStatusKiB(server_.pid(), "VmRSS:");
      std::this_thread::sleep_for(std::chrono::duration<double>(idle_s));
      std::printf("RSS at the end of the load %.1f MiB, after %.0f s idle %.1f MiB\n", busy / 1024.0, idle_s,
                  ProcStatusKiB(server_.pid(), "VmRSS:") / 1024.0);
    }
    long unexpected = 0;
    for (const auto& w : windows_) unexpected += static_cast<long>(w.unexpected);
    std::printf("totals:");
    for (const auto& [k, v] : totals_) std::printf(" %s=%ld", k.c_str(), v);
    std::printf("\n");
    // Warm-up: the first window; RSS and fds compared from the second on (after a restart, from the restart).
    const std::size_t first = windows_.size() > 2 ? 1 : 0;
    double rss_first = windows_.empty() ? 0 : windows_[first].rss_mib, rss_max = 0, fds_first = 0, fds_max = 0;
    fds_first = windows_.empty() ? 0 : windows_[first].fds;
    for (std::size_t i = first; i < windows_.size(); ++i) {
      rss_max = std::max(rss_max, windows_[i].rss_mib);
      fds_max = std::max(fds_max, windows_[i].fds);
    }
    // Nothing acknowledged lost: every acknowledged upload id is in the library.
    std::set<std::uint64_t> present;
    bool listed = false;
    {
      // The listing of ~100,000 uploads is over gRPC's 4 MiB default for a received message (10 minutes of 64
      // clients: 12 MB): this channel takes what the server may send (max_message_mb, 64 by default).
      grpc::ChannelArguments big;
      big.SetMaxReceiveMessageSize(64 << 20);
      auto stub = v1::SkillService::NewStub(
          grpc::CreateCustomChannel(server_.address(), grpc::InsecureChannelCredentials(), big));
      v1::ListDemonstrationsRequest req;
      req.set_skill("soak-upload");
      v1::ListDemonstrationsResponse resp;
      auto ctx = testing::Authorized(op_);
      const grpc::Status s = stub->ListDemonstrations(ctx.get(), req, &resp);
      if (!s.ok()) std::printf("ListDemonstrations: %s: the acknowledged uploads were NOT checked\n", s.error_message().c_str());
      listed = s.ok();
      for (const auto& d : resp.demonstrations()) present.insert(d.id());
    }
    long lost = 0;
    {
      std::lock_guard<std::mutex> lock(acked_mutex_);
      for (std::uint64_t id : acked_) lost += present.count(id) == 0;
    }
    const bool rss_ok = restarted_ || rss_max <= rss_first * (1.0 + rss_tolerance);
    std::printf("unexpected errors %ld; RSS %.1f MiB after warm-up, at most %.1f MiB (%+.1f%%)%s; open files %.0f -> at "
                "most %.0f; acknowledged uploads %zu, lost %ld\n",
                unexpected, rss_first, rss_max, 100.0 * (rss_max / std::max(rss_first, 1.0) - 1.0),
                restarted_ ? " (restarted: not judged)" : "", fds_first, fds_max, acked_.size(), lost);
    const bool ok = unexpected == 0 && rss_ok && fds_max <= fds_first + 16 && listed && lost == 0;
    std::printf("soak: %s\n", ok ? "PASSED" : "FAILED");
    return ok ? 0 : 1;
  }

 private:
  struct WindowFigures {
    double t, calls, unexpected, p50, p99, rss_mib, fds;
    bool after_kill;
  };

  void Record(const std::string& what, double ms, bool unexpected) {
    std::lock_guard<std::mutex> lock(window_mutex_);
    window_.latencies_ms.push_back(ms);
    ++window_.statuses[what];
    if (unexpected) ++window_.unexpected;
  }

  std::vector<v1::LearnTaskRequest> VideoMessages() const {
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader("soak-video", v1::LearnTaskHeader::SOURCE_VIDEO, 0)};
    testing::AppendFiles({video_}, &messages);
    return messages;
  }

  // One of the heavy calls (kind 0 LearnSkill, 1 ImportSkill, 2 ImportTask, 3 LearnTask from the video).
  grpc::Status Heavy(v1::SkillService::Stub& stub, int kind) {
    if (kind == 0) return testing::LearnSkill(stub, op_, "soak");
    if (kind == 3) return testing::LearnTask(stub, op_, VideoMessages());
    auto ctx = testing::Authorized(op_);
    if (kind == 1) {
      v1::ImportSkillRequest req;
      req.set_json(skill_json_);
      req.set_rename("soak-import");
      v1::Skill resp;
      return stub.ImportSkill(ctx.get(), req, &resp);
    }
    v1::ImportTaskRequest req;
    req.set_json(task_json_);
    req.set_rename("soak-import");
    v1::Task resp;
    return stub.ImportTask(ctx.get(), req, &resp);
  }

  void Client(int c) {
    std::mt19937_64 rng(seed_ * 1000003 + static_cast<std::uint64_t>(c));
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::shared_ptr<grpc::Channel> channel;
    std::string address;
    while (!stop_) {
      {
        std::lock_guard<std::mutex> lock(server_mutex_);
        if (address != server_.address()) {
          address = server_.address();
          channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
        }
      }
      auto stub = v1::SkillService::NewStub(channel);
      const double heavy = u(rng);
      if (heavy < heavy_share_) {
        static const char* const kHeavyNames[] = {"learn:", "import-skill:", "import-task:", "video:"};
        const int kind = std::min(video_calls_ ? 3 : 2, static_cast<int>(heavy / heavy_share_ * (video_calls_ ? 4 : 3)));
        bool idle = false;
        if (heavy_busy_[kind].compare_exchange_strong(idle, true)) {
          const auto start = Clock::now();
          const grpc::Status s = Heavy(*stub, kind);
          heavy_busy_[kind] = false;
          const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
          const bool around_kill = restarted_ && s.error_code() == StatusCode::UNAVAILABLE;
          if (!s.ok() && !around_kill) {
            std::fprintf(stderr, "%s %s: %s\n", kHeavyNames[kind], testing::StatusName(s.error_code()),
                         s.error_message().c_str());
          }
          Record(std::string(kHeavyNames[kind]) + (around_kill ? "UNAVAILABLE(restart)" : testing::StatusName(s.error_code())),
                 ms, !s.ok() && !around_kill);
          continue;
        }
      }
      const double r = u(rng);
      const auto start = Clock::now();
      grpc::Status s;
      StatusCode expected = StatusCode::OK;
      std::uint64_t uploaded = 0;
      if (r < 0.20) {
        auto health = grpc::health::v1::Health::NewStub(channel);
        grpc::ClientContext ctx;
        ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        grpc::health::v1::HealthCheckResponse resp;
        s = health->Check(&ctx, grpc::health::v1::HealthCheckRequest(), &resp);
      } else if (r < 0.50 || (r >= 0.90 && r < 0.95)) {
        const bool over = r >= 0.90;
        v1::PlanTaskRequest req;
        req.set_task("soak-task");
        req.set_skill("soak");
        req.set_dt(over ? 1e-4 : 0.02);
        for (int i = 0; i < (over ? 100 : 4); ++i) {
          auto* g = req.mutable_explicit_goals()->add_operations();
          *g->mutable_pick() = Vec(0.30 + 0.02 * (u(rng) - 0.5), -0.14 + 0.05 * i, 0.03);
          *g->mutable_place() = Vec(0.28 + 0.02 * (u(rng) - 0.5), 0.15 - 0.05 * i, 0.05);
        }
        if (over) expected = StatusCode::RESOURCE_EXHAUSTED;
        auto ctx = testing::Authorized(cell_, 10);
        auto reader = stub->PlanTask(ctx.get(), req);
        s = testing::ReadAll<v1::PlanChunk>(reader);
      } else if (r < 0.60 || r >= 0.95) {
        const bool bad = r >= 0.95;
        v1::GenerateTrajectoryRequest req;
        req.set_skill("soak");
        req.set_phase(v1::PHASE_ARRIVE_PLACE);
        *req.mutable_start() = Vec(0.3, -0.14, 0.03);
        *req.mutable_goal() = bad ? Vec(std::nan(""), 0.15, 0.05) : Vec(0.28, 0.15 + 0.01 * u(rng), 0.05);
        req.set_dt(0.01);
        if (bad) expected = StatusCode::INVALID_ARGUMENT;
        auto ctx = testing::Authorized(cell_, 10);
        auto reader = stub->GenerateTrajectory(ctx.get(), req);
        s = testing::ReadAll<v1::TrajectoryChunk>(reader);
      } else if (r < 0.70) {
        auto ctx = testing::Authorized(cell_, 10);
        if (r < 0.65) {
          v1::ListSkillsResponse resp;
          s = stub->ListSkills(ctx.get(), v1::ListSkillsRequest(), &resp);
        } else {
          v1::GetSkillRequest req;
          req.set_skill("soak");
          v1::Skill resp;
          s = stub->GetSkill(ctx.get(), req, &resp);
        }
      } else if (r < 0.80) {
        v1::Samples samples;
        for (int i = 0; i < 100; ++i) {
          samples.add_t(i / 15.0);
          samples.add_x(0.2 + 0.001 * i);
          samples.add_y(0.1 * u(rng));
          samples.add_z(0.1);
        }
        v1::DemonstrationInfo info;
        s = testing::Upload(*stub, op_, testing::UploadMessages("soak-upload", samples), &info);
        if (s.ok()) uploaded = info.id();
      } else if (r < 0.85) {
        v1::ExecutionReport req;
        req.set_plan_id("soak-plan");
        auto* o = req.add_operations();
        o->set_operation(1);
        o->set_outcome(v1::OUTCOME_SUCCEEDED);
        v1::ExecutionReport resp;
        auto ctx = testing::Authorized(cell_, 10);
        s = stub->ReportExecution(ctx.get(), req, &resp);
        expected = StatusCode::NOT_FOUND;  // no stored plan of that id: a refusal with a precise status
        if (s.ok()) expected = StatusCode::OK;
      } else {
        grpc::ClientContext ctx;
        ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        v1::ListSkillsResponse resp;
        s = stub->ListSkills(&ctx, v1::ListSkillsRequest(), &resp);
        expected = StatusCode::UNAUTHENTICATED;
      }
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      if (uploaded != 0) {
        std::lock_guard<std::mutex> lock(acked_mutex_);
        acked_.push_back(uploaded);
      }
      // Calls that meet the kill are UNAVAILABLE (or cut short): expected only around a restart.
      const bool around_kill = restarted_ && s.error_code() == StatusCode::UNAVAILABLE;
      const bool as_expected = s.error_code() == expected;
      const std::string name = std::string(as_expected && expected != StatusCode::OK ? "expected " : "") +
                               testing::StatusName(s.error_code());
      Record(around_kill ? "UNAVAILABLE(restart)" : name, ms, !as_expected && !around_kill);
    }
  }

  testing::ServerProcess& server_;
  int clients_;
  std::uint64_t seed_;
  double heavy_share_;
  bool video_calls_;
  std::string op_, cell_;
  std::string skill_json_, task_json_, video_;  // the heavy calls' inputs
  std::atomic<bool> heavy_busy_[4] = {false, false, false, false};
  std::atomic<bool> stop_{false};
  std::atomic<bool> restarted_{false};
  std::mutex window_mutex_, server_mutex_, acked_mutex_;
  Window window_;
  std::vector<WindowFigures> windows_;
  std::map<std::string, long> totals_;
  std::vector<std::uint64_t> acked_;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"skill-soak: N clients mixing every call against a skill-server it starts"};
  int clients = 64;
  double seconds = 600, window = 10, kill_at = 0, rss_tolerance = 0.10, idle_s = 0;
  std::uint64_t seed = 1;
  double heavy_share = 0.004;
  bool video = true;
  app.add_option("--clients", clients, "concurrent clients")->capture_default_str()->check(CLI::Range(1, 1024));
  app.add_option("--seconds", seconds, "length of the soak")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--window", window, "seconds per reported window")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--kill-at", kill_at, "SIGKILL and restart the server this many seconds in (0: never)");
  app.add_option("--rss-tolerance", rss_tolerance, "RSS growth allowed after warm-up")->capture_default_str();
  app.add_option("--idle", idle_s, "after the load, report the server's RSS once idle this long (0: not)");
  app.add_option("--seed", seed, "seed of the clients' draws")->capture_default_str();
  app.add_option("--heavy-share", heavy_share, "share of calls that learn, import or learn from the video")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.1));
  app.add_flag("!--no-video", video, "no LearnTask from a video (its set-up takes about a minute)");
  CLI11_PARSE(app, argc, argv);
  rlimit r{};
  getrlimit(RLIMIT_NOFILE, &r);
  r.rlim_cur = r.rlim_max;
  setrlimit(RLIMIT_NOFILE, &r);
  const std::filesystem::path dir = testing::TempDir("soak");
  int status = 1;
  try {
    testing::ServerProcess server(dir / "data");
    Soak soak(server, clients, seed, heavy_share, video);
    soak.SetUp();
    soak.Run(seconds, window, kill_at);
    status = soak.Report(rss_tolerance, idle_s);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-soak: error: %s\n", e.what());
  }
  std::filesystem::remove_all(dir);
  return status;
}
