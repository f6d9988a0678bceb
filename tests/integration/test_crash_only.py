"""Crash-only runner (issue 18): an exception injected into each stage of the tick, mid-mission.

Each test flies the shipped ``square_short`` mission in the lockstep backend, makes one stage raise
from a known simulated time on (the estimator, the supervisor, the controller, the link, the log
sink) and asserts what the wire and the report show: hover (PCMD flag 0) and REF land right after
the failure, never a progressive PCMD again, the drone on the ground at the end, the report's
``crash`` naming the stage with its traceback, a ``CRASH`` failsafe entry, and the traceback in the
flight log's ``/events`` (unless the sink itself is the part that failed).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

from ardrone_proto.at import Pcmd, Ref, decode_datagram
from ardrone_proto.link import Channel, DroneLink
from groundstation.backends import LockstepBackend, SimOptions
from groundstation.control.controller import ControllerProfile, TrajectoryController
from groundstation.estimation import Estimator
from groundstation.flightlog import FlightLogWriter, read_flight_log
from groundstation.mission import load_mission
from groundstation.runner import FlightRunner
from groundstation.safety import Supervisor
from sim_backend.models.common import TruthState
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

MISSION_FILE = shipped_file("missions", "square_short")
FAULT_AT_S = 8.0  # mid-mission (the mission phase starts at about 3 s)
REACT_S = 0.03 + 0.03 + 0.005  # the next control tick, then the next AT datagram


class Injected(RuntimeError):
    pass


class RecordingBackend(LockstepBackend):
    def __init__(self) -> None:
        super().__init__(SimOptions())
        self.at: list[tuple[float, bytes]] = []
        self.last_truth: TruthState | None = None

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        if channel == "at":
            self.at.append((now, data))
        super().send(channel, data, now)

    def close(self) -> None:
        if self._emulator is not None:
            self.last_truth = self._emulator.truth()
        super().close()


class FailingSink:
    """A log sink that works until ``clock() >= FAULT_AT_S``, then raises on every record."""

    def __init__(self, inner: FlightLogWriter, clock: Callable[[], float]) -> None:
        self.inner, self.clock = inner, clock

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        if now >= FAULT_AT_S:
            raise Injected("disk on fire")
        self.inner.log(channel, now, payload)


STAGES: dict[str, tuple[type, str]] = {
    "estimator": (Estimator, "step"),
    "supervisor": (Supervisor, "update"),
    "controller": (TrajectoryController, "step"),
    "link": (DroneLink, "datagrams_to_send"),
}


def _commands(at: list[tuple[float, bytes]]) -> list[tuple[float, object]]:
    return [(t, sc.command) for t, data in at for sc in decode_datagram(data).commands]


def _fly(tmp_path: Path, stage: str, monkeypatch: pytest.MonkeyPatch) -> tuple[dict[str, Any], Any, Path]:
    mission = load_mission(MISSION_FILE)
    backend = RecordingBackend()
    log_path = tmp_path / "flight.mcap"
    if stage in STAGES:
        cls, name = STAGES[stage]
        original = getattr(cls, name)
        state = {"raised": False}

        def failing(self: Any, *args: Any, **kwargs: Any) -> Any:
            # Raise once the clock passes the fault time, then behave: the runner must not call a
            # failed stage again, and a stage that "recovers" must not resume the mission.
            if backend.clock.now() >= FAULT_AT_S and not state["raised"]:
                state["raised"] = True
                raise Injected(f"{stage} exploded")
            return original(self, *args, **kwargs)

        monkeypatch.setattr(cls, name, failing)
    with FlightLogWriter(log_path, MISSION_FILE.read_text(encoding="utf-8")) as writer:
        sink: Any = FailingSink(writer, backend.clock.now) if stage == "log sink" else writer
        runner = FlightRunner(
            mission,
            ControllerProfile(name="crash-tests"),
            load_simplified_params(mission.design_model_path()),
            backend,
            log=sink,
        )
        report = runner.run()
    return report, backend, log_path


@pytest.mark.timeout(300)
@pytest.mark.parametrize("stage", [*STAGES, "log sink"])
def test_an_exception_in_a_stage_lands_and_is_reported(
    tmp_path: Path, stage: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    report, backend, log_path = _fly(tmp_path, stage, monkeypatch)

    crash = report["crash"]
    assert crash is not None and crash["stage"] == stage, crash
    assert "Injected" in crash["error"] and "Traceback" in crash["traceback"]
    assert report["completed"] is False
    assert report["failsafe"]["action"] == "CRASH"  # the first (old) key names it
    assert report["failsafe_actions"][0]["action"] == "CRASH"
    t_crash = crash["time_s"]
    assert FAULT_AT_S <= t_crash < FAULT_AT_S + 0.1

    commands = _commands(backend.at)
    after = [(t, c) for t, c in commands if t >= t_crash]
    # Hover and land go out in the next AT datagram; never a progressive command again.
    first_hover = next(t for t, c in after if isinstance(c, Pcmd) and c.flag == 0)
    first_land = next(t for t, c in after if isinstance(c, Ref) and not c.takeoff and not c.emergency)
    assert first_hover - t_crash <= REACT_S and first_land - t_crash <= REACT_S
    assert not [t for t, c in after if isinstance(c, Pcmd) and c.flag != 0]
    assert not [t for t, c in after if isinstance(c, Ref) and c.emergency]
    # The drone is down at the end, and the runner saw it land.
    assert backend.last_truth is not None and backend.last_truth.z_m < 0.05
    assert any(e["source"] == "crash" and e["kind"] == "landed" for e in report["events"])

    logged = [p for channel, _, p in read_flight_log(log_path) if channel == "/events"]
    crash_events = [e for e in logged if e["source"] == "crash" and e["kind"] == stage]
    if stage == "log sink":
        assert not crash_events  # the sink that failed cannot hold its own failure: the report does
        assert any(e["source"] == "crash" and e["kind"] == stage for e in report["events"])
    else:
        assert crash_events and "Traceback" in crash_events[0]["detail"]


@pytest.mark.timeout(300)
def test_an_exception_before_take_off_sends_no_take_off(monkeypatch: pytest.MonkeyPatch) -> None:
    original = Supervisor.takeoff_allowed

    def failing(self: Supervisor, *args: Any, **kwargs: Any) -> Any:
        raise Injected("gate exploded")

    monkeypatch.setattr(Supervisor, "takeoff_allowed", failing)
    mission = load_mission(MISSION_FILE)
    backend = RecordingBackend()
    runner = FlightRunner(
        mission,
        ControllerProfile(name="crash-tests"),
        load_simplified_params(mission.design_model_path()),
        backend,
    )
    report = runner.run()
    assert original is not failing
    assert report["crash"]["stage"] == "supervisor"
    assert not [c for _, c in _commands(backend.at) if isinstance(c, Ref) and c.takeoff]
