"""The plant's gain per command size (issue 11, session 6): ``adaptation.GainMapEstimator`` (a
Hammerstein fit, the design LTI block behind a corrected static map) and ``midlevel.SpeedGainMap``
(the cascade's inverse map with it). On the design model the map must be exactly neutral."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode
from groundstation.commands.fly import load_profile
from groundstation.control import controller as controller_mod
from groundstation.control.adaptation import AdaptationParams, PlantAdaptation, extended_forward
from groundstation.control.controller import TrajectoryController
from groundstation.control.midlevel import FrictionMap, MidLevelController, MidLevelParams, SpeedGainMap
from groundstation.mission import KinematicLimits
from sim_backend.models.simplified import AxisParams, discretise_axis, load_simplified_params
from sim_backend.shipped import shipped_file

DESIGN = load_simplified_params(shipped_file("models", "cea2013"))
EDGES = (0.25, 0.5, 0.75)
PARAMS = AdaptationParams(gain_map_edges=EDGES)


class _Hammerstein:
    """The design LTI block behind a static gain ``gain_of(|u|)`` on its input (exact steps)."""

    def __init__(self, axis: AxisParams, gain_of: Callable[[float], float], dt: float) -> None:
        self.d = discretise_axis(axis, dt)
        self.ad, self.bd = np.array(self.d.ad), np.array(self.d.bd)
        self.gain_of = gain_of
        self.s = np.zeros(2)

    def step(self, u_mps: float) -> float:
        self.s = self.ad @ self.s + self.bd * (self.gain_of(abs(u_mps)) * u_mps)
        return float(self.d.c[0] * self.s[0] + self.d.c[1] * self.s[1])


def _fly(
    gain_x: Callable[[float], float], gain_y: Callable[[float], float], seconds: float = 80.0
) -> PlantAdaptation:
    """Legs of random command size (0.02-0.55 of full tilt, either sign) through the design's maps
    (continued beyond their monotonic branch as the identification's twin continues them)."""
    map_x, map_y = FrictionMap.from_axis(DESIGN.x), FrictionMap.from_axis(DESIGN.y)
    adapt = PlantAdaptation(PARAMS, map_x, map_y, (DESIGN.x, DESIGN.y), at_delay_s=0.0)
    dt = 0.005
    plants = (_Hammerstein(DESIGN.x, gain_x, dt), _Hammerstein(DESIGN.y, gain_y, dt))
    rng = np.random.default_rng(11)
    pitch = roll = 0.0
    for k in range(int(seconds / dt)):
        t = k * dt
        if k % 400 == 0:  # a new 2 s leg
            pitch = float(rng.uniform(0.02, 0.55) * rng.choice([-1.0, 1.0]))
            roll = float(rng.uniform(0.02, 0.55) * rng.choice([-1.0, 1.0]))
        vx = plants[0].step(extended_forward(map_x, pitch)) + 0.02 * float(rng.standard_normal())
        vy = plants[1].step(extended_forward(map_y, roll)) + 0.02 * float(rng.standard_normal())
        adapt.observe(t, vx, vy, pitch, roll, True)
    return adapt


def _reach(fmap: FrictionMap) -> float:
    return min(abs(v) for v in fmap.speed_range)


@pytest.mark.timeout(300)
def test_a_known_command_dependent_gain_is_identified() -> None:
    # x: a quadratic-drag-like plant, strong at small commands and weak at moderate ones.
    reach_x = _reach(FrictionMap.from_axis(DESIGN.x))
    truth = (1.2, 0.8, 0.6, 0.7)

    def gain_x(u: float) -> float:
        return truth[min(3, int(u / (0.25 * reach_x)))]

    fx, fy = _fly(gain_x, lambda u: 1.0).fits()
    assert len(fx.gain_map) == len(EDGES) + 1
    for got, want in zip(fx.gain_map, truth, strict=True):
        assert got == pytest.approx(want, abs=0.06)
    assert fx.gain_map_speeds_mps == pytest.approx(tuple((k + 0.5) * 0.25 * reach_x for k in range(4)))
    assert fy.gain_map == (1.0, 1.0, 1.0, 1.0)  # a design-like axis: the dead band


@pytest.mark.timeout(300)
def test_on_the_design_model_every_bin_is_exactly_one() -> None:
    adapt = _fly(lambda u: 1.0, lambda u: 1.0)
    for fit in adapt.fits():
        assert fit.gain_map == (1.0, 1.0, 1.0, 1.0)
        assert max(abs(g - 1.0) for g in fit.gain_map_raw) < 0.05
        assert fit.gain == 1.0


@pytest.mark.timeout(900)
def test_a_design_model_flight_is_the_flight_without_the_map(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # high_speed with the gain map switched on (the shipped profile has it off since session 6:
    # docs/gain_map.md) on its own design model, full protocol stack in lockstep: the cascade gets
    # no map at any tick (the scalar identification finds the design there), and the flight is the
    # one without the gain map, sample for sample.
    ticks = [0]
    original = TrajectoryController._adapt

    def spy(self: TrajectoryController, now: float) -> None:
        original(self, now)
        assert self.plant_gain_maps == (None, None)
        assert self.midlevel._gain_maps == (None, None)
        assert not self._slow  # and the profile's own position loop throughout
        ticks[0] += 1

    monkeypatch.setattr(controller_mod.TrajectoryController, "_adapt", spy)
    seed = episode_seeds(2012, 1)[0]
    mapped = _high_speed_with_map(tmp_path)
    with_map = run_episode(EpisodeSpec(case="hs", controller=str(mapped)), seed)
    assert with_map["completed"] and ticks[0] > 1000
    without = run_episode(EpisodeSpec(case="hs", controller="high_speed"), seed)
    assert with_map["truth_indices"] == without["truth_indices"]
    assert with_map["indices"] == without["indices"]
    assert with_map["route_time_s"] == without["route_time_s"]


def _high_speed_with_map(tmp_path: Path) -> Path:
    profile = yaml.safe_load(shipped_file("controllers", "high_speed").read_text())
    assert not profile.get("adaptation", {}).get("gain_map_edges")  # shipped: off
    profile.setdefault("adaptation", {})["gain_map_edges"] = list(EDGES)
    path = tmp_path / "high_speed_with_map.yaml"
    path.write_text(yaml.safe_dump(profile))
    return path


@pytest.mark.timeout(300)
def test_the_physical_plant_gets_a_map_below_the_design(tmp_path: Path) -> None:
    # The quadratic-drag physical plant under high_speed: its x axis is identified off-design and
    # the cascade gets a gain map there, weaker than the design at moderate and large commands.
    maps: list[SpeedGainMap] = []
    stiff: list[tuple[float, float, float]] = []
    original = TrajectoryController._adapt

    def spy(self: TrajectoryController, now: float) -> None:
        original(self, now)
        if self.plant_gain_maps[0] is not None:
            maps.append(self.plant_gain_maps[0])
        stiff.append(self.midlevel._pos_gains)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(controller_mod.TrajectoryController, "_adapt", spy)
        mapped = str(_high_speed_with_map(tmp_path))
        result = run_episode(EpisodeSpec(case="phys", controller=mapped, model="physical"), 865592341)
    assert result["completed"]
    assert len(maps) > 100
    assert maps[-1].gains[-1] < 0.8  # full-command bin: the slow approach to full speed
    # The slow plant latches the profile's stiffer position loop (midlevel.slow_*).
    prm = load_profile("high_speed").midlevel
    assert stiff[0] == (prm.pos_kp, prm.pos_kd, prm.cross_speed_max_mps)
    assert stiff[-1] == (prm.slow_pos_kp, prm.slow_pos_kd, prm.slow_cross_speed_max_mps)


@pytest.mark.timeout(60)
def test_the_slow_plant_position_loop() -> None:
    map_x, map_y = FrictionMap.from_axis(DESIGN.x), FrictionMap.from_axis(DESIGN.y)
    params = MidLevelParams(pos_kp=0.5, pos_kd=0.0, slow_pos_kp=3.0, cross_speed_max_mps=0.6)

    def cross_ref(slow: bool) -> float:
        ml = MidLevelController(params, KinematicLimits(), map_x, map_y)
        ml.set_slow_plant(slow)
        # 0.1 m across an x track: the cross-track correction is the y speed reference.
        return ml.step(0.0, 0.0, 0.1, 1.0, 0.0, (1.0, 0.0), 1.0, 0.0, 0.0).vy_ref_mps

    assert cross_ref(False) == pytest.approx(0.05)
    assert cross_ref(True) == pytest.approx(0.3)  # slow_pos_kp; kd and the authority unset: kept
    with pytest.raises(ValueError, match="slow_pos_kd"):
        MidLevelParams(slow_pos_kd=-1.0)


@pytest.mark.timeout(60)
def test_the_speed_gain_map_inverts_its_answer() -> None:
    gmap = SpeedGainMap((0.5, 1.5, 2.5), (1.2, 0.8, 0.6))
    assert not gmap.neutral
    assert gmap.gain_at(0.2) == pytest.approx(1.2)
    assert gmap.gain_at(-1.0) == pytest.approx(1.0)  # halfway between 1.2 and 0.8
    assert gmap.gain_at(9.0) == pytest.approx(0.6)
    for demand in (0.1, 0.6, 1.1, 1.4, -1.45, 3.0):
        v = gmap.design_speed(demand)
        assert np.sign(v) == np.sign(demand)
        # Between knots the answer is linear in v: check against the knots' interpolation.
        knots_v, knots_h = [0.0, 0.5, 1.5, 2.5], [0.0, 0.6, 1.2, 1.5]
        h = float(np.interp(abs(v), knots_v, knots_h)) if abs(v) <= 2.5 else 0.6 * abs(v)
        assert h == pytest.approx(abs(demand), rel=1e-9)
    assert SpeedGainMap((1.0, 2.0), (1.0, 1.0)).neutral


@pytest.mark.timeout(60)
def test_a_folding_map_is_kept_increasing() -> None:
    # 1.5 * 1 = 1.5 then 0.5 * 2 = 1.0: the second knot is raised so the inverse stays a function.
    gmap = SpeedGainMap((1.0, 2.0), (1.5, 0.5))
    assert gmap.gains[1] * 2.0 >= 1.5
    speeds = [gmap.design_speed(d) for d in np.linspace(0.0, 3.0, 31)]
    assert all(b >= a for a, b in itertools.pairwise(speeds))


@pytest.mark.timeout(60)
def test_bad_maps_and_edges_are_rejected() -> None:
    with pytest.raises(ValueError, match="gain map"):
        SpeedGainMap((1.0,), (1.0, 2.0))
    with pytest.raises(ValueError, match="increasing"):
        SpeedGainMap((2.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="positive gains"):
        SpeedGainMap((1.0, 2.0), (1.0, 0.0))
    for edges in ((0.0, 0.5), (0.5, 0.4), (0.5, 1.0)):
        with pytest.raises(ValueError, match="gain_map_edges"):
            AdaptationParams(gain_map_edges=edges)


@pytest.mark.timeout(60)
def test_the_cascade_asks_the_map_for_the_design_speed() -> None:
    map_x, map_y = FrictionMap.from_axis(DESIGN.x), FrictionMap.from_axis(DESIGN.y)
    limits = KinematicLimits()
    params = MidLevelParams(pos_kp=0.0, pos_kd=0.0, speed_x=MidLevelParams().speed_x)

    def command(gains: tuple[float, float], maps: tuple[SpeedGainMap | None, SpeedGainMap | None]) -> float:
        ml = MidLevelController(params, limits, map_x, map_y)
        ml.set_plant(gains, (1.0, 1.0), maps)
        # A pure speed demand of 1.2 m/s along x at rest, no error terms beyond the speed loop's.
        return ml.step(0.0, 0.0, 0.0, 1.2, 0.0, (1.0, 0.0), 1.2, 0.0, 0.0).pitch

    flat = SpeedGainMap((0.5, 1.5, 2.5), (0.6, 0.6, 0.6))
    assert command((1.0, 1.0), (flat, None)) == pytest.approx(command((0.6, 1.0), (None, None)))
    # A neutral map is the design path itself.
    neutral = SpeedGainMap((0.5, 1.5), (1.0, 1.0))
    assert command((1.0, 1.0), (neutral, neutral)) == command((1.0, 1.0), (None, None))
    # A weaker plant at this command size gets a larger command.
    assert abs(command((1.0, 1.0), (SpeedGainMap((0.5, 1.5, 2.5), (1.0, 0.7, 0.7)), None))) > abs(
        command((1.0, 1.0), (None, None))
    )
