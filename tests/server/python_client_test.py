"""The Python client (client/python/skill_client.py) against the real skill-server process (acceptance 6 of the
server issue): it uploads demonstrations, learns the skill, imports a task and plans it with explicit goals; and
the server's refusals arrive as SkillServerError with the status code name and the server's message.

Run by ctest (tests/CMakeLists.txt), or by hand from the repository root:
    SKILL_BINARY_DIR=build/release PYTHONPATH=build/release/python:client/python \
        /usr/bin/python3 tests/server/python_client_test.py
"""

from __future__ import annotations

import csv
import json
import math
import os
import select
import shutil
import struct
import subprocess
import tempfile
import time
import unittest
import zlib
from pathlib import Path
from typing import List, Tuple

from google.protobuf import json_format

import skill_client
from skill_client import SkillServerError, skill_pb2

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release"))
SERVER = BINARY_DIR / "server" / "skill-server"
SKILLCTL = BINARY_DIR / "client" / "skillctl"

SKILL = "peg-in-hole"
TASK = "pegs"
DT = 0.02
INITIAL = (0.15, -0.30, 0.15)
FINAL = (0.15, 0.30, 0.15)
# Four operations inside the SCARA's reach, as the simulated cell lays them out: (pick, place), base frame, m.
GOALS = [((0.30 + 0.04 * (i % 2), -0.05 + 0.04 * (i // 2), 0.03), (0.25, -0.10 + 0.05 * i, 0.035)) for i in range(4)]


def start_server(data_dir: Path) -> Tuple[subprocess.Popen, str]:
    """Starts skill-server on 127.0.0.1 port 0 and returns it with the address it printed."""
    data_dir.mkdir(parents=True, exist_ok=True)
    log = open(data_dir / "server.log", "wb")
    process = subprocess.Popen([str(SERVER), "--data-dir", str(data_dir), "--listen", "127.0.0.1:0"],
                               stdout=subprocess.PIPE, stderr=log)
    log.close()
    deadline = time.monotonic() + 20.0
    line = b""
    # Raw reads of the pipe: a buffered read would take more than the line and hide it from select().
    fd = process.stdout.fileno()
    while time.monotonic() < deadline and b"\n" not in line:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            data = os.read(fd, 4096)
            if not data:
                break
            line += data
    text = line.decode().split("\n")[0].strip()
    if not text.startswith("listening on "):
        process.kill()
        process.wait()
        process.stdout.close()
        raise RuntimeError(f"skill-server did not report its address (got {text!r}); see {data_dir}/server.log")
    return process, text.split()[-1]


def stop_server(process: subprocess.Popen) -> None:
    """Stops a server from start_server: SIGTERM, then SIGKILL after 10 s."""
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    process.stdout.close()


def simulated_demonstrations(out: Path, count: int) -> List[List[List[float]]]:
    """`skillctl simulate demos`: the simulated demonstrator's recordings, as columns t, x, y, z."""
    subprocess.run([str(SKILLCTL), "simulate", "demos", "--count", str(count), "--out", str(out)], check=True,
                   stdout=subprocess.DEVNULL)
    demos = []
    for path in sorted(out.glob("demo_*.csv")):
        with open(path, newline="") as f:
            rows = [[float(v) for v in row] for row in list(csv.reader(f))[1:]]
        demos.append([list(column) for column in zip(*rows)])
    return demos


def png_bgra(width: int, height: int, seed: int) -> bytes:
    """A small 8-bit BGRA PNG of deterministic texture, alpha 255 (every pixel usable for features)."""
    state = seed * 2654435761 % 2**32 or 1
    raw = bytearray()
    for _ in range(height):
        raw.append(0)  # filter: none
        for _ in range(width):
            state = (state * 1103515245 + 12345) % 2**31
            grey = state >> 23
            raw += bytes((grey, grey, grey, 255))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)  # 8-bit RGBA
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(bytes(raw))) + \
        chunk(b"IEND", b"")


def synthetic_task_json() -> str:
    """A four-operation task in the protobuf JSON that ExportTask and `skillctl goals learn` write. Planning with
    explicit goals uses only its initial and final points; its observations are small synthetic patches (learning
    a task from rendered keyframes takes ~10 s, the C++ end-to-end test covers it)."""
    task = skill_pb2.Task(name=TASK, image_width=1920, image_height=1080, source="keyframes")
    p = task.parameters
    p.pick_frame_px, p.place_frame_px = 120, 300
    for field, value in (("initial_point", INITIAL), ("final_point", FINAL), ("pick_offset", (0, 0, -0.02)),
                         ("peg_offset", (0, 0, -0.02))):
        getattr(p, field).CopyFrom(skill_pb2.Vector3(x=value[0], y=value[1], z=value[2]))
    p.pick_surface_m, p.place_surface_m, p.base_surface_m = 0.05, 0.055, 0.03
    p.change_threshold, p.min_change_area_px = 30.0, 200
    for i in range(4):
        op = task.operations.add(operation=i + 1, pick_area_px=900.0, place_area_px=900.0)
        for observation, side, keyframe in ((op.pre_pick, 32, 2 * i), (op.peg_in_hole, 48, 2 * i + 2)):
            observation.png = png_bgra(side, side, seed=10 * i + side)
            observation.width = observation.height = side
            observation.centre.u = observation.centre.v = side / 2
            observation.origin.u, observation.origin.v = 900.0 + 100 * i, 500.0
            observation.keyframe = keyframe
        op.pick_px.u, op.pick_px.v = 900.0 + 100 * i + 16, 516.0
        op.place_px.u, op.place_px.v = 900.0 + 100 * i + 24, 524.0
    return json_format.MessageToJson(task)


def distance(a, b) -> float:
    return math.dist((a.x, a.y, a.z), b)


class PythonClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.dir = Path(tempfile.mkdtemp(prefix="skill_python_client_test_"))
        cls.addClassCleanup(shutil.rmtree, cls.dir, ignore_errors=True)
        cls.server, cls.address = start_server(cls.dir / "data")
        cls.addClassCleanup(cls.stop_server)
        cls.token = (cls.dir / "data" / "operator.token").read_text().strip()
        cls.client = skill_client.connect(cls.address, cls.token)
        cls.addClassCleanup(cls.client.close)

    @classmethod
    def stop_server(cls) -> None:
        stop_server(cls.server)

    def test_health_reports_serving(self) -> None:
        """Verifies that health() answers SERVING from the running server."""
        self.assertEqual(self.client.health(), "SERVING")

    def test_uploads_learns_imports_and_plans_with_explicit_goals(self) -> None:
        """Verifies that demonstrations uploaded through the client are stored sample for sample, that the skill
        learns from them with progress, and that a plan with explicit goals runs from the task's initial point
        through every pick and place (gripper closing and opening there) to its final point, every dt seconds."""
        demos = simulated_demonstrations(self.dir / "demos", 4)
        self.assertEqual(len(demos), 4)
        for k, (t, x, y, z) in enumerate(demos):
            info = self.client.upload_demonstration(SKILL, t, x, y, z, rate_hz=15.0, source=f"demo_{k:03d}.csv")
            self.assertGreater(info.id, 0)
            self.assertEqual(info.skill, SKILL)
            self.assertEqual(info.samples, len(t))
            self.assertEqual(info.frame, skill_pb2.FRAME_BASE)
        self.assertEqual([d.samples for d in self.client.list_demonstrations(SKILL)], [len(d[0]) for d in demos])

        progress = []
        skill = self.client.learn_skill(SKILL, on_progress=lambda stage, fraction: progress.append(fraction))
        self.assertEqual(skill.name, SKILL)
        self.assertEqual(skill.version, 1)
        self.assertEqual([p.phase for p in skill.primitives],
                         [skill_pb2.PHASE_APPROACH_PICK, skill_pb2.PHASE_ARRIVE_PLACE, skill_pb2.PHASE_WITHDRAW])
        self.assertEqual(skill.report.demonstrations, 4)
        self.assertGreaterEqual(len(progress), 2)
        self.assertEqual(progress, sorted(progress))

        task = self.client.import_task(synthetic_task_json())
        self.assertEqual((task.name, task.version, len(task.operations)), (TASK, 1, 4))

        header, points = self.client.plan_task(TASK, SKILL, goals=GOALS, gripper_rotations_rad=[0.1, 0.2, 0.3, 0.4],
                                               dt=DT)
        self.assertEqual((header.task, header.task_version, header.skill, header.skill_version), (TASK, 1, SKILL, 1))
        self.assertAlmostEqual(header.dt, DT)
        self.assertEqual(header.points, len(points))
        self.assertGreater(len(points), 100)
        self.assertEqual([g.operation for g in header.goals.operations], [1, 2, 3, 4])
        self.assertLess(distance(points[0].position, INITIAL), 1e-9)
        self.assertLess(distance(points[-1].position, FINAL), 1e-3)
        # Every dt seconds, except where a phase ends between two ticks (its last step is shorter): at most one
        # short step per phase.
        steps = [b.t - a.t for a, b in zip(points, points[1:])]
        self.assertTrue(all(0.0 < s <= DT + 1e-9 for s in steps), (min(steps), max(steps)))
        self.assertLessEqual(sum(1 for s in steps if abs(s - DT) > 1e-9), 12)
        # Operations in order, each through its three phases in order.
        sequence = [(p.operation, p.phase) for p in points]
        runs = [s for i, s in enumerate(sequence) if i == 0 or s != sequence[i - 1]]
        self.assertEqual(runs, [(op, phase) for op in (1, 2, 3, 4) for phase in
                                (skill_pb2.PHASE_APPROACH_PICK, skill_pb2.PHASE_ARRIVE_PLACE, skill_pb2.PHASE_WITHDRAW)])
        # The gripper closes at each pick and opens at each place, where the trajectory is at that goal.
        events = [(e.operation, e.action) for e in header.gripper_events]
        self.assertEqual(events, [(op, action) for op in (1, 2, 3, 4)
                                  for action in (skill_pb2.GRIPPER_CLOSE, skill_pb2.GRIPPER_OPEN)])
        for event in header.gripper_events:
            at = min(points, key=lambda p: abs(p.t - event.t))
            pick, place = GOALS[event.operation - 1]
            goal = pick if event.action == skill_pb2.GRIPPER_CLOSE else place
            self.assertLess(distance(at.position, goal), 1e-3, f"operation {event.operation} action {event.action}")
        # r is the absolute tool yaw: by the end of each carry (arrive-place) it has turned to the place yaw (pick
        # yaw 0 plus the turn asked for the operation), and it moves smoothly.
        carried = {p.operation: p.r for p in points if p.phase == skill_pb2.PHASE_ARRIVE_PLACE}
        self.assertEqual(sorted(carried), [1, 2, 3, 4])
        for operation, r in carried.items():
            self.assertAlmostEqual(r, 0.1 * operation, places=6)
        self.assertLess(max(abs(b.r - a.r) for a, b in zip(points, points[1:])), 0.1)
        # The velocities (not on the wire) are the positions' central differences, one-sided at the ends, and
        # the trajectory moves.
        for i in (0, len(points) // 3, len(points) - 1):
            a, b = points[max(0, i - 1)], points[min(len(points) - 1, i + 1)]
            for axis in ("x", "y", "z"):
                expected = (getattr(b.position, axis) - getattr(a.position, axis)) / (b.t - a.t)
                self.assertAlmostEqual(getattr(points[i].velocity, axis), expected, places=12, msg=f"{i} {axis}")
        self.assertGreater(max(abs(p.velocity.x) + abs(p.velocity.y) + abs(p.velocity.z) for p in points), 0.05)

    def test_refusals_raise_skill_server_error_with_code_and_message(self) -> None:
        """Verifies that the server's statuses arrive as SkillServerError carrying the code name and the message
        that names the field and the value."""
        with self.assertRaises(SkillServerError) as caught:
            self.client.plan_task("no-such-task", SKILL, goals=GOALS, dt=DT)
        self.assertEqual(caught.exception.code, "NOT_FOUND")
        self.assertEqual(caught.exception.method, "PlanTask")
        self.assertIn("no-such-task", caught.exception.message)

        with self.assertRaises(SkillServerError) as caught:
            self.client.upload_demonstration("refused", [0.0, 1.0, 0.5], [0.0] * 3, [0.0] * 3, [0.0] * 3)
        self.assertEqual(caught.exception.code, "INVALID_ARGUMENT")
        self.assertIn("samples[2].t", caught.exception.message)

        with skill_client.connect(self.address, "not-a-token") as stranger:
            self.assertEqual(stranger.health(), "SERVING")  # the health check needs no token
            with self.assertRaises(SkillServerError) as caught:
                stranger.list_demonstrations(SKILL)
            self.assertEqual(caught.exception.code, "UNAUTHENTICATED")

    def test_put_calibration_stores_what_get_calibration_returns(self) -> None:
        """Verifies that a calibration given by its parts is stored and read back unchanged."""
        k = [[1060.0, 0.0, 959.5], [0.0, 1060.0, 539.5], [0.0, 0.0, 1.0]]
        pose = [[0.0, -1.0, 0.0, 0.25], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
        stored = self.client.put_calibration(camera_matrix=k, distortion=[0.02, -0.01, 0, 0, 0], base_T_camera=pose,
                                             image_width=1920, image_height=1080, name="top")
        self.assertEqual(stored.name, "top")
        back = self.client.get_calibration("top")
        self.assertEqual(list(back.camera_matrix.data), [v for row in k for v in row])
        self.assertEqual(list(back.base_T_camera.data), [v for row in pose for v in row])
        self.assertEqual((back.image_width, back.image_height), (1920, 1080))

        with self.assertRaises(SkillServerError) as caught:
            self.client.put_calibration(camera_matrix=k, base_T_camera=pose, image_width=0, image_height=1080)
        self.assertEqual(caught.exception.code, "INVALID_ARGUMENT")


class SpreadTest(unittest.TestCase):
    """Several servers in one address (issue 20): round-robin over them, and the idempotent calls retried on
    another when one is down. The two servers have libraries of their own, so that which one answered shows: the
    first server's token is unknown to the second (UNAUTHENTICATED)."""

    def test_retried_methods_are_the_services_idempotent_ones(self) -> None:
        """Verifies that the retry policy names service.proto's idempotent methods (the list the C++ clients read
        too): the reads, plans, uploads and pins, and none of the calls that store or change something each time."""
        retried = set(skill_client.RETRIED_METHODS)
        for name in ("ListCalibrations", "GetSkill", "ListSkills", "PlanTask", "UploadDemonstration", "PinTask",
                     "Backup", "GenerateTrajectory", "GeneralizeGoals"):
            self.assertIn(name, retried)
        for name in ("LearnSkill", "LearnTask", "ImportSkill", "DeleteSkill", "ReportExecution", "CreateToken",
                     "RevokeToken", "PutCalibration"):
            self.assertNotIn(name, retried)
        config = json.loads(skill_client.SERVICE_CONFIG_JSON)
        named = {n["method"] for n in config["methodConfig"][0]["name"] if n["service"] == "skill.v1.SkillService"}
        self.assertEqual(named, retried)

    def test_calls_go_to_both_servers_and_survive_one_stopping(self) -> None:
        """Verifies that calls through "A,B" reach both servers, and all succeed on A once B is stopped."""
        root = Path(tempfile.mkdtemp(prefix="skill_python_spread_test_"))
        self.addCleanup(shutil.rmtree, root, ignore_errors=True)
        a, address_a = start_server(root / "a")
        self.addCleanup(stop_server, a)
        b, address_b = start_server(root / "b")
        self.addCleanup(stop_server, b)  # stopping twice is harmless
        token = (root / "a" / "operator.token").read_text().strip()
        client = skill_client.connect(f"{address_a},{address_b}", token, timeout_s=10)
        self.addCleanup(client.close)
        answered = {"a": 0, "b": 0}
        for _ in range(12):
            try:
                client.list_demonstrations("spread")
                answered["a"] += 1
            except SkillServerError as e:
                self.assertIn(e.code, ("UNAUTHENTICATED", "NOT_FOUND"), str(e))
                answered["b" if e.code == "UNAUTHENTICATED" else "a"] += 1
        self.assertGreater(answered["a"], 0, answered)
        self.assertGreater(answered["b"], 0, answered)
        stop_server(b)
        for _ in range(10):
            try:
                client.list_demonstrations("spread")  # the calls sent to B are retried on A
            except SkillServerError as e:
                self.assertEqual(e.code, "NOT_FOUND", str(e))

    def test_an_entry_without_a_port_is_refused(self) -> None:
        """Verifies that a malformed entry of an address list is refused before any call, naming it."""
        with self.assertRaises(ValueError) as caught:
            skill_client.connect("127.0.0.1:1,replica-b", "t")
        self.assertIn("'replica-b'", str(caught.exception))


if __name__ == "__main__":
    unittest.main()
