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
from groundstation.mission import REPO_ROOT, load_controller_profile, load_mission
from sim_backend.models.physical import PhysicalModel, load_physical_params
from sim_backend.models.simplified import load_simplified_params

MODEL = load_simplified_params(REPO_ROOT / "configs" / "models" / "paper_fig6.yaml")
CEA = load_mission(REPO_ROOT / "configs" / "missions" / "cea2012.yaml")

# profile: (d_mean max, d_max max, route time max) measured + margin
# Measured (seeds 1, 2, 7): high_precision 0.020 / 0.086-0.089 m / 48.06 s; high_speed
# 0.022 / 0.147-0.152 m / 41.0 s.
BOUNDS = {
    "high_precision": (0.025, 0.095, 49.0),
    "high_speed": (0.027, 0.165, 42.0),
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
    result = fly(CEA, profile, MODEL, config=ClosedLoopConfig(seed=1, max_time_s=80.0))
    _check(result, BOUNDS[name])
    assert {FsmState.STRAIGHT, FsmState.TURN} <= result.fsm_states_seen


def test_another_noise_seed_and_mocap_dropouts() -> None:
    profile = load_controller_profile("high_precision")
    config = ClosedLoopConfig(seed=7, mocap_dropout_period=5, max_time_s=80.0)  # every 5th fix lost
    _check(fly(CEA, profile, MODEL, config=config), BOUNDS["high_precision"])


def test_constant_wind_is_estimated_and_rejected() -> None:
    profile = load_controller_profile("high_precision")
    result = fly(CEA, profile, MODEL, config=ClosedLoopConfig(seed=2, wind_mps=(0.3, -0.2), max_time_s=80.0))
    assert result.completed
    assert result.wind_estimate == pytest.approx((0.3, -0.2), abs=0.03)
    assert result.d_max_m < 0.12  # measured 0.109


def test_short_square_mission() -> None:
    mission = load_mission(REPO_ROOT / "configs" / "missions" / "square_short.yaml")
    profile = load_controller_profile(mission.controller)
    result = fly(mission, profile, MODEL, config=ClosedLoopConfig(seed=3, max_time_s=60.0))
    assert result.completed and result.reached == 4
    assert result.d_max_m < 0.095  # measured 0.085
    assert math.isfinite(result.route_time_s) and result.route_time_s < 21.0  # measured 20.0


def test_arc_must_pass_inside_the_checkpoint_circle() -> None:
    profile = dataclasses.replace(load_controller_profile("high_precision"), arc_d_m=0.1)
    with pytest.raises(ValueError, match="arc_d_m"):
        TrajectoryController(CEA, profile, MODEL)


def test_profile_map_knots_override_the_design_map() -> None:
    knots = MapKnots((-1.0, 0.0, 1.0), (4.0, 0.0, -4.0))
    profile = dataclasses.replace(load_controller_profile("high_precision"), map_x_knots=knots)
    ctrl = TrajectoryController(CEA, profile, MODEL)
    assert ctrl.midlevel.map_x.speed_range == (-4.0, 4.0)
    assert ctrl.midlevel.map_x.inverse(2.0) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="increasing"):
        MapKnots((0.0, 0.0), (1.0, 2.0))


def test_physical_profile_on_the_physical_model() -> None:
    # The paper's third row: FSM and gains retuned for the physical model. Measured (seeds 1-3):
    # 0.029 / 0.116-0.118 m / 38.5 s.
    plant_params = load_physical_params(REPO_ROOT / "configs" / "drones" / "ardrone2_indoor.yaml")
    profile = load_controller_profile("physical")
    plant = PhysicalModel(plant_params, CEA.drone, seed=2)
    result = fly(CEA, profile, MODEL, config=ClosedLoopConfig(seed=2, max_time_s=80.0), plant_model=plant)
    _check(result, (0.035, 0.13, 39.5))
