// The skill-server process on its host, apart from the service: what it checks and prepares before it serves (the
// data directory, the listen address, the open-file limit, the first operator token), the probe its watchdog
// sends the listener, and the buffered stderr its log lines go to. main.cc composes them.
#pragma once

#include <sys/resource.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

#include <spdlog/sinks/sink.h>
#include <spdlog/spdlog.h>

namespace skill::storage {
class SkillLibrary;
}

namespace skill::server {

struct ServerConfig;

/// stderr through a stdio buffer of its own. spdlog's stderr sink flushes every line: one write(2) per call, made
/// while holding the sink's lock, which 16 concurrent calls then queue on. Here a line is copied into the buffer
/// and the logger's policy flushes it (main: at once from warnings up, else within a second).
std::shared_ptr<spdlog::sinks::sink> BufferedStderrSink();

/// The first operator token of an empty library, written to DIR/operator.token where only the server's user can
/// read it (O_EXCL, fsynced before it is stored). Throws ConfigError when the file cannot be made.
void BootstrapOperatorToken(storage::SkillLibrary& library, const std::filesystem::path& dir, spdlog::logger& log);

/// Raises the soft limit of open files (to `wanted`, or to the hard limit when 0): every connection costs one, and
/// gRPC 1.51's listener stops accepting for good once accept() has failed with EMFILE. Returns the soft limit now.
rlim_t RaiseOpenFileLimit(std::int64_t wanted);

/// One probe of the listener: a new TCP connection that sends bytes no handshake accepts. A listening server
/// accepts it and closes it (HTTP/2's preface or TLS's record check fails) within the timeout; a dead listener
/// leaves it in the kernel's backlog, unread. True if the server closed it.
bool ListenerAnswers(const std::string& host, int port, int timeout_ms);

/// The data directory as only the server's user (and its group, reading) may use it: 0750, the library, its WAL,
/// backups and uploads 0600 (the process's umask 077 makes every new file so). Copies a crash left behind (a
/// backup being streamed, an uploaded video being read) are removed. Throws ConfigError for a zero-length library
/// file: SQLite would silently make a new, empty library of it (and a new operator token), hiding the loss.
void PrepareDataDir(const std::filesystem::path& dir, const std::string& library_path, spdlog::logger& log);

/// Refuses (ConfigError), before anything is created, a data directory that cannot be one and a listen address
/// that is taken: gRPC would report a busy port only after the library and its first token exist, and in its own
/// words.
void CheckStartable(const ServerConfig& config);

}  // namespace skill::server
