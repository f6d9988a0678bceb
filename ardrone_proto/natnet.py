"""NatNet 3.0 / 4.1 (OptiTrack Motive streaming protocol): decoders and server-side encoders.

Pure bytes <-> values, no I/O. Layouts follow ``shared/reference/natnet-protocol.md`` §1.3: every
datagram is ``uint16 message_id, uint16 payload_bytes`` then the payload, all little-endian, packed.

Decoding rules (§1.6 pitfalls):

- the payload is ``data[4 : 4 + payload_bytes]``: nothing past the declared payload is ever read,
  trailing bytes in the datagram are tolerated (see :func:`payload_size_mismatch`);
- every count is an ``int32`` checked for negativity and against the bytes left, so a hostile count
  cannot make the decoder allocate or loop;
- the 4.1 per-section byte counts are honoured (the reader jumps to their end) and the 4.1 precision
  timestamps are read only for 4.1+, following the C++ PacketClient rule
  ``(major == 4 and minor > 0) or major > 4``;
- unknown message ids decode to :class:`UnknownMessage`, they are not errors;
- any malformed input raises :class:`NatNetError` and nothing else.

Only NatNet >= 3.0 frames and model definitions are supported (rigid bodies are 38 bytes each).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ardrone_proto.errors import NatNetError

__all__ = [
    "DEFAULT_COMMAND_PORT",
    "DEFAULT_DATA_PORT",
    "DEFAULT_MULTICAST_GROUP",
    "RIGID_BODY_BYTES",
    "V3_0",
    "V4_1",
    "Connect",
    "Disconnect",
    "FrameOfData",
    "KeepAlive",
    "LabeledMarker",
    "MarkerSet",
    "MessageId",
    "MessageString",
    "ModelDef",
    "NatNetError",
    "NatNetMessage",
    "NatNetVersion",
    "Request",
    "RequestFrameOfData",
    "RequestModelDef",
    "Response",
    "RigidBody",
    "RigidBodyDescription",
    "ServerInfo",
    "Skeleton",
    "UnknownMessage",
    "UnrecognizedRequest",
    "decode_packet",
    "decode_rigid_body_frame",
    "encode_connect",
    "encode_frame",
    "encode_message_string",
    "encode_modeldef",
    "encode_packet",
    "encode_request",
    "encode_response",
    "encode_rigid_body_frame",
    "encode_server_info",
    "packet_header",
    "payload_size_mismatch",
]

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"

HEADER_BYTES = 4
MAX_PAYLOAD_BYTES = 0xFFFF  # payload_bytes is a uint16
NAME_BYTES = 256  # sSender / sServerDescription char name[256]
RIGID_BODY_BYTES = 38  # NatNet >= 3.0: int32 id, 7 float32, float32 error, int16 params
LABELED_MARKER_BYTES = 26  # NatNet >= 3.0: int32 id, 4 float32, int16 params, float32 residual

RIGID_BODY_TRACKING_VALID = 0x01
FRAME_PARAM_RECORDING = 0x01
FRAME_PARAM_MODELS_CHANGED = 0x02

_RIGID_BODY = struct.Struct("<i3f4ffh")
_LABELED_MARKER = struct.Struct("<i4fhf")
_VEC3 = struct.Struct("<3f")
_HEADER = struct.Struct("<HH")
# The common frame (rigid bodies only, every other list empty) as fixed layouts: its head up to the
# rigid bodies and its tail after them, in the 3.x/4.0 and the 4.1 (byte counts, PTP) layouts.
# Used by the encoder and the decoder as a fast path with exactly the bytes / values of the general
# code (which handles every other frame and every malformed one).
_HEAD30 = struct.Struct("<iiii")  # frame, marker sets 0, other markers 0, rigid bodies n
_TAIL30 = struct.Struct("<iiiiIIdQQQh")  # skeletons, labeled, force plates, devices 0; stamps; params
_HEAD41 = struct.Struct("<iiiiiii")  # frame, (count, bytes) of marker sets, other markers, bodies
_TAIL41 = struct.Struct("<iiiiiiiiiiIIdQQQIIh")  # (count, bytes) x5 = 0; stamps; PTP; params
# A whole one-body frame datagram (header, head, body, tail): 116 / 160 bytes.
_ONE_BODY30 = struct.Struct("<HH" + _HEAD30.format[1:] + _RIGID_BODY.format[1:] + _TAIL30.format[1:])
_ONE_BODY41 = struct.Struct("<HH" + _HEAD41.format[1:] + _RIGID_BODY.format[1:] + _TAIL41.format[1:])
assert _RIGID_BODY.size == RIGID_BODY_BYTES and _LABELED_MARKER.size == LABELED_MARKER_BYTES


class MessageId(enum.IntEnum):
    """NatNet message ids (the same in PacketClient.cpp, NatNetClient.py and libmotioncapture)."""

    NAT_CONNECT = 0
    NAT_SERVERINFO = 1
    NAT_REQUEST = 2
    NAT_RESPONSE = 3
    NAT_REQUEST_MODELDEF = 4
    NAT_MODELDEF = 5
    NAT_REQUEST_FRAMEOFDATA = 6
    NAT_FRAMEOFDATA = 7
    NAT_MESSAGESTRING = 8
    NAT_DISCONNECT = 9
    NAT_KEEPALIVE = 10
    NAT_UNRECOGNIZED_REQUEST = 100


class DatasetType(enum.IntEnum):
    """Data-description types of NAT_MODELDEF."""

    MARKERSET = 0
    RIGID_BODY = 1
    SKELETON = 2
    FORCE_PLATE = 3
    DEVICE = 4
    CAMERA = 5
    ASSET = 6


@dataclass(frozen=True, order=True)
class NatNetVersion:
    """A NatNet (or application) version ``major.minor.build.revision``, each a uint8."""

    major: int
    minor: int = 0
    build: int = 0
    revision: int = 0

    def __post_init__(self) -> None:
        for name in ("major", "minor", "build", "revision"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise ValueError(f"{name}: must be an integer in 0..255, got {value!r}")

    @classmethod
    def parse(cls, text: str) -> NatNetVersion:
        """``"4.1"`` or ``"3.0.0.0"`` -> a version; a bad text raises ``ValueError``."""
        parts = text.strip().split(".")
        if not 1 <= len(parts) <= 4 or not all(p.isdigit() for p in parts):
            raise ValueError(f"not a NatNet version: {text!r} (expected e.g. '3.0' or '4.1')")
        numbers = [int(p) for p in parts] + [0] * (4 - len(parts))
        return cls(numbers[0], numbers[1], numbers[2], numbers[3])

    def as_bytes(self) -> bytes:
        return bytes((self.major, self.minor, self.build, self.revision))

    @property
    def has_byte_counts(self) -> bool:
        """4.1+: per-section byte counts, dataset sizes and precision timestamps (C++ rule)."""
        return (self.major == 4 and self.minor > 0) or self.major > 4

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.build}.{self.revision}"


V3_0 = NatNetVersion(3, 0)
V4_1 = NatNetVersion(4, 1)


# --- messages -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Connect:
    """NAT_CONNECT. Clients disagree on the payload; whatever could be read is kept."""

    payload: bytes
    sender_name: str | None = None  # sSender name (264-byte form) or "Ping"
    app_version: NatNetVersion | None = None
    natnet_version: NatNetVersion | None = None  # the version the client asks for, if it says


@dataclass(frozen=True)
class ServerInfo:
    """NAT_SERVERINFO (sServerDescription). The last four fields exist for NatNet >= 3."""

    app_name: str
    app_version: NatNetVersion
    natnet_version: NatNetVersion
    high_res_clock_hz: int | None = None
    data_port: int | None = None
    is_multicast: bool | None = None
    multicast_group: str | None = None


@dataclass(frozen=True)
class Request:
    """NAT_REQUEST: a command string such as ``Bitstream,4.1`` or ``TimelinePlay``."""

    command: str


@dataclass(frozen=True)
class Response:
    """NAT_RESPONSE: a 4-byte int code, or a string."""

    code: int | None = None
    text: str | None = None


@dataclass(frozen=True)
class RequestModelDef:
    """NAT_REQUEST_MODELDEF."""


@dataclass(frozen=True)
class RequestFrameOfData:
    """NAT_REQUEST_FRAMEOFDATA (polling)."""


@dataclass(frozen=True)
class MessageString:
    """NAT_MESSAGESTRING."""

    text: str


@dataclass(frozen=True)
class Disconnect:
    """NAT_DISCONNECT."""


@dataclass(frozen=True)
class KeepAlive:
    """NAT_KEEPALIVE."""


@dataclass(frozen=True)
class UnrecognizedRequest:
    """NAT_UNRECOGNIZED_REQUEST."""

    payload: bytes


@dataclass(frozen=True)
class UnknownMessage:
    """A message id this codec does not know; ignored by callers, not an error."""

    message_id: int
    payload: bytes


@dataclass(frozen=True)
class RigidBodyDescription:
    """A rigid-body data description from NAT_MODELDEF."""

    name: str
    id: int
    parent_id: int = -1
    offset_x: float = 0.0
    offset_y: float = 0.0
    offset_z: float = 0.0
    marker_offsets: tuple[tuple[float, float, float], ...] = ()
    marker_labels: tuple[int, ...] = ()
    marker_names: tuple[str, ...] = ()  # NatNet >= 4.0

    def __post_init__(self) -> None:
        if len(self.marker_labels) != len(self.marker_offsets):
            raise ValueError("marker_labels: must have one label per marker offset")
        if self.marker_names and len(self.marker_names) != len(self.marker_offsets):
            raise ValueError("marker_names: must be empty or have one name per marker offset")


@dataclass(frozen=True)
class ModelDef:
    """NAT_MODELDEF. Only rigid bodies are kept; ``skipped_types`` lists the other datasets seen.

    ``incomplete`` is set when a pre-4.1 stream holds a dataset type whose size this codec cannot
    determine (force plate, device, asset): parsing stops there rather than guessing.
    """

    rigid_bodies: tuple[RigidBodyDescription, ...]
    skipped_types: tuple[int, ...] = ()
    incomplete: bool = False

    def body_by_name(self, name: str) -> RigidBodyDescription | None:
        return next((b for b in self.rigid_bodies if b.name == name), None)


@dataclass(frozen=True)
class RigidBody:
    """One rigid body of a frame (38 bytes on the wire), in the sender's frame and metres."""

    id: int
    x: float
    y: float
    z: float
    qx: float
    qy: float
    qz: float
    qw: float
    mean_error: float = 0.0
    tracking_valid: bool = True
    params: int | None = None  # raw int16; None -> derived from tracking_valid when encoding


@dataclass(frozen=True)
class MarkerSet:
    name: str
    markers: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class Skeleton:
    id: int
    bones: tuple[RigidBody, ...]


@dataclass(frozen=True)
class LabeledMarker:
    """A labeled marker (26 bytes): id's high 16 bits are the model id, low 16 the marker id."""

    id: int
    x: float
    y: float
    z: float
    size: float
    params: int = 0
    residual: float = 0.0

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF

    @property
    def occluded(self) -> bool:
        return bool(self.params & 0x01)


@dataclass(frozen=True)
class FrameOfData:
    """NAT_FRAMEOFDATA. Force plates, devices and assets are counted, not kept."""

    frame_number: int
    rigid_bodies: tuple[RigidBody, ...] = ()
    timestamp_s: float = 0.0
    marker_sets: tuple[MarkerSet, ...] = ()
    other_markers: tuple[tuple[float, float, float], ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    labeled_markers: tuple[LabeledMarker, ...] = ()
    asset_count: int = 0
    force_plate_count: int = 0
    device_count: int = 0
    timecode: int = 0
    timecode_sub: int = 0
    cam_mid_exposure: int = 0  # hi-res ticks (ServerInfo.high_res_clock_hz per second)
    cam_data_received: int = 0
    transmit: int = 0
    precision_ts_sec: int = 0  # 4.1+ (PTP), 0 when absent
    precision_ts_frac: int = 0
    params: int = 0

    @property
    def recording(self) -> bool:
        return bool(self.params & FRAME_PARAM_RECORDING)

    @property
    def tracked_models_changed(self) -> bool:
        """Set by Motive when the models changed: clients should re-request MODELDEF."""
        return bool(self.params & FRAME_PARAM_MODELS_CHANGED)

    def body(self, body_id: int) -> RigidBody | None:
        return next((b for b in self.rigid_bodies if b.id == body_id), None)


NatNetMessage = (
    Connect
    | ServerInfo
    | Request
    | Response
    | RequestModelDef
    | RequestFrameOfData
    | ModelDef
    | FrameOfData
    | MessageString
    | Disconnect
    | KeepAlive
    | UnrecognizedRequest
    | UnknownMessage
)


# --- reading ------------------------------------------------------------------------------------


@dataclass
class _Reader:
    """A cursor over the payload that raises NatNetError instead of reading past ``end``."""

    buf: bytes
    pos: int = 0
    end: int = field(default=-1)

    def __post_init__(self) -> None:
        if self.end < 0:
            self.end = len(self.buf)

    @property
    def remaining(self) -> int:
        return self.end - self.pos

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or n > self.remaining:
            raise NatNetError(f"truncated {what}: need {n} bytes, {self.remaining} left at {self.pos}")
        chunk = self.buf[self.pos : self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, st: struct.Struct, what: str) -> tuple[Any, ...]:
        return st.unpack(self.take(st.size, what))

    def i32(self, what: str) -> int:
        return int.from_bytes(self.take(4, what), "little", signed=True)

    def u32(self, what: str) -> int:
        return int.from_bytes(self.take(4, what), "little")

    def u64(self, what: str) -> int:
        return int.from_bytes(self.take(8, what), "little")

    def i16(self, what: str) -> int:
        return int.from_bytes(self.take(2, what), "little", signed=True)

    def f32(self, what: str) -> float:
        return float(struct.unpack("<f", self.take(4, what))[0])

    def f64(self, what: str) -> float:
        return float(struct.unpack("<d", self.take(8, what))[0])

    def count(self, what: str, min_item_bytes: int) -> int:
        """An int32 count, rejected when negative or when its items cannot fit in what is left."""
        n = self.i32(f"{what} count")
        if n < 0:
            raise NatNetError(f"negative {what} count {n}")
        if n * min_item_bytes > self.remaining:
            raise NatNetError(f"{what} count {n} too high for the {self.remaining} bytes left")
        return n

    def cstring(self, what: str) -> str:
        nul = self.buf.find(b"\0", self.pos, self.end)
        if nul < 0:
            raise NatNetError(f"unterminated {what} string at {self.pos}")
        text = self.buf[self.pos : nul].decode("utf-8", errors="replace")
        self.pos = nul + 1
        return text

    def section_end(self, version: NatNetVersion, what: str) -> int | None:
        """The 4.1+ byte count that follows a section count: returns the absolute end offset."""
        if not version.has_byte_counts:
            return None
        nbytes = self.i32(f"{what} byte count")
        if nbytes < 0 or nbytes > self.remaining:
            raise NatNetError(f"{what} byte count {nbytes} outside the {self.remaining} bytes left")
        return self.pos + nbytes

    def close_section(self, end: int | None, what: str) -> None:
        if end is None:
            return
        if self.pos > end:
            raise NatNetError(f"{what} overran its declared byte count by {self.pos - end} bytes")
        self.pos = end  # honour the declared size: skips fields a newer server may add


def _fixed_name(raw: bytes) -> str:
    # char[256] fields are NUL-terminated; bytes after the NUL are garbage in real captures.
    return raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")


def packet_header(data: bytes) -> tuple[int, int]:
    """``(message_id, payload_bytes)`` of a datagram; shorter than 4 bytes raises NatNetError."""
    if len(data) < HEADER_BYTES:
        raise NatNetError(f"datagram of {len(data)} bytes is shorter than the 4-byte header")
    message_id, payload_bytes = struct.unpack_from("<HH", data, 0)
    return int(message_id), int(payload_bytes)


def payload_size_mismatch(data: bytes) -> bool:
    """True when the declared payload size differs from the datagram length (accepted, but worth
    counting)."""
    _, payload_bytes = packet_header(data)
    return payload_bytes != len(data) - HEADER_BYTES


def decode_packet(data: bytes, version: NatNetVersion = V3_0) -> NatNetMessage:
    """Decode one NatNet datagram; ``version`` selects the frame and model-definition layouts
    (use the ``natnet_version`` of the server's SERVERINFO). Raises only :class:`NatNetError`."""
    message_id, payload_bytes = packet_header(data)
    payload = bytes(data[HEADER_BYTES : HEADER_BYTES + payload_bytes])
    if len(payload) < payload_bytes and message_id in (MessageId.NAT_FRAMEOFDATA, MessageId.NAT_MODELDEF):
        raise NatNetError(f"datagram truncated: payload declares {payload_bytes} bytes, has {len(payload)}")
    if message_id == MessageId.NAT_FRAMEOFDATA:
        return _decode_frame(payload, version)
    if message_id == MessageId.NAT_MODELDEF:
        return _decode_modeldef(payload, version)
    if message_id == MessageId.NAT_SERVERINFO:
        return _decode_server_info(payload)
    if message_id == MessageId.NAT_CONNECT:
        return _decode_connect(payload)
    if message_id == MessageId.NAT_REQUEST:
        return Request(_fixed_name(payload))
    if message_id == MessageId.NAT_RESPONSE:
        if len(payload) == 4:
            return Response(code=int.from_bytes(payload, "little", signed=True))
        return Response(text=_fixed_name(payload))
    if message_id == MessageId.NAT_REQUEST_MODELDEF:
        return RequestModelDef()
    if message_id == MessageId.NAT_REQUEST_FRAMEOFDATA:
        return RequestFrameOfData()
    if message_id == MessageId.NAT_MESSAGESTRING:
        return MessageString(_fixed_name(payload))
    if message_id == MessageId.NAT_DISCONNECT:
        return Disconnect()
    if message_id == MessageId.NAT_KEEPALIVE:
        return KeepAlive()
    if message_id == MessageId.NAT_UNRECOGNIZED_REQUEST:
        return UnrecognizedRequest(payload)
    return UnknownMessage(message_id, payload)


def _decode_connect(payload: bytes) -> Connect:
    if len(payload) >= NAME_BYTES + 8:
        # sSender (NatNetLib, 264 B) or the 4.x Python sample's 270-byte "Ping" form.
        name = _fixed_name(payload[:NAME_BYTES])
        app = NatNetVersion(*payload[NAME_BYTES : NAME_BYTES + 4])
        natnet = NatNetVersion(*payload[NAME_BYTES + 4 : NAME_BYTES + 8])
        if len(payload) >= 269 and name == "Ping":
            natnet = NatNetVersion(*payload[265:269])
        return Connect(payload, name, app, natnet)
    if payload:
        return Connect(payload, _fixed_name(payload))
    return Connect(payload)


def _decode_server_info(payload: bytes) -> ServerInfo:
    r = _Reader(payload)
    name = _fixed_name(r.take(NAME_BYTES, "server name"))
    app = NatNetVersion(*r.take(4, "app version"))
    natnet = NatNetVersion(*r.take(4, "NatNet version"))
    if natnet.major < 3 or r.remaining < 15:
        return ServerInfo(name, app, natnet)
    clock = r.u64("HighResClockFrequency")
    port = int.from_bytes(r.take(2, "DataPort"), "little")
    multicast = r.take(1, "IsMulticast")[0] != 0
    group = ".".join(str(b) for b in r.take(4, "MulticastGroupAddress"))
    return ServerInfo(name, app, natnet, clock, port, multicast, group)


def _require_v3(version: NatNetVersion) -> None:
    if version.major < 3:
        raise NatNetError(f"NatNet {version} is not supported (this codec reads 3.0 and later)")


def _decode_rigid_body_description(r: _Reader, version: NatNetVersion) -> RigidBodyDescription:
    name = r.cstring("rigid body name")
    body_id = r.i32("rigid body id")
    parent = r.i32("rigid body parent id")
    ox, oy, oz = (float(v) for v in r.unpack(_VEC3, "rigid body offset"))
    n = r.count("rigid body marker", 12 + 4)
    offsets = tuple(tuple(float(v) for v in r.unpack(_VEC3, "marker offset")) for _ in range(n))
    labels = tuple(r.i32("marker active label") for _ in range(n))
    names = tuple(r.cstring("marker name") for _ in range(n)) if version.major >= 4 else ()
    return RigidBodyDescription(
        name,
        body_id,
        parent,
        ox,
        oy,
        oz,
        tuple((o[0], o[1], o[2]) for o in offsets),
        labels,
        names,
    )


def _skip_markerset_description(r: _Reader) -> None:
    r.cstring("marker set name")
    n = r.count("marker set marker name", 1)
    for _ in range(n):
        r.cstring("marker name")


def _skip_skeleton_description(r: _Reader, version: NatNetVersion) -> None:
    r.cstring("skeleton name")
    r.i32("skeleton id")
    n = r.count("skeleton bone", 1 + 4 + 4 + 12)
    for _ in range(n):
        _decode_rigid_body_description(r, version)


def _skip_camera_description(r: _Reader) -> None:
    r.cstring("camera name")
    r.take(7 * 4, "camera pose")


def _decode_modeldef(payload: bytes, version: NatNetVersion) -> ModelDef:
    _require_v3(version)
    r = _Reader(payload)
    n = r.count("dataset", 4)
    bodies: list[RigidBodyDescription] = []
    skipped: list[int] = []
    for _ in range(n):
        kind = r.i32("dataset type")
        end: int | None = None
        if version.has_byte_counts:
            size = r.i32("dataset byte count")
            if size < 0 or size > r.remaining:
                raise NatNetError(f"dataset byte count {size} outside the {r.remaining} bytes left")
            end = r.pos + size
        if kind == DatasetType.RIGID_BODY:
            bodies.append(_decode_rigid_body_description(r, version))
        elif end is not None:
            skipped.append(kind)
            r.pos = end
        elif kind == DatasetType.MARKERSET:
            skipped.append(kind)
            _skip_markerset_description(r)
        elif kind == DatasetType.SKELETON:
            skipped.append(kind)
            _skip_skeleton_description(r, version)
        elif kind == DatasetType.CAMERA:
            skipped.append(kind)
            _skip_camera_description(r)
        else:
            # Before 4.1 there is no size to skip an unknown dataset by: stop instead of guessing.
            skipped.append(kind)
            return ModelDef(tuple(bodies), tuple(skipped), incomplete=True)
        r.close_section(end, "dataset")
    return ModelDef(tuple(bodies), tuple(skipped))


def _read_rigid_body(r: _Reader) -> RigidBody:
    body_id, x, y, z, qx, qy, qz, qw, err, params = r.unpack(_RIGID_BODY, "rigid body")
    return RigidBody(
        body_id,
        float(x),
        float(y),
        float(z),
        float(qx),
        float(qy),
        float(qz),
        float(qw),
        float(err),
        bool(params & RIGID_BODY_TRACKING_VALID),
        params,
    )


def _read_labeled_marker(r: _Reader) -> LabeledMarker:
    mid, x, y, z, size, params, residual = r.unpack(_LABELED_MARKER, "labeled marker")
    return LabeledMarker(
        mid,
        float(x),
        float(y),
        float(z),
        float(size),
        params,
        float(residual),
    )


def _skip_channels(r: _Reader, what: str) -> None:
    """A force plate or device: int32 id, int32 n_channels, per channel int32 n_frames + floats."""
    r.i32(f"{what} id")
    channels = r.count(f"{what} channel", 4)
    for _ in range(channels):
        frames = r.count(f"{what} channel frame", 4)
        r.take(4 * frames, f"{what} channel data")


RawRigidBody = tuple[int, float, float, float, float, float, float, float, float, int]
_FrameValues = tuple[int, list[RawRigidBody], tuple[int, int, float, int, int, int, int, int, int]]


def _frame_values(buf: bytes, start: int, stop: int, v41: bool) -> _FrameValues | None:
    """The common frame (only rigid bodies) in ``buf[start:stop]`` by fixed layouts: ``(frame
    number, raw bodies, (timecode, timecode sub, timestamp, mid exposure, data received, transmit,
    PTP s, PTP fraction, params))``; None when the payload is anything else (then the general
    decoder reads it, errors included)."""
    size = stop - start
    if v41:
        if size < _HEAD41.size:
            return None
        frame_number, nms, bms, nother, bother, n, nbytes = _HEAD41.unpack_from(buf, start)
        if nms or bms or nother or bother or n < 0 or nbytes != RIGID_BODY_BYTES * n:
            return None
        pos, tail = start + _HEAD41.size, _TAIL41
    else:
        if size < _HEAD30.size:
            return None
        frame_number, nms, nother, n = _HEAD30.unpack_from(buf, start)
        if nms or nother or n < 0:
            return None
        pos, tail = start + _HEAD30.size, _TAIL30
    end = pos + RIGID_BODY_BYTES * n
    if stop < end + tail.size:
        return None
    t = tail.unpack_from(buf, end)
    if v41:
        if any(t[:10]):
            return None
        stamps = t[10:]
    else:
        if t[0] or t[1] or t[2] or t[3]:
            return None
        stamps = (*t[4:10], 0, 0, t[10])
    unpack_body = _RIGID_BODY.unpack_from
    bodies: list[RawRigidBody] = [unpack_body(buf, off) for off in range(pos, end, RIGID_BODY_BYTES)]
    return frame_number, bodies, stamps


def decode_rigid_body_frame(
    data: bytes, version: NatNetVersion = V3_0
) -> tuple[int, int, float, list[RawRigidBody]] | None:
    """A NAT_FRAMEOFDATA datagram holding only rigid bodies, read without building dataclasses:
    ``(frame number, frame params, timestamp s, [(id, x, y, z, qx, qy, qz, qw, mean error,
    params)])``, the values :func:`decode_packet` gives. None for any other datagram (another
    message, other lists, truncated or malformed, an unsupported version): decode it with
    :func:`decode_packet`, which reads or rejects it."""
    if len(data) < HEADER_BYTES or version.major < 3:
        return None
    message_id, payload_bytes = _HEADER.unpack_from(data, 0)
    stop = HEADER_BYTES + payload_bytes
    if message_id != MessageId.NAT_FRAMEOFDATA or len(data) < stop:
        return None  # another message, or truncated (decode_packet's error)
    values = _frame_values(data, HEADER_BYTES, stop, version.has_byte_counts)
    if values is None:
        return None
    frame_number, bodies, stamps = values
    return frame_number, stamps[8], stamps[2], bodies


_ONE_BODY30_SIZE = _ONE_BODY30.size
_ONE_BODY41_SIZE = _ONE_BODY41.size
_FRAMEOFDATA = int(MessageId.NAT_FRAMEOFDATA)


def decode_one_body_frame(data: bytes, v41: bool) -> tuple[int, int, float, RawRigidBody] | None:
    """:func:`decode_rigid_body_frame` of a datagram that is exactly one frame with one rigid body
    and nothing else (the fake Motive's and most one-drone streams' frame), in one unpack:
    ``(frame number, frame params, timestamp s, (id, x, y, z, qx, qy, qz, qw, mean error,
    params))``. ``v41``: the version's :attr:`NatNetVersion.has_byte_counts`. None for any other
    datagram, which :func:`decode_rigid_body_frame` / :func:`decode_packet` then read."""
    n = len(data)
    if v41:
        if n != _ONE_BODY41_SIZE:
            return None
        v = _ONE_BODY41.unpack_from(data, 0)
        # header; frame, (count, bytes) of marker sets, other markers, bodies; body; 5 x (count,
        # bytes) = 0; timecode, sub, timestamp, mid exposure, received, transmit, PTP s, frac; params
        if (
            v[0] != _FRAMEOFDATA
            or v[1] != n - HEADER_BYTES
            or v[3] or v[4] or v[5] or v[6]
            or v[7] != 1
            or v[8] != RIGID_BODY_BYTES
            or any(v[19:29])
        ):  # fmt: skip
            return None
        return v[2], v[37], v[31], v[9:19]
    if n != _ONE_BODY30_SIZE:
        return None
    v = _ONE_BODY30.unpack_from(data, 0)
    # header; frame, marker sets 0, other markers 0, bodies 1; body; skeletons, labeled, force
    # plates, devices 0; timecode, sub, timestamp, mid exposure, received, transmit; params
    if (
        v[0] != _FRAMEOFDATA
        or v[1] != n - HEADER_BYTES
        or v[3]
        or v[4]
        or v[5] != 1
        or v[16]
        or v[17]
        or v[18]
        or v[19]
    ):
        return None
    return v[2], v[26], v[22], v[6:16]


def _decode_frame_fast(payload: bytes, v41: bool) -> FrameOfData | None:
    """:func:`_frame_values` as a :class:`FrameOfData` (the same values as the general decoder)."""
    values = _frame_values(payload, 0, len(payload), v41)
    if values is None:
        return None
    (
        frame_number,
        raw,
        (timecode, timecode_sub, timestamp, mid, received, transmit, ptp_sec, ptp_frac, params),
    ) = values
    bodies = tuple(
        RigidBody(body_id, x, y, z, qx, qy, qz, qw, err, bool(bparams & RIGID_BODY_TRACKING_VALID), bparams)
        for body_id, x, y, z, qx, qy, qz, qw, err, bparams in raw
    )
    return FrameOfData(
        frame_number=frame_number,
        rigid_bodies=bodies,
        timestamp_s=timestamp,
        timecode=timecode,
        timecode_sub=timecode_sub,
        cam_mid_exposure=mid,
        cam_data_received=received,
        transmit=transmit,
        precision_ts_sec=ptp_sec,
        precision_ts_frac=ptp_frac,
        params=params,
    )


def _decode_frame(payload: bytes, version: NatNetVersion) -> FrameOfData:
    _require_v3(version)
    fast = _decode_frame_fast(payload, version.has_byte_counts)
    return fast if fast is not None else _decode_frame_general(payload, version)


def _decode_frame_general(payload: bytes, version: NatNetVersion) -> FrameOfData:
    r = _Reader(payload)
    frame_number = r.i32("frame number")

    n = r.count("marker set", 1 + 4)
    end = r.section_end(version, "marker sets")
    marker_sets = []
    for _ in range(n):
        name = r.cstring("marker set name")
        k = r.count("marker set marker", 12)
        pts = tuple(_vec3(r.unpack(_VEC3, "marker")) for _ in range(k))
        marker_sets.append(MarkerSet(name, pts))
    r.close_section(end, "marker sets")

    n = r.count("other marker", 12)
    end = r.section_end(version, "other markers")
    other = tuple(_vec3(r.unpack(_VEC3, "other marker")) for _ in range(n))
    r.close_section(end, "other markers")

    n = r.count("rigid body", RIGID_BODY_BYTES)
    end = r.section_end(version, "rigid bodies")
    bodies = tuple(_read_rigid_body(r) for _ in range(n))
    r.close_section(end, "rigid bodies")

    n = r.count("skeleton", 8)
    end = r.section_end(version, "skeletons")
    skeletons = []
    for _ in range(n):
        skel_id = r.i32("skeleton id")
        k = r.count("skeleton bone", RIGID_BODY_BYTES)
        skeletons.append(Skeleton(skel_id, tuple(_read_rigid_body(r) for _ in range(k))))
    r.close_section(end, "skeletons")

    assets = 0
    if version.has_byte_counts:
        # Assets (4.1+) are skipped by their byte count; only their number is kept.
        assets = r.count("asset", 0)
        end = r.section_end(version, "assets")
        r.close_section(end, "assets")

    n = r.count("labeled marker", LABELED_MARKER_BYTES)
    end = r.section_end(version, "labeled markers")
    labeled = tuple(_read_labeled_marker(r) for _ in range(n))
    r.close_section(end, "labeled markers")

    counts = []
    for what in ("force plate", "device"):
        n = r.count(what, 8)
        end = r.section_end(version, f"{what}s")
        for _ in range(n):
            _skip_channels(r, what)
        r.close_section(end, f"{what}s")
        counts.append(n)

    timecode = r.u32("timecode")
    timecode_sub = r.u32("timecode sub")
    timestamp = r.f64("timestamp")
    mid_exposure = r.u64("cam mid exposure")
    data_received = r.u64("cam data received")
    transmit = r.u64("transmit timestamp")
    ptp_sec = ptp_frac = 0
    if version.has_byte_counts:
        ptp_sec = r.u32("precision timestamp seconds")
        ptp_frac = r.u32("precision timestamp fraction")
    params = r.i16("frame params")
    return FrameOfData(
        frame_number=frame_number,
        rigid_bodies=bodies,
        timestamp_s=timestamp,
        marker_sets=tuple(marker_sets),
        other_markers=other,
        skeletons=tuple(skeletons),
        labeled_markers=labeled,
        asset_count=assets,
        force_plate_count=counts[0],
        device_count=counts[1],
        timecode=timecode,
        timecode_sub=timecode_sub,
        cam_mid_exposure=mid_exposure,
        cam_data_received=data_received,
        transmit=transmit,
        precision_ts_sec=ptp_sec,
        precision_ts_frac=ptp_frac,
        params=params,
    )


def _vec3(values: tuple[Any, ...]) -> tuple[float, float, float]:
    x, y, z = values
    return (float(x), float(y), float(z))


# --- encoding -----------------------------------------------------------------------------------


def encode_packet(message_id: int, payload: bytes = b"") -> bytes:
    """Header + payload. A payload over 65535 bytes cannot be described and raises NatNetError."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise NatNetError(f"payload of {len(payload)} bytes exceeds the 16-bit size field")
    return _HEADER.pack(message_id, len(payload)) + payload


def _name_field(name: str, what: str) -> bytes:
    raw = name.encode("utf-8")
    if len(raw) >= NAME_BYTES:
        raise NatNetError(f"{what} {name!r} longer than {NAME_BYTES - 1} bytes")
    return raw.ljust(NAME_BYTES, b"\0")


def _cstring(text: str, what: str) -> bytes:
    raw = text.encode("utf-8")
    if b"\0" in raw:
        raise NatNetError(f"{what} {text!r} contains a NUL")
    return raw + b"\0"


def encode_connect(
    name: str = "ardrone-groundstation",
    app_version: NatNetVersion = NatNetVersion(0, 1),
    natnet_version: NatNetVersion = V3_0,
) -> bytes:
    """NAT_CONNECT with the 264-byte sSender payload (what NatNetLib sends)."""
    payload = _name_field(name, "sender name") + app_version.as_bytes() + natnet_version.as_bytes()
    return encode_packet(MessageId.NAT_CONNECT, payload)


def encode_request(message_id: int, command: str | None = None) -> bytes:
    """A client command: NAT_REQUEST with a string, or an empty REQUEST_MODELDEF / KEEPALIVE ..."""
    payload = b"" if command is None else _cstring(command, "command")
    return encode_packet(message_id, payload)


def encode_server_info(info: ServerInfo) -> bytes:
    """NAT_SERVERINFO: 279-byte payload for NatNet >= 3 (264 before)."""
    payload = _name_field(info.app_name, "server name") + info.app_version.as_bytes()
    payload += info.natnet_version.as_bytes()
    if info.natnet_version.major >= 3:
        group = info.multicast_group or DEFAULT_MULTICAST_GROUP
        try:
            octets = bytes(int(p) for p in group.split("."))
        except ValueError:
            raise NatNetError(f"multicast group {group!r} is not a dotted IPv4 address") from None
        if len(octets) != 4:
            raise NatNetError(f"multicast group {group!r} is not a dotted IPv4 address")
        payload += struct.pack(
            "<QH?",
            info.high_res_clock_hz or 0,
            DEFAULT_DATA_PORT if info.data_port is None else info.data_port,
            bool(info.is_multicast),
        )
        payload += octets
    return encode_packet(MessageId.NAT_SERVERINFO, payload)


def encode_response(code: int | None = 0, text: str | None = None) -> bytes:
    """NAT_RESPONSE with an int32 code (default 0, success) or, when ``text`` is given, a string."""
    if text is not None:
        return encode_packet(MessageId.NAT_RESPONSE, _cstring(text, "response"))
    return encode_packet(MessageId.NAT_RESPONSE, struct.pack("<i", 0 if code is None else code))


def encode_message_string(text: str) -> bytes:
    return encode_packet(MessageId.NAT_MESSAGESTRING, _cstring(text, "message"))


def _encode_rigid_body_description(body: RigidBodyDescription, version: NatNetVersion) -> bytes:
    out = _cstring(body.name, "rigid body name")
    out += struct.pack("<ii3f", body.id, body.parent_id, body.offset_x, body.offset_y, body.offset_z)
    out += struct.pack("<i", len(body.marker_offsets))
    out += b"".join(_VEC3.pack(*o) for o in body.marker_offsets)
    out += b"".join(struct.pack("<i", label) for label in body.marker_labels)
    if version.major >= 4:
        names = body.marker_names or tuple(f"Marker{i + 1}" for i in range(len(body.marker_offsets)))
        out += b"".join(_cstring(n, "marker name") for n in names)
    return out


def encode_modeldef(bodies: Sequence[RigidBodyDescription], version: NatNetVersion = V3_0) -> bytes:
    """NAT_MODELDEF with one rigid-body dataset per body (40 B payload for one body with no markers
    and a 7-character name in 3.x/4.0, 44 B in 4.1)."""
    _require_v3(version)
    payload = struct.pack("<i", len(bodies))
    for body in bodies:
        desc = _encode_rigid_body_description(body, version)
        payload += struct.pack("<i", DatasetType.RIGID_BODY)
        if version.has_byte_counts:
            payload += struct.pack("<i", len(desc))
        payload += desc
    return encode_packet(MessageId.NAT_MODELDEF, payload)


def _encode_rigid_body(b: RigidBody) -> bytes:
    # tracking_valid wins over the raw params bit, so a value built by hand cannot contradict itself.
    params = (b.params or 0) & ~RIGID_BODY_TRACKING_VALID
    if b.tracking_valid:
        params |= RIGID_BODY_TRACKING_VALID
    return _RIGID_BODY.pack(b.id, b.x, b.y, b.z, b.qx, b.qy, b.qz, b.qw, b.mean_error, params)


def _section(count: int, body: bytes, version: NatNetVersion) -> bytes:
    # The 4.1 byte count is written even for an empty list: every client checked expects it.
    head = struct.pack("<i", count)
    if version.has_byte_counts:
        head += struct.pack("<i", len(body))
    return head + body


def encode_frame(frame: FrameOfData, version: NatNetVersion = V3_0) -> bytes:
    """NAT_FRAMEOFDATA in the 3.x/4.0 or 4.1 layout (112 / 156 B payload for one rigid body and
    every other list empty). Force plates, devices and assets are always written empty; NaN
    positions are allowed (Motive-like "lost" bodies). Out-of-range integers raise NatNetError."""
    _require_v3(version)
    try:
        return encode_packet(MessageId.NAT_FRAMEOFDATA, _frame_payload(frame, version))
    except struct.error as exc:
        raise NatNetError(f"frame field out of range: {exc}") from None


def _rigid_frame_payload(
    v41: bool,
    frame_number: int,
    body_bytes: bytes,
    n_bodies: int,
    stamps: tuple[int, int, float, int, int, int],
    ptp_sec: int,
    ptp_frac: int,
    params: int,
) -> bytes:
    """The payload of a frame with only rigid bodies (``body_bytes``: ``n_bodies`` packed)."""
    if v41:
        head = _HEAD41.pack(frame_number, 0, 0, 0, 0, n_bodies, len(body_bytes))
        tail = _TAIL41.pack(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, *stamps, ptp_sec, ptp_frac, params)
    else:
        head = _HEAD30.pack(frame_number, 0, 0, n_bodies)
        tail = _TAIL30.pack(0, 0, 0, 0, *stamps, params)
    return head + body_bytes + tail


def encode_one_body_frame(
    v41: bool,
    frame_number: int,
    body: tuple[int, float, float, float, float, float, float, float, float, int],
    timestamp_s: float,
    cam_mid_exposure: int,
    cam_data_received: int,
    transmit: int,
) -> bytes:
    """:func:`encode_rigid_body_frame` of one body, the version given by its
    :attr:`NatNetVersion.has_byte_counts` (``v41``; the caller checked it is 3.0 or later): the
    fake Motive's per-frame call, one pack. Same bytes."""
    try:
        if v41:
            return _ONE_BODY41.pack(
                _FRAMEOFDATA, _ONE_BODY41_SIZE - HEADER_BYTES,
                frame_number, 0, 0, 0, 0, 1, RIGID_BODY_BYTES, *body,
                0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                0, 0, timestamp_s, cam_mid_exposure, cam_data_received, transmit, 0, 0, 0,
            )  # fmt: skip
        return _ONE_BODY30.pack(
            _FRAMEOFDATA, _ONE_BODY30_SIZE - HEADER_BYTES,
            frame_number, 0, 0, 1, *body,
            0, 0, 0, 0, 0, 0, timestamp_s, cam_mid_exposure, cam_data_received, transmit, 0,
        )  # fmt: skip
    except struct.error as exc:
        raise NatNetError(f"frame field out of range: {exc}") from None


def encode_rigid_body_frame(
    version: NatNetVersion,
    frame_number: int,
    bodies: Sequence[tuple[int, float, float, float, float, float, float, float, float, int]],
    timestamp_s: float,
    cam_mid_exposure: int = 0,
    cam_data_received: int = 0,
    transmit: int = 0,
) -> bytes:
    """:func:`encode_frame` of a frame with only rigid bodies, from plain values (the fake Motive's
    per-frame path: no dataclasses built). ``bodies``: ``(id, x, y, z, qx, qy, qz, qw, mean_error,
    params)`` with the raw int16 params (bit 0 = tracking valid). Same bytes as ``encode_frame``
    of the equivalent :class:`FrameOfData` (timecodes, PTP stamps and frame params 0)."""
    _require_v3(version)
    if len(bodies) == 1:
        # One body (the fake Motive's frame): the whole datagram in one pack.
        try:
            if version.has_byte_counts:
                return _ONE_BODY41.pack(
                    MessageId.NAT_FRAMEOFDATA, _ONE_BODY41.size - HEADER_BYTES,
                    frame_number, 0, 0, 0, 0, 1, RIGID_BODY_BYTES, *bodies[0],
                    0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                    0, 0, timestamp_s, cam_mid_exposure, cam_data_received, transmit, 0, 0, 0,
                )  # fmt: skip
            return _ONE_BODY30.pack(
                MessageId.NAT_FRAMEOFDATA, _ONE_BODY30.size - HEADER_BYTES,
                frame_number, 0, 0, 1, *bodies[0],
                0, 0, 0, 0, 0, 0, timestamp_s, cam_mid_exposure, cam_data_received, transmit, 0,
            )  # fmt: skip
        except struct.error as exc:
            raise NatNetError(f"frame field out of range: {exc}") from None
    try:
        body_bytes = b"".join([_RIGID_BODY.pack(*b) for b in bodies])
        payload = _rigid_frame_payload(
            version.has_byte_counts,
            frame_number,
            body_bytes,
            len(bodies),
            (0, 0, timestamp_s, cam_mid_exposure, cam_data_received, transmit),
            0,
            0,
            0,
        )
    except struct.error as exc:
        raise NatNetError(f"frame field out of range: {exc}") from None
    return encode_packet(MessageId.NAT_FRAMEOFDATA, payload)


def _frame_payload(frame: FrameOfData, version: NatNetVersion) -> bytes:
    if frame.asset_count or frame.force_plate_count or frame.device_count:
        raise NatNetError("encode_frame writes assets, force plates and devices as empty lists")
    if not (frame.marker_sets or frame.other_markers or frame.skeletons or frame.labeled_markers):
        # The common frame (rigid bodies only): fixed layouts, the same bytes as the general code.
        return _rigid_frame_payload(
            version.has_byte_counts,
            frame.frame_number,
            b"".join([_encode_rigid_body(b) for b in frame.rigid_bodies]),
            len(frame.rigid_bodies),
            (
                frame.timecode, frame.timecode_sub, frame.timestamp_s,
                frame.cam_mid_exposure, frame.cam_data_received, frame.transmit,
            ),
            frame.precision_ts_sec,
            frame.precision_ts_frac,
            frame.params,
        )  # fmt: skip
    return _frame_payload_general(frame, version)


def _frame_payload_general(frame: FrameOfData, version: NatNetVersion) -> bytes:
    out = struct.pack("<i", frame.frame_number)
    sets = b"".join(
        _cstring(ms.name, "marker set name")
        + struct.pack("<i", len(ms.markers))
        + b"".join(_VEC3.pack(*m) for m in ms.markers)
        for ms in frame.marker_sets
    )
    out += _section(len(frame.marker_sets), sets, version)
    out += _section(len(frame.other_markers), b"".join(_VEC3.pack(*m) for m in frame.other_markers), version)
    out += _section(
        len(frame.rigid_bodies), b"".join(_encode_rigid_body(b) for b in frame.rigid_bodies), version
    )
    skels = b"".join(
        struct.pack("<ii", s.id, len(s.bones)) + b"".join(_encode_rigid_body(b) for b in s.bones)
        for s in frame.skeletons
    )
    out += _section(len(frame.skeletons), skels, version)
    if version.has_byte_counts:
        out += _section(0, b"", version)  # assets
    markers = b"".join(
        _LABELED_MARKER.pack(m.id, m.x, m.y, m.z, m.size, m.params, m.residual) for m in frame.labeled_markers
    )
    out += _section(len(frame.labeled_markers), markers, version)
    out += _section(0, b"", version)  # force plates
    out += _section(0, b"", version)  # devices
    out += struct.pack(
        "<IIdQQQ",
        frame.timecode,
        frame.timecode_sub,
        frame.timestamp_s,
        frame.cam_mid_exposure,
        frame.cam_data_received,
        frame.transmit,
    )
    if version.has_byte_counts:
        out += struct.pack("<II", frame.precision_ts_sec, frame.precision_ts_frac)
    out += struct.pack("<h", frame.params)
    return out
