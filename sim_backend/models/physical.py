"""The paper's physical vehicle model (seed-paper.md Eq. 1 and section 3.1).

A rigid body (mass and inertia from a mass-distribution estimate, paper Fig. 4) driven by four
propellers with ``T = kT w^2`` and ``M = kM w^2``, first-order motor dynamics and saturation; the
drone's own low-level controllers as PIDs (attitude 150-300 ms, yaw rate and vertical speed
400-500 ms response); quadratic aerodynamic friction ``F = -k |v| v`` per horizontal body axis
(acting on the air-relative speed, so a constant wind is a drag disturbance); the on-board hover
(PCMD flag 0: a velocity hold on the noisy optical-flow estimate); ground contact; battery; sensors.

Numerics: the controllers run once per ``step`` (the firmware's discrete loop, at the caller's dt);
the motor speeds follow their first-order lag exactly (closed form); the 12 rigid-body states are
integrated with one fixed-step RK4 step per ``step``. Internally the attitude is the standard
ZYX Euler triple of the right-handed world frame (x forward, y left, z up); the drone-convention
angles of :mod:`sim_backend.models.common` are ``roll = -phi``, ``pitch = -theta``, ``yaw = psi``.

Propeller layout is the paper's "+" (Fig. 2, Eq. 1): motor 1 at +x, 2 at +y, 3 at -x, 4 at -y,
so the roll torque is ``l (T2 - T4)`` and the pitch torque ``l (T3 - T1)`` about the body axes;
motors 1 and 3 spin one way, 2 and 4 the other (yaw torque ``(kM/kT)(T1 + T3 - T2 - T4)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from sim_backend.configfile import load_config
from sim_backend.models.common import (
    BatteryParams,
    GaussianSource,
    SensorNoise,
    SensorReadings,
    TruthState,
    VehicleInput,
    VehicleLimits,
    VehicleStateMixin,
    check_finite,
    check_non_negative,
    check_positive,
    drain_battery,
    new_truth_state,
    saturate_tilt,
)

__all__ = [
    "AttitudeGains",
    "ControllerParams",
    "DragParams",
    "HoverGains",
    "MassDistribution",
    "PhysicalModel",
    "PhysicalParams",
    "PropulsionParams",
    "RateGains",
    "RigidBody",
    "load_physical_params",
    "rigid_body",
]

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class MassDistribution:
    """The paper's Fig. 4 estimate: point-mass motors, box body and battery, four hull rings."""

    motor_kg: float  # each motor with gear, propeller and mount
    arm_m: float  # centre of the drone to each motor axis
    body_kg: float  # central frame, electronics, foam
    body_size_m: tuple[float, float, float]  # box lx, ly, lz
    battery_kg: float
    battery_size_m: tuple[float, float, float]
    hull_kg: float  # indoor hull, split over four rings centred on the motors
    hull_ring_radius_m: float

    def __post_init__(self) -> None:
        for name in ("motor_kg", "arm_m", "body_kg", "battery_kg", "hull_ring_radius_m"):
            check_positive(name, getattr(self, name))
        check_non_negative("hull_kg", self.hull_kg)
        for name in ("body_size_m", "battery_size_m"):
            for i, v in enumerate(getattr(self, name)):
                check_positive(f"{name}[{i}]", v)


@dataclass(frozen=True)
class PropulsionParams:
    thrust_coeff_n_per_radps2: float  # kT
    torque_coeff_nm_per_radps2: float  # kM
    motor_time_constant_s: float
    motor_speed_max_radps: float
    motor_speed_idle_radps: float  # motors on, resting on the ground

    def __post_init__(self) -> None:
        for name in (
            "thrust_coeff_n_per_radps2",
            "torque_coeff_nm_per_radps2",
            "motor_time_constant_s",
            "motor_speed_max_radps",
        ):
            check_positive(name, getattr(self, name))
        check_non_negative("motor_speed_idle_radps", self.motor_speed_idle_radps)
        if self.motor_speed_idle_radps >= self.motor_speed_max_radps:
            raise ValueError(
                f"motor_speed_idle_radps: got {self.motor_speed_idle_radps}, expected below "
                f"motor_speed_max_radps ({self.motor_speed_max_radps})"
            )


@dataclass(frozen=True)
class DragParams:
    """Friction ``F = -k |v| v`` (paper 3.1) per body axis, on the air-relative velocity."""

    kx_n_s2_per_m2: float
    ky_n_s2_per_m2: float
    kz_n_s2_per_m2: float

    def __post_init__(self) -> None:
        for name in ("kx_n_s2_per_m2", "ky_n_s2_per_m2", "kz_n_s2_per_m2"):
            check_non_negative(name, getattr(self, name))


@dataclass(frozen=True)
class AttitudeGains:
    """Angle PID giving an angular-acceleration command (1/s^2, 1/s^3, 1/s)."""

    kp: float
    ki: float
    kd: float
    integral_limit_rad_s: float

    def __post_init__(self) -> None:
        check_positive("kp", self.kp)
        check_non_negative("ki", self.ki)
        check_non_negative("kd", self.kd)
        check_non_negative("integral_limit_rad_s", self.integral_limit_rad_s)


@dataclass(frozen=True)
class RateGains:
    """PI on a rate (yaw rate or vertical speed): acceleration command per unit of error."""

    kp: float
    ki: float
    integral_limit: float

    def __post_init__(self) -> None:
        check_positive("kp", self.kp)
        check_non_negative("ki", self.ki)
        check_non_negative("integral_limit", self.integral_limit)


@dataclass(frozen=True)
class HoverGains:
    """Flag-0 velocity hold on the optical-flow estimate: tilt per m/s and per m of drift."""

    kp_rad_per_mps: float
    ki_rad_per_m: float

    def __post_init__(self) -> None:
        check_non_negative("kp_rad_per_mps", self.kp_rad_per_mps)
        check_non_negative("ki_rad_per_m", self.ki_rad_per_m)


@dataclass(frozen=True)
class ControllerParams:
    attitude: AttitudeGains
    yaw_rate: RateGains
    vertical_speed: RateGains
    hover: HoverGains
    altitude_cap_gain_per_s: float  # vz limited to this gain * (altitude_max - z)

    def __post_init__(self) -> None:
        check_positive("altitude_cap_gain_per_s", self.altitude_cap_gain_per_s)


@dataclass(frozen=True)
class PhysicalParams:
    """``configs/drones/*.yaml``: the physical model's parameters (each commented in the file)."""

    source: str
    mass: MassDistribution
    propulsion: PropulsionParams
    drag: DragParams
    controller: ControllerParams
    gravity_mps2: float = 9.81
    noise: SensorNoise = field(default_factory=SensorNoise)
    battery: BatteryParams = field(default_factory=BatteryParams)
    version: int = 1  # the file's top-level version, checked by the loader

    def __post_init__(self) -> None:
        check_positive("gravity_mps2", self.gravity_mps2)
        body = rigid_body(self.mass)
        max_thrust = (
            4.0 * self.propulsion.thrust_coeff_n_per_radps2 * self.propulsion.motor_speed_max_radps**2
        )
        if max_thrust <= 1.2 * body.mass_kg * self.gravity_mps2:
            raise ValueError(
                f"propulsion: maximum thrust {max_thrust:.2f} N cannot lift {body.mass_kg:.3f} kg with margin"
            )


@dataclass(frozen=True)
class RigidBody:
    mass_kg: float
    ixx_kgm2: float
    iyy_kgm2: float
    izz_kgm2: float


def rigid_body(m: MassDistribution) -> RigidBody:
    """Mass and principal inertia from the mass distribution (paper 3.1 step 1, Fig. 4)."""
    arm2 = m.arm_m * m.arm_m
    # Motors: point masses, two on each horizontal axis.
    ixx = iyy = 2.0 * m.motor_kg * arm2
    izz = 4.0 * m.motor_kg * arm2
    # Body and battery: solid boxes at the centre.
    for mass, (lx, ly, lz) in ((m.body_kg, m.body_size_m), (m.battery_kg, m.battery_size_m)):
        ixx += mass * (ly * ly + lz * lz) / 12.0
        iyy += mass * (lx * lx + lz * lz) / 12.0
        izz += mass * (lx * lx + ly * ly) / 12.0
    # Hull: four thin horizontal rings around the motors (own inertia + parallel axes).
    ring = m.hull_kg / 4.0
    r2 = m.hull_ring_radius_m**2
    ixx += 4.0 * ring * r2 / 2.0 + 2.0 * ring * arm2
    iyy += 4.0 * ring * r2 / 2.0 + 2.0 * ring * arm2
    izz += 4.0 * ring * r2 + 4.0 * ring * arm2
    mass_kg = 4.0 * m.motor_kg + m.body_kg + m.battery_kg + m.hull_kg
    return RigidBody(mass_kg, ixx, iyy, izz)


def load_physical_params(path: str | Path) -> PhysicalParams:
    """Load a ``configs/drones/*.yaml`` file; errors are ``ConfigFileError`` naming the key path."""
    return load_config(path, PhysicalParams, versions=(1,))


# The 12 integrated states, in order.
_X, _Y, _Z, _VX, _VY, _VZ, _PHI, _THETA, _PSI, _P, _Q, _R = range(12)


class PhysicalModel(VehicleStateMixin):
    """Eq. 1 with the low-level controllers, as a :class:`~sim_backend.models.common.VehicleModel`."""

    _sensors: SensorReadings | None
    _raw: tuple[float, float, float, float, float, float, float, float]  # SensorReadings fields

    def __init__(self, params: PhysicalParams, limits: VehicleLimits | None = None, seed: int = 0) -> None:
        self.params = params
        self.limits = limits if limits is not None else VehicleLimits()
        self._seed = seed
        self.body = rigid_body(params.mass)
        prop = params.propulsion
        self._kt = prop.thrust_coeff_n_per_radps2
        self._km_over_kt = prop.torque_coeff_nm_per_radps2 / prop.thrust_coeff_n_per_radps2
        self._t_max = self._kt * prop.motor_speed_max_radps**2
        self._w_idle = prop.motor_speed_idle_radps
        # Flat copies of the constants used in the derivative (attribute chains cost time per stage).
        b = self.body
        self._consts = (
            b.mass_kg,
            b.ixx_kgm2,
            b.iyy_kgm2,
            b.izz_kgm2,
            params.mass.arm_m,
            self._km_over_kt,
            params.drag.kx_n_s2_per_m2,
            params.drag.ky_n_s2_per_m2,
            params.drag.kz_n_s2_per_m2,
            params.gravity_mps2,
        )
        self._wind = (0.0, 0.0)
        self._lag_dt = math.nan  # the step length of the cached motor-lag factor
        self._lag_half = 0.0
        self.reset()

    # --- VehicleModel -------------------------------------------------------------------------
    def reset(self, x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        for name, value in (("x_m", x_m), ("y_m", y_m), ("z_m", z_m), ("yaw_rad", yaw_rad)):
            check_finite(name, value)
        if z_m < 0.0:
            raise ValueError(f"z_m: got {z_m}, expected >= 0")
        self._noise_src = GaussianSource(self._seed, 7)
        self._t = 0.0
        self._s: list[float] = [x_m, y_m, z_m, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0]
        self._on_ground = z_m <= 0.0
        # Airborne start: motors already at hover speed, so the vehicle does not drop at t = 0.
        w0 = 0.0 if self._on_ground else self.hover_motor_speed_radps()
        self._w = [w0, w0, w0, w0]
        self._i_att = [0.0, 0.0]
        self._i_yaw = 0.0
        self._i_vz = 0.0
        self._i_hover = [0.0, 0.0]
        self._battery = self.params.battery.initial_percent
        self._draw_sensors()

    @property
    def motor_speeds_radps(self) -> tuple[float, float, float, float]:
        w = self._w
        return (w[0], w[1], w[2], w[3])

    def hover_motor_speed_radps(self) -> float:
        """The motor speed at which the four thrusts carry the weight."""
        return math.sqrt(self.body.mass_kg * self.params.gravity_mps2 / (4.0 * self._kt))

    def truth(self) -> TruthState:
        s = self._s
        return new_truth_state(
            self._t, s[_X], s[_Y], s[_Z], s[_VX], s[_VY], s[_VZ], -s[_PHI], -s[_THETA],
            math.remainder(s[_PSI], math.tau), -s[_P], -s[_Q], s[_R],
        )  # fmt: skip

    def attitude(self) -> tuple[float, float]:
        """``(truth().roll_rad, truth().pitch_rad)`` without building the whole state (per tick)."""
        s = self._s
        return -s[_PHI], -s[_THETA]

    def sensed_altitude_m(self) -> float:
        """``sensors().altitude_m`` without building the readings (per tick)."""
        return self._raw[3]

    def sensors(self) -> SensorReadings:
        # Built on demand: the emulator reads navdata less often than it steps.
        if self._sensors is None:
            self._sensors = SensorReadings(*self._raw)
        return self._sensors

    def step(self, dt: float, vinput: VehicleInput) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt: got {dt!r}, expected a positive number")
        self._battery = drain_battery(self._battery, dt, vinput.motors_on, self.params.battery)
        w_cmd, lifting = self._control(dt, vinput)
        # Motor lag in closed form: w(t) = wc + (w0 - wc) exp(-t/tau), sampled at the RK4 nodes.
        if dt != self._lag_dt:
            self._lag_half = math.exp(-0.5 * dt / self.params.propulsion.motor_time_constant_s)
            self._lag_dt = dt
        a_half = self._lag_half
        a_full = a_half * a_half
        w1, w2, w3, w4 = self._w
        c1, c2, c3, c4 = w_cmd
        kt = self._kt
        # Unrolled over the four motors (same operations, in the same order, as element-wise lists).
        m1 = c1 + (w1 - c1) * a_half
        m2 = c2 + (w2 - c2) * a_half
        m3 = c3 + (w3 - c3) * a_half
        m4 = c4 + (w4 - c4) * a_half
        e1 = c1 + (w1 - c1) * a_full
        e2 = c2 + (w2 - c2) * a_full
        e3 = c3 + (w3 - c3) * a_full
        e4 = c4 + (w4 - c4) * a_full
        self._w = [e1, e2, e3, e4]

        if self._on_ground and not lifting:
            self._pin_to_ground()
        else:
            x, y, z, vx, vy, vz, phi, th, psi, p, q, r = self._s
            f = self._accel
            # RK4 over the 12 states; positions have the velocities as derivatives, which the
            # stages carry anyway, so only the 9 others go through the derivative function.
            tm1, tm2, tm3, tm4 = kt * m1 * m1, kt * m2 * m2, kt * m3 * m3, kt * m4 * m4
            a1 = f(vx, vy, vz, phi, th, psi, p, q, r, kt * w1 * w1, kt * w2 * w2, kt * w3 * w3, kt * w4 * w4)
            h = 0.5 * dt
            vx2, vy2, vz2 = vx + h * a1[0], vy + h * a1[1], vz + h * a1[2]
            a2 = f(
                vx2, vy2, vz2,
                phi + h * a1[3], th + h * a1[4], psi + h * a1[5],
                p + h * a1[6], q + h * a1[7], r + h * a1[8],
                tm1, tm2, tm3, tm4,
            )  # fmt: skip
            vx3, vy3, vz3 = vx + h * a2[0], vy + h * a2[1], vz + h * a2[2]
            a3 = f(
                vx3, vy3, vz3,
                phi + h * a2[3], th + h * a2[4], psi + h * a2[5],
                p + h * a2[6], q + h * a2[7], r + h * a2[8],
                tm1, tm2, tm3, tm4,
            )  # fmt: skip
            vx4, vy4, vz4 = vx + dt * a3[0], vy + dt * a3[1], vz + dt * a3[2]
            a4 = f(
                vx4, vy4, vz4,
                phi + dt * a3[3], th + dt * a3[4], psi + dt * a3[5],
                p + dt * a3[6], q + dt * a3[7], r + dt * a3[8],
                kt * e1 * e1, kt * e2 * e2, kt * e3 * e3, kt * e4 * e4,
            )  # fmt: skip
            d6 = dt / 6.0
            z_new = z + d6 * (vz + 2.0 * (vz2 + vz3) + vz4)
            self._s = [
                x + d6 * (vx + 2.0 * (vx2 + vx3) + vx4),
                y + d6 * (vy + 2.0 * (vy2 + vy3) + vy4),
                z_new,
                vx + d6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
                vy + d6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
                vz + d6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]),
                phi + d6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3]),
                th + d6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4]),
                psi + d6 * (a1[5] + 2.0 * (a2[5] + a3[5]) + a4[5]),
                p + d6 * (a1[6] + 2.0 * (a2[6] + a3[6]) + a4[6]),
                q + d6 * (a1[7] + 2.0 * (a2[7] + a3[7]) + a4[7]),
                r + d6 * (a1[8] + 2.0 * (a2[8] + a3[8]) + a4[8]),
            ]
            if z_new <= 0.0:
                # Ground: no sinking; a touchdown stops the vehicle level (no bounce, no tipping).
                self._pin_to_ground()
            else:
                self._on_ground = False
        self._t += dt
        self._draw_sensors()

    # --- internals ----------------------------------------------------------------------------
    def _pin_to_ground(self) -> None:
        s = self._s
        psi = s[_PSI]
        s[_Z] = 0.0
        for i in (_VX, _VY, _VZ, _PHI, _THETA, _P, _Q, _R):
            s[i] = 0.0
        s[_PSI] = psi
        self._on_ground = True

    def _control(self, dt: float, vi: VehicleInput) -> tuple[list[float], bool]:
        """The firmware's low-level loops: motor speed commands and whether it is taking off."""
        lim = self.limits
        ctl = self.params.controller
        s = self._s
        if not vi.motors_on:
            self._reset_integrators()
            return [0.0, 0.0, 0.0, 0.0], False
        emax = lim.euler_angle_max_rad
        if vi.hover:
            # On-board velocity hold on the optical-flow estimate (drone signs: pitch > 0 brakes +x).
            hv = ctl.hover
            est_vx, est_vy = self._raw[0], self._raw[1]
            ih = self._i_hover
            pitch_f = (hv.kp_rad_per_mps * est_vx + hv.ki_rad_per_m * ih[0]) / emax
            roll_f = -(hv.kp_rad_per_mps * est_vy + hv.ki_rad_per_m * ih[1]) / emax
            # Conditional integration: no wind-up while braking at full tilt.
            if abs(pitch_f) < 1.0:
                ih[0] += est_vx * dt
            if abs(roll_f) < 1.0:
                ih[1] += est_vy * dt
            pitch_f = min(1.0, max(-1.0, pitch_f))
            roll_f = min(1.0, max(-1.0, roll_f))
            gaz, yaw = 0.0, 0.0
        else:
            self._i_hover = [0.0, 0.0]
            pitch_f, roll_f, gaz, yaw = vi.pitch, vi.roll, vi.gaz, vi.yaw
        roll_f, pitch_f = saturate_tilt(roll_f, pitch_f)
        vz_ref = gaz * lim.control_vz_max_mps
        vz_ref = min(vz_ref, ctl.altitude_cap_gain_per_s * (lim.altitude_max_m - s[_Z]))
        if self._on_ground and vz_ref <= 0.0:
            # Resting on the ground: motors idle, loops held in reset.
            self._reset_integrators()
            w = self._w_idle
            return [w, w, w, w], False

        # Attitude: PID on the standard Euler angles (refs: drone roll/pitch negated), rates as D.
        att = ctl.attitude
        phi_ref = -roll_f * emax
        theta_ref = -pitch_f * emax
        e_phi = phi_ref - s[_PHI]
        e_theta = theta_ref - s[_THETA]
        ia = self._i_att
        lim_i = att.integral_limit_rad_s
        ia[0] = min(lim_i, max(-lim_i, ia[0] + e_phi * dt))
        ia[1] = min(lim_i, max(-lim_i, ia[1] + e_theta * dt))
        alpha_x = att.kp * e_phi + att.ki * ia[0] - att.kd * s[_P]
        alpha_y = att.kp * e_theta + att.ki * ia[1] - att.kd * s[_Q]
        # Yaw rate: PI towards yaw * control_yaw (yaw > 0 turns towards +y = +psi).
        yr = ctl.yaw_rate
        e_r = yaw * lim.control_yaw_radps - s[_R]
        self._i_yaw = min(yr.integral_limit, max(-yr.integral_limit, self._i_yaw + e_r * dt))
        alpha_z = yr.kp * e_r + yr.ki * self._i_yaw
        # Vertical speed: PI giving a vertical acceleration, then thrust with tilt compensation.
        vz = ctl.vertical_speed
        e_vz = vz_ref - s[_VZ]
        self._i_vz = min(vz.integral_limit, max(-vz.integral_limit, self._i_vz + e_vz * dt))
        az = vz.kp * e_vz + vz.ki * self._i_vz
        m = self.body.mass_kg
        g = self.params.gravity_mps2
        tilt = max(0.5, math.cos(s[_PHI]) * math.cos(s[_THETA]))
        thrust = m * (g + az) / tilt
        b = self.body
        l2 = 2.0 * self.params.mass.arm_m
        tau_x = b.ixx_kgm2 * alpha_x
        tau_y = b.iyy_kgm2 * alpha_y
        tau_z = b.izz_kgm2 * alpha_z
        f4 = 0.25 * thrust
        yz = tau_z / (4.0 * self._km_over_kt)
        t_max, kt, sqrt = self._t_max, self._kt, math.sqrt
        w_cmd = []
        for t in (
            f4 - tau_y / l2 + yz,  # motor 1, +x
            f4 + tau_x / l2 - yz,  # motor 2, +y
            f4 + tau_y / l2 + yz,  # motor 3, -x
            f4 - tau_x / l2 - yz,  # motor 4, -y
        ):
            # min(t_max, max(0.0, t)) spelled out (the same value, NaN and signed zeros included).
            t = t if t > 0.0 else 0.0
            w_cmd.append(sqrt((t if t < t_max else t_max) / kt))
        return w_cmd, vz_ref > 0.0 or not self._on_ground

    def _reset_integrators(self) -> None:
        self._i_att = [0.0, 0.0]
        self._i_yaw = 0.0
        self._i_vz = 0.0
        self._i_hover = [0.0, 0.0]

    def _accel(
        self,
        vx: float,
        vy: float,
        vz: float,
        phi: float,
        theta: float,
        psi: float,
        p: float,
        q: float,
        r: float,
        t1: float,
        t2: float,
        t3: float,
        t4: float,
    ) -> tuple[float, float, float, float, float, float, float, float, float]:
        """Eq. 1 (full Euler kinematics and Euler's equations) plus drag: the derivatives of the
        velocities, angles and rates for one RK4 stage (those of the positions are the velocities).
        """
        m, ixx, iyy, izz, arm, km_over_kt, kx, ky, kz, g = self._consts
        cos, sin = math.cos, math.sin
        cphi, sphi = cos(phi), sin(phi)
        cth, sth = cos(theta), sin(theta)
        cpsi, spsi = cos(psi), sin(psi)
        total = t1 + t2 + t3 + t4
        # Body z axis in the world (ZYX rotation), times thrust.
        fx = (cpsi * sth * cphi + spsi * sphi) * total
        fy = (spsi * sth * cphi - cpsi * sphi) * total
        fz = cth * cphi * total
        # Drag F = -k|v|v per heading axis, on the air-relative velocity.
        wx, wy = self._wind
        ux, uy = vx - wx, vy - wy
        hx = cpsi * ux + spsi * uy
        hy = cpsi * uy - spsi * ux
        speed = math.sqrt(hx * hx + hy * hy + vz * vz)
        dhx = -kx * speed * hx
        dhy = -ky * speed * hy
        fx += cpsi * dhx - spsi * dhy
        fy += spsi * dhx + cpsi * dhy
        fz -= kz * speed * vz
        qs_rc = q * sphi + r * cphi
        return (
            fx / m,
            fy / m,
            fz / m - g,
            p + qs_rc * sth / cth,
            q * cphi - r * sphi,
            qs_rc / cth,
            ((iyy - izz) * q * r + arm * (t2 - t4)) / ixx,
            ((izz - ixx) * p * r + arm * (t3 - t1)) / iyy,
            ((ixx - iyy) * p * q + km_over_kt * (t1 + t3 - t2 - t4)) / izz,
        )

    def _draw_sensors(self) -> None:
        noise = self.params.noise
        s = self._s
        e = self._noise_src.draw()
        psi = s[_PSI]
        c, sn = math.cos(psi), math.sin(psi)
        vbx = c * s[_VX] + sn * s[_VY]
        vby = -sn * s[_VX] + c * s[_VY]
        self._sensors = None
        self._raw = (
            vbx + noise.speed_std_mps * e[0],
            vby + noise.speed_std_mps * e[1],
            s[_VZ] + noise.speed_std_mps * e[2],
            max(0.0, s[_Z] + noise.altitude_std_m * e[3]),
            -s[_THETA] + noise.attitude_std_rad * e[4],
            -s[_PHI] + noise.attitude_std_rad * e[5],
            math.remainder(psi + noise.yaw_std_rad * e[6], math.tau),
            self._battery,
        )
