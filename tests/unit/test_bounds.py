from __future__ import annotations

import pytest

from groundstation.bounds import AxisLimits, minimum_route_time, path_length

CEA_ROUTE = [(0.0, 0.0), (12.0, 0.0), (12.0, 5.0), (7.0, -5.0), (-1.0, 4.0), (-6.0, -5.0), (-2.0, 0.0)]
X = AxisLimits(3.3, 2.0)
Y = AxisLimits(2.2, 0.9)


def test_straight_line_matches_bang_coast() -> None:
    # Free final speed: accelerate at a_max up to v_max, then coast at v_max until inside the radius.
    distance = 20.0 - 0.1
    expected = 3.3 / 2.0 + (distance - 3.3**2 / (2 * 2.0)) / 3.3
    bound = minimum_route_time([(0.0, 0.0), (20.0, 0.0)], radius_m=0.1, x_limits=X, y_limits=Y, steps=80)
    assert bound.time_s == pytest.approx(expected, rel=0.02)


def test_stopping_costs_the_braking_time() -> None:
    free = minimum_route_time([(0.0, 0.0), (20.0, 0.0)], radius_m=0.1, x_limits=X, y_limits=Y, steps=80)
    stop = minimum_route_time(
        [(0.0, 0.0), (20.0, 0.0)], radius_m=0.1, x_limits=X, y_limits=Y, steps=80, stop_at_end=True
    )
    assert stop.time_s > free.time_s + 0.5


def test_cea_route_bound_agrees_with_the_reference_figure() -> None:
    # cea-benchmark.md 4.2 reports 31.2 s (free end, +-0.5 s) from an independent LP computation.
    bound = minimum_route_time(CEA_ROUTE, radius_m=0.1, x_limits=X, y_limits=Y)
    assert path_length(CEA_ROUTE) == pytest.approx(56.92, abs=0.01)
    assert 30.7 <= bound.time_s <= 31.9
    assert bound.visit_times_s == tuple(sorted(bound.visit_times_s))


def test_rejects_a_route_of_one_point() -> None:
    with pytest.raises(ValueError):
        minimum_route_time([(0.0, 0.0)], radius_m=0.1, x_limits=X, y_limits=Y)
