#!/usr/bin/env python3
"""The dependency rule (README, "Architecture") as a test: fails when a target gains a dependency the design forbids.

Three views of each rule, all from the build's real artefacts:
  - the CMake link closure of the target (written at configure time by tests/deps/link_closure.cmake);
  - the NEEDED entries of the programs (readelf -d): what the loader maps at start-up;
  - the undefined symbols of the static libraries (nm -u, demangled): what their objects call.

Usage: dependency_test.py CLOSURES_FILE name=path...   (path: a program or a static library of the build)
"""
import re
import subprocess
import sys

OPENCV = r"opencv_\w+"
OPENCV_NOT_CORE = r"opencv_(?!core\b)\w+"
GRPC = r"gRPC::\w+|grpc"
SQLITE = r"SQLite::SQLite3|sqlite3"
MUJOCO = r"mujoco"
PROTOBUF = r"protobuf::\w+"

# target -> [(forbidden pattern on its link closure, why)]
CLOSURE_RULES = {
    "skill_core": [(OPENCV, "core is Eigen only"), (GRPC, "core is Eigen only"), (SQLITE, "core is Eigen only"),
                   (PROTOBUF, "core is Eigen only"), (MUJOCO, "core is Eigen only"),
                   (r"skill_(learning|vision|robot|sim)\b", "core depends on no other part")],
    "skill_learning": [(OPENCV, "learning links no OpenCV"), (GRPC, "learning links no gRPC"),
                       (SQLITE, "learning links no SQLite"), (PROTOBUF, "learning links no protobuf"),
                       (MUJOCO, "learning links no MuJoCo"),
                       (r"skill_(vision|robot|sim|media)\b", "learning is on core only")],
    "skill_robot": [(OPENCV, "robot links no OpenCV"), (GRPC, "robot links no gRPC"), (SQLITE, "robot links no SQLite"),
                    (MUJOCO, "robot links no MuJoCo"), (r"skill_(learning|vision|sim)\b", "robot is on core only")],
    "skill_arm_check": [(OPENCV, "the arm check links no OpenCV"), (GRPC, "the arm check links no gRPC"),
                        (r"skill_(vision|sim)\b", "the arm check is on robot and learning")],
    "skill_planning": [(GRPC, "planning links no gRPC"), (SQLITE, "planning links no SQLite"),
                       (PROTOBUF, "planning links no protobuf"), (MUJOCO, "planning links no MuJoCo"),
                       (r"skill_(sim|storage|server_core)\b", "planning is on learning, vision and the arm check")],
    "skill_vision": [(GRPC, "vision links no gRPC"), (SQLITE, "vision links no SQLite"), (MUJOCO, "vision links no MuJoCo"),
                     (r"opencv_(imgcodecs|videoio)", "image and video files only through the media module"),
                     (r"skill_(learning|robot|sim)\b", "vision is on core only")],
    "skill_sim": [(MUJOCO, "MuJoCo only in sim/physics"), (GRPC, "the simulator library links no gRPC")],
    "skill_robot_agent_core": [(OPENCV, "robot-agent links no OpenCV"), (MUJOCO, "robot-agent links no MuJoCo"),
                               (r"skill_(vision|sim)\b", "robot-agent links no vision or simulator")],
    "robot-agent": [(OPENCV, "robot-agent links no OpenCV"), (MUJOCO, "robot-agent links no MuJoCo"),
                    (SQLITE, "robot-agent links no SQLite"), (r"skill_(vision|sim)\b", "robot-agent links no vision or simulator")],
    # skillctl runs the offline trajectory commands and hands the rest to skillctl-full (client/skillctl/front):
    # it starts in milliseconds only while it links none of gRPC, OpenCV and their closures.
    "skillctl": [(GRPC, "skillctl's offline commands start without gRPC (skillctl-full has the online ones)"),
                 (OPENCV, "skillctl's offline commands start without OpenCV (skillctl-full has the image ones)"),
                 (r"skill_(vision|sim|media|client_rpc|client_image_io|figure_data)\b",
                  "skillctl's offline commands need none of vision, the simulator, media or the RPC client"),
                 (SQLITE, "skillctl links no SQLite"), (MUJOCO, "the operator CLI ships no physics engine")],
    "skillctl-full": [(MUJOCO, "the operator CLI ships no physics engine"),
                      (r"opencv_(imgcodecs|videoio)", "skillctl reads images and videos only through the media module"),
                      (SQLITE, "skillctl links no SQLite"), (r"skill_sim_physics", "the operator CLI ships no physics engine")],
    "skill-server": [(MUJOCO, "the server links no MuJoCo"), (r"skill_(sim|robot_agent_core)\b", "the server links no simulator")],
    "core_tests": [(MUJOCO, "the core tests link no MuJoCo"), (OPENCV, "the core tests link no OpenCV")],
    "learning_tests": [(MUJOCO, "the learning tests link no MuJoCo")],
}

# program name -> [(forbidden pattern on a NEEDED soname, why)]
NEEDED_RULES = {
    "robot-agent": [(r"libopencv_", "robot-agent loads no OpenCV"), (r"libmujoco", "robot-agent loads no MuJoCo"),
                    (r"libsqlite3", "robot-agent loads no SQLite")],
    "skillctl": [(r"libgrpc|libgpr|libabsl|libupb|libre2|libcares|libssl", "skillctl loads no gRPC (skillctl-full does)"),
                 (r"libopencv_|libtbb|liblapack|libblas", "skillctl loads no OpenCV (skillctl-full does)"),
                 (r"libmujoco", "skillctl loads no MuJoCo")],
    "skillctl-full": [(r"libmujoco", "skillctl loads no MuJoCo"),
                      (r"libopencv_(imgcodecs|videoio)", "only through the media module")],
    "skill-server": [(r"libmujoco", "the server loads no MuJoCo"), (r"libopencv_imgcodecs", "images only through the media module")],
    "core_tests": [(r"libmujoco|libopencv_|libgrpc|libsqlite3", "the core tests load Eigen code only")],
    "learning_tests": [(r"libmujoco", "the learning tests load no MuJoCo")],
}

# static library name -> [(forbidden pattern on a demangled undefined symbol, why)]
SYMBOL_RULES = {
    "skill_core": [(r"\bcv::", "core calls no OpenCV"), (r"\bgrpc|\bsqlite3_|\bmj_|\bgoogle::protobuf", "core calls no gRPC, SQLite, MuJoCo or protobuf")],
    "skill_learning": [(r"\bcv::", "learning calls no OpenCV"), (r"\bgrpc|\bsqlite3_|\bmj_|\bgoogle::protobuf", "learning calls no gRPC, SQLite, MuJoCo or protobuf")],
    "skill_robot": [(r"\bcv::", "robot calls no OpenCV"), (r"\bgrpc|\bsqlite3_|\bmj_", "robot calls no gRPC, SQLite or MuJoCo")],
    "skill_planning": [(r"\bgrpc|\bsqlite3_|\bmj_|\bgoogle::protobuf", "planning calls no gRPC, SQLite, MuJoCo or protobuf")],
    "skill_sim": [(r"\bmj_|\bmjv_|\bmjr_", "MuJoCo only in sim/physics")],
}


def check(items, rules, what):
    failures = []
    for item in items:
        for pattern, why in rules:
            if re.search(pattern, item):
                failures.append(f"{what} has {item!r}: {why}")
    return failures


def main():
    closures_file, artefacts = sys.argv[1], dict(a.split("=", 1) for a in sys.argv[2:])
    closures = {}
    with open(closures_file) as f:
        for line in f:
            name, _, rest = line.rstrip("\n").partition(": ")
            closures[name] = [x for x in rest.split(";") if x]
    failures, checked = [], 0
    for target, rules in CLOSURE_RULES.items():
        if target not in closures:
            failures.append(f"no link closure written for {target}")
            continue
        failures += check(closures[target], rules, f"{target}'s link closure")
        checked += 1
    for name, rules in NEEDED_RULES.items():
        out = subprocess.run(["readelf", "-d", artefacts[name]], check=True, capture_output=True, text=True).stdout
        needed = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)
        if not needed:
            failures.append(f"{name}: readelf found no NEEDED entries in {artefacts[name]}")
        failures += check(needed, rules, f"{name} (NEEDED)")
        checked += 1
    for name, rules in SYMBOL_RULES.items():
        out = subprocess.run(["nm", "-C", "--undefined-only", artefacts[name]], check=True, capture_output=True,
                             text=True).stdout
        symbols = [l.split(None, 1)[-1] for l in out.splitlines() if l.strip() and not l.endswith(":")]
        if not symbols:
            failures.append(f"{name}: nm found no undefined symbols in {artefacts[name]}")
        failures += check(symbols, rules, f"{name} (undefined symbol)")
        checked += 1
    for f in failures:
        print("FORBIDDEN:", f)
    print(f"{checked} views checked, {len(failures)} forbidden dependencies")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
