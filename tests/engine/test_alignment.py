"""Map alignment (paper 4.2, 5.2.2): decomposition identities, FFT vs brute force, recovery, Figure 14."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import digamma, gammaln

from app.cli import main
from app.engine import alignment as al
from app.engine import alignment_fft, entropy, hexgrid
from app.engine.transition_map import MapMismatchError, TransitionMap, load, save

R_M = hexgrid.DEFAULT_HEX_RADIUS_M
SPACING_M = math.sqrt(3.0) * R_M  # one hexagon: distance between neighbouring centres


# -- synthetic buildings and walks ---------------------------------------------------------------------
def _rot(theta_rad):
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def _office(seed, width_m=40.0, height_m=16.0):
    """Corridor loop with rooms of irregular widths on both sides of the long corridors, fixed desks."""
    rng = np.random.default_rng(seed)
    rooms = []
    for y, outward in ((0.0, -1.0), (height_m, 1.0)):
        for side in (outward, -outward):
            x = 0.5
            while True:
                w = rng.uniform(3.0, 6.0)
                if x + w > width_m - 0.5:
                    break
                door = np.array([x + rng.uniform(0.8, w - 0.8), y])
                depth = rng.uniform(3.0, 5.0) if side == outward else rng.uniform(2.5, 0.45 * height_m)
                desks = [np.array([rng.uniform(x + 0.5, x + w - 0.5), y + side * rng.uniform(1.5, depth)])]
                desks.append(
                    np.array([rng.uniform(x + 0.5, x + w - 0.5), y + side * rng.uniform(1.5, depth)])
                )
                rooms.append((door, np.array([0.0, side]), desks))
                x += w
    return {"width_m": width_m, "height_m": height_m, "rooms": rooms}


class _Walker:
    """Straight strides of at most 0.7 m between targets (a polyline of positions)."""

    def __init__(self, start):
        self.pts = [np.asarray(start, float)]

    def go(self, target):
        a = self.pts[-1]
        d = np.asarray(target, float) - a
        n = max(1, math.ceil(math.hypot(*d) / 0.7))
        self.pts.extend(a + d * i / n for i in range(1, n + 1))


def _office_walk(b, rng, start_x_m=0.0, p_room=0.8, noise_m=0.08):
    """One lap of the corridor loop from (start_x_m, 0), entering most rooms to visit their desks."""
    width, height = b["width_m"], b["height_m"]
    w = _Walker((start_x_m, 0.0))
    for corner in ((width, 0.0), (width, height), (0.0, height), (0.0, 0.0), (start_x_m, 0.0)):
        a, c = w.pts[-1].copy(), np.asarray(corner)
        length = math.hypot(*(c - a))
        if length < 1e-9:
            continue
        u = (c - a) / length
        normal = np.array([-u[1], u[0]])
        doors = [
            ((door - a) @ u, door, inward, desks)
            for door, inward, desks in b["rooms"]
            if abs((door - a) @ normal) < 1e-9 and 0 < (door - a) @ u < length
        ]
        for _, door, inward, desks in sorted(doors, key=lambda t: t[0]):
            w.go(door)
            if rng.random() < p_room:
                w.go(door + inward)
                for desk in desks[: rng.integers(1, 3)]:
                    w.go(desk)
                w.go(door + inward)
                w.go(door)
        w.go(c)
    xy = np.array(w.pts)
    return xy + rng.normal(0.0, noise_m, xy.shape)


def _corridor(seed, half_length_m=20.0):
    """A straight corridor along x centred on the origin, with single-desk rooms at irregular places."""
    rng = np.random.default_rng(seed)
    rooms = []
    for side in (1.0, -1.0):
        x = -half_length_m + 0.5
        while True:
            w = rng.uniform(3.0, 6.0)
            if x + w > half_length_m - 0.5:
                break
            if rng.random() < 0.7:
                door = np.array([x + rng.uniform(0.8, w - 0.8), 0.0])
                desk = np.array([rng.uniform(x + 0.5, x + w - 0.5), side * rng.uniform(1.5, 4.0)])
                rooms.append((door, side, desk))
            x += w
    return half_length_m, rooms


def _corridor_walk(b, rng, p_room=0.5, noise_m=0.08):
    """Up and down the corridor twice from its centre, entering some rooms; back to the centre."""
    half, rooms = b
    w = _Walker((0.0, 0.0))
    for target in (half, -half, half, -half, 0.0):
        a = w.pts[-1][0]
        lo, hi = min(a, target), max(a, target)
        doors = sorted((r for r in rooms if lo < r[0][0] < hi), key=lambda r: r[0][0] * np.sign(target - a))
        for door, side, desk in doors:
            w.go(door)
            if rng.random() < p_room:
                w.go(door + [0.0, side])
                w.go(desk)
                w.go(door + [0.0, side])
                w.go(door)
        w.go((target, 0.0))
    xy = np.array(w.pts)
    return xy + rng.normal(0.0, noise_m, xy.shape)


def _in_frame(xy_world, rotation_rad, start_m):
    """World positions expressed in a walk frame with origin start_m and x axis at rotation_rad."""
    return (np.asarray(xy_world) - np.asarray(start_m)) @ _rot(rotation_rad)


@pytest.fixture(scope="module")
def office_pair():
    """(P, Q): two walks of one office, Q in the building frame, P in its own frame (same start)."""
    b = _office(0)
    q = TransitionMap.from_path(_office_walk(b, np.random.default_rng(0)))
    p = TransitionMap.from_path(_in_frame(_office_walk(b, np.random.default_rng(1)), 0.4, (0.0, 0.0)))
    return p, q


def _rotation_error_deg(found_rad, true_rad):
    return abs((math.degrees(found_rad - true_rad) + 180.0) % 360.0 - 180.0)


# -- per-hexagon and union identities ---------------------------------------------------------------------
def test_separable_terms_reproduce_kl_and_rate_per_hexagon():
    """h(u, v) = A(u) + B(v) + a(u) . b(v) equals eq. 37 (corrected) and the eq. 40 row term, for any u, v."""
    rng = np.random.default_rng(5)
    cu = rng.gamma(0.7, 3.0, (200, 6)) * (rng.random((200, 6)) < 0.6)
    cv = rng.gamma(0.7, 3.0, (200, 6)) * (rng.random((200, 6)) < 0.6)
    alpha_p, alpha_q = 0.8, 1.3
    u, v = cu + alpha_p, cv + alpha_q

    a_s, a = alignment_fft.p_terms("relative_map_entropy", cu, alpha_p)
    b_s, b = alignment_fft.q_terms("relative_map_entropy", cv, alpha_q)
    np.testing.assert_allclose(
        a_s + b_s + (a * b).sum(1), entropy.dirichlet_kl_nats(u, v), rtol=1e-11, atol=1e-11
    )

    a_s, a = alignment_fft.p_terms("relative_step_entropy_rate", cu, alpha_p)
    b_s, b = alignment_fft.q_terms("relative_step_entropy_rate", cv, alpha_q)
    pu = u / u.sum(1, keepdims=True)
    pv = v / v.sum(1, keepdims=True)
    row = u.sum(1) * (pu * np.log(pu / pv)).sum(1)  # pi_i (unnormalised) sum_j p_ij ln(p_ij / q_ij)
    np.testing.assert_allclose(a_s + b_s + (a * b).sum(1), row, rtol=1e-11, atol=1e-11)


def test_table_lookup_equals_direct_special_functions():
    """Integer counts use a lookup table; it must give digamma/gammaln of counts + alpha exactly."""
    counts = np.random.default_rng(2).integers(0, 40, (300, 6)).astype(float)
    for fn in (digamma, gammaln):
        np.testing.assert_array_equal(alignment_fft._at_counts(fn, counts, 0.8), fn(counts + 0.8))
        frac = counts * 0.37
        np.testing.assert_array_equal(alignment_fft._at_counts(fn, frac, 0.8), fn(frac + 0.8))


def test_union_split_identity_by_explicit_sets(office_pair):
    """sum_U h = sum_P h(u, vbar) + sum_Q h(ubar, v) - h0 |P n Q| + sum_{P n Q} da . db (module docstring)."""
    p, q = office_pair
    p = p.strengthened(1.7)
    q = TransitionMap(q.qr, q.counts, q.hex_radius_m, 0.55)
    for metric, reference in (
        ("relative_map_entropy", entropy.relative_map_entropy(p, q, "nats")),
        ("relative_step_entropy_rate", entropy.relative_step_entropy_rate(p, q, "nats")),
    ):
        a_s, a = alignment_fft.p_terms(metric, p.counts, p.alpha)
        a0_s, a0 = alignment_fft.p_terms(metric, np.zeros(6), p.alpha)
        b_s, b = alignment_fft.q_terms(metric, q.counts, q.alpha)
        b0_s, b0 = alignment_fft.q_terms(metric, np.zeros(6), q.alpha)
        h0 = a0_s[0] + b0_s[0] + a0[0] @ b0[0]
        rows_q = q.lookup(p.qr)
        both = rows_q >= 0
        total = (
            (a_s + b0_s[0] + a @ b0[0]).sum()
            + (a0_s[0] + b_s + b @ a0[0]).sum()
            - h0 * both.sum()
            + ((a[both] - a0) * (b[rows_q[both]] - b0)).sum()
        )
        if metric == "relative_step_entropy_rate":
            union = p.n_hexes + q.n_hexes - both.sum()
            total /= p.counts.sum() + 6 * p.alpha * union
        assert total == pytest.approx(float(reference), rel=1e-11)


# -- FFT search against the brute-force definition ----------------------------------------------------------
@pytest.mark.parametrize("metric", al.METRICS)
@pytest.mark.parametrize("variant", ["same_alpha", "other_alpha_fractional", "asymmetric_q"])
def test_fft_grid_equals_brute_force_grid(office_pair, metric, variant):
    """Every grid point of the FFT search equals the definition (entropy module) at that transform."""
    p, q = office_pair
    if variant == "other_alpha_fractional":
        p = TransitionMap(p.qr, p.counts * 1.37, p.hex_radius_m, 0.6)
        q = TransitionMap(q.qr, q.counts, q.hex_radius_m, 1.1)
    elif variant == "asymmetric_q":
        counts = q.counts.copy()
        counts[::7, 2] += 0.5  # one-sided extra counts: the fold of six channels onto three is invalid
        q = TransitionMap(q.qr, counts, q.hex_radius_m, q.alpha)
        assert not alignment_fft.is_symmetric(q)
    kw = dict(rotations_rad=[0.0, 0.4, 1.9, 2 * math.pi / 3], max_shift_m=2.0, metric=metric, units="nats")
    fast = al.align_maps(p, q, return_grid=True, **kw)
    slow = al.align_maps(p, q, return_grid=True, method="brute_force", **kw)
    assert np.array_equal(np.isnan(fast.grid.scores), np.isnan(slow.grid.scores))
    assert np.isfinite(slow.grid.scores).sum() == 4 * al.lattice_shifts(2.0, R_M)[2].sum()
    np.testing.assert_allclose(fast.grid.scores, slow.grid.scores, rtol=1e-9)
    assert (fast.rotation_rad, fast.dq, fast.dr) == (slow.rotation_rad, slow.dq, slow.dr)
    assert fast.score == pytest.approx(slow.score, rel=1e-12)


@pytest.mark.parametrize("metric", al.METRICS)
def test_fft_search_of_asymmetric_maps_equals_brute_force(office_pair, metric):
    """Without symmetric counts on either side no fold applies; the six-channel search is still exact."""
    p, q = office_pair
    cp, cq = p.counts.copy(), q.counts.copy()
    cp[::5, 4] += 1.0
    cq[::7, 1] += 0.5
    p_asym = TransitionMap(p.qr, cp, p.hex_radius_m, p.alpha)
    q_asym = TransitionMap(q.qr, cq, q.hex_radius_m, 0.9)
    assert not alignment_fft.is_symmetric(p_asym) and not alignment_fft.is_symmetric(q_asym)
    dq, dr, mask = al.lattice_shifts(2.0, R_M)
    moved = [p_asym, al._shifted(p_asym, 1, -1)]
    fast = alignment_fft.fft_search(moved, q_asym, p.alpha, dq, dr, mask, metric).full()
    slow = al._brute_force_grid(moved, q_asym, dq, dr, mask, metric)
    np.testing.assert_allclose(fast, slow, rtol=1e-9)


@pytest.mark.parametrize("metric", al.METRICS)
def test_single_precision_search_is_brute_force_to_1e_5_and_keeps_the_best_cells(office_pair, metric):
    """The path alignment's coarse pass (single=True) picks candidates only: its grid is brute force
    within 1e-5 relative (float32 transforms), and its 20 best cells score, in double precision, the
    20 best values (the shifted copies tie exactly, so the cells of a tie may come in another order)."""
    p, q = office_pair
    dq, dr, mask = al.lattice_shifts(3.0, R_M)
    moved = [p, al._shifted(p, 1, -1), al._shifted(p, -2, 1)]
    single = alignment_fft.fft_search(moved, q, p.alpha, dq, dr, mask, metric, single=True)
    double = alignment_fft.fft_search(moved, q, p.alpha, dq, dr, mask, metric)
    slow = al._brute_force_grid(moved, q, dq, dr, mask, metric)
    np.testing.assert_allclose(single.full(), slow, rtol=1e-5)
    assert np.nanmax(np.abs(single.full() - double.full())) > 0  # the float32 transforms did run
    picked = sorted(double.at(a, i, j) for a, i, j in single.best(20))
    np.testing.assert_allclose(picked, [double.at(a, i, j) for a, i, j in double.best(20)], rtol=1e-12)


@pytest.mark.parametrize("metric", al.METRICS)
def test_shifts_without_overlap_are_scored_exactly(metric):
    """Small maps, large search disk: shifts at which the maps cannot meet are outside the FFT box and get
    the no-overlap score; the whole grid still equals the definition point by point."""
    rng = np.random.default_rng(4)
    q = TransitionMap.from_path(np.cumsum(rng.normal(0, 0.5, (40, 2)), axis=0))
    p = TransitionMap.from_path(np.cumsum(rng.normal(0, 0.5, (30, 2)), axis=0), alpha=0.7)
    kw = dict(rotations_rad=[0.0, 0.9, 2.5], max_shift_m=9.0, metric=metric, return_grid=True)
    dq, dr, _ = al.lattice_shifts(9.0, R_M)
    rotated = [p.transformed(a) for a in kw["rotations_rad"]]
    mask = al.lattice_shifts(9.0, R_M)[2]
    box = alignment_fft.fft_search(rotated, q, p.alpha, dq, dr, mask, metric).inner.shape
    assert box[1] * box[2] < 0.8 * len(dq) * len(dr)  # a real outside region
    fast = al.align_maps(p, q, **kw)
    slow = al.align_maps(p, q, method="brute_force", **kw)
    np.testing.assert_allclose(fast.grid.scores, slow.grid.scores, rtol=1e-9)
    assert (fast.rotation_rad, fast.dq, fast.dr, fast.score) == (
        slow.rotation_rad,
        slow.dq,
        slow.dr,
        slow.score,
    )
    for prof_f, prof_s in ((fast.profile_x, slow.profile_x), (fast.profile_rotation, slow.profile_rotation)):
        np.testing.assert_allclose(prof_f.scores, prof_s.scores, rtol=1e-9)


def test_very_large_search_disk_keeps_the_optimum(office_pair):
    """A 150 m disk (as Turbo FeetSLAM may ask) costs no more FFT than the maps' extent and finds the same
    optimum as the 20 m search: far shifts have no overlap and score worse."""
    p, q = office_pair
    near = al.align_maps(p, q)
    far = al.align_maps(p, q, max_shift_m=150.0)
    assert (far.rotation_rad, far.dq, far.dr) == (near.rotation_rad, near.dq, near.dr)
    assert far.score == near.score
    assert far.profile_x.tx_m.min() < -149.0 and far.profile_x.tx_m.max() > 149.0


def test_fft_optimum_agrees_with_brute_force_full_search(office_pair):
    """Full default search (360 rotations x 20 m): the FFT value at the optimum equals the definition within
    1e-9, and a brute-force search of its neighbourhood (+-3 deg, +-3 m) finds the same optimum."""
    p, q = office_pair
    fast = al.align_maps(p, q)
    assert fast.search_score == pytest.approx(fast.score, rel=1e-9)
    moved = al.apply_alignment(p, fast)
    assert fast.score == pytest.approx(float(entropy.relative_map_entropy(moved, q)), rel=1e-12)
    near = fast.rotation_rad + np.deg2rad(np.arange(-3, 4))
    reach_m = math.hypot(fast.tx_m, fast.ty_m) + 3.0
    slow = al.align_maps(p, q, rotations_rad=near, max_shift_m=reach_m, method="brute_force", top_k=1)
    assert (slow.rotation_rad, slow.dq, slow.dr) == pytest.approx((fast.rotation_rad, fast.dq, fast.dr))
    assert slow.score == pytest.approx(fast.score, rel=1e-12)
    assert slow.search_score == pytest.approx(fast.search_score, rel=1e-9)


# -- recovery of known transforms ------------------------------------------------------------------------
@pytest.mark.parametrize("rotation_deg", [13.0, 37.0, 143.0, 180.0, 299.0])
@pytest.mark.parametrize("case", ["same_walk", "second_walk", "transformed_map"])
def test_recovers_known_rotation_and_translation(rotation_deg, case):
    """A map in a frame rotated by a known angle and shifted by a known (off-lattice) amount comes back
    within 2 deg and one hexagon. Q's frame is itself rotated by 10 deg, so the shift has x and y parts."""
    b = _office(0)
    theta_q, start_p = math.radians(10.0), np.array([8.0, 0.0])
    theta_p = math.radians(rotation_deg) + theta_q
    xy_q = _office_walk(b, np.random.default_rng(0))
    q = TransitionMap.from_path(_in_frame(xy_q, theta_q, (0.0, 0.0)))
    true_rot = theta_p - theta_q
    true_t = _rot(-theta_q) @ start_p  # P's start in Q's frame
    if case == "same_walk":
        p = TransitionMap.from_path(_in_frame(xy_q, theta_p, start_p))
    elif case == "second_walk":
        xy_p = _office_walk(b, np.random.default_rng(int(rotation_deg)), start_x_m=start_p[0])
        p = TransitionMap.from_path(_in_frame(xy_p, theta_p, start_p))
    else:  # Q's map itself moved by the inverse transform (re-discretised by TransitionMap.transformed)
        t_inv = -(_rot(-true_rot) @ true_t)
        p = q.transformed(-true_rot, t_inv[0], t_inv[1])
    result = al.align_maps(p, q)
    assert _rotation_error_deg(result.rotation_rad, true_rot) <= 2.0
    assert math.hypot(result.tx_m - true_t[0], result.ty_m - true_t[1]) <= SPACING_M


@pytest.mark.parametrize("metric", al.METRICS)
def test_exact_lattice_symmetry_is_undone_with_zero_divergence(office_pair, metric):
    """Rotating by 120 deg about a hexagon centre plus a lattice shift permutes the map exactly; the search
    finds the inverse, its divergence is 0 and the aligned map equals Q hexagon for hexagon."""
    _, q = office_pair
    tx, ty = hexgrid.hex_to_point(5, -3, R_M)
    p = q.transformed(2 * math.pi / 3, float(tx), float(ty))
    assert p.total_crossings() == pytest.approx(q.total_crossings())
    result = al.align_maps(p, q, metric=metric)
    assert _rotation_error_deg(result.rotation_rad, -2 * math.pi / 3) < 1e-9
    inv_t = -(_rot(-2 * math.pi / 3) @ np.array([float(tx), float(ty)]))
    assert (result.tx_m, result.ty_m) == pytest.approx(tuple(inv_t), abs=1e-9)
    assert abs(result.score) < 1e-9
    assert al.apply_alignment(p, result).equals(q)


def test_symmetric_corridor_has_secondary_minimum_near_pi():
    """Figure 14: rotating a corridor map about its start shows the best fit at the true angle and a local
    minimum half a turn away, where the corridor falls onto itself but the rooms do not."""
    b = _corridor(3)
    q = TransitionMap.from_path(_corridor_walk(b, np.random.default_rng(1)))
    theta = math.radians(25.0)
    p = TransitionMap.from_path(_in_frame(_corridor_walk(b, np.random.default_rng(2)), theta, (0.0, 0.0)))
    result = al.align_maps(p, q)
    assert _rotation_error_deg(result.rotation_rad, theta) <= 2.0
    prof = result.profile_rotation
    assert len(prof.values) == 360 and np.all(prof.tx_m == result.tx_m) and np.all(prof.ty_m == result.ty_m)
    off_pi = np.array([_rotation_error_deg(v, theta + math.pi) for v in prof.values])
    off_0 = np.array([_rotation_error_deg(v, theta) for v in prof.values])
    near = off_pi <= 5.0
    far = (off_pi > 15.0) & (off_0 > 15.0)
    local = prof.scores[near].min()
    assert _rotation_error_deg(prof.values[near][np.argmin(prof.scores[near])], theta + math.pi) <= 2.0
    assert local < 0.9 * prof.scores[far].min()  # a clear dip below every unrelated angle
    assert local > 1.1 * result.score  # but only a secondary minimum


def test_align_path_keeps_the_secondary_minimum_near_pi_as_a_candidate():
    """The corridor path: best candidate at the true angle; among the others, one half a turn away,
    each re-scored exactly (Turbo FeetSLAM tries the close ones in round 1)."""
    b = _corridor(3)
    q = TransitionMap.from_path(_corridor_walk(b, np.random.default_rng(1)))
    theta = math.radians(25.0)
    path = _in_frame(_corridor_walk(b, np.random.default_rng(2)), theta, (0.0, 0.0))
    res = al.align_path(path, q, max_shift_m=10.0)
    assert res.candidates[0] == (res.rotation_rad, res.tx_m, res.ty_m, res.score)
    assert _rotation_error_deg(res.rotation_rad, theta) <= 2.0
    scores = [c[3] for c in res.candidates]
    assert scores[0] == min(scores) and len(res.candidates) == 4 + 2  # refine_top + secondary_minima
    flips = [c for c in res.candidates[1:] if _rotation_error_deg(c[0], theta + math.pi) <= 3.0]
    assert flips and flips[0][3] > res.score
    a, x, y, score = flips[0]
    moved = TransitionMap.from_path(al._moved_path(path, a, np.zeros(2), np.array([x, y])))
    assert score == pytest.approx(float(entropy.relative_map_entropy(moved, q, "bits")), rel=1e-9)


# -- profiles, grid, search space ------------------------------------------------------------------------
def test_profiles_pass_through_optimum_and_match_definition(office_pair):
    p, q = office_pair
    result = al.align_maps(p, q, rotation_step_deg=5.0, max_shift_m=6.0, return_grid=True)
    g = result.grid
    a = int(np.argmin(np.abs(g.rotations_rad - result.rotation_rad)))
    px, py = result.profile_x, result.profile_y
    assert np.all(px.ty_m == result.ty_m) and np.all(px.values == px.tx_m) and np.all(np.diff(px.tx_m) > 0)
    assert np.all(np.abs(np.hypot(px.tx_m, px.ty_m)) <= 6.0 + 1e-9)
    dx = py.tx_m - result.tx_m
    assert np.all((np.abs(dx) < 1e-9) | (np.abs(dx - SPACING_M / 2) < 1e-9)) and np.all(np.diff(py.ty_m) > 0)
    for prof in (px, py, result.profile_rotation):
        hit = (
            (prof.tx_m == result.tx_m)
            & (prof.ty_m == result.ty_m)
            & (prof.rotation_rad == result.rotation_rad)
        )
        assert hit.sum() == 1 and prof.scores[hit][0] == pytest.approx(result.score, rel=1e-9)
        assert prof.scores.min() == pytest.approx(result.score, rel=1e-9)
    # Spot-check profile points against the definition at that transform.
    rotated = p.transformed(result.rotation_rad)
    for i in (0, len(px.values) // 3, len(px.values) - 1):
        dq, dr = hexgrid.point_to_hex(px.tx_m[i], px.ty_m[i], R_M)
        exact = entropy.relative_map_entropy(al._shifted(rotated, int(dq), int(dr)), q)
        assert px.scores[i] == pytest.approx(float(exact), rel=1e-9)
    assert np.nanmin(g.scores[a]) == pytest.approx(result.score, rel=1e-9)
    tx, ty = g.translations_m()
    assert np.array_equal(np.isnan(g.scores[0]), np.hypot(tx, ty) > 6.0 + 1e-9)


def test_search_space_disk_and_rotations():
    """The translation set is every lattice vector within max_shift_m (counted here by enumeration)."""
    dq, dr, mask = al.lattice_shifts(20.0, R_M)
    big = np.arange(-60, 61)
    x, y = hexgrid.hex_to_point(big[:, None], big[None, :], R_M)
    assert mask.sum() == (np.hypot(x, y) <= 20.0 + 1e-9).sum()
    tx, ty = hexgrid.hex_to_point(dq[:, None], dr[None, :], R_M)
    assert np.hypot(tx, ty)[mask].max() <= 20.0 + 1e-9
    assert mask.sum() / (math.pi * 20.0**2 / (1.5 * math.sqrt(3) * R_M**2)) == pytest.approx(1.0, abs=0.02)
    assert al.lattice_shifts(0.0, R_M)[2].sum() == 1
    rots = al.default_rotations_rad(1.0)
    assert len(rots) == 360 and rots[1] == pytest.approx(math.radians(1.0)) and rots[-1] < 2 * math.pi
    assert len(al.default_rotations_rad(7.0)) == 52


def test_units_pivot_and_json(office_pair):
    p, q = office_pair
    kw = dict(rotation_step_deg=10.0, max_shift_m=4.0)
    bits = al.align_maps(p, q, **kw)
    nats = al.align_maps(p, q, units="nats", **kw)
    assert bits.score == pytest.approx(nats.score / math.log(2), rel=1e-12)
    assert bits.units == "bits" and nats.units == "nats"
    # About another pivot (a hexagon centre): a 120 deg turn there plus a lattice shift is undone exactly.
    pivot = tuple(float(v) for v in hexgrid.hex_to_point(4, 2, R_M))
    tx, ty = (float(v) for v in hexgrid.hex_to_point(-2, 3, R_M))
    moved = q.transformed(2 * math.pi / 3, tx, ty, pivot_m=pivot)
    piv = al.align_maps(moved, q, pivot_m=pivot, **kw)
    assert piv.pivot_m == pivot and _rotation_error_deg(piv.rotation_rad, -2 * math.pi / 3) < 1e-9
    assert (piv.tx_m, piv.ty_m) == pytest.approx(tuple(-(_rot(-2 * math.pi / 3) @ [tx, ty])), abs=1e-9)
    assert abs(piv.score) < 1e-9 and al.apply_alignment(moved, piv).equals(q)
    off = al.align_maps(moved, q, **kw)  # about the origin the same turn needs an off-lattice shift
    assert off.score > 100.0
    doc = bits.to_json_dict()
    assert doc["relative_map_entropy"] == bits.score and doc["units"] == "bits"
    assert (doc["rotation_rad"], doc["tx_m"], doc["ty_m"]) == (bits.rotation_rad, bits.tx_m, bits.ty_m)
    assert len(doc["profile_rotation"]["score"]) == 36


def test_apply_alignment_equals_transformed_with_metres(office_pair):
    p, q = office_pair
    result = al.align_maps(p, q, rotation_step_deg=3.0, max_shift_m=5.0)
    direct = p.transformed(result.rotation_rad, result.tx_m, result.ty_m, result.pivot_m)
    assert al.apply_alignment(p, result).equals(direct)


def test_bad_arguments_raise(office_pair):
    p, q = office_pair
    with pytest.raises(ValueError, match="metric"):
        al.align_maps(p, q, metric="kl")
    with pytest.raises(ValueError, match="units"):
        al.align_maps(p, q, units="dB")
    with pytest.raises(ValueError, match="method"):
        al.align_maps(p, q, method="magic")
    with pytest.raises(ValueError, match="rotation_step_deg"):
        al.align_maps(p, q, rotation_step_deg=0.0)
    with pytest.raises(ValueError, match="max_shift_m"):
        al.align_maps(p, q, max_shift_m=-1.0)
    with pytest.raises(ValueError, match="empty"):
        al.align_maps(TransitionMap.empty(), q)
    with pytest.raises(ValueError, match="pivot_m"):
        al.align_maps(p, q, pivot_m=(0.0, math.nan))
    with pytest.raises(ValueError, match="rotations_rad"):
        al.align_maps(p, q, rotations_rad=[])
    other = TransitionMap.from_path(np.array([[0.0, 0.0], [3.0, 0.0]]), hex_radius_m=0.4)
    with pytest.raises(MapMismatchError):
        al.align_maps(other, q)


# -- the `feetslam align` command ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def map_files(tmp_path_factory, office_pair):
    p, q = office_pair
    d = tmp_path_factory.mktemp("align")
    save(p, d / "P.json")
    save(q, d / "Q.json")
    save(TransitionMap.from_path(np.array([[0.0, 0.0], [3.0, 0.0]]), hex_radius_m=0.4), d / "R04.json")
    return d


def test_cli_json_matches_engine_and_writes_aligned_map(map_files, office_pair, capsys):
    p, q = office_pair
    out = map_files / "aligned.json"
    argv = ["align", str(map_files / "P.json"), str(map_files / "Q.json"), "--json"]
    argv += ["--rotation-step-deg", "2", "--max-shift-m", "5", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    ref = al.align_maps(p, q, rotation_step_deg=2.0, max_shift_m=5.0)
    assert doc["units"] == "bits" and doc["metric"] == "relative_map_entropy"
    assert (doc["rotation_rad"], doc["tx_m"], doc["ty_m"]) == (ref.rotation_rad, ref.tx_m, ref.ty_m)
    assert doc["relative_map_entropy"] == pytest.approx(ref.score, rel=1e-12)
    assert len(doc["profile_rotation"]["score"]) == 180
    assert doc["profile_x"]["score"] == pytest.approx(ref.profile_x.scores.tolist(), rel=1e-12)
    aligned = load(out)
    assert aligned.equals(al.apply_alignment(p, ref))
    assert float(entropy.relative_map_entropy(aligned, q)) == pytest.approx(ref.score, rel=1e-12)


def test_cli_sub_cells_search_between_lattice_points_and_cost_their_square(map_files, office_pair, capsys):
    """``--sub-cells 2``: the engine's result with its offset inside the cell, the aligned map written
    by it; the job estimate (the API's bound on the work) grows by the square."""
    from app.engine import alignment_params as ap

    p, q = office_pair
    out = map_files / "aligned-sub.json"
    argv = ["align", str(map_files / "P.json"), str(map_files / "Q.json"), "--json", "--sub-cells", "2"]
    argv += ["--rotation-step-deg", "6", "--max-shift-m", "5", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    ref = al.align_maps(p, q, rotation_step_deg=6.0, max_shift_m=5.0, sub_cells=2)
    assert (doc["rotation_rad"], doc["tx_m"], doc["ty_m"]) == (ref.rotation_rad, ref.tx_m, ref.ty_m)
    assert doc["offset_m"] == list(ref.offset_m) and doc["offset_m"] != [0.0, 0.0]
    assert load(out).equals(p.transformed(ref.rotation_rad, ref.tx_m, ref.ty_m))
    one, four = (ap.estimate(ap.AlignParams(sub_cells=n), 0.5, 2000, 2000) for n in (1, 2))
    assert four.seconds == pytest.approx(4 * one.seconds) and four.memory_bytes == 2 * one.memory_bytes
    assert main(["align", str(map_files / "P.json"), str(map_files / "Q.json"), "--sub-cells", "9"]) == 2
    assert "--sub-cells: Input should be less than or equal to 4" in capsys.readouterr().err


def test_cli_text_output_nats_and_metric(map_files, office_pair, capsys):
    p, q = office_pair
    argv = ["align", str(map_files / "P.json"), str(map_files / "Q.json"), "--rotation-step-deg", "10"]
    argv += ["--max-shift-m", "3", "--metric", "relative_step_entropy_rate", "--units", "nats"]
    assert main(argv + ["--pivot-m", "1.5", "-2"]) == 0
    text = capsys.readouterr().out
    ref = al.align_maps(
        p,
        q,
        rotation_step_deg=10,
        max_shift_m=3,
        metric="relative_step_entropy_rate",
        units="nats",
        pivot_m=(1.5, -2),
    )
    assert f"{math.degrees(ref.rotation_rad):.3f} deg" in text and "about (1.5, -2) m" in text
    assert f"relative step entropy rate: {ref.score:.6f} nats" in text
    assert f"tx = {ref.tx_m:.3f} m, ty = {ref.ty_m:.3f} m" in text


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--rotation-step-deg", "0"], "--rotation-step-deg: Input should be greater than or equal to 0.1"),
        (["--max-shift-m", "nan"], "--max-shift-m: Input should be a finite number"),
        (["--pivot-m", "inf", "0"], "--pivot-m: Input should be a finite number"),
    ],
)
def test_cli_bad_numbers_exit_2_with_one_line(map_files, capsys, extra, message):
    assert main(["align", str(map_files / "P.json"), str(map_files / "Q.json"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and err.startswith("feetslam align: error:")


def test_cli_bad_files_exit_2_with_one_line(map_files, capsys):
    (map_files / "broken.json").write_text('{"format": "feetslam-hexmap", "version": 1, "hexes": 3}')
    cases = [
        ([str(map_files / "missing.json"), str(map_files / "Q.json")], "missing.json: cannot read the map"),
        ([str(map_files / "broken.json"), str(map_files / "Q.json")], "broken.json"),
        ([str(map_files / "R04.json"), str(map_files / "Q.json")], "different hexagon radii"),
    ]
    for files, message in cases:
        assert main(["align", *files, "--rotation-step-deg", "90", "--max-shift-m", "1"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err


def test_cli_runs_as_a_program(map_files):
    """The installed entry point path: `python -m app align ... --json` prints one JSON document."""
    cmd = [sys.executable, "-m", "app", "align", str(map_files / "P.json"), str(map_files / "Q.json")]
    run = subprocess.run(
        cmd + ["--json", "--rotation-step-deg", "45"], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout)
    assert set(doc) >= {"rotation_rad", "tx_m", "ty_m", "relative_map_entropy", "units", "profile_x"}
    assert doc["units"] == "bits" and len(doc["profile_rotation"]["rotation_rad"]) == 8


# -- the search's rotation kernel against the straightforward re-gridding ---------------------------------
def _regrid_by_nearest_midpoint(p, rotation_rad, pivot_m):
    """P rotated about pivot_m, each counted edge's count given to the grid edge whose midpoint is nearest
    its moved midpoint (searched over the 19 hexagons around it), plus the hexagons of the moved centres
    (nearest centre): the definition of TransitionMap.transformed, written as a plain loop."""
    rot = _rot(rotation_rad)
    pivot = np.asarray(pivot_m, float)
    apothem = 0.5 * math.sqrt(3.0) * R_M
    ring = [(dq, dr) for dq in range(-2, 3) for dr in range(-2, 3) if abs(dq + dr) <= 2]

    def around(xy):
        fq = (math.sqrt(3.0) / 3.0 * xy[0] - xy[1] / 3.0) / R_M
        fr = (2.0 / 3.0 * xy[1]) / R_M
        q0, r0 = round(fq), round(fr)
        for dq, dr in ring:
            yield q0 + dq, r0 + dr, np.array(hexgrid.hex_to_point(q0 + dq, r0 + dr, R_M))

    counts: dict[tuple[int, int], np.ndarray] = {}
    for (q, r), row in zip(p.qr.tolist(), p.counts, strict=True):
        centre = np.array(hexgrid.hex_to_point(q, r, R_M))
        moved_c = rot @ (centre - pivot) + pivot
        best = min(around(moved_c), key=lambda h: float(np.hypot(*(h[2] - moved_c))))
        counts.setdefault((best[0], best[1]), np.zeros(6))
        for k in range(3):
            if row[k] <= 0:
                continue
            mid = rot @ (centre + apothem * hexgrid.EDGE_NORMALS[k] - pivot) + pivot
            cands = [
                (float(np.hypot(*(c + apothem * hexgrid.EDGE_NORMALS[j] - mid))), hq, hr, j)
                for hq, hr, c in around(mid)
                for j in range(6)
            ]
            _, hq, hr, j = min(cands)
            counts.setdefault((hq, hr), np.zeros(6))[j] += row[k]
            nq, nr = hq + int(hexgrid.NEIGHBOUR_OFFSETS[j, 0]), hr + int(hexgrid.NEIGHBOUR_OFFSETS[j, 1])
            counts.setdefault((nq, nr), np.zeros(6))[(j + 3) % 6] += row[k]
    return counts


@pytest.mark.parametrize("pivot_m", [(0.0, 0.0), (3.3, -1.7)])
def test_rotation_kernel_equals_plain_regridding_and_transformed(office_pair, pivot_m):
    """The search's compiled rotation gives, bit for bit, TransitionMap.transformed, and both equal the
    re-gridding written as a plain nearest-midpoint loop (fractional counts, uncrossed hexagons kept)."""
    from app.engine import alignment_rotate

    p, _ = office_pair
    p = p.strengthened(1.37).with_hexes(np.array([[40, 3], [-7, 22]]))  # fractional, two uncrossed
    angles = [0.0, math.pi / 3, 0.4, 1.9, -2.6, 2 * math.pi / 3 + 1e-3, 5.0]
    fast = alignment_rotate.rotated_maps(p, angles, pivot_m)
    for a, moved in zip(angles, fast, strict=True):
        assert moved.equals(p.transformed(a, 0.0, 0.0, pivot_m)), a
        plain = _regrid_by_nearest_midpoint(p, a, pivot_m)
        assert sorted(plain) == [tuple(h) for h in moved.qr.tolist()], a
        np.testing.assert_allclose(np.array([plain[tuple(h)] for h in moved.qr.tolist()]), moved.counts)
        assert moved.counts.sum() == pytest.approx(p.counts.sum(), rel=1e-12)
    if pivot_m == (0.0, 0.0):  # 60 deg about a hexagon centre: a permutation of the hexagons
        assert fast[1].n_hexes == p.n_hexes and fast[1].counts.max() == pytest.approx(p.counts.max())
    assert fast[2].n_hexes > p.n_hexes  # 0.4 rad re-grids: edges split onto more hexagons
    many = np.random.default_rng(3).uniform(-7.0, 7.0, 60)
    for a, moved in zip(many, alignment_rotate.rotated_maps(p, many, pivot_m), strict=True):
        assert moved.equals(p.transformed(float(a), 0.0, 0.0, pivot_m)), a


def test_rotation_kernel_falls_back_for_a_huge_box(office_pair, monkeypatch):
    """A rotated map whose dense index box would be too large is rotated by TransitionMap.transformed."""
    from app.engine import alignment_rotate

    p, _ = office_pair
    monkeypatch.setattr(alignment_rotate, "MAX_BOX_CELLS", 10)
    moved = alignment_rotate.rotated_maps(p, [0.7], (1.0, 2.0))[0]
    assert moved.equals(p.transformed(0.7, 0.0, 0.0, (1.0, 2.0)))


def test_kl_terms_of_integer_counts_equal_direct_special_functions():
    """The compiled table pass for integer counts (the search's per-rotation terms) equals A(u), a(u)
    written with scipy's digamma/gammaln (eq. 37 corrected, separated), and counts it cannot take
    (fractional, beyond the table) give the same terms by the numpy path."""
    rng = np.random.default_rng(8)
    counts = rng.integers(0, 60, (400, 6)) * (rng.random((400, 6)) < 0.4)
    counts[0] = [4095, 0, 3, 0, 0, 4095]  # the table's largest entry and row total
    for c, alpha in ((counts.astype(float), 0.8), (counts.astype(float), 1.3), (counts * 0.37, 0.8)):
        big_a, a = alignment_fft.p_terms("relative_map_entropy", c, alpha)
        u = c + alpha
        u0 = u.sum(1)
        a_ref = digamma(u0)[:, None] - digamma(u)
        big_a_ref = gammaln(u0) - gammaln(u).sum(1) - (u * a_ref).sum(1)
        np.testing.assert_allclose(a, a_ref, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(big_a, big_a_ref, rtol=1e-11, atol=1e-11)  # as the identity test
    big = counts.astype(float)
    big[1, 2] = 5000.0  # beyond the table: numpy path
    big_a, a = alignment_fft.p_terms("relative_map_entropy", big, 0.8)
    assert a[1, 2] == pytest.approx(digamma(big[1].sum() + 4.8) - digamma(5000.8), rel=1e-13)


def test_best_candidates_equal_a_full_sort():
    """SearchScores.best (which skips rotations whose minimum cannot make the k best) gives the k lowest
    values of a full stable sort over every finite inner cell and one outside value per rotation, ties
    and +inf off-disk cells included, each at a cell on the disk that holds that value."""
    rng = np.random.default_rng(11)
    mask = np.ones((6, 5), bool)
    mask[0, 0] = mask[5, 4] = False
    for trial in range(30):
        inner = np.round(rng.normal(0.0, 1.0, (40, 4, 3)), 1 if trial % 2 else 6)  # coarse: many ties
        inner[rng.random(inner.shape) < 0.05] = np.inf
        outside = np.round(rng.normal(0.5, 1.0, 40), 1)
        scores = alignment_fft.search_scores(inner, 1, 1, outside, mask)
        ref = [float(v) for v in inner[np.isfinite(inner)]] + [float(v) for v in outside]
        ref.sort()
        full = scores.full()  # NaN off the disk
        for k in (1, 5, 8, 200):
            got = scores.best(k)
            assert [float(full[a, i, j]) for a, i, j in got] == ref[:k]
            assert all(mask[i, j] for _, i, j in got) and len(set(got)) == len(got)


def test_rotation_kernel_with_a_shift_equals_transformed(office_pair):
    """The rotation kernel adds a shift after the rotation exactly as TransitionMap.transformed does."""
    from app.engine import alignment_rotate

    p, _ = office_pair
    rng = np.random.default_rng(11)
    for pivot in [(0.0, 0.0), (3.3, -1.7)]:
        for shift in [(0.21, -0.13), (-0.43, 0.37), (7.9, 2.6)]:
            rotate = alignment_rotate.rotator(p, pivot, shift)
            for a in rng.uniform(-7.0, 7.0, 12):
                assert rotate(float(a)).equals(p.transformed(float(a), *shift, pivot)), (pivot, shift, a)


def test_sub_cell_search_equals_brute_force_and_finds_an_off_lattice_fit(office_pair):
    """With 2 x 2 shifts inside a cell, the FFT search and brute force (TransitionMap.transformed at every
    point) agree on the optimum and its score; the result's transform, offset included, is the map that
    was scored; and a map moved a quarter cell off the lattice is found exactly only with them."""
    p, q = office_pair
    near = np.deg2rad([-24.0, -23.0, -22.0])
    fast = al.align_maps(p, q, rotations_rad=near, max_shift_m=4.0, sub_cells=2)
    slow = al.align_maps(
        p, q, rotations_rad=near, max_shift_m=4.0, sub_cells=2, method="brute_force", top_k=1
    )
    assert (slow.rotation_rad, slow.dq, slow.dr) == pytest.approx((fast.rotation_rad, fast.dq, fast.dr))
    assert slow.offset_m == pytest.approx(fast.offset_m)
    assert slow.score == pytest.approx(fast.score, rel=1e-12)
    moved = p.transformed(fast.rotation_rad, fast.tx_m, fast.ty_m, fast.pivot_m)
    assert al.apply_alignment(p, fast).equals(moved)
    assert fast.score == pytest.approx(float(entropy.relative_map_entropy(moved, q)), rel=1e-12)
    offsets = al.sub_lattice_offsets(2, q.hex_radius_m)
    assert any(np.allclose(fast.offset_m, o) for o in offsets) and len(offsets) == 4
    # Q moved by a quarter of a lattice cell: the fit between lattice points scores lower than any on it
    b1 = np.array(hexgrid.hex_to_point(1, 0, q.hex_radius_m))
    b2 = np.array(hexgrid.hex_to_point(0, 1, q.hex_radius_m))
    off = 0.25 * b1 + 0.25 * b2
    q_off = q.transformed(0.0, float(off[0]), float(off[1]))
    on = al.align_maps(q, q_off, rotations_rad=[0.0], max_shift_m=3.0)
    between = al.align_maps(q, q_off, rotations_rad=[0.0], max_shift_m=3.0, sub_cells=2)
    assert between.score < on.score
    assert np.allclose([between.tx_m, between.ty_m], off) and between.score == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="sub_cells"):
        al.align_maps(p, q, sub_cells=0)
