"""The README's commands as written (issue 18, acceptance 1, in part): every ```sh block of README.md is parsed into
commands (backslash continuations joined, comments dropped); the offline ones run exactly as written, in order, in
one scratch directory with the build tree's programs on PATH, so a later command finds what an earlier one wrote.
The others are listed with the reason they are not run here: a server's address or a plan id to fill in
(templates), the shipped data that is not in the repository, minutes of physics (deploy/demo.sh and skill-paper
have their own tests), installing the package (package_test), or an online command (operator_test, cli_test and
the server tests run those against a real server). examples/ runs as written in examples_test.

    SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/readme_test.py
"""

from __future__ import annotations

import glob
import os
import re
import shlex
import subprocess
import tempfile
import unittest
from pathlib import Path
from typing import List, Tuple

ROOT = Path(__file__).resolve().parents[2]
BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", ROOT / "build/release")).resolve()
PATH = os.pathsep.join(str(BINARY_DIR / d) for d in ("client", "server", "client/robot_agent", "sim/scara_sim"))
ENV = {**{k: v for k, v in os.environ.items() if k not in ("SKILL_SERVER", "SKILL_TOKEN")},
       "PATH": PATH + os.pathsep + "/usr/bin:/bin"}

# skillctl's commands that need no server, and how long a README line of theirs may take here.
OFFLINE = {"simulate demos", "segment", "learn", "rollout", "task", "split", "calibrate hand-eye", "calibrate camera",
           "goals learn",
           "goals generalize", "simulate scenes", "report --results"}
SLOW = {"simulate scenes": "25 s and 150 MB of scenes (the goals tests render their own)",
        "report --results": "needs skill-paper's output (skill_paper_quick and report_browser_test run it)"}


def commands(markdown: str) -> List[Tuple[int, str]]:
    """(line number, command) of every ```sh block."""
    out = []
    lines = markdown.splitlines()
    inside, pending, start = False, "", 0
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            inside = line.strip() == "```sh" and not inside
            continue
        if not inside:
            continue
        text = re.sub(r"\s+#.*$", "", line) if not line.lstrip().startswith("#") else ""
        if not pending:
            start = number
        if text.rstrip().endswith("\\"):
            pending += text.rstrip()[:-1] + " "
            continue
        full = (pending + text).strip()
        pending = ""
        if full:
            out.append((start, full))
    return out


def why_not_run(command: str, workdir: Path) -> str:
    """'' if the command runs here as written, else the reason it does not."""
    if re.search(r"HOST:PORT|PLAN_ID|\[--|\.\.\.|<[a-z]", command):
        return "a template (fill in the address, id or option)"
    words = shlex.split(command)
    program = words[0]
    if program != "skillctl":
        return f"{program}: not an offline skillctl command (run by its own test)"
    rest = " ".join(w for w in words[1:] if not w.startswith("-"))
    name = next((n for n in sorted(OFFLINE, key=len, reverse=True)
                 if rest.startswith(n) or " ".join(words[1:]).startswith(n)), None)
    if name is None:
        return "online (needs a server; operator_test, cli_test and the server tests run these)"
    if name in SLOW:
        return SLOW[name]
    previous = ""
    for w in words[2:]:
        is_output = previous in ("--out", "-o")
        previous = w
        if is_output or w.startswith("-") or not re.search(r"\.(yaml|yml|png|jpg|csv|txt|json|avi)$", w):
            continue
        if not (glob.glob(str(workdir / w)) if any(ch in w for ch in "*?[") else (workdir / w).exists()):
            return f"needs {w}: your own files (photos, recordings), not in the repository"
    return ""


class ReadmeTest(unittest.TestCase):
    def test_offline_commands_run_as_written(self) -> None:
        """Verifies that each offline command of the README exits 0 in order, and says why the rest are not run."""
        readme = (ROOT / "README.md").read_text()
        ran, skipped = [], []
        with tempfile.TemporaryDirectory(prefix="readme_test.") as work:
            work = Path(work)
            for shipped in ("examples", "tests"):  # the repository's sample data, as from a clone's root
                (work / shipped).symlink_to(ROOT / shipped)
            for number, command in commands(readme):
                reason = why_not_run(command, work)
                if reason:
                    skipped.append((number, command, reason))
                    continue
                r = subprocess.run(command, shell=True, cwd=work, env=ENV, capture_output=True, text=True,
                                   timeout=120, executable="/bin/bash")
                self.assertEqual(r.returncode, 0, f"README.md:{number}: {command}\n{r.stderr[-1500:]}")
                ran.append((number, command))
        for number, command, reason in skipped:
            print(f"  not run: README.md:{number}: {command[:70]}  ({reason})")
        print(f"ran {len(ran)} README commands as written; {len(skipped)} not run here, each with its reason")
        self.assertGreaterEqual(len(ran), 6)


if __name__ == "__main__":
    unittest.main(verbosity=2)
