"""The last checkpoint (issue 11, control/fsm.py): the approach presses a cross-track error that
threatens its circle, and the mission ends margin-deep in it, not on its rim."""

from __future__ import annotations

import math

import pytest

from groundstation.control.fsm import FinishGate, FsmParams, FsmState, TrajectoryFsm
from groundstation.control.geometry import build_route
from groundstation.control.planner import PlannerParams, SpeedPlan
from groundstation.mission import KinematicLimits


def _approach(gate: FinishGate, start: tuple[float, float], step: tuple[float, float], n: int) -> int | None:
    """Samples along a straight line every 10 ms; the index at which the gate ends the mission."""
    for k in range(n):
        x, y = start[0] + k * step[0], start[1] + k * step[1]
        if gate.observe(k * 0.01, x, y):
            return k
    return None


def test_a_straight_approach_ends_margin_deep() -> None:
    gate = FinishGate((0.0, 0.0), 0.1, 0.015, now=0.0)
    # Counted at the rim (0.0999 m), flying at 2.5 m/s (25 mm per sample) straight at the centre.
    k = _approach(gate, (-0.0999, 0.0), (0.025, 0.0), 20)
    assert k == 1  # 0.0749 m from the centre: the first sample 15 mm inside


def test_an_approach_off_the_centre_ends_at_its_closest() -> None:
    # A chord 0.095 m from the centre never gets 15 mm inside: it ends once the samples recede.
    gate = FinishGate((0.0, 0.0), 0.1, 0.015, now=0.0)
    y = 0.095
    x0 = -math.sqrt(0.1**2 - y**2) + 1e-4
    k = _approach(gate, (x0, y), (0.005, 0.0), 200)
    assert k is not None
    x_end = x0 + k * 0.005
    assert math.hypot(x_end, y) > gate.closest_m + gate.hysteresis_m  # past its closest, receding
    assert gate.closest_m == pytest.approx(y, abs=1e-4)  # the closest approach was seen


def test_a_hovering_drone_ends_on_the_time_bound() -> None:
    gate = FinishGate((0.0, 0.0), 0.1, 0.015, now=5.0, max_s=1.0)
    assert not gate.observe(5.0, 0.099, 0.0)
    assert not gate.observe(5.5, 0.0985, 0.0)
    assert gate.observe(6.0, 0.0985, 0.0)


def test_zero_margin_ends_on_the_count() -> None:
    gate = FinishGate((0.0, 0.0), 0.1, 0.0, now=0.0)
    assert gate.observe(0.0, 0.0999, 0.0)


def test_profile_key() -> None:
    assert FsmParams().finish_margin_m == pytest.approx(0.015)
    with pytest.raises(ValueError, match="finish_margin_m"):
        FsmParams(finish_margin_m=-0.01)


def _line_fsm() -> TrajectoryFsm:
    """One straight leg (0, 0) -> (5, 0): its end is the last checkpoint, counted on measurement."""
    points = [(0.0, 0.0), (5.0, 0.0)]
    route = build_route(points, d_m=0.05)
    plan = SpeedPlan(route, KinematicLimits(), PlannerParams(model_accel=False, end_speed_mps=2.0))
    fsm = TrajectoryFsm(route, plan, 0.1, FsmParams())
    fsm.count_on_measured = True
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)  # at rest on the start: settled, the leg
    assert fsm.state is FsmState.STRAIGHT
    return fsm


@pytest.mark.parametrize(
    ("x", "cross", "gain"),
    [
        (2.0, 0.09, 1.0),  # 3 m out: the approach zone has not begun
        (4.0, 0.03, 1.0),  # inside the zone, well within the inner circle: as planned
        (4.0, 0.0425, 1.0),  # at the onset (half the inner radius 0.085)
        (4.0, 0.06375, 2.0),  # halfway to the inner radius: 1 + 2 * 0.5
        (4.0, 0.085, 3.0),  # at the inner radius and beyond: 1 + approach_error_gain
        (4.5, 0.2, 3.0),
    ],
)
def test_the_last_approach_presses_a_threatening_cross_error(x: float, cross: float, gain: float) -> None:
    fsm = _line_fsm()
    ref = fsm.step(1.0, x, cross, 1.5, 0.0)
    assert fsm.state is FsmState.STRAIGHT
    assert ref.dy_m == pytest.approx(-gain * cross)
    assert ref.dx_m == pytest.approx(0.0)
    assert math.hypot(ref.vx_mps, ref.vy_mps) > 0.0  # pressed, not braked


def test_pressing_stops_once_the_last_checkpoint_is_counted() -> None:
    fsm = _line_fsm()
    fsm.step(1.0, 4.95, 0.08, 1.5, 0.0)
    fsm.observe_measured(4.95, 0.08)  # inside the circle: counted
    ref = fsm.step(1.03, 4.97, 0.08, 1.5, 0.0)
    assert fsm.done
    assert ref.dy_m == pytest.approx(-0.08)  # the hold on the checkpoint, as designed
