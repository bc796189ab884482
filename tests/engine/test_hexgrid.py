"""Hex grid conventions, point <-> hex round trips and exact edge crossings (brute-force oracles)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine import hexgrid as hg

R = 0.5
coord = st.floats(-50, 50, allow_nan=False, allow_infinity=False)
radius = st.sampled_from([0.25, 0.5, 1.0])


def _inside(x, y, q, r, radius_m, tol=1e-9):
    """Brute-force hexagon membership: all six edge constraints n_k . (p - c) <= apothem."""
    cx, cy = hg.hex_to_point(q, r, radius_m)
    proj = hg.EDGE_NORMALS @ np.array([x - cx, y - cy])
    return bool(np.all(proj <= math.sqrt(3) / 2 * radius_m + tol))


def test_centre_formula_and_neighbour_directions():
    x, y = hg.hex_to_point(2, -1, R)
    assert x == pytest.approx(math.sqrt(3) * R * 1.5)
    assert y == pytest.approx(-0.75)
    nq, nr = hg.neighbours(0, 0)
    cx, cy = hg.hex_to_point(nq, nr, R)
    angles = np.degrees(np.arctan2(cy, cx)) % 360
    np.testing.assert_allclose(angles, [0, 60, 120, 180, 240, 300], atol=1e-9)
    np.testing.assert_allclose(np.hypot(cx, cy), math.sqrt(3) * R)
    assert list(hg.opposite(np.arange(6))) == [3, 4, 5, 0, 1, 2]


@settings(deadline=None, max_examples=300)
@given(coord, coord, radius)
def test_point_to_hex_is_the_containing_hexagon(x, y, radius_m):
    q, r = hg.point_to_hex(x, y, radius_m)
    assert _inside(x, y, int(q), int(r), radius_m)


@settings(deadline=None, max_examples=300)
@given(st.integers(-10_000, 10_000), st.integers(-10_000, 10_000), radius)
def test_hex_centre_round_trip(q, r, radius_m):
    x, y = hg.hex_to_point(q, r, radius_m)
    assert tuple(int(v) for v in hg.point_to_hex(x, y, radius_m)) == (q, r)


@settings(deadline=None, max_examples=300)
@given(st.integers(-1000, 1000), st.integers(-1000, 1000))
def test_neighbours_at_distance_one(q, r):
    nq, nr = hg.neighbours(q, r)
    assert np.all(hg.hex_distance(q, r, nq, nr) == 1)
    assert len({(a, b) for a, b in zip(nq, nr, strict=True)}) == 6


def test_point_to_hex_vectorised():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-20, 20, size=(1000, 2))
    q, r = hg.point_to_hex(xy[:, 0], xy[:, 1], R)
    for (x, y), qq, rr in zip(xy, q, r, strict=True):
        assert _inside(x, y, qq, rr, R)


def _check_chain(p0, p1, radius_m):
    crossings, end = hg.step_crossings(p0, p1, radius_m)
    cur = tuple(int(v) for v in hg.point_to_hex(p0[0], p0[1], radius_m))
    for q, r, k in crossings:
        assert (q, r) == cur
        cur = (q + int(hg.NEIGHBOUR_OFFSETS[k, 0]), r + int(hg.NEIGHBOUR_OFFSETS[k, 1]))
    assert cur == end
    assert _inside(p1[0], p1[1], end[0], end[1], radius_m)
    return crossings


@settings(deadline=None, max_examples=300)
@given(coord, coord, st.floats(0, 3.0), st.floats(-math.pi, math.pi), radius)
def test_crossings_form_a_connected_chain_to_the_end_hex(x, y, length, heading, radius_m):
    p1 = (x + length * math.cos(heading), y + length * math.sin(heading))
    _check_chain((x, y), p1, radius_m)


@settings(deadline=None, max_examples=300)
@given(st.integers(-30, 30), st.integers(-30, 30), st.integers(0, 5), st.integers(0, 5), radius)
def test_segments_through_vertices_and_along_edges(q, r, vertex, direction, radius_m):
    """Adversarial segments: start or pass exactly through vertices and run along edges."""
    cx, cy = hg.hex_to_point(q, r, radius_m)
    ang = math.radians(30 + 60 * vertex)
    vx, vy = cx + radius_m * math.cos(ang), cy + radius_m * math.sin(ang)
    d = math.radians(30 * direction)
    # through the vertex, along an edge direction or a centre-line direction
    p0 = (vx - 1.3 * math.cos(d), vy - 1.3 * math.sin(d))
    p1 = (vx + 1.3 * math.cos(d), vy + 1.3 * math.sin(d))
    _check_chain(p0, p1, radius_m)
    _check_chain((cx, cy), (vx, vy), radius_m)


def _brute_force_hexes(p0, p1, radius_m, n=20001):
    """Distinct hexagons visited along the segment, by dense sampling (oracle only)."""
    t = np.linspace(0, 1, n)
    q, r = hg.point_to_hex(p0[0] + t * (p1[0] - p0[0]), p0[1] + t * (p1[1] - p0[1]), radius_m)
    seq = [(int(q[0]), int(r[0]))]
    for a, b in zip(q[1:], r[1:], strict=True):
        if (a, b) != seq[-1]:
            seq.append((int(a), int(b)))
    return seq


def test_crossings_match_dense_sampling_for_generic_segments():
    rng = np.random.default_rng(7)
    for _ in range(300):
        p0 = rng.uniform(-5, 5, 2)
        ang = rng.uniform(-math.pi, math.pi)
        p1 = p0 + rng.uniform(0.5, 3.0) * np.array([math.cos(ang), math.sin(ang)])
        crossings, end = hg.step_crossings(p0, p1, R)
        visited = [(q, r) for q, r, _ in crossings] + [end]
        assert visited == _brute_force_hexes(p0, p1, R)


def test_stride_of_1_4_m_crosses_one_to_three_edges():
    rng = np.random.default_rng(3)
    counts = []
    for _ in range(2000):
        p0 = rng.uniform(-10, 10, 2)
        ang = rng.uniform(-math.pi, math.pi)
        p1 = p0 + 1.4 * np.array([math.cos(ang), math.sin(ang)])
        counts.append(len(hg.step_crossings(p0, p1, R)[0]))
    counts = np.array(counts)
    # "1-3 edges" (the issue) holds for ~98% of strides; a line clipping two hexagon corners
    # crosses 4 (confirmed against dense sampling below), never more at this length.
    assert counts.min() >= 1 and counts.max() <= 4
    assert np.mean(counts <= 3) > 0.95
    # Mean crossings per metre of a random line through a hexagonal tiling is 4 / (3 R) * ... ;
    # by Cauchy-Crofton: perimeter / (pi * area) per unit length = 6R / (pi * 3 sqrt(3)/2 R^2).
    expected = 1.4 * 6 * R / (math.pi * 1.5 * math.sqrt(3) * R**2)
    assert np.mean(counts) == pytest.approx(expected, rel=0.03)


def test_vertex_rule_passes_to_the_right():
    # Straight up from the centre of (0,0) through its top vertex (0, R): the right side is +x,
    # so the step enters (0, 1) (centre at +x) first, then (-1, 2).
    crossings, end = hg.step_crossings((0.0, 0.0), (0.0, 1.4), R)
    assert crossings == [(0, 0, 1), (0, 1, 2)]
    assert end == (-1, 2)
    crossings, end = hg.step_crossings((0.0, 1.4), (0.0, 0.0), R)
    assert [c[:2] for c in crossings] == [(-1, 2), (-1, 1)] and end == (0, 0)


def test_step_ending_on_an_edge_does_not_cross_it():
    apothem = math.sqrt(3) / 2 * R
    crossings, end = hg.step_crossings((0.0, 0.0), (apothem, 0.0), R)
    assert crossings == [] and end == (0, 0)


def test_path_crossings_is_chained_across_steps():
    rng = np.random.default_rng(11)
    steps = rng.normal(0, 0.8, size=(200, 2))
    xy = np.vstack([[0, 0], np.cumsum(steps, axis=0)])
    q, r, k = hg.path_crossings(xy, R)
    assert np.all(
        hg.hex_distance(
            q[:-1] + hg.NEIGHBOUR_OFFSETS[k[:-1], 0], r[:-1] + hg.NEIGHBOUR_OFFSETS[k[:-1], 1], q[1:], r[1:]
        )
        == 0
    )
