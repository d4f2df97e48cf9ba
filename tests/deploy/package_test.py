"""The Debian package end to end (issue 18, acceptance 2): cpack builds skill-server_VERSION_ARCH.deb, which is
unpacked into a scratch root (dpkg -x, so nothing on this machine changes); the service is started with its
unit's ExecStart (paths moved into the root, a free port added) and a NOTIFY_SOCKET, as systemd's Type=notify
would; readiness is its READY=1, then health SERVING through the installed Python package; a skill is learned
and a plan made through the installed skillctl and the installed Python package; then the server is stopped with
SIGTERM (STOPPING=1) and the root removed.

    SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/package_test.py
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import unittest
from pathlib import Path

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release")).resolve()
SKILL, TASK = "peg", "pegs"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PackageTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.work = Path(tempfile.mkdtemp(prefix="skill_package_test_"))
        cls.addClassCleanup(shutil.rmtree, cls.work, ignore_errors=True)
        out = subprocess.run(["cpack", "-G", "DEB", "--config", str(BINARY_DIR / "CPackConfig.cmake"),
                              "-B", str(cls.work / "cpack")], capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError("cpack failed:\n" + out.stdout[-3000:] + out.stderr[-3000:])
        debs = list((cls.work / "cpack").glob("skill-server_*.deb"))
        assert len(debs) == 1, debs
        cls.deb = debs[0]
        cls.root = cls.work / "root"
        subprocess.run(["dpkg", "-x", str(cls.deb), str(cls.root)], check=True)

    def test_1_package_contents(self) -> None:
        """Verifies that the package holds the programs, the module, the Python package with its stubs, the
        configuration (a conffile), the unit, the service's user, completion, and that its metadata names the
        Debian packages it needs."""
        for path in ("usr/bin/skill-server", "usr/bin/skillctl", "usr/bin/robot-agent", "usr/bin/scara-sim",
                     "usr/lib/skill-server/libskill-media.so",
                     "usr/lib/python3/dist-packages/skill_server/__init__.py",
                     "usr/lib/python3/dist-packages/skill_server/client.py",
                     "usr/lib/python3/dist-packages/skill_server/_generated/skill/v1/service_pb2_grpc.py",
                     "usr/lib/python3/dist-packages/skill_server/_generated/health_pb2.py",
                     "etc/skill-server/skill-server.yaml", "usr/lib/systemd/system/skill-server.service",
                     "usr/lib/sysusers.d/skill-server.conf", "usr/share/bash-completion/completions/skillctl"):
            self.assertTrue((self.root / path).exists() or (self.root / path).is_symlink(), path)
        info = subprocess.run(["dpkg-deb", "--info", str(self.deb)], capture_output=True, text=True, check=True).stdout
        self.assertIn("python3-grpcio", info)
        self.assertIn("libgrpc++", info)  # from dpkg-shlibdeps
        conffiles = subprocess.run(["dpkg-deb", "--ctrl-tarfile", str(self.deb)], capture_output=True, check=True)
        self.assertIn(b"/etc/skill-server/skill-server.yaml", subprocess.run(
            ["tar", "-xO", "./conffiles"], input=conffiles.stdout, capture_output=True).stdout)
        scripts = subprocess.run(["tar", "-t"], input=conffiles.stdout, capture_output=True).stdout.decode().split()
        for script in ("./postinst", "./prerm", "./postrm"):  # the user; py3clean; purge removes the state
            self.assertIn(script, scripts)
        unit = (self.root / "usr/lib/systemd/system/skill-server.service").read_text()
        for line in ("Type=notify", "User=skill-server", "StateDirectory=skill-server", "ProtectSystem=strict",
                     "NoNewPrivileges=yes"):
            self.assertIn(line + "\n", unit)
        config = (self.root / "etc/skill-server/skill-server.yaml").read_text()
        self.assertIn("data_dir: /var/lib/skill-server", config)

    def test_2_service_from_its_unit(self) -> None:
        """Verifies that the unit's command line starts a server that signals readiness, answers health SERVING
        through the installed Python package, and plans through the installed skillctl and Python package."""
        root = self.root
        unit = (root / "usr/lib/systemd/system/skill-server.service").read_text()
        exec_start = next(line.split("=", 1)[1] for line in unit.splitlines() if line.startswith("ExecStart="))
        argv = [str(root) + a if a.startswith("/") else a for a in shlex.split(exec_start)]
        port = free_port()
        argv += ["--listen", f"127.0.0.1:{port}"]
        state = root / "var/lib/skill-server"  # what StateDirectory= makes
        state.mkdir(parents=True, mode=0o750)
        notify_path = str(self.work / "notify")
        notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        notify.bind(notify_path)
        notify.settimeout(20.0)
        env = {"PATH": "/usr/bin:/bin", "NOTIFY_SOCKET": notify_path}
        log = open(self.work / "server.log", "wb")
        server = subprocess.Popen(argv, env=env, stdout=log, stderr=log)
        try:
            message = notify.recv(4096).decode()
            self.assertIn("READY=1", message)
            self.assertIn(f"STATUS=listening on 127.0.0.1:{port}", message)
            token = (state / "operator.token").read_text().strip()
            self.assertEqual(oct((state / "operator.token").stat().st_mode & 0o777), "0o600")

            skillctl = str(root / "usr/bin/skillctl")
            ctl_env = {"PATH": "/usr/bin:/bin", "SKILL_SERVER": f"127.0.0.1:{port}", "SKILL_TOKEN": token}
            def ctl(*args: str) -> str:
                r = subprocess.run([skillctl, *args], env=ctl_env, capture_output=True, text=True, timeout=120)
                self.assertEqual(r.returncode, 0, f"skillctl {' '.join(args)}: {r.stderr}")
                return r.stdout
            self.assertTrue(ctl("--version").startswith("skillctl "))
            demos = self.work / "demos"
            ctl("simulate", "demos", "--count", "6", "--seed", "3", "--out", str(demos))
            ctl("demo", "upload", SKILL, *sorted(str(p) for p in demos.glob("demo_*.csv")))
            ctl("skill", "learn", SKILL)

            python = f"""
import json, sys
import skill_server
assert skill_server.__file__.startswith({str(root)!r}), skill_server.__file__
c = skill_server.connect("127.0.0.1:{port}", {token!r})
print(json.dumps({{"health": c.health(), "version": skill_server.__version__}}))
from google.protobuf import json_format
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
import synthetic_task  # the task of one operation (tests/deploy/synthetic_task.py; the package's own skill_pb2)
t = synthetic_task.task(skill_server.skill_pb2)
c.import_task(json_format.MessageToJson(t))
header, points = c.plan_task("{TASK}", "{SKILL}", goals=synthetic_task.GOALS, dt=0.02)
print(json.dumps({{"points": len(points), "last": [points[-1].position.x, points[-1].position.y]}}))
"""
            py_env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(root / "usr/lib/python3/dist-packages")}
            r = subprocess.run(["/usr/bin/python3", "-c", python], env=py_env, capture_output=True, text=True,
                               timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            lines = [json.loads(l) for l in r.stdout.splitlines()]
            self.assertEqual(lines[0]["health"], "SERVING")
            self.assertGreater(lines[1]["points"], 50)
            self.assertAlmostEqual(lines[1]["last"][0], 0.15, places=2)  # ends at the task's final point

            csv = ctl("plan", TASK, "--skill", SKILL, "--pick", "0.30,-0.05,0.03", "--place", "0.25,-0.10,0.035",
                      "--dt", "0.02", "--csv").splitlines()
            self.assertTrue(csv[0].startswith("t,x,y,z"), csv[0])
            self.assertEqual(len(csv) - 1, lines[1]["points"])  # the same plan both ways
        finally:
            server.send_signal(signal.SIGTERM)
            try:
                stopping = notify.recv(4096).decode()
            except socket.timeout:
                stopping = ""
            server.wait(timeout=20)
            notify.close()
            log.close()
        self.assertIn("STOPPING=1", stopping)
        self.assertEqual(server.returncode, 0, (self.work / "server.log").read_text()[-2000:])


if __name__ == "__main__":
    unittest.main(verbosity=2)
