"""Route geometry: straight segments, corner arcs, nearest points and the along-track coordinate.

At each inner checkpoint the route turns from the incoming direction ``u_in`` to the outgoing one
``u_out``. The interior angle ``a`` is the angle between ``-u_in`` and ``u_out`` (pi = no turn,
0 = a full reversal). The paper's turn is the circle arc tangent to both segments whose midpoint
passes at ``d`` from the checkpoint (seed paper Eq. 4, cea-benchmark 2.2)::

    distance vertex -> centre   D = d / (1 - sin(a/2))
    radius                      R = D sin(a/2) = d sin(a/2) / (1 - sin(a/2))
    vertex -> tangent points    t = D cos(a/2) = R / tan(a/2)
    swept angle                 pi - a  (the heading change)

Sharp corners are sound: as ``a -> 0`` the radius goes to 0 and ``t -> d``, so the arc shrinks to
a point at ``d`` before the vertex; nothing divides by zero because ``1 - sin(a/2) > 0`` for every
real corner (a straight "corner", ``a = pi``, gets no arc). The FSM flies corners whose radius is
too small to steer along as pivots through the checkpoint itself. When the tangent points would not
fit on the adjacent segments (open corners on short legs), ``d`` is reduced so that ``t`` fits.

Why ``d`` matters: the competition advances to the next checkpoint only inside a circle of
radius ``checkpoint_radius_m`` around it, so the arc midpoint must pass well inside that circle
(``d`` = half the radius by default, leaving the other half for tracking error).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]

# Below this heading change a corner is treated as straight (no arc, no slow-down needed).
MIN_TURN_RAD = 1e-6


def _sub(a: Point, b: Point) -> Point:
    return (a[0] - b[0], a[1] - b[1])


def _dot(a: Point, b: Point) -> float:
    return a[0] * b[0] + a[1] * b[1]


def _cross(a: Point, b: Point) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _unit(v: Point) -> Point:
    n = math.hypot(v[0], v[1])
    if n == 0.0:
        raise ValueError("direction: zero-length vector")
    return (v[0] / n, v[1] / n)


@dataclass(frozen=True)
class Projection:
    """Where a point lies relative to a segment: along-track ``s`` (unclipped), signed cross-track."""

    s_m: float
    cross_m: float  # positive to the left of the direction of travel
    nearest: Point  # nearest point of the segment itself (s clipped to [0, L])


@dataclass(frozen=True)
class Segment:
    """The straight leg from ``checkpoints[index]`` to ``checkpoints[index + 1]``."""

    index: int
    start: Point
    end: Point
    length_m: float
    u: Point  # unit direction of travel

    def project(self, p: Point) -> Projection:
        rel = _sub(p, self.start)
        s = _dot(rel, self.u)
        cross = _cross(self.u, rel)
        sc = min(max(s, 0.0), self.length_m)
        return Projection(s, cross, (self.start[0] + sc * self.u[0], self.start[1] + sc * self.u[1]))

    def point_at(self, s_m: float) -> Point:
        return (self.start[0] + s_m * self.u[0], self.start[1] + s_m * self.u[1])


@dataclass(frozen=True)
class ArcPoint:
    """The nearest point of a corner arc and the direction of travel there."""

    nearest: Point
    tangent: Point  # unit, direction of travel along the arc
    swept_rad: float  # angle swept from the entry tangent point (may be < 0 or > sweep)
    radial_error_m: float  # distance from the point to the circle (signed: + outside)


@dataclass(frozen=True)
class Corner:
    """The turn at ``checkpoints[index]`` between segment ``index - 1`` and segment ``index``."""

    index: int
    vertex: Point
    u_in: Point
    u_out: Point
    interior_rad: float
    heading_change_rad: float
    turn_sign: float  # +1 turning left (counter-clockwise), -1 turning right
    d_m: float  # distance from the vertex to the arc midpoint (reduced if it had to be)
    radius_m: float
    tangent_m: float  # vertex -> tangent points
    center: Point
    entry: Point  # tangent point on the incoming segment
    exit: Point  # tangent point on the outgoing segment

    @property
    def sweep_rad(self) -> float:
        return self.heading_change_rad

    @property
    def arc_length_m(self) -> float:
        return self.radius_m * self.heading_change_rad

    @property
    def midpoint(self) -> Point:
        """The arc point nearest to the vertex (at ``d_m`` from it)."""
        bis = _unit((self.center[0] - self.vertex[0], self.center[1] - self.vertex[1]))
        return (self.vertex[0] + self.d_m * bis[0], self.vertex[1] + self.d_m * bis[1])

    def locate(self, p: Point) -> ArcPoint:
        """Nearest point of the arc (radial projection, clipped to the arc's ends) and tangent there."""
        rel = _sub(p, self.center)
        dist = math.hypot(rel[0], rel[1])
        start_rel = _sub(self.entry, self.center)
        # Angle of p around the centre measured from the entry radius, in the turning sense.
        ang = math.atan2(_cross(start_rel, rel), _dot(start_rel, rel)) * self.turn_sign
        swept = ang
        clipped = min(max(swept, 0.0), self.heading_change_rad)
        # Rotate the entry radius by the clipped angle to get the nearest arc point.
        c, s = math.cos(clipped * self.turn_sign), math.sin(clipped * self.turn_sign)
        radial = (c * start_rel[0] - s * start_rel[1], s * start_rel[0] + c * start_rel[1])
        nearest = (self.center[0] + radial[0], self.center[1] + radial[1])
        rhat = _unit(radial) if self.radius_m > 0.0 else self.u_in
        # Travel direction: the radius rotated by +90 deg for a left turn, -90 for a right turn.
        tangent = (-rhat[1] * self.turn_sign, rhat[0] * self.turn_sign) if self.radius_m > 0.0 else self.u_out
        return ArcPoint(nearest, tangent, swept, dist - self.radius_m)

    def tangent_at_fraction(self, f: float) -> Point:
        """Travel direction after sweeping fraction ``f`` of the turn (0 = entry, 1 = exit)."""
        ang = math.atan2(self.u_in[1], self.u_in[0]) + self.turn_sign * f * self.heading_change_rad
        return (math.cos(ang), math.sin(ang))


def corner_arc(
    vertex: Point, u_in: Point, u_out: Point, d_m: float, max_tangent_m: float, index: int = 0
) -> Corner | None:
    """The arc at one corner, or ``None`` when the route does not turn there."""
    if d_m <= 0.0:
        raise ValueError(f"d_m: got {d_m!r}, expected a positive number")
    cos_turn = max(-1.0, min(1.0, _dot(u_in, u_out)))
    turn = math.acos(cos_turn)
    if turn < MIN_TURN_RAD:
        return None
    sign = 1.0 if _cross(u_in, u_out) > 0.0 else -1.0
    if turn > math.pi - 1e-9:
        # An exact reversal has no inner side; pick the left and use the limit a -> 0 (R -> 0).
        sign = 1.0 if _cross(u_in, u_out) >= 0.0 else -1.0
    interior = math.pi - turn
    half = interior / 2.0
    sh, ch = math.sin(half), math.cos(half)
    d = d_m
    tangent = d * ch / (1.0 - sh)
    if tangent > max_tangent_m:
        # Shrink the corner so its tangent points fit on the legs (open corners on short legs).
        tangent = max_tangent_m
        d = tangent * (1.0 - sh) / ch
    radius = d * sh / (1.0 - sh)
    dist_center = d / (1.0 - sh)
    bis = (u_out[0] - u_in[0], u_out[1] - u_in[1])
    bis_u = _unit(bis) if math.hypot(*bis) > 1e-12 else (-u_in[1] * sign, u_in[0] * sign)
    center = (vertex[0] + dist_center * bis_u[0], vertex[1] + dist_center * bis_u[1])
    entry = (vertex[0] - tangent * u_in[0], vertex[1] - tangent * u_in[1])
    exit_ = (vertex[0] + tangent * u_out[0], vertex[1] + tangent * u_out[1])
    return Corner(
        index=index,
        vertex=vertex,
        u_in=u_in,
        u_out=u_out,
        interior_rad=interior,
        heading_change_rad=turn,
        turn_sign=sign,
        d_m=d,
        radius_m=radius,
        tangent_m=tangent,
        center=center,
        entry=entry,
        exit=exit_,
    )


@dataclass(frozen=True)
class Route:
    """Segments and corner arcs of a checkpoint list; ``corners[i]`` is at ``checkpoints[i]``."""

    checkpoints: tuple[Point, ...]
    segments: tuple[Segment, ...]
    corners: tuple[Corner | None, ...]  # index 0 and the last are always None

    @property
    def length_m(self) -> float:
        return sum(seg.length_m for seg in self.segments)

    def straight_start_m(self, seg_index: int) -> float:
        """Along-track coordinate where segment ``seg_index``'s straight part begins."""
        corner = self.corners[seg_index]
        return corner.tangent_m if corner is not None else 0.0

    def straight_end_m(self, seg_index: int) -> float:
        """Along-track coordinate where segment ``seg_index``'s straight part ends (turn entry)."""
        seg = self.segments[seg_index]
        corner = self.corners[seg_index + 1]
        return seg.length_m - (corner.tangent_m if corner is not None else 0.0)


def build_route(checkpoints: Sequence[Point], d_m: float, max_tangent_fraction: float = 0.45) -> Route:
    """Segments between consecutive checkpoints and the arc at every inner checkpoint.

    ``max_tangent_fraction`` caps the tangent distance at that fraction of the shorter adjacent leg,
    so two arcs never overlap on one segment.
    """
    pts = tuple((float(x), float(y)) for x, y in checkpoints)
    if len(pts) < 2:
        raise ValueError("checkpoints: need at least 2")
    if not 0.0 < max_tangent_fraction <= 0.5:
        raise ValueError(f"max_tangent_fraction: got {max_tangent_fraction!r}, expected (0, 0.5]")
    segments = []
    for i in range(len(pts) - 1):
        length = math.dist(pts[i], pts[i + 1])
        if length <= 0.0:
            raise ValueError(f"checkpoints: points {i} and {i + 1} coincide")
        segments.append(Segment(i, pts[i], pts[i + 1], length, _unit(_sub(pts[i + 1], pts[i]))))
    corners: list[Corner | None] = [None]
    for i in range(1, len(pts) - 1):
        seg_in, seg_out = segments[i - 1], segments[i]
        limit = max_tangent_fraction * min(seg_in.length_m, seg_out.length_m)
        corners.append(corner_arc(pts[i], seg_in.u, seg_out.u, d_m, limit, index=i))
    corners.append(None)
    return Route(pts, tuple(segments), tuple(corners))
