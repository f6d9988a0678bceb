"""The optimised Kalman filter (issue 17) gives the previous implementation's estimates.

The reference is the filterpy-based estimator as it was before the optimisation, kept verbatim in
``bench/baseline_estimator.py`` (also the baseline of ``bench/bench_tick.py``). Both are fed the
same synthetic input sequences: jittery and regular tick times, steps and random commands, a
changing heading, mocap dropouts, a mocap outlier and a wrong initial position (gating and
re-acquisition), lagged fixes (mocap age, navdata delay) and the AT-delay prediction ``ahead``.
Estimates, covariances, innovations, NIS and counters must agree within tolerances (never bit
for bit: the closed forms round differently from ``expm`` and filterpy's general matrix code).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.estimation import Estimator, EstimatorConfig, closed_form_discretisation
from sim_backend.models.common import VehicleInput
from sim_backend.models.simplified import SimplifiedModel, discretise_axis, load_simplified_params
from sim_backend.shipped import shipped_file

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from baseline_estimator import BaselineEstimator

DT = 0.03
FIELDS = ("x_m", "y_m", "vx_mps", "vy_mps", "wind_x", "wind_y", "vx_body_mps", "vy_body_mps")


def _close(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= tol * max(1.0, abs(b))


@pytest.mark.parametrize("model", ["paper_fig6", "cea2013"])
@pytest.mark.parametrize("dt", [1e-4, 0.005, 0.03, 0.0317, 0.5, 3.0])
def test_closed_form_discretisation_matches_expm(model: str, dt: float) -> None:
    """Both damping regimes are covered: paper_fig6's y axis is overdamped (xi 1.35), the others
    underdamped; cea2013's x axis has no zero."""
    params = load_simplified_params(shipped_file("models", model))
    for axis in (params.x, params.y):
        a, b = closed_form_discretisation(axis, dt), discretise_axis(axis, dt)
        got = [*a.ad[0], *a.ad[1], *a.bd, *a.c, *a.pd, a.pb, a.input_per_speed]
        want = [*b.ad[0], *b.ad[1], *b.bd, *b.c, *b.pd, b.pb, b.input_per_speed]
        assert got == pytest.approx(want, rel=1e-9, abs=1e-15)


def test_closed_form_discretisation_at_critical_damping() -> None:
    params = load_simplified_params(shipped_file("models", "paper_fig6"))
    import dataclasses

    axis = dataclasses.replace(params.x, xi=1.0)
    a, b = closed_form_discretisation(axis, DT), discretise_axis(axis, DT)
    assert [*a.ad[0], *a.ad[1], *a.bd, *a.pd, a.pb] == pytest.approx(
        [*b.ad[0], *b.ad[1], *b.bd, *b.pd, b.pb], rel=1e-9, abs=1e-15
    )
    with pytest.raises(ValueError, match="dt"):
        closed_form_discretisation(axis, 0.0)


def _inputs(model: str, seed: int, steps: int, jitter_s: float, plant: bool) -> list[tuple]:  # type: ignore[type-arg]
    """``plant``: the measurements come from the simplified model flown with the commands (with a
    wind and a yaw rate), so the filter tracks them; otherwise they follow a path unrelated to the
    commands, which keeps the gates and the re-acquisition busy."""
    rng = np.random.default_rng(seed)
    sim = SimplifiedModel(load_simplified_params(shipped_file("models", model)), seed=seed)
    sim.reset(z_m=1.0)
    sim.set_wind(0.2, -0.1)
    rows = []
    t = 0.0
    for k in range(steps):
        # Tick times on a 1 us grid: the reference keys its discretisations to the microsecond.
        if k:
            step = DT + (float(rng.uniform(-jitter_s, jitter_s)) if jitter_s else 0.0)
            t = round(t + step, 6)
        if k % 90 < 45:  # steps on both axes, then random commands
            pitch, roll = (-0.2, 0.15) if (k // 90) % 2 else (0.25, -0.1)
        else:
            pitch, roll = float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6))
        if plant:
            truth, sens = sim.truth(), sim.sensors()
            xy, vb, yaw = (truth.x_m, truth.y_m), (sens.vx_body_mps, sens.vy_body_mps), sens.psi_rad
        else:
            xy = (math.sin(0.01 * k), 0.5 * math.cos(0.013 * k))
            vb = (0.3 * float(rng.standard_normal()), 0.3 * float(rng.standard_normal()))
            yaw = 0.4 * math.sin(0.003 * (k - k % 2))  # the heading refreshes with the navdata
        mocap: tuple[float, float] | None = (
            xy[0] + 0.004 * float(rng.standard_normal()),
            xy[1] + 0.004 * float(rng.standard_normal()),
        )
        if k % 23 == 5 or 200 <= k < 215:
            mocap = None  # dropouts, a long one
        if k == 400:
            mocap = (xy[0] + 1.5, xy[1])  # an outlier: gated
        velocity: tuple[float, float] | None = None if k % 2 else vb  # navdata at half the rate
        if k == 300:
            velocity = (9.0, -9.0)  # gated
        age = float(rng.uniform(0.0, 0.04)) if k % 3 else 0.0
        rows.append((t, pitch, roll, mocap, velocity, yaw, age))
        if plant:
            step_s = rows[-1][0] - (rows[-2][0] if k else 0.0)
            sim.step(max(step_s, 1e-3), VehicleInput(pitch=pitch, roll=roll, yaw=0.2 * math.sin(0.01 * k)))
    return rows


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    ("model", "delays", "jitter_s", "start", "plant", "steps"),
    [
        ("paper_fig6", (0.0, 0.0), 0.0, (0.0, 0.0), True, 900),
        ("paper_fig6", (0.06, 0.045), 0.0, (0.1, -0.2), True, 900),
        ("cea2013", (0.08, 0.03), 0.002, (0.0, 0.0), True, 900),
        ("cea2013", (0.035, 0.035), 0.0, (3.0, 0.0), True, 900),  # wrong start: re-acquisition
        ("paper_fig6", (0.0, 0.0), 0.0, (0.0, 0.0), False, 900),
        ("cea2013", (0.05, 0.02), 0.003, (0.0, 0.0), False, 900),
        # A long run (a whole benchmark flight's steps): numerical drift shows only after a while.
        ("cea2013", (0.035, 0.035), 0.0, (0.0, 0.0), True, 4000),
    ],
)
def test_same_estimates_as_the_previous_implementation(
    model: str,
    delays: tuple[float, float],
    jitter_s: float,
    start: tuple[float, float],
    plant: bool,
    steps: int,
) -> None:
    params = load_simplified_params(shipped_file("models", model))
    config = EstimatorConfig(reacquire_after=5)
    new = Estimator(params, config, DT, *start)
    ref = BaselineEstimator(params, config, DT, *start)
    new.set_delays(*delays)
    ref.set_delays(*delays)
    tol = 1e-8
    rows = _inputs(model, 7, steps, jitter_s, plant)
    for k, (t, pitch, roll, mocap, velocity, yaw, age) in enumerate(rows):
        got = new.step(t, pitch, roll, mocap, velocity, yaw, age)
        want = ref.step(t, pitch, roll, mocap, velocity, yaw, age)
        got_ahead, want_ahead = new.ahead(yaw), ref.ahead(yaw)
        for name in FIELDS:
            for g, w in ((got, want), (got_ahead, want_ahead)):
                assert abs(getattr(g, name) - getattr(w, name)) <= tol, (k, name)
        assert got.mocap_used == want.mocap_used, k
        assert got.std_x_m == pytest.approx(want.std_x_m, rel=1e-8)
        assert got_ahead.t == pytest.approx(want_ahead.t, abs=1e-12)
        o, r = new.output, ref.output
        # Covariances relative to their scale (cross terms near 0 are judged against sqrt(Pii Pjj)).
        p_new, p_ref = np.array(o.P), np.array(r.P)
        scale = np.sqrt(np.outer(np.diag(p_ref), np.diag(p_ref)))
        assert np.max(np.abs(p_new - p_ref) / scale) <= 1e-7, k
        assert np.allclose(o.x, r.x, rtol=0.0, atol=tol), k
        for g, w in ((o.nis_pos, r.nis_pos), (o.nis_vel, r.nis_vel)):
            assert _close(g, w, 1e-6), (k, g, w)
        for g2, w2 in ((o.innovation_pos, r.innovation_pos), (o.innovation_vel, r.innovation_vel)):
            assert (g2 is None) == (w2 is None), k
            if g2 is not None and w2 is not None:
                assert g2 == pytest.approx(w2, abs=tol), k
        counters = (o.rejected_pos, o.rejected_vel, o.mocap_dropouts, o.reacquisitions)
        assert counters == (r.rejected_pos, r.rejected_vel, r.mocap_dropouts, r.reacquisitions), k
    # The sequence exercised what it is meant to (otherwise the comparison proves little).
    assert new.rejected_pos >= 1 and new.rejected_vel >= 1 and new.mocap_dropouts >= 30
    if start[0] > 1.0 or not plant:
        assert new.reacquisitions >= 1
    if plant:  # the filter tracked the plant: the comparison is of a working filter
        last_fix = next(row[3] for row in reversed(rows) if row[3] is not None)
        assert math.dist((got.x_m, got.y_m), last_fix) < 0.05


def test_the_reference_is_the_filterpy_implementation() -> None:
    """Guard against the reference silently becoming the new code."""
    params = load_simplified_params(shipped_file("models", "paper_fig6"))
    ref = BaselineEstimator(params, EstimatorConfig(), DT)
    from filterpy.kalman import KalmanFilter

    assert isinstance(ref.kf, KalmanFilter)
    assert not isinstance(Estimator(params, EstimatorConfig(), DT).kf, KalmanFilter)


def test_a_sub_nanosecond_step_predicts() -> None:
    """Steps shorter than the cache key's resolution keep their own length (the previous
    implementation rounded them to 0 and failed in ``expm``'s argument check)."""
    params = load_simplified_params(shipped_file("models", "cea2013"))
    est = Estimator(params, EstimatorConfig(), DT)
    est.step(0.0, 0.0, 0.0, (0.0, 0.0), None, 0.0)
    p_before = est.kf.P[0, 0]
    e = est.step(1e-10, 0.3, 0.0, None, None, 0.0)
    assert math.isfinite(e.x_m) and abs(e.x_m) < 1e-12
    assert est.kf.P[0, 0] >= p_before
