#include "client/skill_client.h"

#include "codec/status_names.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>
#include <utility>
#include <vector>

#include <google/protobuf/descriptor.h>

#include "client/trajectory_io.h"
#include "core/error.h"
#include "codec/plan_codec.h"

namespace skill::client {
namespace {

std::string ReadWhole(const std::string& path, const std::string& flag) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(flag + ": " + path + ": cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw InputError(flag + ": " + path + ": read error");
  return s.str();
}

std::string Trim(const std::string& s) {
  const char* kSpace = " \t\r\n";
  const std::size_t a = s.find_first_not_of(kSpace);
  if (a == std::string::npos) return "";
  return s.substr(a, s.find_last_not_of(kSpace) - a + 1);
}

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? std::string(v) : std::string();
}

// The signal handler's only link to the session: async-signal-safe state (lock-free atomics, a pipe, and the
// second signal's notice in a fixed buffer written before the handler is installed or while it is idle).
std::atomic<bool> g_interrupted{false};
std::atomic<int> g_signal_number{0};
std::atomic<int> g_signal_pipe{-1};
std::atomic<int> g_second_exit_code{-1};
constexpr std::size_t kNoticeCapacity = 512;
char g_second_notice[kNoticeCapacity] = {};
std::atomic<std::size_t> g_second_notice_size{0};

extern "C" void OnInterrupt(int signal_number) {
  if (g_interrupted.exchange(true)) {
    // A second signal: the user means it. Say so if asked, then end as asked or die the ordinary way.
    const std::size_t n = g_second_notice_size.load();
    if (n > 0) {
      const ssize_t ignored = ::write(STDERR_FILENO, g_second_notice, n);
      (void)ignored;
    }
    const int code = g_second_exit_code.load();
    if (code >= 0) ::_exit(code);
    ::signal(signal_number, SIG_DFL);
    ::raise(signal_number);
    return;
  }
  g_signal_number = signal_number;
  const int fd = g_signal_pipe.load();
  if (fd >= 0) {
    const char c = 'i';
    const ssize_t ignored = ::write(fd, &c, 1);
    (void)ignored;
  }
}

}  // namespace

std::string ServerAddress(const std::string& server_flag) {
  return !server_flag.empty() ? server_flag : Env(kServerEnv);
}

Connection ResolveConnection(const ConnectionFlags& flags) {
  Connection c;
  c.address = ServerAddress(flags.server);
  if (c.address.empty()) {
    throw InputError(std::string("no server: give --server HOST:PORT or set ") + kServerEnv);
  }
  // Several servers (replicas) are a comma-separated list, each entry HOST:PORT.
  for (const std::string& entry : ServerAddresses(c.address)) {
    if (entry.empty()) {
      throw InputError("--server: '" + c.address + "' has an empty entry, expected HOST:PORT[,HOST:PORT...]");
    }
    for (const char* scheme : {"http://", "https://", "grpc://", "grpcs://"}) {
      if (entry.rfind(scheme, 0) == 0) {
        throw InputError("--server: '" + entry + "': give HOST:PORT without '" + scheme +
                         "' (gRPC is not HTTP/1; for TLS add --tls-ca CA.pem)");
      }
    }
    const std::size_t colon = entry.rfind(':');
    if (colon == std::string::npos || colon + 1 == entry.size() || entry.back() == ']') {
      throw InputError("--server: '" + entry + "' has no port, expected HOST:PORT");
    }
  }
  if (!flags.token.empty() && !flags.token_file.empty()) {
    throw InputError("--token and --token-file: give one of them");
  }
  if (!flags.token.empty()) {
    c.token = flags.token;
  } else if (!flags.token_file.empty()) {
    std::ifstream f(flags.token_file);
    if (!f) throw InputError("--token-file: " + flags.token_file + ": cannot open");
    std::string line;
    std::getline(f, line);
    c.token = Trim(line);
    if (c.token.empty()) throw InputError("--token-file: " + flags.token_file + ": the first line is empty");
  } else {
    c.token = Trim(Env(kTokenEnv));
  }
  if (flags.tls_cert_file.empty() != flags.tls_key_file.empty()) {
    throw InputError("--tls-cert and --tls-key: give both or neither");
  }
  if (!flags.tls_cert_file.empty() && flags.tls_ca_file.empty()) {
    throw InputError("--tls-cert: needs --tls-ca (the CA of the server's certificate)");
  }
  c.tls_ca_file = flags.tls_ca_file;
  c.tls_cert_file = flags.tls_cert_file;
  c.tls_key_file = flags.tls_key_file;
  // Read them now, so that a wrong path is a local error and not a failed handshake later.
  if (!c.tls_ca_file.empty()) ReadWhole(c.tls_ca_file, "--tls-ca");
  if (!c.tls_cert_file.empty()) ReadWhole(c.tls_cert_file, "--tls-cert");
  if (!c.tls_key_file.empty()) ReadWhole(c.tls_key_file, "--tls-key");
  return c;
}

std::vector<std::string> ServerAddresses(const std::string& address) {
  std::vector<std::string> out;
  std::size_t from = 0;
  for (;;) {
    const std::size_t comma = address.find(',', from);
    out.push_back(Trim(address.substr(from, comma == std::string::npos ? std::string::npos : comma - from)));
    if (comma == std::string::npos) break;
    from = comma + 1;
  }
  return out;
}

std::vector<std::string> RetriedMethods() {
  // The service's own list (issue 20): the methods service.proto marks with an idempotency_level, NO_SIDE_EFFECTS
  // (reads, plans and goals computed from what is stored, Backup) or IDEMPOTENT (uploads, stored once by content;
  // pins; PlanTask, whose retry may leave the first attempt's plan record unreferenced, never a second answer).
  // The Python client reads the same options, so the two cannot drift apart.
  const auto* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(v1::SkillService::service_full_name());
  SKILL_INTERNAL_UNLESS(service != nullptr, "skill.v1.SkillService is not in the generated descriptor pool");
  std::vector<std::string> names;
  for (int i = 0; i < service->method_count(); ++i) {
    const auto* method = service->method(i);
    if (method->options().idempotency_level() != google::protobuf::MethodOptions::IDEMPOTENCY_UNKNOWN) {
      names.push_back(method->name());
    }
  }
  return names;
}

const std::string& ServiceConfigJson() {
  // gRPC retries at most 5 attempts; UNAVAILABLE is the only code retried: nothing listens, the replica died during
  // the call, or the replica's database is away (storage's kUnavailable).
  static const std::string json = [] {
    std::string names;
    for (const std::string& method : RetriedMethods()) {
      if (!names.empty()) names += ",";
      names += R"({"service":"skill.v1.SkillService","method":")" + method + "\"}";
    }
    names += R"(,{"service":"grpc.health.v1.Health","method":"Check"})";
    return std::string(R"({"loadBalancingConfig":[{"round_robin":{}}],)") +
           R"("retryThrottling":{"maxTokens":20,"tokenRatio":0.2},)" + R"("methodConfig":[{"name":[)" + names +
           R"(],"retryPolicy":{"maxAttempts":5,"initialBackoff":"0.05s","maxBackoff":"1s",)" +
           R"("backoffMultiplier":2,"retryableStatusCodes":["UNAVAILABLE"]}}]})";
  }();
  return json;
}

namespace {

bool IsIpLiteral(const std::string& host, int family) {
  unsigned char buffer[sizeof(in6_addr)];
  return ::inet_pton(family, host.c_str(), buffer) == 1;
}

// HOST and PORT of "HOST:PORT" or "[V6]:PORT".
std::pair<std::string, std::string> SplitHostPort(const std::string& entry) {
  const std::size_t colon = entry.rfind(':');
  std::string host = entry.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  return {host, entry.substr(colon + 1)};
}

// The target of a channel to several servers: gRPC's static address lists "ipv4:A:P,B:P" or "ipv6:[A]:P,[B]:P".
// A host name among them is resolved here, once (all its addresses go into the list); one family for all: IPv4
// if every entry has an IPv4 address, else IPv6.
std::string StaticTarget(const std::vector<std::string>& entries) {
  std::vector<std::string> v4, v6;
  bool all_v4 = true, all_v6 = true;
  for (const std::string& entry : entries) {
    const auto [host, port] = SplitHostPort(entry);
    std::vector<std::string> mine4, mine6;
    if (IsIpLiteral(host, AF_INET)) {
      mine4.push_back(host + ":" + port);
    } else if (IsIpLiteral(host, AF_INET6)) {
      mine6.push_back("[" + host + "]:" + port);
    } else {
      addrinfo hints{};
      hints.ai_family = AF_UNSPEC;
      hints.ai_socktype = SOCK_STREAM;
      addrinfo* found = nullptr;
      const int rc = ::getaddrinfo(host.c_str(), port.c_str(), &hints, &found);
      if (rc != 0) {
        throw InputError("--server: cannot resolve '" + host + "' of '" + entry + "': " + ::gai_strerror(rc));
      }
      for (const addrinfo* a = found; a != nullptr; a = a->ai_next) {
        char text[INET6_ADDRSTRLEN] = {0};
        if (a->ai_family == AF_INET) {
          ::inet_ntop(AF_INET, &reinterpret_cast<const sockaddr_in*>(a->ai_addr)->sin_addr, text, sizeof text);
          mine4.push_back(std::string(text) + ":" + port);
        } else if (a->ai_family == AF_INET6) {
          ::inet_ntop(AF_INET6, &reinterpret_cast<const sockaddr_in6*>(a->ai_addr)->sin6_addr, text, sizeof text);
          mine6.push_back("[" + std::string(text) + "]:" + port);
        }
      }
      ::freeaddrinfo(found);
    }
    all_v4 = all_v4 && !mine4.empty();
    all_v6 = all_v6 && !mine6.empty();
    for (auto& a : mine4) {
      if (std::find(v4.begin(), v4.end(), a) == v4.end()) v4.push_back(a);
    }
    for (auto& a : mine6) {
      if (std::find(v6.begin(), v6.end(), a) == v6.end()) v6.push_back(a);
    }
  }
  const auto join = [](const char* scheme, const std::vector<std::string>& list) {
    std::string out = scheme;
    for (std::size_t i = 0; i < list.size(); ++i) out += (i == 0 ? "" : ",") + list[i];
    return out;
  };
  if (all_v4) return join("ipv4:", v4);
  if (all_v6) return join("ipv6:", v6);
  throw InputError("--server: the servers mix IPv4 and IPv6 addresses; give addresses of one family");
}

}  // namespace

std::shared_ptr<grpc::Channel> CreateChannel(const Connection& c) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(256 << 20);
  args.SetMaxSendMessageSize(-1);
  // Spread and retry (issue 20): round-robin over every address (several given, or all of one DNS name's), and
  // the idempotent calls retried on UNAVAILABLE on the next server (ServiceConfigJson). A config published by the
  // resolver (DNS TXT records) is ignored: this one is the client's.
  args.SetServiceConfigJSON(ServiceConfigJson());
  args.SetInt(GRPC_ARG_SERVICE_CONFIG_DISABLE_RESOLUTION, 1);
  args.SetInt(GRPC_ARG_ENABLE_RETRIES, 1);
  // An upload is replayed from this buffer on a retry; a larger upload than this is not retried once sent.
  args.SetInt(GRPC_ARG_PER_RPC_RETRY_BUFFER_SIZE, 16 << 20);
  const std::vector<std::string> entries = ServerAddresses(c.address);
  std::string target = c.address;
  if (entries.size() > 1) {
    target = StaticTarget(entries);
    // TLS checks every server's certificate against the first entry's host name (one certificate naming all
    // replicas, or one name the replicas share).
    const std::string host = SplitHostPort(entries.front()).first;
    args.SetString(GRPC_ARG_DEFAULT_AUTHORITY, entries.front());
    if (!c.tls_ca_file.empty()) args.SetSslTargetNameOverride(host);
  }
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  if (!c.tls_ca_file.empty()) {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = ReadWhole(c.tls_ca_file, "--tls-ca");
    if (!c.tls_cert_file.empty()) {
      ssl.pem_cert_chain = ReadWhole(c.tls_cert_file, "--tls-cert");
      ssl.pem_private_key = ReadWhole(c.tls_key_file, "--tls-key");
    }
    credentials = grpc::SslCredentials(ssl);
  } else {
    credentials = grpc::InsecureChannelCredentials();
  }
  return grpc::CreateCustomChannel(target, credentials, args);
}

const char* StatusCodeName(grpc::StatusCode code) { return codec::StatusCodeName(code); }

std::string FormatStatus(const grpc::Status& status) {
  std::string out = StatusCodeName(status.error_code());
  if (!status.error_message().empty()) out += ": " + status.error_message();
  return out;
}

std::string NextStep(const grpc::Status& status, const Connection& c) {
  const std::string& m = status.error_message();
  const auto has = [&m](const char* what) { return m.find(what) != std::string::npos; };
  const bool tls = !c.tls_ca_file.empty();
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE:
      if (has("Connection refused")) {
        return "nothing listens at " + c.address + ": start skill-server (skill-server --data-dir DIR --listen " +
               c.address + ", or systemctl start skill-server), or point --server / $SKILL_SERVER at it";
      }
      if (has("DNS resolution failed") || has("Name or service not known")) {
        return "cannot resolve the host of '" + c.address + "': check --server / $SKILL_SERVER";
      }
      if (!tls && (has("Socket closed") || has("Connection reset") || has("connection closed"))) {
        return "the server closed the connection: if it uses TLS (tls: in its config), add --tls-ca CA.pem (and "
               "--tls-cert/--tls-key if it asks for a client certificate)";
      }
      if (tls && (has("andshake") || has("SSL") || has("Socket closed"))) {
        return "the TLS handshake failed: the server may be plaintext (drop --tls-ca), or " + c.tls_ca_file +
               " did not sign its certificate, or it wants a client certificate (--tls-cert, --tls-key)";
      }
      return "";
    case grpc::StatusCode::UNAUTHENTICATED:
      if (c.token.empty()) {
        return std::string("no token was given: pass --token-file DATA_DIR/operator.token (or --token T, or set ") +
               kTokenEnv + ")";
      }
      return "the server does not know this token: check it, or ask an operator for one (skillctl token create)";
    case grpc::StatusCode::PERMISSION_DENIED:
      return "this token's role may not make the call: use a token of the role the message names";
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return "the call ran out of time: a slow or busy server; --deadline SECONDS allows more";
    default:
      return "";
  }
}

void CheckStatus(const grpc::Status& status) {
  if (!status.ok()) throw RpcError(status);
}

// Turns a signal into TryCancel on the call in flight. The handler only writes a byte to a pipe; this thread
// does the cancelling, which is not async-signal-safe.
struct Session::Watcher {
  int fds[2] = {-1, -1};
  std::thread thread;
  std::mutex mutex;
  std::weak_ptr<grpc::ClientContext> current;
  std::function<void(int)> on_first;  // under `mutex`
  struct sigaction old_int {}, old_term {};
  bool installed = false;

  Watcher() {
    if (::pipe2(fds, O_CLOEXEC) != 0) return;  // no cancellation then; the calls still have deadlines
    g_interrupted = false;
    g_signal_number = 0;
    g_second_exit_code = -1;
    g_second_notice_size = 0;
    g_signal_pipe = fds[1];
    thread = std::thread([this] { Run(); });
    struct sigaction sa {};
    sa.sa_handler = OnInterrupt;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;
    ::sigaction(SIGINT, &sa, &old_int);
    ::sigaction(SIGTERM, &sa, &old_term);
    installed = true;
  }

  ~Watcher() {
    if (!installed) return;
    ::sigaction(SIGINT, &old_int, nullptr);
    ::sigaction(SIGTERM, &old_term, nullptr);
    g_signal_pipe = -1;
    const char quit = 'q';
    while (::write(fds[1], &quit, 1) < 0 && errno == EINTR) {
    }
    thread.join();
    ::close(fds[0]);
    ::close(fds[1]);
  }

  void Run() {
    for (;;) {
      char c = 0;
      const ssize_t n = ::read(fds[0], &c, 1);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0 || c == 'q') return;
      std::shared_ptr<grpc::ClientContext> ctx;
      std::function<void(int)> notice;
      {
        std::lock_guard<std::mutex> lock(mutex);
        ctx = current.lock();
        notice = on_first;
      }
      if (notice) notice(g_signal_number.load());
      if (ctx) ctx->TryCancel();
    }
  }
};

std::string SignalName(int signal_number) {
  if (signal_number == SIGINT) return "SIGINT";
  if (signal_number == SIGTERM) return "SIGTERM";
  return "signal " + std::to_string(signal_number);
}

Session::Session(Connection connection)
    : connection_(std::move(connection)),
      channel_(CreateChannel(connection_)),
      stub_(v1::SkillService::NewStub(channel_)),
      watcher_(std::make_unique<Watcher>()) {}

Session::~Session() = default;

std::shared_ptr<grpc::ClientContext> Session::Context(std::chrono::milliseconds deadline) {
  if (interrupted()) CheckStatus(grpc::Status(grpc::StatusCode::CANCELLED, "interrupted"));
  auto ctx = std::make_shared<grpc::ClientContext>();
  if (!connection_.token.empty()) ctx->AddMetadata("authorization", "Bearer " + connection_.token);
  ctx->set_deadline(std::chrono::system_clock::now() + deadline);
  std::lock_guard<std::mutex> lock(watcher_->mutex);
  watcher_->current = ctx;
  return ctx;
}

std::shared_ptr<grpc::ClientContext> Session::UncancelledContext(std::chrono::milliseconds deadline) const {
  auto ctx = std::make_shared<grpc::ClientContext>();
  if (!connection_.token.empty()) ctx->AddMetadata("authorization", "Bearer " + connection_.token);
  ctx->set_deadline(std::chrono::system_clock::now() + deadline);
  return ctx;
}

bool Session::interrupted() const { return g_interrupted.load(); }

int Session::signal_number() const { return g_signal_number.load(); }

void Session::SetInterruptPolicy(InterruptPolicy policy) {
  // The notice is copied while the handler cannot be reading it: its size is 0 until the bytes are in place.
  g_second_notice_size = 0;
  const std::size_t n = std::min(policy.second_notice.size(), kNoticeCapacity);
  std::copy_n(policy.second_notice.data(), n, g_second_notice);
  g_second_notice_size = n;
  g_second_exit_code = policy.second_exit_code;
  std::lock_guard<std::mutex> lock(watcher_->mutex);
  watcher_->on_first = std::move(policy.on_first);
}

v1::Plan ReadPlan(grpc::ClientReaderInterface<v1::PlanChunk>* reader) {
  codec::PlanAssembler assembler;
  std::string malformed;  // the stream's first fault; the call's own status goes first
  v1::PlanChunk chunk;
  while (reader->Read(&chunk)) {
    if (!malformed.empty()) continue;
    try {
      assembler.Add(chunk);
    } catch (const learning::LearningError& e) {
      malformed = e.what();
    }
  }
  CheckStatus(reader->Finish());
  try {
    if (!malformed.empty()) throw learning::LearningError(malformed);
    return assembler.Finish();
  } catch (const learning::LearningError& e) {
    CheckStatus(grpc::Status(grpc::StatusCode::DATA_LOSS, e.what()));
  }
  return {};
}

}  // namespace skill::client
