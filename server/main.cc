// skill-server: the skill library behind an authenticated gRPC API.
//   skill-server --data-dir DIR --listen HOST:PORT [--config FILE]
// On first start with an empty data directory it creates an operator token in DIR/operator.token (mode 0600).
#include <dlfcn.h>
#include <netdb.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdio>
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
#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/spdlog.h>

#include "cli/conventions.h"
#include "cli/logging.h"
#include "learning/allocator_tuning.h"
#include "media/media.h"
#include "server/config.h"
#include "server/sd_notify.h"
#include "server/service.h"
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
  {
    const mode_t old = ::umask(077);
    std::ofstream f(path, std::ios::trunc);
    f << secret << '\n';
    ::umask(old);
    if (!f) throw ConfigError(path.string() + ": cannot write the operator token");
  }
  std::filesystem::permissions(path, std::filesystem::perms::owner_read | std::filesystem::perms::owner_write,
                               std::filesystem::perm_options::replace);
  library.tokens().Add(secret, info);
  log.warn("created the first operator token in {} (mode 0600): use it to create the other tokens", path.string());
}

// Runs the work gRPC hands to its default executor on the thread that hands it over, at the end of that thread's
// current gRPC work, instead of waking an executor thread. The callback API sends every server stream's OnDone
// there (ServerCallbackWriterImpl::Finish passes inlineable_ondone=false): a futex wake and a sleep per PlanTask
// call, ~10 us of the server's 66-76 us of CPU per plan (bench_server_load). Every OnDone and OnCancel here only
// logs and frees, so they may run inline. This is gRPC's own unthreaded mode, the one it enters around fork() and
// its API fuzzer runs in; the resolver's executor (blocking DNS) keeps its threads. grpc_core::Executor is not in
// gRPC's installed headers, so the function is found by its symbol; without it (another gRPC) the executor keeps
// its threads. Returns whether it is inline. Call after gRPC is initialised (a server built).
bool InlineGrpcDefaultExecutor() {
  using SetThreading = void (*)(bool);
  auto* set = reinterpret_cast<SetThreading>(dlsym(RTLD_DEFAULT, "_ZN9grpc_core8Executor19SetThreadingDefaultEb"));
  if (set == nullptr) return false;
  set(false);
  return true;
}

// Refuses, before anything is created, a data directory that cannot be one and a listen address that is taken:
// gRPC would report a busy port only after the library and its first token exist, and in its own words.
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

}  // namespace

int main(int argc, char** argv) {
  // Block the stop signals before any thread starts, so that every thread inherits the mask and only the
  // waiter below receives them (with sigwait).
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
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
  std::string config_file, data_dir, listen;
  bool allow_insecure = false;
  app.add_option("--config", config_file, "YAML configuration (see deploy/skill-server.yaml)");
  app.add_option("--data-dir", data_dir, "data directory (default ./var)");
  app.add_option("--listen", listen, "HOST:PORT to listen on (default 127.0.0.1:50051; port 0 picks a free one)");
  app.add_flag("--allow-insecure-remote", allow_insecure, "accept plaintext on a non-loopback address");
  skill::cli::AddLogOptions(app, log_options);
  if (const std::optional<int> code = skill::cli::Parse(app, argc, argv)) return *code;

  ServerConfig config;
  try {
    if (!config_file.empty()) config = skill::server::LoadConfig(config_file);
    if (!data_dir.empty()) config.data_dir = data_dir;
    if (!listen.empty()) config.listen = listen;
    if (allow_insecure) config.allow_insecure_remote = true;
    if (!log_options.level.empty()) config.log_level = log_options.level;
    config.Check();
    CheckStartable(config);
  } catch (const ConfigError& e) {
    std::fprintf(stderr, "skill-server: error: %s\n", e.what());
    return 2;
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

  // The image and video module (media/media.h) is opened now, not by the first call that decodes an image: a
  // long-running server pays its ~0.3 s once at start, and a missing module stops it here with the reason.
  try {
    log->info("media module {}", skill::media::ModulePath());
  } catch (const skill::media::MediaError& e) {
    log->error("{}", e.what());
    return 1;
  }

  try {
    std::filesystem::create_directories(config.data_dir);
    const std::string db = skill::storage::SkillLibrary::PathIn(config.data_dir);
    skill::storage::SkillLibrary library(db);
    log->info("start: data_dir={} library={} schema_version={} integrity=ok", config.data_dir, db,
              library.schema_version());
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
    // A second server on a port in use must fail, not share it: gRPC sets SO_REUSEPORT by default, and the kernel
    // would then split the connections between two servers (each with its own caches and tokens).
    builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
    builder.SetMaxReceiveMessageSize(static_cast<int>(config.limits.max_message_bytes));
    builder.SetMaxSendMessageSize(static_cast<int>(config.limits.max_message_bytes));
    builder.RegisterService(&service);
    std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
    if (!server || port == 0) {
      log->error("cannot listen on {} (address in use, or not an address of this machine)", config.listen);
      return 1;
    }
    const bool inline_executor = InlineGrpcDefaultExecutor();
    const std::string host = config.listen.substr(0, config.listen.rfind(':'));
    log->info("listening on {}:{} tls={} learning_threads={} max_message_mb={} grpc_executor={}", host, port,
              config.tls.enabled() ? "on" : "off", config.learning_threads, config.limits.max_message_bytes >> 20,
              inline_executor ? "inline" : "threads");
    log->flush();  // the start-up facts at once
    // The actual port, for tests and scripts that asked for port 0.
    std::printf("listening on %s:%d\n", host.c_str(), port);
    std::fflush(stdout);
    // Readiness for systemd (Type=notify): the port is bound and the library open.
    skill::server::NotifyServiceManager("READY=1\nSTATUS=listening on " + host + ":" + std::to_string(port));

    // SIGINT / SIGTERM (blocked in every thread since the start of main): stop accepting, give calls in
    // flight 5 s, then stop.
    std::thread waiter([&] {
      int sig = 0;
      sigwait(&signals, &sig);
      log->info("signal {}: shutting down", sig);
      skill::server::NotifyServiceManager("STOPPING=1");
      server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
    });
    server->Wait();
    waiter.join();
    log->info("stopped");
    log->flush();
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
