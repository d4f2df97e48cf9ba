#include "server/config.h"

#include <cmath>
#include <cstdlib>
#include <set>

#include <yaml-cpp/yaml.h>

namespace skill::server {
namespace {

template <typename T>
void Read(const YAML::Node& node, const std::string& key, const std::string& where, T* out) {
  if (!node[key]) return;
  try {
    *out = node[key].as<T>();
  } catch (const YAML::Exception& e) {
    throw ConfigError(where + key + ": cannot read '" + YAML::Dump(node[key]) + "' as the expected type");
  }
}

void RefuseUnknown(const YAML::Node& node, const std::set<std::string>& known, const std::string& where) {
  if (!node.IsMap()) throw ConfigError(where + ": expected a mapping");
  for (const auto& kv : node) {
    // A complex key ("? {a: 1}: 2", which fuzz_server_config wrote) is no name; as<std::string> would throw
    // YAML's BadConversion past ConfigError.
    if (!kv.first.IsScalar()) throw ConfigError(where + ": a key is not a plain name: '" + YAML::Dump(kv.first) + "'");
    const std::string key = kv.first.as<std::string>();
    if (!known.count(key)) throw ConfigError(where + ": unknown key '" + key + "'");
  }
}

}  // namespace

const std::vector<LimitSpec>& LimitTable() {
  constexpr std::int64_t kMiB = 1 << 20;
  // max_message_mb stays under 2 GiB: gRPC takes it as an int (2048 MiB overflowed into its 4 MiB default).
  static const std::vector<LimitSpec> table = {
      {"max_message_mb", "MiB", 1, 1024, kMiB, nullptr, &Limits::max_message_bytes},
      {"max_samples", "samples", 3, 10000000, 1, nullptr, &Limits::max_samples},
      {"max_image_width", "px", 16, 65535, 1, &Limits::max_image_width, nullptr},
      {"max_image_height", "px", 16, 65535, 1, &Limits::max_image_height, nullptr},
      {"max_image_mb", "MiB", 1, 1024, kMiB, nullptr, &Limits::max_image_bytes},
      {"max_video_mb", "MiB", 1, 65536, kMiB, nullptr, &Limits::max_video_bytes},
      {"max_video_frames", "frames", 2, 10000000, 1, nullptr, &Limits::max_video_frames},
      {"max_keyframes", "images", 3, 1001, 1, &Limits::max_keyframes, nullptr},
      {"max_name_length", "characters", 8, 1024, 1, &Limits::max_name_length, nullptr},
      {"max_observation_px", "px", 16, 65535, 1, &Limits::max_observation_px, nullptr},
      {"max_plan_operations", "operations", 1, 100000, 1, &Limits::max_plan_operations, nullptr},
      {"max_points_per_request", "points", 1000, 100000000, 1, nullptr, &Limits::max_points_per_request},
      {"max_coordinate_m", "m", 1, 100000, 1, &Limits::max_coordinate_m, nullptr},
      {"max_learning_steps", "steps", 10, 100000, 1, &Limits::max_learning_steps, nullptr},
      {"max_learning_k", "components", 1, 100, 1, &Limits::max_learning_k, nullptr},
      {"max_em_iterations", "iterations", 1, 1000000, 1, &Limits::max_em_iterations, nullptr},
      {"max_dmp_tau_s", "s", 1, 86400, 1, &Limits::max_dmp_tau_s, nullptr},
      {"max_dmp_knots", "knots", 100, 100000000, 1, nullptr, &Limits::max_dmp_knots},
      {"max_concurrent_streams", "streams", 1, 100000, 1, &Limits::max_concurrent_streams, nullptr},
      {"max_connection_idle_s", "s", 1, 86400 * 30, 1, &Limits::max_connection_idle_s, nullptr},
      {"max_connection_age_s", "s", 1, 86400 * 365, 1, &Limits::max_connection_age_s, nullptr},
      {"handshake_timeout_s", "s", 1, 3600, 1, &Limits::handshake_timeout_s, nullptr},
      {"keepalive_s", "s", 1, 86400, 1, &Limits::keepalive_s, nullptr},
      {"max_queued_jobs", "jobs", 1, 1000000, 1, &Limits::max_queued_jobs, nullptr},
      {"max_open_files", "fds", 0, 100000000, 1, nullptr, &Limits::max_open_files},
      {"max_memory_mb", "MiB", 64, 1048576, 1, nullptr, &Limits::max_memory_mb},
      {"model_cache_mb", "MiB", 16, 1048576, kMiB, nullptr, &Limits::model_cache_bytes},
      {"watchdog_s", "s", 1, 3600, 1, &Limits::watchdog_s, nullptr},
      {"max_token_lifetime_s", "s", 60, 10LL * 366 * 86400, 1, nullptr, &Limits::max_token_lifetime_s},
  };
  return table;
}

void StorageConfig::ApplyEnvironment() {
  const char* value = std::getenv("SKILL_STORAGE_DSN");
  if (value != nullptr && *value != '\0') {
    dsn = value;
    dsn_from_environment = true;
  }
}

bool IsLoopback(const std::string& listen) {
  std::string host = listen;
  const auto colon = listen.rfind(':');
  if (colon != std::string::npos) host = listen.substr(0, colon);
  if (!host.empty() && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

void ServerConfig::Check() const {
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos || colon + 1 >= listen.size()) {
    throw ConfigError("listen: '" + listen + "' is not HOST:PORT");
  }
  if (!IsLoopback(listen) && !tls.enabled() && !allow_insecure_remote) {
    throw ConfigError("listen: '" + listen + "' is not a loopback address and TLS is off; configure tls.cert and "
                      "tls.key, or set allow_insecure_remote: true to accept plaintext on the network");
  }
  if (tls.enabled() && tls.key_file.empty()) throw ConfigError("tls.key: required with tls.cert");
  if (data_dir.empty()) throw ConfigError("data_dir: empty");
  if (storage.engine != "sqlite" && storage.engine != "postgres") {
    throw ConfigError("storage.engine: '" + storage.engine + "' is not one of sqlite postgres");
  }
  if (storage.engine == "postgres" && storage.dsn.empty()) {
    throw ConfigError("storage.dsn: required with storage.engine postgres (in the file, or in the environment "
                      "variable SKILL_STORAGE_DSN)");
  }
  for (const LimitSpec& spec : LimitTable()) {
    const std::int64_t v = spec.Get(limits);
    if (v < spec.min || v > spec.max) {
      throw ConfigError("limits." + std::string(spec.key) + ": " + std::to_string(v) + " is not in [" +
                        std::to_string(spec.min) + ", " + std::to_string(spec.max) + "] " + spec.unit);
    }
  }
  if (learning_threads < 1 || learning_threads > 64) throw ConfigError("learning.threads: must be in [1, 64]");
  if (compute_threads < 1 || compute_threads > 256) {
    throw ConfigError("compute.threads: " + std::to_string(compute_threads) + " is not in [1, 256]");
  }
  if (!(robot.limit_fraction > 0.0 && robot.limit_fraction <= 1.0)) {
    throw ConfigError("robot.limit_fraction: " + std::to_string(robot.limit_fraction) + ", expected in (0, 1]");
  }
  if (!(robot.max_slowdown >= 1.0 && robot.max_slowdown <= 100.0)) {
    throw ConfigError("robot.max_slowdown: " + std::to_string(robot.max_slowdown) + ", expected in [1, 100]");
  }
  static const std::set<std::string> levels{"trace", "debug", "info", "warn", "error"};
  if (!levels.count(log_level)) throw ConfigError("log.level: '" + log_level + "' is not one of trace debug info warn error");
  if (!metrics_listen.empty() && !IsLoopback(metrics_listen) && !allow_insecure_remote) {
    throw ConfigError("metrics.listen: '" + metrics_listen + "' is not a loopback address; the metrics endpoint is "
                      "plain HTTP without authentication (use 127.0.0.1:PORT, or set allow_insecure_remote)");
  }
}

ServerConfig LoadConfig(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw ConfigError(path + ": cannot open the configuration file");
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": not valid YAML: " + e.what());
  }
  ServerConfig c;
  if (root.IsNull()) return c;
  const std::string w = path + ": ";
  RefuseUnknown(root, {"listen", "data_dir", "allow_insecure_remote", "tls", "limits", "learning", "compute", "log",
                       "robot", "storage", "metrics"},
                path);
  Read(root, "listen", w, &c.listen);
  Read(root, "data_dir", w, &c.data_dir);
  Read(root, "allow_insecure_remote", w, &c.allow_insecure_remote);
  if (const YAML::Node tls = root["tls"]) {
    RefuseUnknown(tls, {"cert", "key", "client_ca"}, w + "tls");
    Read(tls, "cert", w + "tls.", &c.tls.cert_file);
    Read(tls, "key", w + "tls.", &c.tls.key_file);
    Read(tls, "client_ca", w + "tls.", &c.tls.client_ca_file);
  }
  if (const YAML::Node l = root["limits"]) {
    std::set<std::string> known;
    for (const LimitSpec& spec : LimitTable()) known.insert(spec.key);
    RefuseUnknown(l, known, w + "limits");
    for (const LimitSpec& spec : LimitTable()) {
      if (!l[spec.key]) continue;
      // Read as a double first, so that 1e300 or -5 is refused by range, not wrapped or read as another type.
      double v = 0.0;
      Read(l, spec.key, w + "limits.", &v);
      if (!(v >= static_cast<double>(spec.min) && v <= static_cast<double>(spec.max)) || v != std::floor(v)) {
        throw ConfigError(w + "limits." + spec.key + ": " + YAML::Dump(l[spec.key]) + " is not an integer in [" +
                          std::to_string(spec.min) + ", " + std::to_string(spec.max) + "] " + spec.unit);
      }
      spec.Set(c.limits, static_cast<std::int64_t>(v));
    }
  }
  if (const YAML::Node l = root["learning"]) {
    RefuseUnknown(l, {"threads"}, w + "learning");
    Read(l, "threads", w + "learning.", &c.learning_threads);
  }
  if (const YAML::Node l = root["compute"]) {
    RefuseUnknown(l, {"threads"}, w + "compute");
    Read(l, "threads", w + "compute.", &c.compute_threads);
  }
  if (const YAML::Node l = root["robot"]) {
    RefuseUnknown(l, {"model", "limit_fraction", "max_slowdown"}, w + "robot");
    std::string model = c.robot.model;
    Read(l, "model", w + "robot.", &model);
    try {
      c.robot = learning::RobotProfileForModel(model);
    } catch (const std::exception& e) {
      throw ConfigError(w + "robot.model: " + e.what());
    }
    Read(l, "limit_fraction", w + "robot.", &c.robot.limit_fraction);
    Read(l, "max_slowdown", w + "robot.", &c.robot.max_slowdown);
  }
  if (const YAML::Node l = root["storage"]) {
    RefuseUnknown(l, {"engine", "dsn"}, w + "storage");
    Read(l, "engine", w + "storage.", &c.storage.engine);
    Read(l, "dsn", w + "storage.", &c.storage.dsn);
  }
  if (const YAML::Node l = root["metrics"]) {
    RefuseUnknown(l, {"listen"}, w + "metrics");
    Read(l, "listen", w + "metrics.", &c.metrics_listen);
  }
  if (const YAML::Node l = root["log"]) {
    RefuseUnknown(l, {"level", "file"}, w + "log");
    Read(l, "level", w + "log.", &c.log_level);
    Read(l, "file", w + "log.", &c.log_file);
  }
  return c;
}

}  // namespace skill::server
