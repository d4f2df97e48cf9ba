"""The Debian package installed on this machine and removed again (issue 18, acceptance 2), as root; not part of
ctest, because it changes the machine (package_test unpacks the package into a scratch root instead):

    sudo SKILL_BINARY_DIR=build/release /usr/bin/python3 tests/deploy/install_check.py [--deb FILE]

1. cpack builds the package (or --deb gives it); `dpkg -i` installs it (postinst: the service's user).
2. The service is started as its unit would start it: without a running systemd, this check does what the unit
   asks for itself: StateDirectory= (mode, owner), User=/Group=, UMask=, NOTIFY_SOCKET for Type=notify, and then
   exactly the unit's ExecStart line; readiness is its READY=1.
3. Health SERVING through the installed Python package; a skill learned and a plan made through the installed
   skillctl (`/usr/bin/skillctl`) and the installed Python package, each importing from /usr/lib/python3.
4. SIGTERM (systemd's stop), then `dpkg -r`: only the conffile, the library in /var/lib/skill-server and dpkg's own
   record may stay; then `dpkg --purge`: nothing may stay but the system user (Debian's practice).
Fails (exit 1) naming what is wrong. Nothing may hold port 50051 (the configuration's address).
"""

from __future__ import annotations

import argparse
import json
import os
import pwd
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import List, Set

BINARY_DIR = Path(os.environ.get("SKILL_BINARY_DIR", "build/release")).resolve()
UNIT = Path("/usr/lib/systemd/system/skill-server.service")
STATE = Path("/var/lib/skill-server")
SNAPSHOT = ("/etc", "/usr", "/var/lib", "/opt")
# What dpkg -r keeps on purpose: the conffile, the service's state and dpkg's record of a removed package.
KEPT_BY_REMOVE = ("/etc/skill-server", "/var/lib/skill-server", "/var/lib/dpkg/info/skill-server.")


def files() -> Set[str]:
    out = subprocess.run(["find", *SNAPSHOT, "-xdev"], capture_output=True, text=True).stdout.split("\n")
    return {f for f in out if f and not f.startswith("/var/cache/man/")}  # man-db's index, rebuilt by its trigger


def step(text: str) -> None:
    print(f"== {text}", flush=True)


def sh(*argv: str, **kw) -> subprocess.CompletedProcess:
    print("$ " + " ".join(shlex.quote(a) for a in argv), flush=True)
    r = subprocess.run(list(argv), capture_output=True, text=True, **kw)
    print((r.stdout + r.stderr).rstrip()[-3000:], flush=True)
    if r.returncode != 0:
        sys.exit(f"install_check: FAILED: {argv[0]} exited {r.returncode}")
    return r


def start_like_the_unit(work: Path) -> subprocess.Popen:
    unit = dict(l.split("=", 1) for l in UNIT.read_text().splitlines() if "=" in l and not l.startswith("#"))
    user = pwd.getpwnam(unit["User"])
    state = Path("/var/lib") / unit["StateDirectory"]
    state.mkdir(exist_ok=True)
    os.chmod(state, int(unit["StateDirectoryMode"], 8))
    os.chown(state, user.pw_uid, user.pw_gid)
    notify_dir = work / "notify"
    notify_dir.mkdir()
    os.chmod(work, 0o755)
    os.chmod(notify_dir, 0o755)
    notify_path = str(notify_dir / "socket")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    os.chown(notify_path, user.pw_uid, user.pw_gid)
    notify.settimeout(30)
    argv = shlex.split(unit["ExecStart"])
    print(f"$ (as {unit['User']}, umask {unit['UMask']}, NOTIFY_SOCKET) " + " ".join(argv), flush=True)
    log = open(work / "service.log", "wb")
    t0 = time.monotonic()
    server = subprocess.Popen(argv, user=user.pw_uid, group=user.pw_gid, extra_groups=[],
                              umask=int(unit["UMask"], 8), env={"PATH": "/usr/bin:/bin", "NOTIFY_SOCKET": notify_path},
                              stdout=log, stderr=log)
    message = notify.recv(4096).decode()
    print(f"notify after {time.monotonic() - t0:.2f} s: {message!r}", flush=True)
    if "READY=1" not in message:
        sys.exit("install_check: FAILED: no READY=1")
    server.notify = notify  # type: ignore[attr-defined]
    return server


def use_it(work: Path) -> None:
    token = (STATE / "operator.token").read_text().strip()
    env = {"PATH": "/usr/bin:/bin", "SKILL_SERVER": "127.0.0.1:50051", "SKILL_TOKEN": token}
    if shutil.which("skillctl", path=env["PATH"]) != "/usr/bin/skillctl":
        sys.exit("install_check: FAILED: skillctl is not /usr/bin/skillctl")
    sh("skillctl", "--version", env=env)
    sh("skillctl", "simulate", "demos", "--count", "10", "--seed", "1", "--out", str(work / "demos"), env=env)
    sh("skillctl", "demo", "upload", "peg", *sorted(str(p) for p in (work / "demos").glob("demo_*.csv")), env=env)
    sh("skillctl", "skill", "learn", "peg", env=env)
    sh("skillctl", "skill", "list", env=env)
    # A task of one operation through the installed Python package (no images needed), then the same plan both ways.
    script = f"""
import json, sys
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
import synthetic_task  # tests/deploy/synthetic_task.py: the task, built with the package's own skill_pb2
sys.path.pop(0)
import skill_server
from google.protobuf import json_format
assert skill_server.__file__.startswith("/usr/lib/python3/dist-packages/"), skill_server.__file__
c = skill_server.connect("127.0.0.1:50051", {token!r})
c.import_task(json_format.MessageToJson(synthetic_task.task(skill_server.skill_pb2)))
header, plan = c.plan_task_arrays(synthetic_task.TASK, "peg", goals=synthetic_task.GOALS, dt=0.02)
print(json.dumps({{"module": skill_server.__file__, "health": c.health(), "task": synthetic_task.TASK,
                  "points": len(plan), "goals": synthetic_task.GOALS, "end": plan.position[-1].tolist()}}))
"""
    r = sh("/usr/bin/python3", "-c", script, env={"PATH": "/usr/bin:/bin"}, cwd="/")
    got = json.loads(r.stdout.splitlines()[-1])
    if got["health"] != "SERVING" or got["points"] < 50:
        sys.exit(f"install_check: FAILED: {got}")
    picks = sum((["--pick", ",".join(map(str, p)), "--place", ",".join(map(str, q))] for p, q in got["goals"]), [])
    csv = sh("skillctl", "plan", got["task"], "--skill", "peg", *picks, "--dt", "0.02", "--csv", env=env).stdout
    if len(csv.splitlines()) - 1 != got["points"]:
        sys.exit(f"install_check: FAILED: skillctl's plan has {len(csv.splitlines()) - 1} points, Python's "
                 f"{got['points']}")
    print(f"the same plan through /usr/bin/skillctl and the installed package: {got['points']} points", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--deb", help="the package (default: cpack in a scratch directory)")
    args = parser.parse_args()
    if os.geteuid() != 0:
        sys.exit("install_check: run as root (it installs the package)")
    if subprocess.run(["dpkg-query", "-W", "skill-server"], capture_output=True).returncode == 0 or STATE.exists():
        sys.exit("install_check: skill-server is installed already, or /var/lib/skill-server exists: not touched")
    work = Path(tempfile.mkdtemp(prefix="skill_install_check_"))
    try:
        deb = args.deb
        if not deb:
            step("build the package")
            sh("cpack", "-G", "DEB", "--config", str(BINARY_DIR / "CPackConfig.cmake"), "-B", str(work / "cpack"))
            deb = str(next((work / "cpack").glob("skill-server_*.deb")))
        before = files()
        step("install")
        sh("dpkg", "-i", deb)
        sh("getent", "passwd", "skill-server")
        step("start the service as its unit does")
        server = start_like_the_unit(work)
        try:
            step("use it")
            use_it(work)
        finally:
            step("stop it (SIGTERM, as systemctl stop)")
            server.send_signal(signal.SIGTERM)
            server.wait(timeout=20)
            try:
                stopping = server.notify.recv(4096).decode()  # type: ignore[attr-defined]
            except socket.timeout:
                stopping = ""
            print(f"exit {server.returncode}, notify {stopping!r}", flush=True)
        step("remove")
        sh("dpkg", "-r", "skill-server")
        left = sorted(files() - before)
        print("left after dpkg -r:\n  " + "\n  ".join(left), flush=True)
        wrong = [f for f in left if not f.startswith(KEPT_BY_REMOVE)]
        if wrong:
            sys.exit("install_check: FAILED: dpkg -r left " + ", ".join(wrong))
        step("purge")
        sh("dpkg", "--purge", "skill-server")
        left = sorted(files() - before)
        if left:
            sys.exit("install_check: FAILED: dpkg --purge left " + ", ".join(left))
        print("nothing left after dpkg --purge but the system user skill-server "
              f"({pwd.getpwnam('skill-server').pw_uid}), as Debian keeps system users", flush=True)
        if server.returncode != 0 or "STOPPING=1" not in stopping:
            sys.exit("install_check: FAILED: the stop was not clean")
        print("install_check: ok")
        return 0
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
