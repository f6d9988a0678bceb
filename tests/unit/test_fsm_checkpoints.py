"""The FSM's checkpoint evidence (issue 11): counted on the competition's measured samples, never on
the delay-predicted state it controls; a checkpoint passed outside its circle is flown back to;
every wait is bounded (attempts, then FAILED with a reason)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.control.fsm import FsmEvent, FsmParams, FsmState, TrajectoryFsm
from groundstation.control.geometry import build_route
from groundstation.control.planner import PlannerParams, SpeedPlan
from groundstation.mission import KinematicLimits

SQUARE = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]
PIVOT = [(0.0, 0.0), (3.0, 0.0), (0.0, 0.3)]  # a near-reversal: flown through its checkpoint
RADIUS = 0.1


def _fsm(
    points: list[tuple[float, float]] = SQUARE,
    *,
    measured: bool = True,
    hover_max_s: float = 10.0,
    checkpoint_attempts: int = 4,
) -> TrajectoryFsm:
    route = build_route(points, d_m=0.05)
    plan = SpeedPlan(route, KinematicLimits(), PlannerParams(model_accel=False))
    params = FsmParams(hover_max_s=hover_max_s, checkpoint_attempts=checkpoint_attempts)
    fsm = TrajectoryFsm(route, plan, RADIUS, params)
    fsm.count_on_measured = measured
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)  # at rest on the start: settled, first leg
    return fsm


class Competition:
    """The competition's counter, written from its rule: one checkpoint per measured sample, when
    the sample is within the radius of the current one (0: the first after the start)."""

    def __init__(self, points: list[tuple[float, float]]) -> None:
        self.targets = points[1:]
        self.index = 0

    def sample(self, x: float, y: float) -> None:
        if self.index < len(self.targets) and math.dist((x, y), self.targets[self.index]) <= RADIUS:
            self.index += 1


def _inside_corner(d: float) -> tuple[float, float]:
    """A point ``d`` from SQUARE's first corner (4, 0), on the inside of the turn."""
    return (4.0 - d / math.sqrt(2.0), d / math.sqrt(2.0))


def test_predicted_inside_but_measured_outside_does_not_count_and_comes_back() -> None:
    fsm = _fsm()
    comp = Competition(SQUARE)
    corner = fsm.route.corners[1]
    assert corner is not None
    assert fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0).state is FsmState.TURN

    def tick(now: float, controlled: tuple[float, float], measured: tuple[float, float]) -> FsmState:
        comp.sample(*measured)
        fsm.observe_measured(*measured)
        state = fsm.step(now, controlled[0], controlled[1], 0.2, 0.2).state
        assert fsm.target_index - 1 == comp.index  # never disagree on the next checkpoint
        return state

    # The predicted state passes 5 cm from the checkpoint, the measurement 0.12 m (outside).
    assert tick(1.1, corner.midpoint, _inside_corner(0.12)) is FsmState.TURN
    assert fsm.target_index == 1
    # The arc ends on the predicted state: fly on, the lagging measurement has not passed it yet.
    assert tick(1.2, (4.0, corner.tangent_m + 0.01), (3.95, 0.10)) is FsmState.STRAIGHT
    assert fsm.segment_index == 1 and fsm.target_index == 1
    # The measurement recedes on the outgoing leg without having entered: back to the checkpoint.
    assert tick(1.3, (4.0, 0.5), (3.95, 0.25)) is FsmState.HOVER
    assert fsm.events[-1][2] is FsmEvent.MISSED
    assert fsm.hover_point == (4.0, 0.0) and fsm.attempts == 1
    assert tick(1.4, (3.98, 0.05), (3.96, 0.06)) is FsmState.HOVER  # 0.072 m: enters, not settled
    assert fsm.target_index == 2 and fsm.attempts == 0
    assert tick(1.5, (4.0, 0.01), (4.0, 0.01)) is FsmState.STRAIGHT  # settled: resume the leg
    assert fsm.segment_index == 1


def test_the_same_pass_counts_on_the_state_when_no_measurement_is_fed() -> None:
    """Without the runner's measured samples the state passed to ``step`` is the evidence (as in
    the closed-loop studies): the same 5 cm pass counts there."""
    fsm = _fsm(measured=False)
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.step(1.1, corner.midpoint[0], corner.midpoint[1], 0.2, 0.2)
    assert fsm.target_index == 2


def test_a_measurement_that_lags_but_enters_costs_no_hover() -> None:
    fsm = _fsm()
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.observe_measured(3.7, 0.0)  # 0.3 m behind the predicted state
    fsm.step(1.1, corner.midpoint[0], corner.midpoint[1], 0.2, 0.2)
    fsm.observe_measured(3.85, 0.0)
    assert fsm.step(1.2, 4.0, corner.tangent_m + 0.01, 0.0, 0.3).state is FsmState.STRAIGHT
    assert fsm.target_index == 1  # flown on, not confirmed yet
    fsm.observe_measured(*_inside_corner(0.06))
    assert fsm.target_index == 2
    fsm.observe_measured(3.97, 0.3)
    assert fsm.step(1.3, 4.0, 0.6, 0.0, 0.3).state is FsmState.STRAIGHT
    assert FsmEvent.MISSED not in [e[2] for e in fsm.events]


def test_a_pivot_turns_away_on_the_prediction_but_counts_on_the_measurement() -> None:
    fsm = _fsm(PIVOT)
    assert fsm.plan.is_pivot(1)
    fsm.observe_measured(2.85, 0.0)  # 0.15 m short: lags the predicted state
    ref = fsm.step(1.0, 2.95, 0.0, 0.1, 0.0)  # predicted 5 cm from the checkpoint
    assert ref.segment_index == 1 and fsm.target_index == 1  # turned away, not counted
    fsm.observe_measured(2.97, 0.01)
    assert fsm.target_index == 2
    # Again, but the measurement turns back 0.12 m short and recedes: back to the pivot.
    fsm = _fsm(PIVOT)
    fsm.observe_measured(2.85, 0.0)
    fsm.step(1.0, 2.95, 0.0, 0.1, 0.0)
    fsm.observe_measured(2.88, 0.0)
    fsm.observe_measured(2.7, 0.05)
    ref = fsm.step(1.1, 2.5, 0.1, -0.5, 0.0)
    assert ref.state is FsmState.HOVER and fsm.hover_point == (3.0, 0.0)
    assert ref.target_index == 1 and ref.segment_index == 1


def test_off_track_while_unconfirmed_hovers_over_the_checkpoint_not_the_track() -> None:
    """The leg to resume starts at the unconfirmed checkpoint: hovering at the track's nearest
    point would wait there for ever (the resume needs the checkpoint)."""
    fsm = _fsm()
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.step(1.05, corner.midpoint[0], corner.midpoint[1], 0.2, 0.2)
    fsm.observe_measured(3.8, 0.0)
    fsm.step(1.1, 4.0, corner.tangent_m + 0.01, 0.0, 0.3)
    assert fsm.state is FsmState.STRAIGHT and fsm.target_index == 1
    ref = fsm.step(1.2, 5.5, 1.0, 0.0, 0.0)  # 1.5 m off the second leg
    assert ref.state is FsmState.HOVER
    assert fsm.hover_point == (4.0, 0.0)
    assert (ref.dx_m, ref.dy_m) == pytest.approx((-1.5, -1.0))


def _hover_over(fsm: TrajectoryFsm, bias: tuple[float, float], t0: float, t_end: float) -> float:
    """Hold the hover point exactly (the controlled state) while the measurement reads it offset by
    ``bias``; 0.1 s ticks until ``t_end`` or until the machine leaves HOVER; the time it stopped."""
    now = t0
    while now < t_end and fsm.state is FsmState.HOVER:
        hx, hy = fsm.hover_point
        fsm.observe_measured(hx + bias[0], hy + bias[1])
        fsm.step(now, hx, hy, 0.0, 0.0)
        now += 0.1
    return now


def test_a_turn_the_controlled_state_did_not_enter_either_goes_back_at_once() -> None:
    """Nothing to wait for: the predicted state itself stayed outside the margin circle."""
    fsm = _fsm()
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.step(1.05, *_inside_corner(0.09), 0.2, 0.2)  # 9 cm: outside the 8 cm margin circle
    fsm.observe_measured(3.8, 0.0)  # the measurement lags, not past yet
    ref = fsm.step(1.1, 4.0, corner.tangent_m + 0.01, 0.0, 0.3)
    assert ref.state is FsmState.HOVER and fsm.hover_point == (4.0, 0.0)
    assert fsm.events[-1][2] is FsmEvent.MISSED


def test_a_turn_counted_only_at_the_rim_is_hovered_over_once() -> None:
    """The measurement grazed the circle (9.9 cm: the competition counts it) and the controlled
    state never came within the margin either: the true path may be outside. The FSM agrees with
    the count, and hovers over the checkpoint once (resuming as soon as settled) before flying on."""
    fsm = _fsm()
    comp = Competition(SQUARE)
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    rim = _inside_corner(0.099)
    comp.sample(*rim)
    fsm.observe_measured(*rim)
    assert fsm.target_index - 1 == comp.index == 1
    fsm.step(1.05, *_inside_corner(0.095), 0.2, 0.2)
    ref = fsm.step(1.1, 4.0, corner.tangent_m + 0.01, 0.0, 0.3)
    assert ref.state is FsmState.HOVER and fsm.hover_point == (4.0, 0.0)
    assert ref.target_index == 2 and fsm.failure is None  # counted: no attempt spent
    ref = fsm.step(1.2, 4.0, 0.01, 0.0, 0.1)  # settled over it: the next leg
    assert ref.state is FsmState.STRAIGHT and ref.segment_index == 1
    # Entered with the margin (by the controlled state): no hover.
    fsm = _fsm()
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.observe_measured(*rim)
    fsm.step(1.05, corner.midpoint[0], corner.midpoint[1], 0.2, 0.2)
    assert fsm.step(1.1, 4.0, corner.tangent_m + 0.01, 0.0, 0.3).state is FsmState.STRAIGHT


def _missed_first_corner(fsm: TrajectoryFsm) -> None:
    corner = fsm.route.corners[1]
    assert corner is not None
    fsm.step(1.0, corner.entry[0] + 0.001, 0.0, 0.3, 0.0)
    fsm.observe_measured(*_inside_corner(0.15))
    fsm.step(1.1, 4.0, corner.tangent_m + 0.01, 0.0, 0.3)
    fsm.observe_measured(3.9, 0.4)
    fsm.step(1.2, 4.0, 0.4, 0.0, 0.3)
    assert fsm.state is FsmState.HOVER and fsm.attempts == 1


def test_an_unreachable_checkpoint_is_given_up_after_bounded_attempts() -> None:
    fsm = _fsm(hover_max_s=2.0, checkpoint_attempts=3)
    _missed_first_corner(fsm)
    # The measurement reads 0.5 m off whatever is flown: no re-aim can bring it in.
    stopped = _hover_over(fsm, (0.0, 0.5), 1.3, 60.0)
    assert fsm.state is FsmState.FAILED and not fsm.done
    assert stopped < 1.3 + 3 * 2.0 + 1.0  # three attempts: the miss, then two hover periods
    assert [e[2] for e in fsm.events].count(FsmEvent.RETRY) == 2
    assert fsm.events[-1][2] is FsmEvent.GIVE_UP
    assert fsm.failure is not None and "checkpoint 1 not reached after 3 attempts" in fsm.failure
    ref = fsm.step(stopped + 0.1, 4.0, 0.0, 0.0, 0.0)  # holds: hover references, no transition
    assert ref.state is FsmState.FAILED and (ref.vx_mps, ref.vy_mps) == (0.0, 0.0)
    assert fsm.target_index == 1


def test_a_steady_measured_offset_is_re_aimed_out() -> None:
    """Held exactly over the checkpoint, the measurement reads 0.12 m beside it (a filter bias):
    after ``hover_max_s`` the hover point is moved by the measured offset (capped at the radius)
    and the checkpoint is reached on the next attempt."""
    fsm = _fsm(hover_max_s=2.0)
    _missed_first_corner(fsm)
    stopped = _hover_over(fsm, (0.0, 0.12), 1.3, 30.0)
    assert fsm.state is FsmState.STRAIGHT and fsm.target_index == 2
    assert [e[2] for e in fsm.events].count(FsmEvent.RETRY) == 1
    assert 1.3 + 2.0 <= stopped < 1.3 + 4.0
    assert fsm.failure is None


coord = st.floats(-0.3, 0.3, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 3), coord, coord, coord, coord, st.booleans()), min_size=1, max_size=120
    )
)
def test_the_fsm_and_the_competition_never_disagree(
    samples: list[tuple[int, float, float, float, float, bool]],
) -> None:
    """Any sequence of controlled states and measured samples near the checkpoints (some ticks
    without a sample): the FSM's next checkpoint is the competition's, and no event is illegal."""
    fsm = _fsm(hover_max_s=1.0, checkpoint_attempts=2)
    comp = Competition(SQUARE)
    now = 0.0
    for k, cx, cy, mx, my, fresh in samples:
        base = SQUARE[k]
        now += 0.1
        if fresh:
            comp.sample(base[0] + mx, base[1] + my)
            fsm.observe_measured(base[0] + mx, base[1] + my)
        fsm.step(now, base[0] + cx, base[1] + cy, 0.5, 0.0)
        assert fsm.target_index - 1 == comp.index
        if fsm.state is not FsmState.FAILED:  # failed: the runner has aborted the mission
            assert fsm.done == (comp.index == len(comp.targets))


def test_the_last_checkpoint_flown_back_to_is_held_until_reached() -> None:
    """Past the last checkpoint there is no leg to resume: the hover waits for it (bounded), rather
    than settling into a straight that never comes back to it."""
    line = [(0.0, 0.0), (4.0, 0.0)]
    fsm = _fsm(line, hover_max_s=2.0, checkpoint_attempts=2)
    fsm.observe_measured(4.0, 0.15)
    ref = fsm.step(1.0, 4.35, 0.15, 0.5, 0.0)  # 0.35 m past it, measured 0.15 m beside it
    assert ref.state is FsmState.HOVER and fsm.hover_point == (4.0, 0.0)
    ref = fsm.step(1.1, 4.0, 0.0, 0.0, 0.0)  # settled over it on the controlled state
    assert ref.state is FsmState.HOVER  # ... but not reached: hold
    stopped = _hover_over(fsm, (0.0, 0.5), 1.2, 30.0)
    assert fsm.state is FsmState.FAILED and stopped < 1.2 + 2 * 2.0 + 1.0
    fsm2 = _fsm(line)
    fsm2.observe_measured(4.0, 0.15)
    fsm2.step(1.0, 4.35, 0.15, 0.5, 0.0)
    fsm2.observe_measured(4.02, 0.03)
    assert fsm2.step(1.1, 4.0, 0.0, 0.0, 0.0).state is FsmState.DONE


def test_a_pivot_counted_at_the_rim_waits_for_the_margin_bounded() -> None:
    fsm = _fsm(PIVOT)
    fsm.observe_measured(2.901, 0.0)  # 9.9 cm: counted, as the competition does
    assert fsm.target_index == 2
    ref = fsm.step(1.0, 2.91, 0.0, 0.1, 0.0)  # the controlled state is 9 cm short too: keep coming
    assert ref.segment_index == 0 and ref.state is FsmState.STRAIGHT
    ref = fsm.step(1.1, 2.95, 0.0, 0.1, 0.0)  # within the margin: turn away
    assert ref.segment_index == 1
    # Held at the rim (a steady push): it turns away after settle_timeout_s all the same.
    fsm = _fsm(PIVOT)
    fsm.step(0.5, 2.9, 0.0, 0.1, 0.0)
    fsm.observe_measured(2.901, 0.0)
    now = 0.6
    while fsm.segment_index == 0 and now < 20.0:
        fsm.observe_measured(2.901, 0.0)
        fsm.step(now, 2.91, 0.0, 0.0, 0.0)
        now += 0.1
    assert fsm.segment_index == 1 and 0.5 + 4.0 <= now < 0.5 + 5.0
