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


# --- each Table 2 row's own plant -----------------------------------------------------------------


def test_the_physical_models_own_limits_are_measured_on_it() -> None:
    from groundstation.bounds import physical_plant_limits
    from sim_backend.emulator import DEFAULT_PHYSICAL_PARAMS
    from sim_backend.models.common import VehicleLimits
    from sim_backend.models.physical import load_physical_params

    params = load_physical_params(DEFAULT_PHYSICAL_PARAMS)
    x, y = physical_plant_limits(params, VehicleLimits(euler_angle_max_rad=0.2094))
    # The steady speeds of the physical profile's knot map at full command (3.208 / 2.102 m/s) are
    # the same plant's, measured another way; the accelerations are g * tan(12 deg) = 2.09 m/s^2 at most.
    assert x.v_max_mps == pytest.approx(3.208, abs=0.05) and y.v_max_mps == pytest.approx(2.102, abs=0.05)
    assert 1.5 < x.a_max_mps2 <= 2.09 + 0.05 and 1.5 < y.a_max_mps2 <= 2.09 + 0.05
    assert physical_plant_limits(params, VehicleLimits(euler_angle_max_rad=0.2094)) == (x, y)
    lx, ly = physical_plant_limits(params, VehicleLimits(euler_angle_max_rad=0.1))
    assert lx.v_max_mps < x.v_max_mps and ly.a_max_mps2 < y.a_max_mps2  # the tilt limit sets the reach
    with pytest.raises(TypeError, match="params"):
        physical_plant_limits(object(), VehicleLimits())


def test_each_table2_row_is_bounded_with_its_own_plants_limits() -> None:
    from groundstation.benchmark import plant_limits as design_limits
    from groundstation.benchmark import row_plant_limits, table2_cases
    from groundstation.mission import load_mission
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.shipped import shipped_file

    mission = load_mission("cea2012")
    plants = {c.case: row_plant_limits(c, mission) for c in table2_cases(trace=False)}
    assert plants["high_speed"][0] == plants["high_precision"][0] == "simplified (cea2013)"
    assert plants["high_speed"][1] == design_limits(load_simplified_params(shipped_file("models", "cea2013")))
    assert plants["high_speed (Fig. 6 model)"][0] == "simplified (paper_fig6)"
    # The Fig. 6 model's y axis is the slow one (wn 0.852 rad/s): its acceleration limit is half cea2013's.
    assert plants["high_speed (Fig. 6 model)"][1][1].a_max_mps2 < 0.6 * plants["high_speed"][1][1].a_max_mps2
    assert plants["physical"][0] == "physical"
    assert plants["physical"][1][1].a_max_mps2 > plants["high_speed"][1][1].a_max_mps2
