"""Operator requests through the real runner on the lockstep backend (simulated clock, no sockets).

Requests are submitted from the ``on_tick`` hook, as the console's web thread would, and reach the
runner only through the queue the tick drains.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from groundstation.backends import LockstepBackend, SimOptions
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.flightlog import FlightLogWriter, read_flight_log
from groundstation.mission import load_mission
from groundstation.operator import ManualController, OperatorControl, OperatorRequest
from groundstation.runner import FlightRunner, Phase, RunnerOptions
from sim_backend.shipped import shipped_file

Script = Callable[[FlightRunner, float, float | None], None]


class Recorder:
    """Collects every record the runner publishes (the console's view of the flight)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, float, dict[str, Any]]] = []

    def log(self, channel: str, now: float, payload: Any) -> None:
        self.records.append((channel, now, dict(payload)))


def fly(
    mission_name: str, control: OperatorControl, script: Script, **kw: Any
) -> tuple[dict[str, Any], list[tuple[float, float, float, float]], Recorder]:
    mission = load_mission(shipped_file("missions", mission_name))
    backend = LockstepBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    truth: list[tuple[float, float, float, float]] = []
    rec = Recorder()

    def on_tick(runner: FlightRunner, now: float) -> None:
        state = backend.truth()
        if state is not None:
            truth.append((now, state.x_m, state.y_m, math.hypot(state.vx_mps, state.vy_mps)))
        script(runner, now, runner.mission_start_s)

    runner = FlightRunner(
        mission,
        load_profile(mission.controller_path()),
        load_design_model(mission),
        backend,
        log=rec,
        on_tick=on_tick,
        control=control,
        **kw,
    )
    return runner.run(), truth, rec


def at(truth: list[tuple[float, float, float, float]], t: float) -> tuple[float, float, float, float]:
    return min(truth, key=lambda s: abs(s[0] - t))


def operator_events(report: dict[str, Any]) -> list[str]:
    return [e["kind"] for e in report["events"] if e["source"] == "operator"]


@pytest.mark.timeout(300)
def test_pause_manual_deadman_resume_then_the_mission_completes() -> None:
    control = OperatorControl()
    times: dict[str, float] = {}

    def script(runner: FlightRunner, now: float, start: float | None) -> None:
        if start is None:
            return
        t = now - start
        if t >= 1.0 and "pause" not in times:
            times["pause"] = now
            control.submit(OperatorRequest("pause", now))
        elif 5.0 <= t < 6.5:  # keys held: roll right at 20 Hz
            times.setdefault("manual", now)
            if now - times.get("last_key", -1.0) >= 0.05:
                times["last_key"] = now
                control.submit(OperatorRequest("manual", now, roll=0.6))
        elif t >= 10.0 and "resume" not in times:
            times["resume"] = now
            control.submit(OperatorRequest("resume", now))

    report, truth, rec = fly("line_short", control, script)
    assert report["completed"] is True and report["failsafe"] is None
    assert operator_events(report) == ["pause", "manual", "resume"]
    # Paused: the drone brakes and hovers.
    assert at(truth, times["manual"] - 0.05)[3] < 0.2
    # Manual roll right: world -y.
    y_before = at(truth, times["manual"])[2]
    y_after = at(truth, times["manual"] + 1.5)[2]
    assert y_after < y_before - 0.2
    # Keys stopped: the dead-man hovers (flag 0) 250 ms after the last key, to the tick, and the drone stops.
    last_key = times["last_key"]
    hovers = [t for ch, t, p in rec.records if ch == "/commands" and p.get("flag") == 0 and t > last_key]
    assert hovers and hovers[0] - last_key <= 0.25 + 2 * 0.03 + 1e-6  # queued, drained, judged per tick
    assert at(truth, times["resume"] - 0.05)[3] < 0.25
    deadman = [
        p["deadman"] for ch, t, p in rec.records if ch == "/operator" and last_key + 0.3 < t < times["resume"]
    ]
    assert deadman and all(deadman)


@pytest.mark.timeout(300)
def test_teleop_into_the_fence_brakes_inside_it() -> None:
    control = OperatorControl()
    stop: dict[str, float] = {}

    def script(runner: FlightRunner, now: float, start: float | None) -> None:
        if start is None or runner.phase is not Phase.MISSION:
            return
        if now - start < 8.0:
            control.submit(OperatorRequest("manual", now, roll=1.0))  # full right, into the fence
        elif "land" not in stop:
            stop["land"] = now
            control.submit(OperatorRequest("land", now))

    report, truth, _ = fly("line_short", control, script)
    # y_min is -1.5 with a 0.5 m breach margin: the workspace limit braked before the breach.
    assert min(s[2] for s in truth) > -2.0
    assert min(s[2] for s in truth) < -1.0  # and the teleop did fly towards it
    assert report["failsafe"]["reasons"] == ["operator: land"]


@pytest.mark.timeout(300)
def test_the_supervisor_stays_in_charge_of_manual_flight() -> None:
    control = OperatorControl()
    seen: dict[str, float] = {}

    def script(runner: FlightRunner, now: float, start: float | None) -> None:
        if start is None:
            return
        control.submit(OperatorRequest("manual", now, pitch=-0.3))
        if runner.phase is Phase.MISSION:
            if now - start > 1.0 and "key" not in seen:
                seen["key"] = now
                runner.operator.press()  # the terminal's stop key, while the console flies
        elif runner.phase is Phase.LANDING:
            seen.setdefault("landing", now)

    report, _, _ = fly("line_short", control, script)
    assert report["failsafe"]["action"] == "LAND"
    assert report["failsafe"]["reasons"] == ["operator: land"]
    assert seen["landing"] - seen["key"] < 0.1
    # The teleop requests that kept coming in LANDING were refused by the tick.
    assert "manual refused" in operator_events(report)


@pytest.mark.timeout(300)
def test_manual_flight_waits_for_take_off_then_emergency_cuts_the_motors() -> None:
    control = OperatorControl(wait_for_takeoff=True)
    times: dict[str, float] = {}

    def script(runner: FlightRunner, now: float, start: float | None) -> None:
        if runner.phase is Phase.PREFLIGHT and now > 15.0 and "takeoff" not in times:
            times["takeoff"] = now  # past the 10 s preflight timeout: the console waits
            control.submit(OperatorRequest("takeoff", now))
        if start is not None and now - start > 2.0 and "emergency" not in times:
            times["emergency"] = now
            control.submit(OperatorRequest("emergency", now))

    report, _, _ = fly(
        "line_short",
        control,
        script,
        controller=ManualController(),
        targets=(),
        options=RunnerOptions(mission_timeout_s=3600.0),
    )
    assert report["failsafe"]["action"] == "EMERGENCY_STOP"
    assert operator_events(report) == ["takeoff", "emergency"]
    phases = [(e["kind"], e["time_s"], e["detail"]) for e in report["events"] if e["source"] == "phase"]
    assert phases[-1][0] == "done" and "motors cut" in phases[-1][2]
    assert next(t for kind, t, _ in phases if kind == "takeoff") >= times["takeoff"] > 15.0


@pytest.mark.timeout(300)
def test_operator_land_lands_and_refused_requests_are_logged(tmp_path: Path) -> None:
    control = OperatorControl()
    sent: set[str] = set()

    def script(runner: FlightRunner, now: float, start: float | None) -> None:
        if "early" not in sent and runner.phase is Phase.PREFLIGHT:
            sent.add("early")
            control.submit(OperatorRequest("manual", now, pitch=-0.5))  # not airborne: refused
        if start is not None and now - start > 1.0 and "land" not in sent:
            sent.add("land")
            control.submit(OperatorRequest("land", now, client="tester"))

    report, _, rec = fly("line_short", control, script)
    # "request 1": the runner's word on what the land press actually put on the wire (issue 18).
    assert operator_events(report) == ["manual refused", "land", "request 1"]
    # The same events and the operator state go to the flight log (a real MCAP file).
    path = tmp_path / "flight.mcap"
    with FlightLogWriter(path, "version: 1\n") as log:
        for channel, now, payload in rec.records:
            log.log(channel, now, payload)
    logged = list(read_flight_log(path))
    assert {"/operator", "/events"} <= {channel for channel, _, _ in logged}
    kinds = [p["kind"] for channel, _, p in logged if channel == "/events" and p["source"] == "operator"]
    assert kinds == ["manual refused", "land", "request 1"]
    assert report["failsafe"]["reasons"] == ["operator: land"]
    land = next(e for e in report["events"] if e["source"] == "operator" and e["kind"] == "land")
    assert "tester" in land["detail"]
    assert report["events"][-1]["detail"] == "navdata shows landed"
