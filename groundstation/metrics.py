"""Competition metrics of the CEA 2012 benchmark: route-tracking indices and the GPP score.

Definitions follow the organisers' scripts as summarised in ``shared/reference/cea-benchmark.md``
§1.3–1.4:

* the route starts at ``(0, 0)`` (prepended to the waypoints);
* for every logged sample, the reference line is the infinite line through the previous and the
  current target; the line switches when the logged target changes;
* ``d_mean`` is the plain mean over the samples (they are uniformly spaced, 0.06 s in the kit),
  ``d_max`` the maximum, the route time the elapsed time of the last sample;
* the kit's point-to-line distance returns the *signed* value ``x - x1`` for vertical lines
  (``dx == 0``); ``quirk=True`` reproduces it, the default uses the true (absolute) distance;
* GPP (Global Physical Programming, linear, "one-vs-others" offsets) combines the indices with a
  preference matrix of six zone edges per objective.

``v_mean = path_length / route_time`` with ``path_length`` the length of the *route* (as the paper's
v̄ = 56.92 m / T); the distance actually flown is reported separately as ``flown_length_m``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

ZONE_NAMES: tuple[str, ...] = ("HD", "D", "T", "U", "HU")
"""Highly desirable, desirable, tolerable, undesirable, highly undesirable."""
ZONE_BEYOND = "OUT"
"""Beyond the last edge ("fuera de toda consideración" in the kit)."""

CEA_ORIGINAL_ROUTE: tuple[tuple[float, float], ...] = (
    (12.0, 0.0),
    (12.0, 5.0),
    (7.0, -5.0),
    (-1.0, 4.0),
    (-6.0, -5.0),
    (-2.0, 0.0),
)
"""The benchmark's "trayecto original" (56.92 m with the start at the origin)."""
CEA_RADIUS_M = 0.1
"""The kit's ``radio``: a waypoint counts as reached inside this circle."""
CEA_VEL_MAX_MPS = 3.0
"""The kit's assumed top speed: ``taux = L / 3``."""

PreferenceRow = tuple[float, float, float, float, float, float]
PreferenceMatrix = tuple[PreferenceRow, ...]

Point = tuple[float, float]


def distance_to_line(point: Point, a: Point, b: Point, signed_vertical_quirk: bool = False) -> float:
    """Distance from ``point`` to the infinite line through ``a`` and ``b``.

    With ``signed_vertical_quirk`` a vertical line (``b.x == a.x`` exactly, as the kit tests it)
    gives the signed ``point.x - a.x``, as the kit's ``distanciaARecta`` does. Without it, a
    degenerate line (``a == b``) gives the distance to the point.
    """
    px, py = point
    ax, ay = a
    bx, by = b
    dx = bx - ax
    dy = by - ay
    if signed_vertical_quirk and dx == 0.0:
        return px - ax
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return math.hypot(px - ax, py - ay)
    # |cross(b - a, p - a)| / |b - a|: the same value as the kit's slope-intercept form.
    return abs(dx * (py - ay) - dy * (px - ax)) / norm


def route_length(route: Sequence[Point], start: Point = (0.0, 0.0)) -> float:
    """Length of the polyline ``start -> route[0] -> ... -> route[-1]``."""
    total = 0.0
    prev = start
    for p in route:
        total += math.hypot(p[0] - prev[0], p[1] - prev[1])
        prev = p
    return total


# --- GPP -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GppScore:
    """A GPP evaluation: the total, each objective's contribution and its zone name."""

    total: float
    contributions: tuple[float, ...]
    zones: tuple[str, ...]


def gpp_offsets(n: int) -> tuple[float, ...]:
    """The six zone offsets ``[0, 1/n², 1, n², n⁴, n⁶]·100/(n²(n+1))`` for ``n`` objectives."""
    if n < 1:
        raise ValueError(f"n: need at least one objective, got {n}")
    scale = 100.0 / (n * n * (n + 1))
    return tuple(v * scale for v in (0.0, 1.0 / n**2, 1.0, float(n**2), float(n**4), float(n**6)))


def _check_matrix(values: Sequence[float], matrix: PreferenceMatrix) -> None:
    if len(values) != len(matrix):
        raise ValueError(f"values: {len(values)} values for {len(matrix)} preference rows")
    if not values:
        raise ValueError("values: need at least one objective")
    for i, row in enumerate(matrix):
        if len(row) != 6:
            raise ValueError(f"preference_matrix: row {i} has {len(row)} edges, expected 6")
        if not all(math.isfinite(e) for e in row) or any(b <= a for a, b in itertools.pairwise(row)):
            raise ValueError(f"preference_matrix: row {i} must be finite and strictly increasing: {row}")
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ValueError(f"values: objective {i} is not finite: {v!r}")


def gpp_detail(values: Sequence[float], preference_matrix: PreferenceMatrix) -> GppScore:
    """GPP of ``values`` (one per row of ``preference_matrix``), with contributions and zones.

    A value in zone ``k`` (edges ``e_k < v <= e_{k+1}``) contributes
    ``o_k(n+1) + (o_{k+1} - o_k)·(v - e_k)/(e_{k+1} - e_k)``. As in the kit, a value at or below the
    first edge contributes 0 (zone HD). Beyond the last edge the kit gives the constant ``o_6(n+1)``;
    here the last zone's slope is extrapolated from that value instead, so the score keeps growing
    with the index (it equals the kit's value at the edge and is never lower than it).
    """
    _check_matrix(values, preference_matrix)
    n = len(values)
    o = gpp_offsets(n)
    contributions: list[float] = []
    zones: list[str] = []
    for v, e in zip(values, preference_matrix, strict=True):
        if v <= e[0]:
            contributions.append(0.0)
            zones.append(ZONE_NAMES[0])
            continue
        for k in range(5):
            if v <= e[k + 1]:
                frac = (v - e[k]) / (e[k + 1] - e[k])
                contributions.append(o[k] * (n + 1) + (o[k + 1] - o[k]) * frac)
                zones.append(ZONE_NAMES[k])
                break
        else:
            frac = (v - e[5]) / (e[5] - e[4])
            contributions.append(o[5] * (n + 1) + (o[5] - o[4]) * frac)
            zones.append(ZONE_BEYOND)
    return GppScore(total=math.fsum(contributions), contributions=tuple(contributions), zones=tuple(zones))


def gpp(values: Sequence[float], preference_matrix: PreferenceMatrix) -> float:
    """The GPP total of ``values`` (see :func:`gpp_detail`)."""
    return gpp_detail(values, preference_matrix).total


def controller_preferences(route_length_m: float) -> PreferenceMatrix:
    """Preference matrix of the controller indices ``(d_mean, d_max, route_time)``.

    Time edges are multiples 1, 2, 2.5, 4, 5, 9 of ``taux = L / 3 m/s``.
    """
    if not (math.isfinite(route_length_m) and route_length_m > 0.0):
        raise ValueError(f"route_length_m: must be a positive number, got {route_length_m!r}")
    taux = route_length_m / CEA_VEL_MAX_MPS
    return (
        (0.0, 0.05, 0.10, 0.15, 0.25, 0.50),
        (0.0, 0.10, 0.15, 0.25, 0.50, 1.00),
        (taux, 2.0 * taux, 2.5 * taux, 4.0 * taux, 5.0 * taux, 9.0 * taux),
    )


CONTROLLER_PREFERENCES = controller_preferences
"""The name used in the task description; same function."""

IDENTIFICATION_PREFERENCES: PreferenceMatrix = (
    (0.0, 0.2, 0.6, 1.0, 1.5, 2.5),
    (0.0, 0.2, 0.6, 1.0, 1.5, 2.5),
    (0.0, 0.5, 1.8, 3.5, 5.5, 8.0),
    (0.0, 0.5, 1.8, 3.5, 5.5, 8.0),
)
"""Identification indices in the kit's order ``(dx_mean, dy_mean, dx_max, dy_max)``, metres."""


def identification_gpp(dx_mean_m: float, dy_mean_m: float, dx_max_m: float, dy_max_m: float) -> GppScore:
    """GPP of the open-loop position errors of an identified model (kit §1.4)."""
    return gpp_detail((dx_mean_m, dy_mean_m, dx_max_m, dy_max_m), IDENTIFICATION_PREFERENCES)


# --- route indices ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RouteIndices:
    """The benchmark's controller indices of one run, with their GPP score and zones."""

    d_mean_m: float
    d_max_m: float
    route_time_s: float
    path_length_m: float
    v_mean_mps: float
    gpp: float
    zones: tuple[str, ...]
    """Zones of ``(d_mean, d_max, route_time)``."""
    samples: int = 0
    flown_length_m: float = 0.0


class RouteIndexAccumulator:
    """Streaming computation of :class:`RouteIndices`, one logged sample at a time.

    ``route`` excludes the start, which is prepended (the kit's ``[0,0; ruta]``). ``target_index``
    of a sample is the zero-based index into ``route`` of the waypoint being chased (the kit's
    ``idx``). The reference line switches when the target *position* changes, from the previous
    target to the new one, exactly as the kit does.
    """

    def __init__(self, route: Sequence[Point], *, quirk: bool = False, start: Point = (0.0, 0.0)) -> None:
        if not route:
            raise ValueError("route: need at least one waypoint")
        pts = [(float(p[0]), float(p[1])) for p in route]
        for i, p in enumerate(pts):
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                raise ValueError(f"route: waypoint {i} is not finite: {p}")
        self._route: tuple[Point, ...] = tuple(pts)
        self._start: Point = (float(start[0]), float(start[1]))
        self._quirk = quirk
        self.path_length_m = route_length(self._route, self._start)
        self._line_from: Point = self._start
        self._line_to: Point = self._route[0]
        self._line: tuple[float, float, float, float, float] | None = None  # (ax, ay, dx, dy, |b - a|)
        self._sum = 0.0
        self._max = -math.inf
        self._n = 0
        self._t0: float | None = None
        self._t_last: float | None = None
        self._last_pos: Point | None = None
        self._flown = 0.0

    @property
    def route(self) -> tuple[Point, ...]:
        return self._route

    @property
    def samples(self) -> int:
        return self._n

    def add(self, t: float, x: float, y: float, target_index: int) -> float:
        """Add one sample; returns its distance to the current reference line."""
        route = self._route
        if not 0 <= target_index < len(route):
            raise ValueError(f"target_index: {target_index} outside the route (0..{len(route) - 1})")
        isfinite = math.isfinite
        if not (isfinite(t) and isfinite(x) and isfinite(y)):
            raise ValueError(f"sample: not finite (t={t!r}, x={x!r}, y={y!r})")
        t_last = self._t_last
        if t_last is not None and t < t_last:
            raise ValueError(f"t: samples must not go back in time ({t} after {t_last})")
        target = route[target_index]
        if target != self._line_to:
            self._line_from = self._line_to
            self._line_to = target
            self._line = None
        line = self._line
        if line is None:  # once per reference line, not per sample
            (ax, ay), (bx, by) = self._line_from, self._line_to
            line = self._line = (ax, ay, bx - ax, by - ay, math.hypot(bx - ax, by - ay))
        # distance_to_line(), inlined with the line's constants: the same operations, same values.
        ax, ay, dx, dy, norm = line
        if self._quirk and dx == 0.0:
            d = x - ax
        elif norm == 0.0:
            d = math.hypot(x - ax, y - ay)
        else:
            d = abs(dx * (y - ay) - dy * (x - ax)) / norm
        self.add_distance(t, x, y, d)
        return d

    def line(self) -> tuple[float, float, float, float, float] | None:
        """The current reference line as ``(ax, ay, dx, dy, |b - a|)`` (None before the first sample
        on it)."""
        return self._line

    def add_distance(self, t: float, x: float, y: float, d: float) -> None:
        """Account one sample whose distance ``d`` is already known (a twin accumulator fed along
        with another that checked the sample and found the line: the quirk indices of the same
        samples, issue 17). :meth:`add` ends here."""
        self._sum += d
        if d > self._max:
            self._max = d
        self._n += 1
        if self._t0 is None:
            self._t0 = t
        self._t_last = t
        last = self._last_pos
        if last is not None:
            self._flown += math.hypot(x - last[0], y - last[1])
        self._last_pos = (x, y)

    @property
    def d_mean_m(self) -> float:
        return self._sum / self._n if self._n else math.nan

    @property
    def d_max_m(self) -> float:
        return self._max if self._n else math.nan

    @property
    def route_time_s(self) -> float:
        """Elapsed time from the first to the last sample (the kit's log starts at t = 0)."""
        if self._t0 is None or self._t_last is None:
            return math.nan
        return self._t_last - self._t0

    def result(self) -> RouteIndices:
        """The indices so far, scored with :func:`controller_preferences` of this route."""
        if self._n == 0:
            raise ValueError("no samples: cannot compute route indices")
        time_s = self.route_time_s
        # A single sample has no duration: infinite mean speed, and its time scores 0 (below taux).
        v_mean = self.path_length_m / time_s if time_s > 0.0 else math.inf
        score = gpp_detail((self.d_mean_m, self.d_max_m, time_s), controller_preferences(self.path_length_m))
        return RouteIndices(
            d_mean_m=self.d_mean_m,
            d_max_m=self.d_max_m,
            route_time_s=time_s,
            path_length_m=self.path_length_m,
            v_mean_mps=v_mean,
            gpp=score.total,
            zones=score.zones,
            samples=self._n,
            flown_length_m=self._flown,
        )


def route_indices(
    t: Sequence[float],
    x: Sequence[float],
    y: Sequence[float],
    target_index: Sequence[int],
    route: Sequence[Point],
    quirk: bool = False,
) -> RouteIndices:
    """Indices of a logged run (equal-length sequences of samples), as the kit computes them."""
    n = len(t)
    if not (len(x) == n and len(y) == n and len(target_index) == n):
        raise ValueError(
            f"t: sequences differ in length (t {n}, x {len(x)}, y {len(y)}, target {len(target_index)})"
        )
    acc = RouteIndexAccumulator(route, quirk=quirk)
    for ti, xi, yi, ki in zip(t, x, y, target_index, strict=True):
        acc.add(float(ti), float(xi), float(yi), int(ki))
    return acc.result()
