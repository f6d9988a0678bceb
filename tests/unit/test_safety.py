"""Failsafe supervisor, PX4 failsafe-test style: time stepped explicitly, the decision checked every step.

Time advances in ticks of 1/128 s (about 8 ms): every time and age is then exact in binary floating
point, so the expected switch instants below are exact, not approximate. Navdata arrives every 8 ticks
(62.5 ms, the demo rate), mocap every tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from ardrone_proto.constants import ArdroneState
from groundstation.safety import (
    RULES,
    Action,
    Decision,
    Geofence,
    Health,
    PoseSample,
    SafetyConfig,
    Supervisor,
    pose_problem,
    tilt_rad,
)
from sim_backend.configfile import ConfigFileError, load_config

TICK = 1.0 / 128.0
NAV_EVERY = 8
C, H, L, E = Action.CONTINUE, Action.HOLD, Action.LAND, Action.EMERGENCY_STOP

Window = tuple[float, float]


def _inside(t: float, windows: tuple[Window, ...]) -> bool:
    return any(a <= t < b for a, b in windows)


@dataclass(frozen=True)
class Scenario:
    """Faults as time windows ``[start, end)`` plus the expected action as a step function."""

    name: str
    expected: tuple[tuple[float, Action], ...]
    """``(t, action)``: from ``t`` on (inclusive) the decision must be ``action``."""
    duration_s: float = 6.0
    navdata_gaps: tuple[Window, ...] = ()
    mocap_gaps: tuple[Window, ...] = ()
    mocap_invalid: tuple[Window, ...] = ()
    battery: Callable[[float], float] = lambda t: 80.0
    state_bits: Callable[[float], ArdroneState] = lambda t: ArdroneState.FLY
    x: Callable[[float], float] = lambda t: 1.0
    pose_x_offset: Callable[[float], float] = lambda t: 0.0
    """Added to the mocap pose only (not to the estimate): a jump."""
    tilt_windows: tuple[Window, ...] = ()
    presses: tuple[float, ...] = ()
    cut_at: float | None = None
    config: SafetyConfig = field(default_factory=SafetyConfig)
    sender_clock_s: float | None = None
    """When set, each pose carries a frame time on the sender's own clock: ``t + sender_clock_s``."""

    def expected_at(self, t: float) -> Action:
        action = C
        for start, act in self.expected:
            if t >= start:
                action = act
        return action


class Flight:
    """Produces the Health snapshots of a scenario, one tick at a time."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.k = 0
        self.nav_time: float | None = None
        self.state = ArdroneState.FLY
        self.battery: float | None = None
        self.pose: PoseSample | None = None

    @property
    def now(self) -> float:
        return self.k * TICK

    def health(self) -> Health:
        sc, t = self.sc, self.now
        if self.k % NAV_EVERY == 0 and not _inside(t, sc.navdata_gaps):
            self.nav_time, self.state, self.battery = t, sc.state_bits(t), sc.battery(t)
        x = sc.x(t)
        if not _inside(t, sc.mocap_gaps):
            tilted = _inside(t, sc.tilt_windows)
            # 1.2 rad about the body x axis when tilted.
            qx, qw = (math.sin(0.6), math.cos(0.6)) if tilted else (0.0, 1.0)
            self.pose = PoseSample(
                t_rx=t,
                x_m=x + sc.pose_x_offset(t),
                y_m=0.0,
                z_m=1.0,
                qx=qx,
                qw=qw,
                valid=not _inside(t, sc.mocap_invalid),
                source_time_s=None if sc.sender_clock_s is None else t + sc.sender_clock_s,
            )
        presses = sum(1 for p in sc.presses if t >= p)
        return Health(
            navdata_time_s=self.nav_time,
            state=self.state,
            battery_percent=self.battery,
            mocap_pose=self.pose,
            position_m=(x, 0.0, 1.0),
            operator_requests=presses,
            operator_cut=sc.cut_at is not None and t >= sc.cut_at,
        )


def fly(sc: Scenario) -> tuple[Supervisor, list[tuple[float, Decision]]]:
    """Step the scenario; assert the expected action after every single step."""
    sup = Supervisor(sc.config)
    flight = Flight(sc)
    trace: list[tuple[float, Decision]] = []
    while flight.now <= sc.duration_s:
        now = flight.now
        decision = sup.update(now, flight.health())
        assert decision.action == sc.expected_at(now), (
            f"{sc.name}: at t={now} expected {sc.expected_at(now).name}, got {decision.action.name} "
            f"{decision.reasons}"
        )
        trace.append((now, decision))
        flight.k += 1
    return sup, trace


# Last navdata before a gap starting at 1.0 is at 1.0 - 1/16 = 0.9375; last mocap at 1.0 - TICK.
LAST_NAV = 1.0 - NAV_EVERY * TICK

SCENARIOS = [
    Scenario("nominal", expected=((0.0, C),)),
    Scenario(
        "navdata stale then recovered",
        navdata_gaps=((1.0, 1.5),),
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H), (1.5, C)),
    ),
    Scenario(
        "navdata lost: hover, land as soon as the link returns",
        navdata_gaps=((1.0, 4.0),),
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H), (4.0, L)),
    ),
    Scenario(
        "navdata lost for good: keeps hovering",
        navdata_gaps=((1.0, 99.0),),
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H)),
    ),
    Scenario("mocap stale: continue (predict only)", mocap_gaps=((1.0, 1.4),), expected=((0.0, C),)),
    Scenario(
        "mocap lost 0.5 s: hold, recovered",
        mocap_gaps=((1.0, 2.0),),
        expected=((0.0, C), (1.0 - TICK + 0.5 + TICK, H), (2.0, C)),
    ),
    Scenario(
        "mocap invalid flag counts as lost",
        mocap_invalid=((1.0, 2.0),),
        expected=((0.0, C), (1.5, H), (2.0, C)),
    ),
    Scenario(
        "mocap lost 2 s: hold then land, no resume when it returns",
        mocap_gaps=((1.0, 4.0),),
        expected=((0.0, C), (1.5, H), (3.0, L)),
    ),
    Scenario(
        "battery below the landing level",
        battery=lambda t: 50.0 if t < 2.0 else 12.0,
        expected=((0.0, C), (2.0, L)),
    ),
    Scenario(
        "VBAT_LOW bit",
        state_bits=lambda t: ArdroneState.FLY | (ArdroneState.VBAT_LOW if t >= 1.5 else ArdroneState(0)),
        expected=((0.0, C), (1.5, L)),
    ),
    Scenario(
        "geofence breach beyond the margin: hold, then land after the hold time",
        # x_max 15, margin 0.5: 1 m/s outwards from x = 14, back inside after t = 2.5.
        x=lambda t: 14.0 + t if t <= 2.0 else 16.0 - (t - 2.0),
        expected=((0.0, C), (1.5 + TICK, H), (1.5 + TICK + 2.0, L)),
    ),
    Scenario(
        "inside the margin is not a breach",
        x=lambda t: 14.0 + min(t, 1.5),
        expected=((0.0, C),),
    ),
    Scenario(
        "operator: first request lands, second cuts",
        presses=(1.0, 2.0),
        expected=((0.0, C), (1.0, L), (2.0, E)),
    ),
    Scenario("operator cut", cut_at=1.0, expected=((0.0, C), (1.0, E))),
    Scenario(
        "drone reports EMERGENCY",
        state_bits=lambda t: ArdroneState.EMERGENCY if t >= 1.5 else ArdroneState.FLY,
        expected=((0.0, C), (1.5, E)),
    ),
    Scenario(
        "jump gate: a 1 m jump is held until poses agree again",
        pose_x_offset=lambda t: 1.0 if 1.0 <= t < 1.25 else 0.0,
        expected=((0.0, C), (1.0, H), (1.25, C)),
    ),
    Scenario(
        "attitude gate",
        tilt_windows=((1.0, 1.125),),
        expected=((0.0, C), (1.0, H), (1.125, C)),
    ),
    Scenario(
        "speed gate: pose and estimate racing at 12.8 m/s",
        x=lambda t: 1.0 + (0.1 * (round((t - 1.0) / TICK) + 1) if 1.0 <= t < 1.25 else 0.0),
        config=SafetyConfig(max_jump_m=50.0),
        expected=((0.0, C), (1.0, H), (1.25, C)),
    ),
    Scenario(
        "land request while the link is lost waits for fresh navdata",
        navdata_gaps=((1.0, 4.0),),
        presses=(3.5,),
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H), (4.0, L)),
    ),
    Scenario(
        "land request while navdata is only stale lands at once",
        navdata_gaps=((1.0, 2.0),),
        presses=(1.5,),
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H), (1.5, L)),
    ),
    Scenario(
        "latched land is not lowered by a later recoverable hold",
        battery=lambda t: 50.0 if t < 1.0 else 10.0,
        navdata_gaps=((1.5, 2.0),),
        mocap_gaps=((2.5, 3.0),),
        expected=((0.0, C), (1.0, L)),
    ),
    Scenario(
        "cut during a land",
        presses=(1.0,),
        cut_at=2.0,
        expected=((0.0, C), (1.0, L), (2.0, E)),
    ),
    Scenario(
        "cut while the link is lost is not held back",
        navdata_gaps=((1.0, 99.0),),
        cut_at=3.5,
        expected=((0.0, C), (LAST_NAV + 0.25 + TICK, H), (3.5, E)),
    ),
    Scenario(
        "fence hold time is configurable",
        x=lambda t: 14.0 + t if t <= 2.0 else 16.0,
        config=SafetyConfig(fence_hold_s=0.5),
        expected=((0.0, C), (1.5 + TICK, H), (2.0 + TICK, L)),
    ),
    Scenario(
        "mocap rules off when the mission does not need mocap",
        mocap_gaps=((1.0, 99.0),),
        config=SafetyConfig(require_mocap=False),
        expected=((0.0, C),),
    ),
]


@pytest.mark.parametrize("sc", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_failsafe_scenarios(sc: Scenario) -> None:
    sup, trace = fly(sc)
    final = sc.expected_at(sc.duration_s)
    # Anything above HOLD, and the link-loss and fence holds, end the mission.
    assert trace[-1][1].mission_over == (sup.latched > C)
    if final in (L, E):
        assert sup.mission_over
    if sc.expected == ((0.0, C),):
        assert sup.latched == C
        assert not any(e.action > C for e in sup.events)


# Motive's frame times count from its own start (an hour of uptime here), or lag ours (an emulator
# started a second after the ground station's clock): mocap's age is our clock's business.
@pytest.mark.parametrize("sender_clock_s", [3600.0, -1.0, -3.0, 0.35])
@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda sc: sc.name)
def test_failsafe_verdicts_do_not_depend_on_the_senders_clock(sc: Scenario, sender_clock_s: float) -> None:
    fly(replace(sc, sender_clock_s=sender_clock_s))


def test_navdata_loss_events_and_mission_over() -> None:
    sc = SCENARIOS[2]
    sup, trace = fly(sc)
    stale_at = LAST_NAV + 0.25 + TICK
    lost_at = LAST_NAV + 2.0 + TICK
    fired = [(e.time_s, e.action, e.reason.split(" ")[0]) for e in sup.events]
    assert (stale_at, H, "navdata") in fired
    assert (lost_at, H, "navdata") in fired
    assert any(e.time_s == 4.0 and e.action == L and "returned" in e.reason for e in sup.events)
    decisions = dict(trace)
    # Before the loss the stale hold is recoverable; once lost the mission is over.
    assert not decisions[stale_at].mission_over
    assert decisions[lost_at].mission_over
    assert any("land on return" in r for r in decisions[lost_at + 1.0].reasons)
    assert sup.takeoff_allowed(sc.duration_s, Health())[0] is False


def test_land_held_back_while_link_down_says_why() -> None:
    sc = next(s for s in SCENARIOS if s.name.startswith("land request while the link is lost"))
    _, trace = fly(sc)
    decisions = dict(trace)
    assert decisions[3.5].action == H
    assert any("link down" in r for r in decisions[3.5].reasons)
    assert "operator: land" in decisions[3.5].reasons
    assert decisions[4.0].action == L


def test_recovered_hold_is_logged_and_not_latched() -> None:
    sup, _ = fly(SCENARIOS[1])
    kinds = [(e.action, e.reason) for e in sup.events]
    assert (C, "recovered: navdata_stale") in kinds
    assert sup.latched == C
    assert not sup.mission_over


def test_predict_only_flag_follows_mocap_freshness() -> None:
    sc = SCENARIOS[4]
    _, trace = fly(sc)
    last_good = 1.0 - TICK
    for now, decision in trace:
        stale = 1.0 <= now < 1.4 and now - last_good > 0.1
        assert decision.predict_only == stale, now
        assert decision.action == C
    assert any("predict only" in r for _, d in trace for r in d.reasons)


def test_fence_event_times() -> None:
    sup, _ = fly(SCENARIOS[10])
    breach = [e for e in sup.events if e.reason.startswith("geofence breached by")]
    land = [e for e in sup.events if "landing" in e.reason and e.action == L]
    assert breach[0].time_s == 1.5 + TICK and breach[0].action == H
    assert land[0].time_s == 1.5 + TICK + 2.0


def test_every_rule_of_the_table_is_exercised() -> None:
    # Every rule fires in at least one scenario, so the table has no dead entries.
    fired: set[str] = set()
    for sc in SCENARIOS:
        sup, _ = fly(sc)
        fired |= {e.reason for e in sup.events}
    expected_fragments = {
        "operator_cut": "cut motors",
        "drone_emergency": "EMERGENCY",
        "operator_land": "operator: land",
        "battery": "battery",
        "link_returned": "returned",
        "mocap_lost_land": "mocap lost for more than 2",
        "fence_land": "ago: landing",
        "navdata_lost": "navdata lost",
        "fence_breach": "geofence breached by",
        "mocap_lost_hold": "mocap lost for more than 0.5",
        "mocap_implausible": "gate",
        "navdata_stale": "navdata stale",
        "mocap_stale": "predict only",
    }
    assert set(expected_fragments) == {r.name for r in RULES}
    for name, fragment in expected_fragments.items():
        assert any(fragment in reason for reason in fired), name


def test_time_must_not_go_back() -> None:
    sup = Supervisor()
    sup.update(1.0, Health(navdata_time_s=1.0))
    with pytest.raises(ValueError, match="back in time"):
        sup.update(0.5, Health(navdata_time_s=1.0))


# --- takeoff gate ---------------------------------------------------------------------------

NOW = 10.0
GOOD = Health(
    navdata_time_s=NOW - 0.05,
    state=ArdroneState(0),
    battery_percent=80.0,
    mocap_pose=PoseSample(t_rx=NOW - 0.01, x_m=0.0, y_m=0.0, z_m=0.0),
    position_m=(0.0, 0.0, 0.0),
)

TAKEOFF_TABLE = [
    ("all good", {}, True, "ok"),
    ("no navdata", {"navdata_time_s": None}, False, "navdata"),
    ("navdata old", {"navdata_time_s": NOW - 0.3}, False, "navdata"),
    ("emergency", {"state": ArdroneState.EMERGENCY}, False, "EMERGENCY"),
    ("vbat low", {"state": ArdroneState.VBAT_LOW}, False, "VBAT_LOW"),
    ("battery unknown", {"battery_percent": None}, False, "unknown"),
    ("battery low", {"battery_percent": 25.0}, False, "below"),
    ("battery nan", {"battery_percent": math.nan}, False, "below"),
    ("no mocap", {"mocap_pose": None}, False, "mocap"),
    ("mocap invalid", {"mocap_pose": PoseSample(NOW, 0.0, 0.0, 0.0, valid=False)}, False, "mocap"),
    ("mocap old", {"mocap_pose": PoseSample(NOW - 0.2, 0.0, 0.0, 0.0)}, False, "not fresh"),
    ("mocap tilted", {"mocap_pose": PoseSample(NOW, 0.0, 0.0, 0.0, qx=0.7, qw=0.7)}, False, "attitude"),
    (
        "outside fence",
        {"position_m": (20.0, 0.0, 0.0), "mocap_pose": PoseSample(NOW, 20.0, 0.0, 0.0)},
        False,
        "fence",
    ),
    ("no position", {"position_m": None, "mocap_pose": None}, False, "mocap"),
]


@pytest.mark.parametrize(
    ("name", "change", "allowed", "fragment"), TAKEOFF_TABLE, ids=[r[0] for r in TAKEOFF_TABLE]
)
def test_takeoff_allowed(name: str, change: dict[str, object], allowed: bool, fragment: str) -> None:
    ok, reason = Supervisor().takeoff_allowed(NOW, replace(GOOD, **change))  # type: ignore[arg-type]
    assert ok is allowed, reason
    assert fragment in reason


def test_takeoff_without_mocap_needs_a_position() -> None:
    sup = Supervisor(SafetyConfig(require_mocap=False))
    assert sup.takeoff_allowed(NOW, replace(GOOD, mocap_pose=None)) == (True, "ok")
    ok, reason = sup.takeoff_allowed(NOW, replace(GOOD, mocap_pose=None, position_m=None))
    assert not ok and "position unknown" in reason


def test_takeoff_refused_after_a_failsafe() -> None:
    sup = Supervisor()
    sup.update(NOW, replace(GOOD, operator_requests=1))
    ok, reason = sup.takeoff_allowed(NOW, GOOD)
    assert not ok and "mission over" in reason


# --- fence, gates, config -----------------------------------------------------------------------


def test_clamp_to_fence() -> None:
    sup = Supervisor(SafetyConfig(geofence=Geofence(-1.0, 1.0, -2.0, 2.0, 0.0, 2.5, 0.2)))
    assert sup.clamp_to_fence(5.0, -5.0, 3.0) == (1.0, -2.0, 2.5)
    assert sup.clamp_to_fence(0.5, 0.5, 1.0) == (0.5, 0.5, 1.0)
    with pytest.raises(ValueError, match="x"):
        sup.clamp_to_fence(math.nan, 0.0, 0.0)


def test_geofence_distances() -> None:
    fence = Geofence(-1.0, 1.0, -1.0, 1.0, 0.0, 2.0, 0.3)
    assert fence.outside_by(0.0, 0.0, 1.0) == 0.0
    assert fence.outside_by(1.2, 0.0, 1.0) == pytest.approx(0.2)
    assert fence.outside_by(0.0, 0.0, -0.4) == pytest.approx(0.4)
    assert fence.outside_by(math.nan, 0.0, 0.0) == math.inf
    assert fence.contains(1.2, 0.0, 1.0, tolerance_m=0.3)
    assert not fence.contains(1.2, 0.0, 1.0)


def test_pose_gates() -> None:
    cfg = SafetyConfig()
    assert tilt_rad(0.0, 0.0, 0.0, 1.0) == 0.0
    assert tilt_rad(math.sin(0.3), 0.0, 0.0, math.cos(0.3)) == pytest.approx(0.6)
    assert tilt_rad(0.0, 0.0, math.sin(1.0), math.cos(1.0)) == pytest.approx(0.0, abs=1e-7)  # yaw only
    pose = PoseSample(1.0, 1.0, 0.0, 1.0)
    assert pose_problem(pose, (0.9, 0.9, 0.0, 1.0), (1.0, 0.0, 1.0), cfg) is None
    assert "speed" in (pose_problem(pose, (0.99, 0.0, 0.0, 1.0), None, cfg) or "")
    assert "jump" in (pose_problem(pose, None, (0.0, 0.0, 1.0), cfg) or "")
    assert "finite" in (pose_problem(PoseSample(1.0, math.inf, 0.0, 0.0), None, None, cfg) or "")
    assert "attitude" in (
        pose_problem(PoseSample(1.0, 0, 0, 0, qx=0, qy=0, qz=0, qw=0), None, None, cfg) or ""
    )


@pytest.mark.parametrize(
    ("kwargs", "field_name"),
    [
        ({"navdata_stale_s": 0.0}, "navdata_stale_s"),
        ({"navdata_lost_s": 0.2}, "navdata_lost_s"),
        ({"mocap_hold_s": 3.0}, "mocap_hold_s"),
        ({"battery_land_percent": 120.0}, "battery_land_percent"),
        ({"battery_takeoff_percent": 10.0}, "battery_takeoff_percent"),
        ({"max_speed_mps": math.nan}, "max_speed_mps"),
        ({"fence_hold_s": -1.0}, "fence_hold_s"),
    ],
)
def test_safety_config_validation(kwargs: dict[str, float], field_name: str) -> None:
    with pytest.raises(ValueError, match=f"^{field_name}: "):
        SafetyConfig(**kwargs)  # type: ignore[arg-type]


def test_geofence_validation() -> None:
    with pytest.raises(ValueError, match=r"^x_max_m: "):
        Geofence(x_min_m=2.0, x_max_m=1.0)
    with pytest.raises(ValueError, match=r"^margin_m: "):
        Geofence(margin_m=-0.1)


def test_safety_config_loads_from_yaml_with_key_paths(tmp_path: Path) -> None:
    path = tmp_path / "safety.yaml"
    path.write_text(
        "version: 1\nsafety:\n  navdata_stale_s: 0.3\n  geofence: {x_min_m: -2, x_max_m: 2, margin_m: 0.25}\n"
    )
    cfg = load_config(path, SafetyConfig, section="safety")
    assert cfg.navdata_stale_s == 0.3
    assert cfg.geofence == Geofence(x_min_m=-2.0, x_max_m=2.0, margin_m=0.25)
    path.write_text("version: 1\nsafety:\n  geofence: {z_min_m: 5}\n")
    with pytest.raises(ConfigFileError, match=r"safety\.geofence\.z_max_m"):
        load_config(path, SafetyConfig, section="safety")
    path.write_text("version: 1\nsafety:\n  navdata_stal_s: 0.3\n")
    with pytest.raises(ConfigFileError, match=r"safety\.navdata_stal_s: unknown key"):
        load_config(path, SafetyConfig, section="safety")


@pytest.mark.parametrize("sc", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_the_quiet_fast_path_gives_the_tables_verdict(sc: Scenario, monkeypatch: pytest.MonkeyPatch) -> None:
    """``update`` skips the table when nothing can fire (issue 17): every scenario must give the
    same decisions, events and latches as the table alone."""
    quiet = Supervisor._quiet
    taken = []

    def counted(*args: object) -> bool:
        taken.append(quiet(*args))  # type: ignore[arg-type]
        return taken[-1]

    monkeypatch.setattr(Supervisor, "_quiet", counted)
    fast_sup, fast = fly(sc)
    assert any(taken)  # the fast path was taken
    monkeypatch.setattr(Supervisor, "_quiet", lambda *args: False)
    slow_sup, slow = fly(sc)
    assert fast == slow
    assert fast_sup.events == slow_sup.events and fast_sup.latched == slow_sup.latched
