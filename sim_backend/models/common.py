"""Values and the interface shared by the vehicle models (physical and simplified).

Frames and signs, said once and kept everywhere in :mod:`sim_backend.models`:

* **World frame**: right-handed, x forward (the drone's nose at yaw 0), y left, z up; metres.
  This is the motion-capture frame after conversion to z up.
* **Body frame**: x forward, y left, z up, rotated from the world by the yaw angle.
* **Command signs are those of the CEA 2013 flight data** (``vx ≈ -f(RefPitch)``,
  ``vy ≈ +g(RefRoll)``), because the models are identified from and scored against it:

  - ``pitch < 0`` (nose down) accelerates towards **+x**;
  - ``roll > 0`` accelerates towards **+y**;
  - ``yaw > 0`` turns the nose from +x towards **+y** (counter-clockwise seen from above);
  - ``gaz > 0`` climbs (+z).

  The attitude angles (``roll_rad``, ``pitch_rad``, ``yaw_rad`` of :class:`TruthState`, ``phi_rad``,
  ``theta_rad``, ``psi_rad`` of :class:`SensorReadings`) carry the same signs as the commands, so in
  steady flight ``theta_rad ≈ pitch * euler_angle_max_rad``. The SDK documents the lateral sense the
  other way round (roll > 0 = tilt right); the data set's y axis points where positive roll goes,
  and these models follow the data. A backend talking to a real drone in a y-left mocap frame
  must negate roll and yaw (and navdata ``vy``, ``phi``, ``psi``) at that boundary.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "BatteryParams",
    "GaussianSource",
    "SensorNoise",
    "SensorReadings",
    "TruthState",
    "VehicleInput",
    "VehicleLimits",
    "VehicleModel",
    "VehicleStateMixin",
    "check_finite",
    "check_non_negative",
    "check_positive",
    "drain_battery",
    "saturate_tilt",
]


def check_finite(name: str, value: float) -> None:
    """``__post_init__`` validation in the ``"field: message"`` form the config loader reports."""
    if not math.isfinite(value):
        raise ValueError(f"{name}: got {value!r}, expected a finite number")


def check_positive(name: str, value: float) -> None:
    check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name}: got {value!r}, expected a positive number")


def check_non_negative(name: str, value: float) -> None:
    check_finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name}: got {value!r}, expected a number >= 0")


class VehicleStateMixin:
    """The state every model keeps the same way: wind, ground contact, battery."""

    _wind: tuple[float, float]
    _on_ground: bool
    _battery: float

    def set_wind(self, wx_mps: float, wy_mps: float) -> None:
        check_finite("wx_mps", wx_mps)
        check_finite("wy_mps", wy_mps)
        self._wind = (float(wx_mps), float(wy_mps))

    @property
    def on_ground(self) -> bool:
        return self._on_ground

    @property
    def landed(self) -> bool:
        return self._on_ground

    @property
    def battery_percent(self) -> float:
        return self._battery


@dataclass(frozen=True)
class VehicleInput:
    """What the firmware passes to the flight controller: PCMD fractions of the configured limits.

    ``hover`` is PCMD flag 0: the drone ignores the four values and holds position with its own
    velocity estimate. ``motors_on`` is false when landed with motors stopped or after an emergency
    cut-out. Values outside [-1, 1] are clamped, as the firmware does.
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    hover: bool = False
    motors_on: bool = True

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "gaz", "yaw"):
            value = getattr(self, name)
            check_finite(name, value)
            object.__setattr__(self, name, min(1.0, max(-1.0, float(value))))


@dataclass(frozen=True)
class VehicleLimits:
    """The on-board limits (SDK config keys, indoor defaults; ardrone-protocol.md section 6)."""

    euler_angle_max_rad: float = 0.2094  # control:euler_angle_max, 12 deg
    control_vz_max_mps: float = 0.7  # control:control_vz_max = 700 mm/s
    control_yaw_radps: float = 1.745  # control:control_yaw, 100 deg/s
    altitude_max_m: float = 3.0  # control:altitude_max = 3000 mm

    def __post_init__(self) -> None:
        check_positive("euler_angle_max_rad", self.euler_angle_max_rad)
        if self.euler_angle_max_rad > 0.53:
            raise ValueError(
                f"euler_angle_max_rad: got {self.euler_angle_max_rad}, expected at most 0.52 (30 deg)"
            )
        # The firmware's ranges (sim_backend.firmware.CONFIG_RANGES): a value outside is ignored by
        # the drone, so a file asking for one is refused at load time instead.
        for name, low, high in (
            ("control_vz_max_mps", 0.2, 2.0),
            ("control_yaw_radps", 0.7, 6.11),
            ("altitude_max_m", 0.001, 100.0),
        ):
            value = getattr(self, name)
            check_positive(name, value)
            if not low <= value <= high:
                raise ValueError(f"{name}: got {value}, expected {low} to {high} (the firmware's range)")


@dataclass(frozen=True)
class TruthState:
    """The true state, world frame (see the module docstring for frames and signs).

    ``p``, ``q``, ``r`` are the body angular rates (rad/s) about body x, y, z with the same signs as
    roll, pitch and yaw (``q > 0`` increases ``pitch_rad``, ``r > 0`` increases ``yaw_rad``).
    """

    t: float
    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p: float
    q: float
    r: float


def new_truth_state(
    t: float, x_m: float, y_m: float, z_m: float, vx_mps: float, vy_mps: float, vz_mps: float,
    roll_rad: float, pitch_rad: float, yaw_rad: float, p: float, q: float, r: float,
) -> TruthState:
    """``TruthState(...)`` with its instance dict filled directly: the frozen dataclass's
    ``__init__`` sets each of its 13 fields through ``object.__setattr__`` (~5x the cost), and
    the models build one per mocap sample and control tick (issue 17). Same fields, same values."""
    state: TruthState = object.__new__(TruthState)
    state.__dict__.update(
        t=t, x_m=x_m, y_m=y_m, z_m=z_m, vx_mps=vx_mps, vy_mps=vy_mps, vz_mps=vz_mps,
        roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad, p=p, q=q, r=r,
    )
    return state


@dataclass(frozen=True)
class SensorReadings:
    """What navdata reports: the drone's estimates, with sensor noise.

    ``vx_body_mps``/``vy_body_mps`` are the optical-flow velocity estimate in the body frame,
    ``altitude_m`` the ultrasound altitude, ``theta_rad``/``phi_rad``/``psi_rad`` pitch/roll/yaw.
    """

    vx_body_mps: float
    vy_body_mps: float
    vz_mps: float
    altitude_m: float
    theta_rad: float
    phi_rad: float
    psi_rad: float
    battery_percent: float


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the gaussian sensor noise (seeded, per sample)."""

    # The CEA data's logged speed differs from d(position)/dt by 0.13 m/s RMS (x), partly filtering
    # lag; 0.05 m/s of white noise per 5 ms sample is a conservative optical-flow figure.
    speed_std_mps: float = 0.05
    altitude_std_m: float = 0.01  # ultrasound, ~1 cm
    attitude_std_rad: float = 0.0017  # ~0.1 deg, IMU-based attitude estimate
    yaw_std_rad: float = 0.0035  # ~0.2 deg

    def __post_init__(self) -> None:
        for name in ("speed_std_mps", "altitude_std_m", "attitude_std_rad", "yaw_std_rad"):
            check_non_negative(name, getattr(self, name))


@dataclass(frozen=True)
class BatteryParams:
    """Battery drain: linear in time, faster when flying ("about one battery" = ~12 min)."""

    initial_percent: float = 100.0
    flying_pct_per_s: float = 0.139  # 100 % in 720 s of flight (Parrot spec ~12 min)
    idle_pct_per_s: float = 0.005  # electronics only, landed with motors off

    def __post_init__(self) -> None:
        check_non_negative("initial_percent", self.initial_percent)
        if self.initial_percent > 100.0:
            raise ValueError(f"initial_percent: got {self.initial_percent}, expected at most 100")
        check_non_negative("flying_pct_per_s", self.flying_pct_per_s)
        check_non_negative("idle_pct_per_s", self.idle_pct_per_s)


def drain_battery(percent: float, dt: float, motors_on: bool, params: BatteryParams) -> float:
    """The battery level after ``dt`` seconds, never below 0."""
    rate = params.flying_pct_per_s if motors_on else params.idle_pct_per_s
    return max(0.0, percent - rate * dt)


class GaussianSource:
    """Seeded standard-normal draws, ``width`` per sample, generated in blocks for speed.

    The sequence depends only on the seed (and ``width``), never on how often it is read.
    """

    __slots__ = ("_block", "_rng", "_rows", "_width")

    def __init__(self, seed: int, width: int, block: int = 512) -> None:
        self._rng = np.random.default_rng(seed)
        self._width = width
        self._block = block
        self._rows: Iterator[list[float]] = iter(())  # the rows of the current block not yet read

    def draw(self) -> list[float]:
        try:
            return next(self._rows)  # (per physics step: an iterator, no index bookkeeping)
        except StopIteration:
            self._rows = iter(self._rng.standard_normal((self._block, self._width)).tolist())
            return next(self._rows)


def saturate_tilt(roll: float, pitch: float) -> tuple[float, float]:
    """The paper's 2D command saturation ``(phi/phi_max)^2 + (theta/theta_max)^2 <= 1``.

    In fractions of ``euler_angle_max`` this is the unit disc; a command outside it is scaled back
    onto the circle, keeping its direction.
    """
    norm2 = roll * roll + pitch * pitch
    if norm2 <= 1.0:
        return roll, pitch
    scale = 1.0 / math.sqrt(norm2)
    return roll * scale, pitch * scale


@runtime_checkable
class VehicleModel(Protocol):
    """What the emulator drives: one vehicle, stepped with a caller-given ``dt``.

    Models are deterministic for a given seed and never read a clock; ``truth().t`` is the sum of
    the steps taken since the last :meth:`reset`.
    """

    def step(self, dt: float, vinput: VehicleInput) -> None:
        """Advance the state by ``dt`` seconds with ``vinput`` held constant."""
        ...

    def truth(self) -> TruthState:
        """The true state now."""
        ...

    def sensors(self) -> SensorReadings:
        """The navdata readings now (noise drawn once per step, so repeated calls agree)."""
        ...

    @property
    def on_ground(self) -> bool:
        """True while resting on the ground (no sinking, no tipping)."""
        ...

    @property
    def landed(self) -> bool:
        """Alias of :attr:`on_ground` (docs/interfaces.md name)."""
        ...

    @property
    def battery_percent(self) -> float:
        """The battery level, 0-100."""
        ...

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        """Put the vehicle at rest at the given pose (on the ground when ``z_m`` is 0).

        Time restarts at 0, the battery is full again (``initial_percent``) and the wind is kept.
        """
        ...

    def set_wind(self, wx_mps: float, wy_mps: float) -> None:
        """A constant horizontal wind (world frame), acting through the aerodynamic drag."""
        ...
