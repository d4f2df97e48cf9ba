#!/usr/bin/env bash
# The README's main job: installs what is missing, builds, and runs the end-to-end demo.
#   deploy/demo.sh [--out DIR] [--seed S]
# For now the demo is the trajectory side of the paper: 10 simulated demonstrations are segmented and
# learned into a three-phase skill, which is generalised to new initial, pick, place and final points.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
deploy/setup.sh >&2
jobs=$(nproc 2>/dev/null || echo 2)
cmake --preset release >/dev/null
cmake --build --preset release -j "$jobs" --target skill-demo >&2
exec build/release/client/skill-demo "$@"
