"""Control hand-over rules: the console's arbiter and the tick-side operator state (pure, time given)."""

from __future__ import annotations

import pytest

from groundstation.console.arbiter import ControlArbiter, ControlDenied
from groundstation.estimation import StateEstimate
from groundstation.mission import load_mission
from groundstation.operator import DEADMAN_S, CommandError, OperatorControl, OperatorRequest, refusal
from sim_backend.shipped import shipped_file

MISSION = load_mission(shipped_file("missions", "line_short"))  # fence x [-1.5, 3.5], y [-1.5, 2.5], z 2.5


def req(action: str, client: str = "a", **axes: float) -> OperatorRequest:
    return OperatorRequest(action, 0.0, client=client, **axes)


def test_first_controller_takes_control_and_others_are_read_only() -> None:
    arb = ControlArbiter()
    arb.connect("a")
    arb.connect("b")
    arb.authorize("a", "pause", 0.0)
    assert arb.holder(0.0) == "a"
    with pytest.raises(ControlDenied, match="held by a") as info:
        arb.authorize("b", "manual", 1.0)
    assert info.value.holder == "a"
    arb.authorize("a", "manual", 1.0)  # the holder keeps going
    assert arb.holder(1.0) == "a"


def test_emergency_is_accepted_from_any_client() -> None:
    arb = ControlArbiter()
    arb.take("a", 0.0)
    arb.authorize("b", "emergency", 0.5)
    assert arb.holder(0.5) == "a"  # and it does not move control


def test_release_and_disconnect_hand_control_over() -> None:
    arb = ControlArbiter()
    arb.connect("a")
    arb.take("a", 0.0)
    assert not arb.release("b")
    assert arb.release("a")
    arb.take("b", 1.0)
    arb.connect("b")
    assert arb.disconnect("b") is True  # the holder's socket closed: released
    assert arb.holder(1.0) is None
    assert arb.disconnect("a") is False


def test_second_tab_of_the_same_client_keeps_control_until_the_last_closes() -> None:
    arb = ControlArbiter()
    arb.connect("a")
    arb.connect("a")
    arb.take("a", 0.0)
    assert arb.disconnect("a") is False
    assert arb.holder(0.0) == "a"
    assert arb.disconnect("a") is True


def test_a_script_without_websocket_loses_control_when_idle() -> None:
    arb = ControlArbiter(idle_release_s=10.0)
    arb.take("script", 0.0)
    assert arb.holder(9.0) == "script"
    arb.take("script", 9.0)  # activity refreshes
    assert arb.holder(18.0) == "script"
    assert arb.holder(19.5) is None
    arb.take("browser", 19.5)


def test_a_connected_holder_does_not_expire() -> None:
    arb = ControlArbiter(idle_release_s=1.0)
    arb.connect("a")
    arb.take("a", 0.0)
    assert arb.holder(100.0) == "a"


def test_key_during_mission_takes_manual_and_resume_hands_back() -> None:
    ctl = OperatorControl()
    assert ctl.apply(req("manual", pitch=-0.5), 10.0, "mission") == (
        True,
        "manual control taken, mission paused",
    )
    assert ctl.mode == "manual" and ctl.overrides_mission
    assert ctl.apply(req("manual", roll=0.3), 10.03, "mission") == (True, "teleop")
    assert ctl.command(10.05, 1.0, MISSION) == (0.0, 0.3, 0.0, 0.0)
    assert ctl.apply(req("resume"), 11.0, "mission")[0]
    assert ctl.mode == "mission" and not ctl.overrides_mission
    assert ctl.command(11.0, 1.0, MISSION) is None


def test_deadman_hovers_after_250_ms_without_a_key() -> None:
    ctl = OperatorControl()
    ctl.apply(req("manual", pitch=-0.4), 5.0, "mission")
    assert ctl.command(5.0 + DEADMAN_S - 0.01, 1.0, MISSION) == (-0.4, 0.0, 0.0, 0.0)
    assert not ctl.deadman(5.0 + DEADMAN_S - 0.01)
    assert ctl.deadman(5.0 + DEADMAN_S + 0.01)
    assert ctl.command(5.0 + DEADMAN_S + 0.01, 1.0, MISSION) is None  # hover
    ctl.apply(req("manual", pitch=-0.4), 6.0, "mission")  # a fresh key flies again
    assert ctl.command(6.0, 1.0, MISSION) == (-0.4, 0.0, 0.0, 0.0)


def test_no_climb_at_the_altitude_limit() -> None:
    ctl = OperatorControl()
    ctl.apply(req("manual", gaz=0.8, pitch=-0.2), 0.0, "mission")
    assert ctl.command(0.0, 1.0, MISSION) == (-0.2, 0.0, 0.8, 0.0)
    assert ctl.command(0.0, 2.5, MISSION) == (-0.2, 0.0, 0.0, 0.0)  # the fence's ceiling
    ctl.apply(req("manual", gaz=0.8), 0.1, "mission")
    assert ctl.command(0.1, 3.2, MISSION) is None  # nothing left but the climb: hover


def estimate(x: float, y: float, vx: float, vy: float) -> StateEstimate:
    return StateEstimate(0.0, x, y, vx, vy, 0.0, 0.0, vx, vy, 0.01, 0.01, True)


def test_workspace_limit_brakes_before_the_fence_and_lets_the_drone_back_in() -> None:
    ctl = OperatorControl()
    ctl.apply(req("manual", roll=0.6), 0.0, "mission")  # right = world -y; y_min is -1.5
    assert ctl.command(0.0, 1.0, MISSION, estimate(0.0, 0.0, 0.0, -0.5)) == (0.0, 0.6, 0.0, 0.0)
    # 1 m/s towards the fence 0.3 m away: the braking point is outside, hover.
    assert ctl.command(0.0, 1.0, MISSION, estimate(0.0, -1.2, 0.0, -1.0)) is None
    # Flying back in is allowed from there.
    ctl.apply(req("manual", roll=-0.6), 0.01, "mission")
    assert ctl.command(0.01, 1.0, MISSION, estimate(0.0, -1.2, 0.0, -1.0)) == (0.0, -0.6, 0.0, 0.0)
    # At yaw 90 deg (nose to +y), forward is world +y: pushing forward near y_max is refused.
    ctl.apply(req("manual", pitch=-0.5), 0.02, "mission")
    near_ymax = estimate(0.0, 2.45, 0.0, 0.5)
    assert ctl.command(0.02, 1.0, MISSION, near_ymax, yaw_rad=1.5708) is None
    assert ctl.command(0.02, 1.0, MISSION, near_ymax, yaw_rad=0.0) == (-0.5, 0.0, 0.0, 0.0)


def test_space_in_manual_centres_the_sticks_and_in_mission_pauses() -> None:
    ctl = OperatorControl()
    assert ctl.apply(req("hover"), 0.0, "mission") == (True, "mission paused, hover")
    assert ctl.mode == "paused" and ctl.command(0.0, 1.0, MISSION) is None
    ctl.apply(req("manual", yaw=0.5), 0.1, "mission")
    assert ctl.apply(req("hover"), 0.2, "mission") == (True, "manual: sticks centred, hover")
    assert ctl.mode == "manual" and ctl.command(0.2, 1.0, MISSION) is None


@pytest.mark.parametrize(
    ("action", "phase", "mode", "waiting", "refused"),
    [
        ("manual", "takeoff", "mission", False, True),
        ("manual", "mission", "mission", False, False),
        ("pause", "landing", "mission", False, True),
        ("resume", "mission", "mission", False, True),
        ("resume", "mission", "paused", False, False),
        ("takeoff", "preflight", "mission", True, False),
        ("takeoff", "preflight", "mission", False, True),  # fly takes off by itself
        ("takeoff", "mission", "mission", True, True),
        ("land", "mission", "manual", False, False),
        ("land", "done", "mission", False, True),
        ("emergency", "landing", "mission", False, False),
        ("emergency", "preflight", "mission", False, True),
        ("emergency", "done", "mission", False, True),
    ],
)
def test_refusal_table(action: str, phase: str, mode: str, waiting: bool, refused: bool) -> None:
    assert (refusal(action, phase, mode, waiting) is not None) is refused


def test_a_refused_request_changes_nothing() -> None:
    ctl = OperatorControl(wait_for_takeoff=True)
    before = ctl.status(0.0)
    assert ctl.apply(req("manual", pitch=-1.0), 0.0, "preflight")[0] is False
    assert ctl.apply(req("emergency"), 0.0, "preflight")[0] is False
    assert ctl.status(0.0) == before
    assert ctl.apply(req("takeoff"), 0.0, "preflight") == (True, "take off once the take-off gate passes")
    assert not ctl.holds_on_ground()


def test_land_and_emergency_are_latched_for_the_supervisor() -> None:
    ctl = OperatorControl()
    assert ctl.apply(req("land"), 0.0, "mission")[0] and ctl.land_requested
    assert ctl.apply(req("emergency"), 0.1, "landing")[0] and ctl.cut_requested


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"action": "fly"}, "action: got 'fly'"),
        ({"action": "manual", "pitch": 1.5}, r"pitch: got 1.5, expected a number in \[-1, 1\]"),
        ({"action": "manual", "roll": float("nan")}, "roll: got nan"),
        ({"action": "manual", "gaz": True}, "gaz: got True"),
    ],
)
def test_bad_requests_cannot_exist(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(CommandError, match=match):
        OperatorRequest(time_s=0.0, **kwargs)  # type: ignore[arg-type]


def test_the_queue_is_bounded_and_drained_in_order() -> None:
    ctl = OperatorControl()
    for i in range(1100):
        ctl.submit(OperatorRequest("manual", float(i), pitch=0.0))
    drained = ctl.drain()
    assert len(drained) == 1024 and ctl.dropped == 76
    assert [r.time_s for r in drained[:2]] == [76.0, 77.0]
    assert ctl.drain() == []
