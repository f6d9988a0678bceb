"""What a flight writes and streams: the MCAP log (with what replay needs) and the live Foxglove view.

Used by ``groundstation fly``: :func:`add_foxglove_arguments` adds ``--foxglove [--foxglove-port N]``,
:func:`open_flight_log` opens the log with its metadata (UTC start, project version, mission,
profile, models, seed, backend) and the attachments replay reads back (the mission, the controller
profile and the design model as they were flown), :func:`flight_sink` assembles the runner's sink.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from groundstation.errors import UserError
from groundstation.observers import RecordHub, RecordSink

if TYPE_CHECKING:  # imported where used: `fly --help` must not import the MCAP writer
    from groundstation.flightlog import FlightLogWriter
    from groundstation.foxglove_live import FoxgloveLive
    from groundstation.mission import Mission

logger = logging.getLogger(__name__)

CONTROLLER_ATTACHMENT = "controller.yaml"
DESIGN_MODEL_ATTACHMENT = "design_model.yaml"


def add_foxglove_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="stream the flight live to Foxglove (WebSocket server on 127.0.0.1, see --foxglove-port)",
    )
    from groundstation.commands._args import port

    parser.add_argument(
        "--foxglove-port",
        type=port,
        default=8765,
        metavar="PORT",
        help="port of the --foxglove server (default 8765)",
    )


def _read(path: Path | None) -> str | None:
    if path is None:
        return None
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError:
        return None


def open_flight_log(
    path: Path,
    mission_text: str,
    *,
    mission: Mission,
    profile_name: str,
    profile_path: Path | None,
    design_model_path: Path | None,
    backend: str,
    seed: int,
    plant: str,
    plant_file: Path | None,
    extra: Mapping[str, Any] | None = None,
    compression: str = "none",
) -> FlightLogWriter:
    """The flight's MCAP log (chunks compressed as ``compression``: none, zstd or lz4); an
    unwritable path is the user's mistake (``--log``)."""
    from groundstation.flightlog import FlightLogWriter, flight_metadata

    metadata = flight_metadata(
        mission=mission.name,
        mission_path=str(mission.source) if mission.source is not None else None,
        profile=profile_name,
        profile_path=str(profile_path) if profile_path is not None else None,
        design_model=str(design_model_path) if design_model_path is not None else None,
        plant_model=plant,
        plant_model_file=str(plant_file) if plant_file is not None else None,
        seed=seed,
        backend=backend,
        **dict(extra or {}),
    )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        log = FlightLogWriter(path, mission_text, metadata=metadata, mission=mission, compression=compression)
    except OSError as exc:
        raise UserError(f"--log: cannot write {path} ({exc.strerror or exc})") from None
    for name, text in (
        (CONTROLLER_ATTACHMENT, _read(profile_path)),
        (DESIGN_MODEL_ATTACHMENT, _read(design_model_path)),
    ):
        if text is not None:
            log.attach(name, text)
    return log


def start_live(
    args: argparse.Namespace, mission: Mission | None, start_unix_ns: int | None
) -> FoxgloveLive | None:
    """The ``--foxglove`` server, or None without the flag."""
    if not getattr(args, "foxglove", False):
        return None
    from groundstation.foxglove_live import FoxgloveLive

    live = FoxgloveLive(port=args.foxglove_port, mission=mission, start_unix_ns=start_unix_ns)
    print(f"foxglove: streaming on {live.url} (Foxglove: Open connection)", file=sys.stderr, flush=True)
    return live


def flight_sink(
    log: FlightLogWriter | None, live: FoxgloveLive | None, *, real_time: bool = False
) -> tuple[RecordSink | None, RecordHub]:
    """The runner's sink and the hub that closes everything.

    On a real-time backend the log is written off the tick: the tick appends the record to a
    bounded queue and the writer's thread encodes and writes it (a chunk flush never delays a tick).
    In lockstep there is no tick deadline, so the log is written in line (no thread hand-off cost).
    The live stream is always behind its own drop-oldest queue.
    """
    from groundstation.foxglove_live import live_sink
    from groundstation.observers import QueuedSink

    hub = RecordHub()
    if log is not None:
        # Large enough never to drop at a flight's few hundred records per second.
        hub.add(QueuedSink(log, maxlen=1 << 17, name="flight-log") if real_time else log)
    if live is not None:
        hub.add(live_sink(live))
    if not hub.sinks:
        return None, hub
    return (hub.sinks[0] if len(hub.sinks) == 1 else hub), hub


def close_sinks(hub: RecordHub) -> None:
    """Close every sink (queues drain first); say on stderr when a queue had to drop records."""
    from groundstation.observers import QueuedSink

    hub.close()
    for sink in hub.sinks:
        if isinstance(sink, QueuedSink) and sink.dropped:
            print(f"warning: {sink.dropped} records dropped by {sink.target!r} (too slow)", file=sys.stderr)


def foxglove_layout_path() -> Path:
    """The shipped Foxglove layout (3D scene, position / speed / command plots, log, video, events):
    Foxglove -> Layouts -> Import from file."""
    from importlib.resources import files

    return Path(str(files("groundstation") / "foxglove" / "layout.json"))
