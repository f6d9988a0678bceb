"""Issue 11: the evaluation set's fresh held-out plants (fixed before flying; never tuned on).

Fast tests only: the cases, their plants' parameters and the perturbed physical model's response
are checked without flying the evaluation set."""

from __future__ import annotations

import dataclasses
import pickle
from collections import Counter

import pytest

from groundstation.backends import SimOptions
from groundstation.benchmark import EpisodeSpec, _plant_label
from groundstation.evaluation import (
    FRESH_CEA_DRAW_SEEDS,
    FRESH_CEA_SPREAD,
    FRESH_FIG6_DRAW_SEEDS,
    FRESH_KIND,
    FRESH_PHYSICAL,
    PROFILES,
    evaluation_cases,
)
from sim_backend.models.common import SensorNoise, VehicleInput, VehicleLimits
from sim_backend.models.physical import PhysicalModel, PhysicalParams, load_physical_params
from sim_backend.models.physical_variants import PhysicalVariant, perturb_physical
from sim_backend.models.simplified import AxisParams, SimplifiedParams, load_simplified_params
from sim_backend.models.variants import PlantVariant
from sim_backend.shipped import shipped_file

INDOOR = load_physical_params(shipped_file("drones", "ardrone2_indoor"))
DT = 0.005


def _fresh(quick: bool = False) -> list[EpisodeSpec]:
    return [c for c in evaluation_cases(quick=quick) if c.description == FRESH_KIND]


def test_fresh_cases_exist_for_both_profiles_and_quick_keeps_one_per_family() -> None:
    full, quick = _fresh(), _fresh(quick=True)
    per_profile = len(FRESH_CEA_DRAW_SEEDS) + len(FRESH_FIG6_DRAW_SEEDS) + len(FRESH_PHYSICAL) + 1
    assert len(full) == 2 * per_profile
    assert Counter(c.controller for c in full) == {p: per_profile for p in PROFILES}
    assert Counter(c.controller for c in quick) == {p: 4 for p in PROFILES}
    assert {c.case for c in quick} <= {c.case for c in full}
    names = [c.case for c in evaluation_cases()]
    assert len(names) == len(set(names))  # the report groups results by case name
    assert all(": fresh: " in c.case for c in full)
    # New draw seeds: none of the earlier evaluation draws (1000-1003) is reused.
    others = [c for c in evaluation_cases() if c.description != FRESH_KIND]
    old_seeds = {c.plant.draw_seed for c in others if isinstance(c.plant, PlantVariant)}
    new_seeds = {c.plant.draw_seed for c in full if isinstance(c.plant, PlantVariant)}
    assert old_seeds and new_seeds and not old_seeds & new_seeds
    wind = [c for c in full if c.model_file == "cea2013_alt"]
    assert len(wind) == 2
    for c in wind:
        assert c.link_delay_s == pytest.approx(0.15) and c.link_jitter_s == pytest.approx(0.02)
        assert (c.wind_mps[0] ** 2 + c.wind_mps[1] ** 2) ** 0.5 == pytest.approx(1.0, abs=1e-3)
        assert c.assumed_delay_s == pytest.approx((0.16, 0.16))
    phys = [c for c in full if isinstance(c.plant, PhysicalVariant)]
    assert len(phys) == 2 * len(FRESH_PHYSICAL) and all(c.model == "physical" for c in phys)
    assert all(_plant_label(c, None).startswith("physical (ardrone2_indoor), mass ") for c in phys)


def test_fresh_cases_are_deterministic() -> None:
    assert _fresh() == _fresh()
    for a, b in zip(_fresh(), _fresh(), strict=True):
        if a.plant is not None and b.plant is not None:
            assert a.plant.params() == b.plant.params()
    pickle.loads(pickle.dumps(_fresh()))  # shipped to process-pool and dask workers


def _ratios(base: AxisParams, drawn: AxisParams) -> list[float]:
    out = [getattr(drawn, n) / getattr(base, n) for n in ("K", "xi", "wn_radps")]
    if base.wz_radps is not None and drawn.wz_radps is not None:
        out.append(drawn.wz_radps / base.wz_radps)
    out += [v1 / v0 for v0, v1 in zip(base.map_speed_mps, drawn.map_speed_mps, strict=True) if v0 != 0.0]
    return out


@pytest.mark.parametrize(("stem", "spread"), [("cea2013", FRESH_CEA_SPREAD), ("paper_fig6", 0.1)])
def test_fresh_draws_scale_every_parameter_within_their_spread(stem: str, spread: float) -> None:
    base: SimplifiedParams = load_simplified_params(shipped_file("models", stem))
    draws = [
        c.plant
        for c in _fresh()
        if c.controller == "high_speed"
        and isinstance(c.plant, PlantVariant)
        and c.plant.params_file is not None
        and c.plant.params_file.endswith(f"{stem}.yaml")
    ]
    assert len(draws) == (len(FRESH_CEA_DRAW_SEEDS) if stem == "cea2013" else len(FRESH_FIG6_DRAW_SEEDS))
    ratios: list[float] = []
    for variant in draws:
        assert variant.draw_fraction == pytest.approx(spread)
        drawn = variant.params()
        assert drawn != base
        for axis in ("x", "y"):
            ratios += _ratios(getattr(base, axis), getattr(drawn, axis))
        assert drawn.x.map_command == base.x.map_command  # only the speeds are drawn
    assert all(1.0 - spread - 1e-12 <= r <= 1.0 + spread + 1e-12 for r in ratios)
    # The spread is used, not a narrower one: some factors lie beyond half of it on both sides.
    assert min(ratios) < 1.0 - spread / 2 and max(ratios) > 1.0 + spread / 2


def test_perturb_physical_scales_mass_drag_and_the_attitude_loop() -> None:
    p = perturb_physical(INDOOR, mass_scale=1.15, drag_scale=1.25, attitude_bandwidth_scale=0.75)
    base, heavy = PhysicalModel(INDOOR).body, PhysicalModel(p).body
    assert heavy.mass_kg == pytest.approx(1.15 * base.mass_kg)
    assert heavy.ixx_kgm2 == pytest.approx(1.15 * base.ixx_kgm2)
    assert p.drag.kx_n_s2_per_m2 == pytest.approx(1.25 * INDOOR.drag.kx_n_s2_per_m2)
    assert p.drag.ky_n_s2_per_m2 == pytest.approx(1.25 * INDOOR.drag.ky_n_s2_per_m2)
    assert p.drag.kz_n_s2_per_m2 == INDOOR.drag.kz_n_s2_per_m2
    a0, a1 = INDOOR.controller.attitude, p.controller.attitude
    assert (a1.kp, a1.ki, a1.kd) == pytest.approx((a0.kp * 0.75**2, a0.ki * 0.75**3, a0.kd * 0.75))
    assert perturb_physical(INDOOR) == INDOOR
    with pytest.raises(ValueError, match="mass_scale"):
        perturb_physical(INDOOR, mass_scale=0.0)
    with pytest.raises(ValueError, match="propulsion"):
        PhysicalVariant(mass_scale=3.0)  # fails when made, not in a worker mid-run


def _t90_pitch(params: PhysicalParams) -> float:
    quiet = dataclasses.replace(params, noise=SensorNoise(0.0, 0.0, 0.0, 0.0))
    model = PhysicalModel(quiet, VehicleLimits(), seed=0)
    model.reset(z_m=1.0)
    target = 0.5 * VehicleLimits().euler_angle_max_rad
    for _ in range(round(1.5 / DT)):
        model.step(DT, VehicleInput(pitch=0.5))
        s = model.truth()
        if s.pitch_rad / target >= 0.9:
            return s.t
    raise AssertionError("never reached 90 % of the pitch command")


def test_fresh_physical_plants_answer_as_stated() -> None:
    base = _t90_pitch(INDOOR)
    by_name = dict(FRESH_PHYSICAL)
    slow = _t90_pitch(by_name["heavy"].params())
    fast = _t90_pitch(by_name["light"].params())
    # Attitude bandwidth x0.75 / x1.2: the rise time scales by roughly 1/a (1.33 / 0.83); the
    # unscaled 40 ms motor lag and integral limit move it (measured t90 0.21 -> 0.305 / 0.17 s).
    assert 1.2 <= slow / base <= 1.6
    assert 0.7 <= fast / base <= 0.92


def test_physical_variant_is_the_emulators_plant() -> None:
    variant = FRESH_PHYSICAL[0][1]
    emu = SimOptions(model="physical", model_factory=variant).build_emulator()
    assert isinstance(emu.model, PhysicalModel)
    assert emu.model.body.mass_kg == pytest.approx(1.15 * PhysicalModel(INDOOR).body.mass_kg)
    assert pickle.loads(pickle.dumps(variant)) == variant
