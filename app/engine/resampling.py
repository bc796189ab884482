"""Resampling schemes and weight helpers for particle filters, as pure functions of the weights.

Modelled on ``nchopin/particles``: every scheme takes normalised weights ``W`` (n,), the number ``m``
of draws and a seeded ``numpy.random.Generator`` and returns ``m`` ancestor indices in increasing
order, so the same generator state always gives the same ancestors. All schemes are unbiased
(E[offspring of i] = m W_i); systematic resampling (the FootSLAM default) uses one uniform and has
the lowest variance of the four, every particle getting floor(m W_i) or ceil(m W_i) offspring.
Zero-weight particles are never drawn.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def _check_weights(W) -> np.ndarray:
    W = np.asarray(W, np.float64)
    if W.ndim != 1 or len(W) == 0:
        raise ValueError("weights must be a non-empty 1-D array")
    if not np.all(np.isfinite(W)) or np.any(W < 0) or not W.sum() > 0:
        raise ValueError("weights must be finite, >= 0 and not all zero")
    return W


def exp_and_normalise(lw) -> np.ndarray:
    """Normalised weights exp(lw) / sum exp(lw) from log-weights, stable against over/underflow."""
    lw = np.asarray(lw, np.float64)
    w = np.exp(lw - lw.max())
    return w / w.sum()


def log_mean_exp(lw) -> float:
    """log((1/n) sum exp(lw)): the log of the mean incremental likelihood (marginal likelihood factor)."""
    lw = np.asarray(lw, np.float64)
    top = lw.max()
    return float(top + np.log(np.mean(np.exp(lw - top))))


def ess(W) -> float:
    """Effective sample size 1 / sum W_i^2 of normalised weights (between 1 and n)."""
    W = np.asarray(W, np.float64)
    return float(1.0 / np.dot(W, W))


def inverse_cdf(su, W) -> np.ndarray:
    """Indices A with cumsum(W)[A-1] <= su * sum(W) < cumsum(W)[A] for sorted uniforms ``su`` in [0, 1)."""
    su = np.ascontiguousarray(su, np.float64)
    out = np.empty(len(su), np.int64)
    _inverse_cdf_kernel(su, np.ascontiguousarray(W, np.float64), out)
    return out


@njit(cache=True)
def _inverse_cdf_kernel(su, W, out):
    """One linear merge of the sorted points with the running sum of W (what searchsorted does in
    O(m log n)); cumulative sums in numpy's order, so the indices are those of ``np.searchsorted``."""
    n = W.shape[0]
    cs = np.empty(n)
    acc = 0.0
    last = 0
    for i in range(n):
        acc += W[i]
        cs[i] = acc
        if W[i] > 0:
            last = i
    j = 0
    for i in range(su.shape[0]):
        target = su[i] * acc
        while j < n and cs[j] <= target:
            j += 1
        # Guard against su * total rounding up onto the last cumulative value: the last drawable index.
        out[i] = min(j, last)


def systematic(W, m: int, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: one uniform U, points (U + i) / m, i = 0..m-1."""
    W = _check_weights(W)
    return inverse_cdf((rng.uniform() + np.arange(m)) / m, W)


def stratified(W, m: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified resampling: one uniform per stratum [i/m, (i+1)/m)."""
    W = _check_weights(W)
    return inverse_cdf((rng.uniform(size=m) + np.arange(m)) / m, W)


def multinomial(W, m: int, rng: np.random.Generator) -> np.ndarray:
    """Multinomial resampling: m independent draws from W (sorted)."""
    W = _check_weights(W)
    return inverse_cdf(np.sort(rng.uniform(size=m)), W)


def residual(W, m: int, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling: floor(m W_i) copies of each particle, the rest multinomially on the residuals."""
    W = _check_weights(W)
    W = W / W.sum()
    counts = np.floor(m * W).astype(np.int64)
    rest = m - int(counts.sum())
    if rest > 0:
        extra = multinomial(m * W - counts, rest, rng)
        counts += np.bincount(extra, minlength=len(W))
    return np.repeat(np.arange(len(W), dtype=np.int64), counts)


def survivors_in_place(ancestors) -> np.ndarray:
    """The same draw as ``ancestors`` rearranged so that every drawn particle keeps its own slot.

    Slot i gets ancestor i when i was drawn; the extra copies fill the slots of the particles that
    were not drawn, in increasing order. The multiset of ancestors is unchanged, so the resampled
    population is the same; a filter then only has to overwrite the slots of dropped particles.
    """
    anc = np.ascontiguousarray(ancestors, np.int64)
    n = len(anc)
    if n and (anc.min() < 0 or anc.max() >= n):
        raise ValueError("ancestor indices must be in 0..n-1")
    out = np.empty(n, np.int64)
    _survivors_kernel(anc, out)
    return out


@njit(cache=True)
def _survivors_kernel(anc, out):
    n = anc.shape[0]
    offspring = np.zeros(n, np.int64)
    for i in range(n):
        offspring[anc[i]] += 1
    src = 0  # next ancestor with an extra copy to place
    for i in range(n):
        if offspring[i] > 0:
            out[i] = i
            continue
        while offspring[src] < 2:
            src += 1
        out[i] = src
        offspring[src] -= 1


SCHEMES = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
    "residual": residual,
}


def resample(scheme: str, W, m: int, rng: np.random.Generator) -> np.ndarray:
    """Ancestor indices by the named scheme (one of :data:`SCHEMES`)."""
    try:
        fn = SCHEMES[scheme]
    except KeyError:
        raise ValueError(f"unknown resampling scheme {scheme!r}; one of {', '.join(SCHEMES)}") from None
    return fn(W, m, rng)
