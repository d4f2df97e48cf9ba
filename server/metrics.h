// The server's metrics in the Prometheus text exposition format (version 0.0.4): calls by method and gRPC status,
// their latency histograms, and gauges read when scraped (queue depths, the model cache's bytes, the library's size,
// the process's resident memory). Served over plain HTTP by MetricsEndpoint (metrics_endpoint.h) when the
// configuration asks for it (`metrics: listen:`, or --metrics-listen); off by default.
//
//   Metrics::Global().RecordCall("PlanTask", grpc::StatusCode::OK, 0.0012);   // metrics_interceptor.cc, per call
//   Metrics::Global().AddGauge("skill_server_queue_depth", "Jobs waiting", "queue=\"compute\"", [&] { ... });
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <string>
#include <utility>
#include <vector>

namespace skill::server {

class Metrics {
 public:
  /// The upper bounds of the latency histogram's buckets, seconds (the +Inf bucket is implied).
  static constexpr std::array<double, 18> kBuckets = {0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005,
                                                       0.01,   0.025,   0.05,   0.1,   0.25,   0.5,
                                                       1.0,    2.5,     5.0,    10.0,  60.0,   300.0};

  /// The process's registry (the call interceptor of metrics_interceptor.cc writes into it; main registers the
  /// gauges).
  static Metrics& Global();

  /// One call ended: `method` (the short name, e.g. "PlanTask"), its status code (grpc::StatusCode's value) and
  /// its latency. Thread-safe and cheap: a shared lock to find the series, then relaxed atomic increments.
  void RecordCall(const std::string& method, int code, double seconds);

  using Read = std::function<double()>;
  /// A gauge read at every scrape: `name` (a Prometheus metric name), its help text, its labels as written inside
  /// the braces (`queue="compute"`, or empty), and the function that reads it. Gauges of one name share one HELP and
  /// TYPE line. Thread-safe.
  void AddGauge(const std::string& name, const std::string& help, const std::string& labels, Read read);
  /// Drops every gauge (before what they read goes away).
  void ClearGauges();

  /// Every series in the text format, calls first, then the gauges in the order they were added.
  std::string Render() const;

  /// Calls recorded so far (every method and status): for tests and the bench's comparison.
  std::uint64_t CallCount() const;

 private:
  struct Series {
    std::atomic<std::uint64_t> count{0};
    std::atomic<std::uint64_t> nanoseconds{0};
    std::array<std::atomic<std::uint64_t>, kBuckets.size()> buckets{};  // not cumulative: exactly one per call
  };
  struct Gauge {
    std::string name, help, labels;
    Read read;
  };
  mutable std::shared_mutex calls_mutex_;
  std::map<std::pair<std::string, int>, std::unique_ptr<Series>> calls_;
  mutable std::mutex gauges_mutex_;
  std::vector<Gauge> gauges_;
};

/// The process's resident set size in bytes (from /proc/self/statm), 0 if it cannot be read.
double ResidentBytes();

}  // namespace skill::server
