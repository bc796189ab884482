"""The FFT search behind map alignment (:mod:`app.engine.alignment`): the per-hexagon scores of the
relative map entropy (eq. 35/37) and of the relative step entropy rate (eq. 40) written as separable
terms, and every rotation x lattice shift scored at once by 2-D cross-correlation.

Every per-hexagon score h(u, v) used here separates as
``h(u, v) = A(u) + B(v) + sum_j a_j(u) b_j(v)`` (u = C^p + alpha_p, v = C^q + alpha_q):

- KL (eq. 37 corrected): A(u) = lnG(u0) - sum lnG(u_j) + sum u_j (psi(u_j) - psi(u0)),
  B(v) = -lnG(v0) + sum lnG(v_j), a_j(u) = psi(u0) - psi(u_j), b_j(v) = v_j;
- step rate numerator (eq. 40 times sum_i u_i0): A(u) = sum u_j ln(u_j / u0), B = 0, a_j(u) = u_j,
  b_j(v) = ln v0 - ln v_j.

Outside P's support u = ubar = alpha_p (all six), outside Q's v = vbar = alpha_q, so over the union
U = P' u Q (P' = P rotated and shifted by d)::

    sum_U h = sum_P' h(u, vbar) + sum_Q h(ubar, v) - h(ubar, vbar) |P' n Q|
              + sum_j sum_x [a_j(u) - a_j(ubar)](x - d) [b_j(v) - b_j(vbar)](x)

since h(u, v) - h(u, vbar) - h(ubar, v) = -h(ubar, vbar) + (a(u) - a(ubar)) . (b(v) - b(vbar)) and the
differences vanish off each map's support. The first two sums do not depend on the shift d; the
overlap count |P' n Q| and the last term are 2-D cross-correlations over the axial (q, r) array (the
hex lattice is a regular 2-D array in axial coordinates), done by real FFTs (Q's transforms once, P's
once per rotation). Six edge channels fold onto three because one side's channel is a symmetric count
(C_x[k+3] = C_{x - off_k}[k]): C^q for the KL, C^p' for the step rate; the indicator channel is only
needed when alpha_p != alpha_q (KL) or for the step rate's normaliser. The step rate is the sum divided
by sum_U u0 = sum_P' u0 + 6 alpha_p (|Q| - |P' n Q|): eq. 40's stationary law is normalised over the
union, which the overlap count gives. Shifts at which no rotated P' can meet Q's bounding box have no
overlap and are scored without FFT, so the FFT size is bounded by the maps' extent, not max_shift_m.
FFT products carry ~1e-12 relative rounding: the caller re-scores its best candidates exactly.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
from numba import njit
from scipy.special import digamma, gammaln, xlogy

from app.engine import hexgrid
from app.engine.cancel import CancelCheck, check
from app.engine.transition_map import TransitionMap

_FFT_WORKERS = 2
_ROTATION_CHUNK = 8


# -- separable per-hexagon terms --------------------------------------------------------------------------
_TABLE_MAX_COUNT = 4096


def _at_counts(fn, counts: np.ndarray, alpha: float) -> np.ndarray:
    """fn(counts + alpha) elementwise; by table lookup when all counts are small integers (a walk's map)."""
    top = float(counts.max(initial=0.0))
    if top < _TABLE_MAX_COUNT and np.array_equal(counts, np.floor(counts)):
        return fn(np.arange(int(top) + 1) + alpha)[counts.astype(np.intp)]
    return fn(counts + alpha)


@functools.lru_cache(maxsize=8)
def _kl_tables(alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """lnG and psi of c + alpha (c < _TABLE_MAX_COUNT) and of m + 6 alpha (a row total m < 6 times that)."""
    c = np.arange(_TABLE_MAX_COUNT) + alpha
    m = np.arange(6 * _TABLE_MAX_COUNT) + 6.0 * alpha
    return gammaln(c), digamma(c), gammaln(m), digamma(m)


@njit(cache=True)
def _kl_p_terms_kernel(counts, alpha, lg, dg, lg0, dg0):
    """KL's A(u), a(u) by table lookup, one pass; ok = False if a count is not a small integer."""
    n = counts.shape[0]
    big_a = np.empty(n)
    a = np.empty((n, 6))
    top = lg.shape[0]
    for i in range(n):
        m = 0
        s_lg = 0.0
        for j in range(6):
            c = counts[i, j]
            if not (0.0 <= c < top) or c != math.floor(c):
                return big_a, a, False
            m += int(c)
            s_lg += lg[int(c)]
        psi0 = dg0[m]
        s_ua = 0.0
        for j in range(6):
            c = counts[i, j]
            aj = psi0 - dg[int(c)]
            a[i, j] = aj
            s_ua += (c + alpha) * aj
        big_a[i] = lg0[m] - s_lg - s_ua
    return big_a, a, True


def p_terms(metric: str, counts: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """A(u) (n,) and a(u) (n, 6) of h(u, v) = A(u) + B(v) + a(u) . b(v), u = counts + alpha, in nats.

    KL with small integer counts (a walk's map): one compiled pass over lookup tables (the search calls
    this once per rotation); u0 is then the exact row total + 6 alpha, not the rounded float sum.
    """
    counts = np.atleast_2d(counts)
    if metric == "relative_map_entropy" and counts.dtype == np.float64:
        big_a, a, ok = _kl_p_terms_kernel(np.ascontiguousarray(counts), float(alpha), *_kl_tables(alpha))
        if ok:
            return big_a, a
    u = counts + alpha
    u0 = u @ np.ones(6)
    if metric == "relative_map_entropy":
        a = digamma(u0)[:, None] - _at_counts(digamma, counts, alpha)
        return gammaln(u0) - _at_counts(gammaln, counts, alpha) @ np.ones(6) - (u * a) @ np.ones(6), a
    return _at_counts(lambda x: xlogy(x, x), counts, alpha) @ np.ones(6) - xlogy(u0, u0), u


def q_terms(metric: str, counts: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """B(v) (n,) and b(v) (n, 6) of h(u, v) = A(u) + B(v) + a(u) . b(v), v = counts + alpha, in nats."""
    counts = np.atleast_2d(counts)
    v = counts + alpha
    v0 = v @ np.ones(6)
    if metric == "relative_map_entropy":
        return gammaln(v) @ np.ones(6) - gammaln(v0), v
    return np.zeros(len(v)), np.log(v0)[:, None] - np.log(v)


def is_symmetric(tmap: TransitionMap, rtol: float = 1e-12) -> bool:
    """C_i[k] == C_j[opposite(k)] for every edge, with the neighbour j listed wherever C_i[k] > 0."""
    nq = tmap.qr[:, :1] + hexgrid.NEIGHBOUR_OFFSETS[:, 0]
    nr = tmap.qr[:, 1:] + hexgrid.NEIGHBOUR_OFFSETS[:, 1]
    idx = tmap.lookup(np.stack([nq.ravel(), nr.ravel()], axis=1)).reshape(-1, 6)
    theirs = np.where(idx >= 0, tmap.counts[np.maximum(idx, 0), (np.arange(6) + 3) % 6], 0.0)
    return bool(np.all(np.abs(tmap.counts - theirs) <= rtol * np.maximum(tmap.counts, theirs)))


# -- FFT search ------------------------------------------------------------------------------------------
_MODE_ALL, _MODE_HALF, _MODE_FOLD = 0, 1, 2
_OFF_Q = hexgrid.NEIGHBOUR_OFFSETS[:, 0].copy()
_OFF_R = hexgrid.NEIGHBOUR_OFFSETS[:, 1].copy()


@njit(cache=True)
def _scatter_kernel(buf, qr, values, origin_q, origin_r, mode, indicator):
    """Add per-hexagon channel values (n, 6) into buf (channels, N0, N1) at qr - origin; drop outside.

    mode 0: six channels. With symmetric counts in the partner map (C_x[k+3] = C_{x - off_k}[k]) its
    channel k+3 is its channel k moved by -off_k, so sum_x f_{k+3}(x - d) g_{k+3}(x) =
    sum_w f_{k+3}(w + off_k - d) g_k(w): mode 2 adds channel k+3 into channel k at x - off_k while the
    symmetric side keeps channels 0-2 only (mode 1). ``indicator`` >= 0: add 1 there (hexagon count).
    """
    n0 = buf.shape[1]
    n1 = buf.shape[2]
    n_edge = 6 if mode == 0 else 3
    for i in range(qr.shape[0]):
        q = qr[i, 0] - origin_q
        r = qr[i, 1] - origin_r
        if 0 <= q < n0 and 0 <= r < n1:
            for k in range(n_edge):
                buf[k, q, r] += values[i, k]
            if indicator >= 0:
                buf[indicator, q, r] += 1.0
        if mode == 2:
            for k in range(3):
                qk = q - _OFF_Q[k]
                rk = r - _OFF_R[k]
                if 0 <= qk < n0 and 0 <= rk < n1:
                    buf[k, qk, rk] += values[i, k + 3]


def _scatter(buf: np.ndarray, tmap: TransitionMap, values: np.ndarray, origin, mode: int, indicator: int):
    values = np.ascontiguousarray(values)
    _scatter_kernel(buf, tmap.qr, values, int(origin[0]), int(origin[1]), mode, indicator)


@dataclass(frozen=True, eq=False)
class SearchScores:
    """Search values (nats) of (rotation a, shift i, j): ``inner[a, i - i0, j - j0]`` on a sub-box of the
    shift axes, ``outside[a]`` elsewhere (shifts at which P' and Q share no hexagon); NaN off the disk."""

    inner: np.ndarray
    i0: int
    j0: int
    outside: np.ndarray
    mask: np.ndarray

    def at(self, a, i, j) -> np.ndarray:
        a, i, j = np.broadcast_arrays(np.asarray(a), np.asarray(i), np.asarray(j))
        ii, jj = i - self.i0, j - self.j0
        n_i, n_j = self.inner.shape[1:]
        inside = (ii >= 0) & (ii < n_i) & (jj >= 0) & (jj < n_j)
        val = np.array(self.outside[a], dtype=np.float64)
        val[inside] = self.inner[a[inside], ii[inside], jj[inside]]
        return np.where(self.mask[i, j], val, np.nan)

    def full(self) -> np.ndarray:
        out = np.broadcast_to(self.outside[:, None, None], (len(self.outside), *self.mask.shape)).copy()
        n_i, n_j = self.inner.shape[1:]
        out[:, self.i0 : self.i0 + n_i, self.j0 : self.j0 + n_j] = self.inner
        out[:, ~self.mask] = np.nan
        return out

    def best(self, k: int) -> list[tuple[int, int, int]]:
        """The k lowest (a, i, j) on the disk, lowest first (one representative cell per outside value).

        Per rotation, on views of ``inner`` (whose off-disk cells hold +inf): no copy of the grid. Ties
        keep the order rotation by rotation, then the outside values.
        """
        n_i, n_j = self.inner.shape[1:]
        values: list[np.ndarray] = []
        rot: list[np.ndarray] = []
        cell_i: list[np.ndarray] = []
        cell_j: list[np.ndarray] = []
        if n_i * n_j:
            kk = min(k, n_i * n_j)
            # Only rotations whose minimum is at most the k-th smallest minimum can hold a cell of the k
            # best (the k rotations with the smallest minima already give k cells at most that value).
            mins = np.fmin.reduce(self.inner.reshape(len(self.inner), -1), axis=1)
            threshold = np.partition(mins, min(k, len(mins)) - 1)[min(k, len(mins)) - 1]
            keep = np.flatnonzero(mins <= threshold) if np.isfinite(threshold) else range(len(self.inner))
            for a in keep:
                flat = self.inner[a].reshape(-1)
                c = np.argpartition(flat, kk - 1)[:kk]
                c = c[np.isfinite(flat[c])]
                values.append(flat[c])
                rot.append(np.full(len(c), a))
                cell_i.append(c // n_j + self.i0)
                cell_j.append(c % n_j + self.j0)
        rest = self.mask.copy()
        rest[self.i0 : self.i0 + n_i, self.j0 : self.j0 + n_j] = False
        if rest.any():
            i, j = (int(v) for v in np.argwhere(rest)[0])
            a_out = np.flatnonzero(np.isfinite(self.outside))
            values.append(np.asarray(self.outside, np.float64)[a_out])
            rot.append(a_out)
            cell_i.append(np.full(len(a_out), i))
            cell_j.append(np.full(len(a_out), j))
        if not values:
            return []
        all_values = np.concatenate(values)
        best = np.argsort(all_values, kind="stable")[:k]
        a_all, i_all, j_all = (np.concatenate(x)[best] for x in (rot, cell_i, cell_j))
        return [(int(a), int(i), int(j)) for a, i, j in zip(a_all, i_all, j_all, strict=True)]


def search_scores(inner, i0, j0, outside, mask) -> SearchScores:
    """Wrap search values; off-disk cells of ``inner`` are set to +inf in place (no candidates there)."""
    n_i, n_j = inner.shape[1:]
    inner[:, ~mask[i0 : i0 + n_i, j0 : j0 + n_j]] = np.inf
    return SearchScores(inner, int(i0), int(j0), outside, mask)


def _rfft2(x: np.ndarray) -> np.ndarray:
    """2-D real FFT over the last two axes with the real (halved) transform along axis -2: q, which the
    axial shear makes the longer axis of most maps (the bench's 240 x 120 FFT: 15-25 % faster)."""
    return scipy.fft.rfft2(x, axes=(-1, -2), workers=_FFT_WORKERS)


def _irfft2_lags(spec: np.ndarray, shape, n_cols: int) -> np.ndarray:
    """The inverse of :func:`_rfft2` at columns ``:n_cols`` only (those the wanted lags use): the complex
    inverse along axis -1, then the real inverse along axis -2 for those columns alone."""
    cols = scipy.fft.ifft(spec, n=shape[1], axis=-1, workers=_FFT_WORKERS, overwrite_x=True)
    return scipy.fft.irfft(cols[..., :n_cols], n=shape[0], axis=-2, workers=_FFT_WORKERS)


def fft_search(
    rotated,
    q: TransitionMap,
    alpha_p: float,
    dq,
    dr,
    mask,
    metric: str,
    cancelled: CancelCheck = None,
    single: bool = False,
) -> SearchScores:
    """Scores (nats) of every rotation x every shift by FFT cross-correlation (module docstring).
    ``single``: the transforms in single precision (twice as fast; errors ~1e-6 of the correlation
    sums), for a pass that only picks candidates that are re-scored in double precision.

    Shifts at which no hexagon of any rotated P' can meet Q's box have no overlap: their score is the
    shift-independent part alone. The FFT covers only the other shifts, so its size is bounded by the
    maps' extent, not by max_shift_m. ``cancelled()`` is checked before every chunk of rotations
    (raises :class:`app.engine.cancel.Cancelled`).
    """
    # qr is sorted by q: its first and last rows bound q; r needs a column reduction
    p_lo = np.array([min(int(m.qr[0, 0]) for m in rotated), min(int(m.qr[:, 1].min()) for m in rotated)])
    p_hi = np.array([max(int(m.qr[-1, 0]) for m in rotated), max(int(m.qr[:, 1].max()) for m in rotated)])
    d_lo, d_hi = q.qr.min(axis=0) - p_hi, q.qr.max(axis=0) - p_lo
    i0, i1 = np.searchsorted(dq, d_lo[0]), np.searchsorted(dq, d_hi[0], side="right")
    j0, j1 = np.searchsorted(dr, d_lo[1]), np.searchsorted(dr, d_hi[1], side="right")
    inner, outside = _fft_grid(rotated, q, alpha_p, dq[i0:i1], dr[j0:j1], metric, cancelled, single)
    return search_scores(inner, i0, j0, outside, mask)


def _fft_grid(
    rotated,
    q: TransitionMap,
    alpha_p: float,
    dq,
    dr,
    metric: str,
    cancelled: CancelCheck = None,
    single: bool = False,
):
    """Scores (nats) of every rotation x every shift of the box dq x dr, and of no overlap (n_rot,)."""
    kl = metric == "relative_map_entropy"
    dtype = np.float32 if single else np.float64  # of the transformed channels
    a_ubar_scalar, a_ubar = p_terms(metric, np.zeros(6), alpha_p)
    b_vbar_scalar, b_vbar = q_terms(metric, np.zeros(6), q.alpha)
    h0 = float(a_ubar_scalar[0] + b_vbar_scalar[0] + a_ubar[0] @ b_vbar[0])
    b_v_scalar, b_v = q_terms(metric, q.counts, q.alpha)
    sum_q = float((a_ubar_scalar + b_v_scalar + b_v @ a_ubar[0]).sum())
    # KL: Q's channels b(v) - b(vbar) = C^q are symmetric counts, so P's fold; step rate: P's channels
    # a(u) - a(ubar) = C^p' are (transformed maps are built by from_crossings), so Q's fold. Checked.
    if kl and is_symmetric(q):
        mode_p, mode_q = _MODE_FOLD, _MODE_HALF
    elif not kl and all(is_symmetric(m) for m in rotated):
        mode_p, mode_q = _MODE_HALF, _MODE_FOLD
    else:
        mode_p = mode_q = _MODE_ALL
    n_edge = 6 if mode_p == _MODE_ALL else 3
    need_overlap = (not kl) or h0 != 0.0
    indicator = n_edge if need_overlap else -1
    n_ch = n_edge + int(need_overlap)
    has_box = len(dq) > 0 and len(dr) > 0

    if has_box:
        # Only the part of P' that can meet Q's channels under some shift matters: crop P' to Q's box
        # minus the shifts (length LQ + LD - 1 per axis); an FFT that long keeps the wanted lags alias-free.
        margin = 1 if mode_q == _MODE_FOLD else 0  # folded values move by one hexagon
        origin_q = q.qr.min(axis=0) - margin
        len_q = q.qr.max(axis=0) + margin - origin_q + 1
        d_max = np.array([dq[-1], dr[-1]])
        len_p = len_q + np.array([len(dq), len(dr)]) - 1
        origin_p = origin_q - d_max
        shape = tuple(scipy.fft.next_fast_len(int(n), real=True) for n in len_p)
        g = np.zeros((n_ch, *shape), dtype)
        _scatter(g, q, b_v - b_vbar, origin_q, mode_q, indicator)
        g_hat_conj = np.conj(_rfft2(g))
        if kl and need_overlap:
            g_hat_conj[n_edge] *= -h0  # one output: cross term - h0 |P' n Q|
        lag_q = (d_max[0] - dq)[:, None]  # lag = (origin_q - origin_p) - d = d_max - d >= 0
        lag_r = (d_max[1] - dr)[None, :]
        n_lag_cols = int(lag_r.max()) + 1

    inner = np.empty((len(rotated), len(dq), len(dr)))
    outside = np.empty(len(rotated))
    for start in range(0, len(rotated), _ROTATION_CHUNK):
        check(cancelled)
        chunk = rotated[start : start + _ROTATION_CHUNK]
        base = np.empty(len(chunk))
        mass_p = np.empty(len(chunk))
        f = np.zeros((len(chunk), n_ch, *shape) if has_box else (len(chunk), 0), dtype)
        for b, moved in enumerate(chunk):
            a_u_scalar, a_u = p_terms(metric, moved.counts, alpha_p)
            base[b] = (a_u_scalar + b_vbar_scalar[0] + a_u @ b_vbar[0]).sum() + sum_q
            mass_p[b] = moved.counts.sum() + 6.0 * alpha_p * (moved.n_hexes + q.n_hexes)
            if has_box:
                _scatter(f[b], moved, a_u - a_ubar, origin_p, mode_p, indicator)
        outside[start : start + len(chunk)] = base if kl else base / mass_p
        if not has_box:
            continue
        prods = _rfft2(f)
        prods *= g_hat_conj  # in place: no second spectrum-sized array per chunk
        if kl:
            total = _irfft2_lags(prods.sum(axis=1), shape, n_lag_cols)[:, lag_q, lag_r]
            total += base[:, None, None]
        else:
            pair = np.stack([prods[:, :n_edge].sum(axis=1), prods[:, n_edge]], axis=1)
            corr = _irfft2_lags(pair, shape, n_lag_cols)[:, :, lag_q, lag_r]
            overlap = np.rint(corr[:, 1])
            numerator = base[:, None, None] + corr[:, 0] - h0 * overlap
            total = numerator / (mass_p[:, None, None] - 6.0 * alpha_p * overlap)
        inner[start : start + len(chunk)] = total
    return inner, outside
