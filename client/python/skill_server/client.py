"""A small Python client of the skill server (skill.v1.SkillService), for researchers who script it.

It wraps the generated stubs (built by CMake into ``build/<preset>/python``) with plain Python calls that
carry the bearer token, stream uploads and plans in chunks, and raise :class:`SkillServerError` with the
server's status code name and message instead of a bare ``grpc.RpcError``.

It runs on Debian's ``python3-grpcio`` and ``python3-protobuf``, installed for ``/usr/bin/python3``::

    PYTHONPATH=build/release/python:client/python /usr/bin/python3 my_script.py

Example::

    import skill_client
    client = skill_client.connect("127.0.0.1:50051", open("var/operator.token").read().strip())
    info = client.upload_demonstration("peg-in-hole", t, x, y, z)
    skill = client.learn_skill("peg-in-hole", on_progress=print)
    header, points = client.plan_task("pegs", "peg-in-hole", image_bytes=open("scene.png", "rb").read())
    header, plan = client.plan_task_arrays("pegs", "peg-in-hole", goals=[((0.3, -0.05, 0.03), (0.25, -0.1, 0.035))])
    plan.position[:, 2].max()       # numpy: the highest point of the plan, m

Trajectories come back as numpy arrays with the ``*_arrays`` calls and :func:`trajectory_arrays` (Debian's
``python3-numpy``): ``t`` (n,), ``position`` (n, 3), ``velocity`` (n, 3), ``r`` (n,), ``operation`` (n,),
``phase`` (n,) of strings "approach-pick", "arrive-place", "withdraw" (as skillctl prints them).

Every returned value is the protobuf message of ``proto/skill/v1/service.proto`` (``skill.v1``), so every
field the server sends is there; see that file for what each one means.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, List, Optional, Sequence, Tuple, TypeVar

import grpc
from google.protobuf import descriptor_pb2
import numpy as np

import health_pb2
import health_pb2_grpc
from skill.v1 import service_pb2, service_pb2_grpc, skill_pb2

__all__ = ["SkillClient", "SkillServerError", "Trajectory", "connect", "trajectory_arrays", "service_pb2",
           "skill_pb2"]

# The server's default limit on a received message is 64 MiB; gRPC's client default of 4 MiB would refuse a
# 1080p PNG of a busy scene.
_MAX_MESSAGE_BYTES = 64 << 20
# Samples per upload message: small messages keep the stream moving; the server appends them in order.
_SAMPLES_PER_CHUNK = 256

_T = TypeVar("_T")

Point = Tuple[float, float, float]
"""A position (x, y, z) in the robot base frame, metres."""


# The phases by their skillctl names (README, "JSON output").
_PHASE_NAMES = {skill_pb2.PHASE_APPROACH_PICK: "approach-pick", skill_pb2.PHASE_ARRIVE_PLACE: "arrive-place",
                skill_pb2.PHASE_WITHDRAW: "withdraw"}


@dataclass
class Trajectory:
    """A trajectory as numpy arrays, one row per point: what a plan, a generated phase or a demonstration holds.

    Attributes:
        t: (n,) seconds from the trajectory's start (a demonstration: its recorded times).
        position: (n, 3) x, y, z in the robot base frame, metres.
        velocity: (n, 3) m/s (the central differences of the positions, as the server defines them); zeros for
            a demonstration.
        r: (n,) the tool yaw (the SCARA's j1 + j2 + r), rad; zeros where the trajectory carries none.
        operation: (n,) the 1-based operation each point belongs to (1 for one phase or a demonstration).
        phase: (n,) "approach-pick", "arrive-place" or "withdraw" ("" for a demonstration).
    """
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    r: np.ndarray
    operation: np.ndarray
    phase: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


def trajectory_arrays(points: Sequence[skill_pb2.TrajectoryPoint]) -> Trajectory:
    """The points (as plan_task returns them, or a stored Plan's) as a :class:`Trajectory` of numpy arrays."""
    n = len(points)
    return Trajectory(
        t=np.fromiter((p.t for p in points), dtype=float, count=n),
        position=np.array([(p.position.x, p.position.y, p.position.z) for p in points], dtype=float).reshape(n, 3),
        velocity=np.array([(p.velocity.x, p.velocity.y, p.velocity.z) for p in points], dtype=float).reshape(n, 3),
        r=np.fromiter((p.r for p in points), dtype=float, count=n),
        operation=np.fromiter((p.operation for p in points), dtype=np.int64, count=n),
        phase=np.array([_PHASE_NAMES.get(p.phase, "") for p in points], dtype=object))


def _samples_arrays(samples: skill_pb2.Samples) -> Trajectory:
    n = len(samples.t)
    return Trajectory(t=np.asarray(samples.t, dtype=float),
                      position=np.column_stack([np.asarray(samples.x, dtype=float), np.asarray(samples.y, dtype=float),
                                                np.asarray(samples.z, dtype=float)]).reshape(n, 3),
                      velocity=np.zeros((n, 3)), r=np.zeros(n), operation=np.ones(n, dtype=np.int64),
                      phase=np.full(n, "", dtype=object))


class SkillServerError(Exception):
    """A call the server (or the transport) refused.

    Attributes:
        code: the gRPC status code name, e.g. ``"INVALID_ARGUMENT"``, ``"NOT_FOUND"``, ``"UNAUTHENTICATED"``,
            ``"UNAVAILABLE"`` (no server there).
        message: the server's message, which names the field and the value that were wrong.
        method: the RPC that failed, e.g. ``"PlanTask"``.
    """

    def __init__(self, code: str, message: str, method: str = "") -> None:
        super().__init__(f"{method}: {code}: {message}" if method else f"{code}: {message}")
        self.code = code
        self.message = message
        self.method = method

    @classmethod
    def from_rpc_error(cls, error: grpc.RpcError, method: str) -> "SkillServerError":
        code = error.code() if hasattr(error, "code") else None
        details = error.details() if hasattr(error, "details") else None
        return cls(code.name if code is not None else "UNKNOWN", details or str(error), method)


def connect(address: str, token: str, *, root_certificates: Optional[bytes] = None,
            timeout_s: float = 60.0) -> "SkillClient":
    """Opens a channel to the skill server at ``address`` ("HOST:PORT") that sends ``token`` with every call.

    Args:
        address: where the server listens, e.g. "127.0.0.1:50051"; several replicas of one PostgreSQL library
            as "HOST:PORT,HOST:PORT,...": calls go round-robin over them, and the idempotent ones (reads, plans,
            uploads) are retried on another replica on UNAVAILABLE.
        token: a bearer token (the operator's from DIR/operator.token, or one made with CreateToken).
        root_certificates: PEM CA certificates to verify a TLS server with; None for a plaintext channel
            (the server accepts plaintext on loopback only, unless configured otherwise).
        timeout_s: the deadline of every call, seconds (learning from many demonstrations may need more).

    The channel connects lazily: a wrong address shows as ``SkillServerError("UNAVAILABLE", ...)`` on the
    first call (``health()`` is a cheap one to try).
    """
    target, first = _channel_target(address)
    options = [("grpc.max_send_message_length", _MAX_MESSAGE_BYTES),
               ("grpc.max_receive_message_length", _MAX_MESSAGE_BYTES),
               ("grpc.service_config", SERVICE_CONFIG_JSON), ("grpc.service_config_disable_resolution", 1),
               ("grpc.enable_retries", 1), ("grpc.per_rpc_retry_buffer_size", 16 << 20)]
    if first is not None:
        options.append(("grpc.default_authority", first))
        if root_certificates is not None:
            options.append(("grpc.ssl_target_name_override", first.rsplit(":", 1)[0].strip("[]")))
    if root_certificates is None:
        channel = grpc.insecure_channel(target, options=options)
    else:
        channel = grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates), options=options)
    return SkillClient(channel, token, timeout_s=timeout_s)


# Spread and retry (issue 20), the same policy as the C++ clients' (client/skill_client.cc, ServiceConfigJson):
# round-robin over every address, and the idempotent calls retried on UNAVAILABLE, up to 5 attempts. Which calls
# are idempotent is service.proto's own list, its methods' idempotency_level options (read by both clients).
def _retried_methods() -> Tuple[str, ...]:
    service = service_pb2.DESCRIPTOR.services_by_name["SkillService"]
    unknown = descriptor_pb2.MethodOptions.IDEMPOTENCY_UNKNOWN
    return tuple(m.name for m in service.methods if m.GetOptions().idempotency_level != unknown)


RETRIED_METHODS = _retried_methods()
SERVICE_CONFIG_JSON = json.dumps({
    "loadBalancingConfig": [{"round_robin": {}}],
    "retryThrottling": {"maxTokens": 20, "tokenRatio": 0.2},
    "methodConfig": [{
        "name": [{"service": "skill.v1.SkillService", "method": m} for m in RETRIED_METHODS] +
                [{"service": "grpc.health.v1.Health", "method": "Check"}],
        "retryPolicy": {"maxAttempts": 5, "initialBackoff": "0.05s", "maxBackoff": "1s", "backoffMultiplier": 2,
                        "retryableStatusCodes": ["UNAVAILABLE"]},
    }],
}, separators=(",", ":"))


def _channel_target(address: str) -> Tuple[str, Optional[str]]:
    """The gRPC target of ``address`` and, for several servers, the first entry (the authority TLS checks).

    One "HOST:PORT" is given to gRPC as it is (a DNS name with several addresses is spread over all of them);
    "HOST:PORT,HOST:PORT,..." becomes a static list "ipv4:A:P,B:P" (or "ipv6:..."), host names resolved here.
    """
    entries = [e.strip() for e in address.split(",")]
    if len(entries) == 1:
        return address, None
    v4: List[str] = []
    v6: List[str] = []
    all_v4 = all_v6 = True
    for entry in entries:
        host, sep, port = entry.rpartition(":")
        if not entry or not sep or not port:
            raise ValueError(f"address: {entry!r} of {address!r} is not HOST:PORT")
        host = host.strip("[]")
        try:
            found = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except socket.gaierror as e:
            raise ValueError(f"address: cannot resolve {host!r} of {entry!r}: {e}") from e
        mine4 = [f"{a[4][0]}:{port}" for a in found if a[0] == socket.AF_INET]
        mine6 = [f"[{a[4][0]}]:{port}" for a in found if a[0] == socket.AF_INET6]
        all_v4 = all_v4 and bool(mine4)
        all_v6 = all_v6 and bool(mine6)
        v4 += [a for a in mine4 if a not in v4]
        v6 += [a for a in mine6 if a not in v6]
    if all_v4:
        return "ipv4:" + ",".join(v4), entries[0]
    if all_v6:
        return "ipv6:" + ",".join(v6), entries[0]
    raise ValueError(f"address: {address!r} mixes IPv4 and IPv6 servers; give addresses of one family")


class SkillClient:
    """The skill server's calls as Python methods. Make one with :func:`connect`; close it when done (or use
    it as a context manager). One client may be used from several threads (gRPC channels are thread-safe)."""

    def __init__(self, channel: grpc.Channel, token: str, *, timeout_s: float = 60.0) -> None:
        if not token:
            raise ValueError("token: empty (read it from DIR/operator.token or create one with CreateToken)")
        self._channel = channel
        self._metadata = (("authorization", "Bearer " + token),)
        self._timeout_s = timeout_s
        self._stub = service_pb2_grpc.SkillServiceStub(channel)
        self._health = health_pb2_grpc.HealthStub(channel)

    # ---- lifetime ----------------------------------------------------------------------------------------------

    def close(self) -> None:
        """Closes the channel; calls in flight are cancelled."""
        self._channel.close()

    def __enter__(self) -> "SkillClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stub(self) -> service_pb2_grpc.SkillServiceStub:
        """The raw generated stub, for the calls this wrapper does not cover (pass ``metadata=`` yourself)."""
        return self._stub

    # ---- health ------------------------------------------------------------------------------------------------

    def health(self, service: str = "") -> str:
        """grpc.health.v1.Health/Check (no token needed): the serving status name, "SERVING" when up."""
        response = self._call("Health/Check", self._health.Check, health_pb2.HealthCheckRequest(service=service))
        return health_pb2.HealthCheckResponse.ServingStatus.Name(response.status)

    # ---- demonstrations ----------------------------------------------------------------------------------------

    def upload_demonstration(self, skill: str, t: Sequence[float], x: Sequence[float], y: Sequence[float],
                             z: Sequence[float], rate_hz: float = 15.0, *, frame: int = skill_pb2.FRAME_BASE,
                             source: str = "", up: Optional[Sequence[float]] = None) -> skill_pb2.DemonstrationInfo:
        """Uploads one recorded hand trajectory of ``skill`` (created on its first upload).

        Args:
            skill: the skill it demonstrates.
            t: sample times, seconds, strictly increasing; x, y, z: positions, metres, as many as t.
            rate_hz: the nominal sampling rate (the paper's tracker: 15 Hz; 0 = unknown).
            frame: skill_pb2.FRAME_BASE (robot base frame) or skill_pb2.FRAME_CAMERA.
            source: where it came from (a file name, a tracker id), kept with it.
            up: the up direction (x, y, z) of the positions' frame; None: +z. For camera-frame data give the
                camera's own up axis (the human-assembly recordings: (0, -1, 0)).

        Returns the stored demonstration's info (its id, sample count) once the server has made it durable,
        with ``operations`` (the pick-and-place operations the server found in the recording; each becomes a
        demonstration when learning) and ``warnings`` (e.g. the data's gravity axis disagrees with ``up``).
        The same content uploaded again is not stored twice: the answer is the stored demonstration's info with
        ``duplicate`` set (so a retried upload is idempotent).
        The server checks every sample (finite, time increasing) and names the first bad one.
        """
        # Lists or numpy arrays alike (an (n, 3) array of positions: upload_demonstration_array).
        t, x, y, z = (np.asarray(v, dtype=float).ravel().tolist() for v in (t, x, y, z))
        n = len(t)
        if not (len(x) == len(y) == len(z) == n):
            raise ValueError(f"t, x, y, z: {n}, {len(x)}, {len(y)}, {len(z)} values; they must be as many")

        def requests() -> Iterator[service_pb2.UploadDemonstrationRequest]:
            header = service_pb2.DemonstrationHeader(
                skill=skill, frame=frame, units="m", rate_hz=rate_hz, source=source, expected_samples=n)
            if up is not None:
                header.up.CopyFrom(_vector(up))
            yield service_pb2.UploadDemonstrationRequest(header=header)
            for start in range(0, n, _SAMPLES_PER_CHUNK):
                end = min(n, start + _SAMPLES_PER_CHUNK)
                yield service_pb2.UploadDemonstrationRequest(samples=skill_pb2.Samples(
                    t=t[start:end], x=x[start:end], y=y[start:end], z=z[start:end]))

        return self._call("UploadDemonstration", self._stub.UploadDemonstration, requests())

    def upload_demonstration_array(self, skill: str, t: np.ndarray, positions: np.ndarray, rate_hz: float = 15.0,
                                   **options: object) -> skill_pb2.DemonstrationInfo:
        """upload_demonstration with numpy arrays: ``t`` (n,) seconds and ``positions`` (n, 3) metres; the other
        arguments as upload_demonstration's."""
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions: shape {positions.shape}, expected (n, 3)")
        return self.upload_demonstration(skill, t, positions[:, 0], positions[:, 1], positions[:, 2], rate_hz,
                                         **options)

    def get_demonstration(self, demonstration_id: int) -> Tuple[skill_pb2.DemonstrationInfo, Trajectory]:
        """A stored demonstration: its info and its samples as a :class:`Trajectory` (t, position)."""
        d = self._call("GetDemonstration", self._stub.GetDemonstration,
                       service_pb2.GetDemonstrationRequest(id=demonstration_id))
        return d.info, _samples_arrays(d.samples)

    def list_demonstrations(self, skill: str) -> List[skill_pb2.DemonstrationInfo]:
        """The stored demonstrations of ``skill`` (without their samples)."""
        return list(self._call("ListDemonstrations", self._stub.ListDemonstrations,
                               service_pb2.ListDemonstrationsRequest(skill=skill)).demonstrations)

    # ---- skills ------------------------------------------------------------------------------------------------

    def learn_skill(self, skill: str, *, parameters: Optional[skill_pb2.LearningParameters] = None,
                    demonstrations: Iterable[int] = (),
                    on_progress: Optional[Callable[[str, float], None]] = None) -> skill_pb2.Skill:
        """Learns (or relearns, as a new version) ``skill`` from its stored demonstrations on the server.

        Args:
            parameters: the learning parameters; None for the defaults (the paper's values).
            demonstrations: ids to learn from; empty for every stored demonstration of the skill.
            on_progress: called with (stage, fraction in [0, 1]) for each progress event the server streams.

        Returns the learned skill with its report (segmentation, K and BIC per phase, reproduction errors; in
        ``report.verdicts`` every demonstration offered, used or refused with its reason, traced to its recording
        and sample range; in ``report.warnings`` degenerate phases). Multi-operation recordings are split into
        their operations. Needs at least 2 operations passing the quality gates (else FAILED_PRECONDITION, or
        INVALID_ARGUMENT naming each refusal).
        """
        request = service_pb2.LearnSkillRequest(skill=skill, demonstrations=list(demonstrations))
        if parameters is not None:
            request.parameters.CopyFrom(parameters)
        learned: Optional[skill_pb2.Skill] = None
        for event in self._stream("LearnSkill", self._stub.LearnSkill, request):
            if event.HasField("progress"):
                if on_progress is not None:
                    on_progress(event.progress.stage, event.progress.fraction)
            elif event.HasField("skill"):
                learned = event.skill
        if learned is None:
            raise SkillServerError("INTERNAL", "the stream ended without the learned skill", "LearnSkill")
        return learned

    def get_skill(self, skill: str, version: int = 0) -> skill_pb2.Skill:
        """A stored skill; version 0: the pinned version, else the latest."""
        return self._call("GetSkill", self._stub.GetSkill, service_pb2.GetSkillRequest(skill=skill, version=version))

    def list_skills(self) -> List[service_pb2.SkillSummary]:
        """Every stored skill: name, latest and pinned version, versions, demonstrations."""
        return list(self._call("ListSkills", self._stub.ListSkills, service_pb2.ListSkillsRequest()).skills)

    def skill_history(self, skill: str) -> List[skill_pb2.Skill]:
        """Every version of ``skill``, oldest first, each with its learning report (``skillctl skill history``)."""
        summary = next((s for s in self.list_skills() if s.name == skill), None)
        if summary is None:
            self.get_skill(skill)  # the server's NOT_FOUND
            raise SkillServerError("NOT_FOUND", f"skill '{skill}' not found", "ListSkills")
        return [self.get_skill(skill, v) for v in range(1, summary.latest_version + 1)]

    def generate_trajectory_arrays(self, skill: str, phase: str, start: Point, goal: Point, *, dt: float = 1.0 / 15.0,
                                   version: int = 0) -> Trajectory:
        """One phase of ``skill`` ("approach-pick", "arrive-place" or "withdraw") from ``start`` to ``goal`` (base
        frame, m), every ``dt`` seconds (0: the skill's own 100 steps), as a :class:`Trajectory`."""
        codes = {name: code for code, name in _PHASE_NAMES.items()}
        if phase not in codes:
            raise ValueError(f"phase: '{phase}', expected approach-pick, arrive-place or withdraw")
        request = service_pb2.GenerateTrajectoryRequest(skill=skill, skill_version=version, phase=codes[phase],
                                                        start=_vector(start), goal=_vector(goal), dt=dt)
        segment = skill_pb2.TrajectorySegment(operation=1, phase=codes[phase], first=0, last=2**32 - 1)
        columns = skill_pb2.TrajectoryChunk()
        for chunk in self._stream("GenerateTrajectory", self._stub.GenerateTrajectory, request):
            _append_columns(chunk, columns, "GenerateTrajectory")
        return _columns_arrays(columns, [segment])

    # ---- tasks -------------------------------------------------------------------------------------------------

    def import_task(self, json_text: str, rename: str = "") -> skill_pb2.Task:
        """Imports a task from its protobuf JSON (as ExportTask or ``skillctl goals learn`` give), as a new
        version (operator only). ``rename``: store it under this name instead of the one in the JSON."""
        return self._call("ImportTask", self._stub.ImportTask,
                          service_pb2.ImportTaskRequest(json=json_text, rename=rename))

    def get_task(self, task: str, version: int = 0) -> skill_pb2.Task:
        """A stored task (goal configurations); version 0: the pinned version, else the latest."""
        return self._call("GetTask", self._stub.GetTask, service_pb2.GetTaskRequest(task=task, version=version))

    # ---- calibration -------------------------------------------------------------------------------------------

    def put_calibration(self, calibration: Optional[skill_pb2.Calibration] = None, *,
                        camera_matrix: Optional[Sequence[Sequence[float]]] = None,
                        distortion: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0),
                        base_T_camera: Optional[Sequence[Sequence[float]]] = None, table_z: float = 0.0,
                        image_width: int = 0, image_height: int = 0,
                        name: str = "default") -> skill_pb2.Calibration:
        """Stores the top camera's calibration (operator only), replacing the one of that name.

        Either pass a ``skill_pb2.Calibration``, or its parts: ``camera_matrix`` 3 x 3 (pixels), ``distortion``
        k1 k2 p1 p2 k3, ``base_T_camera`` 4 x 4 (metres; the camera's pose in the robot base frame),
        ``table_z`` (m, base frame), the image size in pixels, and the calibration's name.
        Returns what was stored (with its creation time).
        """
        if calibration is None:
            if camera_matrix is None or base_T_camera is None:
                raise ValueError("give a skill_pb2.Calibration, or camera_matrix and base_T_camera")
            calibration = skill_pb2.Calibration(
                name=name, camera_matrix=_matrix(camera_matrix, 3, 3, "camera_matrix"),
                distortion=list(distortion), base_T_camera=_matrix(base_T_camera, 4, 4, "base_T_camera"),
                table_z=table_z, image_width=image_width, image_height=image_height)
        return self._call("PutCalibration", self._stub.PutCalibration,
                          service_pb2.PutCalibrationRequest(calibration=calibration))

    def get_calibration(self, name: str = "default") -> skill_pb2.Calibration:
        """The stored calibration ``name``."""
        return self._call("GetCalibration", self._stub.GetCalibration, service_pb2.GetCalibrationRequest(name=name))

    def list_calibrations(self) -> List[skill_pb2.Calibration]:
        """Every stored calibration (each camera name's latest)."""
        return list(self._call("ListCalibrations", self._stub.ListCalibrations,
                               service_pb2.ListCalibrationsRequest()).calibrations)

    # ---- executions --------------------------------------------------------------------------------------------

    def list_executions(self, plan_id: str = "") -> List[skill_pb2.ExecutionReport]:
        """The execution reports of the stored plan ``plan_id`` ("" = of every plan, where the server lists
        them all)."""
        return list(self._call("ListExecutions", self._stub.ListExecutions,
                               service_pb2.ListExecutionsRequest(plan_id=plan_id)).executions)

    # ---- planning ----------------------------------------------------------------------------------------------

    def plan_task_arrays(self, task: str, skill: str, **options: object) -> Tuple[skill_pb2.PlanHeader, Trajectory]:
        """plan_task with the points as a :class:`Trajectory` of numpy arrays (the same arguments), decoded from
        the stream's columns straight into the arrays."""
        header, columns = self._plan_columns(task, skill, **options)
        return header, _columns_arrays(columns, header.segments)


    def plan_task(self, task: str, skill: str, *, image_bytes: Optional[bytes] = None,
                  goals: Optional[Sequence[Tuple[Point, Point]]] = None,
                  gripper_rotations_rad: Optional[Sequence[float]] = None, dt: float = 0.02,
                  calibration: str = "", task_version: int = 0, skill_version: int = 0,
                  store: bool = False,
                  operations: Sequence[int] = ()) -> Tuple[skill_pb2.PlanHeader, List[skill_pb2.TrajectoryPoint]]:
        """Plans the whole task: every operation's approach-pick, arrive-place and withdraw, with gripper events.

        Give exactly one of:
            image_bytes: a PNG or JPEG of the new scene (the calibration's size): the server finds the goals;
            goals: explicit (pick, place) points per operation, in order, base frame, metres (the initial and
                final points come from the task); ``gripper_rotations_rad`` optionally the R-axis turn of each.

        Args:
            dt: seconds between points (> 0; 0.02 is a 50 Hz stream).
            calibration: the stored calibration to use with an image ("" = "default").
            store: keep the plan on the server (its id in the header) for execution reports.
            operations: plan only these operations, by the task's 1-based numbers (with goals: their numbers,
                1..n in order); empty: all.

        Returns (header, points): the header has the goals used, the gripper events and the point count; the
        points have t, position, velocity, R-axis set-point, operation and phase.
        """
        header, columns = self._plan_columns(task, skill, image_bytes=image_bytes, goals=goals,
                                             gripper_rotations_rad=gripper_rotations_rad, dt=dt,
                                             calibration=calibration, task_version=task_version,
                                             skill_version=skill_version, store=store, operations=operations)
        points: List[skill_pb2.TrajectoryPoint] = []
        _append_points(columns, header.segments, points)
        return header, points

    def _plan_columns(self, task: str, skill: str, *, image_bytes: Optional[bytes] = None,
                      goals: Optional[Sequence[Tuple[Point, Point]]] = None,
                      gripper_rotations_rad: Optional[Sequence[float]] = None, dt: float = 0.02,
                      calibration: str = "", task_version: int = 0, skill_version: int = 0,
                      store: bool = False,
                      operations: Sequence[int] = ()) -> Tuple[skill_pb2.PlanHeader, skill_pb2.TrajectoryChunk]:
        """The PlanTask stream read into its header and its points' columns (a stored plan's form)."""
        if (image_bytes is None) == (goals is None):
            raise ValueError("give exactly one of image_bytes and goals")
        request = service_pb2.PlanTaskRequest(task=task, task_version=task_version, skill=skill,
                                              skill_version=skill_version, calibration=calibration, dt=dt,
                                              store=store, operations=list(operations))
        if image_bytes is not None:
            request.image = image_bytes
        else:
            rotations = list(gripper_rotations_rad) if gripper_rotations_rad is not None else [0.0] * len(goals)
            if len(rotations) != len(goals):
                raise ValueError(f"gripper_rotations_rad: {len(rotations)} values for {len(goals)} operations")
            operations = request.explicit_goals.operations
            for (pick, place), rotation in zip(goals, rotations):
                operations.add(pick=_vector(pick), place=_vector(place), gripper_rotation_rad=rotation)
        header: Optional[skill_pb2.PlanHeader] = None
        columns = skill_pb2.TrajectoryChunk()
        for chunk in self._stream("PlanTask", self._stub.PlanTask, request):
            # The first message carries the header and (normally all) the points; later ones only points.
            if chunk.HasField("header"):
                if header is not None:
                    raise SkillServerError("DATA_LOSS", "the plan stream carried a second header", "PlanTask")
                header = chunk.header
            if not chunk.HasField("points"):
                continue
            if header is None:
                raise SkillServerError("DATA_LOSS", "the plan stream sent points before its header", "PlanTask")
            _append_columns(chunk.points, columns, "PlanTask")
        if header is None:
            raise SkillServerError("DATA_LOSS", "the plan stream carried no header", "PlanTask")
        if header.points != len(columns.t):
            raise SkillServerError("DATA_LOSS", f"the plan stream announced {header.points} points, "
                                   f"{len(columns.t)} came", "PlanTask")
        return header, columns


    # ---- plumbing ----------------------------------------------------------------------------------------------

    def _call(self, method: str, rpc: Callable[..., _T], request: object) -> _T:
        try:
            return rpc(request, timeout=self._timeout_s, metadata=self._metadata)
        except grpc.RpcError as error:
            raise SkillServerError.from_rpc_error(error, method) from None

    def _stream(self, method: str, rpc: Callable[..., Iterable[_T]], request: object) -> Iterator[_T]:
        try:
            yield from rpc(request, timeout=self._timeout_s, metadata=self._metadata)
        except grpc.RpcError as error:
            raise SkillServerError.from_rpc_error(error, method) from None


def _vector(p: Sequence[float]) -> skill_pb2.Vector3:
    if len(p) != 3:
        raise ValueError(f"a point needs x, y, z, got {len(p)} value(s)")
    return skill_pb2.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _check_columns(chunk: skill_pb2.TrajectoryChunk, method: str) -> int:
    """The chunk's point count, after checking that x, y, z (and r, if given) hold one value per t."""
    n = len(chunk.t)
    named = {"x": chunk.x, "y": chunk.y, "z": chunk.z}
    if chunk.r:
        named["r"] = chunk.r
    for name, column in named.items():
        if len(column) != n:
            raise SkillServerError("DATA_LOSS", f"trajectory chunk: {len(column)} values of {name} for {n} of t",
                                   method)
    return n


def _append_columns(chunk: skill_pb2.TrajectoryChunk, columns: skill_pb2.TrajectoryChunk, method: str) -> None:
    """Appends the chunk's columns to ``columns`` (a trajectory read chunk by chunk), checking their lengths."""
    n = _check_columns(chunk, method)
    if n and len(columns.t) and bool(chunk.r) != bool(columns.r):
        raise SkillServerError("DATA_LOSS", f"trajectory chunk: yaw (r) {'for' if chunk.r else 'missing for'} "
                               f"points {len(columns.t)}..{len(columns.t) + n - 1} but not the points before", method)
    for name in ("t", "x", "y", "z", "r"):
        getattr(columns, name).extend(getattr(chunk, name))


def _columns_arrays(columns: skill_pb2.TrajectoryChunk,
                    segments: Sequence[skill_pb2.TrajectorySegment]) -> Trajectory:
    """A trajectory's columns as a :class:`Trajectory`, straight into numpy: each point's operation and phase
    from the segment holding it, its velocity the central difference of the positions (_velocities)."""
    n = len(columns.t)
    t = np.asarray(columns.t, dtype=float)
    position = np.column_stack([np.asarray(columns.x, dtype=float), np.asarray(columns.y, dtype=float),
                                np.asarray(columns.z, dtype=float)]).reshape(n, 3)
    operation = np.zeros(n, dtype=np.int64)
    phase = np.full(n, "", dtype=object)
    covered = 0
    for s in segments:
        if s.first != covered or s.last < s.first:
            break
        end = min(n, s.last + 1)
        operation[s.first:end] = s.operation
        phase[s.first:end] = _PHASE_NAMES.get(s.phase, "")
        covered = end
        if covered == n:
            break
    if covered != n:
        raise SkillServerError("DATA_LOSS", f"trajectory: point {covered} lies in no segment", "PlanTask")
    r = np.asarray(columns.r, dtype=float) if len(columns.r) else np.zeros(n)
    return Trajectory(t=t, position=position, velocity=_velocities(t, position), r=r, operation=operation,
                      phase=phase)


def _velocities(t: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Point i's velocity: (x[b] - x[a]) * (1 / (t[b] - t[a])) with a = max(0, i - 1), b = min(n - 1, i + 1), 0 for
    a single point: skill::codec::CentralDifference's doubles (the same operations in the same order)."""
    n = t.shape[0]
    if n < 2:
        return np.zeros((n, 3))
    a = np.maximum(np.arange(n) - 1, 0)
    b = np.minimum(np.arange(n) + 1, n - 1)
    rate = 1.0 / (t[b] - t[a])
    return (position[b] - position[a]) * rate[:, None]


def _append_points(chunk: skill_pb2.TrajectoryChunk, segments: Sequence[skill_pb2.TrajectorySegment],
                   points: List[skill_pb2.TrajectoryPoint]) -> None:
    """Appends the chunk's columns to ``points`` as one TrajectoryPoint each, with the operation and phase of the
    header segment holding it (the chunk's first point is point ``len(points)`` of the plan), and sets the
    velocities of the new points and of the one before them (_set_velocities)."""
    n = _check_columns(chunk, "PlanTask")
    first = len(points)
    r = chunk.r if chunk.r else [0.0] * n
    segment = 0
    for k in range(n):
        index = len(points)
        while segment < len(segments) and segments[segment].last < index:
            segment += 1
        if segment == len(segments) or segments[segment].first > index:
            raise SkillServerError("DATA_LOSS", f"trajectory chunk: point {index} lies in no segment", "PlanTask")
        points.append(skill_pb2.TrajectoryPoint(
            t=chunk.t[k], position=skill_pb2.Vector3(x=chunk.x[k], y=chunk.y[k], z=chunk.z[k]), r=r[k],
            operation=segments[segment].operation, phase=segments[segment].phase))
    _set_velocities(points, max(0, first - 1))


def _set_velocities(points: List[skill_pb2.TrajectoryPoint], begin: int) -> None:
    """The wire carries no velocities: point i's is the central difference of the positions,
    (x[b] - x[a]) * (1 / (t[b] - t[a])) with a = max(0, i - 1), b = min(n - 1, i + 1), 0 for a single point,
    as skill::codec::CentralDifference computes it (the same doubles). Sets points begin.. of ``points``."""
    n = len(points)
    for i in range(begin, n):
        a, b = max(0, i - 1), min(n - 1, i + 1)
        rate = 1.0 / (points[b].t - points[a].t) if b > a else 0.0
        pa, pb = points[a].position, points[b].position
        points[i].velocity.x = (pb.x - pa.x) * rate
        points[i].velocity.y = (pb.y - pa.y) * rate
        points[i].velocity.z = (pb.z - pa.z) * rate


def _matrix(rows: Sequence[Sequence[float]], n_rows: int, n_cols: int, what: str) -> skill_pb2.Matrix:
    if len(rows) != n_rows or any(len(r) != n_cols for r in rows):
        raise ValueError(f"{what}: expected {n_rows} x {n_cols}")
    return skill_pb2.Matrix(rows=n_rows, cols=n_cols, data=[float(v) for r in rows for v in r])
