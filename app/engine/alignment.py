"""Map alignment: the rigid transform of map P that best fits map Q by a relative entropy (paper 4.2, 5.2.2).

Each walk's map lives in the frame of its own start pose. :func:`align_maps` searches rotations of P
about ``pivot_m`` followed by lattice translations, and scores each candidate by the relative map
entropy d_KL(P' || Q) (eq. 35 with eq. 37 as corrected by erratum 2 of the reference README) or the
relative step entropy rate (eq. 40), both over the union of the two maps' hexagons, each padded with
zero counts but keeping its own alpha (5.1.2) -- exactly :mod:`app.engine.entropy`'s definitions.

Search space (defaults: the paper's brute-force search, made fast):

- rotations ``0, step, 2 step, ... < 360 deg`` (1 deg: 360 angles) about ``pivot_m``. The map file
  format carries no start hexagon; a FootSLAM walk frame starts at (0, 0), so the default pivot (0, 0)
  *is* P's start hexagon. Pass ``pivot_m`` (e.g. the start hexagon's centre) for any other map.
  The rotation is :meth:`TransitionMap.transformed` (each counted edge re-discretised onto the grid).
- translations at lattice resolution: integer axial shifts (dq, dr) of the rotated map, i.e. the
  translation in metres is the centre offset of (dq, dr), ``tx = sqrt(3) R (dq + dr/2)``,
  ``ty = 1.5 R dr``. "Within max_shift_m" is a **disk**: every lattice vector with |t| <= max_shift_m
  (1,945 vectors for 20 m at R = 0.5 m). Scores outside the disk are NaN in the grid.

Fast path (``method="fft"``). Every per-hexagon score h(u, v) used here separates as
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
FFT products carry ~1e-12 relative rounding, so the best ``top_k`` candidates are re-scored exactly by
the definition (:func:`exact_score`) and the best of those is returned. ``method="brute_force"``
evaluates the definition at every grid point (the test oracle and the benchmark's reference).

Limits, measured in tests/test_alignment.py and bench/align_bench.py: a rotation that is not a
multiple of 60 deg re-discretises P (each edge snaps to its nearest grid edge), so even the true
transform leaves a residual divergence. The relative map entropy still finds it on office-like maps
(within 1 deg and one hexagon). The relative step entropy rate does not, as a global search criterion:
a hexagon only one map holds is compared with the uniform walk of an unvisited hexagon, which is close
to any transition law, so placements with almost no overlap can beat the true one (e.g. 0.153 bits at
11 common hexagons against 0.167 bits at the truth with 239). Use it for profiles around a known
alignment (the paper's Figures 12-14 note its "smaller differences").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
from numba import njit
from scipy.special import digamma, gammaln, xlogy

from app.engine import entropy, hexgrid
from app.engine.transition_map import TransitionMap, check_compatible

METRICS = ("relative_map_entropy", "relative_step_entropy_rate")
METHODS = ("fft", "brute_force")
DEFAULT_TOP_K = 8
_FFT_WORKERS = 2
_ROTATION_CHUNK = 8


@dataclass(frozen=True, eq=False)
class Profile:
    """Score along one line through the optimum (the paper's Figures 12-14), one entry per point.

    ``values`` is the coordinate along the line (``tx_m``, ``ty_m`` or ``rotation_rad``); the full
    transform of each point is in ``rotation_rad``, ``tx_m``, ``ty_m``.
    """

    axis: str
    values: np.ndarray
    rotation_rad: np.ndarray
    tx_m: np.ndarray
    ty_m: np.ndarray
    scores: np.ndarray

    def to_json_dict(self) -> dict:
        return {
            "axis": self.axis,
            "rotation_rad": self.rotation_rad.tolist(),
            "tx_m": self.tx_m.tolist(),
            "ty_m": self.ty_m.tolist(),
            "score": self.scores.tolist(),
        }


@dataclass(frozen=True, eq=False)
class AlignmentGrid:
    """Every searched score: ``scores[a, i, j]`` for rotation a and shift (dq[i], dr[j]); NaN off the disk."""

    rotations_rad: np.ndarray
    dq: np.ndarray
    dr: np.ndarray
    scores: np.ndarray
    hex_radius_m: float

    def translations_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(tx_m, ty_m) of every shift, arrays of shape (len(dq), len(dr))."""
        return hexgrid.hex_to_point(self.dq[:, None], self.dr[None, :], self.hex_radius_m)


@dataclass(frozen=True, eq=False)
class AlignmentResult:
    """The best transform of P onto Q: rotate by ``rotation_rad`` about ``pivot_m``, then shift.

    ``score`` is the exact metric of that transform (re-scored by the definition); ``search_score`` is
    the search's own value there (FFT or brute force), kept to show they agree.
    """

    rotation_rad: float
    tx_m: float
    ty_m: float
    dq: int
    dr: int
    score: float
    search_score: float
    units: str
    metric: str
    pivot_m: tuple[float, float]
    profile_x: Profile
    profile_y: Profile
    profile_rotation: Profile
    grid: AlignmentGrid | None = None

    def to_json_dict(self) -> dict:
        """The result as plain JSON data: transform, score under the metric's name, unit, profiles."""
        return {
            "rotation_rad": self.rotation_rad,
            "tx_m": self.tx_m,
            "ty_m": self.ty_m,
            self.metric: self.score,
            "units": self.units,
            "metric": self.metric,
            "pivot_m": list(self.pivot_m),
            "shift_dq": self.dq,
            "shift_dr": self.dr,
            "profile_x": self.profile_x.to_json_dict(),
            "profile_y": self.profile_y.to_json_dict(),
            "profile_rotation": self.profile_rotation.to_json_dict(),
        }


# -- search space ---------------------------------------------------------------------------------------
def default_rotations_rad(rotation_step_deg: float = 1.0) -> np.ndarray:
    """Rotations 0, step, 2 step, ... below 360 deg, in radians (1 deg: 360 angles)."""
    step = float(rotation_step_deg)
    if not (math.isfinite(step) and 0 < step <= 360):
        raise ValueError(f"rotation_step_deg must be in (0, 360], got {rotation_step_deg!r}")
    n = math.ceil(360.0 / step - 1e-9)
    return np.deg2rad(np.arange(n) * step)


def lattice_shifts(max_shift_m: float, hex_radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axial shift axes dq, dr (ascending) and the (len(dq), len(dr)) mask of |t| <= max_shift_m (a disk)."""
    limit = float(max_shift_m)
    if not (math.isfinite(limit) and limit >= 0):
        raise ValueError(f"max_shift_m must be a finite number >= 0, got {max_shift_m!r}")
    s_r = int(math.floor(limit / (1.5 * hex_radius_m) + 1e-9))
    s_q = int(math.ceil(limit / (hexgrid.SQRT3 * hex_radius_m) + s_r / 2.0))
    dq = np.arange(-s_q, s_q + 1)
    dr = np.arange(-s_r, s_r + 1)
    tx, ty = hexgrid.hex_to_point(dq[:, None], dr[None, :], hex_radius_m)
    mask = np.hypot(tx, ty) <= limit * (1 + 1e-12) + 1e-12
    rows = np.nonzero(mask.any(axis=1))[0]
    return dq[rows], dr, mask[rows]


def _to_units(value_nats, units: str):
    return value_nats / math.log(2.0) if units == "bits" else value_nats


def _shifted(tmap: TransitionMap, dq: int, dr: int) -> TransitionMap:
    """The map moved by a lattice vector; lexicographic (q, r) order is kept, so rows stay sorted."""
    return TransitionMap(tmap.qr + np.array([dq, dr], np.int64), tmap.counts, tmap.hex_radius_m, tmap.alpha)


def _rotated(p: TransitionMap, rotation_rad: float, pivot_m) -> TransitionMap:
    return p.transformed(float(rotation_rad), 0.0, 0.0, pivot_m)


def apply_alignment(p: TransitionMap, result: AlignmentResult) -> TransitionMap:
    """P in Q's frame: rotated about the pivot, then shifted by the found lattice vector (as scored)."""
    return _shifted(_rotated(p, result.rotation_rad, result.pivot_m), result.dq, result.dr)


# -- exact scores (the definition; the oracle) -------------------------------------------------------------
def exact_score(p_moved: TransitionMap, q: TransitionMap, metric: str, units: str = "bits") -> float:
    """The metric of an already transformed P against Q by :mod:`app.engine.entropy` (eqs. 35/37, 40)."""
    if metric == "relative_map_entropy":
        return float(entropy.relative_map_entropy(p_moved, q, units))
    return float(entropy.relative_step_entropy_rate(p_moved, q, units))


def _brute_force_grid(rotated, q, dq, dr, mask, metric) -> np.ndarray:
    """Scores (nats) of every rotation and every shift in the disk, each by the definition."""
    out = np.full((len(rotated), len(dq), len(dr)), np.nan)
    cells = np.argwhere(mask)
    for a, moved in enumerate(rotated):
        for i, j in cells:
            out[a, i, j] = exact_score(_shifted(moved, int(dq[i]), int(dr[j])), q, metric, "nats")
    return out


# -- separable per-hexagon terms --------------------------------------------------------------------------
_TABLE_MAX_COUNT = 4096


def _at_counts(fn, counts: np.ndarray, alpha: float) -> np.ndarray:
    """fn(counts + alpha) elementwise; by table lookup when all counts are small integers (a walk's map)."""
    top = float(counts.max(initial=0.0))
    if top < _TABLE_MAX_COUNT and np.array_equal(counts, np.floor(counts)):
        return fn(np.arange(int(top) + 1) + alpha)[counts.astype(np.intp)]
    return fn(counts + alpha)


def _p_terms(metric: str, counts: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """A(u) (n,) and a(u) (n, 6) of h(u, v) = A(u) + B(v) + a(u) . b(v), u = counts + alpha, in nats."""
    counts = np.atleast_2d(counts)
    u = counts + alpha
    u0 = u @ np.ones(6)
    if metric == "relative_map_entropy":
        a = digamma(u0)[:, None] - _at_counts(digamma, counts, alpha)
        return gammaln(u0) - _at_counts(gammaln, counts, alpha) @ np.ones(6) - (u * a) @ np.ones(6), a
    return _at_counts(lambda x: xlogy(x, x), counts, alpha) @ np.ones(6) - xlogy(u0, u0), u


def _q_terms(metric: str, counts: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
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
class _SearchScores:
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

        Per rotation, on views of ``inner`` (whose off-disk cells hold +inf): no copy of the grid.
        """
        n_i, n_j = self.inner.shape[1:]
        found: list[tuple[float, int, int, int]] = []
        if n_i * n_j:
            kk = min(k, n_i * n_j)
            for a in range(len(self.inner)):
                flat = self.inner[a].reshape(-1)
                for c in np.argpartition(flat, kk - 1)[:kk]:
                    if np.isfinite(flat[c]):
                        found.append((float(flat[c]), a, int(c) // n_j + self.i0, int(c) % n_j + self.j0))
        rest = self.mask.copy()
        rest[self.i0 : self.i0 + n_i, self.j0 : self.j0 + n_j] = False
        if rest.any():
            i, j = (int(v) for v in np.argwhere(rest)[0])
            found.extend((float(v), a, i, j) for a, v in enumerate(self.outside) if np.isfinite(v))
        found.sort(key=lambda t: t[0])
        return [(a, i, j) for _, a, i, j in found[:k]]


def _search_scores(inner, i0, j0, outside, mask) -> _SearchScores:
    """Wrap search values; off-disk cells of ``inner`` are set to +inf in place (no candidates there)."""
    n_i, n_j = inner.shape[1:]
    inner[:, ~mask[i0 : i0 + n_i, j0 : j0 + n_j]] = np.inf
    return _SearchScores(inner, int(i0), int(j0), outside, mask)


def _fft_search(rotated, q: TransitionMap, alpha_p: float, dq, dr, mask, metric: str) -> _SearchScores:
    """Scores (nats) of every rotation x every shift by FFT cross-correlation (module docstring).

    Shifts at which no hexagon of any rotated P' can meet Q's box have no overlap: their score is the
    shift-independent part alone. The FFT covers only the other shifts, so its size is bounded by the
    maps' extent, not by max_shift_m.
    """
    p_lo = np.min([m.qr.min(axis=0) for m in rotated], axis=0)
    p_hi = np.max([m.qr.max(axis=0) for m in rotated], axis=0)
    d_lo, d_hi = q.qr.min(axis=0) - p_hi, q.qr.max(axis=0) - p_lo
    i0, i1 = np.searchsorted(dq, d_lo[0]), np.searchsorted(dq, d_hi[0], side="right")
    j0, j1 = np.searchsorted(dr, d_lo[1]), np.searchsorted(dr, d_hi[1], side="right")
    inner, outside = _fft_grid(rotated, q, alpha_p, dq[i0:i1], dr[j0:j1], metric)
    return _search_scores(inner, i0, j0, outside, mask)


def _fft_grid(rotated, q: TransitionMap, alpha_p: float, dq, dr, metric: str):
    """Scores (nats) of every rotation x every shift of the box dq x dr, and of no overlap (n_rot,)."""
    kl = metric == "relative_map_entropy"
    a_ubar_scalar, a_ubar = _p_terms(metric, np.zeros(6), alpha_p)
    b_vbar_scalar, b_vbar = _q_terms(metric, np.zeros(6), q.alpha)
    h0 = float(a_ubar_scalar[0] + b_vbar_scalar[0] + a_ubar[0] @ b_vbar[0])
    b_v_scalar, b_v = _q_terms(metric, q.counts, q.alpha)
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
        g = np.zeros((n_ch, *shape))
        _scatter(g, q, b_v - b_vbar, origin_q, mode_q, indicator)
        g_hat_conj = np.conj(scipy.fft.rfft2(g, workers=_FFT_WORKERS))
        if kl and need_overlap:
            g_hat_conj[n_edge] *= -h0  # one output: cross term - h0 |P' n Q|
        lag_q = (d_max[0] - dq)[:, None]  # lag = (origin_q - origin_p) - d = d_max - d >= 0
        lag_r = (d_max[1] - dr)[None, :]

    inner = np.empty((len(rotated), len(dq), len(dr)))
    outside = np.empty(len(rotated))
    for start in range(0, len(rotated), _ROTATION_CHUNK):
        chunk = rotated[start : start + _ROTATION_CHUNK]
        base = np.empty(len(chunk))
        mass_p = np.empty(len(chunk))
        f = np.zeros((len(chunk), n_ch, *shape)) if has_box else None
        for b, moved in enumerate(chunk):
            a_u_scalar, a_u = _p_terms(metric, moved.counts, alpha_p)
            base[b] = (a_u_scalar + b_vbar_scalar[0] + a_u @ b_vbar[0]).sum() + sum_q
            mass_p[b] = moved.counts.sum() + 6.0 * alpha_p * (moved.n_hexes + q.n_hexes)
            if has_box:
                _scatter(f[b], moved, a_u - a_ubar, origin_p, mode_p, indicator)
        outside[start : start + len(chunk)] = base if kl else base / mass_p
        if not has_box:
            continue
        prods = scipy.fft.rfft2(f, workers=_FFT_WORKERS) * g_hat_conj
        if kl:
            total = scipy.fft.irfft2(prods.sum(axis=1), s=shape, workers=_FFT_WORKERS)[:, lag_q, lag_r]
            total += base[:, None, None]
        else:
            pair = np.stack([prods[:, :n_edge].sum(axis=1), prods[:, n_edge]], axis=1)
            corr = scipy.fft.irfft2(pair, s=shape, workers=_FFT_WORKERS)[:, :, lag_q, lag_r]
            overlap = np.rint(corr[:, 1])
            numerator = base[:, None, None] + corr[:, 0] - h0 * overlap
            total = numerator / (mass_p[:, None, None] - 6.0 * alpha_p * overlap)
        inner[start : start + len(chunk)] = total
    return inner, outside


# -- the search ----------------------------------------------------------------------------------------------
def _check_args(p, q, metric, units, method, pivot_m, top_k):
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    if units not in entropy.UNITS:
        raise ValueError(f"units must be one of {', '.join(entropy.UNITS)}, got {units!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    check_compatible([p, q])
    if p.n_hexes == 0 or q.n_hexes == 0:
        raise ValueError("cannot align an empty map (no hexagons)")
    pivot = tuple(float(v) for v in np.asarray(pivot_m, np.float64).reshape(-1))
    if len(pivot) != 2 or not all(math.isfinite(v) for v in pivot):
        raise ValueError(f"pivot_m must be two finite numbers, got {pivot_m!r}")
    if int(top_k) < 1:
        raise ValueError("top_k must be >= 1")
    return pivot


def _profiles(scores: _SearchScores, rotations, dq, dr, a, i, j, radius, units):
    """Lines through the optimum (a, i, j): x (dr fixed), y (lattice zigzag closest to vertical), rotation."""

    def line(axis, ii, jj, aa):
        values = scores.at(aa, ii, jj)
        keep = np.isfinite(values)
        ii, jj, aa = ii[keep], jj[keep], aa[keep]
        tx, ty = hexgrid.hex_to_point(dq[ii], dr[jj], radius)
        along = {"tx_m": tx, "ty_m": ty, "rotation_rad": rotations[aa]}[axis]
        return Profile(axis, along, rotations[aa], tx, ty, _to_units(values[keep], units))

    all_q = np.arange(len(dq))
    px = line("tx_m", all_q, np.full(len(dq), j), np.full(len(dq), a))
    # y: for each dr the dq whose centre offset from the optimum has x offset 0 or +sqrt(3) R / 2.
    want_q = dq[i] - np.floor_divide(dr - dr[j], 2)
    ok = (want_q >= dq[0]) & (want_q <= dq[-1])
    jj = np.nonzero(ok)[0]
    py = line("ty_m", (want_q[ok] - dq[0]).astype(np.int64), jj, np.full(len(jj), a))
    all_a = np.arange(len(rotations))
    prot = line("rotation_rad", np.full(len(all_a), i), np.full(len(all_a), j), all_a)
    return px, py, prot


def align_maps(
    p: TransitionMap,
    q: TransitionMap,
    *,
    rotation_step_deg: float = 1.0,
    max_shift_m: float = 20.0,
    pivot_m=(0.0, 0.0),
    metric: str = "relative_map_entropy",
    units: str = "bits",
    return_grid: bool = False,
    rotations_rad=None,
    method: str = "fft",
    top_k: int = DEFAULT_TOP_K,
) -> AlignmentResult:
    """Best rotation about ``pivot_m`` + lattice translation of P onto Q (paper 5.2.2, eqs. 35/37, 40).

    Minimises ``metric`` over ``rotations_rad`` (default every ``rotation_step_deg`` over the full
    circle) x every lattice shift with |t| <= ``max_shift_m``. ``method="fft"`` is the fast search,
    ``"brute_force"`` the definition at every point; either way the ``top_k`` best are re-scored exactly.
    Raises ``ValueError`` for bad arguments or an empty map, ``MapMismatchError`` for different radii.
    """
    pivot = _check_args(p, q, metric, units, method, pivot_m, top_k)
    if rotations_rad is None:
        rotations = default_rotations_rad(rotation_step_deg)
    else:
        rotations = np.asarray(rotations_rad, np.float64).reshape(-1)
        if len(rotations) == 0 or not np.all(np.isfinite(rotations)):
            raise ValueError("rotations_rad must be a non-empty list of finite angles")
    dq, dr, mask = lattice_shifts(max_shift_m, p.hex_radius_m)
    rotated = [_rotated(p, a, pivot) for a in rotations]
    if method == "fft":
        scores = _fft_search(rotated, q, p.alpha, dq, dr, mask, metric)
    else:
        grid = _brute_force_grid(rotated, q, dq, dr, mask, metric)
        scores = _search_scores(grid, 0, 0, np.full(len(rotations), np.nan), mask)

    # Re-score the best few candidates by the definition; FFT rounding cannot then pick a wrong optimum.
    cand = scores.best(int(top_k))
    exact = [exact_score(_shifted(rotated[a], int(dq[i]), int(dr[j])), q, metric, "nats") for a, i, j in cand]
    a, i, j = cand[int(np.argmin(exact))]

    tx, ty = hexgrid.hex_to_point(dq[i], dr[j], p.hex_radius_m)
    px, py, prot = _profiles(scores, rotations, dq, dr, a, i, j, p.hex_radius_m, units)
    grid = (
        AlignmentGrid(rotations, dq, dr, _to_units(scores.full(), units), p.hex_radius_m)
        if return_grid
        else None
    )
    return AlignmentResult(
        rotation_rad=float(rotations[a]),
        tx_m=float(tx),
        ty_m=float(ty),
        dq=int(dq[i]),
        dr=int(dr[j]),
        score=float(_to_units(min(exact), units)),
        search_score=float(_to_units(scores.at(a, i, j), units)),
        units=units,
        metric=metric,
        pivot_m=pivot,
        profile_x=px,
        profile_y=py,
        profile_rotation=prot,
        grid=grid,
    )


# -- aligning a walked path --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathAlignment:
    """Best rigid transform of a path onto map Q: rotate by ``rotation_rad`` about ``pivot_m``, then shift."""

    rotation_rad: float
    tx_m: float
    ty_m: float
    score: float
    units: str
    #: best score per coarse rotation (the rotation profile, Figure 14)
    coarse_rotations_rad: np.ndarray
    coarse_scores: np.ndarray
    #: every refined distinct candidate as (rotation_rad, tx_m, ty_m, score), best first (the first is
    #: the result); the others are the secondary minima, e.g. the paper's near pi (Figure 14)
    candidates: tuple[tuple[float, float, float, float], ...] = ()


def _angle_gap_rad(a: float, b: float) -> float:
    """|a - b| on the circle, in [0, pi]."""
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _moved_path(xy: np.ndarray, rotation_rad: float, pivot, shift) -> np.ndarray:
    c, s = math.cos(rotation_rad), math.sin(rotation_rad)
    d = xy - pivot
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], 1) + pivot + shift


def align_path(
    path_xy_m,
    q: TransitionMap,
    *,
    rotation_step_deg: float = 2.0,
    max_shift_m: float = 20.0,
    pivot_m=(0.0, 0.0),
    refine_top: int = 4,
    secondary_minima: int = 2,
    refine_span_deg: float = 1.5,
    refine_step_deg: float = 0.5,
    coarse_sub_cells: int = 2,
    sub_cells: int = 4,
    units: str = "bits",
    rotations_rad=None,
) -> PathAlignment:
    """Align a walked path (its map re-built for every candidate) onto Q by relative map entropy (eq. 35/37).

    Moving a *map* re-discretises its counted edges, which blurs it at rotations that are not multiples
    of 60 deg; moving the *path* and counting its crossings again gives exactly the map that walk would
    have made in the new frame, so the true transform scores as low as the data allow. Coarse pass:
    every ``rotation_step_deg`` x ``coarse_sub_cells``^2 sub-lattice pre-shifts x every lattice shift
    (FFT). Fine pass around the ``refine_top`` best distinct coarse candidates and the best of up to
    ``secondary_minima`` further local minima of the rotation profile (30 deg or more from those):
    +/- ``refine_span_deg`` at ``refine_step_deg``, ``sub_cells``^2 pre-shifts, lattice shifts within
    2 hexagons. Every refined candidate is re-scored exactly (``candidates``), the best is the result.
    ``rotations_rad`` replaces the coarse rotations (a local search).
    """
    xy = np.asarray(path_xy_m, np.float64).reshape(-1, 2)
    if len(xy) < 2 or not np.all(np.isfinite(xy)):
        raise ValueError("the path needs at least two finite positions")
    if q.n_hexes == 0:
        raise ValueError("cannot align onto an empty map (no hexagons)")
    if units not in entropy.UNITS:
        raise ValueError(f"units must be one of {', '.join(entropy.UNITS)}, got {units!r}")
    pivot = np.asarray(pivot_m, np.float64).reshape(2)
    radius, alpha = q.hex_radius_m, q.alpha
    metric = "relative_map_entropy"
    b1 = np.array(hexgrid.hex_to_point(1, 0, radius))
    b2 = np.array(hexgrid.hex_to_point(0, 1, radius))

    def build(a, shift):
        return TransitionMap.from_path(_moved_path(xy, a, pivot, shift), radius, alpha)

    def offsets(n):
        frac = (np.arange(n) + 0.5) / n - 0.5 if n > 1 else np.zeros(1)
        return [fa * b1 + fb * b2 for fa in frac for fb in frac]

    if rotations_rad is None:
        rotations = default_rotations_rad(rotation_step_deg)
    else:
        rotations = np.asarray(rotations_rad, np.float64).reshape(-1)
    coarse_off = offsets(int(coarse_sub_cells))
    n_off = len(coarse_off)
    dq, dr, mask = lattice_shifts(max_shift_m, radius)
    coarse = [build(a, o) for a in rotations for o in coarse_off]
    scores = _fft_search(coarse, q, alpha, dq, dr, mask, metric)
    per_cand = np.array(scores.outside, dtype=np.float64)
    if scores.inner.size:
        per_cand = np.fmin(per_cand, scores.inner.reshape(len(coarse), -1).min(axis=1))
    per_rot = per_cand.reshape(len(rotations), n_off).min(axis=1)

    # distinct coarse candidates, best first: (rotation, translation in metres)
    seeds: list[tuple[float, np.ndarray]] = []
    for c, i, j in scores.best(64 * max(1, int(refine_top))):
        ang = float(rotations[c // n_off])
        t = coarse_off[c % n_off] + np.array(hexgrid.hex_to_point(dq[i], dr[j], radius))
        distinct = all(
            _angle_gap_rad(ang, a0) > math.radians(4.0)
            or np.hypot(*(t - t0)) > 1.5
            for a0, t0 in seeds
        )
        if distinct:
            seeds.append((ang, t))
        if len(seeds) >= int(refine_top):
            break
    # and the best cell of each further local minimum of the rotation profile (such as Figure 14's
    # near pi), which the overall best cells, all in the best basin, leave out
    if scores.inner.size:
        local = (per_rot <= np.roll(per_rot, 1)) & (per_rot <= np.roll(per_rot, -1)) & np.isfinite(per_rot)
        for r in np.argsort(per_rot):
            if len(seeds) >= int(refine_top) + int(secondary_minima) or not np.isfinite(per_rot[r]):
                break
            ang = float(rotations[r])
            if not local[r] or min(_angle_gap_rad(ang, a0) for a0, _ in seeds) < math.radians(30.0):
                continue
            c = r * n_off + int(np.argmin(per_cand[r * n_off : (r + 1) * n_off]))
            i, j = np.unravel_index(int(np.argmin(scores.inner[c])), scores.inner.shape[1:])
            cell_m = np.array(hexgrid.hex_to_point(dq[i + scores.i0], dr[j + scores.j0], radius))
            seeds.append((ang, coarse_off[c % n_off] + cell_m))

    # fine pass
    sub = offsets(int(sub_cells))
    n_fine = int(round(2 * refine_span_deg / refine_step_deg)) + 1
    fdq, fdr, fmask = lattice_shifts(2.0 * hexgrid.SQRT3 * radius, radius)
    refined = []
    for a0, t0 in seeds:
        best = (math.inf, 0.0, np.zeros(2))
        for da in np.linspace(-refine_span_deg, refine_span_deg, n_fine):
            ang = a0 + math.radians(da)
            s2 = _fft_search([build(ang, t0 + o) for o in sub], q, alpha, fdq, fdr, fmask, metric)
            ci, i, j = s2.best(1)[0]
            val = float(s2.at(ci, i, j))
            if val < best[0]:
                best = (val, ang, t0 + sub[ci] + np.array(hexgrid.hex_to_point(fdq[i], fdr[j], radius)))
        refined.append(best)
    refined.sort(key=lambda b: b[0])
    candidates = tuple(
        (float(ang % (2 * math.pi)), float(t[0]), float(t[1]), exact_score(build(ang, t), q, metric, units))
        for _, ang, t in refined
    )
    ang, tx, ty, score = candidates[0]
    return PathAlignment(
        rotation_rad=ang,
        tx_m=tx,
        ty_m=ty,
        score=score,
        units=units,
        coarse_rotations_rad=rotations,
        coarse_scores=_to_units(per_rot, units),
        candidates=candidates,
    )
