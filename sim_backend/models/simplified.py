"""The paper's simplified vehicle model (seed-paper.md section 2.2, Fig. 3 and Fig. 6).

Per horizontal axis: the 2D tilt saturation, then a static non-linear map from the command
fraction to the steady-state speed (a piecewise-linear interpolant through measured knots), then
the LTI block::

    G(s) = K (s/wz + 1) / ((s/wn)^2 + (2 xi/wn) s + 1)      (wz null: no zero)

whose output is the body-frame speed; position is its integral. The LTI block is discretised
exactly (zero-order hold of the input over each step, matrix exponential cached per step length),
so stepping at any ``dt`` and :func:`simulate_open_loop` at the data's sample times agree to
rounding. The paper's model is planar; this one adds what the emulator needs: a first-order
vertical-speed loop with ground contact and the ``altitude_max`` cap, a first-order yaw-rate loop,
an attitude that follows the (saturated) command for the navdata angles, the drone's own hover
(PCMD flag 0: a proportional law on its noisy speed estimate through the same dynamics), wind and
battery. Signs and frames: :mod:`sim_backend.models.common` (``vx ≈ -f(pitch)``, ``vy ≈ +g(roll)``).

Parameter file schema (``configs/models/*.yaml``, loaded by :func:`load_simplified_params`; the
identification tool writes the same schema)::

    version: 1
    source: "free text: where the numbers come from"
    x:                              # pitch -> vx
      map_command: [-1.0, ..., 1.0]     # command knots, strictly increasing, within [-1, 1]
      map_speed_mps: [3.05, ..., -3.05] # steady-state speed at each knot (map output), m/s
      K: 0.979                          # LTI static gain
      xi: 0.724                         # damping ratio
      wn_radps: 1.79                    # natural frequency, rad/s
      wz_radps: null                    # zero, rad/s (null = no zero)
    y: {...}                        # roll -> vy, same keys
    # optional, with defaults:
    vz_time_constant_s: 0.2         # vertical-speed loop (t90 = 2.3 tau = 0.46 s)
    yaw_rate_time_constant_s: 0.2
    attitude_time_constant_s: 0.1   # navdata angles only; the speed dynamics are all in G(s)
    hover_gain_per_mps: 0.25        # flag-0 hover: command fraction per m/s of estimated speed
    noise: {speed_std_mps, altitude_std_m, attitude_std_rad, yaw_std_rad}
    battery: {initial_percent, flying_pct_per_s, idle_pct_per_s}
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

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
    check_positive,
    new_truth_state,
)

__all__ = [
    "AxisDiscretisation",
    "AxisParams",
    "SimplifiedModel",
    "SimplifiedParams",
    "discretise_axis",
    "load_simplified_params",
    "params_to_mapping",
    "simulate_open_loop",
]

FloatArray = npt.NDArray[np.float64]
GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class AxisParams:
    """One horizontal axis: static map knots and the LTI block G(s)."""

    map_command: tuple[float, ...]
    map_speed_mps: tuple[float, ...]
    K: float  # the paper's symbol
    xi: float
    wn_radps: float
    wz_radps: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "map_command", tuple(float(v) for v in self.map_command))
        object.__setattr__(self, "map_speed_mps", tuple(float(v) for v in self.map_speed_mps))
        if len(self.map_command) < 2:
            raise ValueError(f"map_command: got {len(self.map_command)} knots, expected at least 2")
        if len(self.map_speed_mps) != len(self.map_command):
            raise ValueError(
                f"map_speed_mps: got {len(self.map_speed_mps)} values, expected one per command knot "
                f"({len(self.map_command)})"
            )
        for i, (u, v) in enumerate(zip(self.map_command, self.map_speed_mps, strict=True)):
            check_finite(f"map_command[{i}]", u)
            check_finite(f"map_speed_mps[{i}]", v)
            if not -1.0 <= u <= 1.0:
                raise ValueError(f"map_command: knot {i} is {u}, expected within [-1, 1]")
        for i in range(1, len(self.map_command)):
            if self.map_command[i] <= self.map_command[i - 1]:
                raise ValueError(
                    f"map_command: knot {i} ({self.map_command[i]}) is not above the previous one"
                )
        check_positive("K", self.K)
        check_positive("xi", self.xi)
        check_positive("wn_radps", self.wn_radps)
        if self.wz_radps is not None:
            check_positive("wz_radps", self.wz_radps)

    def static_speed(self, command: float) -> float:
        """The map: steady-state LTI input for a constant command (clamped beyond the end knots)."""
        # Pure Python (bisect) rather than np.interp: ~10x faster for one scalar per step.
        us, vs = self.map_command, self.map_speed_mps
        if command <= us[0]:
            return vs[0]
        if command >= us[-1]:
            return vs[-1]
        i = bisect.bisect_right(us, command)
        u0, u1 = us[i - 1], us[i]
        return vs[i - 1] + (vs[i] - vs[i - 1]) * (command - u0) / (u1 - u0)

    def static_speed_array(self, command: npt.ArrayLike) -> FloatArray:
        out: FloatArray = np.interp(np.asarray(command, dtype=float), self.map_command, self.map_speed_mps)
        return out


@dataclass(frozen=True)
class SimplifiedParams:
    """A whole simplified-model parameter file (schema in the module docstring)."""

    source: str
    x: AxisParams
    y: AxisParams
    vz_time_constant_s: float = 0.2
    yaw_rate_time_constant_s: float = 0.2
    attitude_time_constant_s: float = 0.1
    hover_gain_per_mps: float = 0.25
    noise: SensorNoise = field(default_factory=SensorNoise)
    battery: BatteryParams = field(default_factory=BatteryParams)
    version: int = 1  # the file's top-level version, checked by the loader

    def __post_init__(self) -> None:
        check_positive("vz_time_constant_s", self.vz_time_constant_s)
        check_positive("yaw_rate_time_constant_s", self.yaw_rate_time_constant_s)
        check_positive("attitude_time_constant_s", self.attitude_time_constant_s)
        check_finite("hover_gain_per_mps", self.hover_gain_per_mps)
        if self.hover_gain_per_mps < 0.0:
            raise ValueError(f"hover_gain_per_mps: got {self.hover_gain_per_mps}, expected >= 0")


def load_simplified_params(path: str | Path) -> SimplifiedParams:
    """Load a ``configs/models/*.yaml`` file; errors are ``ConfigFileError`` naming the key path.

    The parsed parameters (frozen) are memoised on the file's path, size and modification time:
    a sweep loads the same few files for every flight, and YAML parsing costs more than a flight's
    model set-up. An edited file is read again."""
    try:
        stat = os.stat(path)
        key = (os.path.realpath(path), stat.st_mtime_ns, stat.st_size)
    except (OSError, TypeError, ValueError):
        return load_config(path, SimplifiedParams, versions=(1,))  # its error names the problem
    params = _PARAMS_MEMO.get(key)
    if params is None:
        params = load_config(path, SimplifiedParams, versions=(1,))
        if len(_PARAMS_MEMO) >= 64:
            _PARAMS_MEMO.clear()
        _PARAMS_MEMO[key] = params
    return params


_PARAMS_MEMO: dict[tuple[str, int, int], SimplifiedParams] = {}


def params_to_mapping(params: SimplifiedParams) -> dict[str, Any]:
    """Plain data (lists, floats, None) that ``yaml.safe_dump`` writes and the loader reads back."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        return value

    data = plain(dataclasses.asdict(params))
    version = data.pop("version")
    return {"version": version, **data}


@dataclass(frozen=True)
class AxisDiscretisation:
    """The exact ZOH discretisation of one axis at one step length.

    State ``s = (s1, s2)`` of the controllable canonical form; over a step with input ``u`` held:
    ``s' = Ad s + Bd u``, speed ``v = C s``, displacement during the step ``dp = Pd s + pb u``.
    """

    dt: float
    ad: tuple[tuple[float, float], tuple[float, float]]
    bd: tuple[float, float]
    c: tuple[float, float]
    pd: tuple[float, float]
    pb: float
    input_per_speed: float  # LTI state s1 per m/s of steady speed: s1 = v / (K wn^2)


def discretise_axis(axis: AxisParams, dt: float) -> AxisDiscretisation:
    """Exact zero-order-hold discretisation of G(s) and of its integral over ``dt``.

    Memoised on ``(axis, dt)`` (both immutable, the result frozen): a 4x4 ``expm`` costs
    milliseconds here, and every flight of a sweep builds its model and estimator from the same
    few axes and steps."""
    check_positive("dt", dt)
    try:
        return _discretise_cached(axis, dt)
    except TypeError:  # an unhashable field in a hand-built AxisParams: no memo
        return _discretise(axis, dt)


def output_matrix(axis: AxisParams) -> tuple[float, float]:
    """``C`` of the canonical form (speed = C s), independent of the step: ``(K wn^2, K wn^2 / wz)``."""
    wn, k = axis.wn_radps, axis.K
    c2 = 0.0 if axis.wz_radps is None else 1.0 / axis.wz_radps
    return (k * wn * wn, k * wn * wn * c2)


@functools.lru_cache(maxsize=256)
def _discretise_cached(axis: AxisParams, dt: float) -> AxisDiscretisation:
    return _discretise(axis, dt)


def _discretise(axis: AxisParams, dt: float) -> AxisDiscretisation:
    wn, xi, k = axis.wn_radps, axis.xi, axis.K
    # G(s) = K wn^2 (1 + s/wz) / (s^2 + 2 xi wn s + wn^2) in controllable canonical form.
    c2 = 0.0 if axis.wz_radps is None else 1.0 / axis.wz_radps
    c = (k * wn * wn, k * wn * wn * c2)
    # Augmented generator over (s1, s2, p, u): expm gives Ad, Bd and the exact integral of v.
    m = np.zeros((4, 4))
    m[0, 1] = 1.0
    m[1, 0] = -wn * wn
    m[1, 1] = -2.0 * xi * wn
    m[1, 3] = 1.0
    m[2, 0] = c[0]
    m[2, 1] = c[1]
    import scipy.linalg  # lazy (issue 17): the ground station imports this module, only plants call this

    e = scipy.linalg.expm(m * dt)
    return AxisDiscretisation(
        dt=dt,
        ad=((float(e[0, 0]), float(e[0, 1])), (float(e[1, 0]), float(e[1, 1]))),
        bd=(float(e[0, 3]), float(e[1, 3])),
        c=c,
        pd=(float(e[2, 0]), float(e[2, 1])),
        pb=float(e[2, 3]),
        input_per_speed=1.0 / (k * wn * wn),
    )


class _Axis:
    """Mutable state of one axis, advanced with a cached exact discretisation."""

    __slots__ = ("_cache", "params", "s1", "s2")

    def __init__(self, params: AxisParams) -> None:
        self.params = params
        self.s1 = 0.0
        self.s2 = 0.0
        self._cache: dict[float, AxisDiscretisation] = {}

    def disc(self, dt: float) -> AxisDiscretisation:
        d = self._cache.get(dt)
        if d is None:
            if len(self._cache) > 64:  # a caller with jittery dt must not grow this forever
                self._cache.clear()
            d = discretise_axis(self.params, dt)
            self._cache[dt] = d
        return d

    def set_speed(self, v: float) -> None:
        """Put the axis at equilibrium with steady speed ``v``."""
        self.s1 = v / (self.params.K * self.params.wn_radps**2)
        self.s2 = 0.0

    def advance(self, dt: float, u: float) -> float:
        """Step with LTI input ``u`` held; returns the displacement (m) along the axis."""
        d = self.disc(dt)
        s1, s2 = self.s1, self.s2
        dp = d.pd[0] * s1 + d.pd[1] * s2 + d.pb * u
        self.s1 = d.ad[0][0] * s1 + d.ad[0][1] * s2 + d.bd[0] * u
        self.s2 = d.ad[1][0] * s1 + d.ad[1][1] * s2 + d.bd[1] * u
        return dp


def _lti_inputs(
    params: SimplifiedParams, pitch: FloatArray, roll: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Saturated commands through the static maps: the LTI inputs of x and y."""
    p = np.clip(pitch, -1.0, 1.0)
    r = np.clip(roll, -1.0, 1.0)
    norm = np.sqrt(p * p + r * r)
    scale = np.where(norm > 1.0, 1.0 / np.maximum(norm, 1.0), 1.0)
    return params.x.static_speed_array(p * scale), params.y.static_speed_array(r * scale)


def simulate_open_loop(
    params: SimplifiedParams,
    t: npt.ArrayLike,
    pitch_cmd: npt.ArrayLike,
    roll_cmd: npt.ArrayLike,
    *,
    x0_m: float = 0.0,
    y0_m: float = 0.0,
    vx0_mps: float = 0.0,
    vy0_mps: float = 0.0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Drive the planar model open loop with recorded commands; returns ``(vx, vy, x, y)``.

    The commands are held (ZOH) from each sample time to the next, as the competition's comparator
    does; output ``k`` is the state at ``t[k]`` (so output 0 is the initial state). The model starts
    in equilibrium at the given speeds (default: at rest at the origin). Yaw is 0, no noise, no
    wind: world and body axes coincide, as in the CEA data.
    """
    tt = np.asarray(t, dtype=float)
    pitch = np.asarray(pitch_cmd, dtype=float)
    roll = np.asarray(roll_cmd, dtype=float)
    if tt.ndim != 1 or pitch.shape != tt.shape or roll.shape != tt.shape:
        raise ValueError(
            f"t, pitch_cmd, roll_cmd: expected 1-D of one length, got {tt.shape}, {pitch.shape}, {roll.shape}"
        )
    n = tt.size
    if n == 0:
        empty = np.zeros(0)
        return empty, empty.copy(), empty.copy(), empty.copy()
    if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(pitch)) and np.all(np.isfinite(roll))):
        raise ValueError("t, pitch_cmd and roll_cmd must be finite")
    steps = np.diff(tt)
    if np.any(steps <= 0.0):
        raise ValueError("t must be strictly increasing")
    ux, uy = _lti_inputs(params, pitch, roll)
    if n > 1 and np.ptp(steps) <= 1e-9 * float(np.mean(steps)):
        dt = float(np.mean(steps))
        vx, px = _simulate_uniform(params.x, dt, ux, vx0_mps)
        vy, py = _simulate_uniform(params.y, dt, uy, vy0_mps)
    else:
        vx, px = _simulate_loop(params.x, steps, ux, vx0_mps)
        vy, py = _simulate_loop(params.y, steps, uy, vy0_mps)
    return vx, vy, px + x0_m, py + y0_m


def _simulate_uniform(axis: AxisParams, dt: float, u: FloatArray, v0: float) -> tuple[FloatArray, FloatArray]:
    """Uniform steps: linear filters (C speed), superposing the equilibrium initial state."""
    d = discretise_axis(axis, dt)
    # Equilibrium at speed v0 = the response to the constant input u0 held forever, so the output is
    # v0 (and p = v0 t) plus the zero-state response to u - u0.
    u0 = v0 / axis.K
    # Filter only the stable 2nd-order part (well conditioned); the integrator is a cumulative sum.
    ad = np.array(d.ad)
    bd = np.array(d.bd).reshape(2, 1)
    import scipy.signal  # lazy: ~1.5 s to import, only identification simulates this way (issue 17)

    num, den = scipy.signal.ss2tf(ad, bd, np.eye(2), np.zeros((2, 1)))
    du = u - u0
    s1 = scipy.signal.lfilter(num[0], den, du)
    s2 = scipy.signal.lfilter(num[1], den, du)
    v = d.c[0] * s1 + d.c[1] * s2 + v0
    dp = d.pd[0] * s1 + d.pd[1] * s2 + d.pb * du
    p = np.concatenate(([0.0], np.cumsum(dp[:-1]))) + v0 * dt * np.arange(u.size)
    return np.asarray(v, dtype=float), np.asarray(p, dtype=float)


def _simulate_loop(
    axis: AxisParams, steps: FloatArray, u: FloatArray, v0: float
) -> tuple[FloatArray, FloatArray]:
    state = _Axis(axis)
    state.set_speed(v0)
    n = u.size
    v = np.empty(n)
    p = np.empty(n)
    pos = 0.0
    c = discretise_axis(axis, 1.0).c
    v[0], p[0] = c[0] * state.s1 + c[1] * state.s2, 0.0
    for k in range(n - 1):
        pos += state.advance(float(steps[k]), float(u[k]))
        v[k + 1] = c[0] * state.s1 + c[1] * state.s2
        p[k + 1] = pos
    return v, p


class SimplifiedModel(VehicleStateMixin):
    """The Fig. 3 model as a :class:`~sim_backend.models.common.VehicleModel`."""

    _sensors: SensorReadings | None
    _plain_body_speed = True  # False in a subclass with its own _body_speed (see __init_subclass__)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._plain_body_speed = cls._body_speed is SimplifiedModel._body_speed

    _raw: tuple[float, float, float, float, float, float, float, float]  # SensorReadings fields

    def __init__(self, params: SimplifiedParams, limits: VehicleLimits | None = None, seed: int = 0) -> None:
        self.params = params
        self.limits = limits if limits is not None else VehicleLimits()
        self._seed = seed
        self._x = _Axis(params.x)
        self._y = _Axis(params.y)
        self._cx = output_matrix(params.x)  # C does not depend on dt
        self._cy = output_matrix(params.y)
        self._wind = (0.0, 0.0)
        self._consts_dt = math.nan  # the dt of the cached step constants (none yet)
        self._consts: tuple[float, ...] = ()
        self._map_memo = (math.nan, 0.0, math.nan, 0.0)  # (pitch cmd, its map, roll cmd, its map)
        self.reset()

    # --- VehicleModel -------------------------------------------------------------------------
    def reset(self, x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        for name, value in (("x_m", x_m), ("y_m", y_m), ("z_m", z_m), ("yaw_rad", yaw_rad)):
            check_finite(name, value)
        if z_m < 0.0:
            raise ValueError(f"z_m: got {z_m}, expected >= 0")
        self._noise_src = GaussianSource(self._seed, 7)
        self._t = 0.0
        self._px, self._py, self._pz = x_m, y_m, z_m
        self._vz = 0.0
        self._yaw, self._r = yaw_rad, 0.0
        self._roll, self._pitch = 0.0, 0.0
        self._p_rate, self._q_rate = 0.0, 0.0
        self._x.set_speed(0.0)
        self._y.set_speed(0.0)
        self._on_ground = z_m <= 0.0
        self._battery = self.params.battery.initial_percent
        self._draw_sensors()

    def truth(self) -> TruthState:
        vbx, vby = self._body_speed()
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        return new_truth_state(
            self._t, self._px, self._py, self._pz, c * vbx - s * vby, s * vbx + c * vby, self._vz,
            self._roll, self._pitch, self._yaw, self._p_rate, self._q_rate, self._r,
        )  # fmt: skip

    def sensors(self) -> SensorReadings:
        # Built on demand: the emulator reads navdata less often than it steps.
        if self._sensors is None:
            self._sensors = SensorReadings(*self._raw)
        return self._sensors

    def attitude(self) -> tuple[float, float]:
        """``(truth().roll_rad, truth().pitch_rad)`` without building the whole state (per tick)."""
        return self._roll, self._pitch

    def pose_euler(self) -> tuple[float, float, float, float, float, float, float]:
        """``(t, x, y, z, roll, pitch, yaw)`` of :meth:`truth` without its speeds (per mocap frame)."""
        return self._t, self._px, self._py, self._pz, self._roll, self._pitch, self._yaw

    def firmware_feedback(self) -> tuple[float, bool, float, float, float]:
        """``(sensed_altitude_m(), landed, battery_percent, roll, pitch)``: what the firmware reads
        every tick, in one call."""
        return self._raw[3], self._on_ground, self._battery, self._roll, self._pitch

    def sensed_altitude_m(self) -> float:
        """``sensors().altitude_m`` without building the readings (per tick)."""
        return self._raw[3]

    def _step_constants(self, dt: float) -> tuple[float, ...]:
        """Everything of a step that depends only on ``dt`` (and the frozen parameters)."""
        check_positive("dt", dt)
        p = self.params
        a = math.exp(-dt / p.vz_time_constant_s)
        ar = math.exp(-dt / p.yaw_rate_time_constant_s)
        aa = math.exp(-dt / p.attitude_time_constant_s)
        dx, dy = self._x.disc(dt), self._y.disc(dt)
        consts = (
            a, 1.0 - a, ar, 1.0 - ar, aa,
            dx.pd[0], dx.pd[1], dx.pb, dx.ad[0][0], dx.ad[0][1], dx.bd[0], dx.ad[1][0], dx.ad[1][1], dx.bd[1],
            dy.pd[0], dy.pd[1], dy.pb, dy.ad[0][0], dy.ad[0][1], dy.bd[0], dy.ad[1][0], dy.ad[1][1], dy.bd[1],
        )  # fmt: skip
        self._consts_dt, self._consts = dt, consts
        return consts

    def step(self, dt: float, vinput: VehicleInput) -> None:
        # The per-dt constants are cached (a NaN dt never equals the cached one: it is checked).
        # Every expression keeps the operand order of the straightforward code, so the floats
        # are bit for bit those of computing everything per step.
        consts = self._consts if dt == self._consts_dt else self._step_constants(dt)
        lim = self.limits
        params = self.params
        battery = params.battery
        rate = battery.flying_pct_per_s if vinput.motors_on else battery.idle_pct_per_s
        level = self._battery - rate * dt  # drain_battery: max(0.0, level), without the call
        self._battery = level if level > 0.0 else 0.0
        if vinput.hover:
            # The drone's own velocity hold acts on its (noisy) estimate, not on the truth.
            g = params.hover_gain_per_mps
            pitch_cmd = min(1.0, max(-1.0, g * self._raw[0]))
            roll_cmd = min(1.0, max(-1.0, -g * self._raw[1]))
            gaz, yaw_cmd = 0.0, 0.0
        else:
            pitch_cmd, roll_cmd, gaz, yaw_cmd = vinput.pitch, vinput.roll, vinput.gaz, vinput.yaw
        norm2 = roll_cmd * roll_cmd + pitch_cmd * pitch_cmd  # saturate_tilt
        if norm2 > 1.0:
            scale = 1.0 / math.sqrt(norm2)
            roll_cmd, pitch_cmd = roll_cmd * scale, pitch_cmd * scale

        # Vertical channel: first-order speed loop towards gaz * vz_max, capped below altitude_max.
        vz_ref = gaz * lim.control_vz_max_mps
        cap = 2.0 * (lim.altitude_max_m - self._pz)
        if cap < vz_ref:  # vz_ref = min(vz_ref, cap)
            vz_ref = cap
        if self._on_ground and not (vinput.motors_on and vz_ref > 0.0):
            self._rest_on_ground(dt)
            return
        self._on_ground = False
        (a, one_a, ar, one_ar, aa, xpd0, xpd1, xpb, xa00, xa01, xb0, xa10, xa11, xb1,
         ypd0, ypd1, ypb, ya00, ya01, yb0, ya10, ya11, yb1) = consts  # fmt: skip
        if vinput.motors_on:
            tau = params.vz_time_constant_s
            vz = self._vz
            dz = vz_ref * dt + (vz - vz_ref) * tau * one_a
            self._vz = vz_ref + (vz - vz_ref) * a
        else:  # motors cut: free fall, no lift
            dz = self._vz * dt - 0.5 * GRAVITY_MPS2 * dt * dt
            self._vz -= GRAVITY_MPS2 * dt
            pitch_cmd = roll_cmd = yaw_cmd = 0.0
        self._pz += dz
        if self._pz > lim.altitude_max_m:
            self._pz = lim.altitude_max_m
            self._vz = min(self._vz, 0.0)

        # Yaw-rate loop, exact first order; the position uses the mid-step heading.
        tau_r = params.yaw_rate_time_constant_s
        r_ref = yaw_cmd * lim.control_yaw_radps
        r = self._r
        dyaw = r_ref * dt + (r - r_ref) * tau_r * one_ar
        self._r = r_ref + (r - r_ref) * ar
        yaw = self._yaw
        yaw_mid = yaw + 0.5 * dyaw
        self._yaw = math.remainder(yaw + dyaw, math.tau)

        # Horizontal: static maps then G(s); wind enters as an input offset so that the steady
        # ground speed is K*map(u) + wind (zero tilt -> drift with the air).
        cw, sw = math.cos(yaw_mid), math.sin(yaw_mid)
        wx, wy = self._wind
        wbx, wby = cw * wx + sw * wy, -sw * wx + cw * wy
        px, py = params.x, params.y
        # The static maps of the last nonzero commands are reused (a PCMD holds for several steps;
        # a zero is looked up each time: 0.0 == -0.0 but the map may tell their signs apart).
        last = self._map_memo
        mx = last[1] if pitch_cmd == last[0] and pitch_cmd != 0.0 else px.static_speed(pitch_cmd)
        my = last[3] if roll_cmd == last[2] and roll_cmd != 0.0 else py.static_speed(roll_cmd)
        self._map_memo = (pitch_cmd, mx, roll_cmd, my)
        ux = mx + wbx / px.K
        uy = my + wby / py.K
        ax, ay = self._x, self._y
        if type(ax) is _Axis and type(ay) is _Axis:
            # _Axis.advance of both axes, inlined (a subclass's own axes advance themselves)
            s1, s2 = ax.s1, ax.s2
            dbx = xpd0 * s1 + xpd1 * s2 + xpb * ux
            ax.s1 = xa00 * s1 + xa01 * s2 + xb0 * ux
            ax.s2 = xa10 * s1 + xa11 * s2 + xb1 * ux
            s1, s2 = ay.s1, ay.s2
            dby = ypd0 * s1 + ypd1 * s2 + ypb * uy
            ay.s1 = ya00 * s1 + ya01 * s2 + yb0 * uy
            ay.s2 = ya10 * s1 + ya11 * s2 + yb1 * uy
        else:
            dbx = ax.advance(dt, ux)
            dby = ay.advance(dt, uy)
        self._px += cw * dbx - sw * dby
        self._py += sw * dbx + cw * dby

        # Attitude for navdata: first order towards the saturated command angles.
        tau_a = params.attitude_time_constant_s
        theta_ref = pitch_cmd * lim.euler_angle_max_rad
        phi_ref = roll_cmd * lim.euler_angle_max_rad
        new_pitch = theta_ref + (self._pitch - theta_ref) * aa
        new_roll = phi_ref + (self._roll - phi_ref) * aa
        self._q_rate = (theta_ref - new_pitch) / tau_a
        self._p_rate = (phi_ref - new_roll) / tau_a
        self._pitch, self._roll = new_pitch, new_roll

        if self._pz <= 0.0 and self._vz <= 0.0:
            self._touch_down()
        self._t += dt
        self._draw_sensors()

    # --- internals ----------------------------------------------------------------------------
    def _body_speed(self) -> tuple[float, float]:
        cx, cy = self._cx, self._cy
        return (cx[0] * self._x.s1 + cx[1] * self._x.s2, cy[0] * self._y.s1 + cy[1] * self._y.s2)

    def _touch_down(self) -> None:
        self._pz = 0.0
        self._vz = 0.0
        self._x.set_speed(0.0)
        self._y.set_speed(0.0)
        self._roll = self._pitch = 0.0
        self._p_rate = self._q_rate = self._r = 0.0
        self._on_ground = True

    def _rest_on_ground(self, dt: float) -> None:
        self._touch_down()
        self._t += dt
        self._draw_sensors()

    def _draw_sensors(self) -> None:
        noise = self.params.noise
        e0, e1, e2, e3, e4, e5, e6 = self._noise_src.draw()
        if self._plain_body_speed:
            cx, cy = self._cx, self._cy
            ax, ay = self._x, self._y
            vbx = cx[0] * ax.s1 + cx[1] * ax.s2  # _body_speed, inlined
            vby = cy[0] * ay.s1 + cy[1] * ay.s2
        else:
            vbx, vby = self._body_speed()
        speed_std = noise.speed_std_mps
        attitude_std = noise.attitude_std_rad
        # Wind is felt by the optical flow only through the ground speed, which G(s) already has.
        self._sensors = None
        self._raw = (
            vbx + speed_std * e0,
            vby + speed_std * e1,
            self._vz + speed_std * e2,
            max(0.0, self._pz + noise.altitude_std_m * e3),
            self._pitch + attitude_std * e4,
            self._roll + attitude_std * e5,
            math.remainder(self._yaw + noise.yaw_std_rad * e6, math.tau),
            self._battery,
        )
