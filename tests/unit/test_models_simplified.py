"""The paper's simplified model (Fig. 3, Fig. 6): steady states, second-order shape, zero, saturation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from sim_backend.configfile import ConfigFileError
from sim_backend.models import (
    AxisParams,
    SensorNoise,
    SimplifiedModel,
    SimplifiedParams,
    VehicleInput,
    VehicleLimits,
    VehicleModel,
    load_simplified_params,
    saturate_tilt,
    simulate_open_loop,
)
from sim_backend.models.simplified import discretise_axis, params_to_mapping
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
FIG6 = shipped_file("models", "paper_fig6")
QUIET = SensorNoise(0.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def fig6() -> SimplifiedParams:
    return load_simplified_params(FIG6)


def _quiet(params: SimplifiedParams) -> SimplifiedParams:
    return dataclasses.replace(params, noise=QUIET)


def _step_x(params: SimplifiedParams, pitch: float, duration_s: float, dt: float = 0.005) -> np.ndarray:
    t = np.arange(0.0, duration_s, dt)
    vx, _, _, _ = simulate_open_loop(params, t, np.full(t.size, pitch), np.zeros(t.size))
    return vx


def test_fig6_file_carries_the_paper_values(fig6: SimplifiedParams) -> None:
    assert (fig6.x.K, fig6.x.xi, fig6.x.wn_radps, fig6.x.wz_radps) == (0.979, 0.724, 1.79, None)
    assert (fig6.y.K, fig6.y.xi, fig6.y.wn_radps, fig6.y.wz_radps) == (0.980, 1.35, 0.852, 6.33)
    # The measured steady-state table (cea-benchmark.md 1.5) with the data's signs.
    assert fig6.x.static_speed(-0.4) == pytest.approx(3.01)
    assert fig6.x.static_speed(0.4) == pytest.approx(-3.01)
    assert fig6.y.static_speed(0.1) == pytest.approx(0.55)
    assert fig6.y.static_speed(-1.0) == pytest.approx(-1.90)
    assert fig6.x.static_speed(0.0) == 0.0


@pytest.mark.parametrize("pitch", [-1.0, -0.25, -0.1, 0.3, 0.6])
def test_x_steady_state_is_k_times_map(fig6: SimplifiedParams, pitch: float) -> None:
    vx = _step_x(fig6, pitch, 30.0, dt=0.05)
    assert vx[-1] == pytest.approx(fig6.x.K * fig6.x.static_speed(pitch), abs=1e-6)


@pytest.mark.parametrize("roll", [-0.7, 0.15, 0.5, 1.0])
def test_y_steady_state_is_k_times_map(fig6: SimplifiedParams, roll: float) -> None:
    t = np.arange(0.0, 40.0, 0.05)
    _, vy, _, _ = simulate_open_loop(fig6, t, np.zeros(t.size), np.full(t.size, roll))
    assert vy[-1] == pytest.approx(fig6.y.K * fig6.y.static_speed(roll), abs=1e-5)


def test_x_step_has_the_second_order_overshoot_and_peak_time(fig6: SimplifiedParams) -> None:
    dt = 0.001
    vx = _step_x(fig6, -0.2, 8.0, dt)
    final = fig6.x.K * fig6.x.static_speed(-0.2)
    xi, wn = fig6.x.xi, fig6.x.wn_radps
    expected_overshoot = math.exp(-math.pi * xi / math.sqrt(1.0 - xi * xi))  # 3.7 %
    expected_peak_s = math.pi / (wn * math.sqrt(1.0 - xi * xi))  # 2.54 s
    k_peak = int(np.argmax(vx))
    assert vx[k_peak] / final - 1.0 == pytest.approx(expected_overshoot, abs=2e-4)
    assert k_peak * dt == pytest.approx(expected_peak_s, abs=2 * dt)
    # 10-90 % rise time of an underdamped 2nd-order system, numerically from the closed form.
    wd = wn * math.sqrt(1.0 - xi * xi)
    tt = np.arange(0.0, 8.0, dt)
    closed = 1.0 - np.exp(-xi * wn * tt) * (np.cos(wd * tt) + xi * wn / wd * np.sin(wd * tt))
    np.testing.assert_allclose(vx / final, closed, atol=1e-9)


def test_overdamped_axis_without_zero_does_not_overshoot(fig6: SimplifiedParams) -> None:
    no_zero = dataclasses.replace(fig6, y=dataclasses.replace(fig6.y, wz_radps=None))
    t = np.arange(0.0, 30.0, 0.01)
    _, vy, _, _ = simulate_open_loop(no_zero, t, np.zeros(t.size), np.full(t.size, 0.3))
    final = no_zero.y.K * no_zero.y.static_speed(0.3)
    assert np.all(np.diff(vy) >= -1e-12)
    assert vy.max() <= final * (1.0 + 1e-9)


def test_the_zero_adds_the_scaled_derivative(fig6: SimplifiedParams) -> None:
    # G(s) (s/wz + 1): the response with the zero is v + v'/wz of the response without it.
    dt = 0.0005
    t = np.arange(0.0, 6.0, dt)
    roll = np.full(t.size, 0.3)
    no_zero = dataclasses.replace(fig6, y=dataclasses.replace(fig6.y, wz_radps=None))
    _, vy_zero, _, _ = simulate_open_loop(fig6, t, np.zeros(t.size), roll)
    _, vy_plain, _, _ = simulate_open_loop(no_zero, t, np.zeros(t.size), roll)
    derivative = np.gradient(vy_plain, dt)
    predicted = vy_plain + derivative / fig6.y.wz_radps
    np.testing.assert_allclose(vy_zero[10:], predicted[10:], atol=2e-6)
    # ... which makes the start faster: at 1 s the zero's response is clearly ahead.
    k = int(1.0 / dt)
    assert vy_zero[k] > vy_plain[k] * 1.1


def test_saturate_tilt_scales_onto_the_unit_circle() -> None:
    assert saturate_tilt(0.3, -0.4) == (0.3, -0.4)
    r, p = saturate_tilt(1.0, -1.0)
    assert math.hypot(r, p) == pytest.approx(1.0)
    assert r == pytest.approx(-p)
    r, p = saturate_tilt(0.0, 1.0)
    assert (r, p) == (0.0, 1.0)


def test_2d_command_saturation_limits_the_combined_tilt(fig6: SimplifiedParams) -> None:
    t = np.arange(0.0, 40.0, 0.05)
    vx, vy, _, _ = simulate_open_loop(fig6, t, np.full(t.size, -0.8), np.full(t.size, 0.8))
    u = 0.8 / math.hypot(0.8, 0.8)
    assert vx[-1] == pytest.approx(fig6.x.K * fig6.x.static_speed(-u), abs=1e-5)
    assert vy[-1] == pytest.approx(fig6.y.K * fig6.y.static_speed(u), abs=1e-5)
    # Inside the disc nothing is scaled.
    vx2, _, _, _ = simulate_open_loop(fig6, t, np.full(t.size, -0.5), np.full(t.size, 0.5))
    assert vx2[-1] == pytest.approx(fig6.x.K * fig6.x.static_speed(-0.5), abs=1e-5)
    # The model applies the same saturation.
    model = SimplifiedModel(_quiet(fig6), seed=0)
    model.reset(z_m=1.0)
    for _ in range(800):
        model.step(0.05, VehicleInput(roll=0.8, pitch=-0.8))
    assert model.truth().vx_mps == pytest.approx(vx[-1], abs=1e-5)
    assert model.truth().roll_rad == pytest.approx(u * VehicleLimits().euler_angle_max_rad, abs=1e-6)


def _fly(model: SimplifiedModel, commands: np.ndarray, dt: float) -> np.ndarray:
    out = [model.truth()]
    for pitch, roll in commands[:-1]:
        model.step(dt, VehicleInput(roll=float(roll), pitch=float(pitch)))
        out.append(model.truth())
    return np.array([[s.vx_mps, s.vy_mps, s.x_m, s.y_m] for s in out])


def _cea_like_commands(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    levels = rng.choice([-1.0, -0.6, -0.3, -0.1, 0.0, 0.1, 0.2, 0.4, 1.0], size=(n // 40 + 1, 2))
    return np.repeat(levels, 40, axis=0)[:n]


def test_simulate_open_loop_equals_stepping_the_model(fig6: SimplifiedParams) -> None:
    dt = 0.06
    n = 400
    cmds = _cea_like_commands(n, seed=3)
    t = np.arange(n) * dt
    vx, vy, x, y = simulate_open_loop(fig6, t, cmds[:, 0], cmds[:, 1])
    model = SimplifiedModel(_quiet(fig6), seed=5)
    model.reset(z_m=1.0)
    stepped = _fly(model, cmds, dt)
    np.testing.assert_allclose(stepped[:, 0], vx, atol=1e-9)
    np.testing.assert_allclose(stepped[:, 1], vy, atol=1e-9)
    np.testing.assert_allclose(stepped[:, 2], x, atol=1e-8)
    np.testing.assert_allclose(stepped[:, 3], y, atol=1e-8)
    assert np.ptp(x) > 5.0 and np.ptp(y) > 5.0  # the run really moved


def test_irregular_sample_times_take_the_exact_loop(fig6: SimplifiedParams) -> None:
    rng = np.random.default_rng(1)
    steps = rng.uniform(0.03, 0.09, size=299)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    cmds = _cea_like_commands(t.size, seed=4)
    vx, vy, x, y = simulate_open_loop(fig6, t, cmds[:, 0], cmds[:, 1], x0_m=1.0, y0_m=-2.0)
    model = SimplifiedModel(_quiet(fig6), seed=0)
    model.reset(x_m=1.0, y_m=-2.0, z_m=1.0)
    got = [(model.truth().vx_mps, model.truth().vy_mps, model.truth().x_m, model.truth().y_m)]
    for k in range(t.size - 1):
        model.step(float(steps[k]), VehicleInput(roll=float(cmds[k, 1]), pitch=float(cmds[k, 0])))
        got.append((model.truth().vx_mps, model.truth().vy_mps, model.truth().x_m, model.truth().y_m))
    arr = np.array(got)
    np.testing.assert_allclose(arr[:, 0], vx, atol=1e-9)
    np.testing.assert_allclose(arr[:, 1], vy, atol=1e-9)
    np.testing.assert_allclose(arr[:, 2], x, atol=1e-8)
    np.testing.assert_allclose(arr[:, 3], y, atol=1e-8)


def test_open_loop_initial_speed_is_an_equilibrium(fig6: SimplifiedParams) -> None:
    t = np.arange(0.0, 10.0, 0.06)
    u = -0.3
    v_ss = fig6.x.K * fig6.x.static_speed(u)
    vx, _, x, _ = simulate_open_loop(fig6, t, np.full(t.size, u), np.zeros(t.size), vx0_mps=v_ss, x0_m=2.0)
    np.testing.assert_allclose(vx, v_ss, atol=1e-9)
    np.testing.assert_allclose(x, 2.0 + v_ss * t, atol=1e-7)
    # Irregular steps give the same equilibrium.
    t2 = np.concatenate([[0.0], np.cumsum(np.tile([0.05, 0.07], 50))])
    vx2, _, _, _ = simulate_open_loop(fig6, t2, np.full(t2.size, u), np.zeros(t2.size), vx0_mps=v_ss)
    np.testing.assert_allclose(vx2, v_ss, atol=1e-9)


def test_open_loop_rejects_bad_arrays(fig6: SimplifiedParams) -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        simulate_open_loop(fig6, [0.0, 0.0, 0.1], [0.0] * 3, [0.0] * 3)
    with pytest.raises(ValueError, match="one length"):
        simulate_open_loop(fig6, [0.0, 0.1], [0.0] * 3, [0.0] * 2)


def test_discretisation_does_not_depend_on_the_step(fig6: SimplifiedParams) -> None:
    # Ten steps of 6 ms = one step of 60 ms with the input held: the discretisation is exact.
    a, b = discretise_axis(fig6.y, 0.006), discretise_axis(fig6.y, 0.06)
    s = np.zeros(2)
    p = 0.0
    ad, bd = np.array(a.ad), np.array(a.bd)
    for _ in range(10):
        p += float(np.dot(a.pd, s) + a.pb * 1.0)
        s = ad @ s + bd * 1.0
    np.testing.assert_allclose(s, np.array(b.bd), atol=1e-13)
    assert p == pytest.approx(b.pb, abs=1e-13)


def test_reproducible_for_a_seed_and_noisy(fig6: SimplifiedParams) -> None:
    def run(seed: int) -> list[tuple[float, ...]]:
        model = SimplifiedModel(fig6, seed=seed)
        model.reset(z_m=1.0)
        out = []
        for k in range(200):
            model.step(0.005, VehicleInput(pitch=-0.2 if k > 20 else 0.0))
            out.append(dataclasses.astuple(model.sensors()))
        return out

    first, again, other = run(7), run(7), run(8)
    assert first == again
    assert first != other
    model = SimplifiedModel(fig6, seed=7)
    model.reset(z_m=1.0)
    errs = []
    for _ in range(2000):
        model.step(0.005, VehicleInput())
        errs.append(model.sensors().vx_body_mps - model.truth().vx_mps)
    assert float(np.std(errs)) == pytest.approx(fig6.noise.speed_std_mps, rel=0.1)


def test_model_implements_the_protocol(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(fig6, VehicleLimits(), seed=0)
    assert isinstance(model, VehicleModel)
    assert model.on_ground and model.landed


def test_vertical_loop_ground_and_altitude_cap(fig6: SimplifiedParams) -> None:
    lim = VehicleLimits(altitude_max_m=2.0)
    model = SimplifiedModel(_quiet(fig6), lim, seed=0)
    model.reset()
    for _ in range(100):  # on the ground, tilt commands do nothing and gaz <= 0 keeps it down
        model.step(0.01, VehicleInput(pitch=-1.0, roll=1.0, gaz=-0.5))
    s = model.truth()
    assert model.on_ground and (s.x_m, s.y_m, s.z_m, s.vx_mps) == (0.0, 0.0, 0.0, 0.0)
    t90 = None
    for k in range(300):
        model.step(0.005, VehicleInput(gaz=1.0))
        if t90 is None and model.truth().vz_mps >= 0.9 * lim.control_vz_max_mps:
            t90 = (k + 1) * 0.005
    assert not model.on_ground
    assert t90 is not None and 0.40 <= t90 <= 0.50
    for _ in range(2000):
        model.step(0.01, VehicleInput(gaz=1.0))
    assert model.truth().z_m == pytest.approx(2.0, abs=0.01)
    assert model.truth().z_m <= 2.0
    for _ in range(1000):
        model.step(0.01, VehicleInput(gaz=-1.0))
        assert model.truth().z_m >= 0.0
    assert model.on_ground


def test_motors_off_falls_and_stops_on_the_ground(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(_quiet(fig6), seed=0)
    model.reset(z_m=1.25)
    n = 0
    while not model.on_ground:
        model.step(0.005, VehicleInput(motors_on=False))
        n += 1
        assert n < 1000
    assert n * 0.005 == pytest.approx(math.sqrt(2 * 1.25 / 9.81), abs=0.01)


def test_hover_flag_brings_the_speed_to_zero(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(fig6, seed=2)
    model.reset(z_m=1.0)
    for _ in range(1000):
        model.step(0.005, VehicleInput(pitch=-0.3, roll=0.3))
    assert model.truth().vx_mps > 2.0
    for _ in range(3000):
        model.step(0.005, VehicleInput(pitch=-1.0, hover=True))  # values ignored with flag 0
    s = model.truth()
    assert abs(s.vx_mps) < 0.1 and abs(s.vy_mps) < 0.1


def test_wind_drifts_the_level_drone(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(_quiet(fig6), seed=0)
    model.reset(z_m=1.0)
    model.set_wind(0.5, -0.3)
    for _ in range(600):
        model.step(0.05, VehicleInput())
    s = model.truth()
    assert (s.vx_mps, s.vy_mps) == (pytest.approx(0.5, abs=1e-4), pytest.approx(-0.3, abs=1e-4))


def test_yaw_rotates_body_speed_into_the_world(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(_quiet(fig6), seed=0)
    model.reset(z_m=1.0, yaw_rad=math.pi / 2)
    for _ in range(600):
        model.step(0.05, VehicleInput(pitch=-0.2))
    s = model.truth()
    v = fig6.x.K * fig6.x.static_speed(-0.2)
    # Nose along +y: forward flight is +y in the world, and the body-frame estimate is forward.
    assert s.vy_mps == pytest.approx(v, abs=1e-6) and abs(s.vx_mps) < 1e-6
    assert model.sensors().vx_body_mps == pytest.approx(v, abs=1e-6)
    model.step(0.05, VehicleInput(yaw=0.5))
    assert model.truth().r > 0 and model.truth().yaw_rad > math.pi / 2


def test_battery_drains_faster_when_flying(fig6: SimplifiedParams) -> None:
    model = SimplifiedModel(fig6, seed=0)
    for _ in range(100):
        model.step(0.1, VehicleInput(motors_on=False))
    idle = 100.0 - model.battery_percent
    model.reset(z_m=1.0)
    for _ in range(100):
        model.step(0.1, VehicleInput())
    flying = 100.0 - model.battery_percent
    assert idle == pytest.approx(10 * fig6.battery.idle_pct_per_s)
    assert flying == pytest.approx(10 * fig6.battery.flying_pct_per_s)


def test_params_round_trip_through_yaml(fig6: SimplifiedParams, tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(params_to_mapping(fig6)), encoding="utf-8")
    assert load_simplified_params(path) == fig6


@pytest.mark.parametrize(
    ("edit", "key_path"),
    [
        (lambda d: d["x"].update(wn_radps=-1.0), "x.wn_radps"),
        (lambda d: d["y"].update(map_speed_mps=[0.0, 1.0]), "y.map_speed_mps"),
        (lambda d: d["x"].update(map_command=[0.0, -0.5, 1.0], map_speed_mps=[0, 1, 2]), "x.map_command"),
        (lambda d: d["noise"].update(speed_std_mps=-0.1), "noise.speed_std_mps"),
        (lambda d: d["y"].update(gain=1.0), "y.gain"),
        (lambda d: d.pop("x"), "x"),
    ],
)
def test_bad_files_name_the_key_path(tmp_path: Path, edit: object, key_path: str) -> None:
    data = yaml.safe_load(FIG6.read_text(encoding="utf-8"))
    assert callable(edit)
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigFileError) as info:
        load_simplified_params(path)
    assert info.value.key_path == key_path
    assert str(path) in str(info.value)


def test_axis_params_validation() -> None:
    with pytest.raises(ValueError, match="map_command"):
        AxisParams((0.0,), (0.0,), 1.0, 0.7, 1.0)
    with pytest.raises(ValueError, match="within"):
        AxisParams((-2.0, 1.0), (1.0, -1.0), 1.0, 0.7, 1.0)
    with pytest.raises(ValueError, match="wz_radps"):
        AxisParams((-1.0, 1.0), (1.0, -1.0), 1.0, 0.7, 1.0, wz_radps=0.0)


def test_fig6_signs_agree_with_the_cea_data(cea_data: Path, fig6: SimplifiedParams) -> None:
    data = np.loadtxt(cea_data / "exp_ini_fase1_b.txt")
    t, x, vx, y, vy, pitch, roll = data.T
    mvx, mvy, mx, my = simulate_open_loop(fig6, t, pitch, roll, x0_m=x[0], y0_m=y[0])
    # The frame convention (vx ~ -f(pitch), vy ~ +g(roll)) holds on the real flight: the paper's
    # model tracks the logged speeds closely (measured: r = 0.99 in x, 0.89 in y).
    assert np.corrcoef(mvx, vx)[0, 1] > 0.95
    assert np.corrcoef(mvy, vy)[0, 1] > 0.8
    assert float(np.sqrt(np.mean((mvx - vx) ** 2))) < 0.3
    # Open-loop position drift of the uncorrected Fig. 6 model (measured 0.75 m / 1.19 m mean): the
    # identification tool is there to beat this.
    assert float(np.mean(np.abs(mx - x))) < 1.5
    assert float(np.mean(np.abs(my - y))) < 2.0


def test_scalar_and_array_maps_agree(fig6: SimplifiedParams) -> None:
    # The model steps with the scalar map, simulate_open_loop with the array one.
    u = np.linspace(-1.3, 1.3, 521)
    for axis in (fig6.x, fig6.y):
        scalar = np.array([axis.static_speed(float(v)) for v in u])
        np.testing.assert_allclose(scalar, axis.static_speed_array(u), atol=1e-12)
    assert fig6.x.static_speed(-0.35) == pytest.approx((2.47 + 3.01) / 2)
    assert fig6.x.static_speed(-5.0) == 3.05  # clamped beyond the end knots
