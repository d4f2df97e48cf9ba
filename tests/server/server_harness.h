// Starts the real skill-server process on 127.0.0.1 with a free port and a temporary data directory, and
// gives tests stubs that carry a token. Stops it (SIGTERM, then SIGKILL) on destruction. On a PostgreSQL run of
// the tests (SKILL_TEST_POSTGRES_DSN_FILE, ctest's `postgres` fixture) the server's library is a schema of its own
// in the test cluster, made on the data directory's first start and named in DATA_DIR/postgres.dsn, so that a
// restart on the same directory finds the same library.
#pragma once

#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <libpq-fe.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "skill/v1/service.grpc.pb.h"

namespace skill::testing {

/// The test cluster's connection string on a PostgreSQL run of the tests, else "".
inline std::string TestPostgresDsn() {
  const char* file = std::getenv("SKILL_TEST_POSTGRES_DSN_FILE");
  if (file == nullptr || *file == '\0') return "";
  std::ifstream in(file);
  std::string dsn;
  std::getline(in, dsn);
  if (dsn.empty()) throw std::runtime_error(std::string("SKILL_TEST_POSTGRES_DSN_FILE=") + file + " is empty");
  return dsn;
}

inline bool OnPostgres() { return !TestPostgresDsn().empty(); }

/// The connection string of `data_dir`'s library on a PostgreSQL run: read from DATA_DIR/postgres.dsn, or a new
/// schema made and written there.
inline std::string LibraryDsnFor(const std::filesystem::path& data_dir) {
  const std::filesystem::path marker = data_dir / "postgres.dsn";
  {
    std::ifstream in(marker);
    std::string dsn;
    if (std::getline(in, dsn) && !dsn.empty()) return dsn;
  }
  static std::atomic<int> counter{0};
  const std::string schema = "s_" + std::to_string(::getpid()) + "_" + std::to_string(++counter) + "_" +
                             std::to_string(std::chrono::steady_clock::now().time_since_epoch().count() % 1000000007);
  const std::string cluster = TestPostgresDsn();
  PGconn* conn = PQconnectdb(cluster.c_str());
  if (PQstatus(conn) != CONNECTION_OK) {
    const std::string why = PQerrorMessage(conn);
    PQfinish(conn);
    throw std::runtime_error("cannot reach the test cluster: " + why);
  }
  PGresult* r = PQexec(conn, ("CREATE SCHEMA " + schema).c_str());
  const bool ok = PQresultStatus(r) == PGRES_COMMAND_OK;
  const std::string why = PQerrorMessage(conn);
  PQclear(r);
  PQfinish(conn);
  if (!ok) throw std::runtime_error("CREATE SCHEMA " + schema + ": " + why);
  const std::string dsn = cluster + " options='-c search_path=" + schema + "'";
  std::filesystem::create_directories(data_dir);
  std::ofstream(marker) << dsn << "\n";
  return dsn;
}

class ServerProcess {
 public:
  /// Starts skill-server with `data_dir` (created if needed; reused if it exists, for restarts). Waits until it
  /// prints its port and answers a health check.
  explicit ServerProcess(std::filesystem::path data_dir, std::string extra_args = "",
                         std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials())
      : data_dir_(std::move(data_dir)), extra_args_(std::move(extra_args)), credentials_(std::move(credentials)) {
    Start();
  }
  ~ServerProcess() { Stop(); }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  void Start() {
    std::filesystem::create_directories(data_dir_);
    const std::filesystem::path out = data_dir_ / "server.stdout";
    std::filesystem::remove(out);
    // Prepared before fork: the child only calls putenv and exec.
    std::string storage_args;
    std::string dsn_variable = "SKILL_STORAGE_DSN=";
    // A test that names an engine itself (a SQLite reference server on a PostgreSQL run) gets that one.
    if (OnPostgres() && extra_args_.find("--storage-engine") == std::string::npos) {
      storage_args = " --storage-engine postgres";
      dsn_variable += LibraryDsnFor(data_dir_);
    }
    const std::string binary = std::string(SKILL_BINARY_DIR) + "/server/skill-server";
    const std::string cmd = "exec " + binary + " --data-dir " + data_dir_.string() + " --listen 127.0.0.1:0" +
                            storage_args + " " + extra_args_ + " >" + out.string() + " 2>>" +
                            (data_dir_ / "server.log").string();
    pid_ = fork();
    if (pid_ == 0) {
      if (!storage_args.empty()) ::putenv(dsn_variable.data());
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      std::ifstream f(out);
      std::string word, address;
      if (f >> word >> word >> address && address.find(':') != std::string::npos) {
        address_ = address;
        break;
      }
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        throw std::runtime_error("skill-server exited at start; see " + (data_dir_ / "server.log").string());
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (address_.empty()) throw std::runtime_error("skill-server did not report its port within 20 s");
    channel_ = grpc::CreateChannel(address_, credentials_);
    if (!channel_->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(10))) {
      throw std::runtime_error("cannot connect to skill-server at " + address_);
    }
    std::ifstream token(data_dir_ / "operator.token");
    token >> operator_token_;
  }

  /// SIGTERM and wait (SIGKILL after 10 s).
  void Stop() { Signal(SIGTERM); }
  /// SIGKILL and wait: a crash.
  void Kill() { Signal(SIGKILL); }

  /// Waits up to `timeout` for the process to exit by itself; its exit status (128 + signal if killed), or -1 if it
  /// still runs.
  int WaitExit(std::chrono::milliseconds timeout) {
    if (pid_ <= 0) return exit_status_;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    int status = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        channel_.reset();
        exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        return exit_status_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }
  pid_t pid() const { return pid_; }

  bool Healthy() const {
    auto stub = grpc::health::v1::Health::NewStub(channel_);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    return stub->Check(&ctx, req, &resp).ok() && resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
  }

  const std::string& address() const { return address_; }
  const std::string& operator_token() const { return operator_token_; }
  const std::filesystem::path& data_dir() const { return data_dir_; }
  std::shared_ptr<grpc::Channel> channel() const { return channel_; }
  std::unique_ptr<v1::SkillService::Stub> Stub() const { return v1::SkillService::NewStub(channel_); }

 private:
  void Signal(int sig) {
    if (pid_ <= 0) return;
    channel_.reset();  // an open connection would hold the server's graceful shutdown to its deadline
    kill(pid_, sig);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    int status = 0;
    while (waitpid(pid_, &status, WNOHANG) == 0) {
      if (std::chrono::steady_clock::now() > deadline) {
        kill(pid_, SIGKILL);
        waitpid(pid_, &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    pid_ = -1;
    channel_.reset();
    address_.clear();
  }

  std::filesystem::path data_dir_;
  std::string extra_args_;
  std::shared_ptr<grpc::ChannelCredentials> credentials_;
  pid_t pid_ = -1;
  int exit_status_ = -1;
  std::string address_;
  std::string operator_token_;
  std::shared_ptr<grpc::Channel> channel_;
};

/// A client context carrying `token` as a bearer token, with a deadline.
inline std::unique_ptr<grpc::ClientContext> Authorized(const std::string& token, int deadline_s = 60) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  if (!token.empty()) ctx->AddMetadata("authorization", "Bearer " + token);
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(deadline_s));
  return ctx;
}

/// A fresh temporary directory for one test, removed by the caller.
inline std::filesystem::path TempDir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("skill_server_test_" + std::to_string(::getpid()) + "_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace skill::testing
