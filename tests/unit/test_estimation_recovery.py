"""The filter recovers from a diverged state (session 6).

Re-initialising the position alone after a run of rejected fixes kept the cause: with a wrong wind
the estimate ran off again within a few ticks, for good, and a speed the navdata gate rejects was
never corrected. Now a re-acquisition restarts the filter from the fix (no wind, the initial
covariance) and a run of rejected navdata speeds restarts the body speeds from the measurement."""

from __future__ import annotations

import math

from groundstation.estimation import S1X, S2X, WX, Estimator, EstimatorConfig
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

DT = 0.03
MODEL = load_simplified_params(shipped_file("models", "cea2013"))


def test_a_wrong_wind_does_not_lock_the_filter_out() -> None:
    est = Estimator(MODEL, EstimatorConfig(), DT)
    t = 0.0
    for _ in range(100):  # settle on a drone at rest at the origin
        t += DT
        est.step(t, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
    est.kf.xl[WX] = 2.0  # a diverged wind estimate (the drone is still at rest)
    errors: list[float] = []
    rejected_before = 0
    for k in range(400):
        t += DT
        out = est.step(t, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
        errors.append(math.hypot(out.x_m, out.y_m))
        if k == 199:
            rejected_before = est.rejected_pos
    # Within 6 s the filter agrees with the fixes again and stays there (the old rule re-acquired
    # every ten ticks for ever: the wrong wind carried the estimate off each time).
    assert est.reacquisitions >= 1
    assert max(errors[200:]) < 0.02
    assert est.rejected_pos == rejected_before
    assert abs(est.kf.xl[WX]) < 0.2


def test_a_run_of_rejected_navdata_speeds_restarts_the_body_speeds() -> None:
    config = EstimatorConfig(reacquire_after=5)
    est = Estimator(MODEL, config, DT)
    t = 0.0
    for _ in range(50):
        t += DT
        est.step(t, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0)
    cx0 = est._cx[0]
    est.kf.xl[S1X], est.kf.xl[S2X] = 3.0 / cx0, 0.0  # 3 m/s forward, the navdata says 0
    speeds = []
    for _ in range(config.reacquire_after):
        t += DT
        speeds.append(est.step(t, 0.0, 0.0, None, (0.0, 0.0), 0.0).vx_body_mps)
    assert speeds[0] > 1.0  # gated out: the filter does not believe the navdata at first
    assert est.rejected_vel == config.reacquire_after
    assert est.reacquisitions == 1
    assert abs(speeds[-1]) < 1e-9  # restarted at the measured speed
    t += DT
    out = est.step(t, 0.0, 0.0, None, (0.05, 0.0), 0.0)
    assert out.vx_body_mps > 0.0 and est.rejected_vel == config.reacquire_after  # accepted again
