#!/usr/bin/env bash
# The README's main job: installs what is missing, builds, and runs the whole product end to end on the
# simulated cell: skill-server learns the skill from 10 simulated demonstrations and the task from a simulated
# demonstration video, then robot-agent assembles the paper's six experiments in scara-sim's MuJoCo physics,
# and the run's Table 7 and Tables 2-3 are printed.
#   deploy/demo.sh [--out DIR] [--seed S] [--mode physics|kinematic] [--scenes rendered|photo] [--experiments N...]
# --scenes photo: the top camera sees the cell in the photographic style (textures from real photographs, and a
# real camera's noise, blur, JPEG, lighting gradient and flicker, a distractor), in the demonstration video and
# in every scene.
# --out DIR also writes DIR/summary.json and DIR/skill.json (the run's files in DIR/run). Every process the demo
# starts is stopped at its end, also on Ctrl-C.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
deploy/setup.sh >&2
jobs=$(nproc 2>/dev/null || echo 2)
cmake --preset release >/dev/null
# The programs, the Python package (build/release/python) and what the README's "Measured" quotes.
targets=(skill-demo skill-server skillctl scara-sim robot-agent python_stubs)
[ -f build/release/bench/CMakeFiles/bench_learning.dir/build.make ] && targets+=(bench_learning skill-report goal-report)
cmake --build --preset release -j "$jobs" --target "${targets[@]}" >&2
exec build/release/client/skill-demo "$@"
