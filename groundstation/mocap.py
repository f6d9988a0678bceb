"""Motion-capture input: NatNet (OptiTrack Motive) and a project-specific JSON-over-UDP format.

Every sample becomes a :class:`Pose` in the project's world frame (x forward, y left, z up, metres)
stamped with the local receive time ``now``; the sender's own time is kept in ``source_time_s``.

Sans-I/O receivers (``receive(data, source, now) -> Pose | None``, never raise on network input,
count what they drop): :class:`NatNetReceiver`, :class:`JsonUdpReceiver`. Socket shells with a
non-blocking ``poll(now) -> list[Pose]``: :class:`NatNetClient`, :class:`JsonUdpClient`;
:func:`open_mocap` picks one from a :class:`MocapConfig`.

Axis conventions (``MocapConfig.axis_convention``), the inverse of ``sim_backend.motive``:

- ``y_up`` (Motive's default): world ``(x, y, z) = (X, -Z, Y)`` and quaternion
  ``(qx, qy, qz, qw) = (QX, -QZ, QY, QW)`` of the streamed ``(X, Y, Z)``;
- ``z_up``: streamed unchanged.

``units: mm`` scales positions by 1e-3 (Vicon/Qualisys-style bridges); NatNet streams metres.

JSON-over-UDP (project-specific, for hobby bridges): one object per datagram,
``{"t": 12.5, "bodies": {"ardrone": {"p": [x, y, z], "q": [qx, qy, qz, qw], "valid": true}}}``.
"""

from __future__ import annotations

import json
import math
import socket
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

from ardrone_proto import natnet
from ardrone_proto.errors import NatNetError
from ardrone_proto.natnet import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    FRAME_PARAM_MODELS_CHANGED,
    RIGID_BODY_TRACKING_VALID,
    FrameOfData,
    MessageId,
    ModelDef,
    NatNetVersion,
    ServerInfo,
)

__all__ = [
    "JsonUdpClient",
    "JsonUdpReceiver",
    "MocapClient",
    "MocapConfig",
    "MocapCounters",
    "NatNetClient",
    "NatNetReceiver",
    "Pose",
    "convert_pose",
    "open_mocap",
]

Address = tuple[str, int]
_ANY_HOST = ("", "0.0.0.0")
_NAN = math.nan


@dataclass(frozen=True)
class Pose:
    """A motion-capture sample in the world frame (z up, metres). ``valid=False`` means "no
    measurement" (the body was not tracked): its coordinates are NaN, never a zero pose."""

    t_rx: float
    x_m: float
    y_m: float
    z_m: float
    qx: float
    qy: float
    qz: float
    qw: float
    valid: bool
    source_time_s: float | None = None


def _is_ipv4(text: str) -> bool:
    parts = text.split(".")
    return len(parts) == 4 and all(p.isdigit() and int(p) < 256 for p in parts)


@dataclass(frozen=True)
class MocapConfig:
    """Where motion capture comes from and how to read it. Staleness thresholds live in safety."""

    source: Literal["natnet", "json_udp", "motioncapture", "qtm", "none"] = "natnet"
    server_ip: str = "127.0.0.1"  # datagrams from any other host are ignored ("0.0.0.0": any)
    local_ip: str = "127.0.0.1"  # interface to bind / join multicast on
    command_port: int = DEFAULT_COMMAND_PORT
    data_port: int = DEFAULT_DATA_PORT  # NatNet DataPort; the listening port for json_udp
    multicast_group: str = DEFAULT_MULTICAST_GROUP
    transport: Literal["multicast", "unicast"] = "multicast"
    rigid_body_id: int | None = None  # wins over the name when both are given
    rigid_body_name: str | None = "ardrone"  # resolved to an id through MODELDEF
    axis_convention: Literal["y_up", "z_up"] = "y_up"
    units: Literal["m", "mm"] = "m"
    natnet_version: str | None = None  # None: learn it from SERVERINFO (frames before are ignored)
    keepalive_period_s: float = 1.0
    retry_period_s: float = 1.0  # resend CONNECT / REQUEST_MODELDEF until answered
    # source motioncapture / qtm (groundstation.mocap_sources): the libmotioncapture system and the
    # server's host name or address (None: server_ip); command_port is its command/base port.
    system: Literal["vicon", "qualisys", "vrpn", "optitrack"] | None = None
    host: str | None = None

    def __post_init__(self) -> None:
        for name in ("server_ip", "local_ip", "multicast_group"):
            value = getattr(self, name)
            if not _is_ipv4(value):
                raise ValueError(f"{name}: expected a dotted IPv4 address, got {value!r}")
        for name in ("command_port", "data_port"):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise ValueError(f"{name}: must be in 0..65535, got {port}")
        if self.source != "none" and self.rigid_body_id is None and not self.rigid_body_name:
            raise ValueError("rigid_body_name: give rigid_body_id or rigid_body_name")
        if self.rigid_body_id is not None and self.rigid_body_id < 0:
            raise ValueError(f"rigid_body_id: must be >= 0, got {self.rigid_body_id}")
        if self.natnet_version is not None:
            try:
                version = NatNetVersion.parse(self.natnet_version)
            except ValueError as exc:
                raise ValueError(f"natnet_version: {exc}") from None
            if version.major < 3:
                raise ValueError(f"natnet_version: 3.0 or later is supported, got {self.natnet_version}")
        if self.source == "motioncapture" and self.system is None:
            raise ValueError("system: source motioncapture needs one of vicon, qualisys, vrpn, optitrack")
        if self.source in ("motioncapture", "qtm") and not self.rigid_body_name:
            raise ValueError(f"rigid_body_name: source {self.source} finds bodies by name; give one")
        for name in ("keepalive_period_s", "retry_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be > 0, got {value}")


def convert_pose(
    config: MocapConfig,
    t_rx: float,
    position: tuple[float, float, float],
    quaternion: tuple[float, float, float, float],
    valid: bool,
    source_time_s: float | None,
) -> Pose:
    """Streamed pose -> world :class:`Pose` per ``axis_convention`` and ``units``."""
    if not valid:
        return Pose(t_rx, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, False, source_time_s)
    scale = 1e-3 if config.units == "mm" else 1.0
    x, y, z = position
    x, y, z = x * scale, y * scale, z * scale
    qx, qy, qz, qw = quaternion
    if config.axis_convention == "y_up":
        x, y, z = x, -z, y
        qx, qy, qz = qx, -qz, qy
    # Pose(...) with its instance dict filled directly: the frozen dataclass's __init__ sets each
    # of the ten fields through object.__setattr__ (~2 us per pose, 100 poses a second). Same object.
    pose: Pose = _new(Pose)
    pose.__dict__.update(
        t_rx=t_rx, x_m=x, y_m=y, z_m=z, qx=qx, qy=qy, qz=qz, qw=qw, valid=True, source_time_s=source_time_s
    )
    return pose


@dataclass
class MocapCounters:
    received: int = 0  # datagrams accepted from the server
    bad: int = 0  # undecodable datagrams
    invalid: int = 0  # frames where our body had tracking_valid = 0
    ignored: int = 0  # wrong sender, unknown message, body absent, version unknown, duplicate
    poses: int = 0  # poses returned (valid or not)
    size_mismatch: int = 0  # payload_bytes disagreed with the datagram length (accepted)


def _from_allowed(config: MocapConfig, source: Address) -> bool:
    return config.server_ip in _ANY_HOST or source[0] == config.server_ip


_new = object.__new__
_isfinite = math.isfinite


class NatNetReceiver:
    """Sans-I/O NatNet client state: server version, body-name map, frames -> :class:`Pose`."""

    def __init__(self, config: MocapConfig) -> None:
        self.config = config
        self.counters = MocapCounters()
        self.server_info: ServerInfo | None = None
        self.version: NatNetVersion | None = (
            NatNetVersion.parse(config.natnet_version) if config.natnet_version else None
        )
        self.body_ids: dict[str, int] = {}
        self._layout_of: NatNetVersion | None = None  # the version _v41 was read from
        self._v41 = False
        self.needs_modeldef = config.rigid_body_id is None
        self.last_frame_number: int | None = None
        self.modeldef: ModelDef | None = None

    @property
    def body_id(self) -> int | None:
        """The id of the tracked body: configured, or resolved by name from MODELDEF."""
        if self.config.rigid_body_id is not None:
            return self.config.rigid_body_id
        assert self.config.rigid_body_name is not None
        return self.body_ids.get(self.config.rigid_body_name)

    def receive(self, data: bytes, source: Address, now: float) -> Pose | None:
        if not _from_allowed(self.config, source):
            self.counters.ignored += 1
            return None
        version = self.version
        if version is not None and version.major >= 3:
            if version is not self._layout_of:  # has_byte_counts of the current version, cached
                self._layout_of, self._v41 = version, version.has_byte_counts
            # The one-body frame in one unpack; anything else takes the general path below.
            one = natnet.decode_one_body_frame(data, self._v41)
            if one is not None:
                self.counters.received += 1
                frame_number, params, timestamp_s, only = one
                body_id = self.body_id
                if (
                    body_id is not None
                    and only[0] == body_id
                    and only[9] & RIGID_BODY_TRACKING_VALID
                    and not params & FRAME_PARAM_MODELS_CHANGED
                    and frame_number != self.last_frame_number
                ):
                    # The common frame: our body, tracked, new. _pose_of's rules with
                    # plausible_sample and convert_pose inline (the same checks and arithmetic,
                    # one call instead of four per pose); a sample they refuse goes through them.
                    _id, x, y, z, qx, qy, qz, qw = only[:8]
                    cfg = self.config
                    scale = 1e-3 if cfg.units == "mm" else 1.0
                    if (
                        _isfinite(x)
                        and _isfinite(y)
                        and _isfinite(z)
                        and abs(x * scale) <= MAX_COORDINATE_M
                        and abs(y * scale) <= MAX_COORDINATE_M
                        and abs(z * scale) <= MAX_COORDINATE_M
                        and _isfinite(qx)
                        and _isfinite(qy)
                        and _isfinite(qz)
                        and _isfinite(qw)
                        and 0.25 <= qx * qx + qy * qy + qz * qz + qw * qw <= 4.0
                    ):
                        self.last_frame_number = frame_number
                        self.counters.poses += 1
                        x, y, z = x * scale, y * scale, z * scale
                        if cfg.axis_convention == "y_up":
                            x, y, z = x, -z, y
                            qx, qy, qz = qx, -qz, qy
                        pose: Pose = _new(Pose)
                        pose.__dict__.update(
                            t_rx=now, x_m=x, y_m=y, z_m=z, qx=qx, qy=qy, qz=qz, qw=qw, valid=True,
                            source_time_s=timestamp_s,
                        )  # fmt: skip
                        return pose
                values = (
                    (*only[1:8], bool(only[9] & RIGID_BODY_TRACKING_VALID))
                    if body_id is not None and only[0] == body_id
                    else None
                )
                return self._pose_of(frame_number, params, timestamp_s, True, body_id, values, now)
        try:
            message_id, payload_bytes = natnet.packet_header(data)
            if payload_bytes != len(data) - natnet.HEADER_BYTES:
                self.counters.size_mismatch += 1
            if message_id == MessageId.NAT_FRAMEOFDATA:
                if self.version is None:
                    self.counters.ignored += 1  # the layout depends on the version: wait for SERVERINFO
                    return None
                # The common frame (rigid bodies only) without building dataclasses; anything
                # else, malformed included, goes through decode_packet below.
                fast = natnet.decode_rigid_body_frame(data, self.version)
                if fast is not None:
                    self.counters.received += 1
                    frame_number, params, timestamp_s, bodies = fast
                    body_id = self.body_id
                    raw = None
                    if body_id is not None:
                        raw = next((b for b in bodies if b[0] == body_id), None)
                    values = None if raw is None else (*raw[1:8], bool(raw[9] & RIGID_BODY_TRACKING_VALID))
                    return self._pose_of(
                        frame_number, params, timestamp_s, bool(bodies), body_id, values, now
                    )
            message = natnet.decode_packet(data, self.version or natnet.V3_0)
        except NatNetError:
            self.counters.bad += 1
            return None
        self.counters.received += 1
        if isinstance(message, ServerInfo):
            self.server_info = message
            if self.config.natnet_version is None:
                self.version = message.natnet_version
            return None
        if isinstance(message, ModelDef):
            self.modeldef = message
            self.body_ids.update({b.name: b.id for b in message.rigid_bodies})
            self.needs_modeldef = False
            return None
        if isinstance(message, FrameOfData):
            return self._frame(message, now)
        self.counters.ignored += 1  # responses, message strings, unknown ids
        return None

    def receive_frame(self, frame: FrameOfData, now: float) -> Pose | None:
        """A frame already decoded (the model backend hands frames over without bytes)."""
        self.counters.received += 1
        return self._frame(frame, now)

    def _frame(self, frame: FrameOfData, now: float) -> Pose | None:
        body_id = self.body_id
        body = frame.body(body_id) if body_id is not None else None
        values = (
            None
            if body is None
            else (body.x, body.y, body.z, body.qx, body.qy, body.qz, body.qw, body.tracking_valid)
        )
        return self._pose_of(
            frame.frame_number,
            frame.params,
            frame.timestamp_s,
            bool(frame.rigid_bodies),
            body_id,
            values,
            now,
        )

    def _pose_of(
        self,
        frame_number: int,
        frame_params: int,
        timestamp_s: float,
        has_bodies: bool,
        body_id: int | None,
        body: tuple[float, float, float, float, float, float, float, bool] | None,
        now: float,
    ) -> Pose | None:
        """A frame's pose of our body (``body``: x, y, z, qx, qy, qz, qw, tracking valid; None if
        the frame lacks it), with the duplicate, absent-body and plausibility rules."""
        if frame_params & FRAME_PARAM_MODELS_CHANGED:
            self.needs_modeldef = True
        if frame_number == self.last_frame_number:
            # Unicast may deliver the same frame to the command and the data socket.
            self.counters.ignored += 1
            return None
        if body is None:
            if body_id is None or has_bodies:
                self.needs_modeldef = self.config.rigid_body_id is None
            self.counters.ignored += 1
            return None
        self.last_frame_number = frame_number
        x, y, z, qx, qy, qz, qw, valid = body
        if valid and not plausible_sample((x, y, z), (qx, qy, qz, qw), self.config.units):
            # A "valid" NaN or absurd coordinate is bad input, not a measurement (issue 18).
            self.counters.bad += 1
            return None
        if not valid:
            self.counters.invalid += 1
        self.counters.poses += 1
        return convert_pose(self.config, now, (x, y, z), (qx, qy, qz, qw), valid, timestamp_s)


# No motion-capture volume is 10 km across: a coordinate past this is a corrupt or hostile frame.
MAX_COORDINATE_M = 10_000.0


def plausible_sample(position: Sequence[float], quaternion: Sequence[float], units: str) -> bool:
    """A streamed pose the estimator may see: finite, within ``MAX_COORDINATE_M`` of the origin,
    and a quaternion of about unit norm (Motive streams unit quaternions)."""
    scale = 1e-3 if units == "mm" else 1.0
    isfinite = math.isfinite
    for v in position:  # loops, not all(<generator>): this runs for every frame
        if not (isfinite(v) and abs(v * scale) <= MAX_COORDINATE_M):
            return False
    # sum() of the squares in order (sum starts from int 0: the same float additions as 0.0 + ...)
    norm2 = 0.0
    for v in quaternion:
        if not isfinite(v):
            return False
        norm2 += v * v
    return 0.25 <= norm2 <= 4.0


def _floats(value: object, n: int) -> tuple[float, ...] | None:
    if not isinstance(value, list) or len(value) != n:
        return None
    out: list[float] = []
    for v in value:
        number = _finite(v)
        if number is None:
            return None
        out.append(number)
    return tuple(out)


def _finite(value: object) -> float | None:
    """``value`` as a finite float, or None (a JSON integer beyond float range is not a number here)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


class JsonUdpReceiver:
    """Sans-I/O reader of the project-specific JSON-over-UDP format (see the module docstring)."""

    def __init__(self, config: MocapConfig) -> None:
        if not config.rigid_body_name:
            raise ValueError("json_udp needs rigid_body_name: bodies are keyed by name")
        self.config = config
        self.counters = MocapCounters()

    def receive(self, data: bytes, source: Address, now: float) -> Pose | None:
        if not _from_allowed(self.config, source):
            self.counters.ignored += 1
            return None
        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            # ValueError covers JSONDecodeError and the int-string length limit (over 4300 digits).
            self.counters.bad += 1
            return None
        bodies = doc.get("bodies") if isinstance(doc, Mapping) else None
        t_raw = doc.get("t") if isinstance(doc, Mapping) else None
        t = _finite(t_raw)
        if not isinstance(bodies, Mapping) or (t_raw is not None and t is None):
            self.counters.bad += 1
            return None
        self.counters.received += 1
        body = bodies.get(self.config.rigid_body_name)
        if body is None:
            self.counters.ignored += 1
            return None
        if not isinstance(body, Mapping):
            self.counters.bad += 1
            return None
        valid = body.get("valid", True)
        if not isinstance(valid, bool):
            self.counters.bad += 1
            return None
        p = _floats(body.get("p"), 3)
        q = _floats(body.get("q"), 4)
        if valid and (p is None or q is None or not plausible_sample(p, q, self.config.units)):
            self.counters.bad += 1
            return None
        if not valid:
            self.counters.invalid += 1
        self.counters.poses += 1
        position = (p[0], p[1], p[2]) if p is not None else (_NAN, _NAN, _NAN)
        quat = (q[0], q[1], q[2], q[3]) if q is not None else (_NAN, _NAN, _NAN, _NAN)
        return convert_pose(self.config, now, position, quat, valid, t)


# --- socket shells ------------------------------------------------------------------------------


class MocapClient(Protocol):
    def open(self) -> None: ...
    def close(self) -> None: ...
    def poll(self, now: float) -> list[Pose]: ...


_MAX_DATAGRAMS_PER_POLL = 512


def _multicast_bind_address(group: str) -> str:
    """Where the multicast data socket binds: the group itself where the platform allows it, so
    that only the group's datagrams reach it (never unicast to the port from any host, issue 18).

    Linux and the BSDs (macOS) accept a bind to a multicast address and filter on it; binding the
    interface IP instead would drop the multicast on Linux. Windows refuses a bind to a multicast
    address (WSAEADDRNOTAVAIL), so there the port is bound on every address and the receiver's
    source check (``server_ip``) is what keeps foreign datagrams out.
    """
    return "" if sys.platform == "win32" else group


def _drain(sock: socket.socket) -> list[tuple[bytes, Address]]:
    out: list[tuple[bytes, Address]] = []
    for _ in range(_MAX_DATAGRAMS_PER_POLL):
        try:
            data, source = sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            break
        except OSError:
            continue  # an ICMP error queued on the socket; the next read gets the data
        out.append((data, (source[0], source[1])))
    return out


@dataclass
class NatNetClient:
    """NatNet over sockets: CONNECT and REQUEST_MODELDEF (retried until answered), multicast join
    or unicast keepalives, and a non-blocking :meth:`poll`. Constructing does no I/O."""

    config: MocapConfig
    receiver: NatNetReceiver = field(init=False)

    def __post_init__(self) -> None:
        self.receiver = NatNetReceiver(self.config)
        self._command: socket.socket | None = None
        self._data: socket.socket | None = None
        self._next_connect = -math.inf
        self._next_modeldef = -math.inf
        self._next_keepalive = -math.inf
        self.send_errors = 0

    @property
    def server_command_address(self) -> Address:
        return (self.config.server_ip, self.config.command_port)

    def open(self) -> None:
        if self._command is not None:
            return
        command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        data: socket.socket | None = None
        try:
            command.setblocking(False)
            command.bind((self.config.local_ip, 0))
            if self.config.transport == "multicast":
                data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                data.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # several clients share it
                data.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                data.setblocking(False)
                data.bind((_multicast_bind_address(self.config.multicast_group), self.config.data_port))
                membership = socket.inet_aton(self.config.multicast_group) + socket.inet_aton(
                    self.config.local_ip
                )
                data.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
            # Unicast: the server sends frames to this command socket (after MODELDEF); binding
            # DataPort as well would only duplicate them and clash with a server on this host.
        except OSError:
            command.close()
            if data is not None:
                data.close()
            raise
        self._command, self._data = command, data

    def close(self) -> None:
        if self._command is not None:
            self._send(natnet.encode_request(MessageId.NAT_DISCONNECT))
        for sock in (self._command, self._data):
            if sock is not None:
                sock.close()
        self._command = self._data = None

    def __enter__(self) -> NatNetClient:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, datagram: bytes) -> None:
        if self._command is None:
            raise RuntimeError("NatNetClient is not open")
        try:
            self._command.sendto(datagram, self.server_command_address)
        except OSError:
            self.send_errors += 1

    def _commands(self, now: float) -> None:
        rx = self.receiver
        if rx.server_info is None:
            if now >= self._next_connect:
                self._send(natnet.encode_connect())
                self._next_connect = now + self.config.retry_period_s
            return
        # Unicast servers start streaming to us only after our MODELDEF request.
        if self._wants_modeldef() and now >= self._next_modeldef:
            self._send(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF))
            self._next_modeldef = now + self.config.retry_period_s
        if self.config.transport == "unicast" and now >= self._next_keepalive:
            self._send(natnet.encode_request(MessageId.NAT_KEEPALIVE))
            self._next_keepalive = now + self.config.keepalive_period_s

    def _wants_modeldef(self) -> bool:
        rx = self.receiver
        return rx.needs_modeldef or (self.config.transport == "unicast" and rx.modeldef is None)

    def poll(self, now: float) -> list[Pose]:
        """Read everything pending (bounded), send due commands; never blocks."""
        if self._command is None:
            raise RuntimeError("NatNetClient is not open")
        poses: list[Pose] = []
        for sock in (self._command, self._data):
            if sock is None:
                continue
            for data, source in _drain(sock):
                pose = self.receiver.receive(data, source, now)
                if pose is not None:
                    poses.append(pose)
        self._commands(now)
        return poses

    def get_timer(self) -> float:
        """The next time :meth:`poll` has a command to send (frames arrive whenever they do)."""
        rx = self.receiver
        if rx.server_info is None:
            return self._next_connect
        timers = [self._next_modeldef] if self._wants_modeldef() else []
        if self.config.transport == "unicast":
            timers.append(self._next_keepalive)
        return min(timers) if timers else math.inf


@dataclass
class JsonUdpClient:
    """Listens on ``local_ip:data_port`` for JSON-over-UDP datagrams."""

    config: MocapConfig
    receiver: JsonUdpReceiver = field(init=False)

    def __post_init__(self) -> None:
        self.receiver = JsonUdpReceiver(self.config)
        self._sock: socket.socket | None = None

    def open(self) -> None:
        if self._sock is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            sock.bind((self.config.local_ip, self.config.data_port))
        except OSError:
            sock.close()
            raise
        self._sock = sock

    @property
    def address(self) -> Address:
        if self._sock is None:
            raise RuntimeError("JsonUdpClient is not open")
        host, port = self._sock.getsockname()
        return (str(host), int(port))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def poll(self, now: float) -> list[Pose]:
        if self._sock is None:
            raise RuntimeError("JsonUdpClient is not open")
        poses = [self.receiver.receive(d, s, now) for d, s in _drain(self._sock)]
        return [p for p in poses if p is not None]


def open_mocap(config: MocapConfig) -> MocapClient | None:
    """The client for ``config.source`` (not yet opened), or None for ``source: none``."""
    if config.source == "natnet":
        return NatNetClient(config)
    if config.source == "json_udp":
        return JsonUdpClient(config)
    if config.source in ("motioncapture", "qtm"):
        from groundstation import mocap_sources  # imports this module: resolved at call time

        if config.source == "qtm":
            return mocap_sources.QtmSource(config)
        return mocap_sources.MotionCaptureSource(config)
    return None
