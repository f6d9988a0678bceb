"""Replay a flight log through the flight stack: a regression tool for controller changes.

The log records what every loop iteration of the runner consumed: each navdata datagram (raw, with
its receive time), each mocap pose (every field, with its receive time) and each control tick's
time. :class:`ReplayBackend` hands exactly those back to an unmodified :class:`FlightRunner` on a
simulated clock, so the link, the estimator, the supervisor, the FSM and the controller run the
same code as in flight; nothing is sent anywhere. With the profile of the log (the attachment
``controller.yaml``) a replay of a lockstep log reproduces the logged commands bit for bit; with
another profile (``--controller``) :func:`compare` says where the outputs part.

Wake-ups: a lockstep runner wakes when data arrives or at its deadline; the replay does the same
(exact). A real-time log's ticks came a little after their deadlines; the replay wakes at the
recorded tick times instead (never at a deadline just before one), so the jitter is reproduced too.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from ardrone_proto.constants import AT_PORT, NAVDATA_PORT
from groundstation.backends import Received
from groundstation.clock import Clock, SimClock
from groundstation.errors import UserError
from groundstation.flight_outputs import CONTROLLER_ATTACHMENT, DESIGN_MODEL_ATTACHMENT
from groundstation.flightlog import MISSION_ATTACHMENT, encode_payload, read_flight_log, read_flight_log_info
from groundstation.mocap import MocapConfig, Pose

COMPARED = ("/commands", "/references", "/estimate", "/fsm", "/tick")
"""Channels whose replayed messages are compared with the logged ones, in order."""
_LOOPBACK = "127.0.0.1"


class ReplayExhausted(Exception):
    """The log has nothing more to feed and the replayed flight has not ended."""


@dataclasses.dataclass
class _Wake:
    t: float
    navdata: list[bytes] = dataclasses.field(default_factory=list)
    poses: list[Pose] = dataclasses.field(default_factory=list)
    tick: bool = False


def _f(value: Any) -> float:
    return math.nan if value is None else float(value)


def _pose(payload: Mapping[str, Any]) -> Pose:
    source = payload.get("source_time_s")
    return Pose(
        t_rx=_f(payload["t_rx"]),
        x_m=_f(payload["x_m"]),
        y_m=_f(payload["y_m"]),
        z_m=_f(payload["z_m"]),
        qx=_f(payload["qx"]),
        qy=_f(payload["qy"]),
        qz=_f(payload["qz"]),
        qw=_f(payload["qw"]),
        valid=bool(payload["valid"]),
        source_time_s=None if source is None else float(source),
    )


def wakes_from_log(messages: Iterable[tuple[str, float, Mapping[str, Any]]]) -> list[_Wake]:
    """The loop iterations the log records: navdata / mocap batches and ticks, by exact time."""
    by_time: dict[float, _Wake] = {}
    for channel, _, payload in messages:
        if channel == "/navdata":
            raw = payload.get("raw_b64")
            if not raw:
                raise UserError("the log's /navdata has no raw datagrams (a log from before replay support)")
            wake = by_time.setdefault(payload["t_s"], _Wake(payload["t_s"]))
            wake.navdata.append(base64.b64decode(raw))
        elif channel == "/mocap":
            wake = by_time.setdefault(payload["t_s"], _Wake(payload["t_s"]))
            wake.poses.append(_pose(payload))
        elif channel == "/tick":
            by_time.setdefault(payload["t_s"], _Wake(payload["t_s"])).tick = True
    return [by_time[t] for t in sorted(by_time)]


class ReplayBackend:
    """A :class:`groundstation.backends.Backend` that plays recorded inputs back on a simulated clock."""

    name = "replay"

    def __init__(self, wakes: Sequence[_Wake], *, real_time_log: bool = False, tail_s: float = 1.0) -> None:
        self._clock = SimClock()
        self.clock: Clock = self._clock
        self.drone_ip = _LOOPBACK
        self.navdata_port = NAVDATA_PORT
        self.at_port = AT_PORT
        self.mocap_config = MocapConfig()
        self._wakes = list(wakes)
        self._times = [w.t for w in self._wakes]
        self._i = 0
        self._real_time = real_time_log
        self._end = (self._times[-1] if self._times else 0.0) + tail_s
        self.sent = 0

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def send(self, channel: Literal["at", "navdata"], data: bytes, now: float) -> None:
        self.sent += 1  # the drone is the log: nothing goes anywhere

    def truth(self) -> None:
        return None

    def wait(self, until: float) -> Received:
        clock = self._clock
        if self._i >= len(self._wakes):
            if until > self._end:
                raise ReplayExhausted(f"the log ends at {self._end:.3f} s and the replayed flight has not")
            clock.sleep_until(until)
            return Received()
        wake = self._wakes[self._i]
        if until < wake.t and not (self._real_time and wake.tick):
            clock.sleep_until(until)  # a deadline before the next recorded input, as in lockstep
            return Received()
        self._i += 1
        clock.sleep_until(wake.t)
        source = (self.drone_ip, self.navdata_port)
        return Received(navdata=[(data, source) for data in wake.navdata], poses=list(wake.poses))


class _Collector:
    def __init__(self) -> None:
        self.records: list[tuple[str, float, dict[str, Any]]] = []

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        # Normalised as the log stores it (JSON: NaN -> null, tuples -> lists) for an exact comparison.
        self.records.append((channel, now, json.loads(encode_payload(payload))))


@dataclasses.dataclass(frozen=True)
class ChannelDiff:
    """How one channel's replayed messages compare with the logged ones."""

    channel: str
    logged: int
    replayed: int
    identical: int
    first_difference: dict[str, Any] | None
    max_abs_difference: dict[str, float]

    @property
    def same(self) -> bool:
        return self.logged == self.replayed == self.identical


def _numeric_diff(a: Any, b: Any, prefix: str, out: dict[str, float]) -> None:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for k in a.keys() & b.keys():
            _numeric_diff(a[k], b[k], f"{prefix}{k}.", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _numeric_diff(x, y, f"{prefix}{i}.", out)
    elif isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        key = prefix.rstrip(".")
        out[key] = max(out.get(key, 0.0), abs(float(a) - float(b)))


def compare(
    logged: Sequence[tuple[str, float, dict[str, Any]]], replayed: Sequence[tuple[str, float, dict[str, Any]]]
) -> list[ChannelDiff]:
    """Per channel of :data:`COMPARED`: counts, identical messages (same time, same payload), the
    first difference and the largest absolute difference of every numeric field."""
    diffs = []
    for channel in COMPARED:
        a = [(t, p) for c, t, p in logged if c == channel]
        b = [(t, p) for c, t, p in replayed if c == channel]
        identical = 0
        first: dict[str, Any] | None = None
        worst: dict[str, float] = {}
        for i, ((ta, pa), (tb, pb)) in enumerate(zip(a, b, strict=False)):
            if pa == pb and abs(ta - tb) < 1e-9:
                identical += 1
                continue
            _numeric_diff(pa, pb, "", worst)
            if first is None:
                first = {"index": i, "logged_time_s": ta, "replayed_time_s": tb, "logged": pa, "replayed": pb}
        if first is None and len(a) != len(b):
            i = min(len(a), len(b))
            first = {
                "index": i,
                "logged": a[i][1] if i < len(a) else None,
                "replayed": b[i][1] if i < len(b) else None,
            }
        diffs.append(
            ChannelDiff(channel, len(a), len(b), identical, first, {k: v for k, v in worst.items() if v > 0})
        )
    return diffs


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    diffs: list[ChannelDiff]
    report: dict[str, Any] | None
    exhausted: str | None
    profile: str

    @property
    def identical(self) -> bool:
        return self.exhausted is None and all(d.same for d in self.diffs)


def replay(log_path: str | Path, controller: str | None = None) -> ReplayResult:
    """Replay ``log_path`` with the logged controller profile, or ``controller`` (name or path)."""
    from groundstation.commands.fly import load_profile
    from groundstation.control.controller import ControllerProfile
    from groundstation.mission import load_mission
    from groundstation.runner import FlightRunner, RunnerOptions
    from sim_backend.configfile import load_config
    from sim_backend.models.simplified import load_simplified_params

    info = read_flight_log_info(log_path)
    texts = info.attachments
    for name in (MISSION_ATTACHMENT, DESIGN_MODEL_ATTACHMENT):
        if name not in texts:
            raise UserError(
                f"{log_path}: the log has no {name} attachment (a log from before replay support)"
            )
    if controller is None and CONTROLLER_ATTACHMENT not in texts:
        raise UserError(f"{log_path}: the log has no {CONTROLLER_ATTACHMENT}; name one with --controller")
    logged = list(read_flight_log(log_path))
    wakes = wakes_from_log(logged)
    if not wakes:
        raise UserError(f"{log_path}: no navdata, mocap or tick records to replay")
    with tempfile.TemporaryDirectory(prefix="gs-replay-") as tmp:
        mission_file = Path(tmp) / "mission.yaml"
        mission_file.write_text(texts[MISSION_ATTACHMENT], encoding="utf-8")
        mission = load_mission(mission_file)
        if mission.kind != "mission":
            raise UserError(f"{log_path}: replay flies missions, not a {mission.kind}")
        design_file = Path(tmp) / "design_model.yaml"
        design_file.write_text(texts[DESIGN_MODEL_ATTACHMENT], encoding="utf-8")
        design = load_simplified_params(design_file)
        if controller is None:
            profile_file = Path(tmp) / "controller.yaml"
            profile_file.write_text(texts[CONTROLLER_ATTACHMENT], encoding="utf-8")
            profile = load_config(profile_file, ControllerProfile)
        else:
            profile = load_profile(controller)
    mode = info.metadata.get("navdata_mode", "demo")
    simulated = info.metadata.get("backend") in ("lockstep", "model", None)
    backend = ReplayBackend(wakes, real_time_log=not simulated)
    sink = _Collector()
    runner = FlightRunner(
        mission,
        profile,
        design,
        backend,
        log=sink,
        options=RunnerOptions(navdata_mode="full" if mode == "full" else "demo"),
    )
    exhausted: str | None = None
    report: dict[str, Any] | None = None
    try:
        report = runner.run()
    except ReplayExhausted as exc:
        exhausted = str(exc)
    return ReplayResult(compare(logged, sink.records), report, exhausted, profile.name)
