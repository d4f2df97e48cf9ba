#!/usr/bin/env bash
# The trajectory side of the paper on files, no server: simulated demonstrations, Algorithm 1, GMM-GMR-DMP
# learning, one phase to new points, a whole two-operation task.
set -euo pipefail
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; cd "$work"

skillctl simulate demos --count 10 --seed 1 --out demos
skillctl segment demos/demo_000.csv --json > segment.json
skillctl learn demos/demo_*.csv --out skill.json
skillctl rollout skill.json --phase arrive-place --start 0.3,-0.14,0.03 --goal 0.28,0.15,0.05 --csv > phase.csv
skillctl task skill.json --initial 0.15,-0.3,0.15 --pick 0.3,-0.14,0.03 --place 0.28,0.15,0.05 \
         --pick 0.32,-0.1,0.03 --place 0.25,0.1,0.05 --final 0.15,0.3,0.15 --json > task.json

python3 - <<'PY'
import csv, json
phases = json.load(open("segment.json"))["demos"][0]["phases"]
print("phases of demo_000:", [(p["name"], round(p["start_s"], 2), round(p["end_s"], 2)) for p in phases])
rows = list(csv.DictReader(open("phase.csv")))
print(f"arrive-place: {len(rows)} points, ends at", [round(float(rows[-1][k]), 3) for k in "xyz"])
PY
echo "offline: ok"
