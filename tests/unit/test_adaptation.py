"""Online plant gain identification (issue 11, groundstation/control/adaptation.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode
from groundstation.commands.fly import load_profile
from groundstation.control.adaptation import (
    AdaptationParams,
    AxisGainEstimator,
    PlantAdaptation,
    best_scale,
    extended_forward,
    scaled_axis,
)
from groundstation.control.controller import TrajectoryController
from groundstation.control.midlevel import FrictionMap, MidLevelController, MidLevelParams
from groundstation.mission import load_mission
from sim_backend.models.simplified import AxisParams, discretise_axis, load_simplified_params
from sim_backend.shipped import shipped_file

DESIGN = load_simplified_params(shipped_file("models", "cea2013"))


def _maps() -> tuple[FrictionMap, FrictionMap]:
    return FrictionMap.from_axis(DESIGN.x), FrictionMap.from_axis(DESIGN.y)


class _Plant:
    """The design LTI block with its input scaled by ``gain`` (a plant weaker or stronger than
    the design by a known factor), exact steps."""

    def __init__(self, axis: AxisParams, gain: float, dt: float, lag_scale: float = 1.0) -> None:
        self.d = discretise_axis(scaled_axis(axis, lag_scale), dt)
        self.gain = gain
        self.s = np.zeros(2)

    def step(self, u_mps: float) -> float:
        ad = np.array(self.d.ad)
        bd = np.array(self.d.bd)
        self.s = ad @ self.s + bd * (self.gain * u_mps)
        return float(self.d.c[0] * self.s[0] + self.d.c[1] * self.s[1])


class _FirstOrder:
    """A genuine first-order plant ``T v' = g u - v`` (exact steps): not the design's structure."""

    def __init__(self, tau_s: float, gain: float, dt: float) -> None:
        self.a = math.exp(-dt / tau_s)
        self.gain = gain
        self.v = 0.0

    def step(self, u_mps: float) -> float:
        self.v = self.a * self.v + (1.0 - self.a) * self.gain * u_mps
        return self.v


def _fly_synthetic(
    gains: tuple[float, float],
    *,
    seconds: float = 40.0,
    delay_s: float = 0.06,
    excite: bool = True,
    outlier_every: int = 0,
    noise_mps: float = 0.02,
    params: AdaptationParams | None = None,
    lag_scales: tuple[float, float] = (1.0, 1.0),
    first_order_s: tuple[float, float] | None = None,
    leg_s: float = 3.0,
) -> PlantAdaptation:
    map_x, map_y = _maps()
    adapt = PlantAdaptation(
        params or AdaptationParams(), map_x, map_y, (DESIGN.x, DESIGN.y), at_delay_s=delay_s
    )
    dt = 0.005
    plants: tuple[_Plant | _FirstOrder, _Plant | _FirstOrder] = (
        _Plant(DESIGN.x, gains[0], dt, lag_scales[0]),
        _Plant(DESIGN.y, gains[1], dt, lag_scales[1]),
    )
    if first_order_s is not None:
        plants = (_FirstOrder(first_order_s[0], gains[0], dt), _FirstOrder(first_order_s[1], gains[1], dt))
    rng = np.random.default_rng(7)
    sent: list[tuple[float, float, float]] = []
    vx = vy = 0.0
    n = int(seconds / dt)
    for k in range(n):
        t = k * dt
        # A command pattern like a flight's: 2-4 s legs at 0.1-0.35 of full tilt, either sign.
        if excite:
            leg = int(t / leg_s)
            pitch = (0.1 + 0.25 * ((leg * 7919) % 10) / 10.0) * (1 if leg % 2 else -1)
            roll = (0.1 + 0.2 * ((leg * 104729) % 10) / 10.0) * (1 if (leg // 2) % 2 else -1)
        else:
            pitch = roll = 0.0
        sent.append((t, pitch, roll))
        # What acts on the plant now was sent one delay ago.
        acting = next((p for p in reversed(sent) if p[0] <= t - delay_s + 1e-9), (0.0, 0.0, 0.0))
        vx = plants[0].step(map_x.forward(acting[1]))
        vy = plants[1].step(map_y.forward(acting[2]))
        mx = vx + noise_mps * float(rng.standard_normal())
        my = vy + noise_mps * float(rng.standard_normal())
        if outlier_every and (k // 20) % outlier_every == 0 and k > 0:  # 0.1 s glitches
            mx += 5.0
            my -= 5.0
        adapt.observe(t, mx, my, pitch, roll, True)
    return adapt


@pytest.mark.timeout(120)
def test_the_gain_converges_on_a_plant_with_a_known_gain() -> None:
    fx, fy = _fly_synthetic((0.6, 1.3)).fits()
    assert fx.confidence == pytest.approx(1.0)
    assert fx.gain == pytest.approx(0.6, abs=0.04)
    assert fy.gain == pytest.approx(1.3, abs=0.06)
    assert fx.samples > 300


@pytest.mark.timeout(120)
def test_on_the_design_model_the_gain_is_exactly_the_prior() -> None:
    fx, fy = _fly_synthetic((1.0, 1.0)).fits()
    assert (fx.gain, fy.gain) == (1.0, 1.0)  # the dead band: the tuned plant flies as tuned
    assert fx.raw_gain == pytest.approx(1.0, abs=0.03)
    assert fy.raw_gain == pytest.approx(1.0, abs=0.03)


@pytest.mark.timeout(120)
def test_without_excitation_it_stays_at_the_prior() -> None:
    # Hovering at rest (zero commands, speed noise only): nothing to learn the gain from.
    adapt = _fly_synthetic((0.5, 0.5), excite=False, noise_mps=0.05)
    for fit in adapt.fits():
        assert fit.gain == 1.0
        assert fit.confidence < 0.3


@pytest.mark.timeout(120)
def test_outliers_are_clipped_and_the_gain_stays_bounded() -> None:
    fx, fy = _fly_synthetic((0.7, 0.7), outlier_every=13).fits()
    assert fx.outliers > 5 and fy.outliers > 5
    assert fx.gain == pytest.approx(0.7, abs=0.08)
    assert fy.gain == pytest.approx(0.7, abs=0.08)
    # A plant far outside the bounds is held at them.
    params = AdaptationParams()
    fx, fy = _fly_synthetic((0.1, 3.0), params=params).fits()
    assert fx.gain == pytest.approx(params.gain_min)
    assert 1.3 < fy.gain <= params.gain_max


def test_the_estimator_alone_clips_a_wild_sample() -> None:
    est = AxisGainEstimator(AdaptationParams())
    for _ in range(200):
        est.update(1.0, 0.8, 0.1)
        est.update(-1.0, -0.8, 0.1)
    before = est.fit().gain
    est.update(1.0, 50.0, 0.1)  # one absurd speed (a glitch)
    after = est.fit()
    assert before == pytest.approx(0.8, abs=0.02)
    assert abs(after.gain - before) < 0.05 and after.outliers == 1


def test_hover_windows_are_not_learnt_from() -> None:
    map_x, map_y = _maps()
    adapt = PlantAdaptation(AdaptationParams(), map_x, map_y, (DESIGN.x, DESIGN.y))
    for k in range(2000):
        # The drone flies its own hover (flag 0) while its speed says anything at all.
        adapt.observe(k * 0.005, 2.0 * math.sin(k * 0.01), 0.0, -0.3, 0.2, False)
    assert all(axis.samples == 0 for axis in adapt.axes)


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="gain_max"):
        AdaptationParams(gain_min=0.5, gain_max=0.9)
    with pytest.raises(ValueError, match="sample_s"):
        AdaptationParams(sample_s=0.0)


def test_the_map_is_continued_beyond_its_branch() -> None:
    map_x, _ = _maps()
    u_end = map_x.commands[-1]
    slope = (map_x.speeds[-1] - map_x.speeds[-2]) / (map_x.commands[-1] - map_x.commands[-2])
    assert extended_forward(map_x, 0.1) == pytest.approx(map_x.forward(0.1))
    assert extended_forward(map_x, u_end + 0.2) == pytest.approx(map_x.speeds[-1] + 0.2 * slope)


def test_the_cascade_asks_the_map_for_the_speed_over_the_gain() -> None:
    map_x, map_y = _maps()
    limits = load_mission("cea2012").limits
    params = MidLevelParams(
        pos_kp=0.0, pos_kd=0.0, speed_x=dataclasses.replace(MidLevelParams().speed_x, kp=0.0, ki=0.0)
    )
    params = dataclasses.replace(
        params, speed_y=dataclasses.replace(params.speed_y, kp=0.0, ki=0.0), accel_ff_gain=0.0
    )
    ml = MidLevelController(params, limits, map_x, map_y)
    ml.step(0.0, 0.0, 0.0, 1.0, 0.0, (1.0, 0.0), 1.0, 0.0, 0.0)
    base = ml.step(0.03, 0.0, 0.0, 1.0, 0.0, (1.0, 0.0), 1.0, 0.0, 0.0)
    assert base.pitch == pytest.approx(map_x.inverse(1.0))
    ml.set_plant((0.5, 1.0))
    weak = ml.step(0.06, 0.0, 0.0, 1.0, 0.0, (1.0, 0.0), 1.0, 0.0, 0.0)
    assert weak.pitch == pytest.approx(map_x.inverse(2.0))
    # Beyond the map's range a weak plant is driven along the edge slope (more than the edge).
    fast = ml.step(0.09, 0.0, 0.0, 2.5, 0.0, (1.0, 0.0), 2.5, 0.0, 0.0)
    edge = map_x.inverse(map_x.speed_range[1])
    assert abs(fast.pitch) > abs(edge)


def test_the_controller_replans_for_a_weak_plant() -> None:
    mission = load_mission("cea2012")
    profile = load_profile("high_speed")
    ctl = TrajectoryController(mission, profile, DESIGN)
    t_design = ctl.plan.nominal_time_s()
    ctl.reset(0.0)
    for axis in ctl.adaptation.axes:
        axis.theta = np.array([0.5, 0.0])
        axis.P = axis.P0 * 1e-4  # as after a long, well excited flight
    ctl._adapt(1.0)
    assert ctl.replans == 1
    assert ctl.plan.nominal_time_s() > 1.1 * t_design
    ctl.reset(2.0)  # a new mission starts from the design again
    assert ctl.plan.nominal_time_s() == pytest.approx(t_design)


@pytest.mark.timeout(900)
def test_a_held_out_plant_flies_within_the_target() -> None:
    # The paper's Fig. 6 plant (its y axis ~2.5x slower than the design's) under the cea2013
    # high-precision profile, full protocol stack in lockstep, a fixed seed.
    spec = EpisodeSpec(
        case="fig6",
        group="robustness",
        controller="high_precision",
        model_file="paper_fig6",
        mission_timeout_s=120.0,
    )
    result = run_episode(spec, episode_seeds(2013, 1)[0])
    assert result["completed"] and result["waypoints_reached"] == 6
    assert result["truth_indices"]["d_max_m"] <= 0.25


def test_the_filter_predicts_with_the_identified_gain() -> None:
    from groundstation.estimation import Estimator, EstimatorConfig

    speeds = []
    for gain in (1.0, 0.5):
        est = Estimator(DESIGN, EstimatorConfig(), 0.03)
        est.input_gain = (gain, gain)
        out = est.step(0.0, 0.0, 0.0, None, None, 0.0)
        for k in range(1, 400):  # 12 s of a constant command, prediction only
            out = est.step(0.03 * k, -0.2, 0.2, None, None, 0.0)
        speeds.append((out.vx_body_mps, out.vy_body_mps))
    assert speeds[0][0] == pytest.approx(DESIGN.x.K * DESIGN.x.static_speed(-0.2), rel=0.02)
    assert speeds[1][0] == pytest.approx(0.5 * speeds[0][0], rel=1e-6)
    assert speeds[1][1] == pytest.approx(0.5 * speeds[0][1], rel=1e-6)


# --- the lag (time constant) identification -------------------------------------------------------


@pytest.mark.timeout(180)
def test_the_lag_of_a_slower_plant_is_recovered() -> None:
    # The design's LTI blocks 2x and 1.6x slower (every pole and zero), x also weaker.
    fx, fy = _fly_synthetic((0.8, 1.0), lag_scales=(2.0, 1.6), seconds=60.0).fits()
    assert fx.lag_scale == pytest.approx(2.0, abs=0.2)
    assert fy.lag_scale == pytest.approx(1.6, abs=0.2)
    assert fx.gain == pytest.approx(0.8, abs=0.06)
    assert fy.gain == pytest.approx(1.0, abs=0.15)


@pytest.mark.timeout(180)
def test_a_first_order_plant_gets_its_time_constant() -> None:
    # A genuine first-order plant (not the design's second-order shape): T = 2.2 s on x (2.5x the
    # design's equivalent lag, 0.89 s) and T = 1.1 s on y (the design's own 1.12 s), 8 s legs. The
    # candidates are the design's shape time-scaled, which starts more slowly than a first-order
    # lag, so the fit lands within 25 % of T / T_design (measured: ~0.8 of it, gain ~0.85).
    design_x = 2.0 * DESIGN.x.xi / DESIGN.x.wn_radps
    fx, fy = _fly_synthetic((1.0, 1.0), first_order_s=(2.2, 1.1), seconds=80.0, leg_s=8.0).fits()
    assert fx.lag_scale == pytest.approx(2.2 / design_x, rel=0.25)
    assert fx.lag_scale > 1.5
    assert fy.lag_scale == 1.0  # within the dead band: the design's lag


@pytest.mark.timeout(120)
def test_on_the_design_model_the_lag_is_exactly_the_design() -> None:
    fx, fy = _fly_synthetic((1.0, 1.0)).fits()
    assert (fx.lag_scale, fy.lag_scale) == (1.0, 1.0)
    assert (fx.raw_lag_scale, fy.raw_lag_scale) == (1.0, 1.0)


@pytest.mark.timeout(120)
def test_without_excitation_the_lag_stays_the_design() -> None:
    adapt = _fly_synthetic((0.8, 0.8), lag_scales=(2.5, 2.5), excite=False, noise_mps=0.05)
    for fit in adapt.fits():
        assert fit.lag_scale == 1.0


@pytest.mark.timeout(180)
def test_the_lag_is_bounded_by_the_candidates() -> None:
    params = AdaptationParams()
    fx, _ = _fly_synthetic((1.0, 1.0), lag_scales=(6.0, 1.0), seconds=60.0).fits()
    assert fx.lag_scale == pytest.approx(max(params.lag_scales), abs=0.05)


def test_best_scale_needs_the_margin_and_interpolates() -> None:
    scales = (1.0, 1.5, 2.0, 2.5, 3.0)
    # The design predicts as well as any: the design.
    assert best_scale(scales, [1.0, 0.9, 0.95, 1.2, 1.5], 0.7) == 1.0
    # A symmetric minimum at 2.0 stays there; a skewed one moves towards the lower neighbour.
    assert best_scale(scales, [1.0, 0.3, 0.1, 0.3, 0.6], 0.7) == pytest.approx(2.0)
    assert 1.5 < best_scale(scales, [1.0, 0.2, 0.1, 0.4, 0.6], 0.7) < 2.0
    assert best_scale(scales, [1.0, 0.8, 0.6, 0.4, 0.2], 0.7) == 3.0


def test_lag_params_are_validated() -> None:
    with pytest.raises(ValueError, match="lag_scales"):
        AdaptationParams(lag_scales=(1.5, 2.0))
    with pytest.raises(ValueError, match="lag_scales"):
        AdaptationParams(lag_scales=(1.0, 2.0, 2.0))
    with pytest.raises(ValueError, match="lag_margin"):
        AdaptationParams(lag_margin=0.0)


def test_a_slower_plant_gets_more_speed_loop_gain_and_feed_forward() -> None:
    map_x, map_y = _maps()
    limits = load_mission("cea2012").limits
    params = MidLevelParams(pos_kp=0.0, pos_kd=0.0)
    params = dataclasses.replace(
        params,
        speed_x=dataclasses.replace(params.speed_x, kp=2.0, ki=0.0),
        speed_y=dataclasses.replace(params.speed_y, kp=2.0, ki=0.0),
    )
    out = []
    for scales in ((1.0, 1.0), (2.0, 1.0)):
        ml = MidLevelController(params, limits, map_x, map_y, lags_s=(0.9, 1.1))
        ml.set_plant((1.0, 1.0), scales)
        ml.step(0.0, 0.0, 0.0, 0.5, 0.0, (1.0, 0.0), 0.4, 0.0, 0.0)
        out.append(ml.step(0.03, 0.0, 0.0, 0.5, 0.0, (1.0, 0.0), 0.4, 0.0, 0.0, ax_ff_mps2=0.2))
    # Steady-speed command u = v_ref + kp' (v_ref - v) + gain T s a: kp' = kp + (1 + kp)(s - 1).
    ff = params.accel_ff_gain * 0.9 * 0.2
    assert out[0].ux_ss_mps == pytest.approx(0.5 + 2.0 * 0.1 + ff)
    assert out[1].ux_ss_mps == pytest.approx(0.5 + 5.0 * 0.1 + 2.0 * ff)
    assert out[1].uy_ss_mps == pytest.approx(out[0].uy_ss_mps)
    with pytest.raises(ValueError, match="lag_scales"):
        ml.set_plant((1.0, 1.0), (0.0, 1.0))


def test_the_controller_plans_and_feeds_forward_with_the_identified_lag() -> None:
    mission = load_mission("cea2012")
    profile = load_profile("high_speed")
    ctl = TrajectoryController(mission, profile, DESIGN)
    t_design = ctl.plan.nominal_time_s()
    ctl.reset(0.0)
    bank = ctl.adaptation.banks[0]
    scales = profile.adaptation.lag_scales
    for s, est in zip(scales, bank.estimators, strict=True):
        # As after a well excited flight on an x axis twice as slow: the 2x twin predicts best.
        est.P = est.P0 * 1e-4
        est.power = 0.001 + 0.05 * (s - 2.0) ** 2
    fx, fy = ctl.plant_fits()
    assert fx.lag_scale == pytest.approx(2.0, abs=1e-6) and fy.lag_scale == 1.0
    ctl._adapt(1.0)
    assert ctl.plant_lag_scale == (fx.lag_scale, 1.0)
    assert ctl.plan.drives is not None
    assert ctl.plan.drives[0].lag_s == pytest.approx(2.0 * ctl.drives[0].lag_s)
    assert ctl.plan.drives[1].lag_s == pytest.approx(ctl.drives[1].lag_s)
    assert ctl.plan.params.speed_lag_s == pytest.approx(2.0 * profile.planner.speed_lag_s)
    assert ctl.plan.nominal_time_s() > 1.05 * t_design
    assert ctl.midlevel._lag_scale == (fx.lag_scale, 1.0)
    ctl.reset(2.0)
    assert ctl.plant_lag_scale == (1.0, 1.0)
    assert ctl.plan.nominal_time_s() == pytest.approx(t_design)
