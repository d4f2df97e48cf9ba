// The public headers of storage/ must not drag <sqlite3.h> or <libpq-fe.h> into the server: this file includes
// every one of them and nothing else first.
#include "storage/calibration_store.h"
#include "storage/database.h"
#include "storage/demonstration_store.h"
#include "storage/error.h"
#include "storage/plan_store.h"
#include "storage/schema.h"
#include "storage/sha256.h"
#include "storage/skill_library.h"
#include "storage/token_store.h"
#include "storage/validation.h"
#include "storage/versioned_store.h"

#ifdef SQLITE_VERSION
#error "a public header of storage/ includes <sqlite3.h>"
#endif
#ifdef LIBPQ_FE_H
#error "a public header of storage/ includes <libpq-fe.h>"
#endif

#include <gtest/gtest.h>

namespace skill::storage {
namespace {

// Verifies (at compile time, above) that no public header includes <sqlite3.h> or <libpq-fe.h>, and that every error code
// has a name.
TEST(PublicHeadersTest, KeepSqliteOutAndNameEveryCode) {
  for (const ErrorCode code : {ErrorCode::kNotFound, ErrorCode::kAlreadyExists, ErrorCode::kInvalidArgument,
                               ErrorCode::kFailedPrecondition, ErrorCode::kBusy, ErrorCode::kCorrupt, ErrorCode::kIo,
                               ErrorCode::kUnavailable, ErrorCode::kInternal}) {
    EXPECT_STRNE(ErrorCodeName(code), "Unknown");
  }
}

}  // namespace
}  // namespace skill::storage
