// The PostgreSQL engine's own behaviour (the behaviour it shares with SQLite is the other storage tests, run on
// both engines): its schema header and migrations, refusals, failing fast when the server is unreachable or mute,
// reconnecting after lost connections, and replicas writing one library at once. Skipped on a SQLite run.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <iostream>
#include <chrono>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "storage/postgres.h"
#include "storage/schema.h"
#include "storage/skill_library.h"
#include "storage/sqlite.h"
#include "tests/storage/storage_test_util.h"

namespace skill::storage {
namespace {

using testing::ExpectStorageError;
using testing::MakeInfo;
using testing::MakeSamples;
using testing::MakeSkill;
using testing::OnPostgres;
using testing::TempDir;
using testing::TestSchemaDsn;

class PostgresTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!OnPostgres()) GTEST_SKIP() << "a SQLite run (the .postgres run of these tests has the `postgres` fixture)";
    dsn_ = TestSchemaDsn(dir_.File("library"));
  }
  std::int64_t Int(const std::string& sql) {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    internal::SqlQuery q(s, sql);
    EXPECT_TRUE(q.Step()) << sql;
    return q.Int(0);
  }
  void Execute(const std::string& sql) {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    s.Execute(sql.c_str());
  }
  TempDir dir_;
  std::string dsn_;
};

// A listening socket that never accepts: connections complete in the kernel and then hear nothing.
class MuteServer {
 public:
  MuteServer() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(fd_, 16), 0);
    socklen_t length = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &length);
    port_ = ntohs(a.sin_port);
  }
  ~MuteServer() { ::close(fd_); }
  int port() const { return port_; }
  /// Stops listening: the port is then closed (connections refused).
  void Close() {
    ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_ = -1;
  int port_ = 0;
};

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Verifies that an empty schema becomes a library at the current schema version, with the header row naming
// the application, and that reopening it keeps the data and migrates nothing again.
TEST_F(PostgresTest, MigratesAnEmptySchemaAndReopens) {
  {
    SkillLibrary library(OpenPostgres(dsn_));
    EXPECT_EQ(library.schema_version(), SchemaVersion());
    EXPECT_EQ(library.engine(), Engine::kPostgres);
    EXPECT_EQ(library.path().find("password"), std::string::npos);
    library.skills().Add(MakeSkill("peg", 1));
  }
  EXPECT_EQ(Int("SELECT application_id FROM skill_library_header"), kApplicationId);
  EXPECT_EQ(Int("SELECT schema_version FROM skill_library_header"), SchemaVersion());
  EXPECT_EQ(Int("SELECT count(*) FROM pg_tables WHERE schemaname = current_schema()"), 12);
  SkillLibrary reopened(OpenPostgres(dsn_));
  EXPECT_EQ(reopened.skills().Get("peg").version(), 1u);
}

// Verifies (issue 19) that a schema at version 2 migrates to 3 with its skills intact, and that a skill deleted
// and learned again afterwards goes on from its last version number.
TEST_F(PostgresTest, MigratesAVersion2SchemaKeepingItsSkills) {
  const std::vector<Migration> v2(Migrations().begin(), Migrations().begin() + 2);
  {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    EXPECT_EQ(internal::MigratePostgres(s, v2), 2);
  }
  Execute("INSERT INTO skills (name, last_version) VALUES ('peg', 2)");
  v1::Skill stored = MakeSkill("peg", 1);
  stored.set_version(2);
  stored.set_created_at("2026-01-01T00:00:00.000Z");
  {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    const std::string blob = stored.SerializeAsString();
    internal::SqlQuery(s, "INSERT INTO skill_versions (name, version, created_at, record) VALUES ('peg', 2, ?1, ?2)")
        .BindText(1, stored.created_at())
        .BindBlob(2, blob)
        .Run();
  }
  SkillLibrary library(OpenPostgres(dsn_));
  EXPECT_EQ(library.schema_version(), 3);
  EXPECT_EQ(library.skills().Get("peg").SerializeAsString(), stored.SerializeAsString());
  library.skills().Delete("peg");
  EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 3u);
  EXPECT_EQ(Int("SELECT last_version FROM deleted_skills WHERE name = 'peg'"), 2);
}

// Verifies that a library written by a newer schema is refused with both version numbers, and left as it was.
TEST_F(PostgresTest, RefusesANewerSchema) {
  { SkillLibrary library(OpenPostgres(dsn_)); }
  const int newer = SchemaVersion() + 1;
  Execute("UPDATE skill_library_header SET schema_version = " + std::to_string(newer));
  ExpectStorageError([&] { SkillLibrary library(OpenPostgres(dsn_)); }, ErrorCode::kFailedPrecondition,
                     "has schema version " + std::to_string(newer) + ", newer than this build's schema version " +
                         std::to_string(SchemaVersion()));
  EXPECT_EQ(Int("SELECT schema_version FROM skill_library_header"), newer);
}

// Verifies that a schema holding another application's tables is refused, naming why, and not changed.
TEST_F(PostgresTest, RefusesASchemaOfAnotherApplication) {
  Execute("CREATE TABLE inventory (x BIGINT)");
  ExpectStorageError([&] { SkillLibrary library(OpenPostgres(dsn_)); }, ErrorCode::kFailedPrecondition,
                     "belongs to another application (1 tables and no skill_library_header)");
  EXPECT_EQ(Int("SELECT count(*) FROM pg_tables WHERE schemaname = current_schema()"), 1);
}

// Verifies that a server that refuses connections, and one that accepts them and then never answers, are both
// kUnavailable naming the host and port: the first at once, the second within the connect timeout (2 s), not a
// hang; and that a malformed connection string is refused without being echoed (it may hold a password).
TEST_F(PostgresTest, UnreachableServersAreUnavailableFast) {
  MuteServer mute;
  DatabaseOptions options;
  options.connect_timeout_s = 2;
  auto start = std::chrono::steady_clock::now();
  ExpectStorageError([&] { OpenPostgres("host=127.0.0.1 port=" + std::to_string(mute.port()), options); },
                     ErrorCode::kUnavailable, "cannot connect to PostgreSQL (host=127.0.0.1 port=" +
                                                  std::to_string(mute.port()));
  const double mute_s = SecondsSince(start);
  EXPECT_GE(mute_s, 1.5);
  EXPECT_LT(mute_s, 5.0) << "connect_timeout did not bound the wait";
  mute.Close();
  start = std::chrono::steady_clock::now();
  ExpectStorageError([&] { OpenPostgres("host=127.0.0.1 port=" + std::to_string(mute.port()), options); },
                     ErrorCode::kUnavailable, "Connection refused");
  EXPECT_LT(SecondsSince(start), 1.0);
  ExpectStorageError([&] { OpenPostgres("host=127.0.0.1 password=s3cret nonsense", options); },
                     ErrorCode::kInvalidArgument, "does not parse");
  try {
    OpenPostgres("host=127.0.0.1 password=s3cret nonsense", options);
  } catch (const StorageError& e) {
    EXPECT_EQ(std::string(e.what()).find("s3cret"), std::string::npos) << e.what();
  }
}

// Verifies that when the server ends every connection of a library (a restart, a failover), the next calls
// succeed without an error: a pooled connection found dead as its transaction begins is replaced.
TEST_F(PostgresTest, ReconnectsAfterItsConnectionsAreTerminated) {
  const std::string name = "skill-test-" + std::to_string(::getpid()) + "-reconnect";
  SkillLibrary library(OpenPostgres(dsn_ + " application_name=" + name));
  library.skills().Add(MakeSkill("peg", 1));
  for (int i = 0; i < 3; ++i) library.skills().Get("peg");
  const std::int64_t ended =
      Int("SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE application_name = '" + name + "'");
  EXPECT_GE(ended, 1);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(library.skills().Get("peg").version(), 1u);
  EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 2u);
  EXPECT_EQ(library.skills().Versions("peg").size(), 2u);
}

// Verifies that a server that stops answering (its backends frozen with SIGSTOP: a hung host) does not hang the
// calls: each waits statement_timeout + 2 s for an answer, drops the connection and goes on on a new one.
TEST_F(PostgresTest, AFrozenServerDoesNotHangTheCalls) {
  const std::string name = "skill-test-" + std::to_string(::getpid()) + "-frozen";
  DatabaseOptions options;
  options.statement_timeout = std::chrono::milliseconds(500);
  SkillLibrary library(OpenPostgres(dsn_ + " application_name=" + name, options));
  library.skills().Add(MakeSkill("peg", 1));
  std::vector<int> frozen;
  {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    internal::SqlQuery q(s, "SELECT pid FROM pg_stat_activity WHERE application_name = ?1");
    q.BindText(1, name);
    while (q.Step()) frozen.push_back(static_cast<int>(q.Int(0)));
  }
  ASSERT_FALSE(frozen.empty());
  for (const int pid : frozen) ASSERT_EQ(::kill(pid, SIGSTOP), 0) << "cannot stop backend " << pid;
  const auto start = std::chrono::steady_clock::now();
  std::uint32_t version = 0;
  EXPECT_NO_THROW(version = library.skills().Get("peg").version());
  const double waited = SecondsSince(start);
  for (const int pid : frozen) ::kill(pid, SIGCONT);
  EXPECT_EQ(version, 1u);
  // ~2.5 s when the call met the frozen connection (statement_timeout 0.5 s + 2 s), less if it took another.
  std::cout << "a call with " << frozen.size() << " frozen backend(s) took " << waited << " s\n";
  EXPECT_LT(waited, 6.0) << "the call waited for a frozen server";
  EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 2u);
}

// Verifies that two libraries on one database (two replicas), three threads each, relearning one skill at once,
// get distinct versions that are exactly 1..N with none lost; and that identical uploads from both at once store
// one demonstration (the others are told it is a duplicate).
TEST_F(PostgresTest, ReplicasWritingAtOnceKeepVersionsAndDuplicatesRight) {
  SkillLibrary a(OpenPostgres(dsn_));
  SkillLibrary b(OpenPostgres(dsn_));
  constexpr int kThreads = 3;
  constexpr int kAdds = 5;
  std::mutex mutex;
  std::set<std::uint32_t> versions;
  std::atomic<int> duplicates{0};
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (SkillLibrary* library : {&a, &b}) {
    for (int t = 0; t < kThreads; ++t) {
      threads.emplace_back([&, library, t] {
        try {
          for (int i = 0; i < kAdds; ++i) {
            const std::uint32_t v = library->skills().Add(MakeSkill("peg", t * 100 + i)).version();
            std::lock_guard<std::mutex> lock(mutex);
            EXPECT_TRUE(versions.insert(v).second) << "version " << v << " handed out twice";
          }
          duplicates += library->demonstrations().AddUnlessDuplicate(MakeInfo("peg"), MakeSamples(50, 7)).duplicate();
        } catch (const std::exception& e) {
          ADD_FAILURE() << e.what();
          ++failures;
        }
      });
    }
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  ASSERT_EQ(versions.size(), 2u * kThreads * kAdds);
  EXPECT_EQ(*versions.begin(), 1u);
  EXPECT_EQ(*versions.rbegin(), 2u * kThreads * kAdds);
  EXPECT_EQ(a.skills().Versions("peg").size(), 2u * kThreads * kAdds);
  EXPECT_EQ(b.demonstrations().List("peg").size(), 1u);
  EXPECT_EQ(duplicates.load(), 2 * kThreads - 1);
}

// Verifies that a write waiting longer than busy_timeout for a row lock another session holds fails with kBusy
// (retryable) and changes nothing, while reads go on; and that it succeeds once the lock is released.
TEST_F(PostgresTest, ARowLockHeldElsewhereIsBusy) {
  DatabaseOptions options;
  options.busy_timeout = std::chrono::milliseconds(50);
  SkillLibrary library(OpenPostgres(dsn_, options));
  library.skills().Add(MakeSkill("peg", 1));
  internal::PgSession other(internal::ParseTarget(dsn_, {}));
  other.Execute("BEGIN");
  other.Execute("SELECT * FROM skills WHERE name = 'peg' FOR UPDATE");
  ExpectStorageError([&] { library.skills().Add(MakeSkill("peg", 2)); }, ErrorCode::kBusy, "lock timeout");
  EXPECT_EQ(library.skills().Get("peg").version(), 1u) << "reads are not blocked by a writer";
  other.Execute("COMMIT");
  EXPECT_EQ(library.skills().Add(MakeSkill("peg", 2)).version(), 2u);
}

// Verifies that doubles survive the round trip bit for bit (binary parameters and results), subnormals included.
TEST_F(PostgresTest, DoublesRoundTripExactly) {
  SkillLibrary library(OpenPostgres(dsn_));
  v1::DemonstrationInfo info = MakeInfo("peg");
  info.set_rate_hz(1.0 / 3.0);
  info.mutable_up()->set_x(4.9406564584124654e-324);
  info.mutable_up()->set_y(-0.1);
  info.mutable_up()->set_z(0.1 + 0.2);
  const auto stored = library.demonstrations().Add(info, MakeSamples(20, 3));
  const auto got = library.demonstrations().Get(stored.id());
  EXPECT_EQ(got.info().rate_hz(), 1.0 / 3.0);
  EXPECT_EQ(got.info().up().x(), 4.9406564584124654e-324);
  EXPECT_EQ(got.info().up().y(), -0.1);
  EXPECT_EQ(got.info().up().z(), 0.1 + 0.2);
  EXPECT_EQ(got.samples().SerializeAsString(), MakeSamples(20, 3).SerializeAsString());
}

// Verifies that both engines' migrations make the same tables with the same columns in the same order (the
// stores' SQL and the backup's copy rely on it).
TEST_F(PostgresTest, BothEnginesHaveTheSameTablesAndColumns) {
  { SkillLibrary library(OpenPostgres(dsn_)); }
  const std::string sqlite_path = dir_.File("parity.sqlite3");
  { SkillLibrary library(sqlite_path); }
  std::string on_postgres, on_sqlite;
  {
    internal::PgSession s(internal::ParseTarget(dsn_, {}));
    internal::SqlQuery q(s, "SELECT table_name::text, column_name::text FROM information_schema.columns "
                            "WHERE table_schema = current_schema() AND table_name <> 'skill_library_header' "
                            "ORDER BY table_name, ordinal_position");
    while (q.Step()) on_postgres += q.Text(0) + "." + q.Text(1) + "\n";
  }
  {
    internal::Connection c(sqlite_path, SQLITE_OPEN_READONLY);
    internal::Query q(c, "SELECT m.name, p.name FROM sqlite_schema m, pragma_table_info(m.name) p "
                         "WHERE m.type = 'table' AND m.name <> 'sqlite_sequence' ORDER BY m.name, p.cid");
    while (q.Step()) on_sqlite += q.Text(0) + "." + q.Text(1) + "\n";
  }
  EXPECT_FALSE(on_sqlite.empty());
  EXPECT_EQ(on_postgres, on_sqlite);
}

// Verifies the rewriting of the stores' parameters for PostgreSQL: ?N outside quotes, nothing inside.
TEST(PostgresParametersTest, RewritesQuestionMarksOutsideQuotes) {
  int n = 0;
  EXPECT_EQ(internal::ToPostgresParameters("SELECT a FROM t WHERE b = ?1 AND c = ?12 AND d = '?3' AND \"?4\" = 1", &n),
            "SELECT a FROM t WHERE b = $1 AND c = $12 AND d = '?3' AND \"?4\" = 1");
  EXPECT_EQ(n, 12);
}

}  // namespace
}  // namespace skill::storage
