// skill-server: the skill library behind an authenticated gRPC API.
//   skill-server --data-dir DIR --listen HOST:PORT [--config FILE]
//   skill-server migrate [--data-dir DIR | --from FILE] [--config FILE]   (SQLite -> PostgreSQL, issue 20)
// On first start with an empty data directory it creates an operator token in DIR/operator.token (mode 0600).
// Here: the command line, the gRPC server and its watchdog and shutdown; the host-facing checks are host.cc.
#include <malloc.h>
#include <pthread.h>
#include <sys/stat.h>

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
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/spdlog.h>

#include "cli/conventions.h"
#include "cli/logging.h"
#include "core/allocator_tuning.h"
#include "vision/media/media.h"
#include "server/config.h"
#include "server/host.h"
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
    if (!migrate->parsed()) skill::server::CheckStartable(config);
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
    log = std::make_shared<spdlog::logger>("skill-server", skill::server::BufferedStderrSink());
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

  const rlim_t open_files = skill::server::RaiseOpenFileLimit(config.limits.max_open_files);
  try {
    ::umask(077);  // every file and directory the server makes is its user's alone
    const std::string db = skill::storage::SkillLibrary::PathIn(config.data_dir);
    skill::server::PrepareDataDir(config.data_dir, config.storage.engine == "sqlite" ? db : std::string(), *log);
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
    skill::server::BootstrapOperatorToken(library, config.data_dir, *log);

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
        const bool answers = skill::server::ListenerAnswers(host, port, 3000);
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
