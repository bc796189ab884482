"""Tests of the map metrics (app/engine/entropy.py) against independent computations.

Oracles: scipy.stats.dirichlet (entropy, logpdf), Monte Carlo with a seeded Generator, a
Markov chain on the mapped hexagons plus one "outside" state solved numerically (pi P = pi, eq. 21),
and the paper's reference values (errata of shared/reference/README.md).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.special import digamma

from app.engine import entropy as E
from app.engine.transition_map import MapMismatchError, TransitionMap, common_hexes, weighted_sum

LN2 = math.log(2.0)
#: Neighbour offsets of edge k = 0..5, written out from the grid conventions (not imported).
OFFSETS = [(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)]


# -- map builders ----------------------------------------------------------------------------------
def _walk_map(seed: int, n_steps: int = 80, alpha: float = 0.8, step_m: float = 0.45) -> TransitionMap:
    """The map of a Gaussian random walk starting at the origin."""
    rng = np.random.default_rng(seed)
    xy_m = np.cumsum(np.vstack([[0.0, 0.0], rng.normal(0.0, step_m, (n_steps, 2))]), axis=0)
    return TransitionMap.from_path(xy_m, alpha=alpha)


def _crossings_map(seed: int, n_crossings: int = 40, alpha: float = 0.8, span: int = 3) -> TransitionMap:
    """Random symmetric map from random edge crossings with fractional weights (as after eq. 9)."""
    rng = np.random.default_rng(seed)
    q = rng.integers(-span, span + 1, n_crossings)
    r = rng.integers(-span, span + 1, n_crossings)
    k = rng.integers(0, 6, n_crossings)
    w = rng.gamma(1.0, 2.0, n_crossings)
    return TransitionMap.from_crossings(q, r, k, w, alpha=alpha)


def _shifted(tmap: TransitionMap, dq: int, dr: int) -> TransitionMap:
    """The same map moved by a whole lattice vector (dq, dr)."""
    return TransitionMap.from_arrays(tmap.qr + [dq, dr], tmap.counts, tmap.hex_radius_m, tmap.alpha)


def _corridor_map(seed: int = 7) -> TransitionMap:
    """A 20 m corridor along x walked back and forth six times, with two side rooms off it."""
    rng = np.random.default_rng(seed)
    pts = []
    for lap in range(6):
        xs_m = np.arange(0.0, 20.0, 0.35) if lap % 2 == 0 else np.arange(20.0, 0.0, -0.35)
        for x_m in xs_m:
            pts.append((x_m, 0.3 * math.sin(x_m) + rng.normal(0.0, 0.1)))
            room_x_m = {2: 7.0, 3: 14.0}.get(lap)
            if room_x_m is not None and abs(x_m - room_x_m) < 0.2:
                for y_m in np.arange(0.0, 4.0, 0.35):
                    pts.append((x_m + rng.normal(0.0, 0.1), y_m))
                for y_m in np.arange(4.0, 0.0, -0.35):
                    pts.append((x_m + 0.3 + rng.normal(0.0, 0.1), y_m))
    return TransitionMap.from_path(np.array(pts))


# -- independent oracles -----------------------------------------------------------------------------
def _scipy_hex_entropies_nats(tmap: TransitionMap) -> np.ndarray:
    return np.array([stats.dirichlet(row + tmap.alpha).entropy() for row in tmap.counts])


def _kl_reference_nats(u, v) -> float:
    """KL(Dir(u)||Dir(v)) = -h(Dir(u)) - E_u[ln f_v], from scipy's entropy and E_u[ln x_j]."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    e_log_x = digamma(u) - digamma(u.sum())
    log_b_v = sum(math.lgamma(x) for x in v) - math.lgamma(v.sum())
    cross_entropy = log_b_v - float(np.dot(v - 1.0, e_log_x))
    return cross_entropy - stats.dirichlet(u).entropy()


def _kl_monte_carlo_nats(u, v, rng: np.random.Generator, n: int) -> tuple[float, float]:
    """Monte Carlo estimate of KL(Dir(u)||Dir(v)) and its standard error."""
    x = rng.dirichlet(u, size=n)
    x = np.clip(x, 1e-300, None)
    x /= x.sum(axis=1, keepdims=True)
    log_ratio = stats.dirichlet.logpdf(x.T, u) - stats.dirichlet.logpdf(x.T, v)
    return float(log_ratio.mean()), float(log_ratio.std(ddof=1) / math.sqrt(n))


def _walk_chain(tmap: TransitionMap):
    """Random walk with conductances C_ij + alpha on the mapped hexagons plus one outside state.

    Returns the (n+1, n+1) transition matrix (last state = h_out, the "globe" of Figure 4) and the
    per-hexagon probabilities of crossing each of the six edges (n, 6).
    """
    n = tmap.n_hexes
    index = {(q, r): i for i, (q, r) in enumerate(tmap.qr.tolist())}
    conductance = np.zeros((n + 1, n + 1))
    edge_probs = np.zeros((n, 6))
    for i, (q, r) in enumerate(tmap.qr.tolist()):
        c = tmap.counts[i] + tmap.alpha
        for k, (dq, dr) in enumerate(OFFSETS):
            j = index.get((q + dq, r + dr), n)
            conductance[i, j] += c[k]
            if j == n:
                conductance[n, i] += c[k]
        edge_probs[i] = c / c.sum()
    transition = conductance / conductance.sum(axis=1, keepdims=True)
    return transition, edge_probs


def _stationary(transition: np.ndarray) -> np.ndarray:
    """Solve pi P = pi, sum(pi) = 1 by least squares (eq. 21)."""
    m = len(transition)
    a = np.vstack([transition.T - np.eye(m), np.ones((1, m))])
    b = np.zeros(m + 1)
    b[-1] = 1.0
    pi, *_ = np.linalg.lstsq(a, b, rcond=None)
    assert np.allclose(pi @ transition, pi, atol=1e-13)
    return pi


def _oracle_step_entropy_rate_nats(tmap: TransitionMap) -> float:
    transition, edge_probs = _walk_chain(tmap)
    pi = _stationary(transition)[:-1]
    pi /= pi.sum()
    return float(np.dot(pi, [stats.entropy(p) for p in edge_probs]))


def _oracle_relative_step_entropy_rate_nats(p: TransitionMap, q: TransitionMap) -> float:
    p_pad, q_pad = common_hexes([p, q])
    transition, p_edges = _walk_chain(p_pad)
    _, q_edges = _walk_chain(q_pad)
    pi = _stationary(transition)[:-1]
    pi /= pi.sum()
    return float(np.dot(pi, [stats.entropy(a, b) for a, b in zip(p_edges, q_edges, strict=True)]))


# -- map entropy (eqs. 26, 28) ------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_hex_entropies_match_scipy_dirichlet(seed):
    tmap = _walk_map(seed, alpha=[0.8, 1.0, 0.5, 2.0][seed])
    expected_nats = _scipy_hex_entropies_nats(tmap)
    np.testing.assert_allclose(E.hex_entropies(tmap, "nats"), expected_nats, rtol=0, atol=1e-12)
    np.testing.assert_allclose(E.hex_entropies(tmap), expected_nats / LN2, rtol=0, atol=1e-12)
    assert E.map_entropy(tmap, "nats") == pytest.approx(expected_nats.mean(), abs=1e-12)
    assert E.map_entropy(tmap) == pytest.approx(expected_nats.mean() / LN2, abs=1e-12)


def test_hex_entropies_fractional_counts_match_scipy():
    maps = [_walk_map(s) for s in range(3)]
    posterior = weighted_sum(maps, [0.5, 0.3, 0.2])  # eq. 9: fractional counts
    assert np.any(posterior.counts != np.round(posterior.counts))
    expected_nats = _scipy_hex_entropies_nats(posterior)
    np.testing.assert_allclose(E.hex_entropies(posterior, "nats"), expected_nats, rtol=0, atol=1e-12)
    rng = np.random.default_rng(11)
    counts = rng.gamma(0.7, 5.0, (200, 6)) * (rng.random((200, 6)) < 0.6)
    expected = [stats.dirichlet(row + 0.37).entropy() for row in counts]
    np.testing.assert_allclose(E.dirichlet_entropy_nats(counts + 0.37), expected, rtol=0, atol=1e-12)
    assert E.map_entropy_from_counts(counts, 0.37, "nats") == pytest.approx(np.mean(expected), abs=1e-12)


def test_per_edge_alpha_broadcasts():
    counts = np.array([[3.0, 0, 1, 0, 2, 0], [0, 0, 0, 0, 0, 0]])
    alpha = np.array([0.5, 0.8, 1.0, 1.2, 0.7, 0.9])
    expected = [stats.dirichlet(row + alpha).entropy() for row in counts]
    assert E.map_entropy_from_counts(counts, alpha, "nats") == pytest.approx(np.mean(expected), abs=1e-12)


def test_reference_values_of_unvisited_hexagons():
    """Erratum 1: u = 1 gives -ln 120 nats = -6.9069 bits; alpha 0.8 gives -4.8800 nats = -7.0403 bits."""
    one = TransitionMap.from_arrays([[0, 0]], [[0.0] * 6], alpha=1.0)
    assert E.map_entropy(one, "nats") == pytest.approx(-math.log(120.0), abs=1e-13)
    assert E.map_entropy(one) == pytest.approx(-6.9069, abs=5e-5)
    prior = TransitionMap.from_arrays([[5, -2], [6, -2]], np.zeros((2, 6)), alpha=0.8)
    assert E.map_entropy(prior, "nats") == pytest.approx(-4.8800, abs=5e-5)
    assert E.map_entropy(prior, "bits") == pytest.approx(-7.0403, abs=5e-5)
    np.testing.assert_allclose(E.hex_entropies(prior), [-7.0403] * 2, atol=5e-5)


def test_visiting_lowers_the_map_entropy_below_the_prior():
    tmap = _walk_map(5)
    prior_bits = E.map_entropy(TransitionMap(tmap.qr, np.zeros_like(tmap.counts)))
    assert prior_bits == pytest.approx(-7.0403, abs=5e-5)
    assert E.map_entropy(tmap) < prior_bits - 0.5
    visited = tmap.counts.sum(axis=1) > 0
    assert np.all(E.hex_entropies(tmap)[visited] < prior_bits)


def test_strengthening_lowers_map_entropy_linearly_in_log_factor():
    """Figure 7: for factors 100..1e5, h is linear in ln(factor) with a negative slope.

    Asymptotically each hexagon with C_i > 0 and m_i non-zero edges concentrates as 1/sqrt(f) in the
    (m_i - 1) directions among its used edges and as 1/f in its 6 - m_i unused ones:
    dh_i/d ln f -> -(m_i - 1)/2 - (6 - m_i) = (m_i + 1)/2 - 6 nats; unvisited hexagons stay constant.
    """
    tmap = _walk_map(3, n_steps=600, step_m=0.4)
    factors = np.logspace(2.0, 5.0, 13)
    h_bits = np.array([E.map_entropy(tmap.strengthened(f)) for f in factors])
    design = np.vstack([np.log(factors), np.ones_like(factors)]).T
    coef, *_ = np.linalg.lstsq(design, h_bits, rcond=None)
    slope_bits = coef[0]
    residual_bits = h_bits - design @ coef
    assert slope_bits < 0
    assert np.abs(residual_bits).max() < 2e-3 * (h_bits.max() - h_bits.min())
    used = tmap.counts > 0
    visited = used.any(axis=1)
    m = used.sum(axis=1)[visited]
    asymptotic_slope_nats = ((m + 1) / 2 - 6).sum() / tmap.n_hexes
    assert slope_bits * LN2 == pytest.approx(asymptotic_slope_nats, rel=1e-2)
    # Far out the local slope converges to the derived one.
    h_far = [E.map_entropy(tmap.strengthened(f), "nats") for f in (1e7, 1e8)]
    assert (h_far[1] - h_far[0]) / math.log(10.0) == pytest.approx(asymptotic_slope_nats, rel=1e-5)


# -- step entropy rate (eq. 32) -------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_step_entropy_rate_matches_stationary_random_walk(seed):
    builders = [_walk_map(seed, n_steps=40), _crossings_map(seed, alpha=[0.8, 0.3, 1.5][seed % 3])]
    for tmap in builders:
        expected_nats = _oracle_step_entropy_rate_nats(tmap)
        assert E.step_entropy_rate(tmap, "nats") == pytest.approx(expected_nats, abs=1e-10)
        assert E.step_entropy_rate(tmap) == pytest.approx(expected_nats / LN2, abs=1e-10)


def test_step_entropy_rate_maximum_is_log2_6_bits_for_uniform_maps():
    uniform = TransitionMap.from_arrays([[0, 0], [1, 0], [0, 1]], np.full((3, 6), 2.5))
    assert E.step_entropy_rate(uniform) == pytest.approx(math.log2(6.0), abs=1e-14)
    assert E.step_entropy_rate(uniform, "nats") == pytest.approx(math.log(6.0), abs=1e-14)
    for seed in range(5):
        tmap = _crossings_map(seed)
        rate_bits = E.step_entropy_rate(tmap)
        assert 0.0 < rate_bits < math.log2(6.0) - 1e-3


def test_step_entropy_rate_from_counts_weights_rows_by_their_totals():
    counts = np.array([[10.0, 0, 0, 10.0, 0, 0], [0, 0, 0, 0, 0, 0]])
    u = counts + 0.8
    row_h_bits = [stats.entropy(row, base=2) for row in u]
    pi = u.sum(axis=1) / u.sum()
    expected_bits = float(np.dot(pi, row_h_bits))
    assert E.step_entropy_rate_from_counts(counts, 0.8) == pytest.approx(expected_bits, abs=1e-14)


# -- relative map entropy (eqs. 35, 37) ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("u", "v"),
    [
        ([1.8, 0.8, 0.8, 5.8, 0.8, 0.8], [0.8] * 6),
        ([0.8] * 6, [3.8, 0.8, 1.8, 2.8, 0.8, 0.8]),
        ([2.3, 1.1, 0.9, 4.2, 1.5, 0.7], [1.0, 2.0, 3.0, 1.5, 0.9, 1.1]),
        ([12.8, 0.8, 0.8, 11.8, 0.8, 0.8], [10.8, 0.8, 0.8, 12.8, 1.8, 0.8]),
    ],
)
def test_dirichlet_kl_matches_monte_carlo(u, v):
    rng = np.random.default_rng(2024)
    mc_nats, se_nats = _kl_monte_carlo_nats(u, v, rng, 200_000)
    kl_nats = float(E.dirichlet_kl_nats(u, v))
    assert abs(kl_nats - mc_nats) < 4.0 * se_nats
    assert kl_nats == pytest.approx(_kl_reference_nats(u, v), abs=1e-11)


def test_relative_map_entropy_matches_monte_carlo_over_the_union():
    p = _walk_map(1, n_steps=6)
    q = _walk_map(2, n_steps=6, alpha=1.0)
    p_pad, q_pad = common_hexes([p, q])
    assert p_pad.n_hexes > max(p.n_hexes, q.n_hexes)  # the union matters
    rng = np.random.default_rng(99)
    estimates = [
        _kl_monte_carlo_nats(cu + p.alpha, cv + q.alpha, rng, 40_000)
        for cu, cv in zip(p_pad.counts, q_pad.counts, strict=True)
    ]
    mc_nats = sum(e for e, _ in estimates)
    se_nats = math.sqrt(sum(s * s for _, s in estimates))
    rel_nats = E.relative_map_entropy(p, q, "nats")
    assert abs(rel_nats - mc_nats) < 4.0 * se_nats
    reference_nats = sum(
        _kl_reference_nats(cu + p.alpha, cv + q.alpha)
        for cu, cv in zip(p_pad.counts, q_pad.counts, strict=True)
    )
    assert rel_nats == pytest.approx(reference_nats, abs=1e-10)
    assert E.relative_map_entropy(p, q) == pytest.approx(reference_nats / LN2, abs=1e-10)


_param = st.floats(0.05, 60.0, allow_nan=False, allow_infinity=False)
_factor = st.one_of(st.just(1.0), st.floats(0.5, 0.99), st.floats(1.01, 2.0))


@settings(max_examples=300, deadline=None)
@given(u=st.lists(_param, min_size=6, max_size=6), factors=st.lists(_factor, min_size=6, max_size=6))
def test_dirichlet_kl_is_zero_iff_equal_and_positive_otherwise(u, factors):
    u = np.array(u)
    v = u * np.array(factors)
    kl = float(E.dirichlet_kl_nats(u, v))
    if np.array_equal(u, v):
        assert kl == 0.0
    else:
        assert kl > 0.0
        assert kl == pytest.approx(_kl_reference_nats(u, v), rel=1e-6, abs=1e-10)


def test_relative_entropies_of_a_map_with_itself_are_zero():
    for tmap in (_walk_map(4), _crossings_map(4), _corridor_map()):
        assert E.relative_map_entropy(tmap, tmap) == 0.0
        assert E.relative_step_entropy_rate(tmap, tmap) == 0.0
        copy = TransitionMap(tmap.qr.copy(), tmap.counts.copy(), tmap.hex_radius_m, tmap.alpha)
        assert E.relative_map_entropy(tmap, copy, "nats") == 0.0


def test_corridor_relative_map_entropy_is_smallest_at_zero_shift():
    """Figures 12-13: shifting a corridor map along or across the corridor raises d_KL from 0."""
    corridor = _corridor_map()
    along = {s: E.relative_map_entropy(_shifted(corridor, s, 0), corridor) for s in (-3, -2, -1, 1, 2, 3)}
    across = {s: E.relative_map_entropy(_shifted(corridor, 0, s), corridor) for s in (-3, -2, -1, 1, 2, 3)}
    assert all(value > 10.0 for value in [*along.values(), *across.values()])
    # The corridor still overlaps itself when moved along it: the first step costs less along than across.
    assert along[1] < across[1] and along[-1] < across[-1]
    assert along[1] < along[2] and along[-1] < along[-2]
    for dq in range(-3, 4):
        for dr in range(-3, 4):
            if (dq, dr) != (0, 0):
                shifted = _shifted(corridor, dq, dr)
                assert E.relative_map_entropy(shifted, corridor) > 10.0
                assert E.relative_step_entropy_rate(shifted, corridor) > 0.01


# -- relative step entropy rate (eq. 40) ----------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_relative_step_entropy_rate_matches_stationary_random_walk(seed):
    pairs = [
        (_walk_map(seed, n_steps=30), _walk_map(seed + 100, n_steps=30, alpha=1.2)),
        (_crossings_map(seed, alpha=0.5), _crossings_map(seed + 50)),
    ]
    for p, q in pairs:
        expected_nats = _oracle_relative_step_entropy_rate_nats(p, q)
        assert expected_nats > 0
        assert E.relative_step_entropy_rate(p, q, "nats") == pytest.approx(expected_nats, abs=1e-10)
        assert E.relative_step_entropy_rate(p, q) == pytest.approx(expected_nats / LN2, abs=1e-10)


# -- edge cases ------------------------------------------------------------------------------------------
def test_empty_map_has_no_map_entropy_or_step_entropy_rate():
    empty = TransitionMap.empty()
    with pytest.raises(E.EmptyMapError, match="empty map"):
        E.map_entropy(empty)
    with pytest.raises(E.EmptyMapError, match="empty map"):
        E.step_entropy_rate(empty, "nats")
    assert issubclass(E.EmptyMapError, ValueError)
    assert E.hex_entropies(empty).shape == (0,)
    with pytest.raises(E.EmptyMapError):
        E.map_entropy_from_counts(np.zeros((0, 6)), 0.8)


def test_relative_entropies_of_empty_maps():
    empty = TransitionMap.empty()
    assert E.relative_map_entropy(empty, empty) == 0.0
    assert E.relative_step_entropy_rate(empty, TransitionMap.empty(alpha=1.0)) == 0.0
    tmap = _walk_map(8, n_steps=10)
    expected_nats = sum(_kl_reference_nats(np.full(6, 0.8), row + 0.8) for row in tmap.counts)
    assert E.relative_map_entropy(empty, tmap, "nats") == pytest.approx(expected_nats, abs=1e-10)
    assert E.relative_step_entropy_rate(empty, tmap, "nats") == pytest.approx(
        _oracle_relative_step_entropy_rate_nats(empty.with_hexes(tmap.qr), tmap), abs=1e-10
    )


def test_single_hexagon_map():
    counts = np.array([[4.0, 0.0, 2.5, 1.0, 0.0, 0.0]])
    one = TransitionMap.from_arrays([[3, 4]], counts, alpha=0.8)
    u = counts[0] + 0.8
    assert E.map_entropy(one, "nats") == pytest.approx(stats.dirichlet(u).entropy(), abs=1e-12)
    assert E.step_entropy_rate(one) == pytest.approx(stats.entropy(u, base=2), abs=1e-13)
    assert E.step_entropy_rate(one, "nats") == pytest.approx(_oracle_step_entropy_rate_nats(one), abs=1e-12)
    other = TransitionMap.from_arrays([[3, 4]], [[0.0, 1.0, 0.0, 0.0, 0.0, 3.0]], alpha=0.8)
    v = other.counts[0] + 0.8
    assert E.relative_map_entropy(one, other, "nats") == pytest.approx(_kl_reference_nats(u, v), abs=1e-12)
    expected_rate_nats = stats.entropy(u, v)  # KL of the normalised edge probabilities
    assert E.relative_step_entropy_rate(one, other, "nats") == pytest.approx(expected_rate_nats, abs=1e-12)


def test_different_radius_is_refused():
    p = _walk_map(1)
    q = TransitionMap(p.qr, p.counts, hex_radius_m=0.25, alpha=p.alpha)
    with pytest.raises(MapMismatchError, match="radi"):
        E.relative_map_entropy(p, q)
    with pytest.raises(MapMismatchError, match="radi"):
        E.relative_step_entropy_rate(p, q)


def test_different_alpha_keeps_each_maps_prior():
    p = _walk_map(2)
    q = TransitionMap(p.qr, p.counts, p.hex_radius_m, alpha=1.5)
    expected_nats = sum(_kl_reference_nats(row + 0.8, row + 1.5) for row in p.counts)
    assert expected_nats > 0
    assert E.relative_map_entropy(p, q, "nats") == pytest.approx(expected_nats, abs=1e-10)
    assert E.relative_step_entropy_rate(p, q, "nats") == pytest.approx(
        _oracle_relative_step_entropy_rate_nats(p, q), abs=1e-10
    )


@pytest.mark.parametrize("seed", range(3))
def test_union_padding_matches_common_hexes(seed):
    p, q = _walk_map(seed, n_steps=50), _walk_map(seed + 10, n_steps=50, alpha=0.6)
    keys, u, v = E.union_params(p, q)
    p_pad, q_pad = common_hexes([p, q])
    np.testing.assert_array_equal(keys, p_pad.keys)
    np.testing.assert_array_equal(u, p_pad.counts + 0.8)
    np.testing.assert_array_equal(v, q_pad.counts + 0.6)
    expected_nats = sum(_kl_reference_nats(a, b) for a, b in zip(u, v, strict=True))
    assert E.relative_map_entropy(p, q, "nats") == pytest.approx(expected_nats, abs=1e-9)


# -- units -------------------------------------------------------------------------------------------------
def test_units_are_checked_and_labelled():
    p, q = _walk_map(1), _walk_map(2)
    single = [E.map_entropy, E.step_entropy_rate]
    double = [E.relative_map_entropy, E.relative_step_entropy_rate]
    for func, args in [*[(f, (p,)) for f in single], *[(f, (p, q)) for f in double]]:
        bits = func(*args)
        nats = func(*args, units="nats")
        assert bits.units == "bits" and nats.units == "nats"
        assert float(bits) == pytest.approx(float(nats) / LN2, rel=1e-14)
        assert nats.to("bits") == pytest.approx(float(bits), rel=1e-14)
        with pytest.raises(ValueError, match="'bits', 'nats'"):
            func(*args, units="shannons")
    with pytest.raises(ValueError, match="'bits', 'nats'"):
        E.hex_entropies(p, "Bits")
    with pytest.raises(ValueError, match="'bits', 'nats'"):
        E.map_entropy(TransitionMap.empty(), units="dits")  # units are checked before emptiness
    value = E.map_entropy(p, "nats")
    assert pickle.loads(pickle.dumps(value)) == value and pickle.loads(pickle.dumps(value)).units == "nats"


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError, match="> 0"):
        E.dirichlet_entropy_nats([1.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="> 0"):
        E.dirichlet_kl_nats(np.ones(6), [1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="alpha"):
        E.map_entropy_from_counts(np.zeros((2, 6)), 0.0)
    with pytest.raises(ValueError, match="counts"):
        E.step_entropy_rate_from_counts(np.full((2, 6), np.nan), 0.8)
    with pytest.raises(ValueError, match="shape"):
        E.map_entropy_from_counts(np.zeros((2, 5)), 0.8)


def test_kl_for_large_counts():
    """Large (strengthened) counts keep the KL finite, non-negative and equal to the reference."""
    u = np.array([5e4, 0.8, 0.8, 4.9e4, 10.8, 0.8])
    v = np.array([4.8e4, 0.8, 1.8, 5.1e4, 8.8, 0.8])
    kl = float(E.dirichlet_kl_nats(u, v))
    assert kl > 0 and math.isfinite(kl)
    assert kl == pytest.approx(_kl_reference_nats(u, v), rel=1e-7)
