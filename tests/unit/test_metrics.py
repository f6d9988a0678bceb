"""Competition metrics: the kit's distance quirk, route indices and the GPP numbers of the reference."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.metrics import (
    CEA_ORIGINAL_ROUTE,
    CONTROLLER_PREFERENCES,
    IDENTIFICATION_PREFERENCES,
    ZONE_BEYOND,
    RouteIndexAccumulator,
    controller_preferences,
    distance_to_line,
    gpp,
    gpp_detail,
    gpp_offsets,
    identification_gpp,
    route_indices,
    route_length,
)

L_ORIGINAL = route_length(CEA_ORIGINAL_ROUTE)


def test_original_route_length_and_taux() -> None:
    assert abs(L_ORIGINAL - 56.92) < 0.005
    taux_edges = controller_preferences(L_ORIGINAL)[2]
    assert [round(e, 1) for e in taux_edges] == [19.0, 37.9, 47.4, 75.9, 94.9, 170.8]
    assert CONTROLLER_PREFERENCES is controller_preferences


# The table of cea-benchmark.md §1.3: (dmean, dmax, T) -> zones, GPP at the printed precision.
CONTROLLER_TABLE = [
    ("CVG high speed", 0.037, 0.226, 31.6, ("HD", "T", "HD"), 28.4, 1),
    ("CVG high precision", 0.016, 0.187, 42.8, ("HD", "T", "D"), 21.9, 1),
    ("CVG physical model", 0.165, 0.701, 35.6, ("U", "HU", "HD"), 1754, 0),
    ("competition result", 0.10, 0.62, 29.0, ("D", "HU", "HD"), 1336, 0),
]


@pytest.mark.parametrize(("name", "dmean", "dmax", "time_s", "zones", "expected", "digits"), CONTROLLER_TABLE)
def test_controller_gpp_reproduces_reference_table(
    name: str,
    dmean: float,
    dmax: float,
    time_s: float,
    zones: tuple[str, ...],
    expected: float,
    digits: int,
) -> None:
    score = gpp_detail((dmean, dmax, time_s), controller_preferences(L_ORIGINAL))
    assert round(score.total, digits) == expected, name
    assert score.zones == zones, name
    assert gpp((dmean, dmax, time_s), controller_preferences(L_ORIGINAL)) == score.total


@pytest.mark.parametrize(
    ("values", "expected"),
    [((0.41, 0.40, 1.61, 1.73), 4.87), ((0.17, 0.33, 0.73, 1.35), 2.59)],
)
def test_identification_gpp_reproduces_reference(values: tuple[float, ...], expected: float) -> None:
    score = identification_gpp(*values)
    assert round(score.total, 2) == expected
    assert gpp(values, IDENTIFICATION_PREFERENCES) == score.total


def test_identification_set1_is_all_desirable() -> None:
    assert identification_gpp(0.41, 0.40, 1.61, 1.73).zones == ("D", "D", "D", "D")


def test_offsets_give_the_documented_per_objective_ranges() -> None:
    # n = 3: HD [0, .309], D [1.235, 3.704], T [11.11, 33.33], U [100, 300], HU [900, 2700], beyond 8100.
    o = gpp_offsets(3)
    lows = [o[k] * 4 for k in range(5)]
    highs = [o[k] * 4 + (o[k + 1] - o[k]) for k in range(5)]
    assert lows == pytest.approx([0.0, 1.2346, 11.111, 100.0, 900.0], abs=1e-3)
    assert highs == pytest.approx([0.3086, 3.7037, 33.333, 300.0, 2700.0], abs=1e-3)
    assert o[5] * 4 == pytest.approx(8100.0)
    # n = 4 (identification): HD [0, .078], D [.391, 1.56], T [6.25, 25], U [100, 400], HU [1600, 6400].
    o4 = gpp_offsets(4)
    assert [o4[k] * 5 for k in range(5)] == pytest.approx([0.0, 0.390625, 6.25, 100.0, 1600.0])


def test_zone_edges_below_first_and_beyond_last() -> None:
    prefs = controller_preferences(L_ORIGINAL)
    # At or below the first edge (time faster than taux) contributes 0, as in the kit.
    assert gpp_detail((0.0, 0.0, 10.0), prefs).contributions == (0.0, 0.0, 0.0)
    # An edge value belongs to the lower zone (the kit's "> low and <= high").
    at_edge = gpp_detail((0.05, 0.10, 2 * L_ORIGINAL / 3), prefs)
    assert at_edge.zones == ("HD", "HD", "HD")
    assert at_edge.contributions == pytest.approx((1 / 9 * 100 / 36,) * 3)
    # Beyond the last edge: starts at the kit's constant o6(n+1) and keeps growing.
    beyond = gpp_detail((0.5 + 1e-9, 2.0, 1000.0), prefs)
    assert beyond.zones == (ZONE_BEYOND, ZONE_BEYOND, ZONE_BEYOND)
    assert beyond.contributions[0] == pytest.approx(8100.0)
    assert beyond.contributions[1] > beyond.contributions[0]


def test_gpp_rejects_bad_input() -> None:
    prefs = controller_preferences(L_ORIGINAL)
    with pytest.raises(ValueError, match="values"):
        gpp((0.1, 0.2), prefs)
    with pytest.raises(ValueError, match="not finite"):
        gpp((math.nan, 0.2, 30.0), prefs)
    with pytest.raises(ValueError, match="increasing"):
        gpp((0.1,), ((0.0, 0.2, 0.1, 0.3, 0.4, 0.5),))
    with pytest.raises(ValueError, match="route_length_m"):
        controller_preferences(0.0)


@given(
    a=st.floats(min_value=-1.0, max_value=3.0, allow_nan=False),
    b=st.floats(min_value=-1.0, max_value=3.0, allow_nan=False),
)
def test_gpp_is_monotone_in_each_objective(a: float, b: float) -> None:
    prefs = controller_preferences(L_ORIGINAL)
    lo, hi = min(a, b), max(a, b)
    assert gpp((lo, 0.2, 30.0), prefs) <= gpp((hi, 0.2, 30.0), prefs)
    assert gpp((0.03, lo, 30.0), prefs) <= gpp((0.03, hi, 30.0), prefs)


# --- distances and route indices -----------------------------------------------------------


def test_distance_to_line_and_the_vertical_quirk() -> None:
    assert distance_to_line((1.0, 2.0), (0.0, 0.0), (5.0, 0.0)) == pytest.approx(2.0)
    assert distance_to_line((0.0, 1.0), (0.0, 0.0), (1.0, 1.0)) == pytest.approx(math.sqrt(0.5))
    # Vertical line x = 12: the kit returns x - 12, signed.
    assert distance_to_line(
        (11.9, 2.0), (12.0, 0.0), (12.0, 5.0), signed_vertical_quirk=True
    ) == pytest.approx(-0.1)
    assert distance_to_line((11.9, 2.0), (12.0, 0.0), (12.0, 5.0)) == pytest.approx(0.1)
    assert distance_to_line(
        (12.2, 2.0), (12.0, 0.0), (12.0, 5.0), signed_vertical_quirk=True
    ) == pytest.approx(0.2)
    # The quirk only concerns exactly vertical lines.
    assert distance_to_line((0.0, 1.0), (0.0, 0.0), (1.0, 1.0), signed_vertical_quirk=True) == pytest.approx(
        math.sqrt(0.5)
    )
    assert distance_to_line((3.0, 4.0), (0.0, 0.0), (0.0, 0.0)) == pytest.approx(5.0)


def _run_two_segments() -> tuple[list[float], list[float], list[float], list[int]]:
    # Route (0,0) -> (2,0) -> (2,2): the second segment is vertical.
    t = [0.0, 0.06, 0.12, 0.18, 0.24]
    x = [0.0, 1.0, 2.0, 1.9, 1.95]
    y = [0.1, -0.2, 0.0, 1.0, 2.0]
    k = [0, 0, 1, 1, 1]
    return t, x, y, k


def test_route_indices_hand_computed() -> None:
    t, x, y, k = _run_two_segments()
    route = [(2.0, 0.0), (2.0, 2.0)]
    normal = route_indices(t, x, y, k, route)
    # distances: 0.1, 0.2 (to y = 0), then 0.0, 0.1, 0.05 (to x = 2).
    assert normal.d_mean_m == pytest.approx((0.1 + 0.2 + 0.0 + 0.1 + 0.05) / 5)
    assert normal.d_max_m == pytest.approx(0.2)
    assert normal.route_time_s == pytest.approx(0.24)
    assert normal.path_length_m == pytest.approx(4.0)
    assert normal.v_mean_mps == pytest.approx(4.0 / 0.24)
    assert normal.samples == 5
    flown = sum(math.hypot(x[i + 1] - x[i], y[i + 1] - y[i]) for i in range(4))
    assert normal.flown_length_m == pytest.approx(flown)
    quirk = route_indices(t, x, y, k, route, quirk=True)
    # The vertical segment's left-side samples become negative and lower the mean.
    assert quirk.d_mean_m == pytest.approx((0.1 + 0.2 + 0.0 - 0.1 - 0.05) / 5)
    assert quirk.d_mean_m < normal.d_mean_m
    assert quirk.d_max_m == pytest.approx(0.2)
    expected = gpp_detail((normal.d_mean_m, normal.d_max_m, 0.24), controller_preferences(4.0))
    assert normal.gpp == pytest.approx(expected.total)
    assert normal.zones == expected.zones


def test_line_switches_from_previous_target_even_when_skipping() -> None:
    # Target jumps from waypoint 0 straight to 2: the kit's line runs from the previous target.
    route = [(1.0, 0.0), (1.0, 1.0), (3.0, 0.0)]
    acc = RouteIndexAccumulator(route)
    assert acc.add(0.0, 0.5, 0.3, 0) == pytest.approx(0.3)
    d = acc.add(0.06, 2.0, 1.0, 2)
    assert d == pytest.approx(distance_to_line((2.0, 1.0), (1.0, 0.0), (3.0, 0.0)))


def test_streaming_equals_batch_on_a_cea_like_run() -> None:
    # A deterministic trajectory that chases the original route with a lateral wobble.
    route = list(CEA_ORIGINAL_ROUTE)
    pts = [(0.0, 0.0), *route]
    t_list: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    ks: list[int] = []
    t = 0.0
    for seg in range(len(route)):
        (ax, ay), (bx, by) = pts[seg], pts[seg + 1]
        steps = 40
        for i in range(steps):
            s = i / steps
            wobble = 0.05 * math.sin(7.0 * (t + s))
            nx, ny = -(by - ay), bx - ax
            norm = math.hypot(nx, ny)
            t_list.append(t)
            xs.append(ax + s * (bx - ax) + wobble * nx / norm)
            ys.append(ay + s * (by - ay) + wobble * ny / norm)
            ks.append(seg)
            t += 0.06
    batch = route_indices(t_list, xs, ys, ks, route)
    acc = RouteIndexAccumulator(route)
    for sample in zip(t_list, xs, ys, ks, strict=True):
        acc.add(*sample)
    assert acc.result() == batch
    assert batch.path_length_m == pytest.approx(L_ORIGINAL)
    assert 0.0 < batch.d_max_m <= 0.05 + 1e-9


def test_route_indices_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="length"):
        route_indices([0.0], [0.0, 1.0], [0.0], [0], [(1.0, 0.0)])
    with pytest.raises(ValueError, match="target_index"):
        route_indices([0.0], [0.0], [0.0], [3], [(1.0, 0.0)])
    with pytest.raises(ValueError, match="no samples"):
        RouteIndexAccumulator([(1.0, 0.0)]).result()
    acc = RouteIndexAccumulator([(1.0, 0.0)])
    acc.add(1.0, 0.0, 0.0, 0)
    with pytest.raises(ValueError, match="back in time"):
        acc.add(0.5, 0.0, 0.0, 0)


@given(
    st.lists(
        st.tuples(
            st.floats(-20.0, 20.0),
            st.floats(-20.0, 20.0),
            st.integers(0, 3),
        ),
        min_size=1,
        max_size=40,
    ),
    st.booleans(),
)
def test_accumulator_equals_distance_to_line_sample_by_sample(
    samples: list[tuple[float, float, int]], quirk: bool
) -> None:
    """The accumulator's inlined distance (issue 17) is distance_to_line's, exactly, including a
    vertical segment (the quirk) and a degenerate one (two equal waypoints)."""
    route = [(0.0, 5.0), (0.0, 5.0), (4.0, 5.0), (4.0, -1.0)]
    acc = RouteIndexAccumulator(route, quirk=quirk, start=(0.0, 5.0))  # first line degenerate
    line_from, line_to = (0.0, 5.0), route[0]
    for i, (x, y, k) in enumerate(samples):
        if route[k] != line_to:
            line_from, line_to = line_to, route[k]
        want = distance_to_line((x, y), line_from, line_to, signed_vertical_quirk=quirk)
        assert acc.add(float(i), x, y, k) == want
    ds = [
        distance_to_line((x, y), a, b, signed_vertical_quirk=quirk)
        for (x, y, _), (a, b) in zip(samples, _lines(route, [k for _, _, k in samples]), strict=True)
    ]
    assert acc.d_max_m == max(ds)
    assert acc.d_mean_m == pytest.approx(sum(ds) / len(ds), rel=1e-12, abs=1e-12)


def _lines(route: list[tuple[float, float]], targets: list[int]) -> list[tuple[tuple[float, float], ...]]:
    line_from, line_to = (0.0, 5.0), route[0]
    out = []
    for k in targets:
        if route[k] != line_to:
            line_from, line_to = line_to, route[k]
        out.append((line_from, line_to))
    return out
