// Errors reach a client with the status of their kind (core/error.h, mapped once in server/status.cc): a stored
// record that does not decode is DATA_LOSS, not the caller's INVALID_ARGUMENT; a broken internal check INTERNAL; a
// limit RESOURCE_EXHAUSTED. The first through the real server on both engines (the record written straight into
// its library), the mapping itself in process.
#include <filesystem>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "codec/skill_codec.h"
#include "core/error.h"
#include "server/status.h"
#include "storage/database.h"
#include "storage/error.h"
#include "storage/skill_library.h"
#include "tests/server/requests.h"
#include "tests/server/server_harness.h"

namespace skill {
namespace {

using grpc::StatusCode;
using testing::Authorized;
using testing::ServerProcess;

// The server's library opened beside the running server, on the engine the server uses.
std::unique_ptr<storage::SkillLibrary> OpenLibraryOf(const std::filesystem::path& data_dir) {
  if (testing::OnPostgres()) {
    return std::make_unique<storage::SkillLibrary>(storage::OpenPostgres(testing::LibraryDsnFor(data_dir)));
  }
  return std::make_unique<storage::SkillLibrary>(storage::SkillLibrary::PathIn(data_dir.string()));
}

v1::Vector3 Vec(double x, double y, double z) {
  v1::Vector3 v;
  v.set_x(x);
  v.set_y(y);
  v.set_z(z);
  return v;
}

// Verifies that a stored skill whose record parses but does not decode (its primitives are gone, as a damaged or
// hand-edited library could hold) reaches the client as DATA_LOSS naming the stored record, and that the server
// stays up. Before error kinds it was INVALID_ARGUMENT, the caller's fault.
TEST(ErrorKindsTest, AStoredSkillThatDoesNotDecodeIsDataLoss) {
  const std::filesystem::path dir = testing::TempDir("error_kinds_skill");
  {
    ServerProcess server(dir / "data");
    {
      const std::unique_ptr<storage::SkillLibrary> library = OpenLibraryOf(dir / "data");
      v1::Skill damaged;
      damaged.set_name("damaged");  // no primitives: every skill the server stores has three
      library->skills().Add(std::move(damaged));
    }
    const auto stub = server.Stub();
    v1::GenerateTrajectoryRequest req;
    req.set_skill("damaged");
    req.set_phase(v1::PHASE_APPROACH_PICK);
    *req.mutable_start() = Vec(0.15, -0.30, 0.15);
    *req.mutable_goal() = Vec(0.30, -0.14, 0.03);
    req.set_dt(0.02);
    const std::string cell = testing::CreateToken(*stub, server.operator_token(), v1::ROLE_CELL);
    auto ctx = Authorized(cell);
    auto reader = stub->GenerateTrajectory(ctx.get(), req);
    const grpc::Status status = testing::ReadAll<v1::TrajectoryChunk>(reader);
    EXPECT_EQ(status.error_code(), StatusCode::DATA_LOSS)
        << testing::StatusName(status.error_code()) << ": " << status.error_message();
    EXPECT_NE(status.error_message().find("stored skill 'damaged' version 1 does not decode"), std::string::npos)
        << status.error_message();
    EXPECT_TRUE(server.Healthy());
  }
  std::filesystem::remove_all(dir);
}

// Verifies the one mapping of kinds to statuses: each kind its code, for library errors (LearningError of each
// kind, as the checks throw them), storage errors (by their code's kind) and the service's own; anything else is
// INTERNAL. The message is passed through unchanged.
TEST(ErrorKindsTest, EveryKindMapsToItsStatus) {
  using core::ErrorKind;
  const std::pair<ErrorKind, StatusCode> kinds[] = {
      {ErrorKind::kInvalidArgument, StatusCode::INVALID_ARGUMENT},
      {ErrorKind::kNotFound, StatusCode::NOT_FOUND},
      {ErrorKind::kAlreadyExists, StatusCode::ALREADY_EXISTS},
      {ErrorKind::kFailedPrecondition, StatusCode::FAILED_PRECONDITION},
      {ErrorKind::kResourceExhausted, StatusCode::RESOURCE_EXHAUSTED},
      {ErrorKind::kUnavailable, StatusCode::UNAVAILABLE},
      {ErrorKind::kDataLoss, StatusCode::DATA_LOSS},
      {ErrorKind::kInternal, StatusCode::INTERNAL},
  };
  for (const auto& [kind, code] : kinds) {
    EXPECT_EQ(server::ToStatusCode(kind), code) << core::ErrorKindName(kind);
    const grpc::Status status = server::ToStatus(learning::LearningError(kind, "the message"));
    EXPECT_EQ(status.error_code(), code) << core::ErrorKindName(kind);
    EXPECT_EQ(status.error_message(), "the message");
  }
  const std::pair<storage::ErrorCode, StatusCode> codes[] = {
      {storage::ErrorCode::kNotFound, StatusCode::NOT_FOUND},
      {storage::ErrorCode::kAlreadyExists, StatusCode::ALREADY_EXISTS},
      {storage::ErrorCode::kInvalidArgument, StatusCode::INVALID_ARGUMENT},
      {storage::ErrorCode::kFailedPrecondition, StatusCode::FAILED_PRECONDITION},
      {storage::ErrorCode::kBusy, StatusCode::UNAVAILABLE},
      {storage::ErrorCode::kCorrupt, StatusCode::DATA_LOSS},
      {storage::ErrorCode::kIo, StatusCode::UNAVAILABLE},
      {storage::ErrorCode::kUnavailable, StatusCode::UNAVAILABLE},
      {storage::ErrorCode::kInternal, StatusCode::INTERNAL},
  };
  for (const auto& [storage_code, code] : codes) {
    EXPECT_EQ(server::ToStatus(storage::StorageError(storage_code, "record")).error_code(), code)
        << storage::ErrorCodeName(storage_code);
  }
  EXPECT_EQ(server::ToStatus(server::ServiceError(StatusCode::ABORTED, "as given")).error_code(), StatusCode::ABORTED);
  EXPECT_EQ(server::ToStatus(std::runtime_error("unexpected")).error_code(), StatusCode::INTERNAL);
}

// Verifies that a broken internal check throws kind kInternal and so answers INTERNAL, never INVALID_ARGUMENT:
// SKILL_INTERNAL_UNLESS as the learner uses it for its own output.
TEST(ErrorKindsTest, AnInternalCheckIsInternal) {
  const int rows = 3;
  try {
    SKILL_INTERNAL_UNLESS(rows == 4, "task: assembled " << rows << " rows of 4 counted");
    FAIL() << "the check did not throw";
  } catch (const std::exception& e) {
    const grpc::Status status = server::ToStatus(e);
    EXPECT_EQ(status.error_code(), StatusCode::INTERNAL) << status.error_message();
    EXPECT_NE(status.error_message().find("assembled 3 rows of 4 counted"), std::string::npos)
        << status.error_message();
  }
}

}  // namespace
}  // namespace skill
