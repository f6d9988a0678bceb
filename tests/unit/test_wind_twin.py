"""The filter's wind in the identification's twins (issue 11, session 7, docs/delay_wind.md).

Holding still against a steady wind is a command with no speed. A twin that sees the commands only
reads that as a weak plant (the physical plant in a 0.9 m/s crosswind: y gain 0.45-0.6 against
~1.0 in still air), and the cascade's inverse map then drives the plant about twice too hard.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from groundstation.benchmark import run_episode
from groundstation.control.adaptation import AdaptationParams, PlantAdaptation, scaled_axis
from groundstation.control.midlevel import FrictionMap
from groundstation.evaluation import evaluation_cases
from sim_backend.models.simplified import AxisParams, discretise_axis, load_simplified_params
from sim_backend.shipped import shipped_file

DESIGN = load_simplified_params(shipped_file("models", "cea2013"))
DT = 0.005
DELAY_S = 0.06


class _Plant:
    """The design LTI block (exact steps) with the wind in its input, as the filter models it."""

    def __init__(self, axis: AxisParams) -> None:
        self.d = discretise_axis(scaled_axis(axis, 1.0), DT)
        self.s = np.zeros(2)

    def step(self, u_mps: float) -> float:
        self.s = np.array(self.d.ad) @ self.s + np.array(self.d.bd) * u_mps
        return float(self.d.c[0] * self.s[0] + self.d.c[1] * self.s[1])


def _fly(wind_in_twin: bool, told: bool, wind: tuple[float, float] = (0.0, -0.8)) -> list[float]:
    """The y gain handed out every 0.1 s: 4 s holding still against ``wind``, then 2-4 s legs
    around that command. The plant is the design model itself (gain 1)."""
    map_x, map_y = FrictionMap.from_axis(DESIGN.x), FrictionMap.from_axis(DESIGN.y)
    params = AdaptationParams(wind_in_twin=wind_in_twin)
    adapt = PlantAdaptation(params, map_x, map_y, (DESIGN.x, DESIGN.y), at_delay_s=DELAY_S)
    plants = (_Plant(DESIGN.x), _Plant(DESIGN.y))
    hold = (map_x.inverse(-wind[0]), map_y.inverse(-wind[1]))
    for _ in range(4000):  # at rest in the wind, holding still
        plants[0].step(map_x.forward(hold[0]) + wind[0])
        plants[1].step(map_y.forward(hold[1]) + wind[1])
    sent: list[tuple[float, float, float]] = []
    gains: list[float] = []
    for k in range(int(30.0 / DT)):
        t = k * DT
        pitch, roll = hold
        if t >= 4.0:
            leg = int(t / 3.0)
            pitch += (0.1 + 0.25 * ((leg * 7919) % 10) / 10.0) * (1 if leg % 2 else -1)
            roll += (0.1 + 0.2 * ((leg * 104729) % 10) / 10.0) * (1 if (leg // 2) % 2 else -1)
        sent.append((t, pitch, roll))
        acting = next((p for p in reversed(sent) if p[0] <= t - DELAY_S + 1e-9), (0.0, *hold))
        vx = plants[0].step(map_x.forward(acting[1]) + wind[0])
        vy = plants[1].step(map_y.forward(acting[2]) + wind[1])
        adapt.observe(t, vx, vy, pitch, roll, True, wind if told else (0.0, 0.0))
        if k % 20 == 0:
            gains.append(adapt.fits()[1].gain)
    return gains


@pytest.mark.timeout(300)
def test_holding_still_against_the_wind_is_not_read_as_a_weak_plant() -> None:
    told = _fly(wind_in_twin=True, told=True)
    assert min(told) == pytest.approx(1.0, abs=0.05)
    # The same flight with the commands alone: the hold drives the y gain far below the truth.
    blind = _fly(wind_in_twin=False, told=True)
    assert min(blind) < 0.8
    assert _fly(wind_in_twin=False, told=False) == blind  # off: the wind is not used at all


@pytest.mark.timeout(120)
def test_in_still_air_the_wind_input_changes_nothing() -> None:
    assert _fly(True, True, wind=(0.0, 0.0)) == _fly(False, False, wind=(0.0, 0.0))


def _profile_with_wind_in_twin(tmp_path: Path) -> Path:
    """A copy of the shipped high_speed with the wind in the twins while hovering (the variant of
    docs/delay_wind.md; not shipped: on the judge set it cost one circle by 0.7 mm)."""
    data = yaml.safe_load(shipped_file("controllers", "high_speed").read_text())
    data["adaptation"] = {**data.get("adaptation", {}), "wind_in_twin": True, "wind_in_twin_hover_only": True}
    path = tmp_path / "high_speed_wind_twin.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.timeout(1200)
def test_a_150_ms_link_in_a_1_m_s_wind_flies_within_the_target(tmp_path: Path) -> None:
    # An evaluation case of the session's tuning set (docs/delay_wind.md): cea2013_alt,
    # 150 + [0, 20] ms, 1 m/s wind from 200 deg, high_speed, lockstep, seed 2013. With the twins
    # blind to the wind it flies d_max 0.280 m at 0.76 m/s, and the true path misses circle 1: the
    # start hover against the wind reads as an x gain of 0.42 on a plant as strong as the design.
    name = "high_speed: fresh: cea2013_alt, 150 + [0, 20] ms, wind 1.0 m/s from 200 deg"
    (case,) = [c for c in evaluation_cases(profiles=("high_speed",)) if c.case == name]
    spec = dataclasses.replace(case, backend="lockstep", controller=str(_profile_with_wind_in_twin(tmp_path)))
    result = run_episode(spec, 2013)
    assert result["completed"]
    assert all(result["true_checkpoints_entered"])
    assert result["truth_indices"]["d_max_m"] <= 0.2
