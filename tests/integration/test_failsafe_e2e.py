"""Fault injection through the whole stack: lockstep flights of a short mission with faults.

Each test flies the shipped ``square_short`` mission in the lockstep backend (simulated clock, so
deadlines are exact and nothing waits in real time), injects one fault at a known simulated time
and asserts what an observer on the wire would see: the AT commands actually sent (PCMD flag 0 =
hover, REF without bit 9 = land, REF with bit 8 = emergency), within a deadline derived from the
thresholds of ``SafetyConfig``; the report's ``failsafe`` naming the cause; and a flight log that
is readable to its end and holds the failsafe's ``/events``. ArduPilot's autotest shape: inject,
then assert the mode within a timeout; PX4's: time is stepped, never waited for.

The controller profile is the built-in default (``ControllerProfile(name=...)``) so that these
safety outcomes do not move when the shipped profiles are re-tuned.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from ardrone_proto.at import Pcmd, Ref, decode_datagram
from ardrone_proto.constants import ArdroneState
from ardrone_proto.link import Channel
from groundstation.backends import LockstepBackend, SimOptions
from groundstation.control.controller import ControllerProfile
from groundstation.flightlog import FlightLogWriter, read_flight_log, read_flight_log_info
from groundstation.mission import Mission, load_mission
from groundstation.operator import KeyStop
from groundstation.runner import FlightRunner, OperatorInput
from groundstation.safety import SafetyConfig
from sim_backend.faults import Blackout, FaultConfig
from sim_backend.models.common import TruthState
from sim_backend.models.simplified import SimplifiedParams, load_simplified_params
from sim_backend.shipped import shipped_file

REPO = Path(__file__).resolve().parents[2]
MISSION_FILE = shipped_file("missions", "square_short")
SAFETY = SafetyConfig()
CONTROL_PERIOD_S = 0.03
AT_PERIOD_S = 0.03
NAVDATA_PERIOD_S = 1.0 / 15.0  # demo-mode navdata rate
# A decision is taken at the next control tick and goes out with the next 30 ms AT datagram.
REACT_S = CONTROL_PERIOD_S + AT_PERIOD_S + 0.005
FAULT_AT_S = 8.0  # mid-mission: the mission phase starts at about 3 s and lasts about 21 s


@dataclass
class Flight:
    report: dict[str, Any]
    at: list[tuple[float, bytes]]
    log_path: Path
    last_truth: TruthState | None
    navdata_states: list[tuple[float, ArdroneState]] = field(default_factory=list)
    firmware_link_losses: int = 0

    def pcmds(self) -> list[tuple[float, Pcmd]]:
        return [(t, c) for t, c in self._commands() if isinstance(c, Pcmd)]

    def refs(self) -> list[tuple[float, Ref]]:
        return [(t, c) for t, c in self._commands() if isinstance(c, Ref)]

    def _commands(self) -> Iterator[tuple[float, object]]:
        for t, data in self.at:
            for sc in decode_datagram(data).commands:
                yield t, sc.command

    def first_hover_after(self, t0: float) -> float:
        return next(t for t, p in self.pcmds() if t >= t0 and p.flag == 0)

    def first_land_after(self, t0: float) -> float:
        return next(t for t, r in self.refs() if t >= t0 and not r.takeoff and not r.emergency)

    def first_emergency_after(self, t0: float) -> float:
        return next(t for t, r in self.refs() if t >= t0 and r.emergency)

    def progressive_between(self, t0: float, t1: float) -> list[float]:
        return [t for t, p in self.pcmds() if t0 <= t < t1 and p.flag != 0]

    def events(self, source: str = "safety") -> list[dict[str, Any]]:
        return [e for e in self.report["events"] if e["source"] == source]

    def event_time(self, source: str, kind: str) -> float:
        return float(
            next(e["time_s"] for e in self.report["events"] if (e["source"], e["kind"]) == (source, kind))
        )


class RecordingBackend(LockstepBackend):
    """The lockstep backend, keeping every AT datagram sent and the truth at close."""

    def __init__(self, options: SimOptions) -> None:
        super().__init__(options)
        self.at: list[tuple[float, bytes]] = []
        self.last_truth: TruthState | None = None
        self.link_losses = 0

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        if channel == "at":
            self.at.append((now, data))
        super().send(channel, data, now)

    def close(self) -> None:
        if self._emulator is not None:
            self.last_truth = self._emulator.truth()
            self.link_losses = self._emulator.firmware.counters.link_losses
        super().close()


_DESIGN: SimplifiedParams | None = None


def design_model(mission: Mission) -> SimplifiedParams:
    global _DESIGN
    if _DESIGN is None:
        _DESIGN = load_simplified_params(mission.design_model_path())
    return _DESIGN


def square(**safety: Any) -> Mission:
    mission = load_mission(MISSION_FILE)
    if safety:
        mission = dataclasses.replace(mission, safety=dataclasses.replace(mission.safety, **safety))
        object.__setattr__(mission, "source", MISSION_FILE)
    return mission


OnTick = Callable[[FlightRunner, float], None]


def fly(
    tmp_path: Path,
    options: SimOptions | None = None,
    *,
    mission: Mission | None = None,
    on_tick: OnTick | None = None,
    operator: OperatorInput | None = None,
) -> Flight:
    mission = mission if mission is not None else square()
    backend = RecordingBackend(options if options is not None else SimOptions())
    log_path = tmp_path / "flight.mcap"
    states: list[tuple[float, ArdroneState]] = []

    def tick(runner: FlightRunner, now: float) -> None:
        nav = runner.link.navdata if runner.link is not None else None
        if nav is not None and (not states or states[-1][1] != nav.state):
            states.append((now, nav.state))
        if on_tick is not None:
            on_tick(runner, now)

    with FlightLogWriter(log_path, MISSION_FILE.read_text(encoding="utf-8")) as log:
        runner = FlightRunner(
            mission,
            ControllerProfile(name="failsafe-tests"),
            design_model(mission),
            backend,
            log=log,
            operator=operator,
            on_tick=tick,
        )
        report = runner.run()
    return Flight(report, backend.at, log_path, backend.last_truth, states, backend.link_losses)


def assert_log_complete(flight: Flight, *kinds: str) -> None:
    """The log reads to its footer and holds the safety events of ``kinds`` with the report's times."""
    info = read_flight_log_info(flight.log_path)
    assert info.complete
    messages = list(read_flight_log(flight.log_path))
    channels = {channel for channel, _, _ in messages}
    assert {"/commands", "/events", "/navdata", "/mocap"} <= channels
    logged = [p for channel, _, p in messages if channel == "/events"]
    assert logged == flight.report["events"]
    for kind in kinds:
        assert any(e["source"] == "safety" and e["kind"] == kind for e in logged), kind
    # The last phase change is "done": the log was written to the end of the flight.
    phases = [e["kind"] for e in logged if e["source"] == "phase"]
    assert phases[-1] == "done"


def assert_landed(flight: Flight) -> None:
    truth = flight.last_truth
    assert truth is not None
    assert truth.z_m < 0.05


def assert_completed(flight: Flight) -> None:
    report = flight.report
    assert report["completed"], report["failsafe"]
    assert report["failsafe"] is None
    assert report["waypoints_reached"] == report["waypoints_total"] == 4
    assert_landed(flight)


# --- degraded links: the mission goes on ---------------------------------------------------------


def _faults(**kwargs: Any) -> FaultConfig:
    return FaultConfig(**kwargs)


DEGRADED = {
    # 20 % loss both ways: PCMD is resent every 30 ms and CONFIG is retried, so the flight goes on;
    # four navdata lost in a row (p = 0.2^4) makes a short HOLD that recovers (non-latching).
    "loss_20pct": SimOptions(at_faults=_faults(loss=0.2), navdata_faults=_faults(loss=0.2), seed=1),
    # 100 ms delay + 50 ms jitter both ways: jitter reorders, the stale navdata is dropped by sequence.
    "delay_100ms_jitter": SimOptions(
        at_faults=_faults(delay_s=0.1, jitter_s=0.05), navdata_faults=_faults(delay_s=0.1, jitter_s=0.05)
    ),
    "duplicate_reorder": SimOptions(
        at_faults=_faults(duplicate=0.2, reorder=0.2), navdata_faults=_faults(duplicate=0.2, reorder=0.2)
    ),
    # One flipped bit per corrupted navdata datagram: the checksum rejects it, it is counted.
    "navdata_corrupt_20pct": SimOptions(navdata_faults=_faults(corrupt=0.2)),
    "mocap_loss_20pct_jitter": SimOptions(mocap_faults=_faults(loss=0.2, jitter_s=0.005)),
}


@pytest.mark.parametrize("name", sorted(DEGRADED))
def test_degraded_link_completes_the_mission(tmp_path: Path, name: str) -> None:
    flight = fly(tmp_path, DEGRADED[name])
    assert_completed(flight)
    report = flight.report
    link = report["link"]
    if name == "duplicate_reorder":
        assert link["navdata_dropped"] > 0  # duplicates and overtaken datagrams, dropped by sequence
    if name == "navdata_corrupt_20pct":
        assert link["navdata_bad"] > 0
        assert link["navdata_bad"] < link["navdata_received"]
    # Any HOLD seen on the way recovered: every safety event is HOLD or its CONTINUE.
    assert {e["kind"] for e in flight.events()} <= {"HOLD", "CONTINUE"}
    # The REF never carried the emergency bit: no fault here may look like an emergency toggle.
    assert not any(r.emergency for _, r in flight.refs())
    assert_log_complete(flight)


# --- navdata blackouts ---------------------------------------------------------------------------


def test_1s_navdata_blackout_holds_then_continues(tmp_path: Path) -> None:
    t0, t1 = FAULT_AT_S, FAULT_AT_S + 1.0
    flight = fly(tmp_path, SimOptions(navdata_faults=_faults(blackouts=(Blackout(t0, t1),))))
    # Stale after 250 ms without navdata (the last one came at most one navdata period before t0).
    hover = flight.first_hover_after(t0)
    assert hover <= t0 + SAFETY.navdata_stale_s + REACT_S
    hold = flight.event_time("safety", "HOLD")
    assert t0 + SAFETY.navdata_stale_s - NAVDATA_PERIOD_S <= hold <= t0 + SAFETY.navdata_stale_s + REACT_S
    # Hover until navdata is back, then the mission resumes (1 s < navdata_lost_s: not latched).
    assert flight.progressive_between(hover, t1) == []
    resumed = flight.event_time("safety", "CONTINUE")
    assert t1 <= resumed <= t1 + NAVDATA_PERIOD_S + REACT_S
    assert flight.progressive_between(resumed, resumed + 1.0)
    assert_completed(flight)
    assert_log_complete(flight, "HOLD", "CONTINUE")


@pytest.mark.parametrize("both_ways", [False, True], ids=["navdata_only", "both_ways"])
def test_5s_blackout_hovers_then_lands_when_the_link_returns(tmp_path: Path, both_ways: bool) -> None:
    t0, t1 = FAULT_AT_S, FAULT_AT_S + 5.0
    blackout = _faults(blackouts=(Blackout(t0, t1),))
    options = SimOptions(navdata_faults=blackout, at_faults=blackout if both_ways else FaultConfig())
    flight = fly(tmp_path, options)
    hover = flight.first_hover_after(t0)
    assert hover <= t0 + SAFETY.navdata_stale_s + REACT_S
    # While the link is down: only hover is commanded, and never a land (the drone's state is unknown).
    assert flight.progressive_between(hover, flight.report["duration_s"]) == []
    land = flight.first_land_after(t0)
    assert t1 <= land <= t1 + NAVDATA_PERIOD_S + 0.1 + REACT_S  # first fresh navdata, next tick
    failsafe = flight.report["failsafe"]
    assert failsafe["action"] == "LAND"
    assert any("navdata link returned" in r for r in failsafe["reasons"])
    assert any("navdata lost" in r for r in failsafe["reasons"])
    assert not flight.report["completed"]
    if both_ways:
        # The drone's own firmware saw no AT for > 2 s: it declared the link lost and hovered.
        assert flight.firmware_link_losses == 1
    else:
        assert flight.firmware_link_losses == 0
    assert_landed(flight)
    assert_log_complete(flight, "HOLD", "LAND")


# --- motion capture --------------------------------------------------------------------------------


def test_short_mocap_blackout_holds_and_recovers(tmp_path: Path) -> None:
    t0, t1 = FAULT_AT_S, FAULT_AT_S + 1.0
    flight = fly(tmp_path, SimOptions(mocap_faults=_faults(blackouts=(Blackout(t0, t1),))))
    hold = flight.event_time("safety", "HOLD")
    assert t0 + SAFETY.mocap_hold_s - 0.011 <= hold <= t0 + SAFETY.mocap_hold_s + CONTROL_PERIOD_S + 0.001
    assert flight.first_hover_after(t0) <= hold + AT_PERIOD_S + 0.001
    recovered = flight.event_time("safety", "CONTINUE")
    assert t1 <= recovered <= t1 + 0.1
    assert_completed(flight)


# Motive's frame times count from its own start (uptime 0: the emulation's clock; an hour): the
# failsafe times must not move with them.
@pytest.mark.parametrize("uptime_s", [0.0, 3600.0])
@pytest.mark.parametrize("kind", ["blackout", "tracking_invalid"])
def test_mocap_loss_holds_after_half_a_second_and_lands_after_two(
    tmp_path: Path, kind: str, uptime_s: float
) -> None:
    t0, t1 = FAULT_AT_S, FAULT_AT_S + 3.0
    if kind == "blackout":
        options = SimOptions(mocap_faults=_faults(blackouts=(Blackout(t0, t1),)), mocap_uptime_s=uptime_s)
    else:
        options = SimOptions(mocap_invalid_windows=((t0, t1),), mocap_uptime_s=uptime_s)
    flight = fly(tmp_path, options)
    hold = flight.event_time("safety", "HOLD")
    assert t0 + SAFETY.mocap_hold_s - 0.011 <= hold <= t0 + SAFETY.mocap_hold_s + CONTROL_PERIOD_S + 0.001
    hover = flight.first_hover_after(t0)
    assert hover <= hold + AT_PERIOD_S + 0.001
    land = flight.first_land_after(t0)
    assert t0 + SAFETY.mocap_land_s - 0.011 <= land <= t0 + SAFETY.mocap_land_s + REACT_S
    assert flight.progressive_between(hover, flight.report["duration_s"]) == []
    failsafe = flight.report["failsafe"]
    assert failsafe["action"] == "LAND"
    assert any("mocap lost for more than 2 s" in r for r in failsafe["reasons"])
    if kind == "tracking_invalid":
        assert flight.report["mocap"]["invalid"] > 0
    assert_landed(flight)
    assert_log_complete(flight, "HOLD", "LAND")


# --- battery, fence ------------------------------------------------------------------------------


def test_draining_battery_lands_when_it_crosses_the_threshold(tmp_path: Path) -> None:
    # Take-off needs 30 %; land at 28 %: with ~0.14 %/s in flight the level crosses it mid-route.
    mission = square(battery_land_percent=28.0, battery_takeoff_percent=30.0)
    flight = fly(tmp_path, SimOptions(initial_battery_percent=30.0), mission=mission)
    failsafe = flight.report["failsafe"]
    assert failsafe["action"] == "LAND"
    assert failsafe["reasons"] == ["battery: 28% <= 28%"]
    mission_start = flight.event_time("phase", "mission")
    assert failsafe["time_s"] > mission_start + 1.0  # mid-flight, not at the gate
    land = flight.first_land_after(mission_start)
    assert failsafe["time_s"] <= land <= failsafe["time_s"] + AT_PERIOD_S + 0.001
    assert not flight.report["completed"]
    assert_landed(flight)
    assert_log_complete(flight, "LAND")


def test_low_battery_refuses_the_takeoff(tmp_path: Path) -> None:
    flight = fly(tmp_path, SimOptions(initial_battery_percent=25.0))
    assert flight.report["failsafe"]["action"] == "ABORT"
    assert "battery 25% below 30%" in flight.report["failsafe"]["reasons"][0]
    assert not any(r.takeoff for _, r in flight.refs())  # bit 9 was never sent


def _gust(at_s: float, wind: tuple[float, float]) -> OnTick:
    def on_tick(runner: FlightRunner, now: float) -> None:
        if now >= at_s and not getattr(on_tick, "done", False):
            assert isinstance(runner.backend, LockstepBackend)
            runner.backend.emulator.model.set_wind(*wind)
            on_tick.done = True  # type: ignore[attr-defined]

    return on_tick


def _gust_flight(tmp_path: Path) -> Flight:
    # 2 m/s towards -y from 6 s: more than the controller can hold, so the drone drifts out.
    return fly(tmp_path, on_tick=_gust(6.0, (0.0, -2.0)))


def test_gust_towards_the_fence_holds_then_lands(tmp_path: Path) -> None:
    flight = _gust_flight(tmp_path)
    holds = [e for e in flight.events() if e["kind"] == "HOLD"]
    assert holds and "geofence breached" in holds[0]["detail"]
    hold = float(holds[0]["time_s"])
    assert flight.first_hover_after(hold) <= hold + AT_PERIOD_S + 0.001
    land = flight.first_land_after(hold)
    assert hold + SAFETY.fence_hold_s - 0.001 <= land <= hold + SAFETY.fence_hold_s + REACT_S
    assert flight.progressive_between(hold + REACT_S, flight.report["duration_s"]) == []
    failsafe = flight.report["failsafe"]
    assert failsafe["action"] == "LAND"
    assert failsafe["reasons"][0].startswith("geofence breached 2 s ago")
    assert_landed(flight)
    assert_log_complete(flight, "HOLD", "LAND")


def test_failsafe_reasons_name_each_cause_once(tmp_path: Path) -> None:
    flight = _gust_flight(tmp_path)
    reasons = flight.report["failsafe"]["reasons"]
    assert len([r for r in reasons if r.startswith("geofence breached by")]) <= 1, len(reasons)


# --- the operator ----------------------------------------------------------------------------------


def _press_at(times: tuple[float, ...]) -> OnTick:
    pending = list(times)

    def on_tick(runner: FlightRunner, now: float) -> None:
        while pending and now >= pending[0]:
            pending.pop(0)
            runner.operator.press()

    return on_tick


def test_operator_press_lands_at_once(tmp_path: Path) -> None:
    flight = fly(tmp_path, on_tick=_press_at((FAULT_AT_S,)))
    land = flight.first_land_after(FAULT_AT_S)
    assert land <= FAULT_AT_S + REACT_S
    assert flight.report["failsafe"]["action"] == "LAND"
    assert flight.report["failsafe"]["reasons"] == ["operator: land"]
    assert not any(r.emergency for _, r in flight.refs())
    assert_landed(flight)
    assert_log_complete(flight, "LAND")


def test_operator_second_press_cuts_the_motors(tmp_path: Path) -> None:
    first, second = FAULT_AT_S, FAULT_AT_S + 0.5
    flight = fly(tmp_path, on_tick=_press_at((first, second)))
    assert flight.first_land_after(first) <= first + REACT_S
    emergency = flight.first_emergency_after(first)
    assert second <= emergency <= second + REACT_S
    # Then the drone confirms: navdata shows the emergency bit (motors cut).
    cut = next(t for t, s in flight.navdata_states if ArdroneState.EMERGENCY in s)
    assert emergency < cut <= emergency + 0.5
    kinds = [e["kind"] for e in flight.events()]
    assert kinds[:2] == ["LAND", "EMERGENCY_STOP"]
    assert flight.report["failsafe"]["action"] == "LAND"  # the first failsafe, kept
    assert "operator: second stop request, cut motors" in flight.events()[1]["detail"]
    assert flight.report["duration_s"] < cut + 1.0  # done once navdata shows the motors stopped
    assert_log_complete(flight, "LAND", "EMERGENCY_STOP")


def test_key_press_on_a_terminal_lands_the_lockstep_flight(tmp_path: Path) -> None:
    """The fly command's path: KeyStop.poll from on_tick, a real pseudo-terminal, one key."""
    master, slave = os.openpty()
    operator = OperatorInput()
    try:
        with KeyStop(operator, slave) as keys:
            assert keys.active

            def on_tick(runner: FlightRunner, now: float) -> None:
                if now >= FAULT_AT_S and not getattr(on_tick, "typed", False):
                    os.write(master, b" ")
                    on_tick.typed = True  # type: ignore[attr-defined]
                keys.poll(now)

            flight = fly(tmp_path, on_tick=on_tick, operator=operator)
    finally:
        os.close(master)
        os.close(slave)
    assert keys.presses == 1
    assert flight.first_land_after(FAULT_AT_S) <= FAULT_AT_S + REACT_S
    assert flight.report["failsafe"]["reasons"] == ["operator: land"]
    assert_landed(flight)
