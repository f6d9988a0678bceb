"""The cascade mid-level controller of the seed paper's Fig. 11 (cea-benchmark 2.3).

Outer position loop (world frame, PD(+I) on the FSM's position error) -> speed reference, inner
speed loop (PID with conditional-integration anti-windup) -> desired steady-state speed per axis,
rotated world -> body by yaw, then the inverse of the identified static friction map turns that
speed into the PCMD fraction that produces it in steady state (the map is thereby linearised and
the loop sees roughly the LTI block G(s) with gain K ~ 1). Signs are those of the data:
``vx ~ -f(pitch)``, ``vy ~ +g(roll)``; the maps of the model file carry them.

Non-linear laws of Fig. 11: the position loop only commands achievable speeds (its correction
across the track is norm-limited to ``cross_speed_max_mps``, the along-track feed-forward to what
the planner allows, the sum clipped to the per-axis box limits); the map inverse works only on the
monotonic (most linear) part of the map, scaled by ``linear_fraction``; the commands obey the 2D tilt
saturation ``pitch^2 + roll^2 <= 1``; an optional first-order low-pass smooths them.

Beyond Fig. 11: an acceleration feed-forward ``u += gain * T * a`` per body axis, with ``T`` the
first-order equivalent lag of the axis's LTI block (``2 xi / wn - 1 / wz``) and ``a`` the FSM's
planned (along-track or centripetal) acceleration, so both axes follow the plan together although
the identified y axis is about four times slower than x (a diagonal leg would otherwise bend).
"""

from __future__ import annotations

import bisect
import dataclasses
import itertools
import math
from collections.abc import Sequence

from groundstation.control.geometry import Point
from groundstation.mission import KinematicLimits
from sim_backend.models.simplified import AxisParams


@dataclasses.dataclass(frozen=True)
class SineMap:
    """The paper's piecewise-sine regressor ``v = A sin(w u)`` per sign of ``u`` (CVG's NLF form).

    ``v = A_pos sin(w_pos u)`` for ``u >= 0`` and ``A_neg sin(w_neg u)`` for ``u < 0``, valid while
    ``|w u| <= pi/2`` (saturated beyond). Signs of ``A`` carry the axis convention (x: negative).
    """

    amplitude_pos_mps: float
    freq_pos_per_unit: float
    amplitude_neg_mps: float
    freq_neg_per_unit: float

    def __post_init__(self) -> None:
        for name in ("freq_pos_per_unit", "freq_neg_per_unit"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        if self.amplitude_pos_mps == 0.0 or self.amplitude_neg_mps == 0.0:
            raise ValueError("amplitude_pos_mps: amplitudes must be non-zero")
        if (self.amplitude_pos_mps > 0.0) != (self.amplitude_neg_mps > 0.0):
            raise ValueError("amplitude_neg_mps: must have the sign of amplitude_pos_mps (a monotonic map)")


class FrictionMap:
    """A monotonic static map command -> steady speed and its inverse (speeds clipped to the range).

    Built from the model's piecewise-linear knots (restricted to the monotonic branch through the
    origin: beyond the speed peak the map folds back and cannot be inverted) or from a
    :class:`SineMap`.
    """

    def __init__(self, commands: Sequence[float], speeds: Sequence[float]) -> None:
        if len(commands) != len(speeds) or len(commands) < 2:
            raise ValueError("map: need two equally long knot lists of at least 2")
        self.commands = tuple(float(c) for c in commands)
        self.speeds = tuple(float(v) for v in speeds)
        increasing = self.speeds[-1] > self.speeds[0]
        self.sign = 1.0 if increasing else -1.0
        # Sorted by speed for the inverse.
        pairs = sorted(zip(self.speeds, self.commands, strict=True))
        self._inv_v = [v for v, _ in pairs]
        self._inv_u = [u for _, u in pairs]
        for i in range(1, len(self._inv_v)):
            if self._inv_v[i] <= self._inv_v[i - 1]:
                raise ValueError("map: speeds must be strictly monotonic in the command")

    @classmethod
    def from_axis(cls, axis: AxisParams) -> FrictionMap:
        """The monotonic branch of the model's knots that contains command 0."""
        u, v = list(axis.map_command), list(axis.map_speed_mps)
        # Index of the knot closest to command 0, then grow while the speed stays monotonic.
        zero = min(range(len(u)), key=lambda i: abs(u[i]))
        slope_sign = math.copysign(1.0, (v[-1] - v[0]) if v[-1] != v[0] else 1.0)
        if zero + 1 < len(u):
            slope_sign = math.copysign(1.0, v[zero + 1] - v[zero])
        elif zero > 0:
            slope_sign = math.copysign(1.0, v[zero] - v[zero - 1])
        lo = zero
        while lo > 0 and (v[lo] - v[lo - 1]) * slope_sign > 0.0:
            lo -= 1
        hi = zero
        while hi + 1 < len(u) and (v[hi + 1] - v[hi]) * slope_sign > 0.0:
            hi += 1
        return cls(u[lo : hi + 1], v[lo : hi + 1])

    @classmethod
    def from_sine(cls, sine: SineMap, knots: int = 41) -> FrictionMap:
        """Sample the sine regressor over its monotonic range into knots (exact at every knot)."""
        u_neg = -math.pi / 2.0 / sine.freq_neg_per_unit
        u_pos = math.pi / 2.0 / sine.freq_pos_per_unit
        us: list[float] = []
        vs: list[float] = []
        half = knots // 2
        for i in range(-half, half + 1):
            if i < 0:
                u = u_neg * (-i / half)
                vel = sine.amplitude_neg_mps * math.sin(sine.freq_neg_per_unit * u)
            else:
                u = u_pos * (i / half)
                vel = sine.amplitude_pos_mps * math.sin(sine.freq_pos_per_unit * u)
            us.append(max(-1.0, min(1.0, u)))
            vs.append(vel)
        # Clipping to [-1, 1] may repeat knots at the ends: keep the first of equal commands.
        cu: list[float] = []
        cv: list[float] = []
        for u, vel in zip(us, vs, strict=True):
            if cu and u <= cu[-1]:
                continue
            cu.append(u)
            cv.append(vel)
        return cls(cu, cv)

    @property
    def speed_range(self) -> tuple[float, float]:
        return self._inv_v[0], self._inv_v[-1]

    def forward(self, command: float) -> float:
        """Steady speed of a constant command (the map, clamped at its ends)."""
        u = self.commands
        if command <= u[0]:
            return self.speeds[0]
        if command >= u[-1]:
            return self.speeds[-1]
        j = bisect.bisect_right(u, command)
        f = (command - u[j - 1]) / (u[j] - u[j - 1])
        return self.speeds[j - 1] + f * (self.speeds[j] - self.speeds[j - 1])

    def inverse(self, speed: float) -> float:
        """The command whose steady speed is ``speed`` (clipped to the reachable range)."""
        v = self._inv_v
        if speed <= v[0]:
            return self._inv_u[0]
        if speed >= v[-1]:
            return self._inv_u[-1]
        j = bisect.bisect_right(v, speed)
        f = (speed - v[j - 1]) / (v[j] - v[j - 1])
        return self._inv_u[j - 1] + f * (self._inv_u[j] - self._inv_u[j - 1])

    def beyond(self, excess_mps: float) -> float:
        """Command increment for a speed ``excess_mps`` beyond the range's end it points to, along
        the slope of the map's last segment there (0 for no excess)."""
        if excess_mps == 0.0:
            return 0.0
        v, u = self._inv_v, self._inv_u
        if excess_mps > 0.0:
            dv, du = v[-1] - v[-2], u[-1] - u[-2]
        else:
            dv, du = v[1] - v[0], u[1] - u[0]
        return excess_mps * du / dv if dv > 0.0 else 0.0

    def slope_at_zero(self) -> float:
        """d(speed)/d(command) at the origin (m/s per unit of command)."""
        h = 1e-3
        return (self.forward(h) - self.forward(-h)) / (2.0 * h)


class SpeedGainMap:
    """The plant's gain relative to the design model as a function of the design's steady speed
    (online identification per command-size bin, :mod:`groundstation.control.adaptation`): the
    plant answers ``g(|v|) v`` where the design answers ``v``. Piecewise linear between the bins'
    speeds, constant beyond them; odd in ``v``. :meth:`design_speed` inverts ``h(v) = g(|v|) v``
    (kept increasing: a knot that would fold it back is raised to its predecessor's answer)."""

    __slots__ = ("_answers", "gains", "speeds")

    def __init__(self, speeds_mps: Sequence[float], gains: Sequence[float]) -> None:
        if len(speeds_mps) != len(gains) or not speeds_mps:
            raise ValueError("gain map: need one gain per speed (at least one)")
        if not speeds_mps[0] > 0.0 or any(b <= a for a, b in itertools.pairwise(speeds_mps)):
            raise ValueError(f"gain map: speeds must be positive and increasing, got {tuple(speeds_mps)!r}")
        if not min(gains) > 0.0:
            raise ValueError(f"gain map: got {tuple(gains)!r}, expected positive gains")
        self.speeds = tuple(float(v) for v in speeds_mps)
        answers: list[float] = []
        for v, g in zip(self.speeds, gains, strict=True):
            answers.append(max(g * v, answers[-1] * (1.0 + 1e-6) if answers else 0.0))
        self._answers = tuple(answers)
        self.gains = tuple(h / v for h, v in zip(answers, self.speeds, strict=True))

    @property
    def neutral(self) -> bool:
        return all(g == 1.0 for g in self.gains)

    def gain_at(self, speed_mps: float) -> float:
        """``g(|v|)``: the first bin's gain below its speed, the last's beyond it."""
        v, gs = self.speeds, self.gains
        a = abs(speed_mps)
        if a <= v[0]:
            return gs[0]
        if a >= v[-1]:
            return gs[-1]
        j = bisect.bisect_right(v, a)
        f = (a - v[j - 1]) / (v[j] - v[j - 1])
        return gs[j - 1] + f * (gs[j] - gs[j - 1])

    def design_speed(self, plant_speed_mps: float) -> float:
        """The design speed ``v`` whose plant answer ``g(|v|) v`` is ``plant_speed_mps``."""
        v, h = self.speeds, self._answers
        a = abs(plant_speed_mps)
        if a <= h[0]:
            out = a / self.gains[0]
        elif a >= h[-1]:
            out = a / self.gains[-1]
        else:
            j = bisect.bisect_right(h, a)
            f = (a - h[j - 1]) / (h[j] - h[j - 1])
            out = v[j - 1] + f * (v[j] - v[j - 1])
        return math.copysign(out, plant_speed_mps)


@dataclasses.dataclass(frozen=True)
class PidGains:
    """Speed-loop gains of one body axis: steady-speed command (m/s) per m/s of speed error."""

    kp: float = 1.0
    ki: float = 0.5  # 1/s
    kd: float = 0.0  # s
    integral_max_mps: float = 1.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if getattr(self, field.name) < 0.0:
                raise ValueError(f"{field.name}: got {getattr(self, field.name)!r}, expected a number >= 0")


@dataclasses.dataclass(frozen=True)
class MidLevelParams:
    # Position loop: speed correction (m/s) per metre of error, and per m/s of error rate.
    pos_kp: float = 1.0
    pos_kd: float = 0.3
    pos_ki: float = 0.0
    pos_integral_max_mps: float = 0.3
    cross_speed_max_mps: float = 0.8  # authority of the position loop across the track
    hover_speed_max_mps: float = 1.0  # authority of the position loop when hovering
    # Speed loop per body axis (the axes have very different dynamics: x fast, y slow).
    speed_x: PidGains = dataclasses.field(default_factory=PidGains)
    speed_y: PidGains = dataclasses.field(default_factory=lambda: PidGains(kp=4.0, ki=1.0))
    derivative_tau_s: float = 0.1  # low-pass of the derivative terms
    linear_fraction: float = 0.95  # use this fraction of the map's monotonic speed range
    command_tau_s: float = 0.0  # first-order low-pass of the PCMD fractions (0: off)
    use_map_inverse: bool = True  # False: a linear map with the slope at the origin
    accel_ff_gain: float = 1.0  # acceleration feed-forward: u += gain * lag * a (0: off)
    speed_fraction_of_limits: float = 1.0  # clip the total speed reference to this x box limits
    # Disturbance rejection (issue 11): the filter's wind states, as the steady-speed offset they
    # cause, are subtracted from the speed loop's output (1: full feed-forward, 0: off), and the
    # hover position loop integrates its error so a residual (a plant gain error) cannot hold it
    # outside the settle radius for ever.
    wind_ff_gain: float = 1.0
    hover_pos_ki: float = 0.5  # 1/s
    hover_integral_max_mps: float = 0.5
    hover_integral_zone_m: float = 0.15  # integrate only this close (no wind-up on a long return)
    # Beyond the map's monotonic range (where the design model's map folds back) a plant that is
    # weaker there than the design model (the physical one, quadratic drag) still has authority:
    # a demand beyond the range extends the command along the map's edge slope, times this
    # (0: clip at the range, as before).
    saturation_extension: float = 0.0
    # A plant the online identification finds slower than the design model by a factor s (its
    # time constant s T): the speed loop's proportional gain becomes kp + c (1 + kp)(s - 1), so
    # the closed speed loop's bandwidth (1 + kp) / T stays the design's (c = 1; 0: off). Only
    # acts when the identification has left its dead band (the tuned rows fly s = 1).
    lag_kp_compensation: float = 1.0
    # A slow plant also needs a stiffer position loop (session 6, docs/gain_map.md: the physical
    # model, lag scale 2-3, flies d_mean 0.047 m with high_speed's 0.5 / 0 and 0.021 m with
    # 3 / 1.1). Once the identification has found an axis slower than the design (its lag scale
    # left the dead band), the position loop's kp, kd and cross-track authority are these for the
    # rest of the flight (None: the profile's). On a plant found as designed nothing changes.
    slow_pos_kp: float | None = None
    slow_pos_kd: float | None = None
    slow_cross_speed_max_mps: float | None = None

    def __post_init__(self) -> None:
        nonneg = (
            "pos_kp",
            "pos_kd",
            "pos_ki",
            "pos_integral_max_mps",
            "derivative_tau_s",
            "command_tau_s",
            "accel_ff_gain",
            "wind_ff_gain",
            "hover_pos_ki",
            "hover_integral_max_mps",
            "hover_integral_zone_m",
            "saturation_extension",
            "lag_kp_compensation",
        )
        for name in nonneg:
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a number >= 0")
        for name in ("slow_pos_kp", "slow_pos_kd", "slow_cross_speed_max_mps"):
            value = getattr(self, name)
            if value is not None and not value >= 0.0:
                raise ValueError(f"{name}: got {value!r}, expected a number >= 0 or null")
        for name in ("cross_speed_max_mps", "hover_speed_max_mps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        for name in ("linear_fraction", "speed_fraction_of_limits"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a fraction in (0, 1]")


@dataclasses.dataclass(frozen=True)
class MidLevelOutput:
    pitch: float
    roll: float
    vx_ref_mps: float  # total speed reference of the speed loop (world)
    vy_ref_mps: float
    ux_ss_mps: float  # desired steady speed after the speed loop (body frame, after clipping)
    uy_ss_mps: float
    saturated: bool


def _norm_limit(vx: float, vy: float, limit: float) -> tuple[float, float]:
    n = math.hypot(vx, vy)
    if n <= limit or n == 0.0:
        return vx, vy
    return vx * limit / n, vy * limit / n


class _Derivative:
    """Backward difference through a first-order low-pass (time constant ``tau``)."""

    def __init__(self, tau_s: float) -> None:
        self.tau = tau_s
        self.prev: float | None = None
        self.value = 0.0

    def reset(self) -> None:
        self.prev = None
        self.value = 0.0

    def update(self, x: float, dt: float) -> float:
        if self.prev is None or dt <= 0.0:
            self.prev = x
            return self.value
        raw = (x - self.prev) / dt
        self.prev = x
        a = dt / (self.tau + dt) if self.tau > 0.0 else 1.0
        self.value += a * (raw - self.value)
        return self.value


class MidLevelController:
    """Fig. 11: ``step(now, ref, x/y/v, yaw) -> MidLevelOutput`` with PCMD fractions in [-1, 1]."""

    def __init__(
        self,
        params: MidLevelParams,
        limits: KinematicLimits,
        map_x: FrictionMap,
        map_y: FrictionMap,
        lags_s: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.params = params
        self.lags_s = lags_s  # per body axis: first-order lag of the LTI block (for the feed-forward)
        self.limits = limits
        if params.use_map_inverse:
            self.map_x, self.map_y = map_x, map_y
        else:
            # Linear stand-in with the slope at the origin over the same command range (CVG's "NLF off").
            sx, sy = map_x.slope_at_zero(), map_y.slope_at_zero()
            self.map_x = FrictionMap([-1.0, 1.0], [-sx, sx])
            self.map_y = FrictionMap([-1.0, 1.0], [-sy, sy])
        self._gain = (1.0, 1.0)
        self._lag_scale = (1.0, 1.0)
        self._gain_maps: tuple[SpeedGainMap | None, SpeedGainMap | None] = (None, None)
        self._pos_gains = (params.pos_kp, params.pos_kd, params.cross_speed_max_mps)
        self._d_pos = (_Derivative(params.derivative_tau_s), _Derivative(params.derivative_tau_s))
        self._d_spd = (_Derivative(params.derivative_tau_s), _Derivative(params.derivative_tau_s))
        self.reset()

    def set_plant(
        self,
        gains: tuple[float, float],
        lag_scales: tuple[float, float] = (1.0, 1.0),
        gain_maps: tuple[SpeedGainMap | None, SpeedGainMap | None] = (None, None),
    ) -> None:
        """The plant's identified gain relative to the design model, per body axis (online
        identification, :mod:`groundstation.control.adaptation`): the inverse map asks the map for
        ``u / gain``; and its time constant per the design's: the acceleration feed-forward
        ``u += gain * T * a`` uses ``T`` times it. ``(1, 1)``: as designed. An axis with a
        (non-neutral) ``gain_maps`` entry uses it instead of its scalar gain: the inverse map asks
        for the design speed whose plant answer is the demand."""
        if not min(gains) > 0.0:
            raise ValueError(f"gains: got {gains!r}, expected positive gains")
        if not min(lag_scales) > 0.0:
            raise ValueError(f"lag_scales: got {lag_scales!r}, expected positive scales")
        self._gain = gains
        self._lag_scale = lag_scales
        self._gain_maps = (
            None if gain_maps[0] is None or gain_maps[0].neutral else gain_maps[0],
            None if gain_maps[1] is None or gain_maps[1].neutral else gain_maps[1],
        )

    def set_map(self, axis: int, fmap: FrictionMap) -> None:
        """The static map the inverse uses on ``axis`` (0: x, 1: y), e.g. one identified in flight."""
        if not self.params.use_map_inverse:
            s = fmap.slope_at_zero()
            fmap = FrictionMap([-1.0, 1.0], [-s, s])
        if axis == 0:
            self.map_x = fmap
        else:
            self.map_y = fmap

    def _command(self, fmap: FrictionMap, speed: float, gain: float) -> tuple[float, float]:
        """PCMD fraction for the steady plant speed ``speed`` and the speed it is clipped to."""
        lo, hi = fmap.speed_range
        f = self.params.linear_fraction
        ext = self.params.saturation_extension
        want = speed / gain
        if gain < 1.0:
            # A plant weaker than the map still has authority beyond the map's edge (it may not
            # fold back there): continue along the edge slope up to the full command.
            ext = max(ext, 1.0)
        got = max(lo * f, min(hi * f, want))
        edge = fmap.inverse(got)
        u = edge + ext * fmap.beyond(want - got)
        clipped = max(-1.0, min(1.0, u))
        if u != edge:
            # The part of the excess the (clipped) extension reaches.
            got += (want - got) * (clipped - edge) / (u - edge)
        return clipped, speed if got == want else got * gain

    def set_slow_plant(self, slow: bool) -> None:
        """Fly the position loop with the ``slow_*`` gains (a plant identified slower than the
        design) or the profile's."""
        prm = self.params

        def pick(base: float, slow_value: float | None) -> float:
            return slow_value if slow and slow_value is not None else base

        self._pos_gains = (
            pick(prm.pos_kp, prm.slow_pos_kp),
            pick(prm.pos_kd, prm.slow_pos_kd),
            pick(prm.cross_speed_max_mps, prm.slow_cross_speed_max_mps),
        )

    def _axis_gain(self, i: int, speed: float) -> float:
        """The gain the inverse map divides the demand by: the gain map's at that demand, else
        the scalar's."""
        gmap = self._gain_maps[i]
        if gmap is None:
            return self._gain[i]
        if speed == 0.0:
            return gmap.gains[0]
        return speed / gmap.design_speed(speed)

    def reset(self) -> None:
        self._last_now: float | None = None
        self._i_pos = [0.0, 0.0]
        self._i_hover = [0.0, 0.0]
        self._i_spd = [0.0, 0.0]
        self._cmd = (0.0, 0.0)
        for d in (*self._d_pos, *self._d_spd):
            d.reset()

    def step(
        self,
        now: float,
        dx_m: float,
        dy_m: float,
        vx_ff_mps: float,
        vy_ff_mps: float,
        along: Point | None,
        vx_mps: float,
        vy_mps: float,
        yaw_rad: float,
        ax_ff_mps2: float = 0.0,
        ay_ff_mps2: float = 0.0,
        disturbance_b: tuple[float, float] = (0.0, 0.0),
    ) -> MidLevelOutput:
        """``disturbance_b``: the steady speed (body axes, m/s of LTI input) the filter's wind
        states add to the commanded one; the speed loop subtracts it (``wind_ff_gain``)."""
        prm = self.params
        dt = 0.0 if self._last_now is None else max(0.0, now - self._last_now)
        self._last_now = now
        # --- position loop (world) ---
        err = (dx_m, dy_m)
        corr = [0.0, 0.0]
        pos_kp, pos_kd, cross_max = self._pos_gains
        for i in range(2):
            de = self._d_pos[i].update(err[i], dt)
            corr[i] = pos_kp * err[i] + pos_kd * de + prm.pos_ki * self._i_pos[i]
        if along is None:
            if prm.hover_pos_ki > 0.0 and dt > 0.0 and math.hypot(*err) <= prm.hover_integral_zone_m:
                lim = prm.hover_integral_max_mps / prm.hover_pos_ki
                for i in range(2):
                    self._i_hover[i] = max(-lim, min(lim, self._i_hover[i] + err[i] * dt))
            corr = [corr[i] + prm.hover_pos_ki * self._i_hover[i] for i in range(2)]
            cx, cy = _norm_limit(corr[0], corr[1], prm.hover_speed_max_mps)
            fx, fy = 0.0, 0.0
        else:
            self._i_hover = [0.0, 0.0]
            # Keep the correction across the track (the error is orthogonal by construction,
            # the derivative need not be) and limit it; the feed-forward carries the along part.
            along_c = corr[0] * along[0] + corr[1] * along[1]
            px, py = corr[0] - along_c * along[0], corr[1] - along_c * along[1]
            cx, cy = _norm_limit(px, py, cross_max)
            fx, fy = vx_ff_mps, vy_ff_mps
        vrx = fx + cx
        vry = fy + cy
        # Only achievable speeds: the per-axis box limits.
        vmx = self.limits.vx_max_mps * prm.speed_fraction_of_limits
        vmy = self.limits.vy_max_mps * prm.speed_fraction_of_limits
        vrx = max(-vmx, min(vmx, vrx))
        vry = max(-vmy, min(vmy, vry))
        pos_sat = (vrx, vry) != (fx + cx, fy + cy)
        if prm.pos_ki > 0.0 and dt > 0.0:
            for i in range(2):
                # Conditional integration: not while the speed reference is clipped.
                if not pos_sat:
                    self._i_pos[i] += err[i] * dt
                    lim = prm.pos_integral_max_mps / prm.pos_ki
                    self._i_pos[i] = max(-lim, min(lim, self._i_pos[i]))
        # --- speed loop, in the body axes (the identified dynamics are per body axis) ---
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        vref_b = (c * vrx + s * vry, -s * vrx + c * vry)
        v_b = (c * vx_mps + s * vy_mps, -s * vx_mps + c * vy_mps)
        gains = (prm.speed_x, prm.speed_y)
        a_b = (c * ax_ff_mps2 + s * ay_ff_mps2, -s * ax_ff_mps2 + c * ay_ff_mps2)
        verr = (vref_b[0] - v_b[0], vref_b[1] - v_b[1])
        u_b = [0.0, 0.0]
        for i in range(2):
            g = gains[i]
            dv = self._d_spd[i].update(verr[i], dt)
            # A first-order lag T needs u = v + T dv/dt to follow the planned speed change.
            ff = prm.accel_ff_gain * self.lags_s[i] * self._lag_scale[i] * a_b[i]
            kp = g.kp
            if self._lag_scale[i] != 1.0:
                # A plant identified s times slower: (1 + kp) s keeps the loop's bandwidth.
                kp += prm.lag_kp_compensation * (1.0 + kp) * (self._lag_scale[i] - 1.0)
            u_b[i] = vref_b[i] + ff + kp * verr[i] + g.ki * self._i_spd[i] + g.kd * dv
            u_b[i] -= prm.wind_ff_gain * disturbance_b[i]
        ubx, uby = u_b
        # --- map inverse on the monotonic, most linear part (scaled by the identified gain) ---
        if self._gain == (1.0, 1.0) and prm.saturation_extension == 0.0 and self._gain_maps == (None, None):
            lo_x, hi_x = self.map_x.speed_range
            lo_y, hi_y = self.map_y.speed_range
            f = prm.linear_fraction
            ubx_c = max(lo_x * f, min(hi_x * f, ubx))
            uby_c = max(lo_y * f, min(hi_y * f, uby))
            pitch = max(-1.0, min(1.0, self.map_x.inverse(ubx_c)))
            roll = max(-1.0, min(1.0, self.map_y.inverse(uby_c)))
        else:
            pitch, ubx_c = self._command(self.map_x, ubx, self._axis_gain(0, ubx))
            roll, uby_c = self._command(self.map_y, uby, self._axis_gain(1, uby))
        norm = math.hypot(pitch, roll)
        tilt_sat = norm > 1.0
        if tilt_sat:
            pitch, roll = pitch / norm, roll / norm
        saturated = tilt_sat or ubx_c != ubx or uby_c != uby
        # Conditional integration anti-windup: integrate unless saturated and the error pushes
        # further into the saturation.
        if dt > 0.0:
            for i, (u_raw, u_clip) in enumerate(((ubx, ubx_c), (uby, uby_c))):
                g = gains[i]
                if g.ki <= 0.0:
                    continue
                sat = u_clip != u_raw or tilt_sat
                if sat and verr[i] * u_raw > 0.0:
                    continue
                lim = g.integral_max_mps / g.ki
                self._i_spd[i] = max(-lim, min(lim, self._i_spd[i] + verr[i] * dt))
        # --- optional command low-pass ---
        if prm.command_tau_s > 0.0 and dt > 0.0:
            a = 1.0 - math.exp(-dt / prm.command_tau_s)
            pitch = self._cmd[0] + a * (pitch - self._cmd[0])
            roll = self._cmd[1] + a * (roll - self._cmd[1])
        pitch = max(-1.0, min(1.0, pitch))
        roll = max(-1.0, min(1.0, roll))
        self._cmd = (pitch, roll)
        result: MidLevelOutput = object.__new__(MidLevelOutput)  # MidLevelOutput(...) without __init__
        result.__dict__.update(
            pitch=pitch, roll=roll, vx_ref_mps=vrx, vy_ref_mps=vry, ux_ss_mps=ubx_c, uy_ss_mps=uby_c,
            saturated=saturated,
        )  # fmt: skip
        return result
