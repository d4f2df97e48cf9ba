// bench_server_load: the service's load figure (server issue, acceptance 5). N concurrent clients, each on its own
// channel (its own TCP connection), call the server in a closed loop for T seconds; the figures are the rate, the
// latency percentiles and the errors of whole-task planning with explicit goals (PlanTask, 4 operations, dt =
// 0.02 s) against the empty RPC on the same server (grpc.health.v1.Health/Check). The bar: planning at >= 50% of
// the empty RPC's rate with 16 clients.
//
//   bench_server_load [--server HOST:PORT --token-file F] [--clients 16] [--seconds 10] [--rpc plan|health|both]
//                     [--seed 1] [--goal-spread 0.02] [--dt 0.02] [--rounds 1]
//                     [--storage-engine sqlite|postgres --dsn-file F]
//
// Every plan call asks for new goals: each pick and place point of the task's reproduction moved by a uniform
// draw within +-spread in x and y (a seeded generator per client), so that no two calls plan the same request.
//
// Without --server it starts its own skill-server on 127.0.0.1:0 with a temporary data directory (removed at the
// end). It sets up what the plan needs itself: simulated demonstrations uploaded and learned into a skill, and a
// task learned in-process from rendered keyframes and imported (an existing skill and task of those names on the
// server are reused). With --rpc both the two kinds run one after the other, each alone on the server for T s;
// with --rounds R they alternate R times, T / R s each, and each kind's figures pool its rounds (on a machine
// shared with other work both kinds then meet the same other load). Exit status 0 when every call succeeded.
//
// Over 600 lines on purpose: it is one program's single flow (set-up of the server and its skill and task, the
// closed-loop clients, the paired rounds, the report), each part used once and only here; split into files it
// would spread one measurement's definition over several places without making any part reusable.
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <absl/synchronization/mutex.h>
#include <grpcpp/grpcpp.h>
#include <libpq-fe.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "vision/camera.h"
#include "vision/vsl.h"
#include "codec/plan_codec.h"
#include "codec/skill_codec.h"
#include "codec/task_codec.h"
#include "codec/vector3.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "skill/v1/service.grpc.pb.h"

namespace {

using namespace skill;
using Clock = std::chrono::steady_clock;

constexpr const char* kSkill = "bench-load-skill";
constexpr const char* kTask = "bench-load-task";
constexpr double kDefaultDt = 0.02;  // s: the acceptance figure's plans (~1400 points, ~90 kB)
constexpr int kMaxMessageBytes = 64 << 20;

// ---- the server: someone else's, or our own child process ------------------------------------------------------

// CPU seconds (user + system) of process `pid` so far, from /proc/PID/stat; 0 if it is gone.
double ProcessCpuSecondsOf(long pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(f)), {});
  const std::size_t close = text.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos) return 0.0;
  std::istringstream fields(text.substr(close + 2));
  std::string field;
  double ticks = 0.0;
  for (int i = 3; i <= 15 && fields >> field; ++i) {
    if (i == 14 || i == 15) ticks += std::stod(field);
  }
  return ticks / static_cast<double>(sysconf(_SC_CLK_TCK));
}

// The CPU of a PostgreSQL cluster of this machine (issue 20: a plan's cost on PostgreSQL includes the database's):
// its postmaster (the first line of DATA/postmaster.pid) and every process it started (the backends serving the
// server's connections, the WAL writer, the checkpointer). A backend that exits takes its CPU with it; the
// server's pooled connections live as long as the server.
class DatabaseCpu {
 public:
  explicit DatabaseCpu(const std::filesystem::path& data_dir) {
    std::ifstream f(data_dir / "postmaster.pid");
    if (!(f >> postmaster_)) throw std::runtime_error((data_dir / "postmaster.pid").string() + ": cannot read");
  }
  double Seconds() const {
    double total = ProcessCpuSecondsOf(postmaster_);
    std::error_code ec;
    for (const auto& entry : std::filesystem::directory_iterator("/proc", ec)) {
      const std::string name = entry.path().filename().string();
      if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
      std::ifstream stat(entry.path() / "stat");
      std::string text((std::istreambuf_iterator<char>(stat)), {});
      const std::size_t close = text.rfind(')');
      if (close == std::string::npos) continue;
      std::istringstream fields(text.substr(close + 2));
      std::string state;
      long parent = 0;
      if (fields >> state >> parent && parent == postmaster_) total += ProcessCpuSecondsOf(std::stol(name));
    }
    return total;
  }

 private:
  long postmaster_ = 0;
};

class OwnServer {
 public:
  /// `dsn` non-empty: the server's library is that PostgreSQL database (--storage-engine postgres), else SQLite
  /// in the temporary data directory.
  OwnServer(const std::string& binary, const std::string& log_level, const std::string& dsn = "") {
    dir_ = std::filesystem::temp_directory_path() / ("bench_server_load_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    const std::filesystem::path out = dir_ / "server.stdout";
    // The connection string by the environment, never on a command line (it may hold a password); set before
    // fork, so that the child only execs.
    if (!dsn.empty()) ::setenv("SKILL_STORAGE_DSN", dsn.c_str(), 1);
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      // The server's default is one info line per call (the health check is not logged): that is part of a
      // plan's cost as deployed, unless --server-log-level says otherwise.
      const std::filesystem::path config = dir_ / "bench.yaml";
      std::ofstream(config) << "log:\n  level: " << log_level << "\n";
      const std::string cmd = "exec " + binary + " --config " + config.string() + " --data-dir " +
                              (dir_ / "data").string() + " --listen 127.0.0.1:0" +
                              (dsn.empty() ? "" : " --storage-engine postgres") + " >" + out.string() + " 2>" +
                              (dir_ / "server.log").string();
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    const auto deadline = Clock::now() + std::chrono::seconds(20);
    while (Clock::now() < deadline) {
      std::ifstream f(out);
      std::string word, address;
      if (f >> word >> word >> address && address.find(':') != std::string::npos) {
        address_ = address;
        break;
      }
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        throw std::runtime_error("skill-server exited at start; see " + (dir_ / "server.log").string());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (address_.empty()) throw std::runtime_error("skill-server did not report its address within 20 s");
  }
  ~OwnServer() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      waitpid(pid_, &status, 0);
    }
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  OwnServer(const OwnServer&) = delete;
  OwnServer& operator=(const OwnServer&) = delete;

  const std::string& address() const { return address_; }
  std::filesystem::path token_file() const { return dir_ / "data" / "operator.token"; }
  /// User + system CPU seconds the server has used so far (/proc/PID/stat; the shell exec'd into it).
  double CpuSeconds() const { return ProcessCpuSecondsOf(pid_);
  }

 private:
  std::filesystem::path dir_;
  pid_t pid_ = -1;
  std::string address_;
};

// ---- calls -------------------------------------------------------------------------------------------------------

std::shared_ptr<grpc::Channel> NewChannel(const std::string& address, int client) {
  grpc::ChannelArguments args;
  // Channels with equal arguments share one subchannel (one TCP connection) through gRPC's global pool; a
  // distinct argument per client gives each its own, as separate cells would have.
  args.SetInt("skill.bench.client", client);
  args.SetMaxReceiveMessageSize(kMaxMessageBytes);
  args.SetMaxSendMessageSize(kMaxMessageBytes);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

void Authorize(grpc::ClientContext* ctx, const std::string& token, int deadline_s) {
  ctx->AddMetadata("authorization", "Bearer " + token);
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
}

void Check(const grpc::Status& status, const std::string& what) {
  if (!status.ok()) {
    throw std::runtime_error(what + ": status " + std::to_string(status.error_code()) + ": " + status.error_message());
  }
}

// Sets up the skill and the task the plan needs; returns the plan request (explicit goals, 4 operations).
v1::PlanTaskRequest SetUp(v1::SkillService::Stub& stub, const std::string& token, double dt) {
  bool have_skill = false, have_task = false;
  {
    grpc::ClientContext ctx;
    Authorize(&ctx, token, 10);
    v1::GetSkillRequest req;
    req.set_skill(kSkill);
    v1::Skill resp;
    have_skill = stub.GetSkill(&ctx, req, &resp).ok();
  }
  {
    grpc::ClientContext ctx;
    Authorize(&ctx, token, 10);
    v1::GetTaskRequest req;
    req.set_task(kTask);
    v1::Task resp;
    have_task = stub.GetTask(&ctx, req, &resp).ok();
  }
  if (!have_skill) {
    for (const sim::SimulatedDemo& demo : sim::SimulateDemonstrations(10, 5)) {
      const learning::Trajectory& tr = demo.trajectory;
      grpc::ClientContext ctx;
      Authorize(&ctx, token, 30);
      v1::DemonstrationInfo info;
      auto writer = stub.UploadDemonstration(&ctx, &info);
      v1::UploadDemonstrationRequest header;
      header.mutable_header()->set_skill(kSkill);
      header.mutable_header()->set_frame(v1::FRAME_BASE);
      header.mutable_header()->set_units("m");
      header.mutable_header()->set_rate_hz(15.0);
      header.mutable_header()->set_source("bench_server_load");
      writer->Write(header);
      v1::UploadDemonstrationRequest samples;
      for (Eigen::Index i = 0; i < tr.size(); ++i) {
        samples.mutable_samples()->add_t(tr.t(i));
        samples.mutable_samples()->add_x(tr.x(i, 0));
        samples.mutable_samples()->add_y(tr.x(i, 1));
        samples.mutable_samples()->add_z(tr.x(i, 2));
      }
      writer->Write(samples);
      writer->WritesDone();
      Check(writer->Finish(), "UploadDemonstration");
    }
    grpc::ClientContext ctx;
    Authorize(&ctx, token, 120);
    v1::LearnSkillRequest req;
    req.set_skill(kSkill);
    auto reader = stub.LearnSkill(&ctx, req);
    v1::LearnSkillEvent event;
    while (reader->Read(&event)) {
    }
    Check(reader->Finish(), "LearnSkill");
  }

  // The task, learned here from the simulated top camera's keyframes (the same as LearnTask would store). The
  // explicit goals are its demonstration's change centres back-projected, with the offsets: a reproduction.
  const learning::CameraCalibration calibration = sim::TopDownKinectCalibration();
  const sim::TopCamera camera(calibration);
  const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
  std::vector<cv::Mat> keyframes;
  for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(demonstration.Keyframe(k));
  const learning::TaskModel model = learning::LearnGoals(keyframes, {}, calibration);
  if (!have_task) {
    grpc::ClientContext ctx;
    Authorize(&ctx, token, 30);
    v1::ImportTaskRequest req;
    req.set_json(codec::ToJson(codec::EncodeTask(model, kTask)));
    v1::Task resp;
    Check(stub.ImportTask(&ctx, req, &resp), "ImportTask");
  }

  v1::PlanTaskRequest plan;
  plan.set_task(kTask);
  plan.set_skill(kSkill);
  plan.set_dt(dt);
  const learning::GoalLearningParams& p = model.params;
  for (const learning::LearnedOperation& op : model.operations) {
    v1::ExplicitGoal* g = plan.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = codec::ToVector3(
        learning::PixelToTable(calibration, {op.pick_px.x, op.pick_px.y}, p.pick_surface_m) + p.pick_offset);
    *g->mutable_place() = codec::ToVector3(
        learning::PixelToTable(calibration, {op.place_px.x, op.place_px.y}, p.place_surface_m) + p.peg_offset);
    g->set_gripper_rotation_rad(op.transport_rotation_rad);
  }
  return plan;
}

// One closed-loop client's tally.
struct Tally {
  std::vector<double> latencies_ms;  // calls started after the warm-up, succeeded or not
  long errors = 0;
  std::string first_error;
  long points = 0;                   // plan points received (a sanity figure)
};

enum class Kind { kPlan, kHealth };

// The plan request with every pick and place moved within +-spread m in x and y (z kept: the surfaces' heights).
class GoalJitter {
 public:
  /// Draws from the seed sequence {seed, client} in the first round, {seed, client, round} in the others.
  GoalJitter(const v1::PlanTaskRequest& base, double spread, std::uint64_t seed, int client, int round)
      : request_(base), base_(base), draw_(-spread, spread) {
    if (round == 0) {
      std::seed_seq sequence{seed, static_cast<std::uint64_t>(client)};
      rng_.seed(sequence);
    } else {
      std::seed_seq sequence{seed, static_cast<std::uint64_t>(client), static_cast<std::uint64_t>(round)};
      rng_.seed(sequence);
    }
  }

  const v1::PlanTaskRequest& Next() {
    auto* ops = request_.mutable_explicit_goals()->mutable_operations();
    for (int i = 0; i < ops->size(); ++i) {
      const v1::ExplicitGoal& from = base_.explicit_goals().operations(i);
      v1::ExplicitGoal* to = ops->Mutable(i);
      to->mutable_pick()->set_x(from.pick().x() + draw_(rng_));
      to->mutable_pick()->set_y(from.pick().y() + draw_(rng_));
      to->mutable_place()->set_x(from.place().x() + draw_(rng_));
      to->mutable_place()->set_y(from.place().y() + draw_(rng_));
    }
    return request_;
  }

 private:
  v1::PlanTaskRequest request_;
  const v1::PlanTaskRequest& base_;
  std::mt19937_64 rng_;
  std::uniform_real_distribution<double> draw_;
};

// A client thread's read buffer for plans: an arena whose first block is the thread's own, reset before each
// call, so a plan's header and columns are parsed without allocating. (A message kept from call to call would
// not do: parsing starts with Clear(), which deletes the sub-messages and with them the columns' capacity.)
class PlanBuffer {
 public:
  PlanBuffer() : block_(1 << 20), arena_(Options(block_)) {}
  v1::PlanChunk* Fresh() {
    arena_.Reset();
    return google::protobuf::Arena::CreateMessage<v1::PlanChunk>(&arena_);
  }

 private:
  static google::protobuf::ArenaOptions Options(std::vector<char>& block) {
    google::protobuf::ArenaOptions options;
    options.initial_block = block.data();
    options.initial_block_size = block.size();
    return options;
  }
  std::vector<char> block_;
  google::protobuf::Arena arena_;
};

// Returns an empty string on success, else why not.
std::string PlanOnce(v1::SkillService::Stub& stub, const std::string& token, const v1::PlanTaskRequest& request,
                     PlanBuffer& buffer, long* points) {
  v1::PlanChunk& chunk = *buffer.Fresh();
  grpc::ClientContext ctx;
  Authorize(&ctx, token, 10);
  auto reader = stub.PlanTask(&ctx, request);
  // The points arrive as columns (TrajectoryChunk); the client checks their lengths and the header's count and
  // segments, and reads the last point, but does not turn them into one message per point.
  std::uint32_t announced = 0, segmented = 0;
  long received = 0;
  bool columns_agree = true, velocities_finite = true;
  double last_x = 0.0;
  while (reader->Read(&chunk)) {
    if (chunk.has_header()) {  // the first message: the header, and normally every point with it
      announced = chunk.header().points();
      const auto& segments = chunk.header().segments();
      if (!segments.empty()) segmented = segments.Get(segments.size() - 1).last() + 1;
    }
    if (!chunk.has_points()) continue;
    const v1::TrajectoryChunk& c = chunk.points();
    const int n = c.t_size();
    columns_agree = columns_agree && c.x_size() == n && c.y_size() == n && c.z_size() == n && c.r_size() == n;
    if (n > 0) last_x = c.x(n - 1);
    // The velocities, which a reader derives (the wire carries none), as codec::AppendPoints does: their cost is
    // the client's. (Within this message; a plan here is one message.)
    thread_local std::vector<double> velocities;
    velocities.resize(3 * static_cast<std::size_t>(n));
    const double* const positions[3] = {c.x().data(), c.y().data(), c.z().data()};
    double* const v[3] = {velocities.data(), velocities.data() + n, velocities.data() + 2 * n};
    codec::CentralDifferences(c.t().data(), positions, n, v);
    if (n > 0) velocities_finite = velocities_finite && std::isfinite(v[0][n - 1] + v[1][n / 2] + v[2][0]);
    received += n;
    // Every announced point is in: the status follows (Finish may be called once no more messages are
    // expected, known implicitly here), so no Read that would only report the stream's end.
    if (announced > 0 && received >= static_cast<long>(announced)) break;
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok()) return "PlanTask status " + std::to_string(status.error_code()) + ": " + status.error_message();
  if (received != static_cast<long>(announced) || received == 0 || segmented != announced || !columns_agree ||
      !std::isfinite(last_x) || !velocities_finite) {
    return "PlanTask: " + std::to_string(received) + " points, the header announced " + std::to_string(announced) +
           ", its segments " + std::to_string(segmented) + (columns_agree ? "" : "; columns of unequal lengths") +
           (velocities_finite ? "" : "; velocities not finite");
  }
  *points += received;
  return {};
}

std::string HealthOnce(grpc::health::v1::Health::Stub& stub, const std::string& token) {
  grpc::ClientContext ctx;
  Authorize(&ctx, token, 10);
  grpc::health::v1::HealthCheckRequest req;
  grpc::health::v1::HealthCheckResponse resp;
  const grpc::Status status = stub.Check(&ctx, req, &resp);
  if (!status.ok()) return "Check status " + std::to_string(status.error_code()) + ": " + status.error_message();
  if (resp.status() != grpc::health::v1::HealthCheckResponse::SERVING) return "Check: not SERVING";
  return {};
}

struct Figures {
  long calls = 0;
  double rate = 0.0, p50 = 0.0, p99 = 0.0, max = 0.0;
  long errors = 0;
  double points_per_call = 0.0;
  double client_cpu_us = 0.0;  // this process's CPU per call (warm-up included in both the time and the calls)
  double server_cpu_us = -1.0; // the started server's CPU per call; < 0 when not known
  double database_cpu_us = -1.0; // the PostgreSQL cluster's CPU per call (--dsn-file); < 0 when not measured
  long calls_with_warmup = 0;
};

double ProcessCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double Percentile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const std::size_t i = std::min(sorted.size() - 1, static_cast<std::size_t>(q * static_cast<double>(sorted.size())));
  return sorted[i];
}

// What the rounds of one kind of call measured, pooled.
struct Pooled {
  std::vector<double> latencies_ms;
  long errors = 0, points = 0, calls_with_warmup = 0;
  double elapsed_s = 0.0;         // measured time, summed over the rounds
  double client_cpu_s = 0.0, server_cpu_s = 0.0, database_cpu_s = -1.0;
};

// One round of `kind`: the clients call for warmup_s, then for `seconds` measured; adds to `out`.
void Run(Kind kind, const std::vector<std::shared_ptr<grpc::Channel>>& channels, const std::string& token,
         const v1::PlanTaskRequest& plan, double spread, std::uint64_t seed, int round, double seconds,
         double warmup_s, Pooled* out) {
  const int n = static_cast<int>(channels.size());
  std::vector<Tally> tallies(static_cast<std::size_t>(n));
  const Clock::time_point begin = Clock::now() + std::chrono::milliseconds(50);  // every thread started
  const Clock::time_point measured = begin + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(warmup_s));
  const Clock::time_point end = measured + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::atomic<long> all_calls{0};
  std::vector<std::thread> threads;
  for (int c = 0; c < n; ++c) {
    threads.emplace_back([&, c] {
      Tally& tally = tallies[static_cast<std::size_t>(c)];
      auto skill_stub = v1::SkillService::NewStub(channels[static_cast<std::size_t>(c)]);
      auto health_stub = grpc::health::v1::Health::NewStub(channels[static_cast<std::size_t>(c)]);
      tally.latencies_ms.reserve(1 << 16);
      GoalJitter goals(plan, spread, seed, c, round);
      PlanBuffer buffer;
      std::this_thread::sleep_until(begin);
      long ignored_points = 0;
      for (;;) {
        const Clock::time_point start = Clock::now();
        if (start >= end) break;
        const bool counted = start >= measured;
        const std::string error = kind == Kind::kPlan
                                      ? PlanOnce(*skill_stub, token, goals.Next(), buffer,
                                                 counted ? &tally.points : &ignored_points)
                                      : HealthOnce(*health_stub, token);
        const Clock::time_point stop = Clock::now();
        all_calls.fetch_add(1, std::memory_order_relaxed);
        if (!counted) continue;
        tally.latencies_ms.push_back(std::chrono::duration<double, std::milli>(stop - start).count());
        if (!error.empty()) {
          if (tally.errors++ == 0) tally.first_error = error;
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  // Calls that started in the window but ended after it count: the window is [measured, end) of starts, and
  // the rate divides by the time until the last of them ended.
  out->elapsed_s += std::chrono::duration<double>(Clock::now() - measured).count();
  for (const Tally& t : tallies) {
    out->latencies_ms.insert(out->latencies_ms.end(), t.latencies_ms.begin(), t.latencies_ms.end());
    out->errors += t.errors;
    out->points += t.points;
    if (t.errors > 0) std::fprintf(stderr, "  error (first of %ld on a client): %s\n", t.errors, t.first_error.c_str());
  }
  out->calls_with_warmup += all_calls.load();
}

// The figures of the pooled rounds: the rate over their summed measured time, percentiles over every call.
Figures Summarise(Pooled& p) {
  Figures f;
  std::sort(p.latencies_ms.begin(), p.latencies_ms.end());
  f.errors = p.errors;
  f.calls = static_cast<long>(p.latencies_ms.size());
  f.rate = p.elapsed_s > 0.0 ? static_cast<double>(f.calls) / p.elapsed_s : 0.0;
  f.p50 = Percentile(p.latencies_ms, 0.50);
  f.p99 = Percentile(p.latencies_ms, 0.99);
  f.max = p.latencies_ms.empty() ? 0.0 : p.latencies_ms.back();
  f.points_per_call =
      f.calls > f.errors ? static_cast<double>(p.points) / static_cast<double>(f.calls - f.errors) : 0.0;
  f.calls_with_warmup = p.calls_with_warmup;
  const double calls = static_cast<double>(std::max<long>(1, p.calls_with_warmup));
  f.client_cpu_us = 1e6 * p.client_cpu_s / calls;
  f.server_cpu_us = p.server_cpu_s < 0.0 ? -1.0 : 1e6 * p.server_cpu_s / calls;
  f.database_cpu_us = p.database_cpu_s < 0.0 ? -1.0 : 1e6 * p.database_cpu_s / calls;
  return f;
}

std::string CpuModel() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  }
  return "unknown CPU";
}

void Print(const char* name, const Figures& f) {
  std::printf("%-7s %9ld calls %10.1f calls/s   p50 %8.3f ms   p99 %8.3f ms   max %8.3f ms   errors %ld", name, f.calls,
              f.rate, f.p50, f.p99, f.max, f.errors);
  if (f.points_per_call > 0.0) std::printf("   %.0f points/plan", f.points_per_call);
  std::printf("\n        CPU per call: client %.0f us", f.client_cpu_us);
  if (f.server_cpu_us >= 0.0) std::printf(", server %.0f us", f.server_cpu_us);
  if (f.database_cpu_us >= 0.0) {
    std::printf(", PostgreSQL %.0f us; server + PostgreSQL %.0f us", f.database_cpu_us,
                f.server_cpu_us + f.database_cpu_us);
  }
  std::printf("\n");
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_server_load: whole-task planning against the empty RPC, N concurrent clients"};
  std::string server_address, token_file, rpc = "both";
  std::string server_binary = SKILL_SERVER_BINARY, server_log_level = "info";
  int clients = 16;
  std::uint64_t seed = 1;
  double spread = 0.02;
  double seconds = 10.0, warmup_s = 1.0, dt = kDefaultDt;
  int rounds = 1;
  std::string storage_engine = "sqlite", dsn_file;
  app.add_option("--server", server_address, "HOST:PORT of a running skill-server (default: start one)");
  app.add_option("--token-file", token_file, "a file holding an operator token (default: the started server's)");
  app.add_option("--server-binary", server_binary, "skill-server to start when --server is absent")
      ->capture_default_str();
  app.add_option("--server-log-level", server_log_level, "log level of the started server (info: a line per call)")
      ->capture_default_str()
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error"}));
  app.add_option("--clients", clients, "concurrent clients, each on its own channel")->capture_default_str()->check(CLI::Range(1, 1024));
  app.add_option("--seconds", seconds, "measured seconds per RPC kind")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--warmup", warmup_s, "seconds of calls before the measurement starts")->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--rpc", rpc, "plan, health, or both (one after the other)")
      ->capture_default_str()
      ->check(CLI::IsMember({"plan", "health", "both"}));
  app.add_option("--seed", seed, "seed of the goals' draws (client c draws from the seed sequence {seed, c})")
      ->capture_default_str();
  app.add_option("--rounds", rounds, "alternate the kinds this many times, T / rounds s each (pooled figures)")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  app.add_option("--dt", dt, "the plans' time step, s (the acceptance figure: 0.02; larger: fewer points per plan)")
      ->capture_default_str()
      ->check(CLI::Range(0.001, 1.0));
  app.add_option("--goal-spread", spread, "each pick and place moves within +-this in x and y, m, per call")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.05));
  app.add_option("--storage-engine", storage_engine,
                 "the started server's library: sqlite (a temporary directory) or postgres (--dsn-file)")
      ->capture_default_str()
      ->check(CLI::IsMember({"sqlite", "postgres"}));
  app.add_option("--dsn-file", dsn_file,
                 "postgres: a file whose first line is the connection string (tests/tools/postgres_cluster.sh start "
                 "FILE); when FILE.dir names the cluster's directory, the cluster's CPU is measured too");
  CLI11_PARSE(app, argc, argv);
  std::string dsn;
  std::unique_ptr<DatabaseCpu> database_cpu;
  if (storage_engine == "postgres") {
    if (dsn_file.empty() || !server_address.empty()) {
      std::fprintf(stderr, "bench_server_load: --storage-engine postgres needs --dsn-file and no --server\n");
      return 2;
    }
    std::ifstream f(dsn_file);
    std::getline(f, dsn);
    if (dsn.empty()) {
      std::fprintf(stderr, "bench_server_load: --dsn-file %s: no connection string\n", dsn_file.c_str());
      return 2;
    }
    // A new schema of its own for each run: a library the started server makes (and its first operator token).
    const std::string schema = "bench_load_" + std::to_string(::getpid());
    PGconn* conn = PQconnectdb(dsn.c_str());
    PGresult* made = PQexec(conn, ("CREATE SCHEMA " + schema).c_str());
    const bool ok = PQresultStatus(made) == PGRES_COMMAND_OK;
    const std::string why = PQerrorMessage(conn);
    PQclear(made);
    PQfinish(conn);
    if (!ok) {
      std::fprintf(stderr, "bench_server_load: CREATE SCHEMA %s: %s\n", schema.c_str(), why.c_str());
      return 2;
    }
    dsn += " options='-c search_path=" + schema + "'";
    std::ifstream dir_file(dsn_file + ".dir");
    std::string cluster_dir;
    if (std::getline(dir_file, cluster_dir) && !cluster_dir.empty()) {
      database_cpu = std::make_unique<DatabaseCpu>(std::filesystem::path(cluster_dir) / "data");
    }
  }
  // As skill-server does: Debian's Abseil keeps a global lock-order graph for every gRPC mutex operation (its
  // debug checks), a cost of both kinds of call that a deployed client would not pay.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);

  try {
    std::unique_ptr<OwnServer> own;
    if (server_address.empty()) {
      own = std::make_unique<OwnServer>(server_binary, server_log_level, dsn);
      server_address = own->address();
      if (token_file.empty()) token_file = own->token_file().string();
    }
    if (token_file.empty()) throw std::runtime_error("--token-file: needed with --server (an operator token)");
    std::string token;
    {
      std::ifstream f(token_file);
      if (!(f >> token)) throw std::runtime_error(token_file + ": cannot read a token");
    }

    const auto setup_channel = NewChannel(server_address, -1);
    if (!setup_channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(10))) {
      throw std::runtime_error("cannot connect to " + server_address);
    }
    auto setup_stub = v1::SkillService::NewStub(setup_channel);
    const auto setup_start = Clock::now();
    const v1::PlanTaskRequest plan = SetUp(*setup_stub, token, dt);

    std::vector<std::shared_ptr<grpc::Channel>> channels;
    for (int c = 0; c < clients; ++c) {
      channels.push_back(NewChannel(server_address, c));
      if (!channels.back()->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(10))) {
        throw std::runtime_error("client " + std::to_string(c) + " cannot connect to " + server_address);
      }
    }
    std::printf("storage: %s%s\n", storage_engine.c_str(),
                database_cpu ? " (the PostgreSQL cluster's CPU measured: its postmaster and every child)" : "");
    std::printf("bench_server_load: %s, %u hardware threads; server %s%s; %d clients (one channel each), %.1f s "
                "per kind in %d round(s) after %.1f s warm-up; set-up %.1f s\n",
                CpuModel().c_str(), std::thread::hardware_concurrency(), server_address.c_str(),
                own ? (" (started here, log level " + server_log_level + ")").c_str() : "", clients, seconds, rounds,
                warmup_s, std::chrono::duration<double>(Clock::now() - setup_start).count());
    std::printf("plan: PlanTask with explicit goals, %d operations, dt = %.3f s, every pick and place moved within "
                "+-%.3f m in x and y per call (seed %llu)\n",
                plan.explicit_goals().operations_size(), plan.dt(), spread, static_cast<unsigned long long>(seed));

    // CPU per call over the whole run of a kind, warm-up included: this process's, and the server's when it is
    // our child (both share this machine's cores, so both limit the rate).
    // With --rounds R the kinds alternate R times (health, plan, health, plan, ...), each round T / R s after
    // its own warm-up (the first round's is --warmup, the others' a tenth of a round), so that both kinds see
    // the same other load on a shared machine; the figures pool the rounds.
    const auto measure = [&](Kind kind, int round, Pooled* pooled) {
      const double client0 = ProcessCpuSeconds(), server0 = own ? own->CpuSeconds() : 0.0;
      const double database0 = database_cpu ? database_cpu->Seconds() : 0.0;
      const double slice = seconds / rounds;
      Run(kind, channels, token, plan, spread, seed, round, slice, round == 0 ? warmup_s : 0.1 * slice, pooled);
      pooled->client_cpu_s += ProcessCpuSeconds() - client0;
      pooled->server_cpu_s = own ? pooled->server_cpu_s + (own->CpuSeconds() - server0) : -1.0;
      if (database_cpu) {
        pooled->database_cpu_s = std::max(0.0, pooled->database_cpu_s) + (database_cpu->Seconds() - database0);
      }
    };
    Pooled health_rounds, plan_rounds;
    for (int round = 0; round < rounds; ++round) {
      if (rpc == "health" || rpc == "both") measure(Kind::kHealth, round, &health_rounds);
      if (rpc == "plan" || rpc == "both") measure(Kind::kPlan, round, &plan_rounds);
    }
    Figures health, planned;
    long errors = 0;
    if (rpc == "health" || rpc == "both") {
      health = Summarise(health_rounds);
      Print("health", health);
      errors += health.errors + (health.calls == 0);
    }
    if (rpc == "plan" || rpc == "both") {
      planned = Summarise(plan_rounds);
      Print("plan", planned);
      errors += planned.errors + (planned.calls == 0);
    }
    if (rpc == "both" && health.rate > 0.0) {
      const double ratio = planned.rate / health.rate;
      std::printf("ratio plan/health %.3f (the bar: >= 0.5): %s\n", ratio, ratio >= 0.5 ? "met" : "NOT met");
    }
    return errors == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_server_load: error: %s\n", e.what());
    return 2;
  }
}
