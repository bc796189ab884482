"""Aligning and merging maps of multi-storey buildings (issue 22 item 4): the rigid transform of the
plane plus a level offset and the height offset it implies.

Each walk's levels are numbered from its own start floor (level 0) and its heights are above that
floor, so two walks of one building can number the same floor differently. :func:`align_levels`
finds the plane's transform from the maps folded onto one plane (eq. 35/37, the KL grid search of
:mod:`app.engine.alignment`), then every level offset ``s`` that makes the levels overlap: P's level L
is Q's level L + s. Each offset is scored by the relative map entropy (eq. 35/37 with the alpha prior
over eight faces) of P's prisms, moved, against Q's over the union of both maps' prisms, so the
levels align by their shapes and by their vertical transitions (a staircase or a lift is an up/down
face where both maps have one). :func:`merge_levels` sums the levels so matched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.engine import alignment, entropy, hexgrid
from app.engine import transition_map as tm
from app.engine.level_map import LevelMap
from app.engine.transition_map import TransitionMap, hex_keys
from app.engine.turbo.model import Transform


@dataclass(frozen=True)
class LevelAlignment:
    """P onto Q: ``transform`` in the plane, P's level L is Q's ``L + level_offset``, and the height
    offset (m) between their floors where both maps know them (None otherwise); ``scores_bits`` by
    level offset tried."""

    transform: Transform
    level_offset: int
    height_offset_m: float | None
    score_bits: float
    scores_bits: dict[int, float]


def moved(lmap: LevelMap, t: Transform, level_offset: int = 0, height_offset_m: float = 0.0) -> LevelMap:
    """A multi-level map moved by ``t`` in the plane (each level re-discretised as
    :meth:`TransitionMap.transformed`; each vertical face to the hexagon its centre moves into), its
    levels renumbered by ``level_offset`` and its floor heights raised by ``height_offset_m``."""
    levels = {L + level_offset: t.apply_map(m) for L, m in lmap.levels.items()}
    up = {}
    for L, (qr, counts) in lmap.up.items():
        x, y = hexgrid.hex_to_point(qr[:, 0], qr[:, 1], _radius(lmap))
        xy = t.apply_points(np.stack([x, y], 1))
        q, r = hexgrid.point_to_hex(xy[:, 0], xy[:, 1], _radius(lmap))
        up[L + level_offset] = _summed_faces(np.stack([q, r], 1), counts)
    heights = {L + level_offset: h + height_offset_m for L, h in lmap.heights_m.items()}
    return LevelMap(levels, up, heights)


def _summed_faces(qr: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical faces (qr (n, 2), counts (n,)) with the counts of a hexagon listed twice added, sorted."""
    keys, inverse = np.unique(hex_keys(qr[:, 0], qr[:, 1]), return_inverse=True)
    summed = np.zeros(len(keys))
    np.add.at(summed, inverse, counts)
    return tm.keys_to_qr(keys), summed


def _radius(lmap: LevelMap) -> float:
    return next(iter(lmap.levels.values())).hex_radius_m


def _prism_table(lmap: LevelMap) -> tuple[np.ndarray, np.ndarray]:
    """Every prism's key (level, q, r) -> counts (8,), as (keys (n, 3), counts (n, 8))."""
    rows, counts = [], []
    for L in sorted(lmap.levels):
        qr, c = lmap.prisms(L)
        rows.append(np.column_stack([np.full(len(qr), L), qr]))
        counts.append(c)
    return np.concatenate(rows), np.concatenate(counts)


def relative_prism_entropy_bits(p: LevelMap, q: LevelMap) -> float:
    """d_KL(P || Q) (eq. 35/37) over the union of both maps' prisms, eight faces each, every prism
    padded with zero counts where a map lacks it and Dir(C + alpha) of each map's own alpha."""
    kp, cp = _prism_table(p)
    kq, cq = _prism_table(q)
    allk = np.unique(np.concatenate([kp, kq]), axis=0)
    up = np.zeros((len(allk), 8))
    vq = np.zeros((len(allk), 8))
    index = {tuple(k): i for i, k in enumerate(allk.tolist())}
    up[[index[tuple(k)] for k in kp.tolist()]] = cp
    vq[[index[tuple(k)] for k in kq.tolist()]] = cq
    return float(entropy.dirichlet_kl_nats(up + p.alpha, vq + q.alpha).sum() / math.log(2.0))


def align_levels(
    p: LevelMap,
    q: LevelMap,
    *,
    rotation_step_deg: float = 1.0,
    max_shift_m: float = 20.0,
    transform: Transform | None = None,
) -> LevelAlignment:
    """P onto Q (module docstring); ``transform`` skips the plane's search (e.g. a path alignment's)."""
    if transform is None:
        found = alignment.align_maps(
            p.folded(), q.folded(), rotation_step_deg=rotation_step_deg, max_shift_m=max_shift_m
        )
        transform = Transform(found.rotation_rad, found.tx_m, found.ty_m)
    lo = min(q.levels) - max(p.levels)
    hi = max(q.levels) - min(p.levels)
    base = moved(p, transform)
    scores = {s: relative_prism_entropy_bits(moved(base, Transform(), s), q) for s in range(lo, hi + 1)}
    best = min(scores, key=lambda s: (scores[s], abs(s)))
    pairs = [
        q.heights_m[L + best] - h
        for L, h in p.heights_m.items()
        if L + best in q.heights_m and L + best in q.levels
    ]
    height = float(np.mean(pairs)) if pairs else None
    return LevelAlignment(transform, best, height, scores[best], scores)


def merge_levels(maps: list[LevelMap]) -> LevelMap:
    """The levels of maps already in one frame and one numbering summed: counts of a level and of the
    faces between two levels add; a floor's height is the first map's that knows it."""
    levels: dict[int, list[TransitionMap]] = {}
    up: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    heights: dict[int, float] = {}
    for m in maps:
        for L, hm in m.levels.items():
            levels.setdefault(L, []).append(hm)
        for L, pair in m.up.items():
            up.setdefault(L, []).append(pair)
        for L, h in m.heights_m.items():
            heights.setdefault(L, h)
    out_levels = {L: tm.sum_maps(ms) for L, ms in levels.items()}
    out_up = {}
    for L, pairs in up.items():
        out_up[L] = _summed_faces(
            np.concatenate([f[0] for f in pairs]), np.concatenate([f[1] for f in pairs])
        )
    return LevelMap(out_levels, out_up, heights)
