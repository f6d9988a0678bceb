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


@pytest.mark.timeout(300)
@pytest.mark.parametrize("presses", [0, 2])
def test_a_link_lost_for_good_ends_the_flight_and_says_so(presses: int) -> None:
    """The emulator "killed" mid-flight (navdata and AT lost for good, both ways): ``fly`` does
    not hover forever; after ``link_lost_end_s`` it ends with LINK_LOST_END in the report. The
    operator's presses meanwhile (land, then cut) are each listed in order, marked as sent with
    the link down, and announced as unconfirmed."""
    from groundstation.runner import OperatorInput
    from sim_backend.faults import Blackout, FaultConfig

    class DeadLinkBackend(RecordingBackend):
        def __init__(self) -> None:
            gone = FaultConfig(blackouts=(Blackout(FAULT_AT_S, 10_000.0),))
            LockstepBackend.__init__(self, SimOptions(navdata_faults=gone, at_faults=gone))
            self.at = []
            self.last_truth = None

    operator = OperatorInput()

    def press(runner: FlightRunner, now: float) -> None:
        # Presses 5 s and 6 s into the loss (the link is lost after 2 s).
        if operator.requests < presses and now >= FAULT_AT_S + 5.0 + operator.requests:
            operator.press()

    mission = load_mission(MISSION_FILE)
    runner = FlightRunner(
        mission,
        ControllerProfile(name="crash-tests"),
        load_simplified_params(mission.design_model_path()),
        DeadLinkBackend(),
        operator=operator,
        on_tick=press,
    )
    report = runner.run()
    actions = [a["action"] for a in report["failsafe_actions"]]
    assert report["completed"] is False and report["crash"] is None
    assert not any(a["link_up"] for a in report["failsafe_actions"])
    said = [e["detail"] for e in report["events"] if e["source"] == "operator"]
    if presses == 0:
        assert actions == ["LINK_LOST_END"], report["failsafe_actions"]
        end = report["failsafe_actions"][-1]
        assert end["time_s"] - FAULT_AT_S == pytest.approx(runner.options.link_lost_end_s, abs=0.5)
        assert said == []
        return
    # The first press cannot land a drone out of reach: the supervisor keeps hovering, and the
    # screen says so instead of "landing now". The second press is a motor cut, sent blind.
    assert said[0].startswith("LAND not sent: the link is lost"), said
    assert said[1].startswith("EMERGENCY_STOP sent, but the link is lost"), said
    assert actions[0] == "EMERGENCY_STOP" and report["failsafe"]["action"] == "EMERGENCY_STOP"
    assert actions[-1] in ("LANDING_UNCONFIRMED", "LINK_LOST_END"), actions
    unconfirmed = [e for e in report["events"] if (e["source"], e["kind"]) == ("safety", "unconfirmed")]
    assert [e["detail"].split()[0] for e in unconfirmed] == ["EMERGENCY_STOP"]


@pytest.mark.timeout(300)
def test_a_report_that_raises_still_gives_a_report(monkeypatch: pytest.MonkeyPatch) -> None:
    def failing(self: FlightRunner, now: float) -> dict[str, Any]:
        raise Injected("report exploded")

    monkeypatch.setattr(FlightRunner, "report", failing)
    mission = load_mission(MISSION_FILE)
    runner = FlightRunner(
        mission,
        ControllerProfile(name="crash-tests"),
        load_simplified_params(mission.design_model_path()),
        RecordingBackend(),
    )
    report = runner.run()
    assert report["completed"] is False
    assert report["crash"]["stage"] == "report" and "Injected" in report["crash"]["error"]
    assert report["failsafe_actions"][-1]["action"] == "CRASH"
