// `skill-server migrate` (issue 20): a single server's SQLite library copied into PostgreSQL, after which a replica
// on PostgreSQL serves what the SQLite server stored, to the SQLite server's own operator token. Runs on the
// PostgreSQL run of the tests (it needs a PostgreSQL library); the copy itself is tested on both engines by the
// storage tests (MigrateTest).
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "sim/demonstrator.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::Authorized;
using testing::ServerProcess;

int RunMigrate(const std::string& args, const std::string& dsn, const std::filesystem::path& out) {
  const std::string cmd = "SKILL_STORAGE_DSN=\"" + dsn + "\" " + std::string(SKILL_BINARY_DIR) +
                          "/server/skill-server migrate " + args + " >" + out.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string Slurp(const std::filesystem::path& path) {
  std::ifstream in(path);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

// Verifies that migrate copies a SQLite data directory's library into an empty PostgreSQL one (printing the rows
// per table), that a server on the copy lists the demonstrations with their ids and accepts the old operator
// token, and that migrating again into the now full library is refused with exit status 1, naming what it holds.
TEST(MigrateCliTest, ASqliteLibraryMovesToPostgresAndIsServedThere) {
  if (!testing::OnPostgres()) GTEST_SKIP() << "needs a PostgreSQL library (the .postgres run)";
  const std::filesystem::path dir = testing::TempDir("migrate_cli");
  std::vector<std::uint64_t> ids;
  std::string token;
  {
    ServerProcess sqlite(dir / "sqlite", "--storage-engine sqlite");
    token = sqlite.operator_token();
    auto stub = sqlite.Stub();
    for (const auto& d : sim::SimulateDemonstrations(2, 8)) {
      v1::DemonstrationInfo info;
      ASSERT_TRUE(testing::Upload(*stub, token, testing::UploadMessages("peg", testing::ToSamples(d.trajectory)),
                                  &info)
                      .ok());
      ids.push_back(info.id());
    }
  }
  // The destination: a new schema of the test cluster, named in the PostgreSQL server's data directory.
  const std::string dsn = testing::LibraryDsnFor(dir / "postgres");
  const std::filesystem::path out = dir / "migrate.out";
  ASSERT_EQ(RunMigrate("--data-dir " + (dir / "sqlite").string(), dsn, out), 0) << Slurp(out);
  EXPECT_NE(Slurp(out).find("copied and verified record by record"), std::string::npos) << Slurp(out);
  EXPECT_NE(Slurp(out).find("demonstrations     2"), std::string::npos) << Slurp(out);

  ServerProcess replica(dir / "postgres");
  EXPECT_FALSE(std::filesystem::exists(dir / "postgres" / "operator.token")) << "the copied token was not found";
  auto stub = replica.Stub();
  v1::ListDemonstrationsRequest req;
  req.set_skill("peg");
  v1::ListDemonstrationsResponse resp;
  auto ctx = Authorized(token);
  const grpc::Status status = stub->ListDemonstrations(ctx.get(), req, &resp);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(resp.demonstrations_size(), 2);
  EXPECT_EQ(resp.demonstrations(0).id(), ids[0]);
  EXPECT_EQ(resp.demonstrations(1).id(), ids[1]);

  EXPECT_EQ(RunMigrate("--from " + (dir / "sqlite" / "skill_library.sqlite3").string(), dsn, out), 1);
  EXPECT_NE(Slurp(out).find("is not empty"), std::string::npos) << Slurp(out);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace skill
