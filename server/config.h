// skill-server's configuration: one YAML file (deploy/skill-server.yaml documents every key) for the listen
// address, data directory, TLS, limits, learning and logging; command-line flags override it.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

#include "learning/arm_check.h"

namespace skill::server {

/// A configuration that cannot be used; the message names the file, the key and the value.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TlsConfig {
  std::string cert_file;       ///< PEM server certificate chain; TLS is on when set
  std::string key_file;        ///< PEM private key
  std::string client_ca_file;  ///< optional: require client certificates signed by this CA
  bool enabled() const { return !cert_file.empty(); }
};

struct Limits {
  std::int64_t max_message_bytes = 64 << 20;  ///< largest gRPC message received
  std::int64_t max_samples = 200000;          ///< per demonstration
  int max_image_width = 8192;                 ///< checked from the image header, before decoding
  int max_image_height = 8192;
  std::int64_t max_image_bytes = 32 << 20;
  std::int64_t max_video_bytes = 1LL << 30;
  int max_keyframes = 41;                     ///< 2 * 20 + 1
  int max_name_length = 128;
};

struct ServerConfig {
  std::string listen = "127.0.0.1:50051";
  std::string data_dir = "./var";
  /// A listen address other than loopback without TLS is refused unless this is set.
  bool allow_insecure_remote = false;
  TlsConfig tls;
  Limits limits;
  int learning_threads = 1;     ///< workers that run LearnSkill and LearnTask, off the RPC threads
  std::string log_level = "info";  ///< trace, debug, info, warn, error
  std::string log_file;            ///< empty: stderr
  /// Issue 14: the cell's robot, against which every plan is checked in joint space before it is returned (a
  /// server serves one cell's arm; `robot:` in the YAML: model, limit_fraction, max_slowdown).
  learning::RobotProfile robot;

  /// Throws ConfigError unless every value is in range and the listen address is allowed (loopback, TLS, or
  /// allow_insecure_remote).
  void Check() const;
};

/// Reads `path` (YAML). Keys not given keep their defaults; an unknown key is an error (a typo must not pass
/// silently). Throws ConfigError naming the file and the key. Call Check() once flags have overridden it.
ServerConfig LoadConfig(const std::string& path);

/// True if `listen` (host:port) names a loopback interface (127.x.x.x, ::1, localhost).
bool IsLoopback(const std::string& listen);

}  // namespace skill::server
