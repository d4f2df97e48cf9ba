// Connections are bounded (README, "Limits"), against the real skill-server process over raw TCP sockets: the
// HTTP/2 SETTINGS cap calls per connection, silent and idle connections are closed, health answers throughout
// thousands of idle connections, and a listener that gRPC 1.51 stops after fd exhaustion is noticed by the
// watchdog (the process exits 3 for the service manager) unless it recovers.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "tests/server/server_harness.h"

namespace skill {
namespace {

using testing::ServerProcess;
using Clock = std::chrono::steady_clock;

// A TCP connection to `address` (127.0.0.1:PORT); -1 if it cannot be made.
int Connect(const std::string& address) {
  const int port = std::stoi(address.substr(address.rfind(':') + 1));
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// The HTTP/2 client preface and an empty SETTINGS frame.
void SendPreface(int fd) {
  static const char kPreface[] = "PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n";
  ASSERT_EQ(::send(fd, kPreface, sizeof kPreface - 1, MSG_NOSIGNAL), static_cast<ssize_t>(sizeof kPreface - 1));
  const unsigned char settings[9] = {0, 0, 0, 4, 0, 0, 0, 0, 0};
  ASSERT_EQ(::send(fd, settings, sizeof settings, MSG_NOSIGNAL), 9);
}

// Reads what the server sends until it closes the connection or `timeout` passes; true if it closed it.
bool ReadUntilClosed(int fd, std::chrono::milliseconds timeout, std::string* received = nullptr) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) return false;
    char buf[4096];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return true;
    if (received) received->append(buf, static_cast<std::size_t>(n));
  }
}

// The value of setting `id` in the server's first SETTINGS frame within `bytes`; -1 if absent.
long long SettingOf(const std::string& bytes, int id) {
  if (bytes.size() < 9 || bytes[3] != 4) return -1;
  const std::size_t length = (static_cast<unsigned char>(bytes[0]) << 16) | (static_cast<unsigned char>(bytes[1]) << 8) |
                             static_cast<unsigned char>(bytes[2]);
  for (std::size_t at = 9; at + 6 <= 9 + length && at + 6 <= bytes.size(); at += 6) {
    const int key = (static_cast<unsigned char>(bytes[at]) << 8) | static_cast<unsigned char>(bytes[at + 1]);
    std::uint32_t value = 0;
    for (int k = 2; k < 6; ++k) value = (value << 8) | static_cast<unsigned char>(bytes[at + k]);
    if (key == id) return value;
  }
  return -1;
}

// A frame's 9-byte header and its payload.
std::string FrameBytes(int type, int flags, int stream, const std::string& payload) {
  std::string f;
  for (int shift : {16, 8, 0}) f += static_cast<char>((payload.size() >> shift) & 0xff);
  f += static_cast<char>(type);
  f += static_cast<char>(flags);
  for (int shift : {24, 16, 8, 0}) f += static_cast<char>((stream >> shift) & 0xff);
  return f + payload;
}

// The frames the server sends on `fd` within `timeout` (or until it closes the connection): type, flags and the
// seconds since `start` at which each was read whole; it stops after the first frame `last` accepts. Every PING
// is answered, as a client does (gRPC sends no ping while one of its own is unanswered).
struct Frame {
  int type;
  int flags;
  double at_s;
};
std::vector<Frame> ReadFrames(int fd, std::chrono::milliseconds timeout, Clock::time_point start,
                              const std::function<bool(const Frame&)>& last) {
  std::vector<Frame> frames;
  std::string bytes;
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0) return frames;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) return frames;
    char buf[4096];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return frames;
    bytes.append(buf, static_cast<std::size_t>(n));
    while (bytes.size() >= 9) {
      const std::size_t length = (static_cast<unsigned char>(bytes[0]) << 16) |
                                 (static_cast<unsigned char>(bytes[1]) << 8) | static_cast<unsigned char>(bytes[2]);
      if (bytes.size() < 9 + length) break;
      const Frame frame{bytes[3], static_cast<unsigned char>(bytes[4]),
                        std::chrono::duration<double>(Clock::now() - start).count()};
      frames.push_back(frame);
      if (frame.type == 6 && (frame.flags & 1) == 0) {
        const std::string ack = FrameBytes(6, 1, 0, bytes.substr(9, length));
        if (::send(fd, ack.data(), ack.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(ack.size())) return frames;
      }
      if (last(frame)) return frames;
      bytes.erase(0, 9 + length);
    }
  }
}

// Opens stream 1 on a raw HTTP/2 connection (after SendPreface) as a grpc.health.v1.Health/Watch call, which the
// server keeps open: HEADERS as HPACK literals without indexing, then one empty request message ending the stream.
void OpenWatchStream(int fd) {
  std::string block;
  for (const auto& [name, value] : std::vector<std::pair<std::string, std::string>>{
           {":method", "POST"}, {":scheme", "http"}, {":path", "/grpc.health.v1.Health/Watch"},
           {":authority", "localhost"}, {"content-type", "application/grpc"}, {"te", "trailers"}}) {
    block += '\0';
    block += static_cast<char>(name.size());
    block += name;
    block += static_cast<char>(value.size());
    block += value;
  }
  const std::string frames = FrameBytes(4, 1, 0, "") +                    // SETTINGS ACK of the server's
                             FrameBytes(1, 4, 1, block) +                 // HEADERS, END_HEADERS
                             FrameBytes(0, 1, 1, std::string(5, '\0'));  // DATA: an empty message, END_STREAM
  ASSERT_EQ(::send(fd, frames.data(), frames.size(), MSG_NOSIGNAL), static_cast<ssize_t>(frames.size()));
}

void RaiseOwnFdLimit() {
  rlimit r{};
  getrlimit(RLIMIT_NOFILE, &r);
  r.rlim_cur = r.rlim_max;
  setrlimit(RLIMIT_NOFILE, &r);
}

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

class ConnectionsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RaiseOwnFdLimit();
    dir_ = testing::TempDir("connections");
  }
  void TearDown() override {
    for (int fd : fds_) ::close(fd);
    server_.reset();
    std::filesystem::remove_all(dir_);
  }
  void StartServer(const std::string& limits) {
    const std::filesystem::path config = dir_ / "config.yaml";
    std::ofstream(config) << "limits:\n" << limits;
    server_ = std::make_unique<ServerProcess>(dir_ / "data", "--config " + config.string());
  }
  std::filesystem::path dir_;
  std::unique_ptr<ServerProcess> server_;
  std::vector<int> fds_;
};

// Verifies the calls per connection are capped in the server's HTTP/2 SETTINGS (5000 streams on one connection
// were accepted before), and that an HTTP/2 connection without calls is closed after max_connection_idle_s.
TEST_F(ConnectionsTest, StreamsPerConnectionAndIdleConnectionsAreBounded) {
  StartServer("  max_concurrent_streams: 9\n  max_connection_idle_s: 2\n  handshake_timeout_s: 1\n");
  const int fd = Connect(server_->address());
  ASSERT_GE(fd, 0);
  fds_.push_back(fd);
  SendPreface(fd);
  std::string received;
  const auto start = Clock::now();
  EXPECT_TRUE(ReadUntilClosed(fd, std::chrono::seconds(8), &received)) << "an idle connection was kept open";
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_EQ(SettingOf(received, 0x3), 9) << "SETTINGS_MAX_CONCURRENT_STREAMS";
  EXPECT_GE(seconds, 1.5);
  EXPECT_LT(seconds, 8.0);
  RecordProperty("idle_close_s", std::to_string(seconds));
}

// Verifies a connection that never sends its handshake (silent, or half a preface) is closed after
// handshake_timeout_s.
TEST_F(ConnectionsTest, SilentAndHalfSentConnectionsAreClosed) {
  StartServer("  handshake_timeout_s: 1\n");
  const int silent = Connect(server_->address());
  const int half = Connect(server_->address());
  ASSERT_GE(silent, 0);
  ASSERT_GE(half, 0);
  fds_ = {silent, half};
  ASSERT_EQ(::send(half, "PRI * HTTP/2.0\r\n", 16, MSG_NOSIGNAL), 16);
  const auto start = Clock::now();
  EXPECT_TRUE(ReadUntilClosed(silent, std::chrono::seconds(6))) << "a silent connection was kept open";
  EXPECT_TRUE(ReadUntilClosed(half, std::chrono::seconds(6))) << "a half-sent preface was kept open";
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - start).count(), 6.0);
}

// Verifies (issue 19, acceptance 4: a limit once "checked at start only") that keepalive_s reaches the transport:
// on a raw connection with a call open (Health/Watch, which stays open), the server's first keepalive PING comes
// about keepalive_s after the call began, not before (the ping right at the start is gRPC's flow-control probe).
TEST_F(ConnectionsTest, KeepalivePingsComeEveryKeepaliveSeconds) {
  StartServer("  keepalive_s: 2\n");
  const int fd = Connect(server_->address());
  ASSERT_GE(fd, 0);
  fds_.push_back(fd);
  SendPreface(fd);
  const auto start = Clock::now();
  OpenWatchStream(fd);
  const auto late_ping = [](const Frame& f) { return f.type == 6 && (f.flags & 1) == 0 && f.at_s > 1.0; };
  const std::vector<Frame> frames = ReadFrames(fd, std::chrono::seconds(7), start, late_ping);
  double first_late_ping = -1;
  bool answered = false;
  for (const Frame& f : frames) {
    if (f.type == 1 && f.at_s < 1.0) answered = true;  // the call's response HEADERS
    if (late_ping(f) && first_late_ping < 0) first_late_ping = f.at_s;
  }
  std::printf("keepalive_s 2: first keepalive PING %.2f s after the call began\n", first_late_ping);
  EXPECT_TRUE(answered) << "the Watch call was not answered";
  EXPECT_GE(first_late_ping, 1.5) << "no keepalive PING within 7 s";
  EXPECT_LT(first_late_ping, 4.5);
}

// Verifies (issue 19, acceptance 4: a limit once "checked at start only") that max_connection_age_s reaches the
// transport: a connection is sent GOAWAY about max_connection_age_s after it was opened (gRPC adds up to +-10%),
// although it is not idle for as long as max_connection_idle_s.
TEST_F(ConnectionsTest, ConnectionsAreAskedToGoAwayAtTheirMaximumAge) {
  StartServer("  max_connection_age_s: 2\n  max_connection_idle_s: 600\n");
  const int fd = Connect(server_->address());
  ASSERT_GE(fd, 0);
  fds_.push_back(fd);
  const auto start = Clock::now();
  SendPreface(fd);
  const std::vector<Frame> frames =
      ReadFrames(fd, std::chrono::seconds(8), start, [](const Frame& f) { return f.type == 7; });
  double goaway = -1;
  for (const Frame& f : frames) {
    if (f.type == 7 && goaway < 0) goaway = f.at_s;
  }
  std::printf("max_connection_age_s 2: GOAWAY %.2f s after the connection opened\n", goaway);
  EXPECT_GE(goaway, 1.5) << "no GOAWAY within 8 s";
  EXPECT_LT(goaway, 4.0);
}

// Verifies health answers throughout 3000 idle connections (SKILL_IDLE_CONNECTIONS=N for more; well past the 1024
// fds a process gets by default: the server raises its soft limit at start), and after they close.
TEST_F(ConnectionsTest, HealthAnswersThroughoutThousandsOfIdleConnections) {
  StartServer("  max_connection_idle_s: 600\n");
  // SKILL_IDLE_CONNECTIONS=10000 for the figure (3000 in CI: each costs the server a file and memory).
  const char* const asked = std::getenv("SKILL_IDLE_CONNECTIONS");
  const int kConnections = asked != nullptr ? std::atoi(asked) : 3000;
  int slowest_ms = 0;
  for (int i = 0; i < kConnections; ++i) {
    const int fd = Connect(server_->address());
    ASSERT_GE(fd, 0) << "connection " << i;
    fds_.push_back(fd);
    if (i % 500 == 499) {
      const auto start = Clock::now();
      ASSERT_TRUE(server_->Healthy()) << "health failed with " << i + 1 << " idle connections open";
      slowest_ms = std::max<int>(slowest_ms, static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(
                                                                   Clock::now() - start).count()));
    }
  }
  // The connections are accepted, not left in the kernel's backlog: a fresh gRPC connection still gets through.
  auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  ASSERT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() + std::chrono::seconds(10)));
  for (int fd : fds_) ::close(fd);
  fds_.clear();
  EXPECT_TRUE(server_->Healthy());
  RecordProperty("slowest_health_ms", slowest_ms);
  std::printf("health with up to %d idle connections: slowest check %d ms\n", kConnections, slowest_ms);
}

// Verifies the dead-listener guard: with a low fd limit, idle connections exhaust the server's descriptors; once
// they close, the server either accepts again (health answers on a new connection) or its watchdog notices the
// listener is gone, logs it and exits 3 for the service manager to restart it. It never stays up deaf.
TEST_F(ConnectionsTest, FdExhaustionEndsInAnsweringOrExitingForARestart) {
  StartServer("  max_open_files: 96\n  watchdog_s: 1\n  handshake_timeout_s: 60\n");
  for (int i = 0; i < 200; ++i) {
    const int fd = Connect(server_->address());
    if (fd >= 0) fds_.push_back(fd);
  }
  std::this_thread::sleep_for(std::chrono::seconds(1));
  for (int fd : fds_) ::close(fd);
  fds_.clear();
  const auto start = Clock::now();
  bool answered = false;
  int exit_status = -1;
  while (Clock::now() - start < std::chrono::seconds(30)) {
    exit_status = server_->WaitExit(std::chrono::milliseconds(200));
    if (exit_status >= 0) break;
    auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    auto stub = grpc::health::v1::Health::NewStub(channel);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(1));
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    if (stub->Check(&ctx, req, &resp).ok()) {
      answered = true;
      break;
    }
  }
  const std::string log = ReadFile(dir_ / "data" / "server.log");
  std::printf("after fd exhaustion: %s after %.1f s\n",
              answered ? "health answered" : exit_status >= 0 ? "the server exited" : "neither",
              std::chrono::duration<double>(Clock::now() - start).count());
  if (!answered) {
    EXPECT_EQ(exit_status, 3) << log;
    EXPECT_NE(log.find("watchdog: the listener"), std::string::npos) << log;
  }
}

}  // namespace
}  // namespace skill
