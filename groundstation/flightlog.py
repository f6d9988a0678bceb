"""Flight log: one MCAP file per flight (foxglove-sdk's native writer); Foxglove opens it as is.

Two kinds of channels (``docs/flightlog.md``):

- The project's own JSON channels (``CHANNEL_SCHEMAS``): ``/navdata`` (with the raw datagram),
  ``/mocap`` (and ``/mocap/<body>``), ``/estimate`` (state, compact covariance, innovations),
  ``/references``, ``/commands`` (PCMD set-points and the raw AT datagrams), ``/fsm``, ``/events``,
  ``/link``, ``/tick`` (every control tick's time and phase), ``/truth`` (the emulated drone's
  true state) and ``/operator`` (the console's operator state, 25 Hz while a console is
  attached). Each declares a JSON schema that describes its payloads exactly (``required``,
  ``additionalProperties: false``).
- Beside them, Foxglove's well-known protobuf schemas derived from the same records
  (:class:`FoxgloveMapper`): ``/tf`` (``foxglove.FrameTransforms`` world -> drone_truth,
  drone_mocap, drone_estimate), ``/pose/{truth,mocap,estimate}`` (``foxglove.PoseInFrame``),
  ``/scene/mission`` and ``/scene/reference`` (``foxglove.SceneUpdate``: route, checkpoints,
  geofence, current reference), ``/log`` (``foxglove.Log`` from events and FSM transitions) and
  ``/video`` (``foxglove.CompressedVideo`` from the video recorder's ``/video`` records).

Times: ``log_time`` is Unix nanoseconds, the wall clock read once when the log is opened plus the
runner's monotonic ``now`` (so it never jumps with NTP), kept monotonic (an older ``now`` is logged at
the previous time). The metadata record ``groundstation`` holds the UTC start and the project's
version (plus what the caller adds: mission, profile, models, seed, backend); the mission YAML is the
attachment ``mission.yaml``. :func:`read_flight_log` gives times back in seconds since the start.

A log stays readable whatever ends the flight: the writer is a context manager that records an
exception as an ``/events`` message and finishes the file, and it flushes a complete chunk at least
every ``flush_interval_s`` of log time, so even a killed process leaves every flushed message
readable (the reader stops cleanly at a truncated tail).

Speed (issue 17, ``docs/flightlog.md``): payloads arrive as plain dicts built directly by the
runner; the log batches them (a flush's worth in lockstep, 64 from a writer thread) and encodes a
batch in one pass: one ``orjson.dumps`` per record (the generic :func:`to_json_value` walk only when
that fails: NaN, bytes, dataclasses) and one call of the SDK's native channel per message;
chunks uncompressed by default (``DEFAULT_COMPRESSION``).
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
import enum
import json
import logging
import math
import struct
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any

import orjson
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from groundstation import __version__
from groundstation.errors import UserError
from groundstation.flightlog_cdr import KINDS as CDR_KINDS
from groundstation.flightlog_cdr import MESSAGE_ENCODING as CDR_ENCODING
from groundstation.flightlog_cdr import SCHEMA_ENCODING as CDR_SCHEMA_ENCODING
from groundstation.flightlog_cdr import CdrKind, CdrRecord
from groundstation.flightlog_cdr import decode as decode_cdr

# The runner's record builders (re-exported: the runner and the tests import them from here).
from groundstation.flightlog_cdr import estimate_record as estimate_record
from groundstation.flightlog_cdr import navdata_record as navdata_record
from groundstation.flightlog_cdr import pose_record as pose_record
from groundstation.flightlog_cdr import references_record as references_record
from groundstation.flightlog_cdr import tick_record as tick_record
from groundstation.flightlog_cdr import truth_record as truth_record
from groundstation.flightlog_proto import (
    PoseEncoder,
    StampEncoder,
    field,
    rpy_quaternion,
    yaw_quaternion,
)

if TYPE_CHECKING:
    from groundstation.mission import Mission

logger = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
MISSION_ATTACHMENT = "mission.yaml"
METADATA_NAME = "groundstation"
FORMAT_VERSION = "3"  # 3: the high-rate channels as CDR (ros2msg schemas); 2: all JSON
PROFILE = ""  # no ROS profile: JSON and protobuf messages
_NS_PER_S = 1_000_000_000

# --- the project's channels and their exact schemas -----------------------------------------------

_NUM: dict[str, Any] = {"type": "number"}
_NUM_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}
_INT: dict[str, Any] = {"type": "integer"}
_INT_OR_NULL: dict[str, Any] = {"type": ["integer", "null"]}
_STR: dict[str, Any] = {"type": "string"}
_STR_OR_NULL: dict[str, Any] = {"type": ["string", "null"]}
_BOOL: dict[str, Any] = {"type": "boolean"}


def _array(item: Mapping[str, Any], n: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": dict(item)}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    return out


def _pair_or_null() -> dict[str, Any]:
    return {"type": ["array", "null"], "items": _NUM_OR_NULL, "minItems": 2, "maxItems": 2}


def _object(title: str | None, properties: Mapping[str, Mapping[str, Any]], **extra: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object"}
    if title is not None:
        out["title"] = title
    out["properties"] = {k: dict(v) for k, v in properties.items()}
    out["required"] = list(properties)
    out["additionalProperties"] = False
    out.update(extra)
    return out


_NAVDATA_DEMO = ("theta_rad", "phi_rad", "psi_rad", "altitude_m", "vx_mps", "vy_mps", "vz_mps")
_POSE_FIELDS = ("t_rx", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
_ESTIMATE_FIELDS = (
    "t", "x_m", "y_m", "vx_mps", "vy_mps", "wind_x", "wind_y", "vx_body_mps", "vy_body_mps", "std_x_m",
    "std_y_m",
)  # fmt: skip
_LINK_COUNTERS = (
    "navdata_received", "navdata_dropped_out_of_order", "navdata_dropped_foreign", "navdata_bad",
    "navdata_triggers_sent", "at_datagrams_sent", "at_commands_sent", "config_retries", "configs_acked",
    "configs_failed",
)  # fmt: skip
_TRUTH_FIELDS = (
    "t", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad", "pitch_rad", "yaw_rad", "p", "q", "r",
)  # fmt: skip

PCMD_SCHEMA = _object(
    "groundstation.Pcmd", {"flag": _INT, "pitch": _NUM, "roll": _NUM, "gaz": _NUM, "yaw": _NUM}
)
AT_SCHEMA = _object("groundstation.AtDatagram", {"raw": _STR})

CHANNEL_SCHEMAS: Mapping[str, dict[str, Any]] = {
    "/navdata": _object(
        "groundstation.Navdata",
        {
            "t_s": _NUM,
            "sequence": _INT,
            "state": _INT,
            "flight_state": _INT_OR_NULL,
            "battery_percent": _NUM_OR_NULL,
            **{name: _NUM_OR_NULL for name in _NAVDATA_DEMO},
            "raw_b64": _STR,
        },
    ),
    "/mocap": _object(
        "groundstation.Pose",
        {
            "t_s": _NUM,
            **{name: _NUM_OR_NULL for name in _POSE_FIELDS},
            "valid": _BOOL,
            "source_time_s": _NUM_OR_NULL,
        },
    ),
    "/estimate": _object(
        "groundstation.Estimate",
        {
            **{name: _NUM for name in _ESTIMATE_FIELDS},
            "mocap_used": _BOOL,
            "filter": _object(
                None,
                {
                    "t": _NUM,
                    "x": _array(_NUM),
                    "P_upper": _array(_NUM),
                    "innovation_pos": _pair_or_null(),
                    "nis_pos": _NUM_OR_NULL,
                    "innovation_vel": _pair_or_null(),
                    "nis_vel": _NUM_OR_NULL,
                    "rejected_pos": _INT,
                    "rejected_vel": _INT,
                    "mocap_dropouts": _INT,
                    "reacquisitions": _INT,
                },
                description="P_upper: the covariance's upper triangle, row by row (n(n+1)/2 values)",
            ),
        },
    ),
    "/references": _object(
        "groundstation.References",
        {
            "pitch": _NUM,
            "roll": _NUM,
            "fsm_state": _STR,
            "dx_ref": _NUM,
            "dy_ref": _NUM,
            "vx_ref": _NUM,
            "vy_ref": _NUM,
            "target_index": _INT,
            "done": _BOOL,
            "vx_plan": _NUM,
            "vy_plan": _NUM,
            "segment_index": _INT,
            "hover": _BOOL,
        },
    ),
    # Two message kinds: the PCMD set-point when it changes (world senses), every AT datagram sent.
    "/commands": {"title": "groundstation.Commands", "oneOf": [PCMD_SCHEMA, AT_SCHEMA]},
    "/fsm": _object("groundstation.FsmTransition", {"from": _STR_OR_NULL, "to": _STR}),
    "/events": _object("groundstation.Event", {"time_s": _NUM, "source": _STR, "kind": _STR, "detail": _STR}),
    "/link": _object("groundstation.LinkCounters", {name: _INT for name in _LINK_COUNTERS}),
    "/tick": _object("groundstation.Tick", {"t_s": _NUM, "phase": _STR}),
    "/truth": _object("groundstation.Truth", {name: _NUM for name in _TRUTH_FIELDS}),
    # The operator console's view of the tick (mode, sticks, dead-man, truth), 25 Hz with a console.
    "/operator": _object(
        "groundstation.Operator",
        {
            "mode": {"enum": ["mission", "paused", "manual"]},
            "holder": _STR_OR_NULL,
            "sticks": {"type": "array", "items": _NUM, "minItems": 4, "maxItems": 4},
            "deadman": _BOOL,
            "waiting_for_takeoff": _BOOL,
            "land_requested": _BOOL,
            "cut_requested": _BOOL,
            "dropped": _INT,
            "phase": _STR,
            "fsm_state": _STR_OR_NULL,
            "target_index": _INT,
            "truth": {"type": ["array", "null"], "items": _NUM, "minItems": 3, "maxItems": 3},
        },
    ),
}
CHANNELS: tuple[str, ...] = tuple(CHANNEL_SCHEMAS)
VIDEO_CHANNEL = "/video"
"""The video recorder's records ``{timestamp_ns, frame_id, format, data_b64, keyframe}``: logged as
``foxglove.CompressedVideo`` only (the frames are not duplicated as JSON)."""


class FlightLogError(UserError):
    """A file that is not a readable MCAP flight log (exit code 2 in the CLI)."""


def _base_channel(channel: str) -> str:
    """The documented channel a topic belongs to (``/mocap/drone1`` -> ``/mocap``)."""
    for name in (*CHANNELS, VIDEO_CHANNEL):
        if channel == name or channel.startswith(name + "/"):
            return name
    raise ValueError(f"channel: {channel!r} is not one of {', '.join(CHANNELS)} (or a sub-channel)")


def to_json_value(value: Any) -> Any:
    """Plain JSON of a payload value: NaN/Inf become null (JSON has none), enums their name,
    dataclasses dicts, bytes (raw AT commands) latin-1 text."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, enum.Enum):
        return value.name if value.name is not None else int(value.value)
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes | bytearray):
        return bytes(value).decode("latin-1")
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json_value(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return to_json_value(value.item())
    if hasattr(value, "tolist"):  # numpy arrays
        return to_json_value(value.tolist())
    raise TypeError(f"payload: cannot log a {type(value).__name__} as JSON")


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON bytes of a payload: one native ``orjson`` call (NaN/Inf -> null, dataclasses,
    enums by value); the generic :func:`to_json_value` walk only for what it refuses (bytes, ...).
    A CDR record is its JSON channel's dict (what a reader of the log gets)."""
    if type(payload) is CdrRecord:
        payload = payload.as_dict()
    try:
        return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:
        return orjson.dumps(to_json_value(payload))


_dumps = orjson.dumps
_OPT_NUMPY = orjson.OPT_SERIALIZE_NUMPY


def upper_triangle(matrix: Sequence[Sequence[float]]) -> list[float]:
    """A symmetric matrix's upper triangle row by row (the log's compact covariance)."""
    return [v for i, row in enumerate(matrix) for v in row[i:]]


def from_upper_triangle(values: Sequence[float]) -> list[list[float]]:
    """The full symmetric matrix back from :func:`upper_triangle`."""
    n = int((math.isqrt(8 * len(values) + 1) - 1) // 2)
    if n * (n + 1) // 2 != len(values):
        raise ValueError(f"P_upper: {len(values)} values is not a triangle")
    out = [[0.0] * n for _ in range(n)]
    k = 0
    for i in range(n):
        for j in range(i, n):
            out[i][j] = out[j][i] = float(values[k])
            k += 1
    return out


# --- Foxglove well-known schemas ------------------------------------------------------------------


def _quat(fm: Any, q: tuple[float, float, float, float]) -> Any:
    return fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


WORLD_FRAME = "world"
POSE_PERIOD_NS = 30_000_000
"""The 3D views' pose period per stream (truth, estimate, mocap): the control tick's."""
_POSE_SLACK_NS = 2_000_000  # a tick a little early (float times) still counts as the next one
_TF_KEYS = [bytes((0x0A, n)) for n in range(128)]
"""``FrameTransforms.transforms`` field key and one-byte length, per length below 128."""
WELL_KNOWN_TOPICS: Mapping[str, str] = {
    "/tf": "foxglove.FrameTransforms",
    "/pose/truth": "foxglove.PoseInFrame",
    "/pose/mocap": "foxglove.PoseInFrame",
    "/pose/estimate": "foxglove.PoseInFrame",
    "/scene/mission": "foxglove.SceneUpdate",
    "/scene/reference": "foxglove.SceneUpdate",
    "/log": "foxglove.Log",
    "/video": "foxglove.CompressedVideo",
}
_SDK_SCHEMAS: dict[str, tuple[str, str, bytes]] = {}


def sdk_schema(kind: str) -> tuple[str, str, bytes]:
    """``(name, encoding, data)`` of a Foxglove well-known schema (``kind``: ``"PoseInFrame"``), as
    the SDK declares it."""
    schema = _SDK_SCHEMAS.get(kind)
    if schema is None:
        import foxglove.messages as fm

        sdk = getattr(fm, kind).get_schema()
        schema = _SDK_SCHEMAS[kind] = (str(sdk.name), str(sdk.encoding), bytes(sdk.data))
    return schema


ChannelOpener = Callable[[str, str, str, bytes, str], Callable[[bytes, int], None]]
"""``open(topic, schema name, schema encoding, schema data, message encoding)``: the channel's
``log(data, log_time_ns)``: :func:`sdk_channel_opener` gives one for a ``foxglove.Context`` (the
flight log's file and the live WebSocket server each have theirs)."""


def sdk_channel_opener(context: Any) -> ChannelOpener:
    """Channels of a ``foxglove.Context`` (the SDK's native channel: its Python wrapper's per-call
    checks cost more than the write)."""
    import foxglove as fg

    def opener(topic: str, name: str, encoding: str, data: bytes, message_encoding: str) -> Any:
        schema = fg.Schema(name=name, encoding=encoding, data=data)
        return fg.Channel(topic, schema=schema, message_encoding=message_encoding, context=context).base.log

    return opener


class FoxgloveMapper:
    """Turns the runner's records into Foxglove's well-known messages (protobuf bytes) on channels
    opened by ``opener`` (the flight log's file, or the live WebSocket server's context). Channels are
    created on first use.

    The estimate has no altitude or heading of its own: its transform takes z from the last mocap
    pose (else navdata's altitude) and yaw from navdata's heading, as the runner's control does.
    """

    def __init__(self, opener: ChannelOpener, mission: Mission | None = None) -> None:
        import foxglove.messages as fm

        self._fm = fm
        self._opener = opener
        self._channels: dict[str, Callable[[bytes, int], None]] = {}
        self.mission = mission
        self._z = 0.0
        self._yaw = 0.0
        self._est_xy: tuple[float, float] | None = None
        self.pose_period_ns = POSE_PERIOD_NS
        """The 3D views' poses (``/pose/*``, ``/tf``) at most this often per stream (the JSON and CDR
        channels keep every record)."""
        self._next_mocap_ns = self._next_truth_ns = self._next_estimate_ns = 0
        self._next_reference_ns = 0
        self._encoders: dict[str, tuple[PoseEncoder, Any]] = {}
        self._stamps = StampEncoder()
        self._pending_tf: dict[str, bytes] = {}
        self._pending_ns = 0
        self.handlers: Mapping[str, Any] = {
            "/mocap": self._map_mocap,
            "/estimate": self._map_estimate,
            "/navdata": self._map_navdata,
            "/truth": self._map_truth,
            "/references": self._map_references,
            "/events": self._map_event,
            "/fsm": self._map_fsm,
            VIDEO_CHANNEL: self._map_video,
        }
        """Per documented channel, what turns its record into well-known messages (``(ns, payload)``)."""

    def _channel(self, topic: str) -> Callable[[bytes, int], None]:
        """The ``log(data, ns)`` of a well-known topic's channel (opened on first use)."""
        log = self._channels.get(topic)
        if log is None:
            name, encoding, data = sdk_schema(WELL_KNOWN_TOPICS[topic].split(".", 1)[1])
            log = self._channels[topic] = self._opener(topic, name, encoding, data, encoding)
        return log

    def _stamp(self, ns: int) -> Any:
        return self._fm.Timestamp(ns // _NS_PER_S, ns % _NS_PER_S)

    def _pose(
        self, topic: str, child: str, ns: int, x: float, y: float, z: float, q: tuple[float, ...]
    ) -> None:
        entry = self._encoders.get(child)
        if entry is None:
            entry = self._encoders[child] = (PoseEncoder(WORLD_FRAME, child), self._channel(topic))
        encoder, log_pose = entry
        transform, pose = encoder.encode(self._stamps(ns), x, y, z, q[0], q[1], q[2], q[3])
        log_pose(pose, ns)
        # One /tf message per frame of poses (a control tick's truth, estimate and mocap), not one
        # per pose: the batch goes out when a child comes round again, or on flush.
        pending = self._pending_tf
        if child in pending:
            self.flush_transforms(ns)
        pending[child] = transform
        self._pending_ns = ns

    def flush_transforms(self, ns: int | None = None) -> None:
        """Log the transforms not yet logged as one ``/tf`` message (at ``ns``, else the latest's time)."""
        pending = self._pending_tf
        if pending:
            data = b"".join(
                [_TF_KEYS[len(t)] + t if len(t) < 128 else field(b"\x0a", t) for t in pending.values()]
            )
            pending.clear()
            self._channel("/tf")(data, self._pending_ns if ns is None else ns)

    def write_mission_scene(self, ns: int) -> None:
        """Route, checkpoint circles and geofence as one ``/scene/mission`` update."""
        mission = self.mission
        if mission is None:
            return
        fm = self._fm
        z = mission.altitude_m
        route = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip,
            thickness=0.02,
            points=[fm.Point3(x=x, y=y, z=z) for x, y in mission.checkpoints],
            color=fm.Color(r=0.2, g=0.6, b=1.0, a=1.0),
        )
        r = mission.checkpoint_radius_m
        circles = [
            fm.CylinderPrimitive(
                pose=fm.Pose(
                    position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(x=0, y=0, z=0, w=1)
                ),
                size=fm.Vector3(x=2 * r, y=2 * r, z=0.01),
                bottom_scale=1.0,
                top_scale=1.0,
                color=fm.Color(r=0.1, g=0.8, b=0.3, a=0.5),
            )
            for x, y in mission.checkpoints[1:]
        ]
        g = mission.geofence
        corners = [
            (x, y, zz)
            for zz in (g.z_min_m, g.z_max_m)
            for x, y in (
                (g.x_min_m, g.y_min_m),
                (g.x_max_m, g.y_min_m),
                (g.x_max_m, g.y_max_m),
                (g.x_min_m, g.y_max_m),
            )
        ]
        edges = [
            (0, 1),
            (1, 2),
            (2, 3),
            (3, 0),
            (4, 5),
            (5, 6),
            (6, 7),
            (7, 4),
            (0, 4),
            (1, 5),
            (2, 6),
            (3, 7),
        ]
        fence = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList,
            thickness=0.02,
            points=[
                fm.Point3(x=c[0], y=c[1], z=c[2])
                for edge in edges
                for c in (corners[edge[0]], corners[edge[1]])
            ],
            color=fm.Color(r=1.0, g=0.3, b=0.2, a=0.8),
        )
        stamp = self._stamp(ns)
        update = fm.SceneUpdate(
            entities=[
                fm.SceneEntity(
                    timestamp=stamp, frame_id=WORLD_FRAME, id="route", lines=[route], cylinders=circles
                ),
                fm.SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="geofence", lines=[fence]),
            ]
        )
        self._channel("/scene/mission")(update.encode(), ns)

    def map(self, base: str, ns: int, payload: Mapping[str, Any]) -> None:
        """The well-known messages of one record (``base``: its documented channel)."""
        handler = self.handlers.get(base)
        if handler is not None:
            handler(ns, payload)

    # Each handler reads a CDR record's ``head`` (``flightlog_cdr``: the values in order) directly,
    # a mapping (a record another sink made) by name.
    def _map_mocap(self, ns: int, payload: Mapping[str, Any]) -> None:
        # Decimated: a 3D view needs no 100 Hz, the /mocap channel keeps every pose.
        if ns < self._next_mocap_ns:
            return
        if type(payload) is CdrRecord:
            v = payload.head  # (t_s, t_rx, x, y, z, qx, qy, qz, qw, source_time_s, valid)
            if not v[10]:
                return
            x, y, z, q = v[2], v[3], v[4], v[5:9]
        else:
            if not payload.get("valid"):
                return
            x, y, z = payload["x_m"], payload["y_m"], float(payload["z_m"])
            q = (payload["qx"], payload["qy"], payload["qz"], payload["qw"])
        self._next_mocap_ns = ns + self.pose_period_ns - _POSE_SLACK_NS
        self._z = z
        self._pose("/pose/mocap", "drone_mocap", ns, x, y, z, q)

    def _map_estimate(self, ns: int, payload: Mapping[str, Any]) -> None:
        if type(payload) is CdrRecord:
            x, y = payload.head  # (x_m, y_m)
        else:
            x, y = payload["x_m"], payload["y_m"]
        self._est_xy = (x, y)
        if ns < self._next_estimate_ns:
            return
        self._next_estimate_ns = ns + self.pose_period_ns - _POSE_SLACK_NS
        self._pose("/pose/estimate", "drone_estimate", ns, x, y, self._z, yaw_quaternion(self._yaw))

    def _map_navdata(self, ns: int, payload: Mapping[str, Any]) -> None:
        if type(payload) is CdrRecord:
            v = payload.head  # (t_s, theta, phi, psi, altitude, ..., demo at 12, ...)
            psi, altitude = (v[3], v[4]) if v[12] else (None, None)
        else:
            psi, altitude = payload.get("psi_rad"), payload.get("altitude_m")
        if psi is not None and psi - psi == 0.0:
            self._yaw = -psi  # SDK heading is clockwise; the world's yaw counter-clockwise
        if self._z == 0.0 and altitude is not None and altitude - altitude == 0.0:
            self._z = altitude

    def _map_truth(self, ns: int, payload: Mapping[str, Any]) -> None:
        if ns < self._next_truth_ns:
            return
        self._next_truth_ns = ns + self.pose_period_ns - _POSE_SLACK_NS
        if type(payload) is CdrRecord:
            v = payload.head  # the 13 fields: t, x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r
            x, y, z, roll, pitch, yaw = v[1], v[2], v[3], v[7], v[8], v[9]
        else:
            x, y, z = payload["x_m"], payload["y_m"], payload["z_m"]
            roll, pitch, yaw = payload["roll_rad"], payload["pitch_rad"], payload["yaw_rad"]
        self._pose("/pose/truth", "drone_truth", ns, x, y, z, rpy_quaternion(roll, pitch, yaw))

    def _map_references(self, ns: int, payload: Mapping[str, Any]) -> None:
        if ns >= self._next_reference_ns:  # 10 Hz is plenty for an arrow and a sphere
            self._next_reference_ns = ns + 100_000_000
            if type(payload) is CdrRecord:
                v = payload.head  # (pitch, roll, dx, dy, vx_ref, vy_ref, vx_plan, vy_plan, target_index, ...)
                self._reference(ns, v[4], v[5], v[8])
            else:
                self._reference(ns, payload["vx_ref"], payload["vy_ref"], payload["target_index"])

    def _map_event(self, ns: int, payload: Mapping[str, Any]) -> None:
        message = f"{payload['kind']} - {payload['detail']}"
        self._log(ns, _event_level(payload), message, str(payload["source"]))

    def _map_fsm(self, ns: int, payload: Mapping[str, Any]) -> None:
        self._log(ns, "info", f"{payload.get('from')} -> {payload.get('to')}", "fsm")

    def _map_video(self, ns: int, payload: Mapping[str, Any]) -> None:
        fm = self._fm
        stamp_ns = int(payload.get("timestamp_ns", ns))
        frame = fm.CompressedVideo(
            timestamp=self._stamp(stamp_ns),
            frame_id=str(payload.get("frame_id", "camera")),
            data=base64.b64decode(payload["data_b64"]),
            format=str(payload.get("format", "h264")),
        )
        self._channel(VIDEO_CHANNEL)(frame.encode(), ns)

    def _reference(self, ns: int, vx: float, vy: float, index: int) -> None:
        fm = self._fm
        entity: dict[str, Any] = {"timestamp": self._stamp(ns), "frame_id": WORLD_FRAME, "id": "reference"}
        mission = self.mission
        z = mission.altitude_m if mission is not None else self._z
        if self._est_xy is not None:
            speed = math.hypot(vx, vy)
            if speed > 1e-6:
                origin = fm.Vector3(x=self._est_xy[0], y=self._est_xy[1], z=z)
                entity["arrows"] = [
                    fm.ArrowPrimitive(
                        pose=fm.Pose(
                            position=origin, orientation=_quat(fm, yaw_quaternion(math.atan2(vy, vx)))
                        ),
                        shaft_length=speed,
                        shaft_diameter=0.02,
                        head_length=0.08,
                        head_diameter=0.06,
                        color=fm.Color(r=1.0, g=0.8, b=0.0, a=1.0),
                    )
                ]
        if mission is not None and 0 <= index < len(mission.checkpoints):
            x, y = mission.checkpoints[index]
            entity["spheres"] = [
                fm.SpherePrimitive(
                    pose=fm.Pose(
                        position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(x=0, y=0, z=0, w=1)
                    ),
                    size=fm.Vector3(x=0.12, y=0.12, z=0.12),
                    color=fm.Color(r=1.0, g=0.8, b=0.0, a=1.0),
                )
            ]
        self._channel("/scene/reference")(fm.SceneUpdate(entities=[fm.SceneEntity(**entity)]).encode(), ns)

    def _log(self, ns: int, level: str, message: str, name: str) -> None:
        fm = self._fm
        levels = {"info": fm.LogLevel.Info, "warning": fm.LogLevel.Warning, "error": fm.LogLevel.Error}
        record = fm.Log(timestamp=self._stamp(ns), level=levels[level], message=message, name=name)
        self._channel("/log")(record.encode(), ns)


def _event_level(payload: Mapping[str, Any]) -> str:
    kind = str(payload.get("kind", ""))
    source = str(payload.get("source", ""))
    if kind in ("abort", "EMERGENCY_STOP") or source == "flightlog":
        return "error"
    if (source == "safety" and kind != "CONTINUE") or kind == "timeout" or source == "link":
        return "warning"
    return "info"


def flight_metadata(**fields: Any) -> dict[str, str]:
    """The metadata record's caller fields as strings (None -> ""); lists and dicts as JSON."""
    out: dict[str, str] = {}
    for key, value in fields.items():
        if value is None:
            out[key] = ""
        elif isinstance(value, str):
            out[key] = value
        elif isinstance(value, Mapping | list | tuple):
            out[key] = json.dumps(to_json_value(value), sort_keys=True)
        else:
            out[key] = str(value)
    return out


_Entry = tuple[Any, Any, str, CdrKind | None]
"""A topic's ``(channel log, mapper handler, topic, CDR kind or None)``."""


class RecordChannels:
    """The runner's records on the channels of one ``foxglove.Context``: each record as JSON on its
    own channel and, through :class:`FoxgloveMapper`, as well-known messages. The flight log's file
    and the live WebSocket server each own one.

    :meth:`log` is the one Python call a record costs here (issue 17: the writer's own ``log`` is
    this method): per channel, the channel's ``log`` and the mapper's handler are looked up once.
    ``on_due(ns)`` is called when the log time reaches :attr:`next_due_ns` (the writer's flush).
    """

    def __init__(
        self,
        context: Any,
        start_unix_ns: int,
        *,
        mission: Mission | None = None,
        foxglove: bool = True,
        on_due: Callable[[int], None] | None = None,
        batch_size: int = 1,
        binary: bool = False,
    ) -> None:
        opener = sdk_channel_opener(context)
        self._opener = opener
        self.start_unix_ns = start_unix_ns
        self._entries: dict[str, tuple[Any, Any, str, CdrKind | None]] = {}
        self.last_ns = start_unix_ns
        self.message_count = 0
        self.mapping_errors = 0
        self.mapper = FoxgloveMapper(opener, mission) if foxglove else None
        self._on_due = on_due
        self.batch_size = batch_size
        """Records held before they are encoded (1: each at once, as the live stream does)."""
        self.binary = binary
        """A channel whose first record is a :class:`CdrRecord` (the runner's high-rate records) is
        a CDR channel (``ros2msg`` schema); otherwise, and always when False (the live stream), JSON."""
        self._pending: list[tuple[tuple[Any, Any, str, CdrKind | None], int, Mapping[str, Any]]] = []
        self.next_due_ns = _NEVER
        self.closed = False

    def open(self, channel: str, first: Mapping[str, Any] | None = None) -> _Entry:
        """``(the channel's log or None, the mapper's handler or None, channel, its CDR kind or None)``
        of a topic, made once (``first``: the topic's first record, which picks CDR or JSON)."""
        if self.closed:
            raise ValueError("log: the flight log is closed")
        base = _base_channel(channel)
        target = None
        kind: CdrKind | None = None
        if base != VIDEO_CHANNEL:  # video frames are stored once, as foxglove.CompressedVideo
            if self.binary and type(first) is CdrRecord and first.kind is CDR_KINDS.get(base):
                kind = first.kind
                target = self._opener(
                    channel, kind.schema_name, CDR_SCHEMA_ENCODING, kind.schema_data, CDR_ENCODING
                )
            else:
                schema = CHANNEL_SCHEMAS[base]
                data = _SCHEMA_BYTES.get(base)
                if data is None:
                    data = _SCHEMA_BYTES[base] = json.dumps(schema).encode("utf-8")
                target = self._opener(channel, str(schema["title"]), "jsonschema", data, "json")
        handler = self.mapper.handlers.get(base) if self.mapper is not None else None
        entry = self._entries[channel] = (target, handler, channel, kind)
        return entry

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        """Log ``payload`` (a :class:`CdrRecord` or a JSON-able mapping, not to be changed afterwards)
        on ``channel`` at ``now`` (seconds from the start). The record joins the batch; a full
        batch, or one whose log time reached :attr:`next_due_ns`, is written at once (:meth:`drain`)."""
        entry = self._entries.get(channel)
        if entry is None:
            entry = self.open(channel, payload)
        try:
            ns = self.start_unix_ns + round(now * _NS_PER_S)
        except (OverflowError, TypeError, ValueError):
            raise ValueError(f"now: expected finite seconds, got {now!r}") from None
        if type(payload) is not CdrRecord and type(payload) is not dict and not isinstance(payload, Mapping):
            raise TypeError(f"payload: expected a mapping, got {type(payload).__name__}")
        pending = self._pending
        pending.append((entry, ns, payload))
        if len(pending) >= self.batch_size or ns >= self.next_due_ns:
            self.drain()
            if ns >= self.next_due_ns and self._on_due is not None:
                self._on_due(ns)

    def drain(self) -> None:
        """Write the batched records, in order (issue 17: the same code run over a batch costs about
        half the CPU it costs run once per record between control ticks, whose code and data evict
        it from the caches). A record that cannot be encoded (not JSON-able; a mapping that does not
        fit its CDR channel) is left out and its ``TypeError`` raised once the others are written."""
        pending = self._pending
        if not pending:
            return
        self._pending = []
        last = self.last_ns
        written = 0
        error: TypeError | None = None
        for (target, handler, channel, kind), ns, payload in pending:
            if ns < last:  # kept monotonic
                ns = last
            else:
                last = ns
            if target is not None:
                if kind is not None:  # a CDR channel: the record's own bytes
                    if type(payload) is not CdrRecord or payload.kind is not kind:
                        try:
                            payload = kind.from_dict(payload)
                        except (TypeError, ValueError, KeyError, IndexError, struct.error) as exc:
                            error = error or TypeError(f"{channel}: cannot encode {payload!r} as CDR ({exc})")
                            continue
                    target(payload.data, ns)
                else:
                    try:  # one native call for plain dicts
                        plain = payload.as_dict() if type(payload) is CdrRecord else payload
                        data = _dumps(plain, None, _OPT_NUMPY)
                    except TypeError:
                        try:
                            data = encode_payload(payload)
                        except TypeError as exc:
                            error = error or exc
                            continue
                    target(data, ns)
                written += 1
            if handler is not None:
                try:
                    handler(ns, payload)
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    self._mapping_error(channel, exc)
        self.last_ns = last
        self.message_count += written
        if error is not None:
            raise error

    def latest_ns(self) -> int:
        """The log time of the latest record, batched ones included."""
        return max(self.last_ns, max((ns for _, ns, _ in self._pending), default=0))

    def _mapping_error(self, channel: str, exc: Exception) -> None:
        # A malformed record loses its Foxglove view, never the log (its JSON is written).
        self.mapping_errors += 1
        if self.mapping_errors == 1:
            logger.warning("%s: no Foxglove message for this record (%r); counting more", channel, exc)

    def flush_transforms(self) -> None:
        """Log the batched records and the ``/tf`` transforms still held (before a flush or the end)."""
        if self.closed:
            return
        try:
            self.drain()
        finally:
            if self.mapper is not None:
                self.mapper.flush_transforms(self.last_ns)

    def close(self) -> None:
        """Log what is held; from now on :meth:`log` raises ``ValueError`` (the sink is gone)."""
        try:
            self.flush_transforms()
        finally:
            self.closed = True
            self._entries.clear()


_NEVER = 1 << 126
_SCHEMA_BYTES: dict[str, bytes] = {}


# The chunk compressions (none, zstd, lz4; every MCAP reader handles all three). The
# default is none (issue 17, ``bench/bench_flightlog.py --compression X``): compression costs CPU
# once per chunk (zstd at level 1: as small a file as its default level 3 for these messages, at
# ~70 % of the CPU); files are ~3x larger (~1.3 MB vs ~0.4 MB zstd for a 10 s flight).
DEFAULT_COMPRESSION = "none"
CHUNK_SIZE = 256 * 1024
BATCH_SIZE = 64
"""Records a flight log holds before it encodes them together (and at every flush). A flush's worth
(~300) is ~3 % cheaper in a lockstep flight, but a real-time flight that logs on its tick (the
console's) would pay a whole batch in one tick: 64 keeps that to a fraction of a millisecond."""

_SDK_COMPRESSION: Mapping[str, Any] = {
    "none": lambda c: {"compression": None},
    # zstd's level 1: as small a file as its default level 3 for these messages, at ~70 % of the CPU.
    "zstd": lambda c: {"compression": c.Zstd, "compression_level": 1},
    "lz4": lambda c: {"compression": c.Lz4},
}
COMPRESSIONS: tuple[str, ...] = tuple(_SDK_COMPRESSION)


class _SdkMcap:
    """The flight log's file through foxglove-sdk's native MCAP writer."""

    def __init__(self, path: Path, compression: str) -> None:
        import foxglove as fg
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self.context = fg.Context()
        self._writer = fg.open_mcap(
            path,
            allow_overwrite=True,
            context=self.context,
            # No compression threads: the machine's cores belong to the control loop.
            writer_options=MCAPWriteOptions(
                profile=PROFILE,
                chunk_size=CHUNK_SIZE,
                compression_threads=0,
                **_SDK_COMPRESSION[compression](MCAPCompression),
            ),
        )

    def write_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        self._writer.write_metadata(name, dict(metadata))

    def attach(self, name: str, media_type: str, data: bytes, log_time: int, create_time: int) -> None:
        self._writer.attach(
            log_time=log_time, create_time=create_time, name=name, media_type=media_type, data=data
        )

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class FlightLogWriter:
    """Writes one flight's MCAP log. Use as a context manager, or call :meth:`close`.

    ``start_unix_ns`` is the wall-clock time of the runner's ``now == 0`` (default: now); ``mission``
    adds the route / checkpoints / geofence scene; ``foxglove=False`` writes the project's JSON
    channels only.
    """

    def __init__(
        self,
        path: str | Path,
        mission_yaml_text: str | None = None,
        *,
        metadata: Mapping[str, str] | None = None,
        flush_interval_s: float = 1.0,
        start_unix_ns: int | None = None,
        mission: Mission | None = None,
        foxglove: bool = True,
        compression: str = DEFAULT_COMPRESSION,
        batch_size: int = BATCH_SIZE,
        binary: bool = True,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size: must be >= 1, got {batch_size!r}")
        if not (math.isfinite(flush_interval_s) and flush_interval_s > 0.0):
            raise ValueError(f"flush_interval_s: must be > 0, got {flush_interval_s!r}")
        if compression not in COMPRESSIONS:
            choices = ", ".join(COMPRESSIONS)
            raise ValueError(f"compression: expected one of {choices}, got {compression!r}")
        self.path = Path(path)
        self.start_unix_ns = time.time_ns() if start_unix_ns is None else int(start_unix_ns)
        self._flush_interval_ns = int(flush_interval_s * _NS_PER_S)
        try:
            self._file = _SdkMcap(self.path, compression)
        except Exception as exc:  # the SDK raises its own error type for I/O failures
            strerror = exc.strerror if isinstance(exc, OSError) else None
            raise OSError(f"{self.path}: cannot write ({strerror or exc})") from None
        self.closed = False
        start = datetime.datetime.fromtimestamp(self.start_unix_ns // _NS_PER_S, datetime.UTC).replace(
            microsecond=(self.start_unix_ns % _NS_PER_S) // 1000  # truncated, never rounded up a second
        )
        meta = {
            "format": "ardrone-groundstation flight log",
            "format_version": FORMAT_VERSION,
            "start_utc": start.isoformat(timespec="microseconds").replace("+00:00", "Z"),
            "start_unix_ns": str(self.start_unix_ns),
            "project_version": __version__,
        }
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._file.write_metadata(METADATA_NAME, meta)
        if mission_yaml_text is not None:
            self.attach(MISSION_ATTACHMENT, mission_yaml_text)
        self.channels = RecordChannels(
            self._file.context,
            self.start_unix_ns,
            mission=mission,
            foxglove=foxglove,
            on_due=self._due,
            batch_size=batch_size,
            binary=binary,
        )
        self.channels.next_due_ns = self.start_unix_ns + self._flush_interval_ns
        self.log: Callable[[str, float, Mapping[str, Any]], None] = self.channels.log
        """Log ``payload`` (a JSON-able mapping) on ``channel`` at time ``now`` (seconds): the
        channels' own method, so a record costs one Python call here."""
        if self.channels.mapper is not None:
            self.channels.mapper.write_mission_scene(self.start_unix_ns)
        self._file.flush()

    def attach(self, name: str, text: str, media_type: str = "application/yaml") -> None:
        """Store ``text`` as the attachment ``name`` (the controller profile, the design model)."""
        self._file.attach(name, media_type, text.encode("utf-8"), self.start_unix_ns, self.start_unix_ns)

    @property
    def message_count(self) -> int:
        """JSON messages written (the well-known ones derived from them not counted)."""
        return self.channels.message_count

    def _due(self, ns: int) -> None:
        self.flush()

    def flush(self) -> None:
        """Finish the current chunk and write it to the file (survives a crash after this)."""
        if self.closed:
            return
        self.channels.flush_transforms()
        self._file.flush()
        self.channels.next_due_ns = self.channels.last_ns + self._flush_interval_ns

    def close(self) -> None:
        """Write the summary and close the file. Idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self.channels.close()
        finally:
            self._file.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc is not None and not self.closed:
                # The log says how the flight ended, at the last logged time.
                now = (self.channels.latest_ns() - self.start_unix_ns) / _NS_PER_S
                detail = f"{exc_type.__name__ if exc_type else ''}: {exc}"
                self.log(
                    "/events",
                    now,
                    {"time_s": round(now, 4), "source": "flightlog", "kind": "abort", "detail": detail},
                )
        finally:
            self.close()


# --- reading ---------------------------------------------------------------------------------


def _open_checked(path: str | Path) -> IO[bytes]:
    try:
        stream = open(path, "rb")  # noqa: SIM115 (the record generator closes it)
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    head = stream.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        stream.close()
        raise FlightLogError(f"{path}: not an MCAP file")
    stream.seek(0)
    return stream


def _records(path: str | Path, stream: IO[bytes]) -> Iterator[object]:
    """Every record in file order; a truncated tail (a crashed flight) ends the iteration quietly."""
    try:
        reader = StreamReader(stream, emit_chunks=False)
        yield from reader.records
    except (EndOfFile, struct.error):
        # The mcap reader reports a record cut short either way.
        return
    except McapError as exc:
        if f"length {2**64 - 1}" in str(exc):
            # The SDK's writer streams a chunk under a placeholder length that it patches when the
            # chunk is done: a killed writer leaves that unfinished chunk at the tail.
            return
        raise FlightLogError(f"{path}: corrupt MCAP file ({exc})") from None
    finally:
        stream.close()


@dataclasses.dataclass(frozen=True)
class RawMessage:
    """One MCAP message as stored: topic, schema name, message encoding, Unix-ns log time, bytes."""

    topic: str
    schema: str
    encoding: str
    log_time_ns: int
    data: bytes


def read_raw_messages(path: str | Path) -> Iterator[RawMessage]:
    """Every message of a log (JSON and protobuf channels), in file order."""
    stream = _open_checked(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, str]] = {}
    for record in _records(path, stream):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, schemas.get(record.schema_id, ""), record.message_encoding)
        elif isinstance(record, Message):
            known = channels.get(record.channel_id)
            if known is None:
                raise FlightLogError(f"{path}: message on an undeclared channel {record.channel_id}")
            yield RawMessage(known[0], known[1], known[2], record.log_time, record.data)


def _start_ns(metadata: Mapping[str, str]) -> int:
    try:
        return int(metadata.get("start_unix_ns", "0"))
    except ValueError:
        return 0


def _messages(path: str | Path, stream: IO[bytes]) -> Iterator[tuple[str, float, dict[str, Any]]]:
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, str]] = {}
    origin = 0
    for record in _records(path, stream):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, record.message_encoding, schemas.get(record.schema_id, ""))
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            origin = _start_ns(record.metadata)
        elif isinstance(record, Message):
            known = channels.get(record.channel_id)
            if known is None:
                raise FlightLogError(f"{path}: message on an undeclared channel {record.channel_id}")
            topic, encoding, schema = known
            if encoding == "json":  # the project's channels up to format 2; the rare ones since
                try:
                    payload = json.loads(record.data)
                except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                    raise FlightLogError(f"{path}: {topic}: message is not JSON ({exc})") from None
                if not isinstance(payload, dict):
                    raise FlightLogError(f"{path}: {topic}: message is not a JSON object")
            elif encoding == CDR_ENCODING:  # the high-rate channels since format 3
                try:
                    decoded = decode_cdr(schema, record.data)
                except ValueError as exc:
                    raise FlightLogError(f"{path}: {topic}: {exc}") from None
                if decoded is None:
                    continue  # a CDR schema that is not one of the project's
                payload = decoded
            else:
                continue  # a Foxglove well-known (protobuf) message: derived from the project's
            yield topic, (record.log_time - origin) / _NS_PER_S, payload


def read_flight_log(path: str | Path) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """The project's messages in file (= log time) order: ``(channel, time_s, payload)``, with
    ``time_s`` in seconds since the flight's start (the runner's ``now``, to the nanosecond) and
    ``payload`` the channel's JSON object (``CHANNEL_SCHEMAS``), whether the message is JSON (every
    channel up to format 2) or CDR (the high-rate channels since format 3: decoded to the same dict).

    Raises :class:`FlightLogError` at once when the file is missing or not an MCAP file.
    """
    return _messages(path, _open_checked(path))


@dataclasses.dataclass(frozen=True)
class FlightLogInfo:
    """What a log carries besides its messages."""

    mission_yaml: str | None
    metadata: Mapping[str, str]
    channels: tuple[str, ...]
    schemas: Mapping[str, str]
    """Schema name per channel."""
    complete: bool
    """False when the file ends before its footer (the writer was never closed: a crash)."""
    start_unix_ns: int = 0
    """Wall-clock time of the flight's start (0 for a log that does not record it)."""
    json_schemas: Mapping[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """The declared JSON schema per JSON channel."""
    attachments: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """Every text attachment by name (the mission, the controller profile, the design model)."""
    ros2msg_schemas: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """The ``ros2msg`` definition per CDR channel (its payloads decode to ``CHANNEL_SCHEMAS``'s)."""

    @property
    def payload_schemas(self) -> dict[str, dict[str, Any]]:
        """The JSON schema of every channel's payloads as :func:`read_flight_log` gives them: the one
        stored for a JSON channel, the channel's ``CHANNEL_SCHEMAS`` entry for a CDR channel."""
        out = dict(self.json_schemas)
        for topic in self.ros2msg_schemas:
            out.setdefault(topic, CHANNEL_SCHEMAS[_base_channel(topic)])
        return out


def read_flight_log_info(path: str | Path) -> FlightLogInfo:
    """The mission YAML attachment, the metadata and the channel list of a flight log."""
    mission: str | None = None
    metadata: dict[str, str] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[str, str] = {}
    json_schemas: dict[str, dict[str, Any]] = {}
    attachments: dict[str, str] = {}
    ros2msg: dict[str, str] = {}
    complete = False
    for record in _records(path, _open_checked(path)):
        if isinstance(record, Footer):
            complete = True
        if isinstance(record, Attachment):
            attachments[record.name] = record.data.decode("utf-8", errors="replace")
            if record.name == MISSION_ATTACHMENT:
                mission = attachments[record.name]
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            metadata.update(record.metadata)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            schema = schemas.get(record.schema_id)
            channels.setdefault(record.topic, schema.name if schema is not None else "")
            if schema is not None and schema.encoding == "jsonschema" and record.topic not in json_schemas:
                try:
                    json_schemas[record.topic] = json.loads(schema.data)
                except (UnicodeDecodeError, json.JSONDecodeError):
                    raise FlightLogError(f"{path}: {record.topic}: schema is not JSON") from None
            if schema is not None and schema.encoding == CDR_SCHEMA_ENCODING:
                ros2msg.setdefault(record.topic, schema.data.decode("utf-8", "replace"))
    return FlightLogInfo(
        mission_yaml=mission,
        metadata=metadata,
        channels=tuple(channels),
        schemas=channels,
        complete=complete,
        start_unix_ns=_start_ns(metadata),
        json_schemas=json_schemas,
        attachments=attachments,
        ros2msg_schemas=ros2msg,
    )


def decode_compressed_video(data: bytes) -> tuple[int, str, bytes, str]:
    """``(timestamp_ns, frame_id, data, format)`` of a ``foxglove.CompressedVideo`` protobuf message
    (fields 1 timestamp {1 sec, 2 nsec}, 2 frame_id, 3 data, 4 format; protobuf's wire format)."""

    def varint(buf: bytes, i: int) -> tuple[int, int]:
        shift = value = 0
        while True:
            if i >= len(buf):
                raise FlightLogError("CompressedVideo: truncated varint")
            b = buf[i]
            i += 1
            value |= (b & 0x7F) << shift
            if not b & 0x80:
                return value, i
            shift += 7

    def fields(buf: bytes) -> Iterator[tuple[int, int | bytes]]:
        i = 0
        while i < len(buf):
            key, i = varint(buf, i)
            number, wire = key >> 3, key & 7
            if wire == 0:
                value, i = varint(buf, i)
                yield number, value
            elif wire == 2:
                size, i = varint(buf, i)
                if i + size > len(buf):
                    raise FlightLogError("CompressedVideo: truncated field")
                yield number, buf[i : i + size]
                i += size
            elif wire == 1:
                i += 8
            elif wire == 5:
                i += 4
            else:
                raise FlightLogError(f"CompressedVideo: unsupported wire type {wire}")

    stamp_ns, frame_id, payload, fmt = 0, "", b"", ""
    for number, value in fields(data):
        if number == 1 and isinstance(value, bytes):
            sec = nsec = 0
            for n, v in fields(value):
                if n == 1 and isinstance(v, int):
                    sec = v
                elif n == 2 and isinstance(v, int):
                    nsec = v
            stamp_ns = sec * _NS_PER_S + nsec
        elif number == 2 and isinstance(value, bytes):
            frame_id = value.decode("utf-8", "replace")
        elif number == 3 and isinstance(value, bytes):
            payload = value
        elif number == 4 and isinstance(value, bytes):
            fmt = value.decode("utf-8", "replace")
    return stamp_ns, frame_id, payload, fmt


# --- the runner's records, built directly (no dataclass walk per message) ------------------------
# The high-rate ones are CDR messages (``groundstation/flightlog_cdr.py``): ``navdata_record``,
# ``pose_record``, ``estimate_record``, ``truth_record``, ``references_record``, ``tick_record``.


def link_record(counters: Any) -> dict[str, Any]:
    """``/link``: the link's counters, flat."""
    return {name: getattr(counters, name) for name in _LINK_COUNTERS}
