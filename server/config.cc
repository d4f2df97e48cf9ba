#include "server/config.h"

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
    const std::string key = kv.first.as<std::string>();
    if (!known.count(key)) throw ConfigError(where + ": unknown key '" + key + "'");
  }
}

}  // namespace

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
  if (limits.max_message_bytes < (1 << 20)) throw ConfigError("limits.max_message_mb: must be >= 1");
  if (limits.max_samples < 3) throw ConfigError("limits.max_samples: must be >= 3");
  if (limits.max_image_width < 16 || limits.max_image_height < 16) throw ConfigError("limits.max_image_*: must be >= 16");
  if (limits.max_keyframes < 3) throw ConfigError("limits.max_keyframes: must be >= 3");
  if (learning_threads < 1 || learning_threads > 64) throw ConfigError("learning.threads: must be in [1, 64]");
  if (!(robot.limit_fraction > 0.0 && robot.limit_fraction <= 1.0)) {
    throw ConfigError("robot.limit_fraction: " + std::to_string(robot.limit_fraction) + ", expected in (0, 1]");
  }
  if (!(robot.max_slowdown >= 1.0 && robot.max_slowdown <= 100.0)) {
    throw ConfigError("robot.max_slowdown: " + std::to_string(robot.max_slowdown) + ", expected in [1, 100]");
  }
  static const std::set<std::string> levels{"trace", "debug", "info", "warn", "error"};
  if (!levels.count(log_level)) throw ConfigError("log.level: '" + log_level + "' is not one of trace debug info warn error");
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
  RefuseUnknown(root, {"listen", "data_dir", "allow_insecure_remote", "tls", "limits", "learning", "log", "robot"},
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
    RefuseUnknown(l, {"max_message_mb", "max_samples", "max_image_width", "max_image_height", "max_image_mb",
                      "max_video_mb", "max_keyframes"},
                  w + "limits");
    std::int64_t mb = c.limits.max_message_bytes >> 20;
    Read(l, "max_message_mb", w + "limits.", &mb);
    c.limits.max_message_bytes = mb << 20;
    Read(l, "max_samples", w + "limits.", &c.limits.max_samples);
    Read(l, "max_image_width", w + "limits.", &c.limits.max_image_width);
    Read(l, "max_image_height", w + "limits.", &c.limits.max_image_height);
    mb = c.limits.max_image_bytes >> 20;
    Read(l, "max_image_mb", w + "limits.", &mb);
    c.limits.max_image_bytes = mb << 20;
    mb = c.limits.max_video_bytes >> 20;
    Read(l, "max_video_mb", w + "limits.", &mb);
    c.limits.max_video_bytes = mb << 20;
    Read(l, "max_keyframes", w + "limits.", &c.limits.max_keyframes);
  }
  if (const YAML::Node l = root["learning"]) {
    RefuseUnknown(l, {"threads"}, w + "learning");
    Read(l, "threads", w + "learning.", &c.learning_threads);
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
  if (const YAML::Node l = root["log"]) {
    RefuseUnknown(l, {"level", "file"}, w + "log");
    Read(l, "level", w + "log.", &c.log_level);
    Read(l, "file", w + "log.", &c.log_file);
  }
  return c;
}

}  // namespace skill::server
