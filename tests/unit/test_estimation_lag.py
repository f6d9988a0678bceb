"""The filter's model at the plant's identified lag (issue 11): the design model's LTI block
time-scaled per axis, its steps cached per (quantised) scale."""

# Kalman-filter textbook names (F, B, Q) are kept upper case on purpose.
# ruff: noqa: N806

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from groundstation.control.adaptation import scaled_axis
from groundstation.estimation import (
    LAG_SCALE_STEP,
    Estimator,
    EstimatorConfig,
    closed_form_discretisation,
    quantise_scale,
    scaled_discretisation,
)
from sim_backend.models.common import VehicleInput
from sim_backend.models.simplified import (
    AxisDiscretisation,
    SimplifiedModel,
    SimplifiedParams,
    discretise_axis,
    load_simplified_params,
)
from sim_backend.shipped import shipped_file

MODEL = load_simplified_params(shipped_file("models", "cea2013"))
DT = 0.03


def _response(d: AxisDiscretisation, steps: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Speed and position of one axis driven by a unit step then a reversal (exact steps)."""
    s = np.zeros(2)
    p = 0.0
    speeds, positions = [], []
    ad, bd = np.array(d.ad), np.array(d.bd)
    for k in range(steps):
        u = 1.0 if k < steps // 2 else -0.5
        p += d.pd[0] * s[0] + d.pd[1] * s[1] + d.pb * u
        s = ad @ s + bd * u
        speeds.append(d.c[0] * s[0] + d.c[1] * s[1])
        positions.append(p)
    return np.array(speeds), np.array(positions)


@pytest.mark.parametrize("scale", [1.0, 1.5, 2.35, 3.0])
@pytest.mark.parametrize("axis_name", ["x", "y"])  # y has a zero, x has none
def test_scaled_step_is_the_slower_plants_exact_step(axis_name: str, scale: float) -> None:
    axis = getattr(MODEL, axis_name)
    ours = scaled_discretisation(axis, DT, scale)
    reference = discretise_axis(scaled_axis(axis, scale), DT)  # expm of the slower plant itself
    v_ours, p_ours = _response(ours)
    v_ref, p_ref = _response(reference)
    np.testing.assert_allclose(v_ours, v_ref, atol=1e-9)
    np.testing.assert_allclose(p_ours, p_ref, atol=1e-9)
    # The speed read-out is the design's whatever the scale: a scale change keeps v = C s.
    assert ours.c == closed_form_discretisation(axis, DT).c


def test_scale_one_is_the_design_step() -> None:
    assert scaled_discretisation(MODEL.y, DT, 1.0) == closed_form_discretisation(MODEL.y, DT)
    with pytest.raises(ValueError, match="scale"):
        scaled_discretisation(MODEL.y, DT, 0.0)


def test_quantise_scale() -> None:
    assert quantise_scale(1.0) == 1.0
    assert quantise_scale(1.62) == pytest.approx(1.6)
    assert quantise_scale(2.376) == pytest.approx(2.4)
    assert quantise_scale(0.0) == LAG_SCALE_STEP


def _slow(model: SimplifiedParams, sx: float, sy: float) -> SimplifiedParams:
    return dataclasses.replace(model, x=scaled_axis(model.x, sx), y=scaled_axis(model.y, sy))


def _commands(k: int) -> tuple[float, float]:
    """Steps on both axes every 2 s (corners, as a route has)."""
    levels = (-0.2, 0.15, 0.0, 0.25, -0.1, 0.0)
    return levels[(k // 67) % 6], levels[(k // 67 + 2) % 6]


def _fly(
    plant: SimplifiedParams, lag_scale: tuple[float, float] | None, steps: int = 1200, seed: int = 5
) -> tuple[float, float]:
    """(largest |wind| estimate after the first 3 s, RMS speed error) of the filter on ``plant``."""
    model = SimplifiedModel(plant, seed=seed)
    model.reset(z_m=1.0)
    config = EstimatorConfig(lag_model_fraction=1.0)
    est = Estimator(MODEL, config, DT)
    rng = np.random.default_rng(seed)
    pitch = roll = 0.0
    wind_max, sq = 0.0, 0.0
    for k in range(steps):
        if lag_scale is not None:
            est.lag_scale = lag_scale
        truth, sens = model.truth(), model.sensors()
        noise = 0.002 * rng.standard_normal(2)
        mocap = (truth.x_m + float(noise[0]), truth.y_m + float(noise[1]))
        e = est.step(k * DT, pitch, roll, mocap, (sens.vx_body_mps, sens.vy_body_mps), sens.psi_rad)
        if k * DT > 3.0:
            wind_max = max(wind_max, math.hypot(e.wind_x, e.wind_y))
        sq += (e.vx_mps - truth.vx_mps) ** 2 + (e.vy_mps - truth.vy_mps) ** 2
        pitch, roll = _commands(k)
        model.step(DT, VehicleInput(pitch=pitch, roll=roll))
    return wind_max, math.sqrt(sq / steps)


@pytest.mark.timeout(120)
def test_a_slow_plant_is_predicted_without_fake_wind() -> None:
    plant = _slow(MODEL, 2.0, 2.5)
    wind_design, err_design = _fly(plant, None)
    wind_scaled, err_scaled = _fly(plant, (2.0, 2.5))
    # With the design lag the filter explains the slow plant by a wind that swings at every step
    # of the commands; at the plant's lag it needs none.
    assert wind_design > 0.3
    assert wind_scaled < 0.1
    assert err_scaled < err_design


@pytest.mark.timeout(120)
def test_the_design_plant_at_scale_one_is_unchanged() -> None:
    # Setting the design's scale is a no-op: the same estimates as a filter never told.
    assert _fly(MODEL, (1.0, 1.0), steps=400) == _fly(MODEL, None, steps=400)


def test_lag_model_fraction_zero_keeps_the_design_lag() -> None:
    est = Estimator(MODEL, EstimatorConfig(lag_model_fraction=0.0, lag_noise_power=0.0), DT)
    ref = Estimator(MODEL, EstimatorConfig(), DT)
    est.lag_scale = (2.0, 2.0)
    F, B, Q = est.transition(DT, 0.3)
    F0, B0, Q0 = ref.transition(DT, 0.3)
    np.testing.assert_array_equal(F, F0)
    np.testing.assert_array_equal(B, B0)
    np.testing.assert_array_equal(Q, Q0)


def test_transition_follows_the_scale_and_the_cache_is_keyed_on_it() -> None:
    est = Estimator(MODEL, EstimatorConfig(lag_model_fraction=1.0), DT)
    F1, B1, _ = est.transition(DT, 0.0)
    est.lag_scale = (1.62, 1.0)  # quantised to 1.6
    assert est.lag_scale == pytest.approx((1.6, 1.0))
    F2, B2, _ = est.transition(DT, 0.0)
    expected = scaled_discretisation(MODEL.x, DT, 1.6)
    assert F2[2, 2] == pytest.approx(expected.ad[0][0]) and F2[2, 3] == pytest.approx(expected.ad[0][1])
    # The x block moved, the y block did not; B is per unit of steady-speed input.
    assert not np.allclose(F2[2:4, 2:4], F1[2:4, 2:4])
    np.testing.assert_allclose(F2[4:6, 4:6], F1[4:6, 4:6])
    v_per_input = np.array(est._cx) @ B2[2:4, 0]
    v_design = np.array(est._cx) @ B1[2:4, 0]
    assert 0.0 < v_per_input < v_design / 1.6  # one step of the slower block moves the speed less
    keys = set(est._templates)
    assert any(key[1:] == (1.0, 1.0) for key in keys) and any(key[1:] == (1.6, 1.0) for key in keys)
    # A scale that moves within one quantum reuses the template, and the cache stays bounded
    # however the scale wanders.
    est.lag_scale = (1.61, 1.0)
    est.transition(DT, 0.0)
    assert set(est._templates) == keys
    for k in range(200):
        est.lag_scale = (1.0 + 0.01 * k, 1.0 + 0.005 * k)
        est.transition(DT, 0.01 * k)
    assert len(est._templates) <= 33
    assert len(est._predicts) <= 9


def test_config_validation_of_the_lag_keys() -> None:
    with pytest.raises(ValueError, match="lag_model_fraction"):
        EstimatorConfig(lag_model_fraction=1.5)
    with pytest.raises(ValueError, match="lag_noise_power"):
        EstimatorConfig(lag_noise_power=-1.0)
