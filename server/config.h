// skill-server's configuration: one YAML file (deploy/skill-server.yaml documents every key) for the listen
// address, data directory, TLS, limits, learning and logging; command-line flags override it.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "robot/arm_check.h"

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

// Every limit of the server, each enforced before the work it bounds (README, "Limits"). The YAML key of each is in
// LimitTable(), with its unit and the range Check() accepts.
struct Limits {
  std::int64_t max_message_bytes = 64 << 20;  ///< largest gRPC message received
  std::int64_t max_samples = 200000;          ///< per demonstration
  int max_image_width = 8192;                 ///< checked from the image header, before decoding
  int max_image_height = 8192;
  std::int64_t max_image_bytes = 32 << 20;
  std::int64_t max_video_bytes = 1LL << 30;
  std::int64_t max_video_frames = 18000;      ///< frames decoded from one video (10 min at 30 fps)
  int max_keyframes = 41;                     ///< 2 * 20 + 1
  int max_name_length = 128;
  int max_observation_px = 2048;              ///< side of an imported task's observation PNG (header, before decoding)
  // Work per request.
  int max_plan_operations = 64;                ///< operations of one PlanTask
  std::int64_t max_points_per_request = 1000000;  ///< points one plan or trajectory would have (estimated before)
  int max_coordinate_m = 10;                   ///< |x|, |y|, |z| of every goal, start and point given, m
  int max_learning_steps = 1000;               ///< LearnSkill parameters.steps
  int max_learning_k = 20;                     ///< LearnSkill parameters.k_max
  int max_em_iterations = 10000;               ///< LearnSkill parameters.em_max_iterations
  int max_dmp_tau_s = 600;                     ///< duration of an imported skill's phase, s
  std::int64_t max_dmp_knots = 200000;         ///< integration knots of an imported DMP (knots_per_width / width)
  // Connections and queues.
  int max_concurrent_streams = 128;            ///< calls in flight per connection (HTTP/2 SETTINGS)
  int max_connection_idle_s = 600;             ///< a connection without calls is closed after this
  int max_connection_age_s = 3600;             ///< any connection is asked to go away after this (GOAWAY, 60 s grace)
  int handshake_timeout_s = 10;                ///< a connection that does not finish its handshake is closed
  int keepalive_s = 60;                        ///< the server pings an idle transport this often (20 s to answer)
  int max_queued_jobs = 256;                   ///< jobs waiting per worker pool (learning, compute)
  std::int64_t max_open_files = 0;             ///< soft fd limit at start; 0: raise it to the hard limit
  std::int64_t max_memory_mb = 4096;           ///< gRPC's resource quota (buffers of all connections)
  std::int64_t model_cache_bytes = 512LL << 20;  ///< decoded skills, tasks and rollouts kept (ModelCache), LRU
  int watchdog_s = 5;                          ///< the listener is probed this often; 3 failures in a row: exit 3
  std::int64_t max_token_lifetime_s = 366LL * 86400;  ///< CreateToken lifetime_s (0 there: never expires)
};

/// One row of the limits table: the YAML key under `limits:`, its unit, the range Check() accepts and where the
/// value lives (exactly one of i32 / i64 is set; `scale` converts the key's unit into the field's).
struct LimitSpec {
  const char* key;
  const char* unit;
  std::int64_t min;
  std::int64_t max;
  std::int64_t scale;
  int Limits::*i32;
  std::int64_t Limits::*i64;
  /// The value in the key's unit.
  std::int64_t Get(const Limits& l) const { return (i32 ? l.*i32 : l.*i64) / scale; }
  void Set(Limits& l, std::int64_t v) const {
    if (i32) l.*i32 = static_cast<int>(v * scale); else l.*i64 = v * scale;
  }
};
/// Every limit of Limits, in the order of the README's table.
const std::vector<LimitSpec>& LimitTable();

/// Where the skill library lives (`storage:` in the YAML). sqlite: data_dir/skill_library.sqlite3, the default;
/// postgres: the database `dsn` names, shared by every replica configured with it. The dsn (a libpq connection
/// string or postgresql:// URI) may come from the environment variable SKILL_STORAGE_DSN instead (it wins over the
/// file), and its password from libpq's own PGPASSWORD or PGPASSFILE; it is never logged.
struct StorageConfig {
  std::string engine = "sqlite";  ///< sqlite | postgres
  std::string dsn;
  bool dsn_from_environment = false;  ///< set by ApplyEnvironment when SKILL_STORAGE_DSN gave the dsn
  /// Takes the dsn from SKILL_STORAGE_DSN when it is set (and not empty).
  void ApplyEnvironment();
};

struct ServerConfig {
  std::string listen = "127.0.0.1:50051";
  std::string data_dir = "./var";
  /// A listen address other than loopback without TLS is refused unless this is set.
  bool allow_insecure_remote = false;
  TlsConfig tls;
  Limits limits;
  int learning_threads = 1;     ///< workers that run LearnSkill and LearnTask, off the RPC threads
  int compute_threads = 2;      ///< workers that generalise and plan (GeneralizeGoals, GenerateTrajectory, PlanTask)
  std::string log_level = "info";  ///< trace, debug, info, warn, error
  std::string log_file;            ///< empty: stderr
  /// Issue 14: the cell's robot, against which every plan is checked in joint space before it is returned (a
  /// server serves one cell's arm; `robot:` in the YAML: model, limit_fraction, max_slowdown).
  learning::RobotProfile robot;
  StorageConfig storage;
  /// `metrics: listen:` (or --metrics-listen): HOST:PORT of the Prometheus metrics endpoint (GET /metrics, plain
  /// HTTP); empty, the default: no endpoint. Loopback only, unless allow_insecure_remote.
  std::string metrics_listen;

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
