#!/bin/sh
# Builds the libFuzzer targets with clang (build/fuzz, ASan + UBSan) and runs each for SECONDS (default 600: the
# campaign; CI passes a few seconds), with a corpus seeded from the repository's real files (build/fuzz/corpus/T).
# Without clang and libclang-rt-14-dev it says so and exits 77 (ctest's "skipped").
#   fuzz/run.sh [--seconds N] [--jobs J] [TARGET...]
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
seconds=600
jobs=2
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    *) break ;;
  esac
done
targets=${*:-"fuzz_trajectory_reader fuzz_calibration_yaml fuzz_image_decode fuzz_server_config fuzz_request_checks fuzz_skill_import fuzz_task_import fuzz_request_fields"}
cxx=$(command -v clang++-14 || command -v clang++ || true)
if [ -z "$cxx" ] || ! ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1; then
  echo "fuzz: skipped: clang and libclang-rt-14-dev are needed (deploy/setup.sh installs them)"
  exit 77
fi
build=${SKILL_FUZZ_BUILD:-$root/build/fuzz}  # another directory: a second build beside a running campaign
launcher=""
command -v ccache >/dev/null && launcher="-DCMAKE_CXX_COMPILER_LAUNCHER=ccache"
# shellcheck disable=SC2086
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" $launcher \
  -DSKILL_FUZZ=ON -DSKILL_BUILD_TESTS=OFF -DSKILL_BUILD_BENCHMARKS=OFF >"$build.cmake.log" 2>&1 ||
  { cat "$build.cmake.log"; exit 1; }
# shellcheck disable=SC2086
cmake --build "$build" -j "$jobs" --target $targets

seed() {  # seed TARGET FILE...
  dir=$build/corpus/$1
  shift
  mkdir -p "$dir"
  for f in "$@"; do [ -f "$f" ] && cp "$f" "$dir/" 2>/dev/null || true; done
}
data=$root/tests/data
seed fuzz_trajectory_reader $(find "$data/human-assembly" -name '*.txt' | head -20) $(find "$data" -name '*.csv' | head -20)
printf 't,x,y,z\n0,0.1,0.2,0.3\n0.1,0.1,0.2,0.3\n' >"$build/corpus/fuzz_trajectory_reader/min.csv"
seed fuzz_calibration_yaml $(find "$data" "$root/tests" -name '*.yaml' -o -name '*.yml' | head -20)
# Regressions: every input a campaign found (tests/data/fuzz/TARGET-PREFIX_*) runs first, on its own.
printf '%%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ntable_z: 0.0\n' >"$build/corpus/fuzz_calibration_yaml/min.yaml"
seed fuzz_image_decode "$data/opencv-samples/box.png" $(find "$data/chessboard" -name '*.jpg' | head -3)
seed fuzz_server_config "$root/deploy/skill-server.yaml"
seed fuzz_request_checks "$data/opencv-samples/H1to3p.xml"
printf 'RIFF\0\0\0\0AVI LIST' >"$build/corpus/fuzz_request_checks/avi"
printf '#EXTM3U\n#EXTINF:1,\nfile:///etc/hostname\n' >"$build/corpus/fuzz_request_checks/m3u"
# The committed corpus of each target (tests/data/fuzz/corpus/T: seeds and what earlier campaigns kept, the inputs
# its ctest replay runs) seeds every campaign too.
for t in $targets; do
  if [ -d "$data/fuzz/corpus/$t" ]; then seed "$t" "$data/fuzz/corpus/$t"/*; fi
done

status=0
for t in $targets; do
  prefix=${t#fuzz_}; prefix=${prefix%%_*}
  for f in "$data"/fuzz/"$prefix"_*; do
    [ -f "$f" ] || continue
    "$build/fuzz/$t" "$f" >"$build/$t.regression.log" 2>&1 || { echo "fuzz: $t: regression $f FAILS"; status=1; }
  done
  mkdir -p "$build/corpus/$t" "$build/findings/$t"
  echo "fuzz: $t for $seconds s"
  if ! "$build/fuzz/$t" -max_total_time="$seconds" -max_len=1048576 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
      -print_final_stats=1 -artifact_prefix="$build/findings/$t/" "$build/corpus/$t" >"$build/$t.log" 2>&1; then
    echo "fuzz: $t FOUND A CRASH OR LEAK: $build/$t.log, $build/findings/$t/"
    tail -40 "$build/$t.log"
    status=1
  fi
  grep -E "stat::number_of_executed_units|stat::average_exec_per_sec|cov:" "$build/$t.log" | tail -3 | sed "s/^/fuzz: $t: /"
done
exit $status
