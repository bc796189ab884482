"""Maps of multi-storey buildings: one hexagon map per level and the vertical transitions between levels
(the grid of hexagonal prisms of Garcia Puyol et al. 2014, sec. III, with eight faces: six sides, up,
down), and the four metrics per level and for the whole building.

A prism's counts are its six edge counts and the counts of its up and down faces; a vertical face is
shared by the prism below and the one above (C_up of level L = C_down of level L + 1 at the same
hexagon, as C_ij = C_ji). With eight faces the Dirichlet prior puts alpha on each (eq. 18 with 8 alpha
in the denominator), the prism entropy (eq. 28) is that of Dir(C + alpha) over eight outcomes, the
map entropy (eq. 26) the mean over all prisms, and the step entropy rate (eq. 32) the random walk over
the prisms with conductances C + alpha on all eight faces. A map of one level and no vertical
transitions is a 2-D map: its figures are the six-face ones, identical to :mod:`app.engine.entropy` on
its :class:`TransitionMap`.

File format version 2 (``feetslam-hexmap``): ``levels``, each with its ``level``, ``height_m`` and
``hexes`` as in version 1, and ``vertical``, the faces between level L and L + 1 with their counts.
Version 1 files read as a one-level map; a 2-D map is still written as version 1.

FootSLAM's filter keeps a multi-level map in one :class:`TransitionMap` (each level a layer
``LEVEL_Q`` columns apart, the vertical faces above level L as edge 0 of layer ``L + SHADOW``);
:meth:`LevelMap.from_layered` splits it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from app.engine import entropy, jsondoc
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap, hex_keys

MAX_LEVEL = 1000  #: levels -1000..1000 in a map file


@dataclass(frozen=True, eq=False)
class LevelMap:
    """``levels``: level -> its horizontal map; ``up``: level L -> (qr (k, 2), counts (k,)) of the
    vertical faces between L and L + 1; ``heights_m``: level -> floor height (m above the start floor)
    where known."""

    levels: dict[int, TransitionMap]
    up: dict[int, tuple[np.ndarray, np.ndarray]]
    heights_m: dict[int, float]

    @classmethod
    def from_layered(cls, tmap: TransitionMap, level_q: int, shadow: int, heights_m=None) -> LevelMap:
        """Split a filter map whose level L is the layer ``q + L level_q`` and whose vertical faces above
        level L are edge 0 of layer ``L + shadow``."""
        layer = np.floor_divide(tmap.qr[:, 0] + level_q // 2, level_q)
        levels: dict[int, TransitionMap] = {}
        up: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for L in np.unique(layer).tolist():
            sel = layer == L
            qr = tmap.qr[sel].copy()
            qr[:, 0] -= L * level_q
            if L >= shadow // 2:
                counts = tmap.counts[sel, 0]
                keep = counts > 0
                up[int(L - shadow)] = (qr[keep], counts[keep].copy())
            else:
                levels[int(L)] = TransitionMap.from_arrays(
                    qr, tmap.counts[sel], tmap.hex_radius_m, tmap.alpha
                )
        return cls(levels, up, dict(heights_m or {}))

    @property
    def is_2d(self) -> bool:
        """One level and no vertical transition: a 2-D map (six faces)."""
        return len(self.levels) <= 1 and not any(len(c) for _, c in self.up.values())

    def folded(self) -> TransitionMap:
        """The levels summed onto one plane (the vertical faces dropped): the map the 2-D operations
        (alignment eq. 35/37, merges, Turbo FeetSLAM) see until they work per level (issue 22 item 4)."""
        maps = list(self.levels.values())
        if len(maps) <= 1:
            return maps[0] if maps else TransitionMap.empty()
        qr = np.concatenate([m.qr for m in maps])
        keys, inverse = np.unique(hex_keys(qr[:, 0], qr[:, 1]), return_inverse=True)
        counts = np.zeros((len(keys), 6))
        np.add.at(counts, inverse, np.concatenate([m.counts for m in maps]))
        return TransitionMap(tm.keys_to_qr(keys), counts, maps[0].hex_radius_m, maps[0].alpha)

    @property
    def alpha(self) -> float:
        return next(iter(self.levels.values())).alpha if self.levels else 0.0

    def _vertical(self, L: int, qr: np.ndarray) -> np.ndarray:
        """Counts (n,) of the faces between level L and L + 1 at hexagons ``qr``."""
        out = np.zeros(len(qr))
        if L not in self.up or len(qr) == 0:
            return out
        fq, fc = self.up[L]
        if len(fq) == 0:
            return out
        keys = hex_keys(fq[:, 0], fq[:, 1])
        order = np.argsort(keys)
        keys = keys[order]
        want = hex_keys(qr[:, 0], qr[:, 1])
        pos = np.minimum(np.searchsorted(keys, want), len(keys) - 1)
        hit = keys[pos] == want
        out[hit] = fc[order][pos[hit]]
        return out

    @cached_property
    def _prism_table(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Every level's prisms, built once (the metrics, the figures and the entropy series read them)."""
        return {L: self._build_prisms(L) for L in self.levels}

    def prisms(self, L: int) -> tuple[np.ndarray, np.ndarray]:
        """The prisms of level L: hexagons (n, 2) and counts (n, 8) = six edges, up, down. Its hexagons
        are those of its horizontal map plus any that only a vertical face touches (a lift's landing)."""
        return self._prism_table[L] if L in self._prism_table else self._build_prisms(L)

    def n_prisms(self) -> int:
        """Prisms of the whole building."""
        return sum(len(qr) for qr, _ in self._prism_table.values())

    def _build_prisms(self, L: int) -> tuple[np.ndarray, np.ndarray]:
        hmap = self.levels.get(L)
        qr = [] if hmap is None else [hmap.qr]
        for v in (L, L - 1):
            if v in self.up:
                qr.append(self.up[v][0])
        if not qr:
            return np.zeros((0, 2), np.int64), np.zeros((0, 8))
        allqr = np.unique(np.concatenate(qr), axis=0)
        counts = np.zeros((len(allqr), 8))
        if hmap is not None:
            rows = hmap.lookup(allqr)
            counts[rows >= 0, :6] = hmap.counts[rows[rows >= 0]]
        counts[:, 6] = self._vertical(L, allqr)
        counts[:, 7] = self._vertical(L - 1, allqr)
        return allqr, counts

    def _counts(self, level: int | None) -> np.ndarray:
        if self.is_2d:
            maps = list(self.levels.values())
            return maps[0].counts if maps else np.zeros((0, 6))
        ls = sorted(self.levels) if level is None else [level]
        return np.concatenate([self.prisms(L)[1] for L in ls] or [np.zeros((0, 8))])

    def map_entropy(self, level: int | None = None, units: str = "bits") -> entropy.Entropy:
        """Map entropy (eq. 26/28) over the prisms of one level or (None) of the whole building."""
        return entropy.map_entropy_from_counts(self._counts(level), self.alpha, units)

    def step_entropy_rate(self, level: int | None = None, units: str = "bits") -> entropy.Entropy:
        """Step entropy rate (eq. 32) over the prisms of one level or (None) of the whole building."""
        return entropy.step_entropy_rate_from_counts(self._counts(level), self.alpha, units)

    def figures(self) -> dict:
        """Map entropy and step entropy rate (bits) for the building and per level, with cell counts."""
        per_level: list[dict] = []
        out = {
            "map_entropy_bits": float(self.map_entropy()),
            "step_entropy_rate_bits": float(self.step_entropy_rate()),
            "levels": per_level,
        }
        for L in sorted(self.levels):
            per_level.append(
                {
                    "level": L,
                    "height_m": self.heights_m.get(L),
                    "cells": int(len(self._counts(L))),
                    "map_entropy_bits": float(self.map_entropy(L)),
                    "step_entropy_rate_bits": float(self.step_entropy_rate(L)),
                    "up_transitions": float(self.up[L][1].sum()) if L in self.up else 0.0,
                }
            )
        return out


# -- file format version 2 --------------------------------------------------------------------------------
FORMAT_VERSION_LEVELS = 2


def to_json_dict(lmap: LevelMap) -> dict:
    """The feetslam-hexmap v2 document: per level its height and hexagons (as v1), and the vertical
    faces as ``{"level": L, "q", "r", "count"}`` (between level L and L + 1)."""
    first = next(iter(lmap.levels.values()))
    return {
        "format": tm.FORMAT_NAME,
        "version": FORMAT_VERSION_LEVELS,
        "hex_radius_m": first.hex_radius_m,
        "alpha": first.alpha,
        "levels": [
            {"level": L, "height_m": lmap.heights_m.get(L), "hexes": tm.to_json_dict(lmap.levels[L])["hexes"]}
            for L in sorted(lmap.levels)
        ],
        "vertical": [
            {"level": L, "q": int(q), "r": int(r), "count": float(c)}
            for L in sorted(lmap.up)
            for (q, r), c in zip(lmap.up[L][0].tolist(), lmap.up[L][1].tolist(), strict=True)
        ],
    }


def dumps(lmap: LevelMap) -> str:
    return json.dumps(to_json_dict(lmap), separators=(",", ":"))


def loads(text: str | bytes, max_hexes: int | None = None) -> LevelMap:
    """A v2 document as a LevelMap, or a v1 document as the one-level map; raises
    :class:`~app.engine.transition_map.MapFormatError` naming the first problem (also when it lists more
    than ``max_hexes`` hexagons and vertical faces, checked before any is read, as
    :func:`app.engine.transition_map.loads` does)."""
    if max_hexes is not None:  # a bound before parsing: a too-large document costs no memory
        raw = text.encode() if isinstance(text, str) else text
        listed = raw.count(b'"counts"') + raw.count(b'"count"')
        if listed > max_hexes:
            raise tm.MapFormatError(tm._too_many(listed, max_hexes))
    try:
        doc = jsondoc.loads(text)
    except jsondoc.JsonTooDeepError as exc:
        raise tm.MapFormatError(str(exc)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise tm.MapFormatError(f"not valid JSON: {exc}") from None
    return from_json_dict(doc, max_hexes)


def load(path) -> LevelMap:
    with open(path, "rb") as fh:
        return loads(fh.read())


def from_json_dict(doc, max_hexes: int | None = None) -> LevelMap:
    """Validate a v1 or v2 document and build the map (v1: level 0 only)."""
    if isinstance(doc, dict) and doc.get("version") == tm.FORMAT_VERSION:
        return LevelMap({0: tm.from_json_dict(doc, max_hexes)}, {}, {})
    if not isinstance(doc, dict):
        raise tm.MapFormatError("a map file must be a JSON object")
    if doc.get("format") != tm.FORMAT_NAME:
        raise tm.MapFormatError(f"'format' must be \"{tm.FORMAT_NAME}\", got {doc.get('format')!r}")
    if doc.get("version") != FORMAT_VERSION_LEVELS:
        raise tm.MapFormatError(f"unsupported 'version' {doc.get('version')!r}; this reader knows 1 and 2")
    unknown = set(doc) - {"format", "version", "hex_radius_m", "alpha", "levels", "vertical"}
    if unknown:
        raise tm.MapFormatError(f"unknown top-level field(s): {', '.join(sorted(unknown))}")
    levels_doc, vertical = doc.get("levels"), doc.get("vertical", [])
    if not isinstance(levels_doc, list) or not levels_doc:
        raise tm.MapFormatError("'levels' must be a non-empty list")
    if not isinstance(vertical, list):
        raise tm.MapFormatError("'vertical' must be a list")
    levels: dict[int, TransitionMap] = {}
    heights: dict[int, float] = {}
    budget = max_hexes
    for i, ld in enumerate(levels_doc):
        where = f"levels[{i}]"
        if not isinstance(ld, dict) or set(ld) - {"level", "height_m", "hexes"}:
            raise tm.MapFormatError(f"{where} must be an object with level, height_m, hexes")
        L, h = ld.get("level"), ld.get("height_m")
        if isinstance(L, bool) or not isinstance(L, int) or abs(L) > MAX_LEVEL:
            raise tm.MapFormatError(f"{where}: 'level' must be an integer from -{MAX_LEVEL} to {MAX_LEVEL}")
        if L in levels:
            raise tm.MapFormatError(f"{where}: level {L} is listed twice")
        if h is not None and (isinstance(h, bool) or not isinstance(h, int | float) or not abs(h) <= 1e4):
            raise tm.MapFormatError(f"{where}: 'height_m' must be a number within 10 km, or null")
        sub = {k: doc.get(k) for k in ("hex_radius_m", "alpha")}
        try:
            levels[L] = tm.from_json_dict(
                {"format": tm.FORMAT_NAME, "version": tm.FORMAT_VERSION, **sub, "hexes": ld.get("hexes")},
                budget,
            )
        except tm.MapFormatError as exc:
            raise tm.MapFormatError(f"{where}: {exc}") from None
        if budget is not None:
            budget -= levels[L].n_hexes
        if h is not None:
            heights[L] = float(h)
    if max_hexes is not None and len(vertical) > max(0, budget or 0):
        raise tm.MapFormatError(f"the map lists more than {max_hexes} hexagons and vertical faces")
    up: dict[int, tuple[list, list]] = {}
    seen = set()
    for i, v in enumerate(vertical):
        where = f"vertical[{i}]"
        if not isinstance(v, dict) or set(v) != {"level", "q", "r", "count"}:
            raise tm.MapFormatError(f"{where} must be an object with level, q, r, count")
        ints = [v["level"], v["q"], v["r"]]
        if any(isinstance(x, bool) or not isinstance(x, int) or abs(x) >= 2**30 for x in ints):
            raise tm.MapFormatError(f"{where}: level, q and r must be integers")
        c = v["count"]
        if isinstance(c, bool) or not isinstance(c, int | float) or not 0 <= c <= tm.MAX_EDGE_COUNT:
            raise tm.MapFormatError(f"{where}: 'count' must be a number from 0 to 1e12, got {c!r}")
        key = tuple(ints)
        if key in seen:
            raise tm.MapFormatError(f"{where}: duplicate vertical face")
        seen.add(key)
        if v["level"] not in levels or v["level"] + 1 not in levels:
            raise tm.MapFormatError(f"{where}: levels {v['level']} and {v['level'] + 1} must both be listed")
        qs, cs = up.setdefault(v["level"], ([], []))
        qs.append(ints[1:])
        cs.append(float(c))
    return LevelMap(
        levels,
        {L: (np.asarray(q, np.int64).reshape(-1, 2), np.asarray(c)) for L, (q, c) in up.items()},
        heights,
    )
