// skill-failover (issue 20, acceptance 3): R skill-server replicas on one PostgreSQL library, N clients spread over
// them (client::CreateChannel with the replicas' list: round-robin, and the idempotent calls retried on UNAVAILABLE
// by gRPC's retry policy), while one replica after the other is SIGKILLed and restarted on its port every few
// seconds. Each client plans (explicit goals) and uploads (content unique per upload). Judged:
//   - every plan answered equals the reference plan of its goals (computed before the kills) to 1e-9 m;
//   - a call that still fails after the channel's retries must fail with UNAVAILABLE, and is retried by the client
//     until it succeeds (the failed-call rate is reported);
//   - every acknowledged upload is in the library at the end, with the samples that were sent (0 lost).
// The library is a new schema in a running PostgreSQL cluster named by --dsn-file (ctest's `postgres` fixture, or
// tests/tools/postgres_cluster.sh start FILE by hand):
//   bash tests/tools/postgres_cluster.sh start /tmp/pg.dsn
//   build/release/bench/skill-failover --dsn-file /tmp/pg.dsn --clients 16 --seconds 60 --every 4
//   bash tests/tools/postgres_cluster.sh stop /tmp/pg.dsn
// Exit status 0 when no plan was wrong, nothing acknowledged was lost, no call failed otherwise than UNAVAILABLE,
// and every call succeeded in the end.
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <netinet/in.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <grpcpp/grpcpp.h>

#include "client/skill_client.h"
#include "codec/task_codec.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "sim/cell.h"
#include "sim/demonstrator.h"
#include "sim/top_camera.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace {

using namespace skill;
using Clock = std::chrono::steady_clock;
using grpc::StatusCode;

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t n = sizeof a;
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n) != 0) {
    throw std::runtime_error("no free port");
  }
  ::close(fd);
  return ntohs(a.sin_port);
}

// One replica: skill-server on a fixed port (the clients' address list stays valid across restarts).
class Replica {
 public:
  Replica(std::filesystem::path dir, int port, std::string dsn)
      : dir_(std::move(dir)), port_(port), dsn_variable_("SKILL_STORAGE_DSN=" + dsn) {}
  ~Replica() { Kill(); }

  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

  /// Starts the process and waits until it answers a health check (30 s at most).
  void Start() {
    Spawn();
    const auto deadline = Clock::now() + std::chrono::seconds(30);
    while (Clock::now() < deadline) {
      if (Serving()) return;
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        throw std::runtime_error("replica " + address() + " exited at start; see " + (dir_ / "server.log").string());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    throw std::runtime_error("replica " + address() + " did not answer within 30 s");
  }

  /// True if it answers a health check within 300 ms.
  bool Serving() const {
    if (pid_ <= 0) return false;
    auto health = grpc::health::v1::Health::NewStub(grpc::CreateChannel(address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(300));
    grpc::health::v1::HealthCheckResponse resp;
    return health->Check(&ctx, grpc::health::v1::HealthCheckRequest(), &resp).ok();
  }

  /// Starts the process without waiting for it to serve.
  void Spawn() {
    std::filesystem::create_directories(dir_);
    const std::string binary = std::string(SKILL_BINARY_DIR) + "/server/skill-server";
    const std::string cmd = "exec " + binary + " --data-dir " + dir_.string() + " --listen " + address() +
                            " --storage-engine postgres >>" + (dir_ / "server.stdout").string() + " 2>>" +
                            (dir_ / "server.log").string();
    pid_ = fork();
    if (pid_ == 0) {
      ::putenv(dsn_variable_.data());
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
  }

  void Kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }

  std::string OperatorToken() const {
    std::ifstream in(dir_ / "operator.token");
    std::string token;
    in >> token;
    return token;
  }

 private:
  std::filesystem::path dir_;
  int port_;
  std::string dsn_variable_;
  pid_t pid_ = -1;
};

v1::Vector3 Vec(double x, double y, double z) {
  v1::Vector3 v;
  v.set_x(x);
  v.set_y(y);
  v.set_z(z);
  return v;
}

// The k-th of the fixed goal sets the clients plan.
v1::PlanTaskRequest PlanRequest(int k) {
  v1::PlanTaskRequest req;
  req.set_task("failover-task");
  req.set_skill("failover");
  req.set_dt(0.02);
  for (int i = 0; i < 4; ++i) {
    auto* g = req.mutable_explicit_goals()->add_operations();
    *g->mutable_pick() = Vec(0.29 + 0.005 * k, -0.14 + 0.05 * i, 0.03);
    *g->mutable_place() = Vec(0.27 + 0.004 * k, 0.15 - 0.05 * i, 0.05);
  }
  return req;
}

// The largest distance between the positions of two plans; infinity if they differ in their number of points.
double Distance(const v1::Plan& a, const v1::Plan& b) {
  const v1::TrajectoryChunk& p = a.columns();
  const v1::TrajectoryChunk& q = b.columns();
  if (p.t_size() != q.t_size() || p.t_size() == 0) return INFINITY;
  double worst = 0.0;
  for (int i = 0; i < p.t_size(); ++i) {
    worst = std::max(worst, std::hypot(p.x(i) - q.x(i), p.y(i) - q.y(i), p.z(i) - q.z(i)));
  }
  return worst;
}

v1::Samples UploadSamples(int client, int n) {
  v1::Samples s;
  for (int i = 0; i < 60; ++i) {
    s.add_t(i / 15.0);
    s.add_x(0.2 + 0.001 * i);
    s.add_y(0.05 + 1e-4 * client + 1e-8 * n);
    s.add_z(0.1 + 1e-3 * i);
  }
  return s;
}

struct Totals {
  long calls = 0, plans = 0, uploads = 0, attempts = 0, unavailable = 0, retried_calls = 0, gave_up = 0;
  long wrong_plans = 0, unexpected = 0, duplicates = 0;
  double worst_plan_distance = 0.0;
  std::vector<double> latencies_s;
  std::vector<std::string> unexpected_messages;
};

class Failover {
 public:
  Failover(std::vector<std::unique_ptr<Replica>>& replicas, int clients, std::uint64_t seed, bool plain_channel)
      : replicas_(replicas), clients_(clients), seed_(seed), plain_channel_(plain_channel) {
    for (const auto& r : replicas_) addresses_ += (addresses_.empty() ? "" : ",") + r->address();
  }

  void SetUp() {
    op_ = replicas_[0]->OperatorToken();
    if (op_.empty()) throw std::runtime_error("the first replica wrote no operator token");
    // Each step through another replica: they share one library.
    const auto stub = [&](int i) {
      return v1::SkillService::NewStub(
          grpc::CreateChannel(replicas_[i % replicas_.size()]->address(), grpc::InsecureChannelCredentials()));
    };
    cell_ = testing::CreateToken(*stub(0), op_, v1::ROLE_CELL);
    int step = 0;
    for (const auto& d : sim::SimulateDemonstrations(4, static_cast<int>(seed_))) {
      if (!testing::Upload(*stub(step++), op_, testing::UploadMessages("failover", testing::ToSamples(d.trajectory)))
               .ok()) {
        throw std::runtime_error("cannot upload the demonstrations");
      }
    }
    if (!testing::LearnSkill(*stub(step++), op_, "failover").ok()) throw std::runtime_error("cannot learn the skill");
    const learning::CameraCalibration calibration = testing::TestCalibration();
    v1::PutCalibrationRequest put;
    *put.mutable_calibration() = codec::EncodeCalibration(calibration, "default");
    v1::Calibration stored;
    auto ctx = testing::Authorized(op_);
    if (!stub(step++)->PutCalibration(ctx.get(), put, &stored).ok()) throw std::runtime_error("cannot put calibration");
    sim::TopCamera camera(calibration);
    const sim::Demonstration demonstration(camera, sim::DemonstrationScene(1));
    std::vector<std::string> keyframes;
    for (int k = 0; k < demonstration.keyframe_count(); ++k) keyframes.push_back(testing::Png(demonstration.Keyframe(k)));
    std::vector<v1::LearnTaskRequest> messages{testing::TaskHeader(
        "failover-task", v1::LearnTaskHeader::SOURCE_KEYFRAMES, static_cast<std::uint32_t>(keyframes.size()))};
    testing::AppendFiles(keyframes, &messages);
    if (!testing::LearnTask(*stub(step++), op_, messages).ok()) throw std::runtime_error("cannot learn the task");
    // The reference plans, one per goal set, each from another replica; they must agree with each other too.
    for (int k = 0; k < kGoalSets; ++k) {
      auto c = testing::Authorized(cell_, 60);
      auto s = stub(step++);
      auto reader = s->PlanTask(c.get(), PlanRequest(k));
      reference_.push_back(client::ReadPlan(reader.get()));
    }
  }

  // The load with the kills; returns when `seconds` are over.
  void Run(double seconds, double every_s, double down_s) {
    const auto start = Clock::now();
    std::vector<std::thread> threads;
    for (int c = 0; c < clients_; ++c) threads.emplace_back([this, c] { Client(c); });
    // Every `every_s`: the next replica in turn that is serving is SIGKILLed and started again `down_s` later,
    // without waiting for it to serve (a start can take longer than the period on a loaded machine). A tick is
    // skipped while fewer than two replicas serve, so that one always does.
    int kills = 0, skipped = 0;
    std::size_t turn = 0;
    while (Seconds(Clock::now() - start) + every_s <= seconds) {
      std::this_thread::sleep_for(std::chrono::duration<double>(every_s - down_s));
      std::vector<std::size_t> serving;
      for (std::size_t i = 0; i < replicas_.size(); ++i) {
        if (replicas_[(turn + i) % replicas_.size()]->Serving()) serving.push_back((turn + i) % replicas_.size());
      }
      const double at = Seconds(Clock::now() - start);
      if (serving.size() < 2) {
        std::printf("%6.1f s: %zu replica(s) serving, no SIGKILL this time\n", at, serving.size());
        ++skipped;
        std::this_thread::sleep_for(std::chrono::duration<double>(down_s));
        continue;
      }
      Replica& victim = *replicas_[serving.front()];
      turn = serving.front() + 1;
      victim.Kill();
      std::this_thread::sleep_for(std::chrono::duration<double>(down_s));
      victim.Spawn();
      std::printf("%6.1f s: SIGKILL %s (%zu serving), started again %.1f s later\n", at, victim.address().c_str(),
                  serving.size(), down_s);
      std::fflush(stdout);
      ++kills;
    }
    skipped_ = skipped;
    const double rest = seconds - Seconds(Clock::now() - start);
    if (rest > 0) std::this_thread::sleep_for(std::chrono::duration<double>(rest));
    stop_ = true;
    for (std::thread& t : threads) t.join();
    kills_ = kills;
    elapsed_s_ = Seconds(Clock::now() - start);
  }

  int Report() {
    // Nothing acknowledged lost: read each acknowledged upload back (through the client's own channel, which
    // finds a replica that is up) and compare its samples with what was sent.
    client::Connection connection;
    connection.address = addresses_;
    auto stub = v1::SkillService::NewStub(client::CreateChannel(connection));
    long lost = 0;
    for (const auto& [id, sent] : acknowledged_) {
      v1::GetDemonstrationRequest req;
      req.set_id(id);
      v1::Demonstration d;
      auto ctx = testing::Authorized(op_);
      const grpc::Status s = stub->GetDemonstration(ctx.get(), req, &d);
      const bool same = s.ok() && d.samples().t_size() == sent.t_size() &&
                        std::equal(sent.y().begin(), sent.y().end(), d.samples().y().begin()) &&
                        std::equal(sent.x().begin(), sent.x().end(), d.samples().x().begin());
      if (!same) {
        ++lost;
        std::printf("acknowledged upload %llu: %s\n", static_cast<unsigned long long>(id),
                    s.ok() ? "other samples" : client::FormatStatus(s).c_str());
      }
    }
    std::sort(t_.latencies_s.begin(), t_.latencies_s.end());
    const auto pct = [&](double q) {
      return t_.latencies_s.empty() ? 0.0 : t_.latencies_s[static_cast<std::size_t>(q * (t_.latencies_s.size() - 1))];
    };
    std::printf("replicas %zu, clients %d, %.1f s, %d SIGKILLs, %d ticks skipped (%s channel)\n", replicas_.size(),
                clients_, elapsed_s_, kills_, skipped_, plain_channel_ ? "round-robin only, no retry policy" : "round-robin with the retry policy");
    std::printf("calls %ld (plans %ld, uploads %ld), %.0f calls/s; latency p50 %.1f ms, p99 %.1f ms, max %.1f ms\n",
                t_.calls, t_.plans, t_.uploads, t_.calls / std::max(elapsed_s_, 1e-9), 1e3 * pct(0.5), 1e3 * pct(0.99),
                1e3 * pct(1.0));
    std::printf("failed calls (after the channel's retries): %ld of %ld attempts UNAVAILABLE = %.3f%%; calls that "
                "needed a retry by the client %ld (%.3f%% of calls), given up %ld\n",
                t_.unavailable, t_.attempts, 100.0 * t_.unavailable / std::max(1L, t_.attempts), t_.retried_calls,
                100.0 * t_.retried_calls / std::max(1L, t_.calls), t_.gave_up);
    std::printf("plans wrong %ld (largest distance from the reference %.3g m); other failures %ld; acknowledged "
                "uploads %zu (answered as duplicates of a first attempt %ld), lost %ld\n",
                t_.wrong_plans, t_.worst_plan_distance, t_.unexpected, acknowledged_.size(), t_.duplicates, lost);
    for (const auto& m : t_.unexpected_messages) std::printf("  unexpected: %s\n", m.c_str());
    const bool ok = t_.wrong_plans == 0 && t_.unexpected == 0 && t_.gave_up == 0 && lost == 0 && t_.calls > 0;
    std::printf("failover: %s\n", ok ? "PASSED" : "FAILED");
    return ok ? 0 : 1;
  }

 private:
  static constexpr int kGoalSets = 4;

  std::shared_ptr<grpc::Channel> Channel() const {
    if (!plain_channel_) {
      client::Connection connection;
      connection.address = addresses_;
      return client::CreateChannel(connection);
    }
    grpc::ChannelArguments args;
    args.SetServiceConfigJSON(R"({"loadBalancingConfig":[{"round_robin":{}}]})");
    std::string target = "ipv4:";
    for (const auto& r : replicas_) target += (target.size() > 5 ? "," : "") + r->address();
    return grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args);
  }

  void Client(int c) {
    std::mt19937_64 rng(seed_ * 1000003 + static_cast<std::uint64_t>(c));
    std::uniform_real_distribution<double> u(0.0, 1.0);
    auto stub = v1::SkillService::NewStub(Channel());
    Totals mine;
    std::map<std::uint64_t, v1::Samples> acked;
    for (int n = 0; !stop_; ++n) {
      const bool upload = u(rng) < 0.3;
      const int k = static_cast<int>(rng() % kGoalSets);
      const v1::Samples samples = UploadSamples(c, n);
      const auto start = Clock::now();
      int attempts = 0;
      bool done = false;
      while (!done && attempts < 50) {
        ++attempts;
        grpc::Status s;
        v1::DemonstrationInfo info;
        v1::Plan plan;
        if (upload) {
          s = testing::Upload(*stub, op_, testing::UploadMessages("failover-upload", samples), &info, 10);
        } else {
          auto ctx = testing::Authorized(cell_, 10);
          auto reader = stub->PlanTask(ctx.get(), PlanRequest(k));
          try {
            plan = client::ReadPlan(reader.get());
          } catch (const client::RpcError& e) {
            s = e.status();
          }
        }
        if (s.ok()) {
          done = true;
          if (upload) {
            acked[info.id()] = samples;
            mine.duplicates += info.duplicate();
          } else {
            const double d = Distance(plan, reference_[k]);
            mine.worst_plan_distance = std::max(mine.worst_plan_distance, d);
            if (!(d <= 1e-9)) ++mine.wrong_plans;
          }
        } else if (s.error_code() == StatusCode::UNAVAILABLE) {
          ++mine.unavailable;
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        } else {
          ++mine.unexpected;
          if (mine.unexpected_messages.size() < 3) mine.unexpected_messages.push_back(client::FormatStatus(s));
          break;
        }
      }
      mine.attempts += attempts;
      ++mine.calls;
      ++(upload ? mine.uploads : mine.plans);
      mine.retried_calls += attempts > 1;
      mine.gave_up += !done;
      mine.latencies_s.push_back(Seconds(Clock::now() - start));
    }
    std::lock_guard<std::mutex> lock(mutex_);
    t_.calls += mine.calls;
    t_.plans += mine.plans;
    t_.uploads += mine.uploads;
    t_.attempts += mine.attempts;
    t_.unavailable += mine.unavailable;
    t_.retried_calls += mine.retried_calls;
    t_.gave_up += mine.gave_up;
    t_.wrong_plans += mine.wrong_plans;
    t_.unexpected += mine.unexpected;
    t_.duplicates += mine.duplicates;
    t_.worst_plan_distance = std::max(t_.worst_plan_distance, mine.worst_plan_distance);
    t_.latencies_s.insert(t_.latencies_s.end(), mine.latencies_s.begin(), mine.latencies_s.end());
    for (auto& m : mine.unexpected_messages) {
      if (t_.unexpected_messages.size() < 5) t_.unexpected_messages.push_back(m);
    }
    acknowledged_.insert(acked.begin(), acked.end());
  }

  std::vector<std::unique_ptr<Replica>>& replicas_;
  int clients_;
  std::uint64_t seed_;
  bool plain_channel_;
  std::string addresses_;
  std::string op_, cell_;
  std::vector<v1::Plan> reference_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  Totals t_;
  std::map<std::uint64_t, v1::Samples> acknowledged_;
  int kills_ = 0, skipped_ = 0;
  double elapsed_s_ = 0.0;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"skill-failover: replicas on one PostgreSQL library, clients spread over them, a replica SIGKILLed "
               "and restarted every few seconds"};
  std::string dsn_file;
  int replicas = 3, clients = 16;
  double seconds = 60, every = 4, down = 1;
  std::uint64_t seed = 1;
  bool plain = false;
  app.add_option("--dsn-file", dsn_file, "file whose first line is the PostgreSQL cluster's connection string "
                                         "(tests/tools/postgres_cluster.sh start FILE)")
      ->required();
  app.add_option("--replicas", replicas, "skill-server replicas")->capture_default_str()->check(CLI::Range(2, 16));
  app.add_option("--clients", clients, "concurrent clients")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--seconds", seconds, "length of the run")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--every", every, "a SIGKILL every this many seconds, replicas in turn")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--down", down, "seconds a killed replica stays down before its restart")->capture_default_str();
  app.add_option("--seed", seed, "seed of the demonstrations and the clients' draws")->capture_default_str();
  app.add_flag("--plain-channel", plain, "clients without the retry policy (round-robin only), for comparison");
  CLI11_PARSE(app, argc, argv);
  if (down < 0 || down >= every) {
    std::fprintf(stderr, "skill-failover: --down %.3g must be in [0, --every)\n", down);
    return 2;
  }
  ::setenv("SKILL_TEST_POSTGRES_DSN_FILE", dsn_file.c_str(), 1);  // for the harness's LibraryDsnFor
  const std::filesystem::path dir = testing::TempDir("failover");
  int status = 1;
  try {
    const std::string dsn = testing::LibraryDsnFor(dir / "r0");  // a new schema: the replicas' library
    std::vector<std::unique_ptr<Replica>> set;
    for (int i = 0; i < replicas; ++i) {
      set.push_back(std::make_unique<Replica>(dir / ("r" + std::to_string(i)), FreePort(), dsn));
      set.back()->Start();  // one after the other: the first makes the schema and the operator token
    }
    Failover failover(set, clients, seed, plain);
    failover.SetUp();
    failover.Run(seconds, every, down);
    status = failover.Report();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skill-failover: error: %s\n", e.what());
  }
  std::filesystem::remove_all(dir);
  return status;
}
