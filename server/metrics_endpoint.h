// The metrics endpoint: GET /metrics answers Metrics::Render() as text/plain (Prometheus's text format 0.0.4) over
// plain HTTP/1.1 (cpp-httplib, Debian's libcpp-httplib-dev), on one thread of its own. Any other path is 404.
#pragma once

#include <memory>
#include <string>
#include <thread>

#include "server/metrics.h"

namespace httplib {
class Server;
}

namespace skill::server {

class MetricsEndpoint {
 public:
  /// Binds `listen` (HOST:PORT; port 0 picks a free one) at once, so that a busy port is refused before anything
  /// else starts. Throws ConfigError naming the address and the reason.
  MetricsEndpoint(const std::string& listen, const Metrics& metrics);
  ~MetricsEndpoint();
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  /// Starts answering (on its own thread).
  void Start();
  /// Stops answering and joins the thread (also done by the destructor).
  void Stop();

  const std::string& host() const { return host_; }
  int port() const { return port_; }

 private:
  const Metrics& metrics_;
  std::string host_;
  int port_ = 0;
  std::unique_ptr<httplib::Server> http_;
  std::thread thread_;
};

}  // namespace skill::server
