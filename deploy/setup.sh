#!/usr/bin/env bash
# Installs the Debian bookworm packages the skill server needs to build, test and run.
# Idempotent and non-interactive: packages already present are left alone, so a second run is quick.
# Run as root, or as a user who may use sudo.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git python3
  libeigen3-dev
  libopencv-dev
  libjpeg62-turbo-dev  # vision/image_codec.cc decodes JPEG with libjpeg directly (strict about truncation)
  libprotobuf-dev protobuf-compiler libgrpc++-dev protobuf-compiler-grpc
  libspdlog-dev libfmt-dev
  libsqlite3-dev libssl-dev openssl
  libpq-dev postgresql  # the PostgreSQL engine (libpq); the tests start a private cluster of their own
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev nlohmann-json3-dev libyaml-cpp-dev
  help2man dpkg-dev
  curl jq                       # the README's commands (the metrics endpoint, robot-agent's JSON); readme_test runs them
  python3-grpcio python3-protobuf python3-numpy  # the Python client (trajectories as numpy arrays)
  libcpp-httplib-dev            # skill-server's metrics endpoint (Prometheus text over HTTP)
  python3-matplotlib chromium fonts-dejavu-core  # skill-paper's figures; the report's headless-browser test
  libmujoco-dev libqhull-dev
  clang-14 libclang-rt-14-dev   # fuzz/run.sh: libFuzzer, ASan, UBSan
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} Debian packages present"
  exit 0
fi

sudo=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "setup: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  sudo="sudo"
fi

echo "setup: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -q
$sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "setup: done"
