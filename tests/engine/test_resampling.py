"""Resampling schemes: unbiasedness (Monte Carlo), systematic offspring bounds, weight helpers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp, softmax

from app.engine import resampling as rs

SCHEMES = sorted(rs.SCHEMES)


def _weights(n=7, seed=0):
    w = np.random.default_rng(seed).gamma(0.7, size=n)
    w[2] = 0.0
    return w / w.sum()


@pytest.mark.parametrize("scheme", SCHEMES)
def test_unbiased_offspring_counts_monte_carlo(scheme):
    W = _weights()
    n, reps = len(W), 20000
    rng = np.random.default_rng(1)
    counts = np.zeros(n)
    for _ in range(reps):
        counts += np.bincount(rs.resample(scheme, W, n, rng), minlength=n)
    mean = counts / reps
    # Standard error of a mean offspring count is at most sqrt(n W (1 - W) / reps) < 0.01.
    np.testing.assert_allclose(mean, n * W, atol=0.04)
    assert mean[2] == 0.0  # a zero-weight particle is never drawn


@pytest.mark.parametrize("scheme", SCHEMES)
def test_ancestors_sorted_in_range_and_seeded(scheme):
    W = _weights(50, seed=3)
    a = rs.resample(scheme, W, 80, np.random.default_rng(5))
    b = rs.resample(scheme, W, 80, np.random.default_rng(5))
    assert a.dtype == np.int64 and len(a) == 80
    assert np.all(np.diff(a) >= 0) and a.min() >= 0 and a.max() < 50
    np.testing.assert_array_equal(a, b)


def test_systematic_offspring_is_floor_or_ceil():
    W = _weights(40, seed=4)
    rng = np.random.default_rng(2)
    for _ in range(200):
        c = np.bincount(rs.systematic(W, 40, rng), minlength=40)
        assert np.all(c >= np.floor(40 * W) - 1e-9) and np.all(c <= np.ceil(40 * W) + 1e-9)


def test_residual_keeps_the_integer_parts():
    W = _weights(10, seed=6)
    c = np.bincount(rs.residual(W, 10, np.random.default_rng(0)), minlength=10)
    assert np.all(c >= np.floor(10 * W)) and c.sum() == 10


def test_weight_helpers_against_scipy():
    lw = np.random.default_rng(0).normal(0, 300, size=100)  # far beyond exp's range
    np.testing.assert_allclose(rs.exp_and_normalise(lw), softmax(lw), rtol=1e-12)
    assert rs.log_mean_exp(lw) == pytest.approx(logsumexp(lw) - np.log(100), rel=1e-12)
    W = softmax(np.random.default_rng(1).normal(size=30))
    assert rs.ess(W) == pytest.approx(np.sum(W) ** 2 / np.sum(W**2))
    assert rs.ess(np.full(30, 1 / 30)) == pytest.approx(30.0)
    assert rs.ess(np.eye(30)[3]) == pytest.approx(1.0)


def test_bad_weights_and_scheme_rejected():
    rng = np.random.default_rng(0)
    for bad in ([], [0.0, 0.0], [0.5, np.nan], [1.0, -0.1]):
        with pytest.raises(ValueError):
            rs.systematic(bad, 3, rng)
    with pytest.raises(ValueError, match="unknown resampling scheme"):
        rs.resample("bogus", [1.0], 1, rng)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40),
    st.lists(st.floats(0.0, 1.0, exclude_max=True), min_size=1, max_size=60),
)
def test_inverse_cdf_matches_searchsorted(w, u):
    """The linear-merge kernel gives np.searchsorted's indices, never a zero-weight particle."""
    W = np.array(w)
    if W.sum() == 0:
        W[0] = 1.0
    su = np.sort(np.array(u + [np.nextafter(1.0, 0.0)]))
    cs = np.cumsum(W)
    want = np.minimum(np.searchsorted(cs, su * cs[-1], side="right"), np.flatnonzero(W)[-1])
    got = rs.inverse_cdf(su, W)
    assert np.array_equal(got, want)
    assert np.all(W[got] > 0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 29), min_size=30, max_size=30))
def test_survivors_in_place_keeps_the_multiset_and_the_survivors(drawn):
    anc = np.sort(np.array(drawn))
    out = rs.survivors_in_place(anc)
    assert np.array_equal(np.sort(out), anc)
    drawn_set = set(anc.tolist())
    for i in range(30):
        assert (out[i] == i) == (i in drawn_set)
    dropped = [i for i in range(30) if i not in drawn_set]
    extras = out[dropped]
    assert np.all(np.diff(extras) >= 0)  # extra copies fill the dropped slots in increasing order
