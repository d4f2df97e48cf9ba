"""skillctl as two programs (issue 18, start-up): `skillctl` runs the offline trajectory commands itself, without
gRPC or OpenCV, and hands every other command line to `skillctl-full` by exec. For a user nothing may differ:
each command line below gives the same stdout, stderr and exit status through skillctl as through skillctl-full,
and skillctl --help is skillctl-full's. A copy of skillctl alone shows which commands it runs itself.

    SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/front_test.py
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import unittest
from pathlib import Path
from typing import List

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release")).resolve()
FRONT = BINARY_DIR / "client" / "skillctl"
FULL = BINARY_DIR / "client" / "skillctl-full"
ENV = {k: v for k, v in os.environ.items() if k not in ("SKILL_SERVER", "SKILL_TOKEN")}


def run(program: Path, argv: List[str], cwd: Path) -> subprocess.CompletedProcess:
    # argv[0] is "skillctl" for both, as the user's shell gives it.
    return subprocess.run(["skillctl", *argv], executable=str(program), env=ENV, cwd=cwd, capture_output=True,
                          text=True, timeout=60)


def untimed_json(j):
    """`j` without its "timings" (the learning report's stage durations), wherever they are."""
    if isinstance(j, dict):
        return {k: untimed_json(v) for k, v in j.items() if k != "timings"}
    if isinstance(j, list):
        return [untimed_json(v) for v in j]
    return j


class FrontTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.tmp = tempfile.TemporaryDirectory(prefix="skillctl_front_")
        cls.dir = Path(cls.tmp.name)
        r = run(FRONT, ["simulate", "demos", "--count", "4", "--seed", "3", "--out", "demos"], cls.dir)
        assert r.returncode == 0, r.stderr
        cls.demos = sorted(str(p.relative_to(cls.dir)) for p in (cls.dir / "demos").glob("demo_*.csv"))
        r = run(FULL, ["learn", *cls.demos, "--out", "skill.json"], cls.dir)
        assert r.returncode == 0, r.stderr
        (cls.dir / "bad.yaml").write_text("%YAML:1.0\n---\ncamera_matrix: 3\n")

    @classmethod
    def tearDownClass(cls) -> None:
        cls.tmp.cleanup()

    def assert_same(self, argv: List[str]) -> subprocess.CompletedProcess:
        front, full = run(FRONT, argv, self.dir), run(FULL, argv, self.dir)
        self.assertEqual((front.returncode, front.stdout, front.stderr), (full.returncode, full.stdout, full.stderr),
                         f"skillctl {' '.join(argv)}")
        return front

    def test_root_help_and_version_are_skillctl_fulls(self) -> None:
        """Verifies that skillctl --help (captured from skillctl-full at build time) and --version are current."""
        for argv in (["--help"], ["-h"], ["--version"]):
            self.assertEqual(self.assert_same(argv).returncode, 0)
        self.assertIn("Subcommands:", run(FRONT, ["--help"], self.dir).stdout)

    def test_offline_commands_print_the_same(self) -> None:
        """Verifies the commands the front runs itself, with a global option of the online commands after one."""
        one = self.demos[0]
        cases = [["segment", one], ["segment", *self.demos, "--json"], ["segment", one, "--zcv"], ["split", one, "--json"],
                 ["rollout", "skill.json", "--phase", "withdraw", "--start", "0.4,0,0.2", "--goal", "0.5,0.1,0.3"],
                 ["task", "skill.json", "--initial", "0.3,0,0.3", "--pick", "0.4,0,0.1", "--place", "0.5,0.1,0.1",
                  "--final", "0.3,0,0.3", "--json"],
                 ["segment", one, "--server", "127.0.0.1:1"]]
        for argv in cases:
            self.assertEqual(self.assert_same(argv).returncode, 0, argv)
        # learn prints and stores how long each stage took: the rest of what it prints and writes is compared.
        front = run(FRONT, ["learn", *self.demos, "--out", "front.json"], self.dir)
        full = run(FULL, ["learn", *self.demos, "--out", "full.json"], self.dir)
        self.assertEqual((front.returncode, full.returncode), (0, 0), front.stderr + full.stderr)
        untimed = lambda out: [l for l in out.replace("front.json", "F").replace("full.json", "F").splitlines()
                               if not l.startswith("Timings:")]
        self.assertEqual(untimed(front.stdout), untimed(full.stdout))
        skills = [untimed_json(json.loads((self.dir / f).read_text())) for f in ("front.json", "full.json")]
        self.assertEqual(skills[0], skills[1])

    def test_errors_and_other_commands_print_the_same(self) -> None:
        """Verifies usage errors, help pages, input errors and the commands only skillctl-full has."""
        cases = [[], ["frobnicate"], ["segmnt", "x.csv"], ["segment", "--no-such-flag", "x.csv"], ["segment"],
                 ["segment", "--help"], ["segment", "absent.csv"], ["segment", self.demos[0], "--format", "xml"],
                 ["segment", self.demos[0], "--frame", "camera"],
                 ["segment", self.demos[0], "--frame", "camera", "--calibration", "bad.yaml"],
                 ["task", "list"], ["task", "absent.json", "--initial", "0,0,0", "--pick", "0,0,0", "--place", "0,0,0",
                                    "--final", "0,0,0"],
                 ["task", "--help"], ["skill", "list"], ["--deadline", "abc", "skill", "list"], ["simulate", "--help"],
                 ["goals", "--help"], ["calibrate", "camera"], ["report", "--help"]]
        for argv in cases:
            r = self.assert_same(argv)
            if argv and argv[-1] != "--help":
                self.assertNotEqual(r.returncode, 0, argv)

    def test_the_front_alone_runs_the_offline_commands_and_names_what_it_lacks(self) -> None:
        """Verifies which program runs what: a copy of skillctl without skillctl-full beside it."""
        alone = self.dir / "alone"
        alone.mkdir(exist_ok=True)
        shutil.copy2(FRONT, alone / "skillctl")
        r = run(alone / "skillctl", ["segment", self.demos[0], "--json"], self.dir)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn('"approach-pick"', r.stdout)
        for argv in (["--version"], ["--help"], ["task", "skill.json", "--initial", "0.3,0,0.3", "--pick", "0.4,0,0.1",
                                                 "--place", "0.5,0.1,0.1", "--final", "0.3,0,0.3"]):
            self.assertEqual(run(alone / "skillctl", argv, self.dir).returncode, 0, argv)
        for argv in (["skill", "list"], ["segment", "--help"], ["frobnicate"],
                     ["segment", self.demos[0], "--frame", "camera", "--calibration", "bad.yaml"]):
            r = run(alone / "skillctl", argv, self.dir)
            self.assertEqual(r.returncode, 1, argv)
            self.assertTrue(r.stderr.startswith("skillctl: error: this command needs skillctl-full"), r.stderr)
            self.assertIn(str(alone / "skillctl-full"), r.stderr)
            self.assertEqual(r.stdout, "")


if __name__ == "__main__":
    unittest.main(verbosity=2)
