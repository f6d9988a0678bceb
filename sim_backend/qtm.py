"""A fake Qualisys Track Manager real-time server (QTM RT protocol), streaming 6D rigid bodies.

Written from the public QTM RT protocol documentation (facts and byte layouts only): TCP, every
packet is ``uint32 size`` (bytes, header included) + ``uint32 type`` + payload, little-endian on
the little-endian port (QTM's base port 22222 + 1 = 22223, the one ``qtm-rt`` and the Qualisys C++
SDK connect to). Packet types: 0 error, 1 command, 2 XML, 3 data, 4 no more data, 6 event.
Command, error and XML payloads are NUL-terminated text.

Session (what a client sees):

- on connect: command ``QTM RT Interface connected``;
- ``Version X.Y`` -> ``Version set to X.Y`` (1.0 .. 1.25), ``Version`` -> ``Version is X.Y``;
- ``QTMVersion`` -> ``QTM Version is 2.17 (build 4000)`` (the fake's own identity);
- ``ByteOrder`` -> ``Byte order is little endian``; ``GetState`` -> event packet (connected);
- ``GetParameters <parts>`` -> XML with ``<General>`` (frequency) and ``<The_6D>`` (body count and,
  per body, ``<Name>``, colour and no points) as in QTM's answer;
- ``GetCurrentFrame <components>`` -> one data packet; ``StreamFrames AllFrames|Frequency:n|
  FrequencyDivisor:n [UDP[:addr]:port] <components>`` -> data packets over TCP (or UDP to the
  client's address), no command reply (as QTM); ``StreamFrames Stop`` -> stops, no reply;
- anything else -> an error packet (QTM's "Parse error"), the connection stays open.

Data packet payload: ``int64 timestamp`` (microseconds), ``uint32 frame number``, ``uint32
component count``, then per component ``uint32 size`` (its 8-byte header included), ``uint32
type`` (5 = 6D, 6 = 6D Euler, 11 / 12 = with residual, 2 = 3D without labels), ``uint32 body
count``, ``uint16 2D drop rate``, ``uint16 2D out-of-sync rate``, and per body ``float32 x, y, z``
(mm), ``float32 rotation[9]`` (a column-major 3x3 matrix) or ``float32 roll, pitch, yaw`` (degrees,
QTM's default "Qualisys standard" Euler definition) [+ ``float32 residual``]. A body QTM does not
track is all NaN. The Qualisys C++ SDK inside libmotioncapture asks for ``3DNoLabels 6DEuler``
over UDP (measured: ``StreamFrames AllFrames UDP:<port> 3DNoLabels 6DEuler`` after ``Version
1.19``, ``GetState``, ``GetParameters 6D``); ``qtm-rt`` as used here for ``6D`` over TCP.

Frame of reference: QTM's lab frame here is the emulator's world (x forward, y left, z up),
positions in millimetres; a client reads it with ``axis_convention: z_up``.

``FakeQtm`` is the sans-I/O core (sessions, frame encoding, the sampling grid; no sockets, no
clock); ``QtmServer`` binds 127.0.0.1 (port 0 = ephemeral) and serves it without blocking.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from sim_backend.motive import TruthPose

__all__ = [
    "DEFAULT_LITTLE_ENDIAN_PORT",
    "FakeQtm",
    "QtmBody",
    "QtmConfig",
    "QtmServer",
    "QtmSession",
    "encode_6d_frame",
    "encode_frame",
    "matrix_to_euler_deg",
    "quaternion_to_matrix",
]

DEFAULT_LITTLE_ENDIAN_PORT = 22223
PACKET_ERROR, PACKET_COMMAND, PACKET_XML, PACKET_DATA, PACKET_NO_MORE_DATA = 0, 1, 2, 3, 4
PACKET_EVENT = 6
COMPONENT_3D_NO_LABELS, COMPONENT_6D, COMPONENT_6D_EULER, COMPONENT_6D_RES = 2, 5, 6, 11
COMPONENT_6D_EULER_RES = 12
_COMPONENT_TYPES = {
    "3dnolabels": COMPONENT_3D_NO_LABELS,
    "6d": COMPONENT_6D,
    "6deuler": COMPONENT_6D_EULER,
    "6dres": COMPONENT_6D_RES,
    "6deulerres": COMPONENT_6D_EULER_RES,
}
EVENT_CONNECTED = 1
_HEADER = struct.Struct("<II")
_DATA_HEADER = struct.Struct("<qII")
_COMPONENT_HEADER = struct.Struct("<II")
_6D_HEADER = struct.Struct("<IHH")
_BODY = struct.Struct("<3f9f")
_BODY_RES = struct.Struct("<3f9ff")
_BODY_EULER = struct.Struct("<3f3f")
_BODY_EULER_RES = struct.Struct("<3f3ff")
_3D_HEADER = struct.Struct("<IHH")
_MAX_PROTOCOL = (1, 25)
_NAN_BODY = (math.nan,) * 12

Address = tuple[str, int]


@dataclass(frozen=True)
class QtmBody:
    name: str
    pose: TruthPose | None  # None: not tracked in this frame (NaN on the wire)


@dataclass(frozen=True)
class QtmConfig:
    """What the fake QTM streams. ``port`` 0 = ephemeral (QtmServer only)."""

    body_names: tuple[str, ...] = ("ardrone",)
    rate_hz: float = 100.0
    port: int = DEFAULT_LITTLE_ENDIAN_PORT
    qtm_version: str = "2.17 (build 4000)"

    def __post_init__(self) -> None:
        if not self.body_names or any(not n or "<" in n or "&" in n for n in self.body_names):
            raise ValueError("body_names: non-empty names without '<' or '&'")
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"rate_hz: must be in (0, 1000], got {self.rate_hz}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be in 0..65535, got {self.port}")


def packet(kind: int, payload: bytes) -> bytes:
    return _HEADER.pack(_HEADER.size + len(payload), kind) + payload


def _text(kind: int, text: str) -> bytes:
    return packet(kind, text.encode("utf-8") + b"\0")


def quaternion_to_matrix(qx: float, qy: float, qz: float, qw: float) -> tuple[float, ...]:
    """Rotation matrix of a unit quaternion, column-major (QTM's order)."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    r = (
        (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)),
        (2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)),
        (2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)),
    )
    return tuple(r[row][col] for col in range(3) for row in range(3))


def matrix_to_euler_deg(m: Sequence[float]) -> tuple[float, float, float]:
    """QTM's default ("Qualisys standard") Euler angles of a column-major rotation matrix:
    ``R = Rx(roll) Ry(pitch) Rz(yaw)`` (rotations about X, then the new Y, then the new Z), degrees."""
    r00, _r10, _r20, r01, _r11, _r21, r02, r12, r22 = m
    pitch = math.asin(max(-1.0, min(1.0, r02)))
    roll = math.atan2(-r12, r22)
    yaw = math.atan2(-r01, r00)
    return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw))


def _component(kind: str, bodies: Sequence[QtmBody]) -> bytes:
    if kind == "3dnolabels":
        body = _3D_HEADER.pack(0, 0, 0)  # no unidentified markers: the fake tracks bodies only
    else:
        euler = kind.startswith("6deuler")
        residual = kind.endswith("res")
        fmt = (_BODY_EULER_RES if residual else _BODY_EULER) if euler else (_BODY_RES if residual else _BODY)
        parts: list[bytes] = []
        for b in bodies:
            n_rot = 3 if euler else 9
            if b.pose is None:
                values: tuple[float, ...] = (math.nan,) * (3 + n_rot)
            else:
                p = b.pose
                matrix = quaternion_to_matrix(p.qx, p.qy, p.qz, p.qw)
                rotation = matrix_to_euler_deg(matrix) if euler else matrix
                values = (p.x * 1000.0, p.y * 1000.0, p.z * 1000.0, *rotation)
            parts.append(fmt.pack(*values, *((math.nan if b.pose is None else 0.0,) if residual else ())))
        body = _6D_HEADER.pack(len(bodies), 0, 0) + b"".join(parts)
    return _COMPONENT_HEADER.pack(_COMPONENT_HEADER.size + len(body), _COMPONENT_TYPES[kind]) + body


def encode_frame(
    timestamp_us: int, frame_number: int, bodies: Sequence[QtmBody], components: Sequence[str]
) -> bytes:
    """One data packet with the requested components (``3dnolabels``, ``6d``, ``6deuler``, ``...res``)."""
    payload = _DATA_HEADER.pack(timestamp_us, frame_number, len(components)) + b"".join(
        _component(c, bodies) for c in components
    )
    return packet(PACKET_DATA, payload)


def encode_6d_frame(
    timestamp_us: int, frame_number: int, bodies: Sequence[QtmBody], residual: bool = False
) -> bytes:
    """One data packet with a 6D (or 6D-residual) component."""
    return encode_frame(timestamp_us, frame_number, bodies, ("6dres" if residual else "6d",))


def parameters_xml(config: QtmConfig, version: tuple[int, int], parts: Sequence[str]) -> str:
    wanted = {p.lower() for p in parts} or {"all"}
    tag = f"QTM_Parameters_Ver_{version[0]}.{version[1]:02d}" if version >= (1, 10) else "QTM_Parameters"
    out = [f"<{tag}>"]
    if wanted & {"all", "general"}:
        out.append(f"<General><Frequency>{round(config.rate_hz)}</Frequency><Capture_Time>60</Capture_Time>")
        out.append("<Start_On_External_Trigger>False</Start_On_External_Trigger></General>")
    if wanted & {"all", "6d"}:
        out.append(f"<The_6D><Bodies>{len(config.body_names)}</Bodies>")
        for name in config.body_names:
            if version >= (1, 21):
                out.append(
                    f'<Body><Name>{name}</Name><Enabled>true</Enabled><Color R="255" G="0" B="0"/>'
                    "<MaximumResidual>10</MaximumResidual><MinimumMarkersInBody>3</MinimumMarkersInBody>"
                    '<BoneLengthTolerance>5</BoneLengthTolerance><Filter Preset="No filter"/>'
                    "<Points></Points><Data_origin>0</Data_origin><Data_orientation>0</Data_orientation>"
                    "</Body>"
                )
            else:
                out.append(f"<Body><Name>{name}</Name><RGBColor>255</RGBColor></Body>")
        if version < (1, 21):
            out.append(
                "<Euler><Enabled>true</Enabled><First>X</First><Second>Y</Second><Third>Z</Third></Euler>"
            )
        out.append("</The_6D>")
    out.append(f"</{tag}>")
    return "".join(out)


@dataclass
class QtmSession:
    """One client connection, sans-I/O: ``feed(bytes) -> list[bytes]`` replies, streaming state."""

    config: QtmConfig
    version: tuple[int, int] = (1, 0)
    streaming: bool = False
    components: tuple[str, ...] = ()
    udp_target: tuple[str, int] | None = None
    divisor: int = 1
    commands: list[str] = field(default_factory=list)
    errors: int = 0
    _buffer: bytes = b""

    def greeting(self) -> bytes:
        return _text(PACKET_COMMAND, "QTM RT Interface connected")

    def feed(self, data: bytes, latest_frame: Callable[[tuple[str, ...]], bytes | None]) -> list[bytes]:
        self._buffer += data
        out: list[bytes] = []
        while len(self._buffer) >= _HEADER.size:
            size, kind = _HEADER.unpack_from(self._buffer)
            if size < _HEADER.size or size > 1 << 20:
                self.errors += 1
                self._buffer = b""  # framing lost: nothing later can be trusted
                out.append(_text(PACKET_ERROR, "Parse error"))
                break
            if len(self._buffer) < size:
                break
            body, self._buffer = self._buffer[_HEADER.size : size], self._buffer[size:]
            if kind != PACKET_COMMAND:
                self.errors += 1
                out.append(_text(PACKET_ERROR, "Parse error"))
                continue
            text = body.split(b"\0", 1)[0].decode("utf-8", errors="replace").strip()
            self.commands.append(text)
            reply = self._command(text, latest_frame)
            if reply is not None:
                out.append(reply)
        return out

    def _command(self, text: str, latest_frame: Callable[[tuple[str, ...]], bytes | None]) -> bytes | None:
        words = text.split()
        if not words:
            return _text(PACKET_ERROR, "Parse error")
        verb, args = words[0].lower(), words[1:]
        if verb == "version":
            if not args:
                return _text(PACKET_COMMAND, f"Version is {self.version[0]}.{self.version[1]}")
            try:
                major_s, minor_s = args[0].split(".")
                wanted = (int(major_s), int(minor_s))
            except ValueError:
                return _text(PACKET_ERROR, "Parse error")
            if not (1, 0) <= wanted <= _MAX_PROTOCOL:
                return _text(PACKET_ERROR, "Version NOT supported")
            self.version = wanted
            return _text(PACKET_COMMAND, f"Version set to {wanted[0]}.{wanted[1]}")
        if verb == "qtmversion":
            return _text(PACKET_COMMAND, f"QTM Version is {self.config.qtm_version}")
        if verb == "byteorder":
            return _text(PACKET_COMMAND, "Byte order is little endian")
        if verb == "getstate":
            return packet(PACKET_EVENT, bytes([EVENT_CONNECTED]))
        if verb == "getparameters":
            return _text(PACKET_XML, parameters_xml(self.config, self.version, args))
        if verb == "getcurrentframe":
            components = self._components(args)
            if components is None:
                return _text(PACKET_ERROR, "Parse error")
            frame = latest_frame(components)
            return frame if frame is not None else packet(PACKET_NO_MORE_DATA, b"")
        if verb == "streamframes":
            return self._stream(args)
        return _text(PACKET_ERROR, "Parse error")

    @staticmethod
    def _components(args: Sequence[str]) -> tuple[str, ...] | None:
        components = tuple(a.lower() for a in args)
        if not components or any(c not in _COMPONENT_TYPES for c in components):
            return None  # rigid bodies (6D in its four forms) and an empty 3DNoLabels are served
        return components

    def _stream(self, args: Sequence[str]) -> bytes | None:
        if args and args[0].lower() == "stop":
            self.streaming = False
            return None
        if not args:
            return _text(PACKET_ERROR, "Parse error")
        rate = args[0].lower()
        divisor = 1
        if rate.startswith("frequencydivisor:"):
            divisor = max(1, int(rate.split(":", 1)[1]) if rate.split(":", 1)[1].isdigit() else 1)
        elif rate.startswith("frequency:"):
            value = rate.split(":", 1)[1]
            hz = float(value) if value.replace(".", "", 1).isdigit() else 0.0
            if hz <= 0:
                return _text(PACKET_ERROR, "Parse error")
            divisor = max(1, round(self.config.rate_hz / hz))
        elif rate != "allframes":
            return _text(PACKET_ERROR, "Parse error")
        rest = list(args[1:])
        udp: tuple[str, int] | None = None
        if rest and rest[0].lower().startswith("udp"):
            spec = rest.pop(0).split(":")
            try:
                udp = (spec[1], int(spec[2])) if len(spec) == 3 else ("", int(spec[1]))
            except (IndexError, ValueError):
                return _text(PACKET_ERROR, "Parse error")
        components = self._components(rest)
        if components is None:
            return _text(PACKET_ERROR, "Parse error")
        self.streaming, self.components, self.udp_target, self.divisor = True, components, udp, divisor
        return None  # QTM answers StreamFrames with the data itself


@dataclass
class FakeQtm:
    """The sampling grid and frame encoding shared by all sessions (no sockets, no clock)."""

    config: QtmConfig
    frame_number: int = 0
    _next_t: float | None = None
    _last: dict[tuple[str, ...], bytes] = field(default_factory=dict)
    _last_bodies: tuple[QtmBody, ...] = ()
    _last_ts: int = 0

    def step(self, now: float, truth: Sequence[TruthPose | None]) -> bool:
        """Sample a frame if one is due at ``now``; ``truth`` per configured body (None = lost)."""
        period = 1.0 / self.config.rate_hz
        if self._next_t is None:
            self._next_t = now
        if now + 1e-9 < self._next_t:
            return False
        self._next_t = max(self._next_t + period, now)  # no burst after a stall
        self.frame_number += 1
        names = self.config.body_names
        self._last_bodies = tuple(QtmBody(n, t) for n, t in zip(names, truth, strict=True))
        self._last_ts = round(now * 1e6)
        self._last = {}
        return True

    def frame(self, components: tuple[str, ...]) -> bytes | None:
        if not self._last_bodies:
            return None
        data = self._last.get(components)
        if data is None:
            data = encode_frame(self._last_ts, self.frame_number, self._last_bodies, components)
            self._last[components] = data
        return data

    def get_timer(self) -> float | None:
        return self._next_t


class QtmServer:
    """Sockets for :class:`FakeQtm`: a TCP listener and a UDP sender on ``host`` (127.0.0.1)."""

    def __init__(self, config: QtmConfig, *, host: str = "127.0.0.1") -> None:
        self.config = config
        self.host = host
        self.qtm = FakeQtm(config)
        self._listener: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._clients: dict[socket.socket, QtmSession] = {}
        self.sessions: list[QtmSession] = []
        self.frames_sent = 0
        self.send_errors = 0

    @property
    def port(self) -> int:
        if self._listener is None:
            raise RuntimeError("QtmServer is not open")
        port: int = self._listener.getsockname()[1]
        return port

    def open(self) -> None:
        if self._listener is not None:
            return
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.host, self.config.port))
            listener.listen(8)
            listener.setblocking(False)
            udp.bind((self.host, 0))
            udp.setblocking(False)
        except OSError:
            listener.close()
            udp.close()
            raise
        self._listener, self._udp = listener, udp

    def close(self) -> None:
        for sock in list(self._clients):
            sock.close()
        self._clients.clear()
        for s in (self._listener, self._udp):
            if s is not None:
                s.close()
        self._listener = self._udp = None

    def __enter__(self) -> QtmServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drop(self, sock: socket.socket) -> None:
        self._clients.pop(sock, None)
        sock.close()

    def _write(self, sock: socket.socket, data: bytes) -> None:
        try:
            sock.setblocking(True)  # frames are small; a stalled client is dropped by the timeout
            sock.settimeout(1.0)
            sock.sendall(data)
        except OSError:
            self.send_errors += 1
            self._drop(sock)
            return
        sock.setblocking(False)

    def poll(self, now: float, truth: Sequence[TruthPose | None]) -> int:
        """Accept, answer commands, and stream a due frame; never waits. Returns frames sent."""
        if self._listener is None or self._udp is None:
            raise RuntimeError("QtmServer is not open")
        while True:
            try:
                sock, _addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                break
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            session = QtmSession(self.config)
            self._clients[sock] = session
            self.sessions.append(session)
            self._write(sock, session.greeting())
        for sock, session in list(self._clients.items()):
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop(sock)
                continue
            if not data:
                self._drop(sock)
                continue
            for reply in session.feed(data, self.qtm.frame):
                self._write(sock, reply)
        sent = 0
        if self.qtm.step(now, truth):
            for sock, session in list(self._clients.items()):
                if not session.streaming or self.qtm.frame_number % session.divisor:
                    continue
                frame = self.qtm.frame(session.components)
                assert frame is not None
                if session.udp_target is not None:
                    host, port = session.udp_target
                    target = (host or sock.getpeername()[0], port)
                    try:
                        self._udp.sendto(frame, target)
                    except OSError:
                        self.send_errors += 1
                        continue
                else:
                    self._write(sock, frame)
                sent += 1
        self.frames_sent += sent
        return sent

    def serve_for(
        self,
        duration_s: float,
        truth_fn: Callable[[float], Sequence[TruthPose | None]],
        clock: Callable[[], float] = time.monotonic,
    ) -> int:
        """Serve in real time for ``duration_s`` (bounded, single-threaded); frames sent."""
        if self._listener is None:
            raise RuntimeError("QtmServer is not open")
        deadline = clock() + duration_s
        sent = 0
        while True:
            now = clock()
            if now >= deadline:
                return sent
            sent += self.poll(now, truth_fn(now))
            timer = self.qtm.get_timer()
            wait = min(deadline, timer if timer is not None else deadline) - clock()
            if wait > 0:
                select.select([self._listener, *self._clients], [], [], min(wait, 0.01))
