#include "server/restore.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <memory>
#include <vector>

#include "server/config.h"
#include "storage/error.h"
#include "storage/skill_library.h"

namespace skill::server {
namespace {

namespace fs = std::filesystem;

struct Refused {
  int code;
  std::string message;
};

void SyncDirectory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

// Copies `from` to `to` (created, 0600) and makes it durable.
void CopyDurably(const fs::path& from, const fs::path& to) {
  const int in = ::open(from.c_str(), O_RDONLY | O_CLOEXEC);
  if (in < 0) throw Refused{2, "--backup " + from.string() + ": cannot open (" + std::strerror(errno) + ")"};
  const int out = ::open(to.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (out < 0) {
    const int err = errno;
    ::close(in);
    throw Refused{1, to.string() + ": cannot create (" + std::strerror(err) + ")"};
  }
  std::vector<char> buffer(1 << 20);
  bool ok = true;
  for (;;) {
    const ssize_t n = ::read(in, buffer.data(), buffer.size());
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      ok = false;
      break;
    }
    for (ssize_t done = 0; done < n;) {
      const ssize_t w = ::write(out, buffer.data() + done, static_cast<std::size_t>(n - done));
      if (w < 0) {
        if (errno == EINTR) continue;
        ok = false;
        break;
      }
      done += w;
    }
    if (!ok) break;
  }
  ok = ok && ::fsync(out) == 0;
  ::close(in);
  ::close(out);
  if (!ok) throw Refused{1, to.string() + ": write error while copying the backup"};
}

std::string Timestamp() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
  return buf;
}

// The library's own files: the database and the WAL and shared-memory files SQLite keeps beside it. A WAL left by
// the old library must never meet the restored file (SQLite would replay it into it).
const char* const kCompanions[] = {"", "-wal", "-shm", "-journal"};

}  // namespace

std::string LockPathIn(const std::string& data_dir) { return (fs::path(data_dir) / "skill-server.lock").string(); }

void HoldDataDirLock(const std::string& data_dir) {
  const std::string path = LockPathIn(data_dir);
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (fd < 0) throw ConfigError(path + ": cannot open the data directory's lock (" + std::strerror(errno) + ")");
  if (::flock(fd, LOCK_SH | LOCK_NB) != 0) {
    ::close(fd);
    throw ConfigError("data dir " + data_dir + ": a restore is running on it (skill-server restore holds " + path +
                      "); start the server when it has finished");
  }
  // Kept open (and so locked) for the life of the process.
}

CLI::App* AddRestoreCommand(CLI::App& app, RestoreOptions& options) {
  CLI::App* restore = app.add_subcommand(
      "restore", "put a backup (skillctl backup) back as the library of --data-dir, offline: copied, checked (integrity, "
                 "schema, records) and then renamed into place; refused while a server runs on the directory, and over "
                 "an existing library unless --force");
  restore->add_option("--backup", options.backup, "the backup file (a SQLite library)")->required();
  restore->add_flag("--force", options.force, "replace an existing library (kept beside it as "
                                              "skill_library.sqlite3.before-restore-TIME)");
  return restore;
}

int RunRestore(const RestoreOptions& options, const std::string& data_dir) {
  const fs::path dir(data_dir);
  const fs::path target = storage::SkillLibrary::PathIn(data_dir);
  const fs::path partial = target.string() + ".restore-partial";
  int lock_fd = -1;
  try {
    std::error_code ec;
    if (!fs::is_regular_file(options.backup, ec)) {
      throw Refused{2, "--backup " + options.backup + ": no such file"};
    }
    const std::uintmax_t size = fs::file_size(options.backup, ec);
    if (ec || size == 0) throw Refused{2, "--backup " + options.backup + ": empty, not a backup"};
    if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) {
      throw Refused{2, "data dir " + data_dir + ": exists and is not a directory"};
    }
    ::umask(077);
    fs::create_directories(dir, ec);
    if (ec) throw Refused{1, "data dir " + data_dir + ": cannot create (" + ec.message() + ")"};
    fs::permissions(dir, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec,
                    fs::perm_options::replace, ec);

    const std::string lock = LockPathIn(data_dir);
    lock_fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600);
    if (lock_fd < 0) throw Refused{1, lock + ": cannot open (" + std::strerror(errno) + ")"};
    if (::flock(lock_fd, LOCK_EX | LOCK_NB) != 0) {
      throw Refused{2, "data dir " + data_dir + ": a skill-server is running on it (it holds " + lock +
                           "); stop it first (systemctl stop skill-server), then restore"};
    }
    const bool existing = fs::exists(target, ec) && fs::file_size(target, ec) > 0;
    if (existing && !options.force) {
      throw Refused{2, "data dir " + data_dir + ": already holds a library (" + target.string() + ", " +
                           std::to_string(fs::file_size(target, ec)) + " bytes); restoring would replace it: give "
                           "--force (the old library is then kept beside it), or restore into an empty directory"};
    }

    // The copy, checked where it will live (same file system: the rename below is atomic).
    for (const char* c : kCompanions) fs::remove(partial.string() + c, ec);
    CopyDurably(options.backup, partial);
    int schema = 0;
    std::size_t skills = 0, tasks = 0, demonstrations = 0, calibrations = 0, tokens = 0, operators = 0;
    try {
      auto library = std::make_unique<storage::SkillLibrary>(partial.string());
      schema = library->schema_version();
      const auto skill_list = library->skills().List();
      skills = skill_list.size();
      for (const storage::VersionSummary& s : skill_list) demonstrations += library->demonstrations().List(s.name).size();
      tasks = library->tasks().List().size();
      calibrations = library->calibrations().List().size();
      for (const v1::TokenInfo& t : library->tokens().List()) {
        ++tokens;
        operators += t.role() == v1::ROLE_OPERATOR && !t.revoked() ? 1 : 0;
      }
    } catch (const storage::StorageError& e) {
      for (const char* c : kCompanions) fs::remove(partial.string() + c, ec);
      throw Refused{1, "--backup " + options.backup + ": not a usable skill library: " + e.what() +
                           " (nothing in " + data_dir + " was changed)"};
    }
    // Closed: SQLite checkpointed its WAL into the file and removed it.
    for (const char* c : {"-wal", "-shm", "-journal"}) fs::remove(partial.string() + c, ec);

    std::string kept;
    if (existing) {
      kept = target.string() + ".before-restore-" + Timestamp();
      for (const char* c : kCompanions) {
        const fs::path from = target.string() + c;
        if (fs::exists(from, ec)) fs::rename(from, kept + c, ec);
        if (ec) throw Refused{1, "cannot move " + from.string() + " aside: " + ec.message()};
      }
    } else {
      for (const char* c : {"-wal", "-shm", "-journal"}) fs::remove(target.string() + c, ec);
    }
    fs::rename(partial, target, ec);
    if (ec) throw Refused{1, "cannot rename " + partial.string() + " to " + target.string() + ": " + ec.message()};
    SyncDirectory(dir);
    // Demonstrations are counted per listed skill (a skill is listed once it has been learned).
    std::printf("restored %s into %s: integrity ok, schema version %d; %zu skill(s) with %zu demonstration(s), "
                "%zu task(s), %zu calibration(s), %zu token(s) (%zu operator)\n",
                options.backup.c_str(), target.c_str(), schema, skills, demonstrations, tasks, calibrations, tokens,
                operators);
    if (!kept.empty()) std::printf("the library it replaced is kept as %s\n", kept.c_str());
    std::printf("the backup's tokens are the valid ones now (the operator token file of the library it was taken "
                "from works again); start the server on %s\n", data_dir.c_str());
    ::close(lock_fd);
    return 0;
  } catch (const Refused& r) {
    if (lock_fd >= 0) ::close(lock_fd);
    std::fprintf(stderr, "skill-server: error: restore: %s\n", r.message.c_str());
    return r.code;
  } catch (const fs::filesystem_error& e) {
    if (lock_fd >= 0) ::close(lock_fd);
    std::fprintf(stderr, "skill-server: error: restore: %s\n", e.what());
    return 1;
  }
}

}  // namespace skill::server
