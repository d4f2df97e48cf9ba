// Crash safety of the real skill-server process (acceptance 2 of the server issue): several clients upload
// demonstrations concurrently while the server is killed with SIGKILL at seeded random moments and restarted
// on the same data directory, round after round. Every demonstration the server acknowledged must be there
// afterwards, byte for byte; nothing half-written may appear; the SQLite file passes PRAGMA integrity_check after
// every kill (read-only, before the restart), and the server's own integrity check at start lets it start.
//   SKILL_PROPERTY_COUNT=20 SKILL_PROPERTY_SEED=7 server_tests --gtest_filter='ServerCrashTest.*'
#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/server/requests.h"
#include "tests/server/server_harness.h"
#include "tests/test_util.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

constexpr int kClients = 4;
constexpr const char* kSkill = "crash";

// PRAGMA integrity_check of the library file, opened read-only (after a kill: the WAL as the crash left it).
std::string IntegrityCheck(const std::filesystem::path& path) {
  sqlite3* db = nullptr;
  std::string result = "cannot open " + path.string();
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &stmt, nullptr) != SQLITE_OK) {
      result = std::string("cannot prepare: ") + sqlite3_errmsg(db);
    } else if (sqlite3_step(stmt) == SQLITE_ROW) {
      result = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
    } else {
      result = std::string("no result: ") + sqlite3_errmsg(db);
    }
    sqlite3_finalize(stmt);
  }
  sqlite3_close(db);
  return result;
}

// Random but valid samples: strictly increasing times, values that use all 64 bits of a double.
v1::Samples RandomSamples(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> count(20, 1500);
  std::uniform_real_distribution<double> step(0.01, 0.1), value(-0.5, 0.5);
  const int n = count(rng);
  v1::Samples s;
  double t = value(rng);
  for (int i = 0; i < n; ++i) {
    t += step(rng);
    s.add_t(t);
    s.add_x(value(rng));
    s.add_y(value(rng));
    s.add_z(value(rng));
  }
  return s;
}

// One upload a client made: what it sent and, if the server acknowledged it, the id it got.
struct Sent {
  std::string source;
  v1::Samples samples;
  std::uint64_t id = 0;  // 0: not acknowledged
};

// What the clients of every round sent, shared by their threads.
class Ledger {
 public:
  void Record(Sent sent) {
    std::lock_guard<std::mutex> lock(mutex_);
    const std::string source = sent.source;
    sent_[source] = std::move(sent);
  }
  void CountFailure(StatusCode code) {
    std::lock_guard<std::mutex> lock(mutex_);
    ++failures_[code];
  }
  std::vector<Sent> Acknowledged() const {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<Sent> out;
    for (const auto& [source, sent] : sent_) {
      if (sent.id != 0) out.push_back(sent);
    }
    return out;
  }
  const Sent* Find(const std::string& source) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = sent_.find(source);
    return it == sent_.end() ? nullptr : &it->second;
  }
  std::map<StatusCode, int> failures() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return failures_;
  }

 private:
  mutable std::mutex mutex_;
  std::map<std::string, Sent> sent_;
  std::map<StatusCode, int> failures_;
};

// One client: uploads one random demonstration after another on its own channel until `stop`.
void RunClient(const std::string& address, const std::string& token, std::uint64_t seed, int round, int client,
               const std::atomic<bool>& stop, Ledger* ledger) {
  std::mt19937_64 rng(seed);
  auto stub = v1::SkillService::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  for (int k = 0; !stop.load(); ++k) {
    Sent sent;
    sent.source =
        "round " + std::to_string(round) + " client " + std::to_string(client) + " upload " + std::to_string(k);
    sent.samples = RandomSamples(rng);
    std::uniform_int_distribution<int> chunk(16, 512);
    v1::DemonstrationInfo info;
    const auto messages = testing::UploadMessages(kSkill, sent.samples, chunk(rng), sent.source);
    const grpc::Status status = testing::Upload(*stub, token, messages, &info, 10);
    if (status.ok()) {
      sent.id = info.id();
      EXPECT_NE(info.id(), 0u);
      EXPECT_EQ(info.samples(), static_cast<std::uint32_t>(sent.samples.t_size()));
    } else {
      ledger->CountFailure(status.error_code());
      // Until the kill every upload is well formed and must succeed; after it, the connection is gone.
      if (!stop.load()) {
        EXPECT_EQ(status.error_code(), StatusCode::UNAVAILABLE) << sent.source << ": " << status.error_message();
      }
    }
    ledger->Record(std::move(sent));
    if (!status.ok()) break;  // the server is gone: the round is over for this client
  }
}

// Verifies, over SKILL_PROPERTY_COUNT rounds (5 by default) of concurrent uploads and a SIGKILL at a seeded
// random moment, that every acknowledged demonstration is found after the restart with exactly the samples
// sent, that every stored demonstration of the test is one a client sent, complete (an upload killed before
// its acknowledgement may be stored or not, never torn), and that integrity_check is "ok" after every kill.
TEST(ServerCrashTest, AcknowledgedUploadsSurviveSigkillDuringConcurrentUploads) {
  const int rounds = testing::PropertyCount(5);
  const std::uint64_t seed = testing::PropertySeed(1);
  const std::filesystem::path dir = testing::TempDir("crash");
  const std::filesystem::path db = dir / "data" / "skill_library.sqlite3";
  ServerProcess server(dir / "data");
  const std::string token = server.operator_token();
  ASSERT_FALSE(token.empty());
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> kill_after_ms(50, 700);
  Ledger ledger;
  std::size_t stored_unacknowledged = 0;

  for (int round = 0; round < rounds; ++round) {
    SCOPED_TRACE("round " + std::to_string(round) + " (seed " + std::to_string(seed) + ")");
    std::atomic<bool> stop{false};
    std::vector<std::thread> clients;
    for (int c = 0; c < kClients; ++c) {
      clients.emplace_back(RunClient, server.address(), token, rng(), round, c, std::cref(stop), &ledger);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(kill_after_ms(rng)));
    server.Kill();
    stop = true;
    for (std::thread& t : clients) t.join();

    // The SQLite file's own check; a PostgreSQL library has no file here (the server keeps its integrity).
    if (!testing::OnPostgres()) {
      ASSERT_EQ(IntegrityCheck(db), "ok") << "after the kill, before the restart";
    }
    ASSERT_NO_THROW(server.Start()) << "the server refused to start on the crashed library (see its log)";

    auto stub = server.Stub();
    const std::vector<Sent> acknowledged = ledger.Acknowledged();
    std::size_t lost = 0;
    for (const Sent& sent : acknowledged) {
      v1::GetDemonstrationRequest req;
      req.set_id(sent.id);
      v1::Demonstration stored;
      auto ctx = Authorized(token);
      const grpc::Status status = stub->GetDemonstration(ctx.get(), req, &stored);
      if (!status.ok()) {
        ++lost;
        ADD_FAILURE() << sent.source << " (id " << sent.id << ") was acknowledged and is gone: "
                      << status.error_message();
        continue;
      }
      EXPECT_EQ(stored.info().source(), sent.source);
      EXPECT_EQ(stored.info().samples(), static_cast<std::uint32_t>(sent.samples.t_size())) << sent.source;
      EXPECT_EQ(stored.samples().SerializeAsString(), sent.samples.SerializeAsString())
          << sent.source << ": the stored samples differ from the acknowledged ones";
    }
    EXPECT_EQ(lost, 0u);

    v1::ListDemonstrationsRequest list_req;
    list_req.set_skill(kSkill);
    v1::ListDemonstrationsResponse listed;
    {
      auto ctx = Authorized(token);
      ASSERT_TRUE(stub->ListDemonstrations(ctx.get(), list_req, &listed).ok());
    }
    stored_unacknowledged = 0;
    for (const v1::DemonstrationInfo& info : listed.demonstrations()) {
      const Sent* sent = ledger.Find(info.source());
      ASSERT_NE(sent, nullptr) << "demonstration " << info.id() << " (" << info.source() << ") was never sent";
      if (sent->id != 0) {
        EXPECT_EQ(sent->id, info.id()) << info.source();
        continue;
      }
      // Committed, but the kill came before the acknowledgement: it must be whole.
      ++stored_unacknowledged;
      v1::GetDemonstrationRequest req;
      req.set_id(info.id());
      v1::Demonstration stored;
      auto ctx = Authorized(token);
      ASSERT_TRUE(stub->GetDemonstration(ctx.get(), req, &stored).ok());
      EXPECT_EQ(stored.samples().SerializeAsString(), sent->samples.SerializeAsString()) << info.source();
    }
    EXPECT_EQ(static_cast<std::size_t>(listed.demonstrations_size()), acknowledged.size() + stored_unacknowledged);
    std::cout << "round " << round << ": " << acknowledged.size() << " acknowledged so far, all found; "
              << stored_unacknowledged << " stored without acknowledgement; lost " << lost << "\n";
    if (HasFatalFailure()) break;
  }

  server.Stop();
  if (!testing::OnPostgres()) {
    EXPECT_EQ(IntegrityCheck(db), "ok") << "after the final stop";
  }
  std::cout << rounds << " SIGKILL rounds, " << kClients << " clients: " << ledger.Acknowledged().size()
            << " uploads acknowledged, 0 lost; failed uploads by status:";
  for (const auto& [code, n] : ledger.failures()) std::cout << " " << testing::StatusName(code) << " " << n;
  std::cout << "\n";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
