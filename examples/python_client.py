#!/usr/bin/env python3
"""The Python package `skill_server` against a skill server started for the example (temporary data directory,
free port): health, upload of simulated demonstrations (numpy arrays), learning, the learning report, one phase as
numpy arrays (plan_task_arrays gives a whole plan the same way). Run with Debian's python3 (python3-grpcio, python3-protobuf, python3-numpy): installed, `import skill_server` just works; from a build tree, set
PYTHONPATH=build/release/python."""

import csv
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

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
            t = np.array([float(r["t"]) for r in rows])
            positions = np.array([[float(r[k]) for k in "xyz"] for r in rows])  # (n, 3), metres
            info = client.upload_demonstration_array("peg", t, positions, source=path.name)
        print("demonstrations:", len(client.list_demonstrations("peg")))
        stored, samples = client.get_demonstration(info.id)
        assert np.allclose(samples.position, positions), "the stored samples are the uploaded ones"

        skill = client.learn_skill("peg")
        print("learned version", skill.version, "from", skill.report.demonstrations, "demonstrations")
        for primitive in skill.primitives:
            print(f"  {skill_server.skill_pb2.Phase.Name(primitive.phase)}: K = {primitive.report.chosen_k}")

        phase = client.generate_trajectory_arrays("peg", "arrive-place", (0.3, -0.14, 0.03), (0.28, 0.15, 0.05))
        print(f"arrive-place: {len(phase)} points over {phase.t[-1]:.2f} s, ends at", np.round(phase.position[-1], 3))
        speeds = np.linalg.norm(phase.velocity, axis=1)
        print(f"  peak speed {speeds.max():.3f} m/s, phases {sorted(set(phase.phase))}")
        client.close()
    finally:
        server.terminate()
        server.wait(timeout=20)
print("python_client: ok")
