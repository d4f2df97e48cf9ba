#include "server/metrics_endpoint.h"

// Before httplib.h: it brings <resolv.h>, whose `_res` macro breaks Eigen's headers (config.h includes them).
#include "server/config.h"

#include <httplib.h>

namespace skill::server {

MetricsEndpoint::MetricsEndpoint(const std::string& listen, const Metrics& metrics) : metrics_(metrics) {
  const std::string::size_type colon = listen.rfind(':');
  if (colon == std::string::npos) {
    throw ConfigError("metrics listen '" + listen + "': expected HOST:PORT (e.g. 127.0.0.1:9464)");
  }
  host_ = listen.substr(0, colon);
  if (host_.size() >= 2 && host_.front() == '[' && host_.back() == ']') host_ = host_.substr(1, host_.size() - 2);
  int port = -1;
  try {
    std::size_t used = 0;
    port = std::stoi(listen.substr(colon + 1), &used);
    if (used != listen.size() - colon - 1) port = -1;
  } catch (const std::exception&) {
    port = -1;
  }
  if (port < 0 || port > 65535) {
    throw ConfigError("metrics listen '" + listen + "': the port must be a number in [0, 65535]");
  }
  http_ = std::make_unique<httplib::Server>();
  // One thread answers: a scrape every few seconds needs no more, and the RPC threads keep the CPU.
  http_->new_task_queue = [] { return new httplib::ThreadPool(1); };
  http_->set_keep_alive_max_count(100);
  http_->set_read_timeout(5, 0);
  http_->Get("/metrics", [this](const httplib::Request&, httplib::Response& response) {
    response.set_content(metrics_.Render(), "text/plain; version=0.0.4; charset=utf-8");
  });
  http_->Get("/", [](const httplib::Request&, httplib::Response& response) {
    response.set_content("skill-server metrics: GET /metrics\n", "text/plain; charset=utf-8");
  });
  if (port == 0) {
    port_ = http_->bind_to_any_port(host_);
    if (port_ <= 0) throw ConfigError("metrics listen " + listen + ": cannot bind (not an address of this machine?)");
  } else {
    if (!http_->bind_to_port(host_, port)) {
      throw ConfigError("metrics listen " + listen + ": cannot bind (address already in use, or not an address of "
                        "this machine; give --metrics-listen HOST:PORT another port)");
    }
    port_ = port;
  }
}

MetricsEndpoint::~MetricsEndpoint() { Stop(); }

void MetricsEndpoint::Start() {
  thread_ = std::thread([this] { http_->listen_after_bind(); });
}

void MetricsEndpoint::Stop() {
  if (http_) http_->stop();
  if (thread_.joinable()) thread_.join();
}

}  // namespace skill::server
