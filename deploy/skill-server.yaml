# skill-server configuration. Every key is optional: a missing key keeps the default shown here. An unknown key
# is an error (a typo must not pass silently). Command-line flags (--listen, --data-dir, --allow-insecure-remote)
# override the file.
#
#   skill-server --config deploy/skill-server.yaml

# Where to listen. A non-loopback address needs TLS below, or allow_insecure_remote: true.
listen: 127.0.0.1:50051

# The data directory: the SQLite skill library (skill_library.sqlite3), the first operator token
# (operator.token, mode 0600, written on first start), temporary uploads.
data_dir: ./var

# Accept plaintext connections on a non-loopback address (only on a trusted, isolated cell network).
allow_insecure_remote: false

# TLS: on when cert is set. With client_ca, clients must present a certificate signed by it (mutual TLS).
tls:
  cert: ""        # PEM certificate chain
  key: ""         # PEM private key
  client_ca: ""   # PEM CA bundle for client certificates

limits:
  max_message_mb: 64        # largest gRPC message received (a 1080p PNG is ~3 MB)
  max_samples: 200000       # samples per demonstration
  max_image_width: 8192     # checked from the image header before decoding (decompression bombs)
  max_image_height: 8192
  max_image_mb: 32          # bytes of one image
  max_video_mb: 1024        # bytes of one demonstration video
  max_keyframes: 41         # 2 * eta + 1 keyframes of one demonstration
  # The rest of the limits table (README, "Limits"): each checked before the work it bounds, its range at start.
  max_video_frames: 18000   # frames decoded from one video
  max_name_length: 128
  max_observation_px: 2048  # side of an imported task's observation PNG
  max_plan_operations: 64   # operations of one plan or imported task
  max_points_per_request: 1000000  # points of one plan or trajectory (estimated before it is made)
  max_coordinate_m: 10      # |x|, |y|, |z| of every point a client gives, m
  max_learning_steps: 1000  # LearnSkill parameters.steps and windows
  max_learning_k: 20        # LearnSkill parameters.k_min, k_max
  max_em_iterations: 10000
  max_dmp_tau_s: 600        # an imported skill's phase duration, s
  max_dmp_knots: 200000     # an imported DMP's integration knots
  max_concurrent_streams: 128  # calls in flight per connection
  max_connection_idle_s: 600
  max_connection_age_s: 3600
  handshake_timeout_s: 10
  keepalive_s: 60
  max_queued_jobs: 256      # calls waiting per worker pool
  max_open_files: 0         # soft fd limit at start; 0: the hard limit
  max_memory_mb: 4096       # gRPC's resource quota
  model_cache_mb: 512       # decoded skills, tasks (patches, SIFT features) and rollouts kept; LRU beyond
  watchdog_s: 5             # listener probe interval; 3 failures: exit 3
  max_token_lifetime_s: 31622400  # CreateToken lifetime_s at most this (366 days); 0 there: never expires

learning:
  threads: 1                # workers for LearnSkill, LearnTask and Backup (off the RPC threads)

compute:
  threads: 2                # workers for GeneralizeGoals, GenerateTrajectory and fine or image plans

# The cell's robot (issue 14): every plan is checked against it in joint space before it is returned, each
# operation on its own elbow branch; a pick or place out of its reach is refused with the reason.
robot:
  model: zarm-2140          # the HITBOT Z-Arm 2140 (the only model known so far)
  limit_fraction: 1.0       # joint speeds and accelerations within this fraction of the limits
  max_slowdown: 5.0         # an operation needing more re-timing than this is reported infeasible

# Where the skill library lives (issue 20). sqlite: data_dir/skill_library.sqlite3 (the default, one server).
# postgres: a PostgreSQL database that every replica configured with the same dsn shares. The dsn is a libpq
# connection string or postgresql:// URI; keep its password out of this file: the environment variable
# SKILL_STORAGE_DSN overrides `dsn`, and libpq reads PGPASSWORD or a passfile (PGPASSFILE, ~/.pgpass).
storage:
  engine: sqlite            # sqlite | postgres (also --storage-engine)
  dsn: ""                   # e.g. "host=db.example port=5432 dbname=skills user=skill sslmode=verify-full"

# The Prometheus metrics endpoint (GET http://HOST:PORT/metrics, text format 0.0.4): calls by method and status,
# latency histograms, queue depths, model cache bytes, library size, resident memory. Off unless listen is set;
# loopback only (plain HTTP, no token) unless allow_insecure_remote.
metrics:
  listen: ""                # e.g. 127.0.0.1:9464; empty: off
log:
  level: info               # trace, debug, info, warn, error; one line per call at info
  file: ""                  # empty: stderr
