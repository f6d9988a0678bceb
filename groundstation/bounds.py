"""The physical limit: the minimum route time under per-axis kinematic limits.

Plant abstraction (shared/reference/cea-benchmark.md 4.2): per world axis a double integrator with
box limits |v| <= v_max and |a| <= a_max (the benchmark flies at fixed yaw, x driven by pitch and y by
roll). The route must pass within the checkpoint radius of every checkpoint in order, relaxed to the
circumscribed square so the problem stays linear; any real controller on any plant with those limits
is slower, so this is a lower bound. Start at rest at the first checkpoint; final speed free (the
competition stops the clock on entering the last circle) or zero.

With the number of steps N, the step dt and the step at which each checkpoint is visited fixed,
feasibility is a pair of independent linear programs (one per axis, variables = accelerations). The
minimum dt for a visit split is found by bisection, and a coordinate search over the split minimises
the total time N*dt.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog


@dataclasses.dataclass(frozen=True)
class AxisLimits:
    v_max_mps: float
    a_max_mps2: float

    def __post_init__(self) -> None:
        if not (self.v_max_mps > 0 and self.a_max_mps2 > 0):
            raise ValueError("v_max_mps and a_max_mps2 must be positive")


@dataclasses.dataclass(frozen=True)
class RouteBound:
    time_s: float
    path_length_m: float
    visit_times_s: tuple[float, ...]
    steps: int

    @property
    def v_mean_mps(self) -> float:
        return self.path_length_m / self.time_s


def path_length(points: Sequence[tuple[float, float]]) -> float:
    return float(sum(math.dist(a, b) for a, b in itertools.pairwise(points)))


class _AxisLp:
    """Feasibility of one axis for a given step count, visit steps and dt."""

    def __init__(self, steps: int, limits: AxisLimits, stop_at_end: bool) -> None:
        self.steps = steps
        self.limits = limits
        self.stop_at_end = stop_at_end
        k = np.arange(steps + 1)[:, None]
        j = np.arange(steps)[None, :]
        # v_k = dt * sum_{j<k} a_j ; p_k = p_0 + dt^2 * sum_{j<k} (k - j - 1/2) a_j
        self._vel = (j < k).astype(float)
        self._pos = np.where(j < k, k - j - 0.5, 0.0)

    def feasible(
        self, dt: float, start: float, targets: Sequence[float], visit_steps: Sequence[int], radius: float
    ) -> bool:
        lim = self.limits
        rows: list[NDArray[np.float64]] = []
        rhs: list[float] = []
        vel = self._vel[1:] * dt
        # |v_k| <= v_max for every k
        rows.extend([vel, -vel])
        rhs.extend([lim.v_max_mps] * (2 * self.steps))
        for target, step in zip(targets, visit_steps, strict=True):
            pos = self._pos[step] * dt * dt
            rows.extend([pos[None, :], -pos[None, :]])
            rhs.extend([target + radius - start, -(target - radius - start)])
        a_ub = np.vstack(rows)
        b_ub = np.asarray(rhs)
        a_eq = self._vel[self.steps][None, :] * dt if self.stop_at_end else None
        b_eq = np.zeros(1) if self.stop_at_end else None
        result = linprog(
            c=np.zeros(self.steps),
            A_ub=a_ub,
            b_ub=b_ub,
            A_eq=a_eq,
            b_eq=b_eq,
            bounds=[(-lim.a_max_mps2, lim.a_max_mps2)] * self.steps,
            method="highs",
        )
        return bool(result.status == 0)


def minimum_route_time(
    route: Sequence[tuple[float, float]],
    *,
    radius_m: float,
    x_limits: AxisLimits,
    y_limits: AxisLimits,
    stop_at_end: bool = False,
    steps: int = 120,
    search_rounds: int = 6,
    on_round: Callable[[int], None] | None = None,
) -> RouteBound:
    """Lower bound on the time to fly ``route`` (first point = start, at rest).

    ``on_round(i)`` is called after the initial split (i = 0) and after each search round (progress)."""
    if len(route) < 2:
        raise ValueError("a route needs at least two points")
    if steps < 2 * (len(route) - 1):
        raise ValueError("steps must allow at least two steps per segment")
    start = route[0]
    targets = route[1:]
    lengths = [math.dist(a, b) for a, b in itertools.pairwise(route)]
    total = sum(lengths)
    lp_x = _AxisLp(steps, x_limits, stop_at_end)
    lp_y = _AxisLp(steps, y_limits, stop_at_end)
    xs = [p[0] for p in targets]
    ys = [p[1] for p in targets]

    def feasible(dt: float, visits: Sequence[int]) -> bool:
        return lp_x.feasible(dt, start[0], xs, visits, radius_m) and lp_y.feasible(
            dt, start[1], ys, visits, radius_m
        )

    # Generous upper bound on dt: every segment at a tenth of the slower axis' speed limit.
    slow = min(x_limits.v_max_mps, y_limits.v_max_mps)
    dt_hi_default = 10.0 * total / slow / steps + 1.0

    def min_dt(visits: Sequence[int], upper: float) -> float:
        lo, hi = 0.0, upper
        if not feasible(hi, visits):
            return math.inf
        for _ in range(18):
            mid = 0.5 * (lo + hi)
            if feasible(mid, visits):
                hi = mid
            else:
                lo = mid
        return hi

    # Initial split proportional to segment length.
    cumulative = np.cumsum(lengths) / total
    visits = [
        max(i + 1, min(steps - (len(targets) - 1 - i), round(c * steps))) for i, c in enumerate(cumulative)
    ]
    visits[-1] = steps
    best_dt = min_dt(visits, dt_hi_default)
    if on_round is not None:
        on_round(0)
    for round_index in range(search_rounds):
        shift = max(1, steps // (10 * (round_index + 1)))
        improved = True
        while improved:
            improved = False
            for i in range(len(visits) - 1):  # the last visit is pinned to the final step
                for delta in (-shift, shift):
                    candidate = list(visits)
                    candidate[i] += delta
                    lower = candidate[i - 1] + 1 if i > 0 else 1
                    if not (lower <= candidate[i] < candidate[i + 1]):
                        continue
                    dt = min_dt(candidate, best_dt)
                    if dt < best_dt - 1e-9:
                        best_dt, visits, improved = dt, candidate, True
        if on_round is not None:
            on_round(round_index + 1)
    return RouteBound(
        time_s=best_dt * steps,
        path_length_m=total,
        visit_times_s=tuple(v * best_dt for v in visits),
        steps=steps,
    )


def plant_limits(params: object, duration_s: float = 6.0, dt: float = 0.005) -> tuple[AxisLimits, AxisLimits]:
    """The plant's own (x, y) limits from its identified simplified model: top speed = the largest
    steady speed of its map, top acceleration = the peak of dv/dt after the strongest command step
    from rest (the rate the plant reaches, not the planner's assumption).

    ``params`` is a :class:`sim_backend.models.simplified.SimplifiedParams`.
    """
    from sim_backend.models.simplified import SimplifiedParams, simulate_open_loop

    if not isinstance(params, SimplifiedParams):
        raise TypeError("params: expected SimplifiedParams")
    t = np.arange(0.0, duration_s, dt)
    out: list[AxisLimits] = []
    for axis_name in ("x", "y"):
        axis = getattr(params, axis_name)
        speeds = np.abs(np.asarray(axis.map_speed_mps, dtype=float))
        k = int(np.argmax(speeds))
        u = np.full_like(t, float(axis.map_command[k]))
        zero = np.zeros_like(t)
        pitch, roll = (u, zero) if axis_name == "x" else (zero, u)
        vx, vy, _, _ = simulate_open_loop(params, t, pitch, roll)
        v = np.abs(vx if axis_name == "x" else vy)
        a = float(np.max(np.abs(np.diff(v)) / dt))
        out.append(AxisLimits(float(speeds[k] * axis.K), a))
    return out[0], out[1]


def physical_plant_limits(
    params: object, vehicle: object, duration_s: float = 8.0, dt: float = 0.005, altitude_m: float = 1.0
) -> tuple[AxisLimits, AxisLimits]:
    """The physical model's own (x, y) limits, measured as :func:`plant_limits` measures a simplified
    model's: a full-tilt command step from hover, top speed = the largest speed reached within
    ``duration_s``, top acceleration = the peak of dv/dt over the 200 Hz steps.

    ``params`` is a :class:`sim_backend.models.physical.PhysicalParams`, ``vehicle`` the
    :class:`sim_backend.models.common.VehicleLimits` the mission configures (its tilt limit sets the
    reach). Deterministic: the model's noise drives its sensors, not its motion.
    """
    from sim_backend.models.common import VehicleInput, VehicleLimits
    from sim_backend.models.physical import PhysicalModel, PhysicalParams

    if not isinstance(params, PhysicalParams):
        raise TypeError("params: expected PhysicalParams")
    if not isinstance(vehicle, VehicleLimits):
        raise TypeError("vehicle: expected VehicleLimits")
    steps = round(duration_s / dt)
    out: list[AxisLimits] = []
    for axis_name in ("x", "y"):
        model = PhysicalModel(params, vehicle)
        model.reset(z_m=altitude_m)
        cmd = VehicleInput(pitch=-1.0) if axis_name == "x" else VehicleInput(roll=1.0)
        speeds = [0.0]
        for _ in range(steps):
            model.step(dt, cmd)
            truth = model.truth()
            speeds.append(abs(truth.vx_mps if axis_name == "x" else truth.vy_mps))
        v = np.asarray(speeds)
        out.append(AxisLimits(float(np.max(v)), float(np.max(np.abs(np.diff(v))) / dt)))
    return out[0], out[1]
