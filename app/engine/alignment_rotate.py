"""Many rotations of one map at once: the rotation step of map alignment (:mod:`app.engine.alignment`).

:func:`rotated_maps` gives, bit for bit, ``[p.transformed(a, 0, 0, pivot_m) for a in rotations_rad]``
(each counted edge's moved midpoint gives its count to the nearest grid edge, the hexagons' moved
centres are kept): the per-edge midpoints and centres relative to the pivot are computed once, and one
compiled kernel per rotation re-grids them into a dense index box over the rotated map's bounding box,
whose scan in (q, r) order yields the sorted hexagons without a sort. Same floating-point operations
in the same order as :func:`app.engine.transition_map._transform`, so the same maps (checked by
tests/engine/test_alignment.py). A map whose rotated box is too large for the dense index falls back
to :meth:`TransitionMap.transformed` for that rotation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from app.engine import hexgrid
from app.engine.hexgrid import _point_to_hex_scalar
from app.engine.transition_map import TransitionMap

#: Most cells of the dense index box of one rotation (int32 each: 64 MiB); larger maps fall back.
MAX_BOX_CELLS = 1 << 24

_OFF_Q = hexgrid.NEIGHBOUR_OFFSETS[:, 0].copy()
_OFF_R = hexgrid.NEIGHBOUR_OFFSETS[:, 1].copy()
_NX = hexgrid.EDGE_NORMALS[:, 0].copy()
_NY = hexgrid.EDGE_NORMALS[:, 1].copy()


@njit(cache=True)
def _rotate_kernel(ex, ey, ew, hx, hy, c, s, px, py, sx, sy, radius, max_cells):
    """One rotation (then the shift sx, sy): edges (ex, ey) and centres (hx, hy) relative to the pivot,
    edge weights ew.

    Returns (qr, counts) sorted by (q, r), or empty arrays with ok = False when the box is too large.
    Arithmetic as in transition_map._transform / nearest_edge / hexgrid.point_to_hex.
    """
    n_e = ex.shape[0]
    n_h = hx.shape[0]
    eq = np.empty(n_e, np.int64)
    er = np.empty(n_e, np.int64)
    ek = np.empty(n_e, np.int64)
    hq = np.empty(n_h, np.int64)
    hr = np.empty(n_h, np.int64)
    q_lo = r_lo = np.iinfo(np.int64).max
    q_hi = r_hi = np.iinfo(np.int64).min
    for e in range(n_e):
        x = c * ex[e] - s * ey[e] + px + sx
        y = s * ex[e] + c * ey[e] + py + sy
        q, r = _point_to_hex_scalar(x, y, radius)
        dx = x - hexgrid.SQRT3 * radius * (q + r / 2.0)
        dy = y - 1.5 * radius * r
        best = 0
        best_p = dx * _NX[0] + dy * _NY[0]
        for k in range(1, 6):
            p = dx * _NX[k] + dy * _NY[k]
            if p > best_p:
                best_p = p
                best = k
        eq[e] = q
        er[e] = r
        ek[e] = best
        qn = q + _OFF_Q[best]
        rn = r + _OFF_R[best]
        q_lo = min(q_lo, q, qn)
        q_hi = max(q_hi, q, qn)
        r_lo = min(r_lo, r, rn)
        r_hi = max(r_hi, r, rn)
    for h in range(n_h):
        x = c * hx[h] - s * hy[h] + px + sx
        y = s * hx[h] + c * hy[h] + py + sy
        q, r = _point_to_hex_scalar(x, y, radius)
        hq[h] = q
        hr[h] = r
        q_lo = min(q_lo, q)
        q_hi = max(q_hi, q)
        r_lo = min(r_lo, r)
        r_hi = max(r_hi, r)
    n_q = q_hi - q_lo + 1
    n_r = r_hi - r_lo + 1
    if n_e + n_h == 0 or n_q * n_r > max_cells:
        return np.zeros((0, 2), np.int64), np.zeros((0, 6)), False
    index = np.full((n_q, n_r), -1, np.int32)
    for e in range(n_e):
        index[eq[e] - q_lo, er[e] - r_lo] = 0
        index[eq[e] + _OFF_Q[ek[e]] - q_lo, er[e] + _OFF_R[ek[e]] - r_lo] = 0
    for h in range(n_h):
        index[hq[h] - q_lo, hr[h] - r_lo] = 0
    n = 0
    for i in range(n_q):
        for j in range(n_r):
            if index[i, j] == 0:
                n += 1
    qr = np.empty((n, 2), np.int64)
    n = 0
    for i in range(n_q):
        for j in range(n_r):
            if index[i, j] == 0:
                index[i, j] = n
                qr[n, 0] = i + q_lo
                qr[n, 1] = j + r_lo
                n += 1
    counts = np.zeros((n, 6))
    # from_crossings' np.add.at order: every crossing's own side first, then every neighbour's side.
    for e in range(n_e):
        counts[index[eq[e] - q_lo, er[e] - r_lo], ek[e]] += ew[e]
    for e in range(n_e):
        k = ek[e]
        counts[index[eq[e] + _OFF_Q[k] - q_lo, er[e] + _OFF_R[k] - r_lo], (k + 3) % 6] += ew[e]
    return qr, counts, True


def rotator(p: TransitionMap, pivot_m=(0.0, 0.0), shift_m=(0.0, 0.0)) -> Callable[[float], TransitionMap]:
    """``a -> p.transformed(a, *shift_m, pivot_m)``, with the per-edge and per-centre work done once."""
    radius = float(p.hex_radius_m)
    px, py = float(pivot_m[0]), float(pivot_m[1])
    rows, ks = np.nonzero(p.counts[:, :3] > 0)  # each undirected edge once, as in _transform
    cx, cy = hexgrid.hex_to_point(p.qr[rows, 0], p.qr[rows, 1], radius)
    apothem = 0.5 * hexgrid.SQRT3 * radius
    ex = cx + apothem * hexgrid.EDGE_NORMALS[ks, 0] - px
    ey = cy + apothem * hexgrid.EDGE_NORMALS[ks, 1] - py
    ew = np.ascontiguousarray(p.counts[rows, ks])
    hx, hy = hexgrid.hex_to_point(p.qr[:, 0], p.qr[:, 1], radius)
    hx, hy = hx - px, hy - py

    sx, sy = float(shift_m[0]), float(shift_m[1])

    def rotate(rotation_rad: float) -> TransitionMap:
        c, s = math.cos(float(rotation_rad)), math.sin(float(rotation_rad))
        qr, counts, ok = _rotate_kernel(ex, ey, ew, hx, hy, c, s, px, py, sx, sy, radius, MAX_BOX_CELLS)
        if not ok:
            return p.transformed(float(rotation_rad), sx, sy, (px, py))
        return TransitionMap(qr, counts, p.hex_radius_m, p.alpha)

    return rotate


def rotated_maps(p: TransitionMap, rotations_rad, pivot_m=(0.0, 0.0)) -> list[TransitionMap]:
    """``[p.transformed(a, 0.0, 0.0, pivot_m) for a in rotations_rad]``."""
    rotate = rotator(p, pivot_m)
    return [rotate(a) for a in np.asarray(rotations_rad, np.float64).reshape(-1)]
