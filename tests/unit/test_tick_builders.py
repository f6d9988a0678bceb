"""The per-tick objects built without their frozen ``__init__`` (issue 17) are the dataclasses
they stand for: every field set (a field added later must be added to the builder too), equal to
the constructor's object, still frozen; and the RLS on plain floats is the textbook matrix RLS."""

from __future__ import annotations

import dataclasses
import math
import random
from pathlib import Path

import numpy as np
import pytest

from groundstation.benchmark import EpisodeSpec, run_episode
from groundstation.control.adaptation import AdaptationParams, AxisGainEstimator
from groundstation.control.controller import ControlOutput
from groundstation.control.midlevel import MidLevelOutput
from groundstation.safety import Health, Supervisor
from sim_backend.models.common import TruthState, VehicleInput


def _same_as_constructed(obj: object) -> None:
    cls = type(obj)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    assert set(vars(obj)) == names
    assert obj == cls(**vars(obj))
    with pytest.raises(dataclasses.FrozenInstanceError):
        obj.__setattr__(next(iter(names)), 0.0)


@pytest.mark.parametrize("model", ["simplified", "physical"])
def test_model_truth_is_a_complete_truth_state(model: str) -> None:
    emu = EpisodeSpec(case="t", model=model).sim_options(1).build_emulator()  # type: ignore[arg-type]
    emu.model.reset(z_m=1.0)
    vin = VehicleInput(-0.2, 0.1, 0.0, 0.1, hover=False, motors_on=True)
    for _ in range(40):
        emu.model.step(0.005, vin)
    truth = emu.model.truth()
    assert type(truth) is TruthState
    _same_as_constructed(truth)
    assert math.isfinite(truth.vx_mps) and truth.vx_mps != 0.0


@pytest.mark.timeout(600)
def test_a_flights_tick_objects_are_complete(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[type, object] = {}
    update = Supervisor.update

    def spy(self: Supervisor, now: float, health: Health) -> object:
        seen[Health] = health
        return update(self, now, health)

    from groundstation.control import controller as ctl
    from groundstation.control import midlevel as ml

    step, mstep = ctl.TrajectoryController.step, ml.MidLevelController.step

    def cspy(self: ctl.TrajectoryController, *a: object, **k: object) -> ControlOutput:
        out = step(self, *a, **k)  # type: ignore[arg-type]
        seen[ControlOutput] = out
        return out

    def mspy(self: ml.MidLevelController, *a: object, **k: object) -> MidLevelOutput:
        out = mstep(self, *a, **k)  # type: ignore[arg-type]
        seen[MidLevelOutput] = out
        return out

    monkeypatch.setattr(Supervisor, "update", spy)
    monkeypatch.setattr(ctl.TrajectoryController, "step", cspy)
    monkeypatch.setattr(ml.MidLevelController, "step", mspy)
    run_episode(EpisodeSpec(case="t", controller="high_speed", mission_timeout_s=3.0), 1)
    assert set(seen) == {Health, ControlOutput, MidLevelOutput}
    for obj in seen.values():
        _same_as_constructed(obj)


def test_the_float_rls_is_the_matrix_rls() -> None:
    params = AdaptationParams()
    est = AxisGainEstimator(params)
    theta = np.array([1.0, 0.0])
    cov0 = np.diag([params.prior_std_gain**2, params.prior_std_offset_mps**2])
    cov = cov0.copy()
    scale, power = params.noise_std_mps, params.noise_std_mps**2
    rng = random.Random(7)
    for i in range(400):
        x = math.sin(0.05 * i) * 1.5
        v = 0.7 * x + 0.05 + rng.gauss(0.0, 0.03) + (0.8 if i % 37 == 0 else 0.0)
        dt = 0.04 + 0.01 * rng.random()
        est.update(x, v, dt)
        # The textbook form: forgetting, covariance capped at the prior, clipped residual, K = P phi / s.
        cov = cov * math.exp(params.forgetting_per_s * dt)
        for j in (0, 1):
            if cov[j, j] > cov0[j, j]:
                f = math.sqrt(cov0[j, j] / cov[j, j])
                cov[j, :] *= f
                cov[:, j] *= f
        phi = np.array([x, 1.0])
        resid = v - float(phi @ theta)
        limit = params.outlier_sigmas * scale
        resid = max(-limit, min(limit, resid))
        decay = math.exp(-params.lag_forgetting_per_s * dt)
        power = decay * power + (1.0 - decay) * resid * resid
        scale = max(params.noise_floor_mps, 0.98 * scale + 0.02 * 1.25 * abs(resid))
        k = cov @ phi / (scale**2 + phi @ cov @ phi)
        theta = theta + k * resid
        theta[0] = min(params.gain_max, max(params.gain_min, theta[0]))
        cov = cov - np.outer(k, phi @ cov)
    np.testing.assert_allclose(est.theta, theta, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.P, cov, rtol=1e-9, atol=1e-15)
    assert est.power == pytest.approx(power, rel=1e-9)
    assert est.outliers > 0


def test_deferred_twin_steps_equal_stepping_each_twin() -> None:
    from groundstation.control.adaptation import AxisLagBank, _Twin, scaled_axis
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.shipped import shipped_file

    axis = load_simplified_params(shipped_file("models", "cea2013")).x
    params = AdaptationParams()
    bank = AxisLagBank(params, axis, 0.005)
    plain = [_Twin(scaled_axis(axis, s), 0.005) for s in params.lag_scales]
    bank.settle(0.4)
    for t in plain:
        t.settle(0.4)
    rng = random.Random(3)
    for i in range(700):
        u = rng.uniform(-1.5, 1.5)
        bank.advance(u)
        for t in plain:
            t.advance(u)
        if i % 9 == 0:
            bank.update(0.1, 0.045)  # a sample reads the twins: they must be current
            assert [t.speed for t in bank.twins] == [t.speed for t in plain]
    bank.flush()
    assert [(t.s1, t.s2) for t in bank.twins] == [(t.s1, t.s2) for t in plain]  # bit for bit


def test_memoised_mission_follows_a_quick_same_size_rewrite(tmp_path: Path) -> None:
    from groundstation.mission import load_mission
    from sim_backend.shipped import shipped_file

    src = Path(shipped_file("missions", "cea2012")).read_text()
    path = tmp_path / "m.yaml"
    path.write_text(src)
    first = load_mission(path)
    assert load_mission(path) is first  # memoised
    alt = 0.2 if first.altitude_m != 0.2 else 0.3
    edited = src.replace(f"altitude_m: {first.altitude_m}", f"altitude_m: {alt}")
    assert edited != src
    path.write_text(edited)  # at once: the mtime may not move
    assert load_mission(path).altitude_m == alt
