// PostgreSQL away under load (issue 20, acceptance 4): a private cluster of its own (the shared test cluster serves
// every other test at the same time) is stopped at once, as a crash, for 10 s while clients upload and read, then
// started again. Meanwhile every call fails fast with UNAVAILABLE and a message naming PostgreSQL; afterwards the
// same server process (never restarted) answers again by itself, and every upload acknowledged before, during or
// after the outage is in the library with its content. Runs on the PostgreSQL run of the tests only (it needs
// PostgreSQL's programs, which that run has).
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using Clock = std::chrono::steady_clock;
using testing::Authorized;
using testing::ServerProcess;

double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// tests/tools/postgres_cluster.sh ACTION DSN_FILE; true on success.
bool Cluster(const std::string& action, const std::filesystem::path& dsn_file) {
  const std::string script = std::string(SKILL_TEST_DATA_DIR) + "/../tools/postgres_cluster.sh";
  const std::string cmd = "bash " + script + " " + action + " " + dsn_file.string() + " >/dev/null";
  return std::system(cmd.c_str()) == 0;
}

// One call's outcome at a time since the start of the load.
struct Outcome {
  double at_s;
  double took_s;
  grpc::StatusCode code;
  std::string message;
  bool upload;
};

// Samples of one upload, distinct per (client, n) so that no two are duplicates of each other.
v1::Samples UniqueSamples(int client, int n) {
  v1::Samples s;
  for (int i = 0; i < 60; ++i) {
    s.add_t(i / 15.0);
    s.add_x(0.2 + 0.001 * i);
    s.add_y(0.05 + 1e-4 * client + 1e-7 * n);
    s.add_z(0.1 + 1e-3 * i);
  }
  return s;
}

// Verifies acceptance 4: see the top of the file. Prints the figures: how fast the calls failed during the outage,
// and how long after the database was back the first call succeeded.
TEST(OutageTest, PostgresAwayFor10sFailsFastAndTheSameReplicaRecoversWithNothingAcknowledgedLost) {
  if (!testing::OnPostgres()) GTEST_SKIP() << "needs PostgreSQL's programs (the .postgres run)";
  const std::filesystem::path dir = testing::TempDir("outage");
  const std::filesystem::path dsn_file = dir / "cluster.dsn";
  ASSERT_TRUE(Cluster("start", dsn_file)) << "cannot start a private PostgreSQL cluster";
  struct StopCluster {
    std::filesystem::path file;
    ~StopCluster() { Cluster("stop", file); }
  } stop_cluster{dsn_file};
  std::string dsn;
  std::getline(std::ifstream(dsn_file), dsn);
  // The server's library in the private cluster: the harness reads it from DATA_DIR/postgres.dsn.
  std::filesystem::create_directories(dir / "data");
  std::ofstream(dir / "data" / "postgres.dsn") << dsn << "\n";
  ServerProcess server(dir / "data");
  const pid_t pid = server.pid();
  const std::string token = server.operator_token();
  {
    auto stub = server.Stub();
    for (const auto& d : sim::SimulateDemonstrations(4, 5)) {
      ASSERT_TRUE(testing::Upload(*stub, token, testing::UploadMessages("peg", testing::ToSamples(d.trajectory))).ok());
    }
    ASSERT_TRUE(testing::LearnSkill(*stub, token, "peg").ok());
  }

  // The load: two uploaders and two readers (GenerateTrajectory reads which version serves the skill), each call
  // with a 10 s deadline, until told to stop.
  std::atomic<bool> stop{false};
  std::mutex mutex;
  std::vector<Outcome> outcomes;
  std::map<std::uint64_t, std::string> acknowledged;  // id -> content SHA-256
  const Clock::time_point start = Clock::now();
  std::vector<std::thread> clients;
  for (int c = 0; c < 4; ++c) {
    clients.emplace_back([&, c] {
      auto stub = v1::SkillService::NewStub(grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
      for (int n = 0; !stop; ++n) {
        const double at = Since(start);
        const Clock::time_point t0 = Clock::now();
        grpc::Status s;
        const bool upload = c < 2;
        v1::DemonstrationInfo info;
        if (upload) {
          s = testing::Upload(*stub, token, testing::UploadMessages("outage", UniqueSamples(c, n)), &info, 10);
        } else {
          v1::GenerateTrajectoryRequest req;
          req.set_skill("peg");
          req.set_phase(v1::PHASE_APPROACH_PICK);
          req.mutable_start()->set_x(0.20);
          req.mutable_start()->set_z(0.15);
          req.mutable_goal()->set_x(0.30);
          req.mutable_goal()->set_z(0.02);
          req.set_dt(0.01);
          auto ctx = Authorized(token, 10);
          auto reader = stub->GenerateTrajectory(ctx.get(), req);
          s = testing::ReadAll<v1::TrajectoryChunk>(reader);
        }
        const double took = Since(t0);
        {
          std::lock_guard<std::mutex> lock(mutex);
          outcomes.push_back({at, took, s.error_code(), s.error_message(), upload});
          if (upload && s.ok()) acknowledged[info.id()] = info.content_sha256();
        }
        if (!s.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(50));  // no busy loop while it is away
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const double away_at = Since(start);
  ASSERT_TRUE(Cluster("pause", dsn_file));
  const double paused_at = Since(start);
  std::this_thread::sleep_for(std::chrono::seconds(10));
  const double resume_at = Since(start);
  ASSERT_TRUE(Cluster("resume", dsn_file));
  const double back_at = Since(start);
  std::this_thread::sleep_for(std::chrono::seconds(4));
  stop = true;
  for (std::thread& t : clients) t.join();
  const double end_at = Since(start);

  // During the outage (from the database being fully down until its start began): every call failed with
  // UNAVAILABLE, naming PostgreSQL, within a short time.
  int during = 0, failed_during = 0;
  double slowest_failure = 0.0, sum_failure = 0.0;
  for (const Outcome& o : outcomes) {
    if (o.at_s < paused_at || o.at_s + o.took_s > resume_at) continue;
    ++during;
    if (o.code == grpc::StatusCode::OK) continue;
    ++failed_during;
    EXPECT_EQ(o.code, grpc::StatusCode::UNAVAILABLE) << o.message;
    EXPECT_NE(o.message.find("PostgreSQL"), std::string::npos) << o.message;
    slowest_failure = std::max(slowest_failure, o.took_s);
    sum_failure += o.took_s;
  }
  EXPECT_GT(during, 10) << "too few calls during the outage to judge";
  EXPECT_EQ(failed_during, during) << "calls succeeded while the database was away";
  EXPECT_LT(slowest_failure, 3.5) << "a call took long to fail while the database was away";
  // Recovery by itself: the first success after the restart, and no failure among the calls that began 2 s later.
  double first_success = -1.0;
  int late_failures = 0, late_calls = 0;
  for (const Outcome& o : outcomes) {
    if (o.at_s < back_at) continue;
    if (o.code == grpc::StatusCode::OK && (first_success < 0 || o.at_s + o.took_s < first_success)) {
      first_success = o.at_s + o.took_s;
    }
    if (o.at_s > back_at + 2.0) {
      ++late_calls;
      late_failures += o.code != grpc::StatusCode::OK;
    }
  }
  EXPECT_GE(first_success, 0.0) << "no call succeeded after the database came back";
  EXPECT_GT(late_calls, 0);
  EXPECT_EQ(late_failures, 0) << "calls still failing 2 s after the database came back";
  EXPECT_EQ(server.pid(), pid);
  EXPECT_TRUE(server.Healthy());

  // Nothing acknowledged lost: each acknowledged upload is stored with its content.
  auto stub = server.Stub();
  long lost = 0;
  for (const auto& [id, sha] : acknowledged) {
    v1::GetDemonstrationRequest req;
    req.set_id(id);
    v1::Demonstration d;
    auto ctx = Authorized(token);
    const grpc::Status s = stub->GetDemonstration(ctx.get(), req, &d);
    if (!s.ok() || d.info().content_sha256() != sha) ++lost;
  }
  EXPECT_EQ(lost, 0);
  std::printf("outage: database stopped at %.2f s (down at %.2f s), start begun at %.2f s, up at %.2f s; %zu calls "
              "in %.1f s. During the outage: %d calls, %d UNAVAILABLE, failing in %.3f s on average, %.3f s at "
              "most. First success %.3f s after the database was up; %d calls from 2 s after, %d failed. "
              "Acknowledged uploads %zu, lost %ld.\n",
              away_at, paused_at, resume_at, back_at, outcomes.size(), end_at, during, failed_during,
              failed_during > 0 ? sum_failure / failed_during : 0.0, slowest_failure,
              first_success >= 0 ? first_success - back_at : -1.0, late_calls, late_failures, acknowledged.size(),
              lost);
  server.Stop();
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
