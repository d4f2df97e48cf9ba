#!/usr/bin/env bash
# Runs every example as written (ctest -R examples runs this with the build tree's programs on PATH).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
for s in offline.sh server.sh own_recording.sh hand_eye.sh; do
  echo "== $s"; bash "$here/$s"
done
echo "== python_client.py"; /usr/bin/python3 "$here/python_client.py"
