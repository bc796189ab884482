"""app/engine/normal.py: the ziggurat turns raw 64-bit words into N(0, 1) deviates (checked against scipy)."""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate, stats

from app.engine import normal as N


def _normals(n: int, seed: int = 0) -> np.ndarray:
    words = np.random.default_rng(seed).bit_generator.random_raw(n)
    out = np.empty(n)
    N.normals_from_words(words, out)
    return out


def test_layers_have_equal_area_and_the_base_holds_the_tail():
    """Marsaglia-Tsang: layer i (1..254) is the rectangle of width x_i+1 between f(x_i+1) and f(x_i), the
    top one of width x_1 under f(0) = 1, the base the strip [0, r] x [0, f(r)] with the tail beyond r;
    each has area v (the tail by scipy's quadrature)."""
    x = N.WI * 2.0**52
    v = N._V
    np.testing.assert_allclose(N.FI[1:], np.exp(-0.5 * x[1:] ** 2), rtol=1e-12)
    assert x[255] == N._R and np.all(np.diff(x[1:]) > 0)
    np.testing.assert_allclose(x[2:] * (N.FI[1:-1] - N.FI[2:]), v, rtol=1e-9)
    assert abs(x[1] * (1.0 - N.FI[1]) - v) < 1e-6 * v  # r is the root that makes the top layer fit
    tail = integrate.quad(lambda t: math.exp(-0.5 * t * t), N._R, np.inf)[0]
    assert abs(N._R * math.exp(-0.5 * N._R**2) + tail - v) < 1e-9 * v
    assert x[0] == np.float64(v / math.exp(-0.5 * N._R**2))  # the base's width, tail included
    # acceptance thresholds: the share of a layer that lies under the next one down
    np.testing.assert_allclose(N.KI[2:].astype(float), (x[1:-1] / x[2:]) * 2.0**52, rtol=1e-12)
    assert N.KI[1] == 0 and float(N.KI[0]) == np.floor(N._R / x[0] * 2.0**52)


def test_deviates_are_standard_normal_by_ks_moments_and_tails():
    z = _normals(2_000_000)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    se = 1 / math.sqrt(len(z))
    assert abs(z.mean()) < 4 * se and abs(z.var() - 1) < 4 * math.sqrt(2) * se
    assert abs(stats.skew(z)) < 4 * math.sqrt(6) * se and abs(stats.kurtosis(z)) < 4 * math.sqrt(24) * se
    for t in (1.0, 2.0, N._R, 4.0):  # the tail beyond r comes from the rejection sampler
        p = 2 * stats.norm.sf(t)
        assert abs((np.abs(z) > t).mean() - p) < 5 * math.sqrt(p * (1 - p) / len(z)), t


def test_same_words_same_deviates_and_the_sign_is_symmetric():
    a, b = _normals(100_000, seed=3), _normals(100_000, seed=3)
    assert np.array_equal(a, b)
    assert abs((a > 0).mean() - 0.5) < 4 * 0.5 / math.sqrt(len(a))
