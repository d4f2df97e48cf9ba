// The online side of the client: where the skill server is, the bearer token every call carries, deadlines,
// Ctrl-C cancelling the call in flight, and one way to name a failed call ("NOT_FOUND: skill 'x' not found").
// Used by skillctl's online commands; free of CLI and printing so that other clients (the robot agent) can use it.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "skill/v1/service.grpc.pb.h"

namespace skill::client {

/// Where the server is and how to prove who we are.
struct Connection {
  std::string address;   ///< HOST:PORT, or several replicas: HOST:PORT,HOST:PORT,...
  std::string token;     ///< bearer token; empty sends none (the server answers UNAUTHENTICATED)
  /// TLS: the PEM CA that signed the server's certificate; TLS is on when set. Client certificate and key are
  /// only needed when the server's config asks for them (tls.client_ca_file).
  std::string tls_ca_file;
  std::string tls_cert_file;
  std::string tls_key_file;
};

/// What the command line gave; empty strings mean "not given".
struct ConnectionFlags {
  std::string server;      ///< --server HOST:PORT[,HOST:PORT...]
  std::string token;       ///< --token T
  std::string token_file;  ///< --token-file F (its first line)
  std::string tls_ca_file, tls_cert_file, tls_key_file;
};

/// The environment variable naming the server when --server is not given.
inline constexpr const char* kServerEnv = "SKILL_SERVER";
/// The environment variable holding the token when neither --token nor --token-file is given.
inline constexpr const char* kTokenEnv = "SKILL_TOKEN";

/// The address from --server, else $SKILL_SERVER; empty if neither is set.
std::string ServerAddress(const std::string& server_flag);

/// Resolves the flags against the environment: the address from --server or $SKILL_SERVER, the token from
/// --token, --token-file (first line, surrounding whitespace dropped) or $SKILL_TOKEN, in that order.
/// Throws InputError (client/trajectory_io.h) for: no address at all, an address without ":PORT", --token and
/// --token-file both given, a token file that cannot be read or whose first line is empty, a TLS file that
/// cannot be read, or --tls-cert without --tls-key (or the reverse).
Connection ResolveConnection(const ConnectionFlags& flags);

/// The entries of a comma-separated address list, surrounding whitespace dropped ("a:1, b:2" -> {"a:1", "b:2"}).
std::vector<std::string> ServerAddresses(const std::string& address);

/// The SkillService methods a client may send again after UNAVAILABLE: those service.proto marks with an
/// idempotency_level (the reads, GeneralizeGoals, GenerateTrajectory, PlanTask, UploadDemonstration, the pins, Backup).
std::vector<std::string> RetriedMethods();

/// The channels' gRPC service config: round_robin over every address, and a retry policy (up to 5 attempts,
/// backoff 0.05 s doubling to 1 s, on UNAVAILABLE only) for RetriedMethods() and Health/Check.
const std::string& ServiceConfigJson();

/// A channel to `c.address` (TLS when c.tls_ca_file is set), accepting messages up to 256 MiB (exports of tasks
/// with their observation images exceed gRPC's default of 4 MiB). Connects lazily. Several servers (replicas on
/// one PostgreSQL library): "HOST:PORT,HOST:PORT,..." (host names resolved once, here), or one DNS name with
/// several addresses (resolved by gRPC, again after a failure); calls go round-robin over the servers that are
/// up, and the idempotent ones are retried on another on UNAVAILABLE (ServiceConfigJson). With TLS every server's
/// certificate must name the first entry's host. Throws InputError if a host of a list cannot be resolved.
std::shared_ptr<grpc::Channel> CreateChannel(const Connection& c);

/// The canonical name of a status code, "NOT_FOUND", "PERMISSION_DENIED", ...
const char* StatusCodeName(grpc::StatusCode code);

/// "CODE: message", e.g. "NOT_FOUND: skill 'x' not found"; "CODE" alone when the message is empty.
std::string FormatStatus(const grpc::Status& status);

/// What to do next about a failed call, for the common mistakes: nothing listening at the address, a plaintext
/// client against a TLS server (or the reverse), an unknown host, no token or a refused one, a role that may not
/// make the call. Empty when there is nothing useful to say.
std::string NextStep(const grpc::Status& status, const Connection& c);

/// A call that did not succeed; carries the server's status (or the transport's).
class RpcError : public std::runtime_error {
 public:
  explicit RpcError(grpc::Status status) : std::runtime_error(FormatStatus(status)), status_(std::move(status)) {}
  const grpc::Status& status() const { return status_; }

 private:
  grpc::Status status_;
};

/// Throws RpcError unless `status` is OK.
void CheckStatus(const grpc::Status& status);

/// Reads a whole PlanTask stream into one plan: the header, then the points in order (codec/plan_codec.h
/// knows the points' wire format; their r is the absolute tool yaw). Throws RpcError with the call's status if
/// it failed, or DATA_LOSS if the stream is malformed (no header, points before it, columns of different
/// lengths, another number of points than announced, points outside the header's segments).
v1::Plan ReadPlan(grpc::ClientReaderInterface<v1::PlanChunk>* reader);

/// What a program does about SIGINT and SIGTERM beyond cancelling the call in flight (Session).
struct InterruptPolicy {
  /// Called once, on the first signal, from the session's watcher thread (not from the signal handler), with
  /// the signal's number: a program's notice ("stopping; a second signal exits at once"). May be empty.
  std::function<void(int signal_number)> on_first;
  /// Written to stderr by the handler itself on a second signal, before the process ends. May be empty.
  std::string second_notice;
  /// A second signal ends the process with this exit status (_exit); negative: by the signal's default action.
  int second_exit_code = -1;
};

/// "SIGINT", "SIGTERM" (or "signal N").
std::string SignalName(int signal_number);

/// One client's connection to the server: the stub, and a fresh context per call carrying the token and a
/// deadline. While a Session lives, SIGINT and SIGTERM cancel the call in flight (the latest context made by
/// Context()) instead of killing the process; the call then fails with CANCELLED and interrupted() is true.
/// A second signal restores the default action (a stuck client can still be killed), or does what the
/// session's InterruptPolicy says. One Session at a time. skillctl and robot-agent share it.
class Session {
 public:
  /// Creates the channel (see CreateChannel) and installs the signal handlers.
  explicit Session(Connection connection);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  v1::SkillService::Stub& stub() { return *stub_; }
  const Connection& connection() const { return connection_; }

  /// A context for one call with the bearer token and a deadline `deadline` from now; a signal cancels it.
  /// Throws RpcError(CANCELLED) if a signal already came.
  std::shared_ptr<grpc::ClientContext> Context(std::chrono::milliseconds deadline);

  /// A context like Context()'s that a signal does not cancel, made even after one: for a call that must go out
  /// anyway (robot-agent's execution report after an interrupted motion).
  std::shared_ptr<grpc::ClientContext> UncancelledContext(std::chrono::milliseconds deadline) const;

  /// True once SIGINT or SIGTERM arrived during this session.
  bool interrupted() const;

  /// The first signal's number (SIGINT or SIGTERM); 0 before one arrived.
  int signal_number() const;

  /// Sets what the first and a second signal do besides cancelling (replaces the policy set before).
  void SetInterruptPolicy(InterruptPolicy policy);

 private:
  struct Watcher;
  Connection connection_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SkillService::Stub> stub_;
  std::unique_ptr<Watcher> watcher_;
};

}  // namespace skill::client
