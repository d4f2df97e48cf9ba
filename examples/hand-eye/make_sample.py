#!/usr/bin/env python3
"""Writes the sample hand-eye files of examples/hand-eye (seeded, so the files are reproducible):

  poses.yaml        12 stations of a SCARA (Z-Arm 2140 reach) holding a chessboard 2 cm below its flange:
                    base_T_gripper (the arm's forward kinematics) and camera_T_target (what solvePnP would
                    measure, with 0.2 mm and 0.02 deg of seeded noise), metres, OpenCV FileStorage YAML;
  intrinsics.yaml   the top camera's intrinsics (1920 x 1080, f = 1400 px), base_T_camera identity, table_z 0:
                    what `skillctl calibrate camera` writes before `calibrate hand-eye`;
  truth.yaml        the base_T_camera these poses were made from, to compare the calibration with.

    /usr/bin/python3 examples/hand-eye/make_sample.py examples/hand-eye
"""
import math
import sys

import numpy as np

out = sys.argv[1] if len(sys.argv) > 1 else "."
rng = np.random.default_rng(18)


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_axis(axis, a):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * k @ k


def pose(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


# The camera 1.1 m above the base's table, looking straight down (its z along the base's -z), slightly turned.
base_T_camera = pose(rot_z(0.03) @ np.diag([1.0, -1.0, -1.0]), [0.30, 0.02, 1.10])
# The board hangs 2 cm below the flange, 1 cm off its axis, its face up (towards the camera).
gripper_T_target = pose(rot_z(0.2), [0.01, -0.005, -0.02])

stations = []
for k in range(12):
    x, y = 0.22 + 0.16 * rng.random(), -0.20 + 0.40 * rng.random()
    z = 0.05 + 0.15 * rng.random()
    yaw = -1.2 + 2.4 * rng.random()
    base_T_gripper = pose(rot_z(yaw), [x, y, z])
    camera_T_target = np.linalg.inv(base_T_camera) @ base_T_gripper @ gripper_T_target
    noise = pose(rot_axis(rng.normal(size=3), math.radians(0.02) * rng.normal()), 0.0002 * rng.normal(size=3))
    stations.append((base_T_gripper, camera_T_target @ noise))


def matrix(m, indent="   "):
    rows, cols = m.shape
    data = ", ".join(f"{v:.10g}" for v in m.ravel())
    return f"!!opencv-matrix\n{indent}rows: {rows}\n{indent}cols: {cols}\n{indent}dt: d\n{indent}data: [ {data} ]\n"


with open(f"{out}/poses.yaml", "w") as f:
    f.write("%YAML:1.0\n---\n# A sample for `skillctl calibrate hand-eye --method scara --target-z-offset -0.02`\n"
            "# (made by make_sample.py; metres; a_T_b maps frame-b points into frame a).\n")
    for key, index in (("base_T_gripper", 0), ("camera_T_target", 1)):
        f.write(f"{key}:\n")
        for s in stations:
            f.write("   - " + matrix(s[index], "      "))
with open(f"{out}/intrinsics.yaml", "w") as f:
    k = np.array([[1400.0, 0, 959.5], [0, 1400.0, 539.5], [0, 0, 1]])
    f.write("%YAML:1.0\n---\ncamera_matrix: " + matrix(k) + "distortion_coefficients: " + matrix(np.zeros((1, 5))) +
            "base_T_camera: " + matrix(np.eye(4)) + "table_z: 0.\nimage_width: 1920\nimage_height: 1080\n")
with open(f"{out}/truth.yaml", "w") as f:
    f.write("%YAML:1.0\n---\nbase_T_camera: " + matrix(base_T_camera) + "gripper_T_target: " + matrix(gripper_T_target))
