#include "storage/sql.h"

#include "storage/error.h"

namespace skill::storage::internal {

SqlQuery::SqlQuery(SqlSession& session, std::string_view sql) : cursor_(session.Cursor(sql)) {
  if (cursor_.in_use) {
    throw StorageError(ErrorCode::kInternal, "statement already in use on this connection: \"" + cursor_.sql() + "\"");
  }
  cursor_.in_use = true;
}

SqlQuery::~SqlQuery() {
  cursor_.Reset();
  cursor_.in_use = false;
}

}  // namespace skill::storage::internal
