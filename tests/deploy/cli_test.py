"""The command-line conventions and the common mistakes (issue 18, acceptance 4), each answered with its message
and exit status: usage errors exit 2 with the program's prefix and a suggestion, global options go before or after
the command, every program has --version; connection refused, plaintext against TLS, an http:// prefix and a
missing token get a next step; skill-server refuses a data directory that is a file and a busy port before it
creates anything; --log-format json writes one JSON object per line.

    SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/cli_test.py
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import unittest
from pathlib import Path
from typing import List, Optional

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release")).resolve()
SKILLCTL = BINARY_DIR / "client" / "skillctl"
SERVER = BINARY_DIR / "server" / "skill-server"
PROGRAMS = {"skillctl": SKILLCTL, "skill-server": SERVER, "robot-agent": BINARY_DIR / "client/robot_agent/robot-agent",
            "scara-sim": BINARY_DIR / "sim/scara_sim/scara-sim", "skill-demo": BINARY_DIR / "client/skill-demo"}
ENV = {k: v for k, v in os.environ.items() if k not in ("SKILL_SERVER", "SKILL_TOKEN")}


def run(argv: List[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], env=ENV, capture_output=True, text=True, timeout=timeout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data_dir: Path, *extra: str) -> tuple:
    """skill-server on a free port; returns (process, address) once its token exists and it listens."""
    port = free_port()
    log = open(str(data_dir) + ".log", "wb")
    p = subprocess.Popen([str(SERVER), "--data-dir", str(data_dir), "--listen", f"127.0.0.1:{port}", *extra],
                         stdout=log, stderr=log)
    log.close()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    return p, f"127.0.0.1:{port}"


class UsageTest(unittest.TestCase):
    def assert_usage_error(self, r: subprocess.CompletedProcess, prefix: str, *parts: str) -> None:
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertTrue(r.stderr.startswith(prefix + ": error: "), r.stderr)
        for part in parts:
            self.assertIn(part, r.stderr)

    def test_unknown_option_exits_2_with_suggestion(self) -> None:
        """Verifies the contract checker's case and a near miss."""
        self.assert_usage_error(run([SKILLCTL, "segment", "--no-such-flag", "x.csv"]), "skillctl",
                                "unknown option '--no-such-flag' for 'skillctl segment'", "skillctl segment --help")
        self.assert_usage_error(run([SKILLCTL, "segment", "x.csv", "--jsn"]), "skillctl", "did you mean '--json'?")

    def test_unknown_command(self) -> None:
        """Verifies that `skillctl frobnicate` names the unknown command and a typo gets the close one."""
        r = run([SKILLCTL, "frobnicate"])
        self.assert_usage_error(r, "skillctl", "unknown command 'frobnicate' for 'skillctl'", "'segment'")
        self.assertNotIn("A subcommand is required", r.stderr)
        self.assert_usage_error(run([SKILLCTL, "segmnt", "x.csv"]), "skillctl", "did you mean 'segment'?")
        self.assert_usage_error(run([SKILLCTL, "skill", "lst"]), "skillctl", "unknown command 'lst' for 'skillctl skill'",
                                "did you mean 'list'?")
        self.assert_usage_error(run([SKILLCTL, "skill"]), "skillctl", "'skillctl skill' needs a command")

    def test_bad_value_exits_2(self) -> None:
        self.assert_usage_error(run([SKILLCTL, "--deadline", "abc", "skill", "list"]), "skillctl", "--deadline")
        self.assert_usage_error(run([SERVER, "--listne", "x"]), "skill-server", "did you mean '--listen'?")

    def test_every_program_has_version(self) -> None:
        for name, path in PROGRAMS.items():
            r = run([path, "--version"])
            self.assertEqual(r.returncode, 0, f"{name}: {r.stderr}")
            self.assertRegex(r.stdout.strip(), rf"^{name} \d+\.\d+\.\d+$")

    def test_bash_completion(self) -> None:
        """Verifies that the completion script completes commands, subcommands and options from the program."""
        script = Path(__file__).resolve().parents[2] / "deploy/package/skillctl.bash-completion"
        probe = f"""source {script}
        complete_words() {{ COMP_WORDS=("$@"); COMP_CWORD=$(($# - 1)); _skill_server_complete; echo "${{COMPREPLY[*]}}"; }}
        complete_words skillctl seg
        complete_words skillctl skill l
        complete_words skillctl --server x skill list --j
        """
        env = dict(ENV, PATH=f"{SKILLCTL.parent}:/usr/bin:/bin")
        r = subprocess.run(["bash", "-c", probe], env=env, capture_output=True, text=True, timeout=30)
        self.assertEqual(r.stdout.splitlines(), ["segment", "learn list", "--json"], r.stderr)

    def test_help_exits_0(self) -> None:
        r = run([SKILLCTL, "--help"])
        self.assertEqual(r.returncode, 0)
        self.assertIn("Subcommands:", r.stdout)


class ConnectionMistakesTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.dir = Path(tempfile.mkdtemp(prefix="skill_cli_test_"))
        cls.addClassCleanup(shutil.rmtree, cls.dir, ignore_errors=True)
        cls.server, cls.address = start_server(cls.dir / "data")
        cls.addClassCleanup(cls.stop, cls.server)
        cls.token_file = cls.dir / "data" / "operator.token"

    @staticmethod
    def stop(p: subprocess.Popen) -> None:
        p.terminate()
        p.wait(timeout=20)

    def test_global_options_after_the_command(self) -> None:
        before = run([SKILLCTL, "--server", self.address, "--token-file", self.token_file, "skill", "list", "--json"])
        after = run([SKILLCTL, "skill", "list", "--json", "--server", self.address, "--token-file", self.token_file])
        self.assertEqual(before.returncode, 0, before.stderr)
        self.assertEqual(after.returncode, 0, after.stderr)
        self.assertEqual(json.loads(before.stdout), json.loads(after.stdout))

    def test_connection_refused(self) -> None:
        r = run([SKILLCTL, "--server", f"127.0.0.1:{free_port()}", "--token", "x", "skill", "list"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("skillctl: error: UNAVAILABLE", r.stderr)
        self.assertIn("skillctl: hint: nothing listens at 127.0.0.1:", r.stderr)
        self.assertIn("start skill-server", r.stderr)

    def test_http_prefix(self) -> None:
        r = run([SKILLCTL, "--server", "http://" + self.address, "--token", "x", "skill", "list"])
        self.assertEqual(r.returncode, 1, r.stderr)
        self.assertIn("without 'http://'", r.stderr)

    def test_missing_token(self) -> None:
        r = run([SKILLCTL, "--server", self.address, "skill", "list"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("UNAUTHENTICATED", r.stderr)
        self.assertIn("hint: no token was given: pass --token-file", r.stderr)

    def test_wrong_token(self) -> None:
        r = run([SKILLCTL, "--server", self.address, "--token", "wrong", "skill", "list"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("UNAUTHENTICATED", r.stderr)
        self.assertIn("hint: the server does not know this token", r.stderr)

    def test_plaintext_against_tls(self) -> None:
        d = self.dir / "tls"
        d.mkdir()
        made = subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2",
                               "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1",
                               "-keyout", str(d / "key.pem"), "-out", str(d / "cert.pem")], capture_output=True)
        self.assertEqual(made.returncode, 0, made.stderr)
        (d / "config.yaml").write_text(f"tls:\n  cert: {d / 'cert.pem'}\n  key: {d / 'key.pem'}\n")
        server, address = start_server(d / "data", "--config", str(d / "config.yaml"))
        try:
            r = run([SKILLCTL, "--server", address, "--token-file", d / "data" / "operator.token", "skill", "list"])
            self.assertEqual(r.returncode, 2, r.stderr)
            self.assertIn("UNAVAILABLE", r.stderr)
            self.assertIn("hint: the server closed the connection: if it uses TLS", r.stderr)
            self.assertIn("--tls-ca", r.stderr)
            ok = run([SKILLCTL, "--server", address, "--tls-ca", d / "cert.pem", "--token-file",
                      d / "data" / "operator.token", "skill", "list"])
            self.assertEqual(ok.returncode, 0, ok.stderr)
        finally:
            self.stop(server)


class ServerRefusesTest(unittest.TestCase):
    def setUp(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="skill_cli_server_test_"))
        self.addCleanup(shutil.rmtree, self.dir, ignore_errors=True)

    def test_data_dir_is_a_file(self) -> None:
        f = self.dir / "afile"
        f.write_text("x")
        r = run([SERVER, "--data-dir", f, "--listen", "127.0.0.1:0"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("skill-server: error: data dir", r.stderr)
        self.assertIn("is not a directory", r.stderr)
        self.assertEqual(f.read_text(), "x")
        r = run([SERVER, "--data-dir", f / "sub", "--listen", "127.0.0.1:0"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn("is not a directory", r.stderr)

    def test_busy_port_creates_nothing(self) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            s.listen()
            port = s.getsockname()[1]
            data = self.dir / "fresh"
            r = run([SERVER, "--data-dir", data, "--listen", f"127.0.0.1:{port}"])
        self.assertEqual(r.returncode, 2, r.stderr)
        self.assertIn(f"listen 127.0.0.1:{port}: address already in use", r.stderr)
        self.assertFalse(data.exists(), "the data directory was created")

    def test_json_logs(self) -> None:
        server, address = start_server(self.dir / "data", "--log-format", "json", "--log-level", "debug")
        run([SKILLCTL, "--server", address, "--token", "wrong", "skill", "list"])
        server.terminate()
        server.wait(timeout=20)
        log = Path(str(self.dir / "data") + ".log").read_text()
        lines = [l for l in log.splitlines() if l.startswith("{")]
        self.assertGreater(len(lines), 2)
        for line in lines:
            record = json.loads(line)
            self.assertEqual(set(record), {"time", "level", "logger", "message"})
        self.assertTrue(any("UNAUTHENTICATED" in json.loads(l)["message"] for l in lines), lines)

    def test_server_log_level_filters(self) -> None:
        """Verifies skill-server's --log-level (the issue: it had none): at warn, a call's info line is not written,
        the first start's warning about the token is; the default (info) writes the call line."""
        for level, call_logged in (("warn", False), ("info", True)):
            data = self.dir / f"level-{level}"
            server, address = start_server(data, "--log-level", level)
            r = run([SKILLCTL, "--server", address, "--token-file", data / "operator.token", "skill", "list"])
            server.terminate()
            server.wait(timeout=20)
            self.assertEqual(r.returncode, 0, r.stderr)
            log = Path(str(data) + ".log").read_text()
            self.assertIn("[warning] created the first operator token", log)
            self.assertEqual("method=ListSkills" in log, call_logged, log)
            self.assertEqual("[info]" in log, call_logged, log)

    def test_robot_agent_log_level_and_json(self) -> None:
        # Nothing listens at the controller: robot-agent says so as an error, in the format and at the level asked.
        agent = PROGRAMS["robot-agent"]
        dead = f"127.0.0.1:{free_port()}"
        args = [agent, "--server", dead, "--token", "t", "--controller", dead, "--task", "t", "--skill", "s"]
        r = run(args + ["--log-format", "json"])
        self.assertEqual(r.returncode, 2, r.stderr)
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        self.assertTrue(lines, r.stderr)
        for line in lines:
            record = json.loads(line)
            self.assertEqual(set(record), {"time", "level", "logger", "message"})
            self.assertEqual(record["logger"], "robot-agent")
        self.assertTrue(any(json.loads(l)["level"] == "error" and "controller GetState: UNAVAILABLE" in
                            json.loads(l)["message"] for l in lines), lines)
        text = run(args)
        self.assertEqual(text.returncode, 2)
        self.assertTrue(text.stderr.startswith("robot-agent: controller GetState: UNAVAILABLE"), text.stderr)
        quiet = run(args + ["--log-level", "off"])
        self.assertEqual(quiet.returncode, 2)
        self.assertEqual(quiet.stderr, "")


if __name__ == "__main__":
    unittest.main(verbosity=2)
