#!/usr/bin/env bash
# Bringing your own recording. skillctl reads CSV with the header t,x,y,z (seconds; metres in the robot base
# frame), one sample a line; any tracker's export can be turned into it. Here: a made-up export with columns
# frame,x_mm,y_mm,z_mm at 30 frames per second becomes t,x,y,z in metres, and is segmented. Recordings of the
# human-assembly data set (T x 18 columns, no times) are read as they are with --format human-assembly.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; cd "$work"

# A tracker's export (here made from a simulated demonstration, to have something realistic).
skillctl simulate demos --count 1 --seed 5 --out sim
python3 - <<'PY'
import csv
rows = list(csv.DictReader(open("sim/demo_000.csv")))
with open("tracker_export.csv", "w") as out:
    out.write("frame,x_mm,y_mm,z_mm\n")
    for i, r in enumerate(rows):
        out.write(f"{i},{1000 * float(r['x']):.2f},{1000 * float(r['y']):.2f},{1000 * float(r['z']):.2f}\n")
PY
# The conversion: frame / rate -> t, millimetres -> metres.
awk -F, -v rate=15 'NR == 1 { print "t,x,y,z"; next } { printf "%.6f,%.6f,%.6f,%.6f\n", $1 / rate, $2 / 1000, $3 / 1000, $4 / 1000 }' \
    tracker_export.csv > my_demo.csv
skillctl segment my_demo.csv --rate 15 --json > segments.json
python3 -c 'import json; print("my_demo.csv:", [p["name"] for p in json.load(open("segments.json"))["demos"][0]["phases"]])'

# The human-assembly format: one multi-operation recording, split into pick-and-place operations.
trial="$here/../tests/data/human-assembly/Task2/Human1/trial1.txt"
if [ -f "$trial" ]; then
  skillctl split "$trial" --format human-assembly --column right-wrist --rate 30
fi
echo "own_recording: ok"
