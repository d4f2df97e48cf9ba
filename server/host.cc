// The server process on its host (see host.h).
#include "server/host.h"

#include <netdb.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <arpa/inet.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <mutex>

#include <spdlog/sinks/base_sink.h>

#include "server/config.h"
#include "server/service.h"
#include "storage/error.h"
#include "storage/skill_library.h"

namespace skill::server {

namespace {

// stderr through a stdio buffer of its own. spdlog's stderr sink flushes every line: one write(2) per call, made
// while holding the sink's lock, which 16 concurrent calls then queue on. Here a line is copied into the buffer and
// the logger's policy flushes it (main: at once from warnings up, else within a second).
class BufferedStderrSinkImpl final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  BufferedStderrSinkImpl() {
    const int fd = ::dup(STDERR_FILENO);
    file_ = fd >= 0 ? ::fdopen(fd, "w") : nullptr;
    if (file_ == nullptr) {
      if (fd >= 0) ::close(fd);
      file_ = stderr;  // unbuffered, but still the log
      return;
    }
    std::setvbuf(file_, nullptr, _IOFBF, 1 << 16);
  }
  ~BufferedStderrSinkImpl() override {
    std::fflush(file_);
    if (file_ != stderr) std::fclose(file_);
  }
  BufferedStderrSinkImpl(const BufferedStderrSinkImpl&) = delete;
  BufferedStderrSinkImpl& operator=(const BufferedStderrSinkImpl&) = delete;

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    spdlog::memory_buf_t line;
    formatter_->format(msg, line);
    std::fwrite(line.data(), 1, line.size(), file_);
  }
  void flush_() override { std::fflush(file_); }

 private:
  std::FILE* file_ = nullptr;
};

}  // namespace

std::shared_ptr<spdlog::sinks::sink> BufferedStderrSink() { return std::make_shared<BufferedStderrSinkImpl>(); }

void BootstrapOperatorToken(storage::SkillLibrary& library, const std::filesystem::path& dir,
                            spdlog::logger& log) {
  if (!library.tokens().List().empty()) return;
  const std::string secret = NewTokenSecret();
  v1::TokenInfo info;
  info.set_id("operator-bootstrap");
  info.set_role(v1::ROLE_OPERATOR);
  info.set_label("created on first start");
  const std::filesystem::path path = dir / "operator.token";
  // O_EXCL: a token file that exists is never overwritten (nor followed through a symbolic link); fsync of the file
  // and of the directory before the token is stored, so the secret is on disk before it can be used.
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (fd < 0) {
    throw ConfigError(path.string() + ": cannot create the operator token (" + std::strerror(errno) +
                      "); the library has no token: remove the old file to have a new one made");
  }
  const std::string line = secret + "\n";
  const bool written = ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!written) throw ConfigError(path.string() + ": cannot write the operator token");
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
  try {
    library.tokens().Add(secret, info);
  } catch (const storage::StorageError& e) {
    // Replicas starting at once on one empty PostgreSQL library: another one stored the first token.
    if (e.code() != storage::ErrorCode::kAlreadyExists) throw;
    ::unlink(path.c_str());
    log.info("the first operator token was created by another replica of this library");
    return;
  }
  log.warn("created the first operator token in {} (mode 0600): use it to create the other tokens", path.string());
}

rlim_t RaiseOpenFileLimit(std::int64_t wanted) {
  rlimit r{};
  if (getrlimit(RLIMIT_NOFILE, &r) != 0) return 0;
  const rlim_t target = wanted > 0 ? std::min<rlim_t>(static_cast<rlim_t>(wanted), r.rlim_max) : r.rlim_max;
  if (target != r.rlim_cur) {
    rlimit n = r;
    n.rlim_cur = target;
    if (setrlimit(RLIMIT_NOFILE, &n) == 0) r = n;
  }
  return r.rlim_cur;
}

bool ListenerAnswers(const std::string& host, int port, int timeout_ms) {
  sockaddr_in6 a6{};
  sockaddr_in a4{};
  const bool v6 = host.find(':') != std::string::npos;
  std::string h = host;
  if (h.size() > 1 && h.front() == '[') h = h.substr(1, h.size() - 2);
  if (h.empty() || h == "0.0.0.0" || h == "localhost") h = "127.0.0.1";
  if (h == "::") h = "::1";
  const int fd = ::socket(v6 ? AF_INET6 : AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  bool ok = false;
  if (v6) {
    a6.sin6_family = AF_INET6;
    a6.sin6_port = htons(static_cast<std::uint16_t>(port));
    ok = inet_pton(AF_INET6, h.c_str(), &a6.sin6_addr) == 1 &&
         ::connect(fd, reinterpret_cast<sockaddr*>(&a6), sizeof a6) == 0;
  } else {
    a4.sin_family = AF_INET;
    a4.sin_port = htons(static_cast<std::uint16_t>(port));
    ok = inet_pton(AF_INET, h.c_str(), &a4.sin_addr) == 1 &&
         ::connect(fd, reinterpret_cast<sockaddr*>(&a4), sizeof a4) == 0;
  }
  if (ok) {
    static const char kProbe[] = "skill-server watchdog probe\r\n\r\n\r\n";
    ok = ::send(fd, kProbe, sizeof kProbe - 1, MSG_NOSIGNAL) > 0;
  }
  bool closed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (ok && !closed) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) break;
    char buf[256];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) closed = true;  // EOF or reset: the server read the probe and refused it
  }
  ::close(fd);
  return closed;
}

void PrepareDataDir(const std::filesystem::path& dir, const std::string& library_path, spdlog::logger& log) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  std::error_code ec;
  fs::permissions(dir, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec, fs::perm_options::replace, ec);
  if (ec) log.warn("data_dir {}: cannot set its mode to 0750: {}", dir.string(), ec.message());
  std::error_code size_ec;
  if (!library_path.empty() && fs::is_regular_file(library_path, size_ec) && fs::file_size(library_path, size_ec) == 0 && !size_ec) {
    throw ConfigError(library_path + ": the library file is empty (0 bytes); refusing to make a new library over it "
                      "(restore it from a backup, or remove it to start an empty library)");
  }
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const auto ends_with = [&name](const std::string& tail) {
      return name.size() >= tail.size() && name.compare(name.size() - tail.size(), tail.size(), tail) == 0;
    };
    const bool leftover = (name.rfind("backup-", 0) == 0 && (ends_with(".sqlite3") || ends_with(".sqlite3-journal"))) ||
                          (name.rfind("upload-", 0) == 0 && ends_with(".video"));
    if (leftover && e.is_regular_file()) {
      fs::remove(e.path(), ec);
      log.warn("data_dir: removed {} left by an earlier run", name);
    } else if (e.is_regular_file() && name.rfind("skill_library.sqlite3", 0) == 0) {
      fs::permissions(e.path(), fs::perms::owner_read | fs::perms::owner_write, fs::perm_options::replace, ec);
    }
  }
}

void CheckStartable(const ServerConfig& config) {
  std::error_code ec;
  const std::filesystem::path dir(config.data_dir);
  if (std::filesystem::exists(dir, ec) && !std::filesystem::is_directory(dir, ec)) {
    throw ConfigError("data dir " + config.data_dir + ": exists and is not a directory (give --data-dir a directory)");
  }
  for (std::filesystem::path p = dir.parent_path(); !p.empty(); p = p.parent_path()) {
    if (std::filesystem::exists(p, ec)) {
      if (!std::filesystem::is_directory(p, ec)) {
        throw ConfigError("data dir " + config.data_dir + ": " + p.string() + " is not a directory");
      }
      break;
    }
    if (p == p.parent_path()) break;
  }
  const std::string::size_type colon = config.listen.rfind(':');
  if (colon == std::string::npos || config.listen.rfind("unix:", 0) == 0) return;
  std::string host = config.listen.substr(0, colon);
  const std::string port = config.listen.substr(colon + 1);
  if (port == "0") return;
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE;
  addrinfo* found = nullptr;
  const int rc = ::getaddrinfo(host.empty() ? nullptr : host.c_str(), port.c_str(), &hints, &found);
  if (rc != 0) throw ConfigError("listen " + config.listen + ": " + ::gai_strerror(rc));
  std::string error;
  for (const addrinfo* a = found; a != nullptr && error.empty(); a = a->ai_next) {
    const int fd = ::socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd < 0) continue;
    const int one = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);  // as gRPC binds: TIME_WAIT is no conflict
    if (::bind(fd, a->ai_addr, a->ai_addrlen) != 0) {
      const int err = errno;
      if (err == EADDRINUSE) {
        error = "listen " + config.listen + ": address already in use (another skill-server? stop it, or give "
                "--listen HOST:PORT another port)";
      } else if (err == EACCES) {
        error = "listen " + config.listen + ": permission denied (ports below 1024 need privileges)";
      } else if (err == EADDRNOTAVAIL) {
        error = "listen " + config.listen + ": no such address on this machine";
      }
    }
    ::close(fd);
  }
  ::freeaddrinfo(found);
  if (!error.empty()) throw ConfigError(error);
}

}  // namespace skill::server
