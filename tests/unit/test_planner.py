"""Speed planner: direction-dependent limits, braking for turns, the drive limits of the model."""

from __future__ import annotations

import math

import pytest

from groundstation.control.geometry import build_route
from groundstation.control.planner import (
    AxisDrive,
    PlannerParams,
    SpeedPlan,
    direction_limits,
    model_accel_limits,
)
from groundstation.mission import KinematicLimits

LIMITS = KinematicLimits()  # 3.3 / 2.2 m/s, 2.0 / 0.9 m/s^2
CEA = [(0.0, 0.0), (12.0, 0.0), (12.0, 5.0), (7.0, -5.0), (-1.0, 4.0), (-6.0, -5.0), (-2.0, 0.0)]
PLAIN = PlannerParams(model_accel=False, speed_lag_s=0.0)


def test_direction_limits_follow_the_box() -> None:
    assert direction_limits((1.0, 0.0), LIMITS) == (3.3, 2.0)
    assert direction_limits((0.0, -1.0), LIMITS) == (2.2, 0.9)
    c = math.sqrt(0.5)
    v, a = direction_limits((c, c), LIMITS)
    # Along the diagonal the y axis binds both: |vy| = v c <= 2.2, |ay| = a c <= 0.9.
    assert v == pytest.approx(2.2 / c)
    assert a == pytest.approx(0.9 / c)


def test_model_accel_limits() -> None:
    drives = (AxisDrive(lag_s=1.0, speed_max_mps=3.0), AxisDrive(lag_s=3.0, speed_max_mps=2.0))
    acc, brk = model_accel_limits((0.0, 1.0), 0.5, drives)
    assert acc == pytest.approx((2.0 - 0.5) / 3.0)  # (u_max - v) / T
    assert brk == pytest.approx((2.0 + 0.5) / 3.0)  # (u_max + v) / T
    acc0, _ = model_accel_limits((0.0, 1.0), 2.5, drives)
    assert acc0 == 0.0  # beyond the top speed nothing is left to accelerate with


def test_straight_profile_accelerates_cruises_and_brakes() -> None:
    route = build_route([(0.0, 0.0), (12.0, 0.0), (12.0, 5.0)], d_m=0.05)
    plan = SpeedPlan(route, LIMITS, PLAIN)
    seg = plan.segments[0]
    assert seg.v_cap_mps == pytest.approx(0.8 * 3.3)
    assert seg.accel_mps2 == pytest.approx(0.8 * 2.0)
    # Start: the ramp from the floor speed; middle: the cruise cap; end: the turn speed.
    assert plan.planned_speed(0, 0.0) == pytest.approx(PLAIN.start_speed_mps, abs=0.02)
    assert plan.planned_speed(0, 6.0) == pytest.approx(seg.v_cap_mps)
    corner = route.corners[1]
    assert corner is not None
    v_turn = math.sqrt(corner.radius_m * 0.8 * 0.9)  # sqrt(R a_max), a of the slower axis
    assert plan.turn_speed(1) == pytest.approx(v_turn)
    assert plan.planned_speed(0, seg.s_end_m) == pytest.approx(v_turn, abs=0.02)
    # Everywhere the plan is reachable: v^2 grows/falls no faster than 2 a per metre.
    s = 0.0
    prev = plan.planned_speed(0, 0.0)
    while s < seg.s_end_m:
        s += 0.05
        v = plan.planned_speed(0, s)
        assert abs(v * v - prev * prev) <= 2 * seg.accel_mps2 * 0.05 * 1.05 + 1e-9
        prev = v


def test_lag_term_brakes_earlier() -> None:
    route = build_route([(0.0, 0.0), (12.0, 0.0), (12.0, 5.0)], d_m=0.05)
    lagged = SpeedPlan(route, LIMITS, PlannerParams(model_accel=False, speed_lag_s=1.0))
    no_lag = SpeedPlan(route, LIMITS, PLAIN)
    assert lagged.planned_speed(0, 10.5) < no_lag.planned_speed(0, 10.5)
    # Braking starts earlier by lag * v and the plan stays monotonic while braking.
    prev = math.inf
    for i in range(200):
        s = 8.0 + i * (lagged.segments[0].s_end_m - 8.0) / 199
        v = lagged.planned_speed(0, s)
        assert v <= prev + 1e-12
        prev = v


def test_backward_pass_caps_a_turn_before_a_short_leg() -> None:
    # A fast, open corner followed by a 0.6 m leg ending at a sharp corner: the open corner may not
    # be flown faster than the short leg can brake from.
    pts = [(0.0, 0.0), (10.0, 0.0), (10.6, 0.06), (0.0, 0.1)]
    route = build_route(pts, d_m=0.05)
    plan = SpeedPlan(route, LIMITS, PLAIN)
    seg = plan.segments[1]
    reachable = math.sqrt(seg.v_end_mps**2 + 2 * seg.accel_mps2 * max(0.0, seg.s_end_m - seg.s_start_m))
    assert plan.turn_speed(1) <= reachable + 0.05


def test_sharp_corners_are_pivots() -> None:
    route = build_route(CEA, d_m=0.05)
    plan = SpeedPlan(route, LIMITS, PlannerParams(min_arc_radius_m=0.03))
    # (12, 5) and (-6, -5) have radii of 15 mm and 5 mm at d = 5 cm.
    assert [plan.is_pivot(k) for k in range(1, 6)] == [False, True, False, False, True]
    assert plan.turn_speed(2) == pytest.approx(PlannerParams().pivot_speed_mps)
    assert plan.segments[1].s_end_m == pytest.approx(5.0)  # a pivot is flown to the checkpoint


def test_drive_limits_slow_the_plan_down() -> None:
    route = build_route(CEA, d_m=0.05)
    plain = SpeedPlan(route, LIMITS, PLAIN)
    drives = (AxisDrive(0.81, 3.15), AxisDrive(3.0, 2.03))  # the paper's Fig. 6 axes
    driven = SpeedPlan(route, LIMITS, PlannerParams(speed_lag_s=0.0), drives)
    assert driven.nominal_time_s() > plain.nominal_time_s()
    # The x-only first leg is hardly affected; the y-heavy legs are.
    assert driven.planned_speed(0, 3.0) == pytest.approx(plain.planned_speed(0, 3.0), rel=0.2)
    assert driven.planned_speed(1, 2.0) < plain.planned_speed(1, 2.0)


def test_nominal_time_is_near_the_reference_bound() -> None:
    # cea-benchmark 4.2: fixed path with tangent arcs, box limits, stop at the end: 32.8-34.0 s.
    route = build_route(CEA, d_m=0.05)
    full = PlannerParams(
        speed_fraction=1.0, accel_fraction=1.0, turn_accel_fraction=1.0, model_accel=False, speed_lag_s=0.0
    )
    t = SpeedPlan(route, LIMITS, full).nominal_time_s()
    assert 31.0 < t < 35.0


def test_bad_params() -> None:
    with pytest.raises(ValueError, match="speed_fraction"):
        PlannerParams(speed_fraction=1.5)
    with pytest.raises(ValueError, match="speed_lag_s"):
        PlannerParams(speed_lag_s=-1.0)
