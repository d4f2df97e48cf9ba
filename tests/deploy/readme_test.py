"""The README's commands as written (issue 18, acceptance 1): every ```sh block of README.md (then of
examples/README.md and client/python/README.md, READMES) is parsed into commands
(backslash continuations joined, comments dropped) and run exactly as written, one after the other, in one bash
(so what a line exports or starts in the background, e.g. `B=...`, `export SKILL_SERVER=...`, `skill-server ... &`,
holds for the lines after it), in a scratch directory that has the clone's `examples`, `tests` and `deploy` and the
build tree as `build/release`, so a later command finds what an earlier one wrote.

The online commands run against a real skill-server on 127.0.0.1: the README chooses its addresses with
`export SKILL_SERVER=${SKILL_SERVER:-127.0.0.1:50051}` (and CONTROLLER, METRICS alike), and this test sets those
three variables to free ports beforehand, which is the way a user sets the address. Order: the blocks run in the
README's order, except that the sections that need the server run after all the others, in the order a user must
take them (ONLINE_SECTIONS: start the server, fill it, run the cell, then the pages and the operators' read-backs).

Not run, each with its reason (REASONS, printed): installing the package (package_test builds and unpacks it; the
dpkg -i check is by hand), runs of minutes (deploy/demo.sh, skill-paper, the fuzz campaign, the soaks, the failover
run: each has its own test or smoke), and what needs the user's own files or database (photos, recordings, a
PostgreSQL server). Every other command must exit 0; a few of them are checked for what they made. examples/ runs
as written in examples_test.

    SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/readme_test.py
"""

from __future__ import annotations

import glob
import os
import re
import select
import shlex
import signal
import socket
import subprocess
import tempfile
import time
import unittest
from pathlib import Path
from typing import List, NamedTuple, Optional, Tuple

ROOT = Path(__file__).resolve().parents[2]
BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", ROOT / "build/release")).resolve()

# The sections whose commands need the server, in the order a user takes them (the README is reference text, so the
# pages and the operators' commands come before the flow that fills the library they read).
ONLINE_SECTIONS = ["## skill-server", "### skillctl against the server", "## The cell: scara-sim and robot-agent",
                   "### A report to look at: `skillctl report`", "### Operators: looking around, restoring, metrics"]

# (section or "", pattern of the command, why it is not run here). The allowed kinds: installing, minutes of work,
# the user's own files or servers.
INSTALLS = "### Where the programs are, and installing them"
REASONS: List[Tuple[str, str, str]] = [
    ("## Quick start", r"^deploy/demo\.sh", "minutes: builds, then learns and runs six scenes in physics "
                                            "(end_to_end_tests runs skill-demo, the program it drives)"),
    ("## Quick start", r"^deploy/test\.sh", "builds and runs the whole suite, this test included (CI runs it)"),
    ("", r"bench/skill-paper ", "minutes of physics (skill_paper_quick runs --quick)"),
    ("", r"report --results", "needs skill-paper's output, minutes (skill_paper_quick and report_browser_test)"),
    (INSTALLS, r"cpack -G DEB", "builds the package (package_test builds and unpacks it; dpkg -i by hand)"),
    (INSTALLS, r"^apt install", "installs the package"),
    (INSTALLS, r"^systemctl", "the installed package's service under systemd"),
    (INSTALLS, r"/var/lib/skill-server", "the installed service's token (as root)"),
    (INSTALLS, r"^skillctl skill list$", "calls the installed service (package_test calls the unit's server)"),
    ("### Running on PostgreSQL (several replicas, issue 20)", r".",
     "your own PostgreSQL server (the postgres-labelled tests run the server on a private cluster)"),
    ("", r"db\.example", "your own PostgreSQL server (MigrateCliTest migrates into a private cluster)"),
    ("#### Replicas killed under load (acceptance 3)", r".",
     "a 60 s load run on a cluster of its own (skill_failover_smoke runs 8 s of it)"),
    ("", r"^fuzz/run\.sh", "minutes: builds the clang-14 ASan tree, then fuzzes (ctest -L fuzz replays the corpus)"),
    ("", r"bench/skill-soak ", "10 minutes (skill_soak_smoke runs 12 s with a kill)"),
    ("", r"bench/skill-churn ", "1000 rounds (skill_churn_smoke runs 50)"),
    ("", r"^cmake --preset release && .*ctest", "builds and runs the whole suite, this test included"),
    ("", r"^cmake --preset release && cmake --build build/release --target", "a build (the one this test runs in)"),
    ("", r"^ctest --test-dir build/release -R python_client_test", "ctest runs python_client_test itself (a ctest "
     "inside this one would overwrite the running ctest's log)"),
    ("", r"^examples/run-all\.sh$", "examples_test runs this very command (about 30 s; not twice)"),
]

# Commands that print how long they took, and the pattern of that figure: it must account for the command's own
# time as this test measures it (the issue: "goals learn --video says 0.269 s after a 5.3 s run").
TIMED = {r"^skillctl goals learn --video": r"learned in ([0-9.]+) s",
         r"^skillctl goals learn --keyframes": r"learned in ([0-9.]+) s",
         r"^skillctl simulate scenes": r"\(([0-9.]+) s in all\)"}
ADDRESSES = ("SKILL_SERVER", "CONTROLLER", "METRICS")  # the README's address variables, set here to free ports
COMMAND_TIMEOUT_S = 240.0


# The READMEs whose commands run, in this order: the project's, then the examples' and the Python client's.
READMES = ("README.md", "examples/README.md", "client/python/README.md")


class Command(NamedTuple):
    line: int
    section: str
    text: str
    file: str = "README.md"

    def where(self) -> str:
        return f"{self.file}:{self.line}"


def commands(markdown: str, file: str = "README.md") -> List[Command]:
    """Every command of every ```sh block, with its line number and the heading it is under."""
    out = []
    fenced, inside, pending, start, section = False, False, "", 0, ""
    for number, line in enumerate(markdown.splitlines(), 1):
        if line.startswith("```"):
            fenced = not fenced
            inside = fenced and line.strip() == "```sh"
            continue
        if not inside:
            if not fenced and line.startswith("#"):
                section = line.strip()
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
            out.append(Command(start, section, full, file))
    return out


def in_run_order(all_commands: List[Command]) -> List[Command]:
    def online(c: Command) -> bool:
        return c.file == "README.md" and c.section in ONLINE_SECTIONS
    main = [c for c in all_commands if c.file == "README.md"]
    return ([c for c in main if not online(c)] +
            sorted((c for c in main if online(c)), key=lambda c: (ONLINE_SECTIONS.index(c.section), c.line)) +
            [c for c in all_commands if c.file != "README.md"])


def why_not_run(command: Command, workdir: Path) -> str:
    """'' if the command runs here as written, else the reason it does not."""
    for section, pattern, reason in REASONS:
        if (not section or section == command.section) and re.search(pattern, command.text):
            return reason
    if re.search(r"HOST:PORT|PLAN_ID|\[--|\.\.\.|<[a-z]", command.text):
        return "a template"  # none is left: a template is a failure of this test (below)
    words = shlex.split(command.text)
    previous = ""
    for w in words[1:]:
        is_output = previous in ("--out", "-o", ">")
        previous = w
        if is_output or w.startswith("-") or "$" in w or not re.search(r"\.(yaml|yml|png|jpg|csv|txt|json|avi|py)$", w):
            continue
        if not (glob.glob(str(workdir / w)) if any(ch in w for ch in "*?[") else (workdir / w).exists()):
            return f"needs {w}: your own files (photos, recordings, scripts), not in the repository"
    return ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def accepts(address: str) -> bool:
    host, port = address.rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=0.2).close()
        return True
    except OSError:
        return False


class Shell:
    """One bash reading commands from a pipe; each command's output goes to files, its status comes back."""

    def __init__(self, workdir: Path, env: dict) -> None:
        self.workdir = workdir
        self.logs = workdir / ".readme_test"
        self.logs.mkdir()
        self.process = subprocess.Popen(["bash", "--noprofile", "--norc"], cwd=workdir, env=env, text=True,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        start_new_session=True)
        self.send("set -o pipefail")

    def send(self, text: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(text + "\n")
        self.process.stdin.flush()

    def reply(self, marker: str, timeout: float) -> str:
        """The rest of the first line of the shell's output that starts with the marker."""
        assert self.process.stdout is not None
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.process.stdout], [], [], left)[0]:
                raise TimeoutError(f"no {marker} within {timeout:.0f} s")
            line = self.process.stdout.readline()
            if not line:
                raise RuntimeError("the shell ended")
            if line.startswith(marker):
                return line[len(marker):].strip()

    def run(self, n: int, command: str) -> Tuple[int, List[str], str, str]:
        """(status, the simple commands that failed, stdout, stderr) of one README command, as written."""
        out, err, failed = (self.logs / f"{n}.{k}" for k in ("out", "err", "failed"))
        background = command.endswith("&") and not command.endswith("&&")
        # The ERR trap names any simple command of a list (`a ; b`) that failed, not only the last one's status.
        self.send(f"trap 'echo \"$BASH_COMMAND\" >> {failed}' ERR")
        self.send(f"{{ {command}\n}} > {out} 2> {err} < /dev/null; __status=$?; trap - ERR")
        self.send(f"echo __STATUS__ $__status" + (" $!" if background else ""))
        status = self.reply("__STATUS__ ", COMMAND_TIMEOUT_S).split()
        errors = failed.read_text().splitlines() if failed.exists() else []
        return int(status[0]), errors, out.read_text(), err.read_text() if err.exists() else ""

    def alive(self, pid: int) -> bool:
        try:
            os.kill(pid, 0)
            return True
        except ProcessLookupError:
            return False

    def close(self) -> None:
        try:
            self.send('kill $(jobs -p) 2>/dev/null; wait; exit 0')
            self.process.wait(timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            pass
        try:
            os.killpg(self.process.pid, signal.SIGKILL)  # anything the jobs left behind
        except ProcessLookupError:
            pass
        self.process.wait()
        for f in (self.process.stdin, self.process.stdout):
            if f:
                f.close()


class ReadmeTest(unittest.TestCase):
    def test_commands_run_as_written(self) -> None:
        """Verifies that every README command not excluded with its reason exits 0, offline and online, in order."""
        all_commands = [c for name in READMES for c in commands((ROOT / name).read_text(), name)]
        ran, skipped = [], []
        started = time.monotonic()
        with tempfile.TemporaryDirectory(prefix="readme_test.") as work:
            work = Path(work)
            for shipped in ("examples", "tests", "deploy"):  # the repository's files, as from a clone's root
                (work / shipped).symlink_to(ROOT / shipped)
            (work / "build").mkdir()
            (work / "build/release").symlink_to(BINARY_DIR)
            env = {k: v for k, v in os.environ.items() if k not in ("SKILL_TOKEN",) + ADDRESSES}
            env["PATH"] = "/usr/bin:/bin"  # the README's own `export PATH=...` puts the programs on it
            addresses = {name: f"127.0.0.1:{free_port()}" for name in ADDRESSES}
            env.update(addresses)
            shell = Shell(work, env)
            self.addCleanup(shell.close)
            for n, command in enumerate(in_run_order(all_commands)):
                reason = why_not_run(command, work)
                if reason:
                    self.assertNotEqual(reason, "a template", f"{command.where()}: {command.text}")
                    skipped.append((command, reason))
                    continue
                t0 = time.monotonic()
                status, failed, stdout, stderr = shell.run(n, command.text)
                wall = time.monotonic() - t0
                where = f"{command.where()}: {command.text}\n{stderr[-2000:]}"
                self.assertEqual((status, failed), (0, []), where)
                self.check_printed_time(command, stdout, wall)
                if command.text.endswith("&"):  # a server: up once its addresses accept
                    self.wait_for(shell, command, addresses, where)
                ran.append((command, time.monotonic() - t0))
            self.check_what_was_made(work)
        for command, reason in skipped:
            print(f"  not run: {command.where()}: {command.text[:70]}  ({reason})")
        slow = sorted(ran, key=lambda r: -r[1])[:6]
        print("slowest: " + "; ".join(f"{c.where()} {s:.1f} s" for c, s in slow))
        print(f"ran {len(ran)} README commands as written ({sum(1 for c, _ in ran if c.section in ONLINE_SECTIONS)} "
              f"online) in {time.monotonic() - started:.0f} s; {len(skipped)} not run here, each with its reason")
        self.assertGreaterEqual(len(ran), 40)

    def check_printed_time(self, command: Command, stdout: str, wall: float) -> None:
        """The time a command prints covers its run (1 s allowed for the process start and the shell's round trip)."""
        for program, figure in TIMED.items():
            if re.search(program, command.text):
                printed = re.search(figure, stdout)
                self.assertIsNotNone(printed, f"{command.where()}: no time printed: {stdout[-500:]}")
                self.assertGreaterEqual(float(printed.group(1)), 0.8 * wall - 1.0,
                                        f"{command.where()}: prints {printed.group(0)} after {wall:.1f} s")

    def wait_for(self, shell: Shell, command: Command, addresses: dict, where: str) -> None:
        wanted = [a for name, a in addresses.items() if "$" + name in command.text]
        self.assertTrue(wanted, f"a background command with no address of {ADDRESSES}: {where}")
        deadline = time.monotonic() + 90
        while not all(accepts(a) for a in wanted):
            self.assertLess(time.monotonic(), deadline, f"not listening at {wanted} after 90 s: {where}")
            time.sleep(0.1)

    def check_what_was_made(self, work: Path) -> None:
        """A few of the commands' results, beyond their exit status."""
        import json
        run = json.loads((work / "run.json").read_text())  # robot-agent --json
        self.assertEqual(len(run["operations"]), 4, run)  # experiment 3's four operations, each with an outcome
        self.assertTrue((work / "var2/skill_library.sqlite3").stat().st_size > 0)  # restore
        for page in ("skill.html", "task.html", "runs.html"):
            self.assertIn("<html", (work / page).read_text()[:2000].lower(), page)
        logs = work / ".readme_test"
        metrics = [p for p in logs.glob("*.out") if "skill_server_calls_total" in p.read_text()]
        self.assertTrue(metrics, "curl of the metrics endpoint printed no skill_server_calls_total")


if __name__ == "__main__":
    unittest.main(verbosity=2)
