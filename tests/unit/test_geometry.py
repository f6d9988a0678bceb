"""Route geometry: corner arcs (tangency, distance to the checkpoint), projections, sharp corners."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.control.geometry import Segment, build_route, corner_arc

CEA = [(0.0, 0.0), (12.0, 0.0), (12.0, 5.0), (7.0, -5.0), (-1.0, 4.0), (-6.0, -5.0), (-2.0, 0.0)]


def test_segment_projection() -> None:
    seg = Segment(0, (1.0, 1.0), (5.0, 1.0), 4.0, (1.0, 0.0))
    proj = seg.project((3.0, 1.5))
    assert proj.s_m == pytest.approx(2.0)
    assert proj.cross_m == pytest.approx(0.5)  # left of travel is positive
    assert proj.nearest == pytest.approx((3.0, 1.0))
    behind = seg.project((-1.0, 0.0))
    assert behind.s_m == pytest.approx(-2.0)
    assert behind.cross_m == pytest.approx(-1.0)
    assert behind.nearest == pytest.approx((1.0, 1.0))  # clipped to the segment
    assert seg.project((9.0, 1.0)).nearest == pytest.approx((5.0, 1.0))


def test_right_angle_corner_matches_the_formula() -> None:
    corner = corner_arc((12.0, 0.0), (1.0, 0.0), (0.0, 1.0), d_m=0.05, max_tangent_m=10.0, index=1)
    assert corner is not None
    s = math.sin(math.pi / 4)
    assert corner.interior_rad == pytest.approx(math.pi / 2)
    assert corner.radius_m == pytest.approx(0.05 * s / (1 - s))  # R = d sin(a/2) / (1 - sin(a/2))
    assert corner.turn_sign == 1.0  # +x then +y: a left turn
    assert math.dist(corner.midpoint, corner.vertex) == pytest.approx(0.05)
    # Tangent to both legs: the entry is on the incoming leg, the exit on the outgoing one, each at
    # the radius from the centre, and the radius there is perpendicular to the leg.
    assert corner.entry[1] == pytest.approx(0.0) and corner.exit[0] == pytest.approx(12.0)
    for p, u in ((corner.entry, corner.u_in), (corner.exit, corner.u_out)):
        r = (p[0] - corner.center[0], p[1] - corner.center[1])
        assert math.hypot(*r) == pytest.approx(corner.radius_m)
        assert r[0] * u[0] + r[1] * u[1] == pytest.approx(0.0, abs=1e-12)
    # Travelling along the arc: the tangent at the entry is the incoming direction, at the exit the
    # outgoing one, and the swept angle runs from 0 to the heading change.
    at_entry = corner.locate(corner.entry)
    at_exit = corner.locate(corner.exit)
    assert at_entry.tangent == pytest.approx(corner.u_in, abs=1e-9)
    assert at_exit.tangent == pytest.approx(corner.u_out, abs=1e-9)
    assert at_entry.swept_rad == pytest.approx(0.0, abs=1e-9)
    assert at_exit.swept_rad == pytest.approx(math.pi / 2)


def test_nearest_arc_point_is_a_radial_projection() -> None:
    corner = corner_arc((0.0, 0.0), (1.0, 0.0), (0.0, -1.0), d_m=0.5, max_tangent_m=10.0)
    assert corner is not None and corner.turn_sign == -1.0
    mid, c = corner.midpoint, corner.center
    p = (mid[0] + 0.2 * (c[0] - mid[0]), mid[1] + 0.2 * (c[1] - mid[1]))  # towards the centre
    arc = corner.locate(p)
    assert math.dist(arc.nearest, corner.center) == pytest.approx(corner.radius_m)
    assert arc.radial_error_m < 0.0  # inside the circle
    # Beyond the arc's ends the nearest point is clipped to the end (the exit tangent point).
    far = corner.locate((corner.exit[0], corner.exit[1] - 5.0))
    assert far.nearest == pytest.approx(corner.exit, abs=1e-9)


def test_cea_route_corners_pass_inside_the_checkpoint_circle() -> None:
    route = build_route(CEA, d_m=0.05)
    assert route.corners[0] is None and route.corners[-1] is None
    assert route.length_m == pytest.approx(56.92, abs=0.01)
    interior = {1: 90.0, 2: 26.6, 3: 68.2, 4: 70.7, 5: 9.6}  # cea-benchmark 2.2
    for k, angle in interior.items():
        corner = route.corners[k]
        assert corner is not None
        assert math.degrees(corner.interior_rad) == pytest.approx(angle, abs=0.1)
        # The competition needs the path inside the 0.1 m circle: the arc's midpoint is at d.
        assert math.dist(corner.midpoint, corner.vertex) == pytest.approx(0.05)
        assert corner.radius_m > 0.0


@given(
    heading_in=st.floats(0.0, 2 * math.pi),
    turn=st.floats(1e-3, math.pi - 1e-6),
    left=st.booleans(),
    d=st.floats(0.01, 0.5),
)
def test_any_corner_is_sound(heading_in: float, turn: float, left: bool, d: float) -> None:
    u_in = (math.cos(heading_in), math.sin(heading_in))
    h_out = heading_in + (turn if left else -turn)
    u_out = (math.cos(h_out), math.sin(h_out))
    corner = corner_arc((1.0, 2.0), u_in, u_out, d_m=d, max_tangent_m=1e6)
    assert corner is not None
    assert math.isfinite(corner.radius_m) and corner.radius_m >= 0.0
    assert math.dist(corner.midpoint, corner.vertex) == pytest.approx(d, rel=1e-6, abs=1e-9)
    # Sharp corners: the tangent distance tends to d (never below), the radius to 0.
    assert corner.tangent_m >= d * (1 - 1e-9)
    assert corner.heading_change_rad == pytest.approx(turn, abs=1e-6)
    assert corner.turn_sign == (1.0 if left else -1.0)


def test_reversal_and_straight_corners() -> None:
    reversal = corner_arc((0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), d_m=0.05, max_tangent_m=1.0)
    assert reversal is not None
    assert reversal.radius_m == pytest.approx(0.0, abs=1e-12)
    assert reversal.tangent_m == pytest.approx(0.05)
    assert corner_arc((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), d_m=0.05, max_tangent_m=1.0) is None


def test_open_corner_on_short_legs_is_shrunk_to_fit() -> None:
    # A 10 deg heading change at d = 0.05 would need tangent points ~1.1 m away; legs are 1 m.
    pts = [(0.0, 0.0), (1.0, 0.0), (1.0 + math.cos(0.17), math.sin(0.17))]
    route = build_route(pts, d_m=0.05, max_tangent_fraction=0.45)
    corner = route.corners[1]
    assert corner is not None
    assert corner.tangent_m == pytest.approx(0.45)
    assert corner.d_m < 0.05  # closer to the checkpoint, never farther
    assert route.straight_end_m(0) == pytest.approx(1.0 - 0.45)
    assert route.straight_start_m(1) == pytest.approx(0.45)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        build_route([(0.0, 0.0)], 0.05)
    with pytest.raises(ValueError, match="coincide"):
        build_route([(0.0, 0.0), (0.0, 0.0)], 0.05)
    with pytest.raises(ValueError, match="d_m"):
        corner_arc((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), d_m=0.0, max_tangent_m=1.0)
