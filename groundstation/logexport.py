"""Flight log exports: CSV files (one per message kind, units in every numeric header) and a ROS 2 bag.

CSV (:func:`export_csv`): ``navdata.csv`` (the state word also as one 0/1 column per named bit),
``mocap.csv`` (and ``mocap_<body>.csv``), ``estimate.csv`` (the filter's internals only with
``filter_internals=True``), ``references.csv``, ``commands_pcmd.csv`` and ``commands_at.csv`` (the two
message kinds of ``/commands``), ``fsm.csv``, ``events.csv``, ``link.csv``, ``tick.csv``, ``truth.csv``.
A numeric column's header is ``name [unit]``; the first column is ``time_s [s]`` (since the start).

ROS 2 bag (:func:`export_rosbag2`, through ``rosbags``): the topics ardrone_autonomy and tum_ardrone
users expect: ``/ardrone/navdata`` (``ardrone_autonomy/msg/Navdata``: degrees, millimetres, mm/s as
that driver publishes), ``/cmd_vel`` (``geometry_msgs/msg/Twist``, the driver's senses: linear.x
forward, linear.y left, linear.z up, angular.z counter-clockwise, in [-1, 1]; zero for hover),
``/mocap/pose`` (``geometry_msgs/msg/PoseStamped`` in frame ``world``) and, when the log has video,
``/ardrone/video`` (``foxglove_msgs/msg/CompressedVideo``, H.264 as recorded).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from ardrone_proto.constants import ArdroneState
from groundstation.errors import UserError
from groundstation.flightlog import (
    VIDEO_CHANNEL,
    decode_compressed_video,
    read_flight_log,
    read_flight_log_info,
    read_raw_messages,
)

# --- CSV ---------------------------------------------------------------------------------------

_SUFFIX_UNITS = (
    ("_percent", "%"),
    ("_radps", "rad/s"),
    ("_mps", "m/s"),
    ("_rad", "rad"),
    ("_m", "m"),
    ("_s", "s"),
    ("_ns", "ns"),
)
_FIELD_UNITS: Mapping[str, str] = {
    # PCMD set-points and controller outputs: fractions of the configured maxima (tilt, climb, yaw rate).
    "pitch": "fraction of euler_angle_max",
    "roll": "fraction of euler_angle_max",
    "gaz": "fraction of control_vz_max",
    "yaw": "fraction of control_yaw",
    "flag": "0 hover / 1 progressive",
    "dx_ref": "m",
    "dy_ref": "m",
    "vx_ref": "m/s",
    "vy_ref": "m/s",
    "vx_plan": "m/s",
    "vy_plan": "m/s",
    "wind_x": "m/s",
    "wind_y": "m/s",
    "t": "s",
    "t_rx": "s",
    "qx": "quaternion",
    "qy": "quaternion",
    "qz": "quaternion",
    "qw": "quaternion",
    "p": "rad/s",
    "q": "rad/s",
    "r": "rad/s",
    "sequence": "count",
    "state": "bitmask",
    "flight_state": "CTRL_STATES code",
    "target_index": "index",
    "segment_index": "index",
    "nis_pos": "1 (chi-square, 2 dof)",
    "nis_vel": "1 (chi-square, 2 dof)",
}
_COUNT_FIELDS = ("rejected_pos", "rejected_vel", "mocap_dropouts", "reacquisitions")


def column_unit(column: str) -> str:
    """The unit of a flattened numeric column (``filter.x.3`` -> ``state units``)."""
    leaf = column.rsplit(".", 1)[-1]
    if column.startswith("filter.x."):
        return "state units"
    if column.startswith("filter.P_upper."):
        return "state units squared"
    if column.startswith("filter.innovation_"):
        return "m" if "pos" in column else "m/s"
    name = column.rsplit(".", 1)[-1] if not leaf.isdigit() else column.split(".")[-2]
    if name in _FIELD_UNITS:
        return _FIELD_UNITS[name]
    if name in _COUNT_FIELDS or column.startswith(("navdata_", "at_", "config")):
        return "count"
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    raise ValueError(f"column {column!r}: no unit known")


def flatten(payload: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts (and lists) to dotted keys: ``{"a": {"b": 1}, "c": [2, 3]}`` ->
    ``{"a.b": 1, "c.0": 2, "c.1": 3}``."""
    out: dict[str, Any] = {}
    for key, value in payload.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple) and value:
            out.update(flatten({str(i): v for i, v in enumerate(value)}, name + "."))
        else:
            out[name] = value
    return out


def csv_cell(value: Any) -> str:
    """CSV text of a flattened value: empty for null, JSON spelling for booleans and numbers."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, Mapping | list | tuple):  # only empty ones reach here
        return json.dumps(value)
    return str(value)


def message_kind(channel: str, payload: Mapping[str, Any]) -> str:
    """The CSV file stem of a message: its channel, and for ``/commands`` the kind (pcmd / at)."""
    stem = channel.strip("/").replace("/", "_") or "root"
    if channel == "/commands":
        return f"{stem}_at" if "raw" in payload else f"{stem}_pcmd"
    return stem


_STATE_BITS = tuple((flag.name or str(int(flag)), int(flag)) for flag in ArdroneState)


def _row(channel: str, payload: Mapping[str, Any], filter_internals: bool) -> dict[str, Any]:
    body = dict(payload)
    if channel == "/navdata" or channel.startswith("/navdata/"):
        body.pop("raw_b64", None)  # the raw datagram stays in the log (replay reads it)
        state = body.get("state")
        if isinstance(state, int):
            for name, bit in _STATE_BITS:
                body[f"state.{name}"] = 1 if state & bit else 0
    if not filter_internals:
        body.pop("filter", None)
    return flatten(body)


def _header(column: str, sample: Any) -> str:
    if column.startswith("state.") and column[6:].isupper():
        return f"{column} [0/1]"
    if isinstance(sample, bool) or not isinstance(sample, int | float):
        return column
    return f"{column} [{column_unit(column)}]"


def export_csv(path: str | Path, out_dir: str | Path, *, filter_internals: bool = False) -> list[Path]:
    """Write one CSV per message kind of the log into ``out_dir``; returns the files written.

    Columns: ``time_s [s]`` then the flattened payload keys in order of first appearance (a column's
    unit from its first non-null value's type). Two passes over the log keep memory flat.
    """
    columns: dict[str, dict[str, Any]] = {}
    for channel, _, payload in read_flight_log(path):
        cols = columns.setdefault(message_kind(channel, payload), {})
        for key, value in _row(channel, payload, filter_internals).items():
            if cols.get(key) is None:
                cols[key] = value
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, IO[str]] = {}
    writers: dict[str, Any] = {}
    written: list[Path] = []
    try:
        for kind, cols in columns.items():
            target = out / f"{kind}.csv"
            handle = open(target, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed below)
            files[kind] = handle
            writer = csv.writer(handle)
            writer.writerow(["time_s [s]", *(_header(k, v) for k, v in cols.items())])
            writers[kind] = writer
            written.append(target)
        for channel, t, payload in read_flight_log(path):
            kind = message_kind(channel, payload)
            flat = _row(channel, payload, filter_internals)
            writers[kind].writerow([repr(t), *(csv_cell(flat.get(k)) for k in columns[kind])])
    finally:
        for opened in files.values():
            opened.close()
    return written


# --- ROS 2 bag ---------------------------------------------------------------------------------

# ardrone_autonomy's Navdata message (its msg/Navdata.msg field list) and foxglove_msgs' video frame.
NAVDATA_MSGDEF = """std_msgs/Header header
float32 batteryPercent
uint32 state
int32 magX
int32 magY
int32 magZ
int32 pressure
int32 temp
float32 wind_speed
float32 wind_angle
float32 wind_comp_angle
float32 rotX
float32 rotY
float32 rotZ
int32 altd
float32 vx
float32 vy
float32 vz
float32 ax
float32 ay
float32 az
uint8 motor1
uint8 motor2
uint8 motor3
uint8 motor4
uint32 tags_count
uint32[] tags_type
uint32[] tags_xc
uint32[] tags_yc
uint32[] tags_width
uint32[] tags_height
float32[] tags_orientation
float32[] tags_distance
float32 tm
"""
VIDEO_MSGDEF = """builtin_interfaces/Time timestamp
string frame_id
uint8[] data
string format
"""
NAVDATA_TYPE = "ardrone_autonomy/msg/Navdata"
VIDEO_TYPE = "foxglove_msgs/msg/CompressedVideo"


def _nan0(value: Any) -> float:
    return float(value) if value is not None and math.isfinite(float(value)) else 0.0


def export_rosbag2(path: str | Path, out_dir: str | Path) -> dict[str, int]:
    """Write the log as a ROS 2 bag (sqlite3 storage, CDR) into the new directory ``out_dir``.

    Returns the message count per topic. ``out_dir`` must not exist (rosbags creates it).
    """
    import numpy as np
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    out = Path(out_dir)
    if out.exists():
        raise UserError(f"--rosbag2: {out} exists; expected a new directory")
    info = read_flight_log_info(path)
    origin = info.start_unix_ns
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(NAVDATA_MSGDEF, NAVDATA_TYPE))
    types.update(get_types_from_msg(VIDEO_MSGDEF, VIDEO_TYPE))
    store.register(types)
    header_t = store.types["std_msgs/msg/Header"]
    time_t = store.types["builtin_interfaces/msg/Time"]
    navdata_t = store.types[NAVDATA_TYPE]
    twist_t = store.types["geometry_msgs/msg/Twist"]
    vector3_t = store.types["geometry_msgs/msg/Vector3"]
    pose_stamped_t = store.types["geometry_msgs/msg/PoseStamped"]
    pose_t = store.types["geometry_msgs/msg/Pose"]
    point_t = store.types["geometry_msgs/msg/Point"]
    quaternion_t = store.types["geometry_msgs/msg/Quaternion"]
    video_t = store.types[VIDEO_TYPE]
    u32: Any = np.array([], dtype=np.uint32)
    f32: Any = np.array([], dtype=np.float32)

    def stamp(ns: int) -> Any:
        return time_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    counts: dict[str, int] = {}
    with Writer(out, version=8) as writer:
        conns: dict[str, Any] = {}

        def write(topic: str, msgtype: str, msg: Any, ns: int) -> None:
            conn = conns.get(topic)
            if conn is None:
                conn = conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conn, ns, store.serialize_cdr(msg, msgtype))
            counts[topic] = counts.get(topic, 0) + 1

        for channel, t, payload in read_flight_log(path):
            ns = origin + round(t * 1e9)
            if channel == "/navdata":
                deg = 180.0 / math.pi
                msg = navdata_t(
                    header=header_t(stamp=stamp(ns), frame_id="ardrone_base_link"),
                    batteryPercent=_nan0(payload.get("battery_percent")),
                    state=int(payload.get("flight_state") or 0),
                    magX=0, magY=0, magZ=0, pressure=0, temp=0,
                    wind_speed=0.0, wind_angle=0.0, wind_comp_angle=0.0,
                    rotX=_nan0(payload.get("phi_rad")) * deg,
                    rotY=_nan0(payload.get("theta_rad")) * deg,
                    rotZ=_nan0(payload.get("psi_rad")) * deg,
                    altd=round(_nan0(payload.get("altitude_m")) * 1000.0),
                    vx=_nan0(payload.get("vx_mps")) * 1000.0,
                    vy=_nan0(payload.get("vy_mps")) * 1000.0,
                    vz=_nan0(payload.get("vz_mps")) * 1000.0,
                    ax=0.0, ay=0.0, az=0.0,
                    motor1=0, motor2=0, motor3=0, motor4=0,
                    tags_count=0, tags_type=u32, tags_xc=u32, tags_yc=u32, tags_width=u32, tags_height=u32,
                    tags_orientation=f32, tags_distance=f32,
                    tm=t * 1e6,  # microseconds, as the driver's tm
                )  # fmt: skip
                write("/ardrone/navdata", NAVDATA_TYPE, msg, ns)
            elif channel == "/commands" and "pitch" in payload:
                hover = int(payload["flag"]) == 0
                lin = vector3_t(
                    x=0.0 if hover else -float(payload["pitch"]),  # pitch < 0 flies forward
                    y=0.0 if hover else float(payload["roll"]),  # logged in world senses: > 0 to the left
                    z=float(payload["gaz"]),
                )
                ang = vector3_t(x=0.0, y=0.0, z=float(payload["yaw"]))
                write("/cmd_vel", "geometry_msgs/msg/Twist", twist_t(linear=lin, angular=ang), ns)
            elif (channel == "/mocap" or channel.startswith("/mocap/")) and payload.get("valid"):
                topic = "/mocap/pose" if channel == "/mocap" else f"/mocap/{channel[7:]}/pose"
                pose = pose_t(
                    position=point_t(
                        x=float(payload["x_m"]), y=float(payload["y_m"]), z=float(payload["z_m"])
                    ),
                    orientation=quaternion_t(
                        x=float(payload["qx"]),
                        y=float(payload["qy"]),
                        z=float(payload["qz"]),
                        w=float(payload["qw"]),
                    ),
                )
                msg = pose_stamped_t(header=header_t(stamp=stamp(ns), frame_id="world"), pose=pose)
                write(topic, "geometry_msgs/msg/PoseStamped", msg, ns)
        for raw in _video_messages(path):
            stamp_ns, frame_id, data, fmt = decode_compressed_video(raw.data)
            msg = video_t(
                timestamp=stamp(stamp_ns),
                frame_id=frame_id,
                data=np.frombuffer(data, dtype=np.uint8),
                format=fmt,
            )
            write("/ardrone/video", VIDEO_TYPE, msg, raw.log_time_ns)
    return counts


def _video_messages(path: str | Path) -> Iterator[Any]:
    for raw in read_raw_messages(path):
        if raw.topic == VIDEO_CHANNEL and raw.schema == "foxglove.CompressedVideo":
            yield raw
