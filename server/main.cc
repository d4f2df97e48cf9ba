// skill-server: the skill library behind an authenticated gRPC API.
//   skill-server --data-dir DIR --listen HOST:PORT [--config FILE]
//   skill-server migrate [--data-dir DIR | --from FILE] [--config FILE]   (SQLite -> PostgreSQL, issue 20)
// On first start with an empty data directory it creates an operator token in DIR/operator.token (mode 0600).
#include <netdb.h>
#include <fcntl.h>
#include <malloc.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <arpa/inet.h>
#include <unistd.h>

#include <atomic>
#include <condition_variable>
#include <csignal>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include <CLI/CLI.hpp>
#include <absl/synchronization/mutex.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/resource_quota.h>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/spdlog.h>

#include "cli/conventions.h"
#include "cli/logging.h"
#include "core/allocator_tuning.h"
#include "vision/media/media.h"
#include "server/config.h"
#include "server/metrics.h"
#include "server/metrics_endpoint.h"
#include "server/metrics_interceptor.h"
#include "server/restore.h"
#include "server/sd_notify.h"
#include "server/service.h"
#include "storage/database.h"
#include "storage/error.h"

namespace {

using skill::server::ConfigError;
using skill::server::ServerConfig;

std::string ReadFileText(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw ConfigError(path + ": cannot open");
  return std::string((std::istreambuf_iterator<char>(f)), {});
}

// stderr through a stdio buffer of its own. spdlog's stderr sink flushes every line: one write(2) per call, made
// while holding the sink's lock, which 16 concurrent calls then queue on. Here a line is copied into the buffer and
// the logger's policy flushes it (main: at once from warnings up, else within a second).
class BufferedStderrSink final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  BufferedStderrSink() {
    const int fd = ::dup(STDERR_FILENO);
    file_ = fd >= 0 ? ::fdopen(fd, "w") : nullptr;
    if (file_ == nullptr) {
      if (fd >= 0) ::close(fd);
      file_ = stderr;  // unbuffered, but still the log
      return;
    }
    std::setvbuf(file_, nullptr, _IOFBF, 1 << 16);
  }
  ~BufferedStderrSink() override {
    std::fflush(file_);
    if (file_ != stderr) std::fclose(file_);
  }
  BufferedStderrSink(const BufferedStderrSink&) = delete;
  BufferedStderrSink& operator=(const BufferedStderrSink&) = delete;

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

// The first operator token, written where only the server's user can read it.
void BootstrapOperatorToken(skill::storage::SkillLibrary& library, const std::filesystem::path& dir,
                            spdlog::logger& log) {
  if (!library.tokens().List().empty()) return;
  const std::string secret = skill::server::NewTokenSecret();
  skill::v1::TokenInfo info;
  info.set_id("operator-bootstrap");
  info.set_role(skill::v1::ROLE_OPERATOR);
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
  } catch (const skill::storage::StorageError& e) {
    // Replicas starting at once on one empty PostgreSQL library: another one stored the first token.
    if (e.code() != skill::storage::ErrorCode::kAlreadyExists) throw;
    ::unlink(path.c_str());
    log.info("the first operator token was created by another replica of this library");
    return;
  }
  log.warn("created the first operator token in {} (mode 0600): use it to create the other tokens", path.string());
}

// Raises the soft limit of open files (to `wanted`, or to the hard limit when 0): every connection costs one, and
// gRPC 1.51's listener stops accepting for good once accept() has failed with EMFILE. Returns the soft limit now.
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

// One probe of the listener: a new TCP connection that sends bytes no handshake accepts. A listening server
// accepts it and closes it (HTTP/2's preface or TLS's record check fails) within the timeout; a dead listener
// leaves it in the kernel's backlog, unread. True if the server closed it.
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

// The data directory as only the server's user (and its group, reading) may use it: 0750, the library, its WAL,
// backups and uploads 0600 (the process's umask 077 makes every new file so). Copies a crash left behind (a
// backup being streamed, an uploaded video being read) are removed. Throws ConfigError for a zero-length library
// file: SQLite would silently make a new, empty library of it (and a new operator token), hiding the loss.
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

// Refuses, before anything is created, a data directory that cannot be one and a listen address that is taken:
// gRPC would report a busy port only after the library and its first token exist, and in its own words.
// `skill-server migrate` (issue 20): the SQLite library `from` (default DATA_DIR/skill_library.sqlite3) copied into
// the PostgreSQL library of storage.dsn / SKILL_STORAGE_DSN, then verified record by record (storage::CopyLibrary).
// The exit status: 0 copied and verified, 1 a storage error (unreachable, not empty, a mismatch), 2 a usage error.
int Migrate(const ServerConfig& config, std::string from) {
  if (from.empty()) from = skill::storage::SkillLibrary::PathIn(config.data_dir);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(from, ec)) {
    std::fprintf(stderr, "skill-server migrate: error: %s: no SQLite library there (give --from FILE or --data-dir)\n",
                 from.c_str());
    return 2;
  }
  try {
    // The source is opened as the server opens it: checked (integrity_check), migrated to this build's schema.
    skill::storage::SqliteDatabase source(from);
    const std::unique_ptr<skill::storage::Database> destination = skill::storage::OpenPostgres(config.storage.dsn);
    std::printf("copying %s (schema version %d) into PostgreSQL (%s%s)\n", from.c_str(), source.schema_version(),
                destination->location().c_str(), config.storage.dsn_from_environment ? ", from SKILL_STORAGE_DSN" : "");
    std::fflush(stdout);
    const skill::storage::CopyReport report = skill::storage::CopyLibrary(source, *destination);
    for (const auto& [table, rows] : report.tables) std::printf("  %-18s %ld\n", table.c_str(), rows);
    std::printf("copied and verified record by record: %ld rows\n", report.rows);
    return 0;
  } catch (const skill::storage::StorageError& e) {
    std::fprintf(stderr, "skill-server migrate: error: %s\n", e.what());
    return 1;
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

// The gauges of the metrics endpoint, read at each scrape.
void RegisterGauges(skill::server::SkillServiceImpl& service, skill::storage::SkillLibrary& library,
                    const ServerConfig& config) {
  skill::server::Metrics& m = skill::server::Metrics::Global();
  for (skill::server::WorkerPool* pool : {&service.learning_pool(), &service.compute_pool()}) {
    const std::string labels = std::string("queue=\"") + pool->name() + "\"";
    m.AddGauge("skill_server_queue_depth", "Jobs waiting in a worker pool's queue (not yet running).", labels,
               [pool] { return static_cast<double>(pool->queued()); });
    m.AddGauge("skill_server_queue_capacity", "Jobs a worker pool's queue holds before it refuses (0: unbounded).",
               labels, [pool] { return static_cast<double>(pool->max_queued()); });
    m.AddGauge("skill_server_queue_workers", "Threads of a worker pool.", labels,
               [pool] { return static_cast<double>(pool->threads()); });
  }
  skill::server::ModelCache& models = service.models();
  m.AddGauge("skill_server_model_cache_bytes", "Bytes charged by the decoded skills, tasks and rollouts kept.", "",
             [&models] { return static_cast<double>(models.stats().bytes); });
  m.AddGauge("skill_server_model_cache_budget_bytes", "The model cache's budget (limits.model_cache_mb).", "",
             [&models] { return static_cast<double>(models.stats().budget_bytes); });
  m.AddGauge("skill_server_model_cache_entries", "Models kept in the cache, by kind.", "kind=\"skill\"",
             [&models] { return static_cast<double>(models.stats().skills); });
  m.AddGauge("skill_server_model_cache_entries", "Models kept in the cache, by kind.", "kind=\"task\"",
             [&models] { return static_cast<double>(models.stats().tasks); });
  m.AddGauge("skill_server_model_cache_entries", "Models kept in the cache, by kind.", "kind=\"rollouts\"",
             [&models] { return static_cast<double>(models.stats().rollouts); });
  m.AddGauge("skill_server_model_cache_hits", "Model cache hits since start (a counter, read as a gauge).", "",
             [&models] { return static_cast<double>(models.stats().hits); });
  m.AddGauge("skill_server_model_cache_misses", "Model cache misses since start (a counter, read as a gauge).", "",
             [&models] { return static_cast<double>(models.stats().misses); });
  if (library.engine() == skill::storage::Engine::kSqlite) {
    const std::string db = library.path();
    m.AddGauge("skill_server_library_bytes", "Bytes of the SQLite library on disk: the file and its write-ahead log.", "",
               [db] {
                 std::error_code ec;
                 double bytes = 0.0;
                 for (const char* suffix : {"", "-wal"}) {
                   const auto size = std::filesystem::file_size(db + suffix, ec);
                   if (!ec) bytes += static_cast<double>(size);
                 }
                 return bytes;
               });
  }
  m.AddGauge("process_resident_memory_bytes", "Resident memory size in bytes.", "",
             [] { return skill::server::ResidentBytes(); });
  const double start = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  m.AddGauge("process_start_time_seconds", "Start time of the process since the Unix epoch, seconds.", "",
             [start] { return start; });
  m.AddGauge("skill_server_max_message_bytes", "The largest gRPC message received (limits.max_message_mb).", "",
             [&config] { return static_cast<double>(config.limits.max_message_bytes); });
}

}  // namespace

int main(int argc, char** argv) {
  // Block the stop signals before any thread starts, so that every thread inherits the mask and only the
  // waiter below receives them (with sigwait).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGUSR2);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  skill::learning::TuneAllocatorForVision();  // SIFT's pyramids stay on the heap between images
  // Debian builds Abseil with its debug checks on: every absl::Mutex operation in gRPC then also updated a global
  // lock-order graph (~3% of a plan's CPU, and a global lock shared by every thread). gRPC's locking is not ours to
  // debug here.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  CLI::App app{"skill-server: the skill library behind an authenticated gRPC API"};
  skill::cli::Prepare(app, "skill-server");
  skill::cli::LogOptions log_options;
  std::string config_file, data_dir, listen, storage_engine;
  bool allow_insecure = false;
  app.add_option("--config", config_file, "YAML configuration (see deploy/skill-server.yaml)");
  app.add_option("--data-dir", data_dir, "data directory (default ./var)");
  app.add_option("--listen", listen, "HOST:PORT to listen on (default 127.0.0.1:50051; port 0 picks a free one)");
  app.add_flag("--allow-insecure-remote", allow_insecure, "accept plaintext on a non-loopback address");
  app.add_option("--storage-engine", storage_engine,
                 "sqlite (default: DATA_DIR/skill_library.sqlite3) or postgres (storage.dsn in the config, or the "
                 "environment variable SKILL_STORAGE_DSN)");
  std::string metrics_listen;
  app.add_option("--metrics-listen", metrics_listen,
                 "HOST:PORT of the Prometheus metrics endpoint (GET /metrics; loopback; default: off, or metrics.listen "
                 "in the config)");
  skill::cli::AddLogOptions(app, log_options);
  std::string migrate_from;
  CLI::App* migrate = app.add_subcommand(
      "migrate", "copy a SQLite library into the PostgreSQL library of storage.dsn (or SKILL_STORAGE_DSN), which must "
                 "be empty, and verify it record by record");
  migrate->add_option("--from", migrate_from, "the SQLite library file (default: DATA_DIR/skill_library.sqlite3)");
  migrate->fallthrough();  // --config, --data-dir after the command name too
  skill::server::RestoreOptions restore_options;
  CLI::App* restore = skill::server::AddRestoreCommand(app, restore_options);
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;

  ServerConfig config;
  try {
    if (!config_file.empty()) config = skill::server::LoadConfig(config_file);
    if (!data_dir.empty()) config.data_dir = data_dir;
    if (!listen.empty()) config.listen = listen;
    if (allow_insecure) config.allow_insecure_remote = true;
    if (!storage_engine.empty()) config.storage.engine = storage_engine;
    config.storage.ApplyEnvironment();
    if (!log_options.level.empty()) config.log_level = log_options.level;
    if (migrate->parsed()) config.storage.engine = "postgres";  // the destination: Check asks for its dsn
    if (!metrics_listen.empty()) config.metrics_listen = metrics_listen;
    if (restore->parsed()) return skill::server::RunRestore(restore_options, config.data_dir);
    config.Check();
    if (!migrate->parsed()) CheckStartable(config);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "skill-server: error: %s\n", e.what());
    return 2;
  }
  if (migrate->parsed()) return Migrate(config, migrate_from);

  // The metrics endpoint's port is bound now, before anything is created, so that a busy one is refused as the
  // listen address is.
  std::unique_ptr<skill::server::MetricsEndpoint> metrics_endpoint;
  if (!config.metrics_listen.empty()) {
    try {
      metrics_endpoint =
          std::make_unique<skill::server::MetricsEndpoint>(config.metrics_listen, skill::server::Metrics::Global());
    } catch (const ConfigError& e) {
      std::fprintf(stderr, "skill-server: error: %s\n", e.what());
      return 2;
    }
  }

  // One line per call: buffered, flushed at once from warnings up and otherwise every second (so an info line of
  // the last second can be lost if the process is killed; a refused or failed call's line never is).
  std::shared_ptr<spdlog::logger> log;
  if (config.log_file.empty()) {
    log = std::make_shared<spdlog::logger>("skill-server", std::make_shared<BufferedStderrSink>());
    spdlog::register_logger(log);
  } else {
    log = spdlog::basic_logger_mt("skill-server", config.log_file);
  }
  skill::cli::ApplyLogOptions(*log, log_options, config.log_level);
  log->flush_on(spdlog::level::warn);
  spdlog::flush_every(std::chrono::seconds(1));

  // The image and video module (vision/media/media.h) is opened now, not by the first call that decodes an image: a
  // long-running server pays its ~0.3 s once at start, and a missing module stops it here with the reason.
  try {
    log->info("media module {}", skill::media::ModulePath());
  } catch (const skill::media::MediaError& e) {
    log->error("{}", e.what());
    return 1;
  }

  const rlim_t open_files = RaiseOpenFileLimit(config.limits.max_open_files);
  try {
    ::umask(077);  // every file and directory the server makes is its user's alone
    const std::string db = skill::storage::SkillLibrary::PathIn(config.data_dir);
    PrepareDataDir(config.data_dir, config.storage.engine == "sqlite" ? db : std::string(), *log);
    skill::server::HoldDataDirLock(config.data_dir);  // skill-server restore refuses to run under a server
    // The library: the SQLite file in the data directory, or the PostgreSQL database the replicas share (its
    // location is logged without the password).
    std::unique_ptr<skill::storage::SkillLibrary> owned_library =
        config.storage.engine == "postgres"
            ? std::make_unique<skill::storage::SkillLibrary>(skill::storage::OpenPostgres(config.storage.dsn))
            : std::make_unique<skill::storage::SkillLibrary>(db);
    skill::storage::SkillLibrary& library = *owned_library;
    if (library.engine() == skill::storage::Engine::kPostgres) {
      log->info("start: data_dir={} library=postgres ({}{}) schema_version={}", config.data_dir, library.path(),
                config.storage.dsn_from_environment ? ", from SKILL_STORAGE_DSN" : "", library.schema_version());
    } else {
      log->info("start: data_dir={} library={} schema_version={} integrity=ok", config.data_dir, db,
                library.schema_version());
    }
    BootstrapOperatorToken(library, config.data_dir, *log);

    skill::server::SkillServiceImpl service(library, config, log);
    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder builder;
    std::shared_ptr<grpc::ServerCredentials> credentials;
    if (config.tls.enabled()) {
      grpc::SslServerCredentialsOptions ssl;
      ssl.pem_key_cert_pairs.push_back({ReadFileText(config.tls.key_file), ReadFileText(config.tls.cert_file)});
      if (!config.tls.client_ca_file.empty()) {
        ssl.pem_root_certs = ReadFileText(config.tls.client_ca_file);
        ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
      }
      credentials = grpc::SslServerCredentials(ssl);
    } else {
      credentials = grpc::InsecureServerCredentials();
    }
    int port = 0;
    builder.AddListeningPort(config.listen, credentials, &port);
    // Connections bounded (README, "Limits"): calls per connection, idle and age, the handshake, keepalive, and
    // the memory of all of them.
    const skill::server::Limits& limits = config.limits;
    builder.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, limits.max_concurrent_streams);
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_IDLE_MS, limits.max_connection_idle_s * 1000);
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_MS, limits.max_connection_age_s * 1000);
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS, 60 * 1000);
    builder.AddChannelArgument(GRPC_ARG_SERVER_HANDSHAKE_TIMEOUT_MS, limits.handshake_timeout_s * 1000);
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, limits.keepalive_s * 1000);
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 20 * 1000);
    grpc::ResourceQuota quota("skill-server");
    quota.Resize(static_cast<std::size_t>(limits.max_memory_mb) << 20);
    builder.SetResourceQuota(quota);
    // A second server on a port in use must fail, not share it: gRPC sets SO_REUSEPORT by default, and the kernel
    // would then split the connections between two servers (each with its own caches and tokens).
    builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
    builder.SetMaxReceiveMessageSize(static_cast<int>(config.limits.max_message_bytes));
    builder.SetMaxSendMessageSize(static_cast<int>(config.limits.max_message_bytes));
    builder.RegisterService(&service);
    // The methods read after their token (server/read_after_authorizing.h).
    builder.RegisterCallbackGenericService(service.token_first_service());
    // Every call counted for the metrics endpoint (only when it is on: otherwise no interceptor runs).
    if (metrics_endpoint) builder.experimental().SetInterceptorCreators(skill::server::CallMetricsInterceptors());
    std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
    if (!server || port == 0) {
      log->error("cannot listen on {} (address in use, or not an address of this machine)", config.listen);
      return 1;
    }
    const std::string host = config.listen.substr(0, config.listen.rfind(':'));
    log->info("listening on {}:{} tls={} learning_threads={} max_message_mb={} open_files={} "
              "max_concurrent_streams={} max_connection_idle_s={} watchdog_s={}",
              host, port, config.tls.enabled() ? "on" : "off", config.learning_threads,
              config.limits.max_message_bytes >> 20,
              static_cast<unsigned long long>(open_files), limits.max_concurrent_streams, limits.max_connection_idle_s,
              limits.watchdog_s);
    log->flush();  // the start-up facts at once
    // The actual port, for tests and scripts that asked for port 0.
    std::printf("listening on %s:%d\n", host.c_str(), port);
    if (metrics_endpoint) {
      RegisterGauges(service, library, config);
      metrics_endpoint->Start();
      log->info("metrics on http://{}:{}/metrics", metrics_endpoint->host(), metrics_endpoint->port());
      std::printf("metrics on %s:%d\n", metrics_endpoint->host().c_str(), metrics_endpoint->port());
    }
    std::fflush(stdout);
    // Readiness for systemd (Type=notify): the port is bound and the library open.
    skill::server::NotifyServiceManager("READY=1\nSTATUS=listening on " + host + ":" + std::to_string(port));

    // The watchdog: a listener that stops accepting (gRPC 1.51 after fd exhaustion) is noticed, reported as
    // NOT_SERVING on the connections still open, logged, and the process exits 3 for the service manager to
    // restart it.
    std::mutex stop_mutex;
    std::condition_variable stop_cv;
    bool stopping = false;
    std::atomic<bool> listener_dead{false};
    std::thread watchdog([&] {
      int failures = 0;
      std::uint64_t calls_at_trim = 0, calls_last = 0;
      int idle_periods = 0;
      std::unique_lock<std::mutex> lock(stop_mutex);
      while (!stop_cv.wait_for(lock, std::chrono::seconds(limits.watchdog_s), [&] { return stopping; })) {
        lock.unlock();
        const bool answers = ListenerAnswers(host, port, 3000);
        // Memory back to the kernel after a burst: once no call has ended for two watchdog periods after some did.
        // (Between images, TuneAllocatorForVision keeps SIFT's pyramids on the heap; an idle server need not.)
        const std::uint64_t calls = skill::server::CallsDone();
        if (calls != calls_at_trim && calls == calls_last) {
          if (++idle_periods >= 2) {
            malloc_trim(0);
            calls_at_trim = calls;
            idle_periods = 0;
          }
        } else {
          idle_periods = 0;
        }
        calls_last = calls;
        lock.lock();
        if (stopping) break;
        failures = answers ? 0 : failures + 1;
        if (!answers) log->warn("watchdog: the listener on {}:{} did not answer a probe ({} in a row)", host, port, failures);
        if (failures >= 3) {
          listener_dead = true;
          server->GetHealthCheckService()->SetServingStatus(false);
          log->error("watchdog: the listener on {}:{} has stopped accepting connections: health NOT_SERVING, exiting "
                     "with status 3 for the service manager to restart the server", host, port);
          log->flush();
          lock.unlock();
          server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
          return;
        }
      }
    });

    // SIGINT / SIGTERM (blocked in every thread since the start of main): stop accepting, give calls in
    // flight 5 s, then stop.
    std::thread waiter([&] {
      int sig = 0;
      sigwait(&signals, &sig);
      if (sig == SIGUSR2) return;  // main's wake-up after a watchdog stop
      {
        std::lock_guard<std::mutex> lock(stop_mutex);
        stopping = true;  // the watchdog stops probing
      }
      stop_cv.notify_all();
      log->info("signal {}: shutting down (calls in flight get 5 s, the process ends within 10 s)", sig);
      skill::server::NotifyServiceManager("STOPPING=1");
      // The hard stop: work that does not end within the grace period (a long learning run; calls cancelled at 5 s
      // stop at their next check) must not keep the service manager waiting. Every acknowledged write is already
      // durable (synchronous=FULL), so exiting here is as safe as a SIGKILL.
      std::thread([log] {
        std::this_thread::sleep_for(std::chrono::seconds(10));
        log->error("calls did not finish within 10 s of the stop signal: exiting now");
        log->flush();
        std::_Exit(1);
      }).detach();
      server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
    });
    server->Wait();
    {
      std::lock_guard<std::mutex> lock(stop_mutex);
      stopping = true;
    }
    stop_cv.notify_all();
    watchdog.join();
    if (listener_dead) pthread_kill(waiter.native_handle(), SIGUSR2);
    waiter.join();
    if (metrics_endpoint) {
      metrics_endpoint->Stop();  // before the service and the library its gauges read
      skill::server::Metrics::Global().ClearGauges();
    }
    log->info("stopped");
    log->flush();
    if (listener_dead) return 3;
  } catch (const skill::storage::StorageError& e) {
    log->error("storage: {}", e.what());
    return 1;
  } catch (const ConfigError& e) {
    log->error("{}", e.what());
    return 2;
  } catch (const std::filesystem::filesystem_error& e) {
    log->error("data dir {}: {}", config.data_dir, e.what());
    return 1;
  }
  return 0;
}
