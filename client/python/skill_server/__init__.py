"""skill_server: the Python client of the skill server (skill.v1.SkillService).

Installed by the skill-server package (``/usr/lib/python3/dist-packages/skill_server``) or built into
``build/<preset>/python/skill_server`` (with the generated stubs); it runs on Debian's ``python3-grpcio`` and
``python3-protobuf`` (and ``python3-numpy`` for trajectories as arrays), i.e. ``/usr/bin/python3``::

    import skill_server
    client = skill_server.connect("127.0.0.1:50051", open("var/operator.token").read().strip())
    print(client.health())   # "SERVING"

See :mod:`skill_server.client` for every call.
"""

import os as _os
import sys as _sys

# The stubs generated from proto/ (skill.v1, grpc.health.v1) import each other by their proto paths
# ("from skill.v1 import skill_pb2", "import health_pb2"), so their folder goes on the path.
_GENERATED = _os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "_generated")
if _os.path.isdir(_GENERATED) and _GENERATED not in _sys.path:
    _sys.path.append(_GENERATED)

_CLIENT_NAMES = ("SkillClient", "SkillServerError", "Trajectory", "connect", "trajectory_arrays", "service_pb2",
                 "skill_pb2")


def __getattr__(name):
    # The client (gRPC and the generated stubs) is imported on first use, so that the modules that need neither
    # (skill_server.figures: matplotlib only) import from the source tree, where no stubs were generated.
    if name in _CLIENT_NAMES:
        from . import client as _client
        return getattr(_client, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


try:
    from ._version import __version__  # written by the build (client/python/CMakeLists.txt)
except ImportError:  # the source tree itself
    __version__ = "0+source"
__all__ = ["SkillClient", "SkillServerError", "Trajectory", "connect", "trajectory_arrays", "service_pb2", "skill_pb2",
           "__version__"]
