#!/usr/bin/env bash
# Hand-eye (eye-to-hand) calibration from the sample poses file: a SCARA holding a chessboard at 12 stations
# (examples/hand-eye/poses.yaml, made by make_sample.py with a known camera pose), the camera's intrinsics from
# examples/hand-eye/intrinsics.yaml; the camera pose found is compared with the one the poses were made from.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; cd "$work"

skillctl calibrate hand-eye --calibration "$here/hand-eye/intrinsics.yaml" --poses "$here/hand-eye/poses.yaml" \
         --method scara --target-z-offset -0.02 --out calibration.yaml > hand_eye.txt
tail -n 4 hand_eye.txt

/usr/bin/python3 - "$here/hand-eye/truth.yaml" calibration.yaml <<'PY'
import re, sys
def base_T_camera(path):
    text = open(path).read()
    block = text[text.index("base_T_camera"):]
    return [float(v) for v in re.search(r"data: *\[([^\]]*)\]", block, re.S).group(1).split(",")]
truth, found = base_T_camera(sys.argv[1]), base_T_camera(sys.argv[2])
error_mm = 1000 * max(abs(truth[i] - found[i]) for i in (3, 7, 11))
print(f"camera position off by at most {error_mm:.3f} mm from the pose the sample was made from")
assert error_mm < 1.0, error_mm
PY
echo "hand-eye: ok"
