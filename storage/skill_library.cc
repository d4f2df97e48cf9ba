#include "storage/skill_library.h"

namespace skill::storage {

std::string SkillLibrary::PathIn(const std::string& data_directory) {
  if (data_directory.empty()) return kFileName;
  return data_directory.back() == '/' ? data_directory + kFileName : data_directory + "/" + kFileName;
}

SkillLibrary::SkillLibrary(const std::string& path, const DatabaseOptions& options)
    : database_(std::make_unique<SqliteDatabase>(path, options)) {}

namespace {
// Checked before the stores bind to it.
std::unique_ptr<Database> NonNull(std::unique_ptr<Database> database) {
  if (database == nullptr) throw StorageError(ErrorCode::kInternal, "SkillLibrary given no database");
  return database;
}
}  // namespace

SkillLibrary::SkillLibrary(std::unique_ptr<Database> database) : database_(NonNull(std::move(database))) {}

}  // namespace skill::storage
