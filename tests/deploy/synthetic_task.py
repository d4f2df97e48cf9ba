"""A task of one operation with synthetic observations (no camera, no images to render), for the package checks
(package_test, install_check) to plan with explicit goals through an installed Python package. Takes the package's
own `skill_pb2`, so it imports nothing from the build tree."""

from __future__ import annotations

import struct
import zlib

TASK = "pegs"
GOALS = [((0.30, -0.05, 0.03), (0.25, -0.10, 0.035))]  # (pick, place), base frame, m


def png(side: int) -> bytes:
    """An RGBA PNG of side x side with a deterministic texture."""
    raw = b"".join(b"\x00" + bytes(v for x in range(side) for v in ((x * 37 + y * 11) % 256,) * 3 + (255,))
                   for y in range(side))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 6, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def task(skill_pb2):
    """The task as a skill.v1.Task message."""
    t = skill_pb2.Task(name=TASK, image_width=64, image_height=48, source="keyframes")
    p = t.parameters
    p.pick_frame_px, p.place_frame_px = 120, 300
    for field, v in (("initial_point", (0.15, -0.30, 0.15)), ("final_point", (0.15, 0.30, 0.15)),
                     ("pick_offset", (0, 0, -0.02)), ("peg_offset", (0, 0, -0.02))):
        getattr(p, field).CopyFrom(skill_pb2.Vector3(x=v[0], y=v[1], z=v[2]))
    p.pick_surface_m, p.place_surface_m, p.base_surface_m = 0.05, 0.055, 0.03
    p.change_threshold, p.min_change_area_px = 30.0, 200
    op = t.operations.add(operation=1, pick_area_px=900.0, place_area_px=900.0)
    for observation, side, keyframe in ((op.pre_pick, 32, 0), (op.peg_in_hole, 48, 2)):
        observation.png, observation.width, observation.height, observation.keyframe = png(side), side, side, keyframe
        observation.centre.u = observation.centre.v = side / 2
        observation.origin.u, observation.origin.v = 8.0, 0.0
    op.pick_px.u, op.pick_px.v = 24.0, 16.0
    op.place_px.u, op.place_px.v = 32.0, 24.0
    return t
