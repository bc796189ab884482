"""Transition maps: symmetric counting, combination, rigid transforms and the map file format."""

import json
import math

import numpy as np
import pytest

from app.engine import hexgrid as hg
from app.engine import transition_map as tm
from app.engine.transition_map import MapFormatError, TransitionMap


def _loop_path(n_laps=3, seed=0):
    """A noisy rectangular loop walked several times, 1.3 m strides."""
    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0], [20, 0], [20, 8], [0, 8], [0, 0]], float)
    pts = [corners[0]]
    for _ in range(n_laps):
        for a, b in zip(corners[:-1], corners[1:], strict=True):
            n = int(np.linalg.norm(b - a) / 1.3)
            for t in np.linspace(0, 1, n + 1)[1:]:
                pts.append(a + t * (b - a) + rng.normal(0, 0.15, 2))
    return np.array(pts)


def _neighbour_rows(m: TransitionMap):
    nq, nr = hg.neighbours(m.qr[:, 0], m.qr[:, 1])
    return m.lookup(np.stack([nq.ravel(), nr.ravel()], axis=1)).reshape(-1, 6)


def test_counts_are_symmetric_and_total_equals_crossings():
    xy = _loop_path()
    m = TransitionMap.from_path(xy)
    q, r, k = hg.path_crossings(xy)
    assert m.total_crossings() == len(k)
    idx = _neighbour_rows(m)
    nz = m.counts > 0
    assert np.all(idx[nz] >= 0)
    rows, ks = np.nonzero(nz)
    np.testing.assert_array_equal(m.counts[rows, ks], m.counts[idx[rows, ks], (ks + 3) % 6])


def test_from_crossings_by_hand():
    m = TransitionMap.from_crossings([0, 0], [0, 0], [0, 0], weights=[1.0, 0.25])
    assert m.qr.tolist() == [[0, 0], [1, 0]]
    np.testing.assert_array_equal(m.counts, [[1.25, 0, 0, 0, 0, 0], [0, 0, 0, 1.25, 0, 0]])
    assert m.lookup([[1, 0], [5, 5]]).tolist() == [1, -1]


def test_start_hexagon_is_kept_even_without_crossing():
    m = TransitionMap.from_path(np.array([[0.0, 0.0], [0.1, 0.1]]))
    assert m.qr.tolist() == [[0, 0]] and m.counts.sum() == 0


def test_weighted_sum_padding_and_strengthening():
    a = TransitionMap.from_path(_loop_path(1, seed=1))
    b = TransitionMap.from_path(_loop_path(2, seed=2) + [0.0, 3.0])
    s = tm.weighted_sum([a, b], [0.25, 0.75])
    pa, pb = tm.common_hexes([a, b])
    assert s.n_hexes == pa.n_hexes == pb.n_hexes == len(np.union1d(a.keys, b.keys))
    np.testing.assert_allclose(s.counts, 0.25 * pa.counts + 0.75 * pb.counts)
    # padding keeps alpha and adds zero counts only
    assert pa.alpha == a.alpha and pa.counts.sum() == a.counts.sum()
    np.testing.assert_array_equal(pa.counts[pa.lookup(a.qr)], a.counts)
    st = a.strengthened(100.0)
    np.testing.assert_array_equal(st.counts, a.counts * 100) and st.alpha == a.alpha
    assert tm.sum_maps([a, a]).counts.sum() == 2 * a.counts.sum()
    with pytest.raises(tm.MapMismatchError, match="radii"):
        tm.common_hexes([a, TransitionMap.from_path(_loop_path(1), hex_radius_m=1.0)])


def test_rotation_by_60_degrees_is_an_exact_permutation():
    m = TransitionMap.from_path(_loop_path())
    rot = m.transformed(math.pi / 3)
    # Rotating (q, r) by +60 deg about the origin in axial coordinates: (q, r) -> (-r, q + r).
    expected = TransitionMap.from_arrays(
        np.stack([-m.qr[:, 1], m.qr[:, 0] + m.qr[:, 1]], axis=1), np.roll(m.counts, 1, axis=1)
    )
    assert rot.equals(expected)


def test_lattice_translation_is_exact_and_general_transform_keeps_mass():
    m = TransitionMap.from_path(_loop_path())
    tx, ty = hg.hex_to_point(3, -2, m.hex_radius_m)
    shifted = m.transformed(0.0, float(tx), float(ty))
    np.testing.assert_array_equal(shifted.qr, m.qr + [3, -2])
    np.testing.assert_array_equal(shifted.counts, m.counts)
    # A generic rotation moves each counted edge to the nearest grid edge: mass is kept exactly.
    moved = m.transformed(math.radians(17.0), 1.1, -0.4, pivot_m=(3.0, 2.0))
    assert moved.total_crossings() == m.total_crossings()
    # and it stays symmetric, so it is a valid map file
    assert tm.loads(tm.dumps(moved)).equals(moved)
    back = moved.transformed(math.radians(-17.0), -1.1, 0.4, pivot_m=(3.0 + 1.1, 2.0 - 0.4))
    overlap = len(np.intersect1d(back.keys[back.counts.sum(1) > 0], m.keys[m.counts.sum(1) > 0]))
    assert overlap / np.count_nonzero(m.counts.sum(1)) > 0.95


def test_file_round_trip_is_identical():
    m = tm.weighted_sum(
        [TransitionMap.from_path(_loop_path(1, 3)), TransitionMap.from_path(_loop_path(1, 4))], [0.3, 0.7]
    )
    text = tm.dumps(m)
    doc = json.loads(text)
    assert doc["format"] == "feetslam-hexmap" and doc["version"] == 1
    assert set(doc["hexes"][0]) == {"q", "r", "counts"}
    again = tm.loads(text)
    assert again.equals(m)
    assert tm.dumps(again) == text


def _doc(hexes, **top):
    d = {"format": "feetslam-hexmap", "version": 1, "hex_radius_m": 0.5, "alpha": 0.8, "hexes": hexes}
    d.update(top)
    return json.dumps(d)


PAIR = [{"q": 0, "r": 0, "counts": [2, 0, 0, 0, 0, 0]}, {"q": 1, "r": 0, "counts": [0, 0, 0, 2, 0, 0]}]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[]", "JSON object"),
        (_doc(PAIR, format="other"), "'format'"),
        (_doc(PAIR, version=2), "version"),
        (_doc(PAIR, hex_radius_m=0), "hex_radius_m"),
        (_doc(PAIR, alpha=-1), "alpha"),
        (_doc(PAIR, alpha="x"), "alpha"),
        (_doc([{"q": 0.5, "r": 0, "counts": [0] * 6}]), r"hexes\[0\]: 'q' must be an integer"),
        (
            _doc([{"q": 0, "r": 0, "counts": [0] * 5}]),
            r"hexes\[0\] \(q=0, r=0\): 'counts' must be a list of six",
        ),
        (
            _doc([{"q": 0, "r": 0, "counts": [0, 0, -1, 0, 0, 0]}]),
            r"counts\[2\] must be a number from 0 to 1e12, got -1",
        ),
        (
            '{"format": "feetslam-hexmap", "version": 1, "hex_radius_m": 0.5, "alpha": 0.8, "hexes": '
            '[{"q": 0, "r": 0, "counts": [NaN, 0, 0, 0, 0, 0]}]}',
            r"counts\[0\] must be a number from 0 to 1e12, got nan",
        ),
        (_doc(PAIR + [{"q": 0, "r": 0, "counts": [0] * 6}]), r"hexes\[2\] \(q=0, r=0\): duplicate"),
        (_doc(PAIR[:1]), r"hexes\[0\] \(q=0, r=0\): counts\[0\] = 2 but its neighbour \(q=1, r=0\)"),
        (
            _doc([PAIR[1], {"q": 0, "r": 0, "counts": [3, 0, 0, 0, 0, 0]}]),
            r"hexes\[0\] \(q=1, r=0\).*symmetric",
        ),
        (_doc(PAIR, extra=1), "unknown top-level"),
    ],
)
def test_invalid_files_name_the_problem(text, message):
    with pytest.raises(MapFormatError, match=message):
        tm.loads(text)


def test_symmetry_tolerance_is_relative():
    ok = [
        {"q": 0, "r": 0, "counts": [1e6, 0, 0, 0, 0, 0]},
        {"q": 1, "r": 0, "counts": [0, 0, 0, 1e6 + 1e-4, 0, 0]},
    ]
    assert tm.loads(_doc(ok)).n_hexes == 2
    ok[1]["counts"][3] = 1e6 + 1.0
    with pytest.raises(MapFormatError, match="symmetric"):
        tm.loads(_doc(ok))


def test_empty_map_round_trips():
    m = TransitionMap.empty()
    assert tm.loads(tm.dumps(m)).equals(m)


@pytest.mark.parametrize("seed", range(6))
def test_from_path_in_one_compiled_pass_is_the_crossings_counted_and_the_start_hexagon_added(seed):
    """The compiled from_path equals from_crossings of the path's crossings plus its start hexagon,
    bit for bit: random walks anywhere on the plane (negative coordinates, far from the origin), any
    radius, a path that never leaves its hexagon, and a path with repeated points."""
    rng = np.random.default_rng(seed)
    radius = float(rng.choice([0.25, 0.5, 1.3]))
    start = rng.uniform(-5e4, 5e4, 2) if seed % 2 else rng.uniform(-3, 3, 2)
    steps = rng.normal(0, 0.7, (int(rng.integers(2, 800)), 2))
    steps[rng.random(len(steps)) < 0.05] = 0.0  # standing still
    paths = [start + np.cumsum(steps, axis=0), start + np.array([[0.0, 0.0], [1e-3, 0.0]])]
    for xy in paths:
        got = TransitionMap.from_path(xy, radius, 0.3)
        q, r, k = hg.path_crossings(xy, radius)
        q0, r0 = hg.point_to_hex(xy[0][0], xy[0][1], radius)
        expected = TransitionMap.from_crossings(q, r, k, None, radius, 0.3).with_hexes(np.array([[q0, r0]]))
        assert got.equals(expected)
        assert got.n_hexes >= 1 and got.total_crossings() == len(q)
