"""The Fig. 11 cascade: map inversion, signs, saturations, anti-windup, yaw rotation."""

from __future__ import annotations

import math

import pytest

from groundstation.control.midlevel import (
    FrictionMap,
    MidLevelController,
    MidLevelParams,
    PidGains,
    SineMap,
)
from groundstation.mission import KinematicLimits
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

MODEL = load_simplified_params(shipped_file("models", "paper_fig6"))
MAP_X = FrictionMap.from_axis(MODEL.x)
MAP_Y = FrictionMap.from_axis(MODEL.y)


def _ctrl(**kw: object) -> MidLevelController:
    params = MidLevelParams(**kw)  # type: ignore[arg-type]
    return MidLevelController(params, KinematicLimits(), MAP_X, MAP_Y, (0.8, 3.0))


def test_map_inverse_uses_the_monotonic_branch() -> None:
    # x: 3.32 m/s at -0.6 then back down to 3.05 at -1.0: only [-0.6, 0.6] can be inverted.
    assert MAP_X.commands == (-0.6, -0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 0.6)
    assert MAP_X.speed_range == (-3.32, 3.32)
    assert MAP_Y.speed_range == (-2.14, 2.14)
    for v in (-3.0, -1.0, -0.3, 0.0, 0.5, 2.0, 3.3):
        assert MODEL.x.static_speed(MAP_X.inverse(v)) == pytest.approx(v, abs=1e-9)
    for v in (-2.1, -0.5, 0.0, 0.2, 1.9):
        assert MODEL.y.static_speed(MAP_Y.inverse(v)) == pytest.approx(v, abs=1e-9)
    # The data's signs: forward (+vx) needs pitch < 0, left (+vy) needs roll > 0.
    assert MAP_X.inverse(1.0) < 0.0 and MAP_Y.inverse(1.0) > 0.0
    assert MAP_X.inverse(99.0) == -0.6  # clipped to the reachable range


def test_sine_map_inverse() -> None:
    # CVG's AR.Drone 1 form, vx = -2.625 sin(2.703 u) (cea-benchmark 2.3).
    sine = SineMap(-2.625, 2.703, -2.625, 2.703)
    fmap = FrictionMap.from_sine(sine)
    for v in (-2.0, -0.7, 0.0, 1.3, 2.5):
        u = fmap.inverse(v)
        assert -2.625 * math.sin(2.703 * u) == pytest.approx(v, abs=0.02)
    assert fmap.inverse(1.0) == pytest.approx(-(1 / 2.703) * math.asin(1.0 / 2.625), abs=0.005)
    with pytest.raises(ValueError, match="sign"):
        SineMap(-2.0, 2.0, 2.0, 2.0)


def test_steady_state_feed_forward_only() -> None:
    ctrl = _ctrl(speed_x=PidGains(kp=0.0, ki=0.0), speed_y=PidGains(kp=0.0, ki=0.0), pos_kp=0.0, pos_kd=0.0)
    out = ctrl.step(0.0, 0.0, 0.0, 1.0, 0.5, (0.894, 0.447), 1.0, 0.5, 0.0)
    # With no error the command is the map inverse of the reference speed: the drone holds it.
    assert MODEL.x.static_speed(out.pitch) == pytest.approx(1.0)
    assert MODEL.y.static_speed(out.roll) == pytest.approx(0.5)


def test_yaw_rotates_world_references_into_the_body() -> None:
    ctrl = _ctrl(speed_x=PidGains(kp=0.0, ki=0.0), speed_y=PidGains(kp=0.0, ki=0.0), pos_kp=0.0, pos_kd=0.0)
    # Heading +90 deg (nose along world +y): a world +y speed is body +x (pitch forward).
    out = ctrl.step(0.0, 0.0, 0.0, 0.0, 1.0, (0.0, 1.0), 0.0, 1.0, math.pi / 2)
    assert out.ux_ss_mps == pytest.approx(1.0) and out.uy_ss_mps == pytest.approx(0.0, abs=1e-12)
    assert out.pitch < 0.0 and out.roll == pytest.approx(0.0, abs=1e-9)


def test_position_loop_acts_across_the_track_only_and_is_limited() -> None:
    ctrl = _ctrl(pos_kp=2.0, pos_kd=0.0, cross_speed_max_mps=0.5, speed_x=PidGains(kp=0.0, ki=0.0))
    out = ctrl.step(0.0, 0.4, 3.0, 1.0, 0.0, (1.0, 0.0), 1.0, 0.0, 0.0)
    assert out.vx_ref_mps == pytest.approx(1.0)  # along-track error ignored: only the plan
    assert out.vy_ref_mps == pytest.approx(0.5)  # 2 * 3 m clipped to 0.5 m/s
    hover = _ctrl(pos_kp=2.0, pos_kd=0.0, hover_speed_max_mps=0.6)
    out = hover.step(0.0, 3.0, 4.0, 0.0, 0.0, None, 0.0, 0.0, 0.0)
    assert math.hypot(out.vx_ref_mps, out.vy_ref_mps) == pytest.approx(0.6)
    assert out.vy_ref_mps / out.vx_ref_mps == pytest.approx(4.0 / 3.0)


def test_outputs_are_bounded_and_tilt_saturated() -> None:
    ctrl = _ctrl(pos_kp=4.0, speed_x=PidGains(kp=5.0, ki=2.0), speed_y=PidGains(kp=5.0, ki=2.0))
    for k in range(50):
        out = ctrl.step(0.03 * k, 50.0, -50.0, 3.0, -3.0, None, -3.0, 2.0, 0.3)
        assert -1.0 <= out.pitch <= 1.0 and -1.0 <= out.roll <= 1.0
        assert out.pitch**2 + out.roll**2 <= 1.0 + 1e-9
        assert abs(out.vx_ref_mps) <= 3.3 and abs(out.vy_ref_mps) <= 2.2


def test_conditional_integration_anti_windup() -> None:
    gains = PidGains(kp=1.0, ki=1.0, integral_max_mps=10.0)
    ctrl = _ctrl(speed_x=gains, speed_y=gains, pos_kp=0.0, pos_kd=0.0)
    # A reference the drone cannot meet: saturated the whole time, the integral must not grow.
    for k in range(100):
        out = ctrl.step(0.03 * k, 0.0, 0.0, 3.2, 0.0, (1.0, 0.0), 0.0, 0.0, 0.0)
        assert out.saturated
    assert ctrl._i_spd[0] == pytest.approx(0.0)
    # Unsaturated, a steady error integrates.
    ctrl.reset()
    for k in range(10):
        ctrl.step(0.03 * k, 0.0, 0.0, 0.5, 0.0, (1.0, 0.0), 0.4, 0.0, 0.0)
    assert ctrl._i_spd[0] == pytest.approx(0.1 * 0.03 * 9)


def test_command_low_pass() -> None:
    ctrl = _ctrl(command_tau_s=0.3, speed_x=PidGains(kp=0.0, ki=0.0), pos_kp=0.0, pos_kd=0.0)
    first = ctrl.step(0.0, 0.0, 0.0, 2.0, 0.0, (1.0, 0.0), 2.0, 0.0, 0.0)
    second = ctrl.step(0.03, 0.0, 0.0, 2.0, 0.0, (1.0, 0.0), 2.0, 0.0, 0.0)
    target = MAP_X.inverse(2.0)
    # The first step (no dt yet) passes through; then it moves towards the target by 1 - e^(-dt/tau).
    assert first.pitch == pytest.approx(target)
    assert second.pitch == pytest.approx(target)
    ctrl.reset()
    ctrl.step(0.0, 0.0, 0.0, 0.0, 0.0, (1.0, 0.0), 0.0, 0.0, 0.0)
    out = ctrl.step(0.03, 0.0, 0.0, 2.0, 0.0, (1.0, 0.0), 2.0, 0.0, 0.0)
    assert out.pitch == pytest.approx(target * (1 - math.exp(-0.1)))


def test_bad_params() -> None:
    with pytest.raises(ValueError, match="linear_fraction"):
        MidLevelParams(linear_fraction=0.0)
    with pytest.raises(ValueError, match="kp"):
        PidGains(kp=-1.0)
