"""Closed loop (controller + Kalman filter + simplified model, no protocol): the competition route.

Bounds are the numbers measured with the shipped profiles (see the profile files' headers) plus a
small margin; the run must reach every checkpoint by entering its 0.1 m circle, as the benchmark
requires.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from groundstation.control.closed_loop import ClosedLoopConfig, ClosedLoopResult, fly
from groundstation.control.controller import MapKnots, TrajectoryController
from groundstation.control.fsm import FsmState
from groundstation.mission import load_controller_profile, load_mission
from sim_backend.models.physical import PhysicalModel, load_physical_params
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

MODEL = load_simplified_params(shipped_file("models", "paper_fig6"))
CEA2013 = load_simplified_params(shipped_file("models", "cea2013"))
CEA = load_mission("cea2012")

# profile: (design model and plant, (d_mean max, d_max max, route time max)) measured + margin.
# Measured (seeds 1, 2, 7) on the mission's design model cea2013: high_speed 0.015 / 0.082-0.088 m /
# 36.1-36.2 s; high_precision 0.009-0.010 / 0.089-0.092 m / 37.0 s. On the paper's Fig. 6 model:
# high_precision_fig6 0.020 / 0.086-0.089 m / 48.06 s; high_speed_fig6 0.022 / 0.147-0.152 m / 41.0 s.
BOUNDS = {
    "high_speed": (CEA2013, (0.018, 0.095, 37.0)),
    "high_precision": (CEA2013, (0.012, 0.097, 37.9)),  # 37.65 s on the re-identified cea2013
    "high_precision_fig6": (MODEL, (0.025, 0.095, 49.0)),
    "high_speed_fig6": (MODEL, (0.027, 0.165, 42.0)),
}


def _check(result: ClosedLoopResult, bounds: tuple[float, float, float]) -> None:
    assert result.completed, f"reached {result.reached} of 6 checkpoints"
    assert result.reached == len(CEA.checkpoints) - 1
    assert result.fsm_done  # the controller's own bookkeeping agrees
    d_mean, d_max, t_max = bounds
    assert result.d_mean_m <= d_mean
    assert result.d_max_m <= d_max
    assert result.route_time_s <= t_max
    assert result.v_mean_mps == pytest.approx(CEA.path_length_m / result.route_time_s)
    assert result.max_estimate_error_m < 0.03


@pytest.mark.parametrize("name", sorted(BOUNDS))
def test_cea2012_route_with_each_profile(name: str) -> None:
    profile = load_controller_profile(name)
    model, bounds = BOUNDS[name]
    result = fly(CEA, profile, model, config=ClosedLoopConfig(seed=1, max_time_s=80.0))
    _check(result, bounds)
    assert {FsmState.STRAIGHT, FsmState.TURN} <= result.fsm_states_seen


def test_another_noise_seed_and_mocap_dropouts() -> None:
    profile = load_controller_profile("high_precision_fig6")
    config = ClosedLoopConfig(seed=7, mocap_dropout_period=5, max_time_s=80.0)  # every 5th fix lost
    _check(fly(CEA, profile, MODEL, config=config), BOUNDS["high_precision_fig6"][1])


def test_the_cea2013_profiles_reach_the_issue_6_targets_in_the_harness() -> None:
    # d_mean <= 0.03 m, d_max <= 0.10 m, v_mean >= 1.5 m/s on the identified drone (no link delay
    # here; the benchmark checks the same with the protocol stack).
    for name in ("high_speed", "high_precision"):
        result = fly(
            CEA, load_controller_profile(name), CEA2013, config=ClosedLoopConfig(seed=2, max_time_s=80.0)
        )
        assert result.completed, name
        assert result.d_mean_m <= 0.03 and result.d_max_m <= 0.10, name
        assert result.v_mean_mps >= 1.5, name


def test_constant_wind_is_estimated_and_rejected() -> None:
    profile = load_controller_profile("high_precision_fig6")
    result = fly(CEA, profile, MODEL, config=ClosedLoopConfig(seed=2, wind_mps=(0.3, -0.2), max_time_s=80.0))
    assert result.completed
    assert result.wind_estimate == pytest.approx((0.3, -0.2), abs=0.03)
    assert result.d_max_m < 0.12  # measured 0.109


def test_short_square_mission() -> None:
    mission = load_mission(shipped_file("missions", "square_short"))
    profile = load_controller_profile(mission.controller)
    result = fly(mission, profile, MODEL, config=ClosedLoopConfig(seed=3, max_time_s=60.0))
    assert result.completed and result.reached == 4
    assert result.d_max_m < 0.095  # measured 0.085
    assert math.isfinite(result.route_time_s) and result.route_time_s < 21.0  # measured 20.0


def test_arc_must_pass_inside_the_checkpoint_circle() -> None:
    profile = dataclasses.replace(load_controller_profile("high_precision_fig6"), arc_d_m=0.1)
    with pytest.raises(ValueError, match="arc_d_m"):
        TrajectoryController(CEA, profile, MODEL)


def test_profile_map_knots_override_the_design_map() -> None:
    knots = MapKnots((-1.0, 0.0, 1.0), (4.0, 0.0, -4.0))
    profile = dataclasses.replace(load_controller_profile("high_precision_fig6"), map_x_knots=knots)
    ctrl = TrajectoryController(CEA, profile, MODEL)
    assert ctrl.midlevel.map_x.speed_range == (-4.0, 4.0)
    assert ctrl.midlevel.map_x.inverse(2.0) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="increasing"):
        MapKnots((0.0, 0.0), (1.0, 2.0))


def test_physical_profile_on_the_physical_model() -> None:
    # The paper's third row: FSM and gains retuned for the physical model, design model cea2013 (the
    # profile names it). Measured (seeds 1-3): 0.024-0.025 / 0.080-0.082 m / 35.9-36.0 s; with the
    # wind feed-forward (issue 11) 0.025 / 0.089-0.096 m / 35.9 s: the filter's "wind" there is the
    # physical plant's model error, and feeding it forward costs ~1 cm of d_max (target 0.10 m).
    plant_params = load_physical_params(shipped_file("drones", "ardrone2_indoor"))
    profile = load_controller_profile("physical")
    assert profile.design_model == "cea2013"
    plant = PhysicalModel(plant_params, CEA.drone, seed=2)
    result = fly(CEA, profile, CEA2013, config=ClosedLoopConfig(seed=2, max_time_s=80.0), plant_model=plant)
    _check(result, (0.03, 0.10, 37.0))
