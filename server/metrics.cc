#include "server/metrics.h"

#include <unistd.h>

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include "codec/status_names.h"

namespace skill::server {
namespace {

// Prometheus's float format: integers without a fraction, others with enough digits to read back.
std::string Number(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  char buf[40];
  if (v == std::floor(v) && std::fabs(v) < 1e15) {
    std::snprintf(buf, sizeof buf, "%.0f", v);
  } else {
    std::snprintf(buf, sizeof buf, "%.9g", v);
  }
  return buf;
}

// A label value as the text format wants it: backslash, double quote and newline escaped.
std::string LabelValue(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\\' || c == '"') {
      out += '\\';
      out += c;
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

}  // namespace

Metrics& Metrics::Global() {
  static Metrics* metrics = new Metrics();  // never destroyed: calls may end while the process exits
  return *metrics;
}

void Metrics::RecordCall(const std::string& method, int code, double seconds) {
  Series* series = nullptr;
  const std::pair<std::string, int> key(method, code);
  {
    std::shared_lock<std::shared_mutex> lock(calls_mutex_);
    const auto it = calls_.find(key);
    if (it != calls_.end()) series = it->second.get();
  }
  if (series == nullptr) {
    std::unique_lock<std::shared_mutex> lock(calls_mutex_);
    std::unique_ptr<Series>& slot = calls_[key];
    if (!slot) slot = std::make_unique<Series>();
    series = slot.get();
  }
  if (!(seconds >= 0.0)) seconds = 0.0;
  series->count.fetch_add(1, std::memory_order_relaxed);
  series->nanoseconds.fetch_add(static_cast<std::uint64_t>(std::llround(seconds * 1e9)), std::memory_order_relaxed);
  for (std::size_t b = 0; b < kBuckets.size(); ++b) {
    if (seconds <= kBuckets[b]) {
      series->buckets[b].fetch_add(1, std::memory_order_relaxed);
      break;
    }
  }
}

void Metrics::AddGauge(const std::string& name, const std::string& help, const std::string& labels, Read read) {
  std::lock_guard<std::mutex> lock(gauges_mutex_);
  gauges_.push_back({name, help, labels, std::move(read)});
}

void Metrics::ClearGauges() {
  std::lock_guard<std::mutex> lock(gauges_mutex_);
  gauges_.clear();
}

std::uint64_t Metrics::CallCount() const {
  std::shared_lock<std::shared_mutex> lock(calls_mutex_);
  std::uint64_t n = 0;
  for (const auto& [key, series] : calls_) n += series->count.load(std::memory_order_relaxed);
  return n;
}

std::string Metrics::Render() const {
  std::ostringstream out;
  {
    std::shared_lock<std::shared_mutex> lock(calls_mutex_);
    out << "# HELP skill_server_calls_total Calls ended, by method and gRPC status code.\n"
           "# TYPE skill_server_calls_total counter\n";
    // One snapshot of each series' count, so that the counter and the histogram's _count agree within a scrape.
    std::vector<std::uint64_t> counts;
    for (const auto& [key, series] : calls_) {
      counts.push_back(series->count.load(std::memory_order_relaxed));
      out << "skill_server_calls_total{method=\"" << LabelValue(key.first) << "\",code=\""
          << codec::StatusCodeName(static_cast<grpc::StatusCode>(key.second)) << "\"} " << counts.back() << "\n";
    }
    out << "# HELP skill_server_call_duration_seconds Latency of the calls, from the call's start on the server to "
           "its status, by method and gRPC status code.\n"
           "# TYPE skill_server_call_duration_seconds histogram\n";
    std::size_t k = 0;
    for (const auto& [key, series] : calls_) {
      const std::string labels = "method=\"" + LabelValue(key.first) + "\",code=\"" +
                                 codec::StatusCodeName(static_cast<grpc::StatusCode>(key.second)) + "\"";
      std::uint64_t cumulative = 0;
      for (std::size_t b = 0; b < kBuckets.size(); ++b) {
        cumulative += series->buckets[b].load(std::memory_order_relaxed);
        out << "skill_server_call_duration_seconds_bucket{" << labels << ",le=\"" << Number(kBuckets[b]) << "\"} "
            << cumulative << "\n";
      }
      // +Inf is the count: a call recorded between the bucket reads and the count read shows in neither or both.
      const std::uint64_t count = std::max(counts[k++], cumulative);
      out << "skill_server_call_duration_seconds_bucket{" << labels << ",le=\"+Inf\"} " << count << "\n";
      out << "skill_server_call_duration_seconds_sum{" << labels << "} "
          << Number(static_cast<double>(series->nanoseconds.load(std::memory_order_relaxed)) * 1e-9) << "\n";
      out << "skill_server_call_duration_seconds_count{" << labels << "} " << count << "\n";
    }
  }
  std::lock_guard<std::mutex> lock(gauges_mutex_);
  std::set<std::string> described;
  for (const Gauge& g : gauges_) {
    if (described.insert(g.name).second) {
      out << "# HELP " << g.name << " " << g.help << "\n# TYPE " << g.name << " gauge\n";
      // The other series of this name follow at once (the format wants a metric's lines together).
      for (const Gauge& h : gauges_) {
        if (h.name != g.name) continue;
        out << h.name;
        if (!h.labels.empty()) out << "{" << h.labels << "}";
        out << " " << Number(h.read()) << "\n";
      }
    }
  }
  return out.str();
}

double ResidentBytes() {
  std::ifstream statm("/proc/self/statm");
  std::uint64_t size = 0, resident = 0;
  if (!(statm >> size >> resident)) return 0.0;
  return static_cast<double>(resident) * static_cast<double>(::sysconf(_SC_PAGESIZE));
}

}  // namespace skill::server
