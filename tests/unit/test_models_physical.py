"""The physical model (paper Eq. 1 + section 3.1): equilibrium, loop response times, friction, ground."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from sim_backend.configfile import ConfigFileError
from sim_backend.models import (
    PhysicalModel,
    PhysicalParams,
    SensorNoise,
    TruthState,
    VehicleInput,
    VehicleLimits,
    VehicleModel,
    load_physical_params,
)
from sim_backend.models.physical import rigid_body
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
INDOOR = shipped_file("drones", "ardrone2_indoor")
DT = 0.005  # the emulator's 200 Hz step
LIM = VehicleLimits()


@pytest.fixture(scope="module")
def params() -> PhysicalParams:
    return load_physical_params(INDOOR)


@pytest.fixture()
def quiet(params: PhysicalParams) -> PhysicalModel:
    model = PhysicalModel(dataclasses.replace(params, noise=SensorNoise(0.0, 0.0, 0.0, 0.0)), LIM, seed=0)
    model.reset(z_m=1.0)
    return model


def _fly(model: PhysicalModel, vinput: VehicleInput, seconds: float) -> list[TruthState]:
    out = []
    for _ in range(round(seconds / DT)):
        model.step(DT, vinput)
        out.append(model.truth())
    return out


def _t90(states: list[TruthState], value: Callable[[TruthState], float], target: float) -> float:
    for s in states:
        if value(s) / target >= 0.9:
            return s.t
    raise AssertionError(f"never reached 90 % of {target}")


def test_mass_and_inertia_from_the_distribution(params: PhysicalParams) -> None:
    body = rigid_body(params.mass)
    assert body.mass_kg == pytest.approx(0.42, abs=0.005)  # Parrot: ~420 g with the indoor hull
    assert body.ixx_kgm2 == pytest.approx(body.iyy_kgm2, rel=0.05)
    assert body.izz_kgm2 > body.ixx_kgm2  # flat vehicle
    assert 1e-3 < body.ixx_kgm2 < 1e-2


def test_hover_equilibrium_thrust_equals_weight(quiet: PhysicalModel, params: PhysicalParams) -> None:
    states = _fly(quiet, VehicleInput(), 3.0)
    assert max(abs(s.z_m - 1.0) for s in states) < 1e-3
    assert max(abs(s.vx_mps) + abs(s.vy_mps) for s in states) < 1e-9
    thrust = sum(params.propulsion.thrust_coeff_n_per_radps2 * w * w for w in quiet.motor_speeds_radps)
    assert thrust == pytest.approx(quiet.body.mass_kg * params.gravity_mps2, rel=1e-4)


@pytest.mark.parametrize(
    ("axis", "command"), [("pitch", -0.5), ("pitch", 0.5), ("roll", 0.5), ("roll", -0.5)]
)
def test_attitude_loop_response_time(quiet: PhysicalModel, axis: str, command: float) -> None:
    vinput = VehicleInput(**{axis: command})
    states = _fly(quiet, vinput, 1.0)
    target = command * LIM.euler_angle_max_rad

    def angle(s: TruthState) -> float:
        return s.pitch_rad if axis == "pitch" else s.roll_rad

    assert 0.15 <= _t90(states, angle, target) <= 0.30  # paper 3.1: 150-300 ms
    assert max(angle(s) / target for s in states) < 1.10  # well damped
    assert angle(states[-1]) == pytest.approx(target, rel=0.02)


def test_vertical_speed_loop_response_time(quiet: PhysicalModel) -> None:
    states = _fly(quiet, VehicleInput(gaz=0.5), 1.5)
    target = 0.5 * LIM.control_vz_max_mps
    assert 0.40 <= _t90(states, lambda s: s.vz_mps, target) <= 0.50  # paper 3.1: 400-500 ms
    assert states[-1].vz_mps == pytest.approx(target, rel=0.03)


def test_yaw_rate_loop_response_time(quiet: PhysicalModel) -> None:
    states = _fly(quiet, VehicleInput(yaw=0.5), 1.5)
    target = 0.5 * LIM.control_yaw_radps
    assert 0.40 <= _t90(states, lambda s: s.r, target) <= 0.50
    assert states[-1].r == pytest.approx(target, rel=0.03)
    assert states[-1].yaw_rad > 0.5  # yaw > 0 turns the nose towards +y (counter-clockwise)


def test_steady_speeds_at_full_command(quiet: PhysicalModel) -> None:
    s = _fly(quiet, VehicleInput(pitch=-1.0), 12.0)[-1]
    assert 3.0 <= s.vx_mps <= 3.35  # CEA data saturate at 3.0-3.35 m/s (cea-benchmark.md 1.5)
    assert abs(s.vy_mps) < 0.01 and abs(s.z_m - 1.0) < 0.01
    quiet.reset(z_m=1.0)
    s = _fly(quiet, VehicleInput(roll=1.0), 12.0)[-1]
    assert 1.95 <= s.vy_mps <= 2.25  # CEA data saturate at 2.0-2.15 m/s
    quiet.reset(z_m=1.0)
    s = _fly(quiet, VehicleInput(pitch=1.0), 12.0)[-1]
    assert -3.35 <= s.vx_mps <= -3.0


def test_quadratic_friction_under_predicts_the_data_at_mid_command(quiet: PhysicalModel) -> None:
    # The paper's own finding: a pure k|v|v law cannot reproduce the data's saturation at |u| >= 0.4
    # (measured 3.01 m/s at u = -0.4); it gives v ~ sqrt(tan(tilt)).
    v04 = _fly(quiet, VehicleInput(pitch=-0.4), 12.0)[-1].vx_mps
    quiet.reset(z_m=1.0)
    v10 = _fly(quiet, VehicleInput(pitch=-1.0), 12.0)[-1].vx_mps
    expected = v10 * math.sqrt(math.tan(0.4 * LIM.euler_angle_max_rad) / math.tan(LIM.euler_angle_max_rad))
    assert v04 == pytest.approx(expected, rel=0.01)
    assert v04 < 3.01 - 0.5


def test_friction_opposes_the_motion(quiet: PhysicalModel) -> None:
    _fly(quiet, VehicleInput(pitch=-1.0, roll=0.0), 5.0)
    speeds = [s.vx_mps for s in _fly(quiet, VehicleInput(), 6.0)]
    # Level again: only drag acts horizontally, so the speed decays monotonically and stays positive.
    assert speeds[0] > 2.5
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(speeds[40:]))  # after levelling (0.2 s)
    assert 0.0 < speeds[-1] < 0.6 * speeds[0]


def test_wind_pushes_the_level_drone_downwind(quiet: PhysicalModel) -> None:
    quiet.set_wind(-1.0, 0.5)
    s = _fly(quiet, VehicleInput(), 10.0)[-1]
    assert -1.0 < s.vx_mps < -0.3 and 0.1 < s.vy_mps < 0.5
    # In flag-0 hover the drone fights the drift with its own velocity estimate.
    s = _fly(quiet, VehicleInput(hover=True), 15.0)[-1]
    assert abs(s.vx_mps) < 0.05 and abs(s.vy_mps) < 0.05
    assert s.pitch_rad < 0.0  # nose down (towards +x) into the wind that blows towards -x


def test_hover_flag_brakes_to_a_stop(params: PhysicalParams) -> None:
    model = PhysicalModel(params, LIM, seed=4)  # with the optical-flow noise the hover acts on
    model.reset(z_m=1.0)
    _fly(model, VehicleInput(pitch=-0.6, roll=0.5), 4.0)
    assert model.truth().vx_mps > 2.0
    s = _fly(model, VehicleInput(pitch=-1.0, gaz=1.0, hover=True), 8.0)[-1]  # values ignored
    assert abs(s.vx_mps) < 0.1 and abs(s.vy_mps) < 0.1
    assert abs(s.z_m - 1.0) < 0.05


def test_ground_contact_takeoff_and_landing(params: PhysicalParams) -> None:
    model = PhysicalModel(params, VehicleLimits(altitude_max_m=2.0), seed=1)
    model.reset(x_m=1.0, y_m=2.0)
    states = _fly(model, VehicleInput(pitch=-1.0, roll=1.0, yaw=1.0, gaz=-0.5), 1.0)
    assert model.on_ground and model.landed
    assert all((s.x_m, s.y_m, s.z_m, s.roll_rad, s.pitch_rad) == (1.0, 2.0, 0.0, 0.0, 0.0) for s in states)
    idle = params.propulsion.motor_speed_idle_radps
    assert model.motor_speeds_radps == pytest.approx((idle,) * 4, rel=1e-3)
    states = _fly(model, VehicleInput(gaz=1.0), 6.0)
    assert not model.on_ground
    assert min(s.z_m for s in states) >= 0.0
    assert states[-1].z_m == pytest.approx(2.0, abs=0.02)  # altitude_max caps the climb
    assert max(s.z_m for s in states) < 2.03
    states = _fly(model, VehicleInput(gaz=-1.0), 5.0)
    assert model.on_ground and min(s.z_m for s in states) == 0.0


def test_motors_off_in_flight_falls_to_the_ground(quiet: PhysicalModel) -> None:
    states = _fly(quiet, VehicleInput(motors_on=False), 1.0)
    assert quiet.on_ground
    assert min(s.z_m for s in states) == 0.0
    fall = next(s.t for s in states if s.z_m == 0.0)
    assert 0.45 <= fall <= 0.55  # sqrt(2 h / g) = 0.45 s plus the spin-down of the motors
    assert quiet.motor_speeds_radps[0] < 1.0


def test_reproducible_for_a_seed(params: PhysicalParams) -> None:
    def run(seed: int) -> list[tuple[float, ...]]:
        model = PhysicalModel(params, LIM, seed=seed)
        model.reset(z_m=1.0)
        out = []
        for k in range(300):
            model.step(DT, VehicleInput(pitch=-0.3, hover=k > 150))
            out.append(dataclasses.astuple(model.sensors()) + dataclasses.astuple(model.truth()))
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_sensors_are_body_frame_and_drone_signs(quiet: PhysicalModel) -> None:
    quiet.reset(z_m=1.0, yaw_rad=math.pi / 2)
    _fly(quiet, VehicleInput(pitch=-0.3), 6.0)
    s, n = quiet.truth(), quiet.sensors()
    assert s.vy_mps > 1.0 and abs(s.vx_mps) < 0.05  # nose along +y
    assert n.vx_body_mps == pytest.approx(s.vy_mps, abs=1e-6)
    assert n.theta_rad == pytest.approx(-0.3 * LIM.euler_angle_max_rad, rel=0.01)
    assert n.psi_rad == pytest.approx(math.pi / 2, abs=0.01)
    assert n.altitude_m == pytest.approx(1.0, abs=0.02)


def test_battery_drains_faster_when_flying(params: PhysicalParams) -> None:
    model = PhysicalModel(params, LIM, seed=0)
    _fly(model, VehicleInput(motors_on=False), 10.0)
    idle = 100.0 - model.battery_percent
    model.reset(z_m=1.0)
    _fly(model, VehicleInput(), 10.0)
    flying = 100.0 - model.battery_percent
    assert idle == pytest.approx(10.0 * params.battery.idle_pct_per_s, rel=1e-6)
    assert flying == pytest.approx(10.0 * params.battery.flying_pct_per_s, rel=1e-6)
    assert flying > 10 * idle


def test_model_implements_the_protocol(params: PhysicalParams) -> None:
    assert isinstance(PhysicalModel(params), VehicleModel)


def test_smaller_steps_agree(params: PhysicalParams) -> None:
    # RK4 at a divisor of 5 ms converges to the same trajectory.
    quiet = dataclasses.replace(params, noise=SensorNoise(0.0, 0.0, 0.0, 0.0))
    a, b = PhysicalModel(quiet, LIM), PhysicalModel(quiet, LIM)
    a.reset(z_m=1.0)
    b.reset(z_m=1.0)
    cmd = VehicleInput(pitch=-0.5, roll=0.3, gaz=0.2, yaw=0.2)
    for _ in range(400):
        a.step(DT, cmd)
        b.step(DT / 2, cmd)
        b.step(DT / 2, cmd)
    sa, sb = a.truth(), b.truth()
    assert sa.t == pytest.approx(sb.t)
    assert sa.x_m == pytest.approx(sb.x_m, abs=0.02)
    assert sa.y_m == pytest.approx(sb.y_m, abs=0.02)
    assert sa.vx_mps == pytest.approx(sb.vx_mps, abs=0.02)


@pytest.mark.parametrize(
    ("edit", "key_path"),
    [
        (lambda d: d["propulsion"].update(motor_time_constant_s=-0.04), "propulsion.motor_time_constant_s"),
        (lambda d: d["mass"].update(foo=1.0), "mass.foo"),
        (lambda d: d["controller"]["attitude"].update(kp="fast"), "controller.attitude.kp"),
        (lambda d: d["mass"].update(body_size_m=[0.1, 0.1]), "mass.body_size_m"),
        (lambda d: d["drag"].pop("ky_n_s2_per_m2"), "drag.ky_n_s2_per_m2"),
        (lambda d: d["propulsion"].update(motor_speed_max_radps=150.0), "propulsion"),
    ],
)
def test_bad_parameter_file_names_the_key_path(
    tmp_path: Path, edit: Callable[[dict[str, object]], object], key_path: str
) -> None:
    data = yaml.safe_load(INDOOR.read_text(encoding="utf-8"))
    edit(data)
    path = tmp_path / "drone.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigFileError) as info:
        load_physical_params(path)
    assert info.value.key_path == key_path
    assert str(path) in str(info.value)
