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
  The rotation is :meth:`TransitionMap.transformed` (each counted edge re-discretised onto the grid);
  the FFT search computes it for all angles by :mod:`app.engine.alignment_rotate` (the same maps).
- translations at lattice resolution: integer axial shifts (dq, dr) of the rotated map, i.e. the
  translation in metres is the centre offset of (dq, dr), ``tx = sqrt(3) R (dq + dr/2)``,
  ``ty = 1.5 R dr``. "Within max_shift_m" is a **disk**: every lattice vector with |t| <= max_shift_m
  (1,945 vectors for 20 m at R = 0.5 m). Scores outside the disk are NaN in the grid.

Fast path (``method="fft"``, :mod:`app.engine.alignment_fft`): every per-hexagon score separates
into terms of one map each and a sum of products of the two, so the shift-dependent part over the
union of the two maps' hexagons is a 2-D cross-correlation over the axial (q, r) array, done by real
FFTs (Q's once, P's once per rotation).
FFT products carry ~1e-12 relative rounding, so the best ``top_k`` candidates are re-scored exactly by
the definition (:func:`exact_score`) and the best of those is returned. ``method="brute_force"``
evaluates the definition at every grid point (the test oracle and the benchmark's reference).

Limits (tests/engine/test_alignment.py; bench/RESULTS.md, align_bench.py and "Measured outside the bench
scripts"): a rotation that is not a multiple of 60 deg re-discretises P (each edge snaps to its
nearest grid edge), so even the true transform leaves a residual divergence. The relative map
entropy still finds it on office-like maps (within 1 deg and one hexagon). The relative step entropy
rate does not, as a global search criterion: a hexagon only one map holds is compared with the
uniform walk of an unvisited hexagon, which is close to any transition law, so placements with
almost no overlap can beat the true one. Use it for profiles around a known alignment (the paper's
Figures 12-14 note its "smaller differences").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.engine import entropy, hexgrid
from app.engine.alignment_fft import SearchScores, fft_search, search_scores
from app.engine.alignment_rotate import rotator
from app.engine.cancel import CancelCheck, check
from app.engine.transition_map import TransitionMap, check_compatible

METRICS = ("relative_map_entropy", "relative_step_entropy_rate")
METHODS = ("fft", "brute_force")
DEFAULT_TOP_K = 8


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
    #: the shift inside a lattice cell added after the rotation (``sub_cells``); (tx_m, ty_m) includes it
    offset_m: tuple[float, float] = (0.0, 0.0)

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
            "offset_m": list(self.offset_m),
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


def apply_alignment(p: TransitionMap, result: AlignmentResult) -> TransitionMap:
    """P in Q's frame: rotated about the pivot, shifted inside the cell (``offset_m``), then by the found
    lattice vector (as scored)."""
    ox, oy = result.offset_m
    return _shifted(p.transformed(float(result.rotation_rad), ox, oy, result.pivot_m), result.dq, result.dr)


# -- exact scores (the definition; the oracle) -------------------------------------------------------------
def exact_score(p_moved: TransitionMap, q: TransitionMap, metric: str, units: str = "bits") -> float:
    """The metric of an already transformed P against Q by :mod:`app.engine.entropy` (eqs. 35/37, 40)."""
    if metric == "relative_map_entropy":
        return float(entropy.relative_map_entropy(p_moved, q, units))
    return float(entropy.relative_step_entropy_rate(p_moved, q, units))


def _brute_force_grid(rotated, q, dq, dr, mask, metric, cancelled: CancelCheck = None) -> np.ndarray:
    """Scores (nats) of every rotation and every shift in the disk, each by the definition."""
    out = np.full((len(rotated), len(dq), len(dr)), np.nan)
    cells = np.argwhere(mask)
    for a, moved in enumerate(rotated):
        for i, j in cells:
            check(cancelled)
            out[a, i, j] = exact_score(_shifted(moved, int(dq[i]), int(dr[j])), q, metric, "nats")
    return out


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


def _profiles(scores: SearchScores, rotations, dq, dr, a, i, j, radius, units):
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
    sub_cells: int = 1,
    cancelled: CancelCheck = None,
    progress: Callable[[float, str], None] | None = None,
) -> AlignmentResult:
    """Best rotation about ``pivot_m`` + lattice translation of P onto Q (paper 5.2.2, eqs. 35/37, 40).

    Minimises ``metric`` over ``rotations_rad`` (default every ``rotation_step_deg`` over the full
    circle) x every lattice shift with |t| <= ``max_shift_m`` (x ``sub_cells``^2 shifts inside a lattice
    cell, :func:`sub_lattice_offsets`, added after the rotation: the translations between lattice
    points, where a map's true fit can lie). ``method="fft"`` is the fast search,
    ``"brute_force"`` the definition at every point; either way the ``top_k`` best are re-scored exactly.
    ``progress(fraction, stage)`` is called as the search goes (rotating P, the grid search, re-scoring).
    Raises ``ValueError`` for bad arguments or an empty map, ``MapMismatchError`` for different radii.
    ``cancelled()`` is checked before every rotation and every chunk of the search: it raises
    :class:`app.engine.cancel.Cancelled` once that answers True.
    """
    report = progress or (lambda frac, stage: None)
    pivot = _check_args(p, q, metric, units, method, pivot_m, top_k)
    if rotations_rad is None:
        rotations = default_rotations_rad(rotation_step_deg)
    else:
        rotations = np.asarray(rotations_rad, np.float64).reshape(-1)
        if len(rotations) == 0 or not np.all(np.isfinite(rotations)):
            raise ValueError("rotations_rad must be a non-empty list of finite angles")
    if int(sub_cells) < 1 or (int(sub_cells) > 1 and return_grid):
        raise ValueError("sub_cells must be at least 1 (and 1 with return_grid)")
    dq, dr, mask = lattice_shifts(max_shift_m, p.hex_radius_m)
    offsets = sub_lattice_offsets(int(sub_cells), p.hex_radius_m)
    best: tuple | None = None
    for n_o, off in enumerate(offsets):
        share = (n_o / len(offsets), (n_o + 1) / len(offsets))

        def part(frac, stage, share=share):
            report(share[0] + frac * (share[1] - share[0]), stage)

        # The FFT search rotates by the compiled kernel (bit for bit TransitionMap.transformed); brute
        # force, the oracle, by TransitionMap.transformed itself.
        rotate = rotator(p, pivot, off) if method == "fft" else _transformer(p, pivot, off)
        rotated = []
        for k, a in enumerate(rotations):
            check(cancelled)
            if k % 8 == 0:
                part(0.2 * k / len(rotations), f"rotating P {k}/{len(rotations)}")
            rotated.append(rotate(a))
        part(0.2, f"searching {len(rotations)} rotations x {int(mask.sum()):,} shifts")
        if method == "fft":
            scores = fft_search(rotated, q, p.alpha, dq, dr, mask, metric, cancelled)
        else:
            brute = _brute_force_grid(rotated, q, dq, dr, mask, metric, cancelled)
            scores = search_scores(brute, 0, 0, np.full(len(rotations), np.nan), mask)
        # Re-score the best few candidates by the definition; FFT rounding cannot then pick a wrong optimum.
        cand = scores.best(int(top_k))
        part(0.9, f"re-scoring the best {len(cand)}")
        exact = [
            exact_score(_shifted(rotated[a], int(dq[i]), int(dr[j])), q, metric, "nats") for a, i, j in cand
        ]
        if best is None or min(exact) < best[0]:
            best = (min(exact), cand[int(np.argmin(exact))], scores, off)
    assert best is not None
    exact_min, (a, i, j), scores, off = best

    tx, ty = hexgrid.hex_to_point(dq[i], dr[j], p.hex_radius_m)
    px, py, prot = _profiles(scores, rotations, dq, dr, a, i, j, p.hex_radius_m, units)
    grid = (
        AlignmentGrid(rotations, dq, dr, _to_units(scores.full(), units), p.hex_radius_m)
        if return_grid
        else None
    )
    report(1.0, "done")
    return AlignmentResult(
        rotation_rad=float(rotations[a]),
        tx_m=float(tx) + float(off[0]),
        ty_m=float(ty) + float(off[1]),
        dq=int(dq[i]),
        dr=int(dr[j]),
        score=float(_to_units(exact_min, units)),
        search_score=float(_to_units(scores.at(a, i, j), units)),
        units=units,
        metric=metric,
        pivot_m=pivot,
        profile_x=px,
        profile_y=py,
        profile_rotation=prot,
        grid=grid,
        offset_m=(float(off[0]), float(off[1])),
    )


def _transformer(p: TransitionMap, pivot, shift) -> Callable[[float], TransitionMap]:
    """``a -> p.transformed(a, *shift, pivot)``: the brute-force oracle's rotation."""
    return lambda a: p.transformed(float(a), float(shift[0]), float(shift[1]), pivot)


def sub_lattice_offsets(n: int, hex_radius_m: float) -> list[np.ndarray]:
    """``n`` x ``n`` shifts evenly inside one lattice cell (the zero shift alone for n = 1), m: searched
    beside the lattice shifts, they stand for the translations between lattice points."""
    b1 = np.array(hexgrid.hex_to_point(1, 0, hex_radius_m))
    b2 = np.array(hexgrid.hex_to_point(0, 1, hex_radius_m))
    frac = (np.arange(n) + 0.5) / n - 0.5 if n > 1 else np.zeros(1)
    return [fa * b1 + fb * b2 for fa in frac for fb in frac]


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
    cancelled: CancelCheck = None,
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
    ``rotations_rad`` replaces the coarse rotations (a local search). ``cancelled()`` is checked
    before every candidate map is built and every chunk of the search (raises
    :class:`app.engine.cancel.Cancelled`).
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

    def build(a, shift):
        check(cancelled)
        return TransitionMap.from_path(_moved_path(xy, a, pivot, shift), radius, alpha)

    if rotations_rad is None:
        rotations = default_rotations_rad(rotation_step_deg)
    else:
        rotations = np.asarray(rotations_rad, np.float64).reshape(-1)
    coarse_off = sub_lattice_offsets(int(coarse_sub_cells), radius)
    n_off = len(coarse_off)
    dq, dr, mask = lattice_shifts(max_shift_m, radius)
    coarse = [build(a, o) for a in rotations for o in coarse_off]
    # single precision: the coarse pass only picks the seeds, refined and re-scored in double
    scores = fft_search(coarse, q, alpha, dq, dr, mask, metric, cancelled, single=True)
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
            _angle_gap_rad(ang, a0) > math.radians(4.0) or np.hypot(*(t - t0)) > 1.5 for a0, t0 in seeds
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
            i, j = map(int, np.unravel_index(int(np.argmin(scores.inner[c])), scores.inner.shape[1:]))
            cell_m = np.array(hexgrid.hex_to_point(dq[i + scores.i0], dr[j + scores.j0], radius))
            seeds.append((ang, coarse_off[c % n_off] + cell_m))

    # fine pass
    sub = sub_lattice_offsets(int(sub_cells), radius)
    n_fine = int(round(2 * refine_span_deg / refine_step_deg)) + 1
    fdq, fdr, fmask = lattice_shifts(2.0 * hexgrid.SQRT3 * radius, radius)
    refined = []
    for a0, t0 in seeds:
        best = (math.inf, 0.0, np.zeros(2))
        for da in np.linspace(-refine_span_deg, refine_span_deg, n_fine):
            ang = a0 + math.radians(da)
            s2 = fft_search([build(ang, t0 + o) for o in sub], q, alpha, fdq, fdr, fmask, metric, cancelled)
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
