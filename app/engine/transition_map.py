"""Hexagon transition maps: per-hexagon counts of crossings of each of the six edges (paper 2.3).

A map is a sparse, sorted set of hexagons ``qr`` (n, 2) with float64 ``counts`` (n, 6) and one
Dirichlet prior ``alpha`` per edge (eq. 18). Counts are symmetric (C_ij = C_ji): crossing the edge
between h_i and h_j adds to C_i[k] and C_j[opposite(k)]. Counts may be fractional (eq. 9).
Maps are treated as immutable values: every operation returns a new map.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.engine import hexgrid, jsondoc
from app.engine.hexgrid import DEFAULT_HEX_RADIUS_M, NEIGHBOUR_OFFSETS

DEFAULT_ALPHA = 0.8
FORMAT_NAME = "feetslam-hexmap"
FORMAT_VERSION = 1
_COORD_LIMIT = 2**30
#: physical bounds of a map file's hexagon radius (metres) and Dirichlet prior (per edge, eq. 18)
HEX_RADIUS_RANGE_M = (0.01, 100.0)
ALPHA_RANGE = (1e-6, 1e6)
#: most crossings of one edge a map file may count (far beyond any walk; keeps every entropy finite)
MAX_EDGE_COUNT = 1e12
SYMMETRY_RTOL = 1e-9


class MapFormatError(ValueError):
    """A map file that does not follow the feetslam-hexmap format; the message says where."""


class MapMismatchError(ValueError):
    """Two maps that cannot be combined or compared (different hexagon radius)."""


def hex_keys(q, r) -> np.ndarray:
    """One int64 key per hexagon, ordered like (q, r) lexicographically."""
    return np.asarray(q, np.int64) * np.int64(2**32) + np.asarray(r, np.int64)


def keys_to_qr(keys: np.ndarray) -> np.ndarray:
    keys = np.asarray(keys, np.int64)
    q = np.floor_divide(keys + np.int64(2**31), np.int64(2**32))
    return np.stack([q, keys - q * np.int64(2**32)], axis=1)


@dataclass(frozen=True, eq=False)
class TransitionMap:
    """Sorted hexagons ``qr`` (n, 2) int64, their edge ``counts`` (n, 6) float64, radius and prior."""

    qr: np.ndarray
    counts: np.ndarray
    hex_radius_m: float = DEFAULT_HEX_RADIUS_M
    alpha: float = DEFAULT_ALPHA

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def empty(cls, hex_radius_m: float = DEFAULT_HEX_RADIUS_M, alpha: float = DEFAULT_ALPHA):
        return cls(np.zeros((0, 2), np.int64), np.zeros((0, 6)), float(hex_radius_m), float(alpha))

    @classmethod
    def from_arrays(cls, qr, counts, hex_radius_m=DEFAULT_HEX_RADIUS_M, alpha=DEFAULT_ALPHA):
        """Build from unsorted, unique hexagons; sorts them into canonical order."""
        qr = np.asarray(qr, np.int64).reshape(-1, 2)
        counts = np.asarray(counts, np.float64).reshape(-1, 6)
        order = np.argsort(hex_keys(qr[:, 0], qr[:, 1]), kind="stable")
        return cls(qr[order].copy(), counts[order].copy(), float(hex_radius_m), float(alpha))

    @classmethod
    def from_crossings(cls, q, r, k, weights=None, hex_radius_m=DEFAULT_HEX_RADIUS_M, alpha=DEFAULT_ALPHA):
        """Count edge crossings (q, r, k) symmetrically, each with a weight (default 1)."""
        q = np.asarray(q, np.int64)
        r = np.asarray(r, np.int64)
        k = np.asarray(k, np.int64)
        w = np.ones(len(q)) if weights is None else np.asarray(weights, np.float64)
        qn = q + NEIGHBOUR_OFFSETS[k, 0]
        rn = r + NEIGHBOUR_OFFSETS[k, 1]
        all_keys = np.concatenate([hex_keys(q, r), hex_keys(qn, rn)])
        all_edges = np.concatenate([k, (k + 3) % 6])
        uniq, inverse = np.unique(all_keys, return_inverse=True)
        counts = np.zeros((len(uniq), 6))
        np.add.at(counts, (inverse, all_edges), np.concatenate([w, w]))
        return cls(keys_to_qr(uniq), counts, float(hex_radius_m), float(alpha))

    @classmethod
    def from_path(cls, xy_m, hex_radius_m=DEFAULT_HEX_RADIUS_M, alpha=DEFAULT_ALPHA):
        """The map of one walked path of positions (n, 2) in metres: every crossed edge counted once."""
        if len(np.asarray(xy_m).reshape(-1, 2)) >= 2:  # one compiled pass (the alignment's hot path)
            keys, counts = hexgrid.path_hex_counts(xy_m, hex_radius_m)
            return cls(keys_to_qr(keys), counts, float(hex_radius_m), float(alpha))
        q, r, k = hexgrid.path_crossings(xy_m, hex_radius_m)
        tmap = cls.from_crossings(q, r, k, None, hex_radius_m, alpha)
        q0, r0 = hexgrid.point_to_hex(xy_m[0][0], xy_m[0][1], hex_radius_m)
        return tmap.with_hexes(np.array([[int(q0), int(r0)]]))

    # -- basic properties ---------------------------------------------------------------------
    @property
    def n_hexes(self) -> int:
        return len(self.qr)

    @property
    def keys(self) -> np.ndarray:
        return hex_keys(self.qr[:, 0], self.qr[:, 1])

    def u(self) -> np.ndarray:
        """Dirichlet parameters u_ij = C_ij + alpha of every hexagon (eq. 18)."""
        return self.counts + self.alpha

    def lookup(self, qr) -> np.ndarray:
        """Row index of each hexagon in ``qr`` (m, 2), or -1 where the map does not hold it."""
        qr = np.asarray(qr, np.int64).reshape(-1, 2)
        keys = self.keys
        wanted = hex_keys(qr[:, 0], qr[:, 1])
        pos = np.searchsorted(keys, wanted)
        pos_c = np.minimum(pos, max(len(keys) - 1, 0))
        found = (len(keys) > 0) & (keys[pos_c] == wanted) if len(keys) else np.zeros(len(wanted), bool)
        return np.where(found, pos_c, -1)

    def equals(self, other: TransitionMap) -> bool:
        """Exact equality of hexagons, counts, radius and alpha."""
        return (
            self.hex_radius_m == other.hex_radius_m
            and self.alpha == other.alpha
            and np.array_equal(self.qr, other.qr)
            and np.array_equal(self.counts, other.counts)
        )

    def total_crossings(self) -> float:
        """Number of (weighted) edge crossings: each undirected crossing is held twice, once per side."""
        return float(self.counts.sum()) / 2.0

    # -- combination --------------------------------------------------------------------------
    def with_hexes(self, qr) -> TransitionMap:
        """This map padded with hexagons ``qr`` that it lacks, at zero counts (paper 5.1.2)."""
        keys = np.union1d(self.keys, hex_keys(np.asarray(qr)[:, 0], np.asarray(qr)[:, 1]))
        return self._reindexed(keys)

    def _reindexed(self, keys: np.ndarray) -> TransitionMap:
        counts = np.zeros((len(keys), 6))
        pos = np.searchsorted(keys, self.keys)
        counts[pos] = self.counts
        return TransitionMap(keys_to_qr(keys), counts, self.hex_radius_m, self.alpha)

    def strengthened(self, factor: float) -> TransitionMap:
        """Map strengthening (paper 5.1.3): counts times ``factor``, alpha unchanged."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError("strengthening factor must be a positive finite number")
        return TransitionMap(self.qr, self.counts * factor, self.hex_radius_m, self.alpha)

    def transformed(
        self, rotation_rad: float, tx_m: float = 0.0, ty_m: float = 0.0, pivot_m=(0.0, 0.0)
    ) -> TransitionMap:
        """Rigid transform (rotate about ``pivot_m``, then translate), re-discretised onto the grid.

        Each counted edge is represented by its midpoint; the moved midpoint gives its count to the
        nearest grid edge, so the total count is preserved exactly, rotations by multiples of 60 deg
        about a hexagon centre and lattice translations are exact permutations, and the map stays
        symmetric. The map's hexagons stay in the result (moved centres), so visited-but-uncrossed
        cells survive.
        """
        return _transform(self, rotation_rad, tx_m, ty_m, pivot_m)

    def scaled(self, factor: float, about_m=(0.0, 0.0)) -> TransitionMap:
        """Scaled by ``factor`` about ``about_m``, re-discretised: each counted edge goes to the hexagon
        nearest its hexagon's scaled centre, same direction (scaling keeps directions), so totals per
        direction are kept and the map stays symmetric; edges that land on one edge add up."""
        if not (factor > 0 and math.isfinite(factor)):
            raise ValueError("scale factor must be a positive finite number")
        px, py = float(about_m[0]), float(about_m[1])
        radius = self.hex_radius_m

        def moved_hexes(rows):
            cx, cy = hexgrid.hex_to_point(self.qr[rows, 0], self.qr[rows, 1], radius)
            return hexgrid.point_to_hex(px + factor * (cx - px), py + factor * (cy - py), radius)

        rows, ks = np.nonzero(self.counts[:, :3] > 0)  # each undirected edge once (directions 0-2)
        q, r = moved_hexes(rows)
        out = TransitionMap.from_crossings(q, r, ks, self.counts[rows, ks], radius, self.alpha)
        hq, hr = moved_hexes(np.arange(self.n_hexes))
        return out.with_hexes(np.stack([hq, hr], axis=1))


def common_hexes(maps: Sequence[TransitionMap]) -> list[TransitionMap]:
    """Pad every map to the union of all maps' hexagons, same row order (paper 5.1.2)."""
    check_compatible(maps)
    if not maps:
        return []
    keys = np.unique(np.concatenate([m.keys for m in maps]))
    return [m._reindexed(keys) for m in maps]


def check_compatible(maps: Sequence[TransitionMap]) -> None:
    radii = {m.hex_radius_m for m in maps}
    if len(radii) > 1:
        raise MapMismatchError(
            f"maps have different hexagon radii {sorted(radii)} m; re-grid them to one radius first"
        )


def weighted_sum(maps: Sequence[TransitionMap], weights: Sequence[float] | None = None):
    """sum_m w_m C^m over the union of hexagons (eq. 9 with normalised weights); alpha of the first."""
    if not maps:
        raise ValueError("weighted_sum needs at least one map")
    padded = common_hexes(maps)
    w = np.ones(len(maps)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (len(maps),) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be one finite non-negative number per map")
    counts = np.einsum("m,mij->ij", w, np.stack([m.counts for m in padded]))
    return TransitionMap(padded[0].qr, counts, maps[0].hex_radius_m, maps[0].alpha)


def sum_maps(maps: Sequence[TransitionMap]) -> TransitionMap:
    """Plain sum of counts over the union of hexagons (merging maps in one frame)."""
    return weighted_sum(maps, None)


# -- rigid transform ------------------------------------------------------------------------------
def _transform(tmap: TransitionMap, rotation_rad, tx_m, ty_m, pivot_m) -> TransitionMap:
    radius = tmap.hex_radius_m
    c, s = math.cos(rotation_rad), math.sin(rotation_rad)
    px, py = float(pivot_m[0]), float(pivot_m[1])

    def move(x, y) -> tuple[np.ndarray, np.ndarray]:
        return c * (x - px) - s * (y - py) + px + tx_m, s * (x - px) + c * (y - py) + py + ty_m

    # Each undirected edge once (directions 0, 1, 2), represented by its midpoint.
    rows, ks = np.nonzero(tmap.counts[:, :3] > 0)
    cx, cy = hexgrid.hex_to_point(tmap.qr[rows, 0], tmap.qr[rows, 1], radius)
    apothem = 0.5 * hexgrid.SQRT3 * radius
    mx, my = move(cx + apothem * hexgrid.EDGE_NORMALS[ks, 0], cy + apothem * hexgrid.EDGE_NORMALS[ks, 1])
    q, r, k = nearest_edge(mx, my, radius)
    moved = TransitionMap.from_crossings(q, r, k, tmap.counts[rows, ks], radius, tmap.alpha)
    hq, hr = hexgrid.point_to_hex(*move(*hexgrid.hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], radius)), radius)
    return moved.with_hexes(np.stack([hq, hr], axis=1))


def nearest_edge(x_m, y_m, hex_radius_m: float):
    """The grid edge (q, r, k) nearest to each point: the containing hexagon's closest side.

    The projections are written out (no matmul, whose BLAS may fuse multiply-adds), so the compiled
    rotation kernel of app/engine/alignment_rotate.py reproduces them bit for bit.
    """
    q, r = hexgrid.point_to_hex(x_m, y_m, hex_radius_m)
    cx, cy = hexgrid.hex_to_point(q, r, hex_radius_m)
    dx = (np.asarray(x_m) - cx)[..., None]
    dy = (np.asarray(y_m) - cy)[..., None]
    proj = dx * hexgrid.EDGE_NORMALS[:, 0] + dy * hexgrid.EDGE_NORMALS[:, 1]
    return q, r, np.argmax(proj, axis=-1)


# -- file format ----------------------------------------------------------------------------------
def to_json_dict(tmap: TransitionMap) -> dict:
    """The feetslam-hexmap v1 document of a map (hexagons in canonical order)."""
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "hex_radius_m": tmap.hex_radius_m,
        "alpha": tmap.alpha,
        "hexes": [
            {"q": int(q), "r": int(r), "counts": [float(c) for c in row]}
            for (q, r), row in zip(tmap.qr.tolist(), tmap.counts, strict=True)
        ],
    }


def dumps(tmap: TransitionMap) -> str:
    return json.dumps(to_json_dict(tmap), separators=(",", ":"))


def save(tmap: TransitionMap, path) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(dumps(tmap))


def loads(text: str | bytes, max_hexes: int | None = None) -> TransitionMap:
    """Parse and validate a feetslam-hexmap document; raises MapFormatError naming the first problem
    (also when it lists more than ``max_hexes`` hexagons, checked before any is read)."""
    if max_hexes is not None:  # a bound before parsing: a too-large document costs no memory
        listed = (text.encode() if isinstance(text, str) else text).count(b'"counts"')
        if listed > max_hexes:
            raise MapFormatError(_too_many(listed, max_hexes))
    try:
        doc = jsondoc.loads(text)
    except jsondoc.JsonTooDeepError as exc:
        raise MapFormatError(str(exc)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"not valid JSON: {exc}") from None
    return from_json_dict(doc, max_hexes)


def _too_many(listed: int, max_hexes: int) -> str:
    return (
        f"the map lists {listed} hexagons; this service takes at most {max_hexes} per map "
        "(FEETSLAM_MAX_MAP_HEXES)"
    )


def load(path) -> TransitionMap:
    with open(path, "rb") as fh:
        return loads(fh.read())


def _bounded_number(doc: dict, key: str, lo: float, hi: float) -> float:
    value = doc.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MapFormatError(f"'{key}' must be a number, got {value!r}")
    if not (math.isfinite(value) and lo <= value <= hi):
        raise MapFormatError(f"'{key}' must be a number from {lo:g} to {hi:g}, got {value!r}")
    return float(value)


def from_json_dict(doc, max_hexes: int | None = None) -> TransitionMap:
    """Validate a parsed document (see the module docstring of the format) and build the map."""
    if not isinstance(doc, dict):
        raise MapFormatError("a map file must be a JSON object")
    if doc.get("format") != FORMAT_NAME:
        raise MapFormatError(f"'format' must be \"{FORMAT_NAME}\", got {doc.get('format')!r}")
    if doc.get("version") != FORMAT_VERSION:
        raise MapFormatError(f"unsupported 'version' {doc.get('version')!r}; this reader knows 1")
    unknown = set(doc) - {"format", "version", "hex_radius_m", "alpha", "hexes"}
    if unknown:
        raise MapFormatError(f"unknown top-level field(s): {', '.join(sorted(unknown))}")
    radius = _bounded_number(doc, "hex_radius_m", *HEX_RADIUS_RANGE_M)
    alpha = _bounded_number(doc, "alpha", *ALPHA_RANGE)
    hexes = doc.get("hexes")
    if not isinstance(hexes, list):
        raise MapFormatError("'hexes' must be a list")
    if max_hexes is not None and len(hexes) > max_hexes:
        raise MapFormatError(_too_many(len(hexes), max_hexes))
    qr = np.zeros((len(hexes), 2), np.int64)
    counts = np.zeros((len(hexes), 6))
    for i, h in enumerate(hexes):
        where = f"hexes[{i}]"
        if not isinstance(h, dict):
            raise MapFormatError(f"{where} must be an object with q, r, counts")
        extra = set(h) - {"q", "r", "counts"}
        if extra:
            raise MapFormatError(f"{where}: unknown field(s) {', '.join(sorted(extra))}")
        for axis in ("q", "r"):
            v = h.get(axis)
            if isinstance(v, bool) or not isinstance(v, int) or abs(v) >= _COORD_LIMIT:
                raise MapFormatError(f"{where}: '{axis}' must be an integer below 2**30, got {v!r}")
        where = f"hexes[{i}] (q={h['q']}, r={h['r']})"
        c = h.get("counts")
        if not isinstance(c, list) or len(c) != 6:
            raise MapFormatError(f"{where}: 'counts' must be a list of six numbers")
        for k, v in enumerate(c):
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= MAX_EDGE_COUNT:
                raise MapFormatError(f"{where}: counts[{k}] must be a number from 0 to 1e12, got {v!r}")
        qr[i] = (h["q"], h["r"])
        counts[i] = c
    keys = hex_keys(qr[:, 0], qr[:, 1])
    order = np.argsort(keys, kind="stable")
    dup = np.nonzero(keys[order][1:] == keys[order][:-1])[0]
    if len(dup):
        i = int(order[dup[0] + 1])
        raise MapFormatError(f"hexes[{i}] (q={qr[i, 0]}, r={qr[i, 1]}): duplicate hexagon")
    tmap = TransitionMap(qr[order], counts[order], radius, alpha)
    _check_symmetry(tmap, order)
    return tmap


def _check_symmetry(tmap: TransitionMap, file_index: np.ndarray) -> None:
    """C_i[k] must equal C_j[opposite(k)] of the listed neighbour j; a non-zero edge needs j listed."""
    n = tmap.n_hexes
    if n == 0:
        return
    nq = tmap.qr[:, :1] + NEIGHBOUR_OFFSETS[:, 0]
    nr = tmap.qr[:, 1:] + NEIGHBOUR_OFFSETS[:, 1]
    idx = tmap.lookup(np.stack([nq.ravel(), nr.ravel()], axis=1)).reshape(n, 6)
    mine = tmap.counts
    theirs = np.where(idx >= 0, tmap.counts[np.maximum(idx, 0), (np.arange(6) + 3) % 6], 0.0)
    missing = (idx < 0) & (mine > 0)
    asym = (idx >= 0) & (np.abs(mine - theirs) > SYMMETRY_RTOL * np.maximum(mine, theirs))
    bad_rows = np.nonzero((missing | asym).any(axis=1))[0]
    if len(bad_rows):
        # Name the offending hexagon that comes first in the file.
        row = int(bad_rows[np.argmin(file_index[bad_rows])])
        k = int(np.nonzero((missing | asym)[row])[0][0])
        q, r = (int(v) for v in tmap.qr[row])
        where = f"hexes[{int(file_index[row])}] (q={q}, r={r})"
        nbq, nbr = q + int(NEIGHBOUR_OFFSETS[k, 0]), r + int(NEIGHBOUR_OFFSETS[k, 1])
        if missing[row, k]:
            raise MapFormatError(
                f"{where}: counts[{k}] = {mine[row, k]:g} but its neighbour (q={nbq}, r={nbr}) "
                "is not listed; add it with the opposite count"
            )
        raise MapFormatError(
            f"{where}: counts[{k}] = {mine[row, k]:g} differs from the neighbour (q={nbq}, r={nbr}) "
            f"counts[{(k + 3) % 6}] = {theirs[row, k]:g}; counts must be symmetric (C_ij = C_ji)"
        )
