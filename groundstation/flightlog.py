"""Flight log: one MCAP file per flight, JSON messages on JSON-schema channels (Foxglove opens it).

Channels (``CHANNELS``): ``/navdata``, ``/mocap`` (and ``/mocap/<body>``), ``/estimate``,
``/references``, ``/commands`` (with the raw AT strings), ``/fsm`` (transitions), ``/events``
(warnings, failsafes), ``/link`` (counters), ``/operator`` (console state). ``log_time`` is the
caller's ``now`` in integer nanoseconds, kept monotonic (a ``now`` older than the previous one is
logged at the previous time; the value given is kept as ``publish_time``). The mission YAML is
stored as the attachment ``mission.yaml``; free-form metadata as the metadata record ``groundstation``.

A log stays readable whatever ends the flight: the writer is a context manager that records an
exception as an ``/events`` message and finishes the file, and it flushes a complete chunk at least
every ``flush_interval_s`` of log time, so even a killed process leaves every flushed message
readable (the reader stops cleanly at a truncated tail).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from groundstation.errors import UserError

MCAP_MAGIC = b"\x89MCAP0\r\n"
MISSION_ATTACHMENT = "mission.yaml"
METADATA_NAME = "groundstation"
PROFILE = ""  # no ROS profile: plain JSON messages
_NS_PER_S = 1_000_000_000


def _schema(title: str, properties: Mapping[str, str]) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": {name: {"type": tp} for name, tp in properties.items()},
        "additionalProperties": True,  # payloads may carry more than the documented fields
    }


_NUM = "number"
_STR = "string"
_INT = "integer"
_BOOL = "boolean"
_OBJ = "object"

CHANNEL_SCHEMAS: Mapping[str, dict[str, Any]] = {
    "/navdata": _schema(
        "groundstation.Navdata",
        {
            "sequence": _INT,
            "state": _INT,
            "flight_state": _INT,
            "battery_percent": _NUM,
            "altitude_m": _NUM,
            "theta_rad": _NUM,
            "phi_rad": _NUM,
            "psi_rad": _NUM,
            "vx_mps": _NUM,
            "vy_mps": _NUM,
            "vz_mps": _NUM,
        },
    ),
    "/mocap": _schema(
        "groundstation.Pose",
        {
            "t_rx": _NUM,
            "x_m": _NUM,
            "y_m": _NUM,
            "z_m": _NUM,
            "qx": _NUM,
            "qy": _NUM,
            "qz": _NUM,
            "qw": _NUM,
            "valid": _BOOL,
        },
    ),
    "/estimate": _schema(
        "groundstation.Estimate",
        {"x_m": _NUM, "y_m": _NUM, "z_m": _NUM, "vx_mps": _NUM, "vy_mps": _NUM, "yaw_rad": _NUM},
    ),
    "/references": _schema(
        "groundstation.References", {"x_m": _NUM, "y_m": _NUM, "vx_mps": _NUM, "vy_mps": _NUM}
    ),
    "/commands": _schema(
        "groundstation.Commands",
        {"roll": _NUM, "pitch": _NUM, "gaz": _NUM, "yaw": _NUM, "flag": _INT, "at": _STR},
    ),
    "/fsm": _schema("groundstation.FsmTransition", {"from": _STR, "to": _STR, "reason": _STR}),
    "/events": _schema("groundstation.Event", {"level": _STR, "action": _STR, "reason": _STR}),
    "/link": _schema("groundstation.LinkCounters", {"counters": _OBJ}),
    # The operator console's view of the tick (mode, sticks, dead-man, truth), 25 Hz with a console.
    "/operator": _schema("groundstation.Operator", {"mode": _STR, "phase": _STR, "deadman": _BOOL}),
}
CHANNELS: tuple[str, ...] = tuple(CHANNEL_SCHEMAS)


class FlightLogError(UserError):
    """A file that is not a readable MCAP flight log (exit code 2 in the CLI)."""


def _base_channel(channel: str) -> str:
    """The documented channel a topic belongs to (``/mocap/drone1`` -> ``/mocap``)."""
    for name in CHANNELS:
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


class FlightLogWriter:
    """Writes one flight's MCAP log. Use as a context manager, or call :meth:`close`."""

    def __init__(
        self,
        path: str | Path,
        mission_yaml_text: str | None = None,
        *,
        metadata: Mapping[str, str] | None = None,
        flush_interval_s: float = 1.0,
    ) -> None:
        if not (math.isfinite(flush_interval_s) and flush_interval_s > 0.0):
            raise ValueError(f"flush_interval_s: must be > 0, got {flush_interval_s!r}")
        self.path = Path(path)
        self._flush_interval_ns = int(flush_interval_s * _NS_PER_S)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self._writer.start(profile=PROFILE, library="ardrone-groundstation")
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._last_ns: int | None = None
        self._last_flush_ns: int | None = None
        self._sequence = 0
        self.closed = False
        self.message_count = 0
        meta = {"format": "ardrone-groundstation flight log", "format_version": "1"}
        meta.update(metadata or {})
        self._writer.add_metadata(METADATA_NAME, {str(k): str(v) for k, v in meta.items()})
        if mission_yaml_text is not None:
            self._writer.add_attachment(
                create_time=0,
                log_time=0,
                name=MISSION_ATTACHMENT,
                media_type="application/yaml",
                data=mission_yaml_text.encode("utf-8"),
            )
        self._writer.flush()  # type: ignore[no-untyped-call]

    def _channel_id(self, channel: str) -> int:
        cid = self._channel_ids.get(channel)
        if cid is not None:
            return cid
        base = _base_channel(channel)
        sid = self._schema_ids.get(base)
        if sid is None:
            schema = CHANNEL_SCHEMAS[base]
            sid = self._writer.register_schema(
                name=str(schema["title"]), encoding="jsonschema", data=json.dumps(schema).encode("utf-8")
            )
            self._schema_ids[base] = sid
        cid = self._writer.register_channel(topic=channel, message_encoding="json", schema_id=sid)
        self._channel_ids[channel] = cid
        return cid

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        """Log ``payload`` (a JSON-able mapping) on ``channel`` at time ``now`` (seconds)."""
        if self.closed:
            raise ValueError("log: the flight log is closed")
        if not math.isfinite(now):
            raise ValueError(f"now: not finite: {now!r}")
        if not isinstance(payload, Mapping):
            raise TypeError(f"payload: expected a mapping, got {type(payload).__name__}")
        data = json.dumps(to_json_value(payload), allow_nan=False, separators=(",", ":")).encode("utf-8")
        cid = self._channel_id(channel)
        given_ns = round(now * _NS_PER_S)
        log_ns = given_ns if self._last_ns is None else max(given_ns, self._last_ns)
        self._writer.add_message(
            channel_id=cid, log_time=log_ns, data=data, publish_time=given_ns, sequence=self._sequence
        )
        self._sequence += 1
        self.message_count += 1
        self._last_ns = log_ns
        if self._last_flush_ns is None:
            self._last_flush_ns = log_ns
        elif log_ns - self._last_flush_ns >= self._flush_interval_ns:
            self.flush()

    def flush(self) -> None:
        """Finish the current chunk and flush it to the file (survives a crash after this)."""
        if self.closed:
            return
        self._writer.flush()  # type: ignore[no-untyped-call]
        self._last_flush_ns = self._last_ns

    def close(self) -> None:
        """Write the summary and close the file. Idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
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
                now = (self._last_ns or 0) / _NS_PER_S
                self.log(
                    "/events",
                    now,
                    {
                        "level": "error",
                        "action": "abort",
                        "reason": f"{exc_type.__name__ if exc_type else ''}: {exc}",
                    },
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
        raise FlightLogError(f"{path}: corrupt MCAP file ({exc})") from None
    finally:
        stream.close()


def _messages(path: str | Path, stream: IO[bytes]) -> Iterator[tuple[str, float, dict[str, Any]]]:
    channels: dict[int, str] = {}
    for record in _records(path, stream):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            topic = channels.get(record.channel_id)
            if topic is None:
                raise FlightLogError(f"{path}: message on an undeclared channel {record.channel_id}")
            try:
                payload = json.loads(record.data)
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise FlightLogError(f"{path}: {topic}: message is not JSON ({exc})") from None
            if not isinstance(payload, dict):
                raise FlightLogError(f"{path}: {topic}: message is not a JSON object")
            yield topic, record.log_time / _NS_PER_S, payload


def read_flight_log(path: str | Path) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """Messages of a flight log in file (= log time) order: ``(channel, log_time_s, payload)``.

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


def read_flight_log_info(path: str | Path) -> FlightLogInfo:
    """The mission YAML attachment, the metadata and the channel list of a flight log."""
    mission: str | None = None
    metadata: dict[str, str] = {}
    schemas: dict[int, str] = {}
    channels: dict[str, str] = {}
    complete = False
    for record in _records(path, _open_checked(path)):
        if isinstance(record, Footer):
            complete = True
        if isinstance(record, Attachment) and record.name == MISSION_ATTACHMENT:
            mission = record.data.decode("utf-8", errors="replace")
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            metadata.update(record.metadata)
        elif isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels.setdefault(record.topic, schemas.get(record.schema_id, ""))
    return FlightLogInfo(
        mission_yaml=mission, metadata=metadata, channels=tuple(channels), schemas=channels, complete=complete
    )


# --- CSV export ------------------------------------------------------------------------------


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


def channel_file_name(channel: str) -> str:
    """``/mocap/drone1`` -> ``mocap_drone1.csv``."""
    stem = channel.strip("/").replace("/", "_") or "root"
    return f"{stem}.csv"


def export_csv(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write one CSV per channel of the log into ``out_dir``; returns the files written.

    Columns: ``log_time_s`` then the flattened payload keys in order of first appearance. Two
    passes over the log keep memory flat for long flights.
    """
    import csv

    columns: dict[str, dict[str, None]] = {}
    for channel, _, payload in read_flight_log(path):
        cols = columns.setdefault(channel, {})
        for key in flatten(payload):
            cols.setdefault(key, None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, IO[str]] = {}
    writers: dict[str, Any] = {}
    written: list[Path] = []
    try:
        for channel in columns:
            target = out / channel_file_name(channel)
            handle = open(target, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed below)
            files[channel] = handle
            writer = csv.writer(handle)
            writer.writerow(["log_time_s", *columns[channel]])
            writers[channel] = writer
            written.append(target)
        for channel, t, payload in read_flight_log(path):
            flat = flatten(payload)
            writers[channel].writerow([repr(t), *(csv_cell(flat.get(k)) for k in columns[channel])])
    finally:
        for opened in files.values():
            opened.close()
    return written
