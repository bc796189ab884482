"""Where to walk next (app/engine/suggestions.py): the expected entropy drop of a hexagon after k more
crossings from its posterior predictive, against brute force over every outcome (scipy's Dirichlet
entropy, the Dirichlet-multinomial pmf written out) and Monte Carlo with a seeded generator; the
frontier and thin hexagons and the areas on a small map whose answer is known."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats
from scipy.special import gammaln

from app.engine import entropy
from app.engine import suggestions as sg
from app.engine.hexgrid import hex_to_point
from app.engine.transition_map import TransitionMap


def _brute_force_expected_bits(u: np.ndarray, k: int) -> float:
    """E[h(Dir(u + X))], X ~ DirMult(k, u), by summing over every composition of k into len(u) parts."""
    u0 = u.sum()
    total, mass = 0.0, 0.0
    for x in itertools.product(range(k + 1), repeat=len(u)):
        if sum(x) != k:
            continue
        xa = np.array(x, np.float64)
        log_p = (
            gammaln(k + 1)
            - gammaln(xa + 1).sum()
            + gammaln(u0)
            - gammaln(u0 + k)
            + (gammaln(u + xa) - gammaln(u)).sum()
        )
        p = math.exp(log_p)
        mass += p
        total += p * stats.dirichlet(u + xa).entropy()
    assert mass == pytest.approx(1.0, abs=1e-12)
    return total / math.log(2.0)


@pytest.mark.parametrize(
    "u,k",
    [
        (np.full(6, 0.8), 0),
        (np.full(6, 0.8), 1),
        (np.full(6, 0.8), 4),
        (np.array([5.8, 0.8, 0.8, 3.8, 0.8, 0.8]), 3),
        (np.array([0.8, 2.3, 0.8, 0.8, 7.05, 1.2]), 5),  # fractional counts (eq. 9)
    ],
)
def test_expected_entropy_after_k_crossings_matches_brute_force(u, k):
    exact = sg.expected_entropy_after_nats(u, k) / math.log(2.0)
    assert float(exact) == pytest.approx(_brute_force_expected_bits(u, k), rel=1e-10, abs=1e-10)
    drop = sg.entropy_drop_bits(u, k)
    h0 = stats.dirichlet(u).entropy() / math.log(2.0)
    assert float(drop) == pytest.approx(h0 - _brute_force_expected_bits(u, k), abs=1e-9)
    assert drop >= 0.0


def test_expected_entropy_drop_matches_monte_carlo():
    """Draw p ~ Dir(u), x ~ Mult(k, p) (the posterior predictive), 40 000 times: the mean entropy of
    Dir(u + x) agrees with the exact value within 4 standard errors, for a few hexagons at once."""
    rng = np.random.default_rng(2026)
    us = np.array([[0.8] * 6, [10.8, 0.8, 0.8, 9.8, 0.8, 0.8], [1.3, 2.8, 0.8, 4.1, 0.8, 0.9]])
    k, n = 6, 40_000
    exact_bits = sg.expected_entropy_after_nats(us, k) / math.log(2.0)
    for u, want in zip(us, exact_bits, strict=True):
        p = rng.dirichlet(u, size=n)
        x = np.array([rng.multinomial(k, pi) for pi in p], np.float64)
        h = entropy.dirichlet_entropy_nats(u + x) / math.log(2.0)
        se = h.std(ddof=1) / math.sqrt(n)
        assert abs(h.mean() - want) < 4 * se, (u, h.mean(), want, se)


def test_the_gain_grows_with_crossings_and_shrinks_with_counts():
    u_prior = np.full(6, 0.8)
    gains = [float(sg.entropy_drop_bits(u_prior, k)) for k in (1, 2, 4, 8, 16)]
    assert all(b > a for a, b in zip(gains, gains[1:], strict=False))
    well = np.array([40.8, 0.8, 0.8, 40.8, 0.8, 0.8])
    assert sg.entropy_drop_bits(well, 4) < sg.entropy_drop_bits(u_prior, 4)
    with pytest.raises(ValueError, match="crossings"):
        sg.entropy_drop_bits(u_prior, -1)
    with pytest.raises(ValueError, match="finite and > 0"):
        sg.entropy_drop_bits(np.zeros(6), 1)


def _corridor_map(laps_east: int) -> TransitionMap:
    """A corridor of 10 hexagons along q (r = 0): the west half walked ``laps_east`` times up and down
    more than the east half, which was walked once."""
    q = np.arange(10)
    counts = np.zeros((10, 6))
    # edge 0 is towards (q + 1, r), edge 3 towards (q - 1, r)
    for i in range(9):
        n = laps_east * 2 if i < 4 else 1
        counts[i, 0] += n
        counts[i + 1, 3] += n
    return TransitionMap.from_arrays(np.stack([q, np.zeros(10, int)], 1), counts)


def test_layer_frontier_thin_and_areas_on_a_corridor():
    tmap = _corridor_map(10)
    res = sg.suggest(tmap, crossings=4, thin_max_count=4.0, area_radius_hexes=1)
    layer = res.layer
    # eq. 28 per hexagon, as scipy computes it; the map entropy eq. 26 their mean
    want = np.array([stats.dirichlet(u).entropy() for u in tmap.u()]) / math.log(2.0)
    np.testing.assert_allclose(layer.entropy_bits, want, rtol=1e-12)
    assert res.map_entropy_bits == pytest.approx(float(entropy.map_entropy(tmap)), rel=1e-12)
    np.testing.assert_array_equal(layer.total_count, tmap.counts.sum(axis=1))
    # every hexagon borders unvisited ones (walls); the exit mass over their edges (eq. 18) decides:
    # q = 0: 5 * 0.8 / 24.8 = 0.16, q = 1..3: 3.2 / 44.8, q = 4: 3.2 / 25.8 (walked often: not
    # frontier, total > 4: not thin); q = 5..8: 3.2 / 6.8 = 0.47, q = 9: 4.0 / 5.8 = 0.69 (frontier)
    assert layer.frontier.tolist() == [False] * 5 + [True] * 5
    assert not layer.thin.any()
    thin = sg.hex_layer(tmap, frontier_min_exit_prob=1.0, thin_max_count=4.0)
    assert thin.thin.tolist() == [False] * 5 + [True] * 5 and not thin.frontier.any()
    # gains: g_i = drop of hexagon i's entropy / N_h; the east hexagons gain most
    np.testing.assert_allclose(layer.expected_gain_bits, sg.entropy_drop_bits(tmap.u(), 4) / 10, rtol=1e-12)
    assert layer.expected_gain_bits[9] > layer.expected_gain_bits[0]
    # areas: seeds by gain, each with its candidate neighbours; the end hexagon (one walked edge, most
    # uncertain) seeds the first; every candidate in exactly one area
    rows = [r for a in res.areas for r in a.rows]
    assert sorted(rows) == sorted(np.flatnonzero(layer.frontier | layer.thin).tolist())
    first = res.areas[0]
    assert first.kind == "frontier" and 9 in first.rows
    gains = [a.expected_gain_bits for a in res.areas]
    assert gains == sorted(gains, reverse=True)
    for a in res.areas:
        assert a.expected_gain_bits == pytest.approx(float(layer.expected_gain_bits[list(a.rows)].sum()))
        x, y = hex_to_point(np.array([q for q, _ in a.qr]), np.array([r for _, r in a.qr]), tmap.hex_radius_m)
        assert (a.x_m, a.y_m) == pytest.approx((float(x.mean()), float(y.mean())))


def test_a_map_walked_more_gains_less_and_bad_input():
    """Ten times the counts (map strengthening, 5.1.3): every hexagon's gain is lower."""
    tmap = _corridor_map(3)
    strong = tmap.strengthened(10.0)
    assert np.all(sg.hex_layer(strong).expected_gain_bits < sg.hex_layer(tmap).expected_gain_bits)
    with pytest.raises(entropy.EmptyMapError):
        sg.suggest(TransitionMap.empty())
    with pytest.raises(ValueError, match="area_radius_hexes"):
        sg.suggest(tmap, area_radius_hexes=-1)
    with pytest.raises(ValueError, match="frontier_min_exit_prob"):
        sg.suggest(tmap, frontier_min_exit_prob=2.0)


def test_an_areas_gain_is_the_expected_drop_of_the_map_entropy_monte_carlo():
    """On the map of a simulated walk (app/engine/sim, "rooms", 200 steps): each of the best area's
    hexagons sees k crossings drawn from its posterior predictive (p ~ Dir(u_i), x ~ Mult(k, p)), the
    counts are added and the map entropy (eq. 26, app/engine/entropy.py) recomputed; over 3 000 draws
    the mean drop agrees with the area's expected gain within 4 standard errors."""
    from app.engine.sim.building_walks import simulate_building

    sim = simulate_building("rooms", 4, 200)
    tmap = TransitionMap.from_path(sim.truth.positions_m())
    k = 4
    res = sg.suggest(tmap, crossings=k)
    area = res.areas[0]
    rows = np.array(area.rows)
    before = float(entropy.map_entropy(tmap))
    assert before == pytest.approx(res.map_entropy_bits, rel=1e-12)
    rng = np.random.default_rng(11)
    drops = []
    for _ in range(3000):
        counts = tmap.counts.copy()
        for i in rows:
            counts[i] += rng.multinomial(k, rng.dirichlet(tmap.u()[i]))
        drops.append(before - float(entropy.map_entropy_from_counts(counts, tmap.alpha)))
    drops_a = np.array(drops)
    se = drops_a.std(ddof=1) / math.sqrt(len(drops_a))
    print(f"area of {len(rows)} hexagons: expected gain {area.expected_gain_bits:.5f} bits, "
          f"Monte Carlo {drops_a.mean():.5f} +/- {se:.5f}")  # fmt: skip
    assert abs(drops_a.mean() - area.expected_gain_bits) < 4 * se
    assert area.expected_gain_bits > 0 and len(res.areas) >= 2
