#!/usr/bin/env bash
# A skill server of its own on a free port with a temporary data directory: upload demonstrations, learn the
# skill, generate one phase, list what is stored, back the library up. Stops the server at the end.
set -euo pipefail
work=$(mktemp -d); cd "$work"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
skill-server --data-dir var --listen "127.0.0.1:$port" > server.out 2> server.log &
server=$!
trap 'kill $server 2>/dev/null; wait $server 2>/dev/null; rm -rf "$work"' EXIT
for _ in $(seq 100); do grep -q '^listening on' server.out 2>/dev/null && break; sleep 0.1; done

export SKILL_SERVER=127.0.0.1:$port SKILL_TOKEN=$(cat var/operator.token)
skillctl simulate demos --count 10 --seed 2 --out demos
skillctl demo upload peg demos/demo_*.csv
skillctl skill learn peg
skillctl generate peg --phase arrive-place --start 0.3,-0.14,0.03 --goal 0.28,0.15,0.05 --csv > phase.csv
skillctl skill list --json
skillctl demo list peg --json > demos.json
skillctl backup --out library-backup.sqlite3
test -s library-backup.sqlite3
echo "server: ok ($(($(wc -l < phase.csv) - 1)) points in the phase)"
