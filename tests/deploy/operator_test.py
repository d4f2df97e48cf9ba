"""What an operator reads back and restores (issue 18): `skillctl demo show`, `skill history`, `execution list|show`,
`calibration list`, the one JSON shape of points and phases, `skill-server restore` (refused while a server runs and
over a library without --force, a bad backup refused with nothing changed, a good one restored and served with its
old token), and the metrics endpoint (calls by method and status against the calls made, the histogram's counts,
the gauges; a busy or non-loopback metrics address refused before anything is created).

    SKILL_BINARY_DIR=build/release PYTHONPATH=build/release/python /usr/bin/python3 tests/deploy/operator_test.py
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import unittest
import urllib.request
from pathlib import Path
from typing import Dict, List, Optional

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "server"))
import python_client_test as harness  # noqa: E402  (its synthetic task and goals)

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release")).resolve()
SKILLCTL = BINARY_DIR / "client" / "skillctl"
SERVER = BINARY_DIR / "server" / "skill-server"
ENV = {k: v for k, v in os.environ.items() if k not in ("SKILL_SERVER", "SKILL_TOKEN")}


def run(argv: List[object], timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], env=ENV, capture_output=True, text=True, timeout=timeout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """skill-server on a free port (and the metrics endpoint on another, when asked); stdout's lines give both."""

    def __init__(self, data_dir: Path, metrics: bool = False) -> None:
        self.data_dir = data_dir
        argv = [str(SERVER), "--data-dir", str(data_dir), "--listen", "127.0.0.1:0"]
        if metrics:
            argv += ["--metrics-listen", "127.0.0.1:0"]
        self.log = Path(str(data_dir) + ".log")
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=log, text=True)
        first = self.process.stdout.readline()
        if not first.startswith("listening on"):
            raise AssertionError(f"no 'listening on' line: {first!r}; log: {self.log.read_text()[-2000:]}")
        self.address = first.split()[2]
        self.metrics: Optional[str] = None
        if metrics:
            line = self.process.stdout.readline()
            assert line.startswith("metrics on "), line
            self.metrics = line.split()[2]

    def ctl(self, *args: object) -> subprocess.CompletedProcess:
        return run([SKILLCTL, "--server", self.address, "--token-file", self.data_dir / "operator.token", *args])

    def scrape(self) -> str:
        with urllib.request.urlopen(f"http://{self.metrics}/metrics", timeout=10) as r:
            self.content_type = r.headers.get("Content-Type")
            return r.read().decode()

    def stop(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=20)
        self.process.stdout.close()


def samples(text: str) -> Dict[str, float]:
    """The text format's samples: 'name{labels}' -> value."""
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            key, value = line.rsplit(" ", 1)
            out[key] = float(value)
    return out


class OperatorTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.work = Path(tempfile.mkdtemp(prefix="operator_test."))
        r = run([SKILLCTL, "simulate", "demos", "--count", "6", "--seed", "3", "--out", cls.work / "demos"])
        assert r.returncode == 0, r.stderr
        cls.demos = sorted((cls.work / "demos").glob("demo_*.csv"))
        cls.server = Server(cls.work / "var", metrics=True)
        r = cls.server.ctl("demo", "upload", "peg", *cls.demos)
        assert r.returncode == 0, r.stderr
        for _ in range(2):
            r = cls.server.ctl("skill", "learn", "peg")
            assert r.returncode == 0, r.stderr

    @classmethod
    def tearDownClass(cls) -> None:
        cls.server.stop()
        shutil.rmtree(cls.work, ignore_errors=True)

    def test_demo_show_gives_back_the_uploaded_samples(self) -> None:
        """Verifies the summary and that --csv gives the uploaded recording's numbers back exactly."""
        r = self.server.ctl("demo", "show", "1")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertRegex(r.stdout, r"demonstration 1 of skill peg: \d+ samples over [0-9.]+ s")
        self.assertIn("extent: x [", r.stdout)
        out = self.work / "demo1.csv"
        r = self.server.ctl("demo", "show", "1", "--csv", out)
        self.assertEqual(r.returncode, 0, r.stderr)

        def rows(path: Path) -> List[List[float]]:
            return [[float(v) for v in line.split(",")] for line in path.read_text().splitlines()[1:]]
        self.assertEqual(rows(out), rows(self.demos[0]))
        r = self.server.ctl("demo", "show", "999")
        self.assertEqual(r.returncode, 2)
        self.assertIn("NOT_FOUND", r.stderr)

    def test_skill_history_lists_every_version_with_its_report(self) -> None:
        """Verifies two versions, oldest first, the serving one marked, and the JSON form."""
        r = self.server.ctl("skill", "history", "peg")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("skill peg: 2 versions, unpinned: the latest (2) serves", r.stdout)
        self.assertIn("  skill peg version 1 (", r.stdout)
        self.assertIn("* skill peg version 2 (", r.stdout)
        self.assertEqual(r.stdout.count("approach-pick"), 2)
        j = json.loads(self.server.ctl("skill", "history", "peg", "--json").stdout)
        self.assertEqual([v["version"] for v in j["versions"]], [1, 2])
        self.assertEqual([v["serves"] for v in j["versions"]], [False, True])
        self.assertEqual(j["versions"][0]["primitives"][0]["phase"], "approach-pick")
        r = self.server.ctl("skill", "history", "nope")
        self.assertEqual(r.returncode, 2)
        self.assertIn("NOT_FOUND", r.stderr)

    def test_points_and_phases_have_one_shape(self) -> None:
        """Verifies generate --json points as plan's: position [x, y, z], phase approach-pick, and the CSV columns."""
        r = self.server.ctl("generate", "peg", "--phase", "approach-pick", "--start", "0.15,-0.30,0.15", "--goal",
                            "0.30,0,0.05", "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        points = json.loads(r.stdout)["points"]
        self.assertIsInstance(points[0]["position"], list)
        self.assertEqual(len(points[0]["position"]), 3)
        self.assertEqual(points[0]["phase"], "approach-pick")
        self.assertAlmostEqual(points[1]["t"], 1.0 / 15.0, places=9)  # the default dt of every command
        r = self.server.ctl("generate", "peg", "--phase", "withdraw", "--start", "0.30,0,0.05", "--goal",
                            "0.15,0.30,0.15", "--csv")
        self.assertEqual(r.stdout.splitlines()[0], "t,x,y,z,vx,vy,vz,r,operation,phase")
        self.assertTrue(r.stdout.splitlines()[1].endswith(",1,withdraw"), r.stdout.splitlines()[1])

    def test_offline_and_online_commands_print_one_shape(self) -> None:
        """Verifies the issue's "the same things print differently" (issue 18, acceptance 4) on the README's terms:
        positions [x, y, z] and phase names alike in offline `task --json` and online `plan --json`, the default
        dt 1/15 s in rollout, task, plan and generate, recording-shaped CSV offline and the planned columns online."""
        import skill_server
        token = (self.work / "var" / "operator.token").read_text().strip()
        with skill_server.connect(self.server.address, token) as client:
            try:
                client.import_task(harness.synthetic_task_json())
            except skill_server.SkillServerError as e:  # test_executions_list_and_show imported it first
                self.assertIn("ALREADY_EXISTS", str(e))
        skill = self.work / "one_shape_peg.json"
        self.assertEqual(self.server.ctl("skill", "export", "peg", "--out", skill).returncode, 0)
        phases = {"approach-pick", "arrive-place", "withdraw"}
        pick, place = (",".join(map(str, v)) for v in harness.GOALS[0])
        goals = [a for p, q in harness.GOALS for a in ("--pick", ",".join(map(str, p)), "--place", ",".join(map(str, q)))]

        offline = run([SKILLCTL, "task", skill, "--initial", "0.15,-0.3,0.15", *goals, "--final", "0.15,0.3,0.15",
                       "--json"])
        self.assertEqual(offline.returncode, 0, offline.stderr)
        offline = json.loads(offline.stdout)
        online = self.server.ctl("plan", harness.TASK, "--skill", "peg", *goals, "--json")
        self.assertEqual(online.returncode, 0, online.stderr)
        online = json.loads(online.stdout)
        for name, points in (("task --json", offline["points"]), ("plan --json", online["points"])):
            self.assertIsInstance(points[0]["position"], list, name)
            self.assertEqual(len(points[0]["position"]), 3, name)
            self.assertAlmostEqual(points[1]["t"] - points[0]["t"], 1.0 / 15.0, places=9, msg=name)
        self.assertEqual({s["phase"] for s in offline["segments"]}, phases)  # offline: phases by row range
        self.assertEqual({p["phase"] for p in online["points"]}, phases)     # online: on every point
        self.assertEqual([s["operation"] for s in offline["segments"]], [o for o in range(1, 5) for _ in range(3)])

        rollout = run([SKILLCTL, "rollout", skill, "--phase", "arrive-place", "--start", pick, "--goal", place, "--csv"])
        self.assertEqual(rollout.returncode, 0, rollout.stderr)
        rows = rollout.stdout.splitlines()
        self.assertEqual(rows[0], "t,x,y,z")  # reads back as a recording
        self.assertAlmostEqual(float(rows[2].split(",")[0]), 1.0 / 15.0, places=5)
        csv = self.server.ctl("plan", harness.TASK, "--skill", "peg", *goals, "--csv").stdout.splitlines()
        self.assertEqual(csv[0], "t,x,y,z,vx,vy,vz,r,operation,phase")
        self.assertEqual(len(csv) - 1, len(online["points"]))

    def test_executions_list_and_show(self) -> None:
        """Verifies a cell's execution report of a stored plan, listed for its plan and shown per operation."""
        import skill_server
        from skill_server import skill_pb2
        token = (self.work / "var" / "operator.token").read_text().strip()
        with skill_server.connect(self.server.address, token) as client:
            client.import_task(harness.synthetic_task_json())
            header, plan = client.plan_task_arrays(harness.TASK, "peg", goals=harness.GOALS, dt=0.05, store=True)
            self.assertEqual(plan.position.shape, (len(plan), 3))  # the numpy form of the plan
            self.assertEqual(set(plan.phase), {"approach-pick", "arrive-place", "withdraw"})
            report = skill_pb2.ExecutionReport(plan_id=header.plan_id, cell="cell-7")
            for i in range(len(harness.GOALS)):
                failed = i == 1
                report.operations.add(operation=i + 1, seconds=8.0 + i, reason="jammed" if failed else "",
                                      outcome=skill_pb2.OUTCOME_FAILED if failed else skill_pb2.OUTCOME_SUCCEEDED)
            stored = client.stub.ReportExecution(report, metadata=(("authorization", "Bearer " + token),))
            self.assertEqual([e.id for e in client.list_executions(header.plan_id)], [stored.id])
        n = len(harness.GOALS)
        r = self.server.ctl("execution", "list", "--plan", header.plan_id)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn(f"1 execution report(s) of plan {header.plan_id}", r.stdout)
        self.assertRegex(r.stdout, rf"\s{stored.id} {re.escape(header.plan_id)}\s+cell-7 .* {n - 1} of {n}")
        r = self.server.ctl("execution", "list")  # every plan's reports (ListExecutions with plan_id "")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertRegex(r.stdout, rf"\s{stored.id} {re.escape(header.plan_id)}\s+cell-7 ")
        r = self.server.ctl("execution", "show", stored.id, "--plan", header.plan_id)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn(f"execution {stored.id} of plan {header.plan_id} by cell cell-7", r.stdout)
        self.assertIn(f"{n - 1} of {n} operations succeeded", r.stdout)
        self.assertRegex(r.stdout, r"operation 2: failed +9\.000 s  jammed")
        j = json.loads(self.server.ctl("execution", "show", stored.id, "--plan", header.plan_id, "--json").stdout)
        self.assertEqual(j["operations"][1]["reason"], "jammed")
        r = self.server.ctl("execution", "show", stored.id + 100, "--plan", header.plan_id)
        self.assertEqual(r.returncode, 2)
        self.assertIn(f"NOT_FOUND: execution {stored.id + 100} not found", r.stderr)

    def test_calibration_list_shows_every_camera(self) -> None:
        """Verifies `calibration list` (ListCalibrations): each stored camera's latest calibration, by name."""
        # The simulated top camera's calibration YAML (as `skillctl simulate scenes` writes it).
        yaml = Path(__file__).resolve().parent.parent / "data/fuzz/corpus/fuzz_calibration_yaml/simulated-camera.yaml"
        for name in ("line-2-top", "line-2-top", "bench"):
            r = self.server.ctl("calibration", "put", yaml, "--name", name)
            self.assertEqual(r.returncode, 0, r.stderr)
        r = self.server.ctl("calibration", "list")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertNotIn("UNIMPLEMENTED", r.stderr)
        names = json.loads(self.server.ctl("calibration", "list", "--json").stdout)
        listed = [c["name"] for c in names.get("calibrations", [])]
        self.assertEqual(sorted(set(listed)), sorted(listed), "one entry per camera (its latest)")
        self.assertTrue({"bench", "line-2-top"} <= set(listed), listed)
        self.assertIn(f"{len(listed)} calibration(s)", r.stdout)

    def test_metrics_count_the_calls_made(self) -> None:
        """Verifies calls by method and status against the calls this test makes, the histogram, the gauges."""
        before = samples(self.server.scrape())
        key = 'skill_server_calls_total{method="ListSkills",code="OK"}'
        for _ in range(5):
            self.assertEqual(self.server.ctl("skill", "list").returncode, 0)
        self.assertEqual(run([SKILLCTL, "--server", self.server.address, "--token", "wrong", "skill", "list"]).returncode, 2)
        after = samples(self.server.scrape())
        self.assertTrue(self.server.content_type.startswith("text/plain; version=0.0.4"), self.server.content_type)
        self.assertEqual(after[key] - before.get(key, 0), 5)
        denied = 'skill_server_calls_total{method="ListSkills",code="UNAUTHENTICATED"}'
        self.assertEqual(after[denied] - before.get(denied, 0), 1)
        labels = 'method="ListSkills",code="OK"'
        self.assertEqual(after[f'skill_server_call_duration_seconds_count{{{labels}}}'], after[key])
        self.assertEqual(after[f'skill_server_call_duration_seconds_bucket{{{labels},le="+Inf"}}'], after[key])
        self.assertGreater(after[f'skill_server_call_duration_seconds_sum{{{labels}}}'], 0.0)
        self.assertGreaterEqual(after['skill_server_calls_total{method="LearnSkill",code="OK"}'], 2)
        self.assertEqual(after['skill_server_queue_depth{queue="compute"}'], 0)
        self.assertEqual(after['skill_server_queue_capacity{queue="learning"}'], 256)
        self.assertGreater(after["process_resident_memory_bytes"], 10e6)
        self.assertGreater(after["skill_server_library_bytes"], 10e3)
        self.assertGreater(after["skill_server_model_cache_budget_bytes"], 0)

    def test_metrics_address_refused_before_anything_is_created(self) -> None:
        """Verifies a busy metrics port and a non-loopback one: exit 2, the reason, no data directory."""
        with socket.socket() as busy:
            busy.bind(("127.0.0.1", 0))
            busy.listen(1)
            port = busy.getsockname()[1]
            data = self.work / "busy-metrics"
            r = run([SERVER, "--data-dir", data, "--listen", "127.0.0.1:0", "--metrics-listen", f"127.0.0.1:{port}"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn(f"metrics listen 127.0.0.1:{port}: cannot bind (address already in use", r.stderr)
        self.assertFalse(data.exists())
        r = run([SERVER, "--data-dir", data, "--listen", "127.0.0.1:0", "--metrics-listen", "0.0.0.0:9464"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("metrics.listen: '0.0.0.0:9464' is not a loopback address", r.stderr)
        self.assertFalse(data.exists())


class RestoreTest(unittest.TestCase):
    def setUp(self) -> None:
        self.work = Path(tempfile.mkdtemp(prefix="restore_test."))

    def tearDown(self) -> None:
        shutil.rmtree(self.work, ignore_errors=True)

    def restore(self, backup: Path, data_dir: Path, *extra: str) -> subprocess.CompletedProcess:
        return run([SERVER, "restore", "--backup", backup, "--data-dir", data_dir, *extra])

    def test_backup_restored_offline_and_served_again(self) -> None:
        """Verifies the refusals (live server, existing library, bad file) and a restore the old token reads."""
        r = run([SKILLCTL, "simulate", "demos", "--count", "3", "--seed", "5", "--out", self.work / "demos"])
        self.assertEqual(r.returncode, 0, r.stderr)
        server = Server(self.work / "var")
        try:
            self.assertEqual(server.ctl("demo", "upload", "peg", *sorted((self.work / "demos").glob("*.csv"))).returncode, 0)
            self.assertEqual(server.ctl("skill", "learn", "peg").returncode, 0)
            backup = self.work / "library.backup"
            r = server.ctl("backup", "--out", backup)
            self.assertEqual(r.returncode, 0, r.stderr)
            r = self.restore(backup, self.work / "var", "--force")
            self.assertEqual(r.returncode, 2, r.stdout)
            self.assertIn("a skill-server is running on it", r.stderr)
            self.assertIn("stop it first", r.stderr)
        finally:
            server.stop()
        r = self.restore(backup, self.work / "var")
        self.assertEqual(r.returncode, 2)
        self.assertIn("already holds a library", r.stderr)
        self.assertIn("--force", r.stderr)

        bad = self.work / "bad.backup"
        bad.write_bytes(b"not a database at all" * 100)
        r = self.restore(bad, self.work / "empty")
        self.assertEqual(r.returncode, 1)
        self.assertIn("not a usable skill library", r.stderr)
        self.assertFalse((self.work / "empty" / "skill_library.sqlite3").exists())
        r = self.restore(self.work / "missing.backup", self.work / "empty")
        self.assertEqual(r.returncode, 2)
        self.assertIn("no such file", r.stderr)

        new = self.work / "new"
        r = self.restore(backup, new)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("integrity ok", r.stdout)
        self.assertIn("1 skill(s) with 3 demonstration(s)", r.stdout)
        shutil.copy(self.work / "var" / "operator.token", new / "operator.token")  # the operator keeps theirs
        restored = Server(new)
        try:
            r = restored.ctl("demo", "list", "peg")
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertIn("3 demonstration(s) of skill peg", r.stdout)
        finally:
            restored.stop()
        # --force over the library: the old one kept beside it.
        r = self.restore(backup, self.work / "var", "--force")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(len(list((self.work / "var").glob("skill_library.sqlite3.before-restore-*"))), 1)


if __name__ == "__main__":
    unittest.main(verbosity=2)
