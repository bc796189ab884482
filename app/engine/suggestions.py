"""Where to walk next (issue 21 item 3): the per-hexagon map entropy layer of a map (eq. 28) and the
areas where more walking would lower its map entropy (eq. 26) most, with the expected gain.

Definitions (bits; erratum 1 of the reference README for the units):

- **Layer.** Per hexagon i of the map: its entropy h_i = h(Dir(u_i)), u_i = C_i + alpha (eq. 28,
  erratum 3) and its total count C_i = sum_j C_ij (each crossing into or out of it counts once).
- **Expected gain of a hexagon.** If k more edge crossings of hexagon i were observed, they would be
  drawn from its posterior predictive, the Dirichlet-multinomial X ~ DirMult(k, u_i) (the eq. 18
  probabilities marginalised over Dir(u_i)), and its posterior would become Dir(u_i + X). The expected
  gain is the expected drop of its contribution h_i / N_h to the map entropy (eq. 26, N_h the map's
  hexagons, kept fixed):

      g_i(k) = (h(Dir(u_i)) - E_X[h(Dir(u_i + X))]) / N_h  >= 0.

  The numerator is the mutual information between the hexagon's transition probabilities and the k
  crossings (conditioning lowers entropy on average), so the gain is never negative and grows with k.
  It is computed exactly: with v = u + x and v0 = u0 + k fixed, eq. 28 is
  sum_j f(v_j) - lnGamma(v0) + (v0 - 6) psi(v0), f(v) = lnGamma(v) - (v - 1) psi(v), so its
  expectation only needs the marginals X_j ~ BetaBinomial(k, u_j, u0 - u_j):
  E[h] = sum_j sum_{m=0..k} P(X_j = m) f(u_j + m) - lnGamma(u0 + k) + (u0 + k - 6) psi(u0 + k),
  O(n 6 (k + 1)), vectorised (tests: brute force over every outcome and Monte Carlo).
- **Frontier hexagon.** A visited hexagon with at least one edge into an unvisited one (a hexagon the
  map lacks) whose eq. 18 probability of stepping out over those edges,
  sum_{j unvisited} u_ij / u_i, is at least ``frontier_min_exit_prob``: where the map says a walker
  may well go on into unmapped space (a corridor walked often has little mass on its walls' edges).
- **Thin hexagon.** Any other visited hexagon with total count C_i <= ``thin_max_count``.
- **Areas.** Frontier and thin hexagons are grouped greedily: the candidate of highest gain not yet in
  an area seeds one, with every candidate not yet taken within ``area_radius_hexes`` hexagons of it.
  An area's expected gain is the sum of its hexagons' g_i(k) (the expected drop of eq. 26 if each of
  them saw k more crossings); its kind is "frontier" if it holds a frontier hexagon, else "thin"; its
  centre the mean of its hexagons' centres, in the map's frame. Areas are ranked by gain, highest first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import digamma, gammaln

from app.engine import entropy, hexgrid
from app.engine.transition_map import TransitionMap, hex_keys

_LN2 = math.log(2.0)
#: defaults of :func:`suggest`
DEFAULT_CROSSINGS = 4
DEFAULT_FRONTIER_MIN_EXIT_PROB = 0.25
DEFAULT_THIN_MAX_COUNT = 4.0
DEFAULT_AREA_RADIUS_HEXES = 1
MAX_CROSSINGS = 1000


def _f(v: np.ndarray) -> np.ndarray:
    """lnGamma(v) - (v - 1) psi(v): the per-edge part of eq. 28 (nats)."""
    return gammaln(v) - (v - 1.0) * digamma(v)


def expected_entropy_after_nats(u, crossings: int) -> np.ndarray:
    """E_X[h(Dir(u + X))] in nats over the last axis, X ~ DirMult(crossings, u): the expected eq. 28
    entropy of a hexagon after ``crossings`` more crossings drawn from its posterior predictive
    (exact, by the Beta-binomial marginals; see the module docstring)."""
    u = np.asarray(u, np.float64)
    if u.ndim == 0 or not (np.all(np.isfinite(u)) and np.all(u > 0)):
        raise ValueError("Dirichlet parameters u must be finite and > 0, shape (..., K)")
    k = int(crossings)
    if k != crossings or k < 0 or k > MAX_CROSSINGS:
        raise ValueError(f"crossings must be an integer in 0..{MAX_CROSSINGS}, got {crossings!r}")
    n_edges = u.shape[-1]
    u0 = u.sum(axis=-1, keepdims=True)
    m = np.arange(k + 1, dtype=np.float64)
    a = u[..., None]  # (..., K, 1)
    b = (u0 - u)[..., None]
    # log BetaBinomial(m; k, a, b) = ln C(k, m) + ln B(m + a, k - m + b) - ln B(a, b)
    log_choose = gammaln(k + 1.0) - gammaln(m + 1.0) - gammaln(k - m + 1.0)
    log_pmf = (
        log_choose
        + gammaln(m + a)
        + gammaln(k - m + b)
        - gammaln(k + a + b)
        - (gammaln(a) + gammaln(b) - gammaln(a + b))
    )
    per_edge = (np.exp(log_pmf) * _f(a + m)).sum(axis=-1)  # (..., K)
    v0 = u0[..., 0] + k
    return per_edge.sum(axis=-1) - gammaln(v0) + (v0 - n_edges) * digamma(v0)


def entropy_drop_bits(u, crossings: int) -> np.ndarray:
    """h(Dir(u)) - E_X[h(Dir(u + X))] in bits, X ~ DirMult(crossings, u): the mutual information of a
    hexagon's transition probabilities and ``crossings`` more crossings (>= 0)."""
    u = np.asarray(u, np.float64)
    drop = entropy.dirichlet_entropy_nats(u) - expected_entropy_after_nats(u, crossings)
    return np.maximum(drop, 0.0) / _LN2  # rounding can leave -1e-15 at crossings = 0


@dataclass(frozen=True, eq=False)
class HexLayer:
    """Per hexagon of a map (its row order): q, r, entropy (eq. 28) and total count, whether it is a
    frontier or thin hexagon, and its expected gain (drop of eq. 26 for ``crossings`` more crossings)."""

    qr: np.ndarray
    entropy_bits: np.ndarray
    total_count: np.ndarray
    frontier: np.ndarray
    thin: np.ndarray
    expected_gain_bits: np.ndarray
    crossings: int


@dataclass(frozen=True)
class Area:
    """A group of frontier or thin hexagons to walk: its hexagons (rows of the map), centre in the map's
    frame, kind and expected gain (drop of eq. 26, bits)."""

    rows: tuple[int, ...]
    qr: tuple[tuple[int, int], ...]
    x_m: float
    y_m: float
    kind: str
    expected_gain_bits: float


@dataclass(frozen=True, eq=False)
class Suggestions:
    layer: HexLayer
    #: every area, ranked by expected gain (highest first)
    areas: list[Area]
    map_entropy_bits: float


def _check(name: str, value: float, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (lo <= value <= hi):
        raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def hex_layer(
    tmap: TransitionMap,
    crossings: int = DEFAULT_CROSSINGS,
    frontier_min_exit_prob: float = DEFAULT_FRONTIER_MIN_EXIT_PROB,
    thin_max_count: float = DEFAULT_THIN_MAX_COUNT,
) -> HexLayer:
    """The per-hexagon layer of a map (see the module docstring). An empty map: EmptyMapError."""
    _check("frontier_min_exit_prob", frontier_min_exit_prob, 0.0, 1.0)
    _check("thin_max_count", thin_max_count, 0.0, 1e12)
    if tmap.n_hexes == 0:
        raise entropy.EmptyMapError("an empty map (no hexagons) has no entropy layer nor suggestions")
    u = tmap.u()
    h_bits = entropy.hex_entropies(tmap, "bits")
    total = tmap.counts.sum(axis=1)
    nq = tmap.qr[:, 0:1] + hexgrid.NEIGHBOUR_OFFSETS[None, :, 0]
    nr = tmap.qr[:, 1:2] + hexgrid.NEIGHBOUR_OFFSETS[None, :, 1]
    unvisited = (tmap.lookup(np.stack([nq.ravel(), nr.ravel()], 1)) < 0).reshape(-1, 6)
    exit_prob = (u * unvisited).sum(axis=1) / u.sum(axis=1)
    frontier = unvisited.any(axis=1) & (exit_prob >= frontier_min_exit_prob)
    thin = ~frontier & (total <= thin_max_count)
    gain = entropy_drop_bits(u, crossings) / tmap.n_hexes
    return HexLayer(tmap.qr.copy(), h_bits, total, frontier, thin, gain, int(crossings))


def _ring_offsets(radius: int) -> np.ndarray:
    """Axial offsets (m, 2) of every hexagon within ``radius`` of the origin, the origin included."""
    span = np.arange(-radius, radius + 1)
    grid_q, grid_r = np.meshgrid(span, span, indexing="ij")
    dq, dr = grid_q.ravel(), grid_r.ravel()
    keep = hexgrid.hex_distance(0, 0, dq, dr) <= radius
    return np.stack([dq[keep], dr[keep]], 1)


def suggest(
    tmap: TransitionMap,
    crossings: int = DEFAULT_CROSSINGS,
    frontier_min_exit_prob: float = DEFAULT_FRONTIER_MIN_EXIT_PROB,
    thin_max_count: float = DEFAULT_THIN_MAX_COUNT,
    area_radius_hexes: int = DEFAULT_AREA_RADIUS_HEXES,
) -> Suggestions:
    """The layer and every area of frontier and thin hexagons, ranked by expected gain (module
    docstring). An empty map: EmptyMapError; a bad parameter: ValueError."""
    if (
        isinstance(area_radius_hexes, bool)
        or not isinstance(area_radius_hexes, int)
        or not (0 <= area_radius_hexes <= 10)
    ):
        raise ValueError(f"area_radius_hexes must be an integer in 0..10, got {area_radius_hexes!r}")
    layer = hex_layer(tmap, crossings, frontier_min_exit_prob, thin_max_count)
    cand = np.flatnonzero(layer.frontier | layer.thin)
    # highest gain first; ties by row (the map's canonical order), so the areas are deterministic
    cand = cand[np.lexsort((cand, -layer.expected_gain_bits[cand]))]
    row_of = {int(k): int(i) for k, i in zip(tmap.keys[cand], cand, strict=True)}
    taken = np.zeros(tmap.n_hexes, bool)
    ring = _ring_offsets(area_radius_hexes)
    cx, cy = hexgrid.hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    areas: list[Area] = []
    for seed in cand:
        if taken[seed]:
            continue
        near = hex_keys(tmap.qr[seed, 0] + ring[:, 0], tmap.qr[seed, 1] + ring[:, 1])
        rows = sorted(i for k in near.tolist() if (i := row_of.get(k)) is not None and not taken[i])
        taken[rows] = True
        idx = np.array(rows)
        kind = "frontier" if layer.frontier[idx].any() else "thin"
        areas.append(
            Area(
                tuple(rows),
                tuple((int(q), int(r)) for q, r in tmap.qr[idx]),
                float(cx[idx].mean()),
                float(cy[idx].mean()),
                kind,
                float(layer.expected_gain_bits[idx].sum()),
            )
        )
    areas.sort(key=lambda a: (-a.expected_gain_bits, a.rows[0]))
    return Suggestions(layer, areas, float(layer.entropy_bits.mean()))
