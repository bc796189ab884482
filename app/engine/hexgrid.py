"""The hexagon grid: conventions, point <-> hex, neighbours and exact edge crossings of a step.

Conventions (used by every other module and by the map file format):

- Pointy-top hexagons of radius ``R = hex_radius_m`` (centre to vertex, default 0.5 m); neighbouring
  centres are ``sqrt(3) * R`` apart.
- Axial coordinates ``(q, r)``; the centre of ``(q, r)`` is ``x = sqrt(3) R (q + r/2)``, ``y = 1.5 R r``
  with y pointing up.
- Edge / direction ``k = 0..5`` points at angle ``60 deg * k`` counter-clockwise from +x; the
  neighbour across edge k is ``(q, r) + NEIGHBOUR_OFFSETS[k]`` with offsets
  ``(+1,0), (0,+1), (-1,+1), (-1,0), (0,-1), (+1,-1)``; ``opposite(k) = (k + 3) % 6``.
- Edge k of a hexagon is the side whose outward normal points at angle ``60 deg * k``; it lies on the
  line ``n_k . (p - c) = sqrt(3)/2 R`` and runs between the vertices at angles ``60k - 30`` and
  ``60k + 30`` degrees.
- Ties: an isolated point exactly on a boundary belongs to the hexagon cube rounding gives
  (:func:`point_to_hex`). A step starts in a known hexagon (the walk's previous one) and leaves a
  hexagon only when it passes strictly beyond an edge: a step ending exactly on an edge has not
  crossed it. A step through a vertex is treated as displaced infinitesimally to its right, so it
  crosses the edges on that side in order (see :func:`crossings_kernel`). The crossings of a walk
  therefore always form a connected chain of neighbours, each edge crossed once per passage.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT3 = math.sqrt(3.0)
DEFAULT_HEX_RADIUS_M = 0.5

NEIGHBOUR_OFFSETS = np.array([(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)], dtype=np.int64)
#: Unit outward normals of the six edges, direction k at angle 60 deg * k.
#: Written out exactly (cos/sin of multiples of 60 deg) so that an edge parallel to a step has rate 0.
EDGE_NORMALS = np.array(
    [(1.0, 0.0), (0.5, SQRT3 / 2), (-0.5, SQRT3 / 2), (-1.0, 0.0), (-0.5, -SQRT3 / 2), (0.5, -SQRT3 / 2)],
    dtype=np.float64,
)


def opposite(k):
    """The edge of the neighbour that is shared with edge k of this hexagon."""
    return (np.asarray(k) + 3) % 6


def hex_to_point(q, r, hex_radius_m: float = DEFAULT_HEX_RADIUS_M) -> tuple[np.ndarray, np.ndarray]:
    """Centre (x_m, y_m) of axial hexagon(s) (q, r); vectorised."""
    q = np.asarray(q, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    return SQRT3 * hex_radius_m * (q + r / 2.0), 1.5 * hex_radius_m * r


def point_to_hex(x_m, y_m, hex_radius_m: float = DEFAULT_HEX_RADIUS_M) -> tuple[np.ndarray, np.ndarray]:
    """Axial hexagon (q, r) containing point(s) (x_m, y_m), by cube rounding; vectorised."""
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    fq = (SQRT3 / 3.0 * x - y / 3.0) / hex_radius_m
    fr = (2.0 / 3.0 * y) / hex_radius_m
    return _cube_round(fq, fr)


def _cube_round(fq, fr):
    fs = -fq - fr
    q = np.floor(fq + 0.5)
    r = np.floor(fr + 0.5)
    s = np.floor(fs + 0.5)
    dq = np.abs(q - fq)
    dr = np.abs(r - fr)
    ds = np.abs(s - fs)
    fix_q = (dq > dr) & (dq > ds)
    fix_r = ~fix_q & (dr > ds)
    q = np.where(fix_q, -r - s, q)
    r = np.where(fix_r, -q - s, r)
    return q.astype(np.int64), r.astype(np.int64)


def neighbours(q, r) -> tuple[np.ndarray, np.ndarray]:
    """The six neighbours of hexagon(s) (q, r): arrays of shape (..., 6), column k across edge k."""
    q = np.asarray(q, dtype=np.int64)[..., None]
    r = np.asarray(r, dtype=np.int64)[..., None]
    return q + NEIGHBOUR_OFFSETS[:, 0], r + NEIGHBOUR_OFFSETS[:, 1]


def hex_distance(q0, r0, q1, r1) -> np.ndarray:
    """Grid distance in steps between hexagons; vectorised."""
    dq = np.asarray(q1) - np.asarray(q0)
    dr = np.asarray(r1) - np.asarray(r0)
    return (np.abs(dq) + np.abs(dr) + np.abs(dq + dr)) // 2


@njit(cache=True)
def _point_to_hex_scalar(x, y, radius):
    fq = (SQRT3 / 3.0 * x - y / 3.0) / radius
    fr = (2.0 / 3.0 * y) / radius
    fs = -fq - fr
    q = math.floor(fq + 0.5)
    r = math.floor(fr + 0.5)
    s = math.floor(fs + 0.5)
    dq = abs(q - fq)
    dr = abs(r - fr)
    ds = abs(s - fs)
    if dq > dr and dq > ds:
        q = -r - s
    elif dr > ds:
        r = -q - s
    return np.int64(q), np.int64(r)


_OFF_Q = NEIGHBOUR_OFFSETS[:, 0].copy()
_OFF_R = NEIGHBOUR_OFFSETS[:, 1].copy()
_NX = EDGE_NORMALS[:, 0].copy()
_NY = EDGE_NORMALS[:, 1].copy()


@njit(cache=True)
def crossings_kernel(q, r, x0, y0, x1, y1, radius, out_q, out_r, out_k):
    """Walk segment (x0,y0)->(x1,y1) from hexagon (q, r) hex by hex; write crossings to out_*.

    Returns (n, q_end, r_end); n = -1 if the output arrays are too small. Exact: inside a hexagon
    the segment leaves through the edge line it reaches first (smallest t among edges it moves
    towards; edge k lies on n_k . (p - c) = sqrt(3)/2 R). A step ending exactly on an edge (t = 1)
    has not crossed it. Vertex rule: when two edges are reached at the same t (within 1e-12), the
    segment is treated as displaced infinitesimally to its right, i.e. the edge whose normal is more
    clockwise from the motion is crossed first.
    """
    dx = x1 - x0
    dy = y1 - y0
    apothem = 0.5 * SQRT3 * radius
    cap = out_q.shape[0]
    n = 0
    while True:
        px = x0 - SQRT3 * radius * (q + r / 2.0)
        py = y0 - 1.5 * radius * r
        best_t = 2.0
        best_k = -1
        for k in range(6):
            rate = _NX[k] * dx + _NY[k] * dy
            if rate <= 0.0:
                continue
            t = (apothem - (_NX[k] * px + _NY[k] * py)) / rate
            if t < best_t - 1e-12:
                best_t = t
                best_k = k
            elif t < best_t + 1e-12:
                cross_k = _NX[k] * dy - _NY[k] * dx
                cross_b = _NX[best_k] * dy - _NY[best_k] * dx
                if cross_k > cross_b:
                    best_t = t
                    best_k = k
        if best_k < 0 or best_t >= 1.0:
            return n, q, r
        if n >= cap:
            return -1, q, r
        out_q[n] = q
        out_r[n] = r
        out_k[n] = best_k
        n += 1
        q += _OFF_Q[best_k]
        r += _OFF_R[best_k]


def max_crossings(step_length_m: float, hex_radius_m: float) -> int:
    """Upper bound on the edges a segment of this length can cross (buffer size for the kernel)."""
    return int(step_length_m / (0.5 * SQRT3 * hex_radius_m)) * 2 + 4


def step_crossings(
    p0, p1, hex_radius_m: float = DEFAULT_HEX_RADIUS_M, start_hex: tuple[int, int] | None = None
) -> tuple[list[tuple[int, int, int]], tuple[int, int]]:
    """Ordered (q, r, k) edge crossings of the step p0 -> p1 and the hexagon it ends in.

    The step starts in ``start_hex`` (default: the hexagon containing p0), so a walk's consecutive
    steps always form one connected chain even when a pose lies exactly on a boundary.
    """
    x0, y0, x1, y1 = (float(v) for v in (p0[0], p0[1], p1[0], p1[1]))
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)):
        raise ValueError("step end points must be finite")
    if start_hex is None:
        q0, r0 = _point_to_hex_scalar(x0, y0, float(hex_radius_m))
    else:
        q0, r0 = start_hex
    cap = max_crossings(math.hypot(x1 - x0, y1 - y0), hex_radius_m)
    out = np.empty((3, cap), np.int64)
    n, qe, re = crossings_kernel(
        np.int64(q0), np.int64(r0), x0, y0, x1, y1, float(hex_radius_m), out[0], out[1], out[2]
    )
    if n < 0:
        raise ValueError("start_hex does not contain p0")
    return [(int(out[0, i]), int(out[1, i]), int(out[2, i])) for i in range(n)], (int(qe), int(re))


@njit(cache=True)
def _path_kernel(x, y, radius, out_q, out_r, out_k):
    q, r = _point_to_hex_scalar(x[0], y[0], radius)
    n = 0
    for i in range(len(x) - 1):
        m, q, r = crossings_kernel(
            q, r, x[i], y[i], x[i + 1], y[i + 1], radius, out_q[n:], out_r[n:], out_k[n:]
        )
        if m < 0:
            return -1
        n += m
    return n


#: hexagon key q * 2**32 + r, ordered like (q, r) lexicographically (transition_map.hex_keys)
_KEY_SCALE = np.int64(2**32)


@njit(cache=True)
def _path_counts_kernel(x, y, radius, buf_q, buf_r, buf_k):
    """Keys (sorted, unique) of the hexagons a path visits and their counts of crossed edges, each
    crossing counted on both sides; the start hexagon is held with no count."""
    n = _path_kernel(x, y, radius, buf_q, buf_r, buf_k)
    if n < 0:
        return -1, np.zeros(0, np.int64), np.zeros((0, 6))
    q0, r0 = _point_to_hex_scalar(x[0], y[0], radius)
    m = 2 * n + 1
    keys = np.empty(m, np.int64)
    edges = np.empty(m, np.int64)
    for i in range(n):
        k = buf_k[i]
        keys[2 * i] = buf_q[i] * _KEY_SCALE + buf_r[i]
        edges[2 * i] = k
        keys[2 * i + 1] = (buf_q[i] + NEIGHBOUR_OFFSETS[k, 0]) * _KEY_SCALE + (
            buf_r[i] + NEIGHBOUR_OFFSETS[k, 1]
        )
        edges[2 * i + 1] = (k + 3) % 6
    keys[m - 1] = np.int64(q0) * _KEY_SCALE + np.int64(r0)
    edges[m - 1] = -1
    order = np.argsort(keys)
    out = np.empty(m, np.int64)
    counts = np.zeros((m, 6))
    u = 0
    for j in range(m):
        key = keys[order[j]]
        if u == 0 or key != out[u - 1]:
            out[u] = key
            u += 1
        e = edges[order[j]]
        if e >= 0:
            counts[u - 1, e] += 1.0
    return u, out[:u].copy(), counts[:u].copy()


def _path_inputs(xy: np.ndarray, hex_radius_m: float):
    """A path's (n >= 2, 2) finite positions as the kernels take them: x, y, radius and a crossing
    buffer (3, cap) large enough for the whole path."""
    if not np.all(np.isfinite(xy)):
        raise ValueError("path positions must be finite")
    length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    cap = max_crossings(length, hex_radius_m) + 4 * len(xy)
    return xy[:, 0].copy(), xy[:, 1].copy(), float(hex_radius_m), np.empty((3, cap), np.int64)


def path_hex_counts(xy_m: np.ndarray, hex_radius_m: float = DEFAULT_HEX_RADIUS_M):
    """The map of a polyline of positions (n >= 2, 2) in one compiled pass: sorted unique hexagon keys
    (q * 2**32 + r) and their (m, 6) counts, every crossed edge counted once on each side, the start
    hexagon held even with no crossing (what ``TransitionMap.from_path`` builds)."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        raise ValueError("a path needs at least two positions")
    x, y, radius, out = _path_inputs(xy, hex_radius_m)
    n, keys, counts = _path_counts_kernel(x, y, radius, out[0], out[1], out[2])
    if n < 0:
        raise ValueError("path crossing buffer overflow")
    return keys, counts


def path_crossings(xy_m: np.ndarray, hex_radius_m: float = DEFAULT_HEX_RADIUS_M):
    """All crossings of a polyline of positions (n, 2): arrays q, r, k in walking order.

    Consecutive steps are chained (each starts in the hexagon the previous one ended in).
    """
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    x, y, radius, out = _path_inputs(xy, hex_radius_m)
    n = _path_kernel(x, y, radius, out[0], out[1], out[2])
    if n < 0:
        raise ValueError("path crossing buffer overflow")
    return out[0, :n].copy(), out[1, :n].copy(), out[2, :n].copy()
