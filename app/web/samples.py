"""Synthetic maps for the benchmarks and the browser tests: many hexagons with fractional counts."""

from __future__ import annotations

import numpy as np

from app.engine import hexgrid
from app.engine.transition_map import TransitionMap, hex_keys


def disc_map(n_hexes: int, rng: np.random.Generator, crossed_frac: float = 0.3) -> TransitionMap:
    """The ``n_hexes`` hexagons nearest the origin (ties by (q, r)); each edge between two of them is
    crossed, with probability ``crossed_frac``, an exponential (fractional, mean 3) number of times."""
    side = int(np.ceil(np.sqrt(n_hexes / 3.0))) + 2
    q, r = np.meshgrid(np.arange(-side, side + 1), np.arange(-side, side + 1), indexing="ij")
    q, r = q.ravel(), r.ravel()
    x, y = hexgrid.hex_to_point(q, r)
    order = np.lexsort((r, q, np.round(np.hypot(x, y), 9)))[:n_hexes]
    q, r = q[order], r[order]
    keys = np.sort(hex_keys(q, r))
    e_q, e_r = np.repeat(q, 3), np.repeat(r, 3)  # edges 0, 1, 2 of every hexagon: each inner edge once
    e_k = np.tile(np.arange(3), len(q))
    nq, nr = e_q + hexgrid.NEIGHBOUR_OFFSETS[e_k, 0], e_r + hexgrid.NEIGHBOUR_OFFSETS[e_k, 1]
    nkey = hex_keys(nq, nr)
    pos = np.minimum(np.searchsorted(keys, nkey), len(keys) - 1)
    inner = keys[pos] == nkey
    w = np.where(rng.random(len(e_q)) < crossed_frac, rng.exponential(3.0, len(e_q)), 0.0)
    use = inner & (w > 0)
    tmap = TransitionMap.from_crossings(e_q[use], e_r[use], e_k[use], w[use])
    return tmap.with_hexes(np.stack([q, r], axis=1))
