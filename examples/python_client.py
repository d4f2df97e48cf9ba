#!/usr/bin/env python3
"""The Python package `skill_server` against a skill server started for the example (temporary data directory,
free port): health, upload of simulated demonstrations, learning, the learning report. Run with Debian's python3
(python3-grpcio, python3-protobuf): installed, `import skill_server` just works; from a build tree, set
PYTHONPATH=build/release/python."""

import csv
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import skill_server

with tempfile.TemporaryDirectory() as work:
    work = Path(work)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen(["skill-server", "--data-dir", str(work / "var"), "--listen", f"127.0.0.1:{port}"],
                              stdout=subprocess.PIPE, stderr=open(work / "server.log", "wb"))
    try:
        assert server.stdout.readline().startswith(b"listening on"), (work / "server.log").read_text()
        token = (work / "var" / "operator.token").read_text().strip()
        client = skill_server.connect(f"127.0.0.1:{port}", token)
        print("health:", client.health())

        subprocess.run(["skillctl", "simulate", "demos", "--count", "8", "--seed", "4", "--out", str(work / "demos")],
                       check=True, stdout=subprocess.DEVNULL)
        for path in sorted((work / "demos").glob("demo_*.csv")):
            rows = list(csv.DictReader(open(path)))
            columns = {k: [float(r[k]) for r in rows] for k in "txyz"}
            info = client.upload_demonstration("peg", columns["t"], columns["x"], columns["y"], columns["z"],
                                               source=path.name)
        print("demonstrations:", len(client.list_demonstrations("peg")))

        skill = client.learn_skill("peg")
        print("learned version", skill.version, "from", skill.report.demonstrations, "demonstrations")
        for primitive in skill.primitives:
            print(f"  {skill_server.skill_pb2.Phase.Name(primitive.phase)}: K = {primitive.report.chosen_k}")
        client.close()
    finally:
        server.terminate()
        server.wait(timeout=20)
print("python_client: ok")
