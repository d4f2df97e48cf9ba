// INTERNAL to storage/: the file handling every engine's Backup shares (database.cc): a copy is written under
// "<destination>.partial" and linked to its final name only once complete.
#pragma once

#include <string>

namespace skill::storage::internal {

/// Refuses an existing `destination` (kAlreadyExists) and removes a leftover of an interrupted backup; returns
/// the name to write the copy under.
std::string PrepareBackupDestination(const std::string& destination);

/// Links the finished copy `partial` to `destination` (link(2) refuses an existing name), removes `partial` and
/// syncs the directory. Throws StorageError.
void PublishBackup(const std::string& partial, const std::string& destination);

}  // namespace skill::storage::internal
