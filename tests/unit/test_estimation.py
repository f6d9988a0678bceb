"""Kalman filter: tracking the simplified model, noise reduction, wind, dropouts, gating."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.estimation import Estimator, EstimatorConfig
from sim_backend.models.common import VehicleInput
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params
from sim_backend.shipped import shipped_file

MODEL = load_simplified_params(shipped_file("models", "paper_fig6"))
DT = 0.03


def _commands(k: int) -> tuple[float, float]:
    """A deterministic excitation: steps on both axes every 2 s."""
    levels = (-0.2, 0.1, 0.0, 0.3, -0.1, 0.0)
    return levels[(k // 67) % 6], levels[(k // 67 + 2) % 6]


def _run(
    steps: int,
    config: EstimatorConfig | None = None,
    wind: tuple[float, float] = (0.0, 0.0),
    mocap_std: float = 0.003,
    seed: int = 3,
    dropout: range | None = None,
    outlier_at: int | None = None,
) -> tuple[Estimator, list[tuple[float, float, float, float]]]:
    model = SimplifiedModel(MODEL, seed=seed)
    model.reset(z_m=1.0)
    model.set_wind(*wind)
    est = Estimator(MODEL, config or EstimatorConfig(), DT)
    rng = np.random.default_rng(seed)
    errors = []
    pitch = roll = 0.0
    for k in range(steps):
        truth, sens = model.truth(), model.sensors()
        mocap: tuple[float, float] | None = (
            truth.x_m + mocap_std * float(rng.standard_normal()),
            truth.y_m + mocap_std * float(rng.standard_normal()),
        )
        if dropout is not None and k in dropout:
            mocap = None
        if outlier_at is not None and k == outlier_at:
            mocap = (truth.x_m + 1.0, truth.y_m)
        e = est.step(k * DT, pitch, roll, mocap, (sens.vx_body_mps, sens.vy_body_mps), sens.psi_rad)
        errors.append(
            (e.x_m - truth.x_m, e.y_m - truth.y_m, e.vx_mps - truth.vx_mps, e.vy_mps - truth.vy_mps)
        )
        pitch, roll = _commands(k)
        model.step(DT, VehicleInput(pitch=pitch, roll=roll))
    return est, errors


def test_filters_the_noise() -> None:
    _, errors = _run(1000, mocap_std=0.01)
    tail = np.array(errors[200:])
    pos_rms = float(np.sqrt(np.mean(tail[:, :2] ** 2)))
    vel_rms = float(np.sqrt(np.mean(tail[:, 2:] ** 2)))
    assert pos_rms < 0.01 * 0.8  # better than one mocap fix
    assert vel_rms < 0.05  # the optical-flow noise is 0.05 m/s per sample


def test_estimates_a_constant_wind() -> None:
    est, errors = _run(2000, wind=(0.3, -0.2))
    e = est.estimate(0.0)
    assert e.wind_x == pytest.approx(0.3, abs=0.05)
    assert e.wind_y == pytest.approx(-0.2, abs=0.05)
    tail = np.array(errors[1000:])
    assert float(np.max(np.abs(tail[:, :2]))) < 0.02


def test_mocap_dropout_predicts_with_the_model() -> None:
    est, errors = _run(600, dropout=range(300, 320))  # 0.6 s without mocap
    assert est.mocap_dropouts == 20
    worst = max(math.hypot(ex, ey) for ex, ey, _, _ in errors[300:320])
    assert worst < 0.05
    assert est.output.innovation_pos is not None  # fixes came back afterwards


def test_both_sensors_missing_is_a_pure_prediction() -> None:
    est = Estimator(MODEL, EstimatorConfig(), DT)
    est.step(0.0, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
    p_before = est.kf.P[0, 0]
    e = est.step(DT, -0.3, 0.0, None, None, 0.0)
    assert est.kf.P[0, 0] > p_before  # uncertainty grows
    assert e.vx_mps > 0.0  # the pitch command (nose down) predicts forward speed
    assert est.output.innovation_pos is None and est.output.nis_pos is None


def test_outlier_is_gated_and_counted() -> None:
    est, errors = _run(400, outlier_at=300)
    assert est.rejected_pos == 1
    assert abs(errors[300][0]) < 0.02  # the 1 m jump did not pull the estimate
    out = est.output
    assert out.rejected_pos == 1 and len(out.x) == 8 and len(out.P) == 8


def test_reacquires_after_a_wrong_initial_position() -> None:
    est = Estimator(MODEL, EstimatorConfig(reacquire_after=5), DT, x0_m=5.0, y0_m=0.0)
    for k in range(6):
        e = est.step(k * DT, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
    assert est.reacquisitions == 1
    assert abs(e.x_m) < 0.05


def test_yaw_rotates_the_body_velocity() -> None:
    est = Estimator(MODEL, EstimatorConfig(), DT)
    yaw = math.pi / 2
    for k in range(200):
        e = est.step(k * DT, 0.0, 0.0, None, (1.0, 0.0), yaw)  # body forward = world +y
    assert e.vx_body_mps == pytest.approx(1.0, abs=0.05)
    assert e.vy_mps == pytest.approx(1.0, abs=0.05)
    assert e.vx_mps == pytest.approx(0.0, abs=0.05)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="mocap_std_m"):
        EstimatorConfig(mocap_std_m=0.0)
    with pytest.raises(ValueError, match="gate_chi2"):
        EstimatorConfig(gate_chi2=-1.0)


def test_the_fast_estimate_is_a_frozen_state_estimate() -> None:
    """The filter builds its estimates without the dataclass's ``__init__`` (issue 17): they must be
    the same objects the constructor gives (equal, same fields, still frozen)."""
    import dataclasses

    from groundstation.estimation import StateEstimate, _make_estimate

    values = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, True)
    fast, slow = _make_estimate(*values), StateEstimate(*values)
    assert fast == slow and repr(fast) == repr(slow) and hash(fast) == hash(slow)
    assert dataclasses.astuple(fast) == values
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.x_m = 0.0  # type: ignore[misc]
    est = Estimator(MODEL, EstimatorConfig(), DT)
    got = est.step(0.0, 0.1, 0.0, (0.0, 0.0), (0.0, 0.0), 0.3)
    assert isinstance(got, StateEstimate) and dataclasses.replace(got, x_m=1.0).x_m == 1.0
