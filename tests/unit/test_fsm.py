"""The Fig. 10 FSM: table-driven transitions, orthogonal references, the competition's bookkeeping."""

from __future__ import annotations

import math

import pytest

from groundstation.control.fsm import (
    TRANSITIONS,
    FsmError,
    FsmEvent,
    FsmParams,
    FsmState,
    TrajectoryFsm,
)
from groundstation.control.geometry import build_route
from groundstation.control.planner import PlannerParams, SpeedPlan
from groundstation.mission import KinematicLimits

SQUARE = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]


def _fsm(points: list[tuple[float, float]] = SQUARE, d: float = 0.05) -> TrajectoryFsm:
    route = build_route(points, d_m=d)
    plan = SpeedPlan(route, KinematicLimits(), PlannerParams(model_accel=False))
    return TrajectoryFsm(route, plan, 0.1, FsmParams())


def test_table_covers_the_paper_states() -> None:
    states = {s for s, _ in TRANSITIONS} | set(TRANSITIONS.values())
    assert states == set(FsmState)
    # Every state but DONE can reach DONE; DONE is terminal, and so is FAILED (the runner lands).
    assert not [k for k in TRANSITIONS if k[0] in (FsmState.DONE, FsmState.FAILED)]
    assert [k for k, v in TRANSITIONS.items() if v is FsmState.FAILED] == [(FsmState.HOVER, FsmEvent.GIVE_UP)]


def test_unlisted_event_is_an_error() -> None:
    fsm = _fsm()
    fsm.start(0.0)
    assert fsm.state is FsmState.HOVER
    with pytest.raises(FsmError, match="turn_entry"):
        fsm._fire(FsmEvent.TURN_ENTRY)  # HOVER has no turn entry


def test_starts_hovering_then_follows_the_first_leg() -> None:
    fsm = _fsm()
    ref = fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)  # at rest on the start: settled at once
    assert ref.state is FsmState.STRAIGHT
    assert [e[2] for e in fsm.events] == [FsmEvent.START, FsmEvent.SETTLED]
    assert ref.target_index == 1 and ref.segment_index == 0


def test_straight_references_are_orthogonal() -> None:
    fsm = _fsm()
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm.step(0.1, 2.0, 0.3, 1.0, 0.0)  # 0.3 m left of the first leg
    assert ref.state is FsmState.STRAIGHT
    assert (ref.dx_m, ref.dy_m) == pytest.approx((0.0, -0.3))  # to the nearest segment point
    assert ref.vy_mps == 0.0 and ref.vx_mps > 0.0  # along the leg: Eq. 3
    assert ref.dx_m * ref.vx_mps + ref.dy_m * ref.vy_mps == pytest.approx(0.0)
    assert ref.along == (1.0, 0.0)


def test_off_track_hovers_at_the_projection_and_resumes() -> None:
    fsm = _fsm()
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm.step(0.1, 2.0, 1.5, 0.0, 0.0)  # 1.5 m off the line (limit 1 m)
    assert ref.state is FsmState.HOVER
    assert fsm.hover_point == pytest.approx((2.0, 0.0))
    assert (ref.vx_mps, ref.vy_mps) == (0.0, 0.0)  # Eq. 2
    assert (ref.dx_m, ref.dy_m) == pytest.approx((0.0, -1.5))
    ref = fsm.step(0.2, 2.01, 0.01, 0.0, 0.0)  # back, slow: resume the same leg
    assert ref.state is FsmState.STRAIGHT and ref.segment_index == 0


def test_turn_then_next_leg_and_bookkeeping() -> None:
    fsm = _fsm()
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    corner = fsm.route.corners[1]
    assert corner is not None
    # Reach the turn entry on the first leg.
    ref = fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    assert ref.state is FsmState.TURN
    # On the arc: position error to the nearest arc point, speed along the tangent (Eq. 4).
    mid = corner.midpoint
    ref = fsm.step(1.1, mid[0], mid[1], 0.2, 0.2)
    assert ref.state is FsmState.TURN
    assert math.hypot(ref.dx_m, ref.dy_m) == pytest.approx(0.0, abs=1e-9)
    v_turn = fsm.plan.turn_speed(1)
    assert math.hypot(ref.vx_mps, ref.vy_mps) == pytest.approx(v_turn)
    assert ref.vx_mps == pytest.approx(ref.vy_mps)  # 45 deg through a right-angle turn
    assert ref.target_index == 2  # the midpoint is 5 cm from (4, 0): reached
    # Past the exit tangent point: the next leg.
    ref = fsm.step(1.2, 4.0, corner.tangent_m + 0.01, 0.0, 0.3)
    assert ref.state is FsmState.STRAIGHT and ref.segment_index == 1


def test_a_turn_that_misses_the_checkpoint_goes_back_to_it() -> None:
    fsm = _fsm()
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    # Cut the corner by 0.15 m: the arc ends but the 0.1 m circle was never entered.
    ref = fsm.step(1.1, 3.85, 0.3, 0.0, 0.3)
    assert ref.state is FsmState.HOVER
    assert fsm.hover_point == (4.0, 0.0)
    assert ref.target_index == 1
    # Hovering next to it but outside the circle: no resume.
    ref = fsm.step(1.2, 3.88, 0.05, 0.0, 0.0)
    assert ref.state is FsmState.HOVER and ref.target_index == 1
    ref = fsm.step(1.3, 3.99, 0.0, 0.0, 0.0)  # within 0.1 m: reached; within 5 cm: settled
    assert ref.target_index == 2
    assert ref.state is FsmState.STRAIGHT and ref.segment_index == 1


def test_one_checkpoint_per_step_and_done_at_the_last() -> None:
    fsm = _fsm([(0.0, 0.0), (0.5, 0.0), (0.55, 0.0)], d=0.01)
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm.step(0.1, 0.54, 0.0, 0.0, 0.0)  # within 0.1 m of both targets
    assert ref.target_index == 2 and not ref.done  # the competition advances one per sample
    ref = fsm.step(0.2, 0.54, 0.0, 0.0, 0.0)
    assert ref.done and ref.state is FsmState.DONE and ref.target_index == 3
    assert fsm.hover_point == (0.55, 0.0)
    assert (ref.vx_mps, ref.vy_mps) == (0.0, 0.0)


def test_pivot_corner_needs_the_checkpoint() -> None:
    # A near-reversal: radius far below min_arc_radius_m, so it is flown through the checkpoint.
    pts = [(0.0, 0.0), (3.0, 0.0), (0.0, 0.3)]
    fsm = _fsm(pts)
    assert fsm.plan.is_pivot(1)
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm.step(1.0, 2.85, 0.0, 0.2, 0.0)
    assert ref.state is FsmState.STRAIGHT and ref.segment_index == 0  # no turn state for a pivot
    ref = fsm.step(1.1, 2.97, 0.0, 0.1, 0.0)  # inside the circle: next leg
    assert ref.segment_index == 1 and ref.target_index == 2
    # Overshoot a pivot without entering its circle: hover back to it.
    fsm2 = _fsm(pts)
    fsm2.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm2.step(1.0, 3.35, 0.12, 0.5, 0.0)
    assert ref.state is FsmState.HOVER and fsm2.hover_point == (3.0, 0.0)


def test_past_the_last_checkpoint_the_whole_position_loop_brings_it_back() -> None:
    """A following wind can hold the drone just past the last checkpoint, short of the overshoot
    test and outside its circle: the reference must pull it back along the track too (it stayed
    0.25 m past cea2012's last checkpoint for ever in a 0.5 m/s draught)."""
    fsm = _fsm([(0.0, 0.0), (4.0, 0.0)])
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = fsm.step(0.1, 4.2, 0.05, 0.0, 0.0)  # 0.2 m past the end, outside the 0.1 m circle
    assert ref.state is FsmState.STRAIGHT and not ref.done
    assert ref.along is None  # no along-track projection of the correction
    assert (ref.dx_m, ref.dy_m) == pytest.approx((-0.2, -0.05))  # back to the checkpoint itself
    assert (ref.vx_mps, ref.vy_mps) == (0.0, 0.0)
