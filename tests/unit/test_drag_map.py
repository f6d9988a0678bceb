"""The static map identified from a drag law (issue 11, session 7, docs/physical_row.md):
``control/drag_map.py`` fits ``dv/dt = p tan(theta) - q v|v| + r`` per body axis, and the
controller swaps an axis's design map for the fit's once the plant is identified slow, on an axis
whose own time constant is as designed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode
from groundstation.commands.fly import load_profile
from groundstation.control import controller as controller_mod
from groundstation.control.adaptation import AdaptationParams, PlantAdaptation
from groundstation.control.controller import TrajectoryController
from groundstation.control.drag_map import DragAxisEstimator, DragFit, drag_map
from groundstation.control.midlevel import FrictionMap
from sim_backend.models.physical import load_physical_params
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

TILT = 0.21  # rad: the missions' euler_angle_max
G = 9.81


def _reach(q: float) -> float:
    return math.sqrt(G * math.tan(TILT) / q)


class _DragPlant:
    """One axis of a quadrotor: first-order attitude lag, ``dv/dt = g tan(theta) - q v|v| + r``."""

    def __init__(self, q: float, sign: float, lag_s: float = 0.1, offset: float = 0.0) -> None:
        self.q, self.sign, self.lag_s, self.offset = q, sign, lag_s, offset
        self.theta = 0.0
        self.v = 0.0

    def step(self, command: float, dt: float) -> float:
        self.theta += (TILT * command - self.theta) * (1.0 - math.exp(-dt / self.lag_s))
        a = G * self.sign * math.tan(self.theta) - self.q * self.v * abs(self.v) + self.offset
        self.v += a * dt
        return self.v


@pytest.mark.timeout(120)
def test_the_drag_law_and_its_reach_are_identified() -> None:
    # Legs of random command size and sign: the fit finds g and the drag without steady states.
    q = 0.45  # reach 2.14 m/s
    plant = _DragPlant(q, sign=1.0, offset=0.05)
    est = DragAxisEstimator(lag_s=0.1)
    rng = np.random.default_rng(3)
    dt, command = 0.005, 0.0
    for k in range(int(40.0 / dt)):
        if k % 300 == 0:
            command = float(rng.uniform(0.05, 0.9) * rng.choice([-1.0, 1.0]))
        v = plant.step(command, dt)
        est.step(math.tan(TILT * command), dt)
        if k % 20 == 19:
            est.sample(v + 0.01 * float(rng.standard_normal()), 20 * dt)
    fit = est.fit()
    assert fit.confident
    assert fit.p == pytest.approx(G, rel=0.05)
    assert fit.q == pytest.approx(q, rel=0.05)
    assert fit.r == pytest.approx(0.05, abs=0.03)
    assert fit.reach_mps(TILT) == pytest.approx(_reach(q), rel=0.03)


@pytest.mark.timeout(60)
def test_a_fit_without_speed_is_not_confident() -> None:
    # Small commands only (never 1 m/s): the quadratic term is unseen, whatever the samples.
    plant = _DragPlant(0.45, sign=1.0)
    est = DragAxisEstimator(lag_s=0.1, min_speed_mps=1.0)
    dt = 0.005
    for k in range(int(30.0 / dt)):
        command = 0.03 * math.sin(k * dt)
        v = plant.step(command, dt)
        est.step(math.tan(TILT * command), dt)
        if k % 20 == 19:
            est.sample(v, 20 * dt)
    assert est.fit().top_speed_mps < 1.0
    assert not est.fit().confident
    assert not DragAxisEstimator(lag_s=0.1).fit().confident  # no samples at all


@pytest.mark.timeout(60)
def test_the_fit_s_map_is_odd_monotonic_and_signed() -> None:
    fit = DragFit(G, 0.5, 0.0, rel_std_p=0.01, rel_std_q=0.01, samples=100, top_speed_mps=2.0, confident=True)
    for sign in (1.0, -1.0):
        fmap = drag_map(fit, TILT, sign)
        assert fmap.sign == sign
        assert fmap.forward(1.0) == pytest.approx(sign * _reach(0.5))
        assert fmap.forward(-0.3) == pytest.approx(-fmap.forward(0.3))
        # Quadratic drag: a quarter of the tilt's tangent gives half the speed.
        u = math.atan(0.25 * math.tan(0.8 * TILT)) / TILT
        assert fmap.forward(u) == pytest.approx(0.5 * fmap.forward(0.8), rel=0.02)
        assert fmap.inverse(fmap.forward(0.37)) == pytest.approx(0.37, abs=0.01)
    with pytest.raises(ValueError, match="positive"):
        drag_map(DragFit(G, 0.0, 0.0, 0.1, 0.1, 10, 2.0, False), TILT, 1.0)


@pytest.mark.timeout(60)
def test_bad_drag_parameters_are_rejected() -> None:
    for bad in (
        {"drag_rel_std": 0.0},
        {"drag_attitude_lag_s": -0.1},
        {"drag_min_speed_mps": -1.0},
        {"drag_swap_max_lag_scale": -1.0},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            AdaptationParams(**bad)  # type: ignore[arg-type]


@pytest.mark.timeout(300)
def test_the_adaptation_fits_both_axes_through_the_commands_it_sees() -> None:
    # PlantAdaptation with drag_map on, fed as the runner feeds it (the PCMD fractions in effect,
    # the body speeds): each axis's reach is found, with the axis's sign (x: pitch < 0 is +x).
    design = load_simplified_params(shipped_file("models", "cea2013"))
    map_x, map_y = FrictionMap.from_axis(design.x), FrictionMap.from_axis(design.y)
    params = AdaptationParams(drag_map=True)
    adapt = PlantAdaptation(params, map_x, map_y, (design.x, design.y), at_delay_s=0.03, tilt_max_rad=TILT)
    qx, qy = 0.2, 0.47
    plants = (_DragPlant(qx, sign=map_x.sign), _DragPlant(qy, sign=map_y.sign))
    rng = np.random.default_rng(5)
    dt, pitch, roll = 0.005, 0.0, 0.0
    sent: list[tuple[float, float]] = []
    for k in range(int(60.0 / dt)):
        t = k * dt
        if k % 400 == 0:
            pitch = float(rng.uniform(0.05, 0.6) * rng.choice([-1.0, 1.0]))
            roll = float(rng.uniform(0.05, 0.6) * rng.choice([-1.0, 1.0]))
        sent.append((pitch, roll))
        acting = sent[max(0, k - 6)]  # 30 ms AT delay
        vx = plants[0].step(acting[0], dt)
        vy = plants[1].step(acting[1], dt)
        if k % 6 == 0:
            adapt.observe(t, vx, vy, pitch, roll, True)
    fits = adapt.drag_fits()
    assert fits is not None
    fx, fy = fits
    assert fx.confident and fy.confident
    assert fx.reach_mps(TILT) == pytest.approx(_reach(qx), rel=0.05)
    assert fy.reach_mps(TILT) == pytest.approx(_reach(qy), rel=0.05)
    # Off (the default), there is no fit at all.
    off = PlantAdaptation(AdaptationParams(), map_x, map_y, (design.x, design.y), tilt_max_rad=TILT)
    assert off.drag_fits() is None


def _spy(monkeypatch: pytest.MonkeyPatch, seen: list[TrajectoryController]) -> None:
    original = TrajectoryController._adapt

    def spy(self: TrajectoryController, now: float) -> None:
        original(self, now)
        if not seen or seen[-1] is not self:
            seen.append(self)

    monkeypatch.setattr(controller_mod.TrajectoryController, "_adapt", spy)


@pytest.mark.timeout(900)
def test_on_the_physical_plant_the_y_axis_flies_the_identified_map(monkeypatch: pytest.MonkeyPatch) -> None:
    # The Table 2 physical row (high_speed, lockstep, full protocol stack): the plant is found
    # slow (x lag 2-3), the y axis (as designed in time) gets the drag law's map, whose reach is
    # the drone's own (m g tan(theta_max) = k v^2), and x keeps the design map.
    seen: list[TrajectoryController] = []
    _spy(monkeypatch, seen)
    result = run_episode(EpisodeSpec(case="phys", controller="high_speed", model="physical"), 865592341)
    assert result["completed"] and all(result["true_checkpoints_entered"])
    ctl = seen[-1]
    assert ctl.plant_maps_swapped == (False, True)
    drone = load_physical_params(shipped_file("drones", "ardrone2_indoor"))
    mass = 4 * drone.mass.motor_kg + drone.mass.body_kg + drone.mass.battery_kg + drone.mass.hull_kg
    true_reach_y = math.sqrt(mass * G * math.tan(TILT) / drone.drag.ky_n_s2_per_m2)
    reach = max(abs(v) for v in ctl.midlevel.map_y.speed_range)
    assert reach == pytest.approx(true_reach_y, rel=0.06)
    assert ctl.midlevel.map_x is ctl._design_maps[0]
    # Its shape is the plant's, not the design's sine (1.75 m/s at |u| = 0.4, the plant 1.32).
    sine = load_profile("high_speed").map_y
    assert sine is not None
    design_y = FrictionMap.from_sine(sine)
    for u in (0.1, 0.4):
        plant = true_reach_y * math.sqrt(math.tan(TILT * u) / math.tan(TILT))
        assert abs(ctl.midlevel.map_y.forward(u)) == pytest.approx(plant, rel=0.06)
        assert abs(abs(design_y.forward(u)) - plant) > 0.1


@pytest.mark.timeout(900)
def test_on_the_design_model_no_map_is_swapped_and_the_flight_is_unchanged(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # high_speed on cea2013 (its tuning row): the plant is never found slow, so no map is swapped
    # and the flight is the one with the drag fit off, sample for sample.
    seen: list[TrajectoryController] = []
    _spy(monkeypatch, seen)
    seed = episode_seeds(2012, 1)[0]
    on = run_episode(EpisodeSpec(case="hs", controller="high_speed"), seed)
    assert on["completed"]
    assert seen[-1].adaptation.drag_fits() is not None
    assert seen[-1].plant_maps_swapped == (False, False)
    profile = yaml.safe_load(shipped_file("controllers", "high_speed").read_text())
    assert profile["adaptation"]["drag_map"] is True  # shipped: on
    profile["adaptation"]["drag_map"] = False
    path = tmp_path / "high_speed_no_drag.yaml"
    path.write_text(yaml.safe_dump(profile))
    off = run_episode(EpisodeSpec(case="hs", controller=str(path)), seed)
    assert on["truth_indices"] == off["truth_indices"]
    assert on["indices"] == off["indices"]
    assert on["route_time_s"] == off["route_time_s"]
