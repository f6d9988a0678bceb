"""Speed planner along the route (seed paper 4.1 step 1; cea-benchmark 2.2).

The planned speed ``v_plan(s)`` on a straight is the lowest of

* the direction-dependent cruise limit: the box limits ``|vx| <= vx_max``, ``|vy| <= vy_max`` along
  the segment direction ``u`` allow ``min(vx_max/|ux|, vy_max/|uy|)``, times ``speed_fraction``
  (< 1: the position loop keeps a speed margin, as the paper says);
* the braking curve to the end of the straight: the highest speed ``v`` from which braking at ``a``
  (the direction-dependent acceleration limit times ``accel_fraction``) reaches ``v_end`` within
  the remaining distance less ``lag * v``, so braking starts ``lag`` seconds early to absorb the
  speed loop's lag (CVG's ``speed_tr``). The lag uses the plan's own speed, not the measured one:
  a measured-speed term makes the plan rise again as the drone slows, a non-monotonic reference;
* the acceleration ramp from the start of the straight, ``sqrt(v_start^2 + 2 a (s - s_start))``, so
  the speed loop is only asked for achievable speeds (a function of position: a lagging drone just
  sees a lower reference, never a runaway one).

``v_end`` of a straight is the speed its corner is flown at: ``sqrt(R a_turn)`` on an arc (Eq. 4),
the pivot speed at a sharp corner flown through the checkpoint itself, ``end_speed_mps`` at the last
checkpoint. A backward pass over the route lowers each corner speed so that every later straight can
still brake for its own corner; so the plan looks ahead over all the following checkpoints.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from groundstation.control.geometry import Point, Route
from groundstation.mission import KinematicLimits

_Table = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    speed_fraction: float = 0.8
    accel_fraction: float = 0.8
    turn_accel_fraction: float = 0.8  # of min(ax_max, ay_max): the arc's direction sweeps both axes
    min_arc_radius_m: float = 0.03  # below this a corner is a pivot through the checkpoint
    min_turn_speed_mps: float = 0.1
    pivot_speed_mps: float = 0.15
    start_speed_mps: float = 0.3  # floor of the acceleration ramp, so a drone at rest gets going
    end_speed_mps: float = 0.0  # planned speed at the last checkpoint
    speed_lag_s: float = 0.3
    # Use the design model's drive limits: along an axis with lag time constant T and reachable
    # steady speed u_max the speed can grow at most at (u_max - v)/T and fall at (u_max + v)/T.
    model_accel: bool = True
    model_accel_fraction: float = 0.8
    # What the plant can do now (issue 11), applied on top of the precomputed plan at run time:
    # * a steady wind w shifts the steady speed each body axis must command to ``v u - w``; the
    #   along-track speed is capped so that stays within the drive's reach (the larger of the
    #   design model's and the box limit) less ``wind_reserve`` times the wind;
    # * the planned speed is scaled by ``1 / (1 + error_slowdown_per_m * max(0, e - deadband))``
    #   with ``e`` the (low-passed) distance to the path, and by the same form in the link delay
    #   beyond ``delay_deadband_s``; never below ``min_speed_scale``.
    wind_reserve: float = 0.3
    error_slowdown_per_m: float = 4.0
    error_deadband_m: float = 0.08
    error_tau_s: float = 0.3
    delay_slowdown_per_s: float = 2.0
    delay_deadband_s: float = 0.06
    min_speed_scale: float = 0.4

    def __post_init__(self) -> None:
        for name in ("speed_fraction", "accel_fraction", "turn_accel_fraction", "model_accel_fraction"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name}: got {value!r}, expected a fraction in (0, 1]")
        for name in ("min_arc_radius_m", "min_turn_speed_mps", "pivot_speed_mps", "start_speed_mps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        for name in ("wind_reserve", "min_speed_scale"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name}: got {value!r}, expected a fraction in (0, 1]")
        for name in (
            "end_speed_mps",
            "speed_lag_s",
            "error_slowdown_per_m",
            "error_deadband_m",
            "error_tau_s",
            "delay_slowdown_per_s",
            "delay_deadband_s",
        ):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a number >= 0")


def direction_limits(u: Point, limits: KinematicLimits) -> tuple[float, float]:
    """Speed and acceleration allowed along unit direction ``u`` by the per-axis box limits."""
    ux, uy = abs(u[0]), abs(u[1])
    v = min(
        limits.vx_max_mps / ux if ux > 1e-12 else math.inf,
        limits.vy_max_mps / uy if uy > 1e-12 else math.inf,
    )
    a = min(
        limits.ax_max_mps2 / ux if ux > 1e-12 else math.inf,
        limits.ay_max_mps2 / uy if uy > 1e-12 else math.inf,
    )
    return v, a


@dataclasses.dataclass(frozen=True)
class AxisDrive:
    """What the design model can do along one body axis: lag time constant and top steady speed."""

    lag_s: float
    speed_max_mps: float

    def __post_init__(self) -> None:
        if not self.lag_s > 0.0:
            raise ValueError(f"lag_s: got {self.lag_s!r}, expected a positive number")
        if not self.speed_max_mps > 0.0:
            raise ValueError(f"speed_max_mps: got {self.speed_max_mps!r}, expected a positive number")


def model_accel_limits(
    u: Point, speed_mps: float, drives: tuple[AxisDrive, AxisDrive]
) -> tuple[float, float]:
    """(accelerate, brake) limits along ``u`` at ``speed_mps`` from the first-order drive model."""
    acc = math.inf
    brk = math.inf
    for comp, drive in zip(u, drives, strict=True):
        c = abs(comp)
        if c < 1e-12:
            continue
        v_axis = speed_mps * c
        acc = min(acc, max(0.0, drive.speed_max_mps - v_axis) / (drive.lag_s * c))
        brk = min(brk, (drive.speed_max_mps + v_axis) / (drive.lag_s * c))
    return acc, brk


def wind_speed_cap(
    u: Point,
    wind_body: Point,
    reach_mps: Point,
    reserve: float,
) -> float:
    """Highest ground speed along unit ``u`` (body axes) whose steady command ``v u_i - w_i`` stays
    within each axis' reach ``reach_mps`` less ``reserve * |w_i|`` (authority kept for the position
    loop and the gusts) with the wind ``wind_body``. Without wind it is the reach itself."""
    cap = math.inf
    for comp, w, reach in zip(u, wind_body, reach_mps, strict=True):
        if abs(comp) < 1e-9:
            continue
        # v u_i in [w_i - r, w_i + r], v >= 0, r = reach - reserve |w_i|
        cap = min(cap, (reach - reserve * abs(w) + math.copysign(1.0, comp) * w) / abs(comp))
    return max(cap, 0.0)


def slowdown_scale(params: PlannerParams, error_m: float, delay_s: float) -> float:
    """The run-time speed scale for a tracking error and a link delay (PlannerParams)."""
    e = max(0.0, error_m - params.error_deadband_m)
    d = max(0.0, delay_s - params.delay_deadband_s)
    scale = 1.0 / ((1.0 + params.error_slowdown_per_m * e) * (1.0 + params.delay_slowdown_per_s * d))
    return max(params.min_speed_scale, min(1.0, scale))


@dataclasses.dataclass(frozen=True)
class SegmentPlan:
    index: int
    v_cap_mps: float  # cruise limit along the segment (with the margin)
    accel_mps2: float  # acceleration/braking used along the segment (with the margin)
    s_start_m: float  # along-track coordinate where the straight begins (after the previous turn)
    s_end_m: float  # where it ends (turn entry, or the checkpoint for a pivot / the last one)
    v_start_mps: float
    v_end_mps: float


class SpeedPlan:
    """The plan of one route: corner speeds (after the backward pass) and ``v_plan(s)`` per segment."""

    def __init__(
        self,
        route: Route,
        limits: KinematicLimits,
        params: PlannerParams,
        drives: tuple[AxisDrive, AxisDrive] | None = None,
    ) -> None:
        self.route = route
        self.drives = drives if params.model_accel else None
        self.limits = limits
        self.params = params
        n_seg = len(route.segments)
        caps: list[float] = []
        accels: list[float] = []
        for seg in route.segments:
            v, a = direction_limits(seg.u, limits)
            caps.append(v * params.speed_fraction)
            accels.append(a * params.accel_fraction)
        a_turn = params.turn_accel_fraction * min(limits.ax_max_mps2, limits.ay_max_mps2)
        # Corner modes and raw corner speeds: checkpoint k joins segment k-1 and k.
        self.pivot: list[bool] = [False] * (n_seg + 1)
        corner_speed: list[float] = [0.0] * (n_seg + 1)
        for k in range(1, n_seg):
            corner = route.corners[k]
            cap = min(caps[k - 1], caps[k])
            if corner is None:
                corner_speed[k] = cap  # collinear checkpoint: no slow-down needed
            elif corner.radius_m < params.min_arc_radius_m:
                self.pivot[k] = True
                corner_speed[k] = min(params.pivot_speed_mps, cap)
            else:
                v_arc = max(math.sqrt(corner.radius_m * a_turn), params.min_turn_speed_mps)
                corner_speed[k] = min(v_arc, cap)
        corner_speed[0] = 0.0
        corner_speed[n_seg] = min(params.end_speed_mps, caps[-1])
        s_start = [route.straight_start_m(i) if not self.pivot[i] else 0.0 for i in range(n_seg)]
        s_end = [
            route.straight_end_m(i) if not self.pivot[i + 1] else route.segments[i].length_m
            for i in range(n_seg)
        ]
        # Backward pass: a corner may not be flown faster than the next straight can brake from.
        self._brake_tables: list[tuple[_Table, _Table]] = [(np.zeros(1), np.zeros(1))] * n_seg
        for k in range(n_seg - 1, -1, -1):
            room = max(0.0, s_end[k] - s_start[k])
            table = self._curve(k, corner_speed[k + 1], caps[k], accels[k], room, braking=True)
            self._brake_tables[k] = table
            if k > 0:
                corner_speed[k] = min(corner_speed[k], float(np.interp(room, *table)))
        self._ramp_tables: list[tuple[_Table, _Table]] = []
        for k in range(n_seg):
            room = max(0.0, s_end[k] - s_start[k])
            v0 = max(corner_speed[k], params.start_speed_mps)
            self._ramp_tables.append(self._curve(k, v0, caps[k], accels[k], room, braking=False))
        self.corner_speed_mps: tuple[float, ...] = tuple(corner_speed)
        self.segments: tuple[SegmentPlan, ...] = tuple(
            SegmentPlan(
                index=i,
                v_cap_mps=caps[i],
                accel_mps2=accels[i],
                s_start_m=s_start[i],
                s_end_m=s_end[i],
                v_start_mps=corner_speed[i],
                v_end_mps=corner_speed[i + 1],
            )
            for i in range(n_seg)
        )

    def _curve(
        self, k: int, v0: float, cap: float, accel: float, room: float, braking: bool
    ) -> tuple[_Table, _Table]:
        """Speed reachable after distance ``x`` (0..room): from ``v0`` accelerating (ramp) or,
        read backwards, the highest speed that can still brake to ``v0`` (braking)."""
        u = self.route.segments[k].u
        xs = [0.0]
        vs = [min(v0, cap)]
        step = 0.02
        x, v = 0.0, vs[0]
        # Integrate v dv/dx = a(v); the table reaches past ``room`` so interpolation never clips short.
        while x < room + step:
            a = accel
            if self.drives is not None:
                acc, brk = model_accel_limits(u, v, self.drives)
                a = min(a, self.params.model_accel_fraction * (brk if braking else acc))
            v_next = min(cap, math.sqrt(v * v + 2.0 * max(a, 0.0) * step))
            # Braking (read backwards): each speed increment also needs lag * dv more room.
            x += step + (self.params.speed_lag_s * (v_next - v) if braking else 0.0)
            v = v_next
            xs.append(x)
            vs.append(v)
            if v >= cap:
                break
        xs.append(max(room, x) + 1e6)  # beyond: flat at the last value
        vs.append(vs[-1])
        # Arrays: np.interp would convert ~150 knots from a list on every call (issue 17).
        return np.array(xs), np.array(vs)

    def turn_speed(self, corner_index: int) -> float:
        """The speed an arc corner (or a pivot) is flown at."""
        return self.corner_speed_mps[corner_index]

    def is_pivot(self, corner_index: int) -> bool:
        return self.pivot[corner_index]

    def planned_speed(self, seg_index: int, s_m: float) -> float:
        """``v_plan(s)`` on segment ``seg_index`` at along-track ``s_m`` (a function of position only)."""
        plan = self.segments[seg_index]
        remaining = max(0.0, plan.s_end_m - s_m)
        brake = float(np.interp(remaining, *self._brake_tables[seg_index]))
        ramp = float(np.interp(max(0.0, s_m - plan.s_start_m), *self._ramp_tables[seg_index]))
        return min(plan.v_cap_mps, brake, ramp)

    def planned_accel(self, seg_index: int, s_m: float, along_speed_mps: float, ds_m: float = 0.02) -> float:
        """dv/dt that following ``v_plan(s)`` asks for at the drone's actual along-track speed.

        ``dv/dt = dv_plan/ds * ds/dt``: a drone slower than the plan is asked for less, so the
        acceleration feed-forward never brakes a drone that is already below the planned speed.
        """
        v0 = self.planned_speed(seg_index, s_m - 0.5 * ds_m)
        v1 = self.planned_speed(seg_index, s_m + 0.5 * ds_m)
        return max(along_speed_mps, 0.0) * (v1 - v0) / ds_m

    def nominal_time_s(self, step_m: float = 0.01) -> float:
        """Time to fly the plan exactly (straights plus arcs, no lag): a check on the profile."""
        total = 0.0
        for i, plan in enumerate(self.segments):
            s = plan.s_start_m
            while s < plan.s_end_m:
                ds = min(step_m, plan.s_end_m - s)
                v = max(self.planned_speed(i, s + 0.5 * ds), 1e-3)
                total += ds / v
                s += ds
            corner = self.route.corners[i + 1]
            if corner is not None and not self.pivot[i + 1]:
                total += corner.arc_length_m / max(self.corner_speed_mps[i + 1], 1e-3)
        return total
