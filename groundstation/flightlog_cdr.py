"""The flight log's high-rate channels as ROS 2 messages: CDR bytes, ``ros2msg`` schemas.

Why (issue 17): a JSON record of the runner cost a dict, an ``orjson`` pass over ~60 floats and
~1.5 kB of text per ``/estimate``; a fixed-layout CDR message is one ``struct`` call from the values
the tick already has (the covariance's upper triangle straight from numpy's buffer), one bytes
object that the garbage collector never walks. Foxglove decodes ``cdr`` channels with ``ros2msg``
schemas natively, as do ROS 2's own tools and ``rosbags``; the schema text is stored in the file.

The runner's records are :class:`CdrRecord` objects: the message bytes, a few values the Foxglove
mapping needs, and a read-only :class:`~collections.abc.Mapping` view that decodes them into the
very dict the JSON channel carried (``CHANNEL_SCHEMAS``: non-finite floats -> None, the raw
datagram as base64), so every other sink (console, live stream, replay) and every reader of a log
sees the same payloads as before.

Encoding: XCDR1, little endian (encapsulation ``00 01 00 00``); each primitive aligned to its own
size counted from the first byte after the 4-byte encapsulation header; ``bool`` one byte;
``string`` a uint32 length (terminating NUL included), the bytes, a NUL; ``T[]`` a uint32 count,
then the elements. A float that JSON could not hold (NaN, infinity) means "none" (``null``).
"""

from __future__ import annotations

import base64
import math
import struct
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

CDR_LE = b"\x00\x01\x00\x00"
"""The encapsulation header: CDR, little endian (the elements below are packed little endian)."""
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
PACKAGE = "groundstation_msgs"
_NAN = math.nan
_SEPARATOR = "=" * 80
_NUMPY_LE = sys.byteorder == "little"


def cdr_format(types: str, offset: int = 0) -> tuple[str, int]:
    """A ``struct`` format (no header) for CDR primitives ``types`` (struct codes, in order) starting
    at ``offset`` bytes after the encapsulation header, alignment padding included; and the offset
    after them."""
    out = ""
    for code in types:
        size = struct.calcsize("<" + code)
        pad = -offset % size
        out += "x" * pad + code
        offset += pad + size
    return out, offset


def _struct(types: str, offset: int = 0) -> tuple[struct.Struct, int]:
    fmt, end = cdr_format(types, offset)
    return struct.Struct("<4s" + fmt), end


def _finite_or_none(value: float) -> float | None:
    return value if value - value == 0.0 else None  # NaN and +-inf: JSON's null


def _floats(values: Sequence[float]) -> list[float | None]:
    return [v if v - v == 0.0 else None for v in values]


class CdrKind:
    """One channel's message type: its ``ros2msg`` definition, how its bytes decode into the JSON
    channel's dict, and how such a dict (or a record another sink made) is encoded."""

    def __init__(
        self,
        base: str,
        type_name: str,
        definition: str,
        decode: Callable[[bytes], dict[str, Any]],
        from_dict: Callable[[Mapping[str, Any]], CdrRecord],
    ) -> None:
        self.base = base
        self.schema_name = f"{PACKAGE}/msg/{type_name}"
        self.definition = definition
        self.schema_data = definition.encode("utf-8")
        self.decode = decode
        self.from_dict = from_dict

    def __repr__(self) -> str:
        return f"CdrKind({self.schema_name})"


class CdrRecord(Mapping[str, Any]):
    """A runner record as CDR bytes (``data``, header included) with a read-only mapping view: the
    dict the JSON channel carried, decoded from ``data`` when first read. ``head`` holds what the
    Foxglove mapping reads, positionally (per kind: see the builders)."""

    __slots__ = ("_dict", "data", "head", "kind")

    def __init__(self, kind: CdrKind, data: bytes, head: tuple[Any, ...]) -> None:
        self.kind = kind
        self.data = data
        self.head = head
        self._dict: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """The payload as the JSON channel carried it (a fresh dict each call)."""
        return self.kind.decode(self.data)

    def _view(self) -> dict[str, Any]:
        view = self._dict
        if view is None:
            view = self._dict = self.kind.decode(self.data)
        return view

    def __getitem__(self, key: str) -> Any:
        return self._view()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._view())

    def __len__(self) -> int:
        return len(self._view())

    def __repr__(self) -> str:
        return f"CdrRecord({self.kind.base}, {self._view()!r})"


def _string(text: str) -> bytes:
    """A CDR string's bytes after its length: the text and the terminating NUL."""
    return text.encode("utf-8") + b"\x00"


def _read_string(data: bytes, offset: int) -> str:
    (size,) = struct.unpack_from("<I", data, offset)
    return data[offset + 4 : offset + 3 + size].decode("utf-8", "replace")


# --- /mocap ---------------------------------------------------------------------------------------

_POSE_NAMES = ("t_s", "t_rx", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
_MOCAP, _ = _struct("ddddddddddB")
_MOCAP_PACK = _MOCAP.pack
MOCAP_DEFINITION = """\
# A motion-capture pose as received (groundstation.mocap.Pose), world frame, z up.
# NaN: none (an untracked body's coordinates, an unknown source time).
float64 t_s            # log time of the record [s since the start]
float64 t_rx           # local receive time [s]
float64 x_m
float64 y_m
float64 z_m
float64 qx
float64 qy
float64 qz
float64 qw
float64 source_time_s  # the sender's own time [s]
bool valid
"""


def _decode_mocap(data: bytes) -> dict[str, Any]:
    v = _MOCAP.unpack(data)
    out: dict[str, Any] = {"t_s": _finite_or_none(v[1]), "t_rx": _finite_or_none(v[2])}
    for name, value in zip(_POSE_NAMES[2:], v[3:10], strict=True):
        out[name] = _finite_or_none(value)
    out["valid"] = bool(v[11])
    out["source_time_s"] = _finite_or_none(v[10])
    return out


def _mocap_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    src = p.get("source_time_s")
    values = (
        *(_float(p.get(name)) for name in _POSE_NAMES),
        _NAN if src is None else float(src),
        bool(p.get("valid")),
    )
    return CdrRecord(MOCAP, _MOCAP_PACK(CDR_LE, *values), values)


def pose_record(now: float, pose: Any) -> CdrRecord:
    """``/mocap``: every field of the pose. ``head``: ``(t_s, t_rx, x, y, z, qx, qy, qz, qw,
    source_time_s, valid)``."""
    src = pose.source_time_s
    values = (
        now, pose.t_rx, pose.x_m, pose.y_m, pose.z_m, pose.qx, pose.qy, pose.qz, pose.qw,
        _NAN if src is None else src, pose.valid,
    )  # fmt: skip
    return CdrRecord(MOCAP, _MOCAP_PACK(CDR_LE, *values), values)


def _float(value: Any) -> float:
    return _NAN if value is None else float(value)


# --- /navdata -------------------------------------------------------------------------------------

_NAV_DEMO = ("theta_rad", "phi_rad", "psi_rad", "altitude_m", "vx_mps", "vy_mps", "vz_mps")
_NAVDATA, _ = _struct("ddddddddIIidBI")
_NAVDATA_PACK = _NAVDATA.pack
_NAVDATA_SIZE = _NAVDATA.size
NAVDATA_DEFINITION = """\
# A decoded navdata packet: the demo option's values in the SDK's senses, and the datagram itself.
# demo false: the packet had no demo option (its fields are NaN / 0 here, null in JSON).
float64 t_s              # receive time [s since the start]
float64 theta_rad
float64 phi_rad
float64 psi_rad
float64 altitude_m
float64 vx_mps
float64 vy_mps
float64 vz_mps
uint32 sequence
uint32 state             # the drone's state bitmask
int32 flight_state
float64 battery_percent
bool demo
uint8[] raw              # the navdata datagram as received (replay feeds it back)
"""


def _decode_navdata(data: bytes) -> dict[str, Any]:
    v = _NAVDATA.unpack_from(data)
    raw = data[_NAVDATA_SIZE : _NAVDATA_SIZE + v[14]]
    demo = v[13]
    battery = v[12]
    out: dict[str, Any] = {"t_s": v[1], "sequence": v[9], "state": v[10]}
    if demo:
        out["flight_state"] = v[11]
        out["battery_percent"] = int(battery) if battery.is_integer() else battery
        for name, value in zip(_NAV_DEMO, v[2:9], strict=True):
            out[name] = _finite_or_none(value)
    else:
        out["flight_state"] = out["battery_percent"] = None
        for name in _NAV_DEMO:
            out[name] = None
    out["raw_b64"] = base64.b64encode(raw).decode("ascii")
    return out


def _navdata_pack(t_s: float, demo_values: Sequence[float], sequence: int, state: int,
                  flight_state: int, battery: float, demo: bool, raw: bytes) -> CdrRecord:  # fmt: skip
    values = (t_s, *demo_values, sequence, state, flight_state, battery, demo, len(raw))
    return CdrRecord(NAVDATA, _NAVDATA_PACK(CDR_LE, *values) + raw, values)


def _navdata_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    demo = p.get("flight_state") is not None or any(p.get(name) is not None for name in _NAV_DEMO)
    raw_b64 = p.get("raw_b64") or ""
    return _navdata_pack(
        _float(p.get("t_s")),
        [_float(p.get(name)) for name in _NAV_DEMO],
        int(p.get("sequence") or 0),
        int(p.get("state") or 0),
        int(p.get("flight_state") or 0),
        _float(p.get("battery_percent")),
        demo,
        base64.b64decode(raw_b64),
    )


_NO_DEMO = (_NAN,) * 7


def navdata_record(now: float, navdata: Any, raw: bytes | None) -> CdrRecord:
    """``/navdata``: the decoded demo values (SDK senses) and the raw datagram (replay feeds it back).
    ``head``: ``(t_s, theta, phi, psi, altitude, vx, vy, vz, sequence, state, flight_state,
    battery, demo, len(raw))``."""
    demo = navdata.demo
    raw = raw or b""
    if demo is None:
        values: tuple[Any, ...] = (
            now, *_NO_DEMO, navdata.sequence, int(navdata.state), 0, _NAN, False, len(raw)
        )  # fmt: skip
    else:
        values = (
            now, demo.theta_rad, demo.phi_rad, demo.psi_rad, demo.altitude_m, demo.vx_mps, demo.vy_mps,
            demo.vz_mps, navdata.sequence, int(navdata.state), int(demo.flight_state), demo.battery_percent,
            True, len(raw),
        )  # fmt: skip
    return CdrRecord(NAVDATA, _NAVDATA_PACK(CDR_LE, *values) + raw, values)


# --- /estimate ------------------------------------------------------------------------------------

_ESTIMATE_NAMES = (
    "t", "x_m", "y_m", "vx_mps", "vy_mps", "wind_x", "wind_y", "vx_body_mps", "vy_body_mps", "std_x_m",
    "std_y_m",
)  # fmt: skip
_ESTIMATE_HEAD_TYPES = "dddddddddddBdddiiiiI"  # the 11 values, mocap_used, filter t, nis x2, counters, len(x)
ESTIMATE_DEFINITION = f"""\
# The state the controller used and the filter behind it (enough to replay or audit the filter).
float64 t
float64 x_m
float64 y_m
float64 vx_mps
float64 vy_mps
float64 wind_x
float64 wind_y
float64 vx_body_mps
float64 vy_body_mps
float64 std_x_m
float64 std_y_m
bool mocap_used
{PACKAGE}/Filter filter
{_SEPARATOR}
MSG: {PACKAGE}/Filter
# The Kalman filter's state after the tick. NaN: none (no update of that kind this tick).
float64 t
float64 nis_pos
float64 nis_vel
int32 rejected_pos
int32 rejected_vel
int32 mocap_dropouts
int32 reacquisitions
float64[] x
float64[] p_upper        # the covariance's upper triangle, row by row (n(n+1)/2 values)
float64[] innovation_pos # 2 values, or none
float64[] innovation_vel # 2 values, or none
"""
_ESTIMATE_HEAD_END = cdr_format(_ESTIMATE_HEAD_TYPES)[1]
_ESTIMATE_STRUCTS: dict[int, tuple[struct.Struct, int]] = {}
"""Per state size n: the struct of everything up to the covariance's values, and its size."""
# After the covariance (8-aligned): the two innovation sequences, 0 or 2 values each.
_INNOV_TAIL = {
    (False, False): struct.Struct("<II"),
    (True, False): struct.Struct("<I4xddI"),
    (False, True): struct.Struct("<IIdd"),
    (True, True): struct.Struct("<I4xddI4xdd"),
}
_TAIL_NONE = _INNOV_TAIL[False, False].pack(0, 0)


def _estimate_struct(n: int) -> tuple[struct.Struct, int]:
    entry = _ESTIMATE_STRUCTS.get(n)
    if entry is None:
        head, offset = cdr_format(_ESTIMATE_HEAD_TYPES)
        body, offset = cdr_format("d" * n + "I", offset)
        pad = -offset % 8  # the covariance's values are float64, 8-aligned
        s = struct.Struct("<4s" + head + body + "x" * pad)
        entry = _ESTIMATE_STRUCTS[n] = (s, s.size)
    return entry


def _innovation_tail(pos: Sequence[float] | None, vel: Sequence[float] | None) -> bytes:
    if pos is None and vel is None:
        return _TAIL_NONE
    tail = _INNOV_TAIL[pos is not None, vel is not None]
    if pos is None:
        return tail.pack(0, 2, *vel)  # type: ignore[misc]
    if vel is None:
        return tail.pack(2, pos[0], pos[1], 0)
    return tail.pack(2, pos[0], pos[1], 2, vel[0], vel[1])


def _decode_estimate(data: bytes) -> dict[str, Any]:
    (n,) = struct.unpack_from("<I", data, _ESTIMATE_HEAD_END)  # len(x): the head's last value
    s, size = _estimate_struct(n)
    v = s.unpack_from(data)
    (m,) = v[-1:]
    triangle = struct.unpack_from(f"<{m}d", data, size)
    offset = size + 8 * m - 4  # offsets after the header
    sequences: list[list[float | None] | None] = []
    for _ in range(2):
        offset += -offset % 4
        (count,) = struct.unpack_from("<I", data, 4 + offset)
        offset += 4
        if count:
            offset += -offset % 8
            sequences.append(_floats(struct.unpack_from(f"<{count}d", data, 4 + offset)))
            offset += 8 * count
        else:
            sequences.append(None)
    out: dict[str, Any] = {name: _finite_or_none(x) for name, x in zip(_ESTIMATE_NAMES, v[1:12], strict=True)}
    out["mocap_used"] = bool(v[12])
    out["filter"] = {
        "t": _finite_or_none(v[13]),
        "x": _floats(v[21 : 21 + n]),
        "P_upper": _floats(triangle),
        "innovation_pos": sequences[0],
        "nis_pos": _finite_or_none(v[14]),
        "innovation_vel": sequences[1],
        "nis_vel": _finite_or_none(v[15]),
        "rejected_pos": v[16],
        "rejected_vel": v[17],
        "mocap_dropouts": v[18],
        "reacquisitions": v[19],
    }
    return out


def _estimate_pack(
    head: Sequence[float],
    mocap_used: bool,
    t: float,
    nis_pos: float | None,
    nis_vel: float | None,
    counters: Sequence[int],
    x: Sequence[float],
    triangle: bytes,
    innov_pos: Sequence[float] | None,
    innov_vel: Sequence[float] | None,
) -> bytes:
    n = len(x)
    s, _ = _estimate_struct(n)
    nis_p = _NAN if nis_pos is None else nis_pos
    nis_v = _NAN if nis_vel is None else nis_vel
    packed = s.pack(CDR_LE, *head, mocap_used, t, nis_p, nis_v, *counters, n, *x, len(triangle) // 8)
    return packed + triangle + _innovation_tail(innov_pos, innov_vel)


_COUNTERS = ("rejected_pos", "rejected_vel", "mocap_dropouts", "reacquisitions")


def _estimate_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    f = p.get("filter") or {}
    x = [_float(v) for v in f.get("x") or ()]
    triangle = struct.pack(f"<{len(f.get('P_upper') or ())}d", *(_float(v) for v in f.get("P_upper") or ()))
    given = (f.get("innovation_pos"), f.get("innovation_vel"))
    innov = [None if i is None else [_float(i[0]), _float(i[1])] for i in given]
    data = _estimate_pack(
        [_float(p.get(name)) for name in _ESTIMATE_NAMES],
        bool(p.get("mocap_used")),
        _float(f.get("t", p.get("t"))),
        None if f.get("nis_pos") is None else float(f["nis_pos"]),
        None if f.get("nis_vel") is None else float(f["nis_vel"]),
        [int(f.get(name) or 0) for name in _COUNTERS],
        x,
        triangle,
        innov[0],
        innov[1],
    )
    return CdrRecord(ESTIMATE, data, (_float(p.get("x_m")), _float(p.get("y_m"))))


_LAST_TRIANGLE: list[Any] = []
"""``[P, the array it is taken from, the flat indices of P's upper triangle in it]`` for the last P
logged (the same view object every tick of a flight)."""


def _address(array: Any) -> int:
    return int(array.__array_interface__["data"][0])


def _triangle_indices(cov: Any, source: Any) -> Any:
    """Flat indices into ``source`` (``cov`` itself, or the contiguous array ``cov`` is a view of)
    of ``cov``'s upper triangle, row by row."""
    import numpy as np

    n = cov.shape[0]
    rows, cols = np.triu_indices(n)
    if source is cov:
        return np.ravel_multi_index((rows, cols), cov.shape)
    item = cov.itemsize
    offset = _address(cov) - _address(source)
    flat = (offset + rows * cov.strides[0] + cols * cov.strides[1]) // item
    assert np.array_equal(source.reshape(-1)[flat], cov[rows, cols]), "P is not a plain view"
    return flat


def estimate_record(est: Any, estimator: Any) -> CdrRecord:
    """``/estimate``: the state the controller used, the filter state, the covariance's upper
    triangle (36 values for 8 states instead of 64, taken from numpy's buffer as bytes), the
    innovations and the filter's counters. ``head``: ``(x_m, y_m)``."""
    kf = estimator.kf
    cov = kf.P
    last = _LAST_TRIANGLE
    if last and last[0] is cov:
        source, triu = last[1], last[2]
    else:
        # The estimator's P is a view of its work matrix W (8 x 8 of 10 x 10): taking the triangle
        # from W's contiguous buffer is one C loop; from the strided view numpy copies it first.
        base = cov.base
        source = base if base is not None and base.flags.c_contiguous and base.dtype == cov.dtype else cov
        triu = _triangle_indices(cov, source)
        _LAST_TRIANGLE[:] = [cov, source, triu]  # one estimator flies at a time: one entry
    triangle = source.take(triu)
    if not (_NUMPY_LE and triangle.dtype.char == "d"):
        triangle = triangle.astype("<f8")
    mean = getattr(kf, "xl", None)  # the estimator's own list of floats (``x`` is a fresh array)
    if mean is None:
        mean = kf.x[:, 0].tolist()
    x_m, y_m = est.x_m, est.y_m
    s, _ = _estimate_struct(len(mean))
    nis_pos, nis_vel = estimator._nis_pos, estimator._nis_vel
    packed = s.pack(
        CDR_LE, est.t, x_m, y_m, est.vx_mps, est.vy_mps, est.wind_x, est.wind_y, est.vx_body_mps,
        est.vy_body_mps, est.std_x_m, est.std_y_m, bool(est.mocap_used), est.t,
        _NAN if nis_pos is None else nis_pos, _NAN if nis_vel is None else nis_vel,
        estimator.rejected_pos, estimator.rejected_vel, estimator.mocap_dropouts, estimator.reacquisitions,
        len(mean), *mean, len(triu),
    )  # fmt: skip
    innov_pos, innov_vel = estimator._innov_pos, estimator._innov_vel
    tail = _TAIL_NONE if innov_pos is None and innov_vel is None else _innovation_tail(innov_pos, innov_vel)
    return CdrRecord(ESTIMATE, packed + triangle.tobytes() + tail, (x_m, y_m))


# --- /truth ---------------------------------------------------------------------------------------

TRUTH_FIELDS = (
    "t", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad", "pitch_rad", "yaw_rad", "p", "q", "r",
)  # fmt: skip
_TRUTH, _ = _struct("d" * len(TRUTH_FIELDS))
_TRUTH_PACK = _TRUTH.pack
TRUTH_DEFINITION = """\
# The emulated drone's true state (the model's): world frame, z up, SI units.
float64 t
float64 x_m
float64 y_m
float64 z_m
float64 vx_mps
float64 vy_mps
float64 vz_mps
float64 roll_rad
float64 pitch_rad
float64 yaw_rad
float64 p   # body rates [rad/s]
float64 q
float64 r
"""


def _decode_truth(data: bytes) -> dict[str, Any]:
    return {name: _finite_or_none(v) for name, v in zip(TRUTH_FIELDS, _TRUTH.unpack(data)[1:], strict=True)}


def _truth_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    values = tuple(_float(p.get(name)) for name in TRUTH_FIELDS)
    return CdrRecord(TRUTH, _TRUTH_PACK(CDR_LE, *values), values)


_PLAIN_TRUTH: dict[type, bool] = {}
"""Per truth type: are its instances' ``__dict__`` exactly the record (the fields, in order)?"""


def truth_record(truth: Any) -> CdrRecord:
    """``/truth``: the emulated drone's true state (a dataclass's ``__dict__`` values when they are
    exactly the record's). ``head``: the 13 fields in order."""
    kind = type(truth)
    plain = _PLAIN_TRUTH.get(kind)
    if plain is None:
        plain = _PLAIN_TRUTH[kind] = tuple(getattr(truth, "__dict__", ())) == TRUTH_FIELDS
    values = tuple(truth.__dict__.values()) if plain else tuple(getattr(truth, name) for name in TRUTH_FIELDS)
    return CdrRecord(TRUTH, _TRUTH_PACK(CDR_LE, *values), values)


# --- /references ----------------------------------------------------------------------------------

_REF_FLOATS = ("pitch", "roll", "dx_ref", "dy_ref", "vx_ref", "vy_ref", "vx_plan", "vy_plan")
_REFERENCES, _ = _struct("ddddddddiiBBI")
_REFERENCES_PACK = _REFERENCES.pack
_REFERENCES_SIZE = _REFERENCES.size
REFERENCES_DEFINITION = """\
# The controller's output of a tick.
float64 pitch
float64 roll
float64 dx_ref
float64 dy_ref
float64 vx_ref
float64 vy_ref
float64 vx_plan
float64 vy_plan
int32 target_index
int32 segment_index
bool done
bool hover
string fsm_state
"""
_NAMES: dict[str, tuple[int, bytes]] = {}


def _name(text: str) -> tuple[int, bytes]:
    entry = _NAMES.get(text)
    if entry is None:
        raw = _string(text)
        entry = (len(raw), raw)
        if len(_NAMES) < 256:  # state and phase names: a handful
            _NAMES[text] = entry
    return entry


def _decode_references(data: bytes) -> dict[str, Any]:
    v = _REFERENCES.unpack_from(data)
    f = dict(zip(_REF_FLOATS, (_finite_or_none(x) for x in v[1:9]), strict=True))
    return {
        "pitch": f["pitch"], "roll": f["roll"], "fsm_state": _read_string(data, _REFERENCES_SIZE - 4),
        "dx_ref": f["dx_ref"], "dy_ref": f["dy_ref"], "vx_ref": f["vx_ref"], "vy_ref": f["vy_ref"],
        "target_index": v[9], "done": bool(v[11]), "vx_plan": f["vx_plan"], "vy_plan": f["vy_plan"],
        "segment_index": v[10], "hover": bool(v[12]),
    }  # fmt: skip


def _references_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    size, name = _name(str(p.get("fsm_state", "")))
    values = (
        *(_float(p.get(k)) for k in _REF_FLOATS),
        int(p.get("target_index") or 0),
        int(p.get("segment_index") or 0),
        bool(p.get("done")),
        bool(p.get("hover")),
        size,
    )
    return CdrRecord(REFERENCES, _REFERENCES_PACK(CDR_LE, *values) + name, values)


def references_record(out: Any) -> CdrRecord:
    """``/references``: the controller's output of the tick. ``head``: ``(pitch, roll, dx_ref,
    dy_ref, vx_ref, vy_ref, vx_plan, vy_plan, target_index, segment_index, done, hover, len)``."""
    size, name = _name(out.fsm_state.name)
    values = (
        out.pitch, out.roll, out.dx_ref, out.dy_ref, out.vx_ref, out.vy_ref, out.vx_plan, out.vy_plan,
        out.target_index, out.segment_index, out.done, out.hover, size,
    )  # fmt: skip
    return CdrRecord(REFERENCES, _REFERENCES_PACK(CDR_LE, *values) + name, values)


# --- /tick ----------------------------------------------------------------------------------------

_TICK, _ = _struct("dI")
_TICK_PACK = _TICK.pack
TICK_DEFINITION = """\
# A control tick: its time (replay ticks at it) and the runner's phase.
float64 t_s
string phase
"""


def _decode_tick(data: bytes) -> dict[str, Any]:
    (_, t_s, _) = _TICK.unpack_from(data)
    return {"t_s": _finite_or_none(t_s), "phase": _read_string(data, _TICK.size - 4)}


def _tick_from_dict(p: Mapping[str, Any]) -> CdrRecord:
    return tick_record(_float(p.get("t_s")), str(p.get("phase", "")))


def tick_record(now: float, phase: str) -> CdrRecord:
    """``/tick``: the control tick's time and phase. ``head``: ``(t_s,)``."""
    size, name = _name(phase)
    return CdrRecord(TICK, _TICK_PACK(CDR_LE, now, size) + name, (now,))


MOCAP = CdrKind("/mocap", "Pose", MOCAP_DEFINITION, _decode_mocap, _mocap_from_dict)
NAVDATA = CdrKind("/navdata", "Navdata", NAVDATA_DEFINITION, _decode_navdata, _navdata_from_dict)
ESTIMATE = CdrKind("/estimate", "Estimate", ESTIMATE_DEFINITION, _decode_estimate, _estimate_from_dict)
TRUTH = CdrKind("/truth", "Truth", TRUTH_DEFINITION, _decode_truth, _truth_from_dict)
REFERENCES = CdrKind(
    "/references", "References", REFERENCES_DEFINITION, _decode_references, _references_from_dict
)
TICK = CdrKind("/tick", "Tick", TICK_DEFINITION, _decode_tick, _tick_from_dict)

KINDS: Mapping[str, CdrKind] = {k.base: k for k in (NAVDATA, MOCAP, ESTIMATE, REFERENCES, TICK, TRUTH)}
"""The channels logged as CDR when the runner's records arrive (per documented channel)."""
BY_SCHEMA: Mapping[str, CdrKind] = {kind.schema_name: kind for kind in KINDS.values()}
"""The same by schema name (what a reader finds in a file)."""


def decode(schema_name: str, data: bytes) -> dict[str, Any] | None:
    """The JSON-channel dict of a CDR message of the project's schema ``schema_name`` (None for a
    schema that is not one of ours). Raises ``ValueError`` for bytes that do not fit the schema."""
    kind = BY_SCHEMA.get(schema_name)
    if kind is None:
        return None
    if data[:4] != CDR_LE:
        raise ValueError(f"{schema_name}: not little-endian CDR (header {data[:4].hex()})")
    try:
        return kind.decode(data)
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise ValueError(f"{schema_name}: malformed CDR message ({exc})") from None
