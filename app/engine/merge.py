"""Merging finished maps the FeetSLAM way (paper 5.2.2): ordered by map entropy (eq. 26), each aligned
to the merged-so-far map by the KL grid search (eq. 35/37) and added to it (the counts summed).

A contribution is a map in its own frame, with the walk's best path when it has one: a path is
aligned by moving the path and counting its crossings again (:func:`alignment.align_path`, no
re-discretisation), a map alone by moving the map (:func:`alignment.align_maps`). Either way the map
is then moved by the found transform (:meth:`Transform.apply_map`) and summed into the merge
(:func:`transition_map.sum_maps`), in the frame of the first map (or of ``base``, the site map, whose
frame then stays). A contribution that shares no area with the merge is left out with its reason, by
the score Turbo FeetSLAM's round 0 uses (:func:`app.engine.turbo.rounds.shared_area`), against a limit
that also follows the scores of the contributions merged before (:func:`score_limit_bits`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Annotated, ClassVar

import numpy as np
from annotated_types import Ge, Gt, Le
from pydantic import Field
from pydantic.dataclasses import dataclass as pydantic_dataclass

from app.engine import alignment, entropy
from app.engine import params as pt
from app.engine import transition_map as tm
from app.engine.alignment_params import MIN_ROTATION_STEP_DEG
from app.engine.cancel import CancelCheck, check
from app.engine.hexgrid import hex_to_point
from app.engine.params import Int, Real
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import Transform, TurboParams
from app.engine.turbo.rounds import own_heading_sigma_deg

_TURBO = TurboParams()


@pydantic_dataclass(frozen=True, config=pt.CONFIG)
class MergeParams:
    """How maps are aligned and when one is left out (the defaults are Turbo FeetSLAM's round 0's)."""

    LABEL: ClassVar[str] = "map merge"

    rotation_step_deg: Annotated[
        Real,
        Ge(MIN_ROTATION_STEP_DEG),
        Le(90),
        Field(description="rotation step of a map aligned alone, deg (every step over the full circle)"),
    ] = 1.0
    path_rotation_step_deg: Annotated[
        Real,
        Ge(MIN_ROTATION_STEP_DEG),
        Le(90),
        Field(
            description="coarse rotation step of a walk's path alignment, deg, refined to 0.5 deg about "
            "the best candidates (2 deg, Turbo's, halves a join's alignment but placed walks worse: "
            "bench/RESULTS.md, site_map_walks.py)"
        ),
    ] = 1.0
    map_sub_cells: Annotated[
        Int,
        Ge(1),
        Le(4),
        Field(
            description="shifts per axis inside a lattice cell searched beside the lattice shifts when a "
            "map alone is aligned (its true fit lies between lattice points; bench/RESULTS.md, merge_maps)"
        ),
    ] = 2
    path_coarse_sub_cells: Annotated[
        Int,
        Ge(1),
        Le(4),
        Field(
            description="sub-lattice pre-shifts per axis of a walk's path at every coarse rotation (the "
            "fine pass uses 4 x 4 about the best candidates); 1 places a walk joining a site map alone "
            "as well at a third of the time, but misplaced walks merged by their own maps "
            "(bench/RESULTS.md, site_map_joins.py)"
        ),
    ] = 2
    max_shift_m: Annotated[
        Annotated[Real, Gt(0), Le(500)] | None,
        Field(description="largest translation searched, m; null: large enough for both maps' extents"),
    ] = None
    min_shared_hexes: Annotated[
        Int,
        Ge(0),
        Le(10_000),
        Field(
            description="a map is left out of the merge when its best alignment shares fewer hexagons "
            "than this with the merge so far"
        ),
    ] = _TURBO.min_shared_hexes
    max_shared_relative_entropy_bits: Annotated[
        Real,
        Gt(0),
        Le(1000),
        Field(
            description="... or when that alignment's relative map entropy (eq. 35/37) per shared "
            "hexagon, over the square root of the contributions merged so far, exceeds this, bits"
        ),
    ] = _TURBO.max_shared_relative_entropy_bits
    max_shared_bits_over_median: Annotated[
        Real,
        Ge(1),
        Le(100),
        Field(
            description="... and, once at least three contributions have joined by alignment, the "
            "limit is this many times the median of their scores if that is larger (the score grows "
            "with the walks' length and counts: a site whose walks score high; bench/RESULTS.md, "
            "site_map_joins.py)"
        ),
    ] = 2.0

    @classmethod
    def from_dict(cls, data: Mapping | None) -> MergeParams:
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        return pt.to_dict(self)


@dataclass(frozen=True)
class Contribution:
    """A finished map in its own frame, and the walk's best path (n, 2+) in that frame if known."""

    map: TransitionMap
    path_xy_m: np.ndarray | None = None


@dataclass(frozen=True)
class Joined:
    """One contribution's outcome: its transform into the merge's frame (None: not merged, ``reason``
    says why), the hexagons its best alignment shares with the merge and the alignment's relative map
    entropy (eq. 35/37, bits) per shared hexagon over sqrt(contributions merged before it) (None for
    the contribution that founded the merge: it was not aligned)."""

    transform: Transform | None
    shared_hexes: int = 0
    per_shared_hex_bits: float | None = None
    reason: str | None = None
    #: a walk's path alignment: the heading spread its rotation profile leaves, deg
    #: (:func:`app.engine.turbo.rounds.own_heading_sigma_deg`); None for a map aligned alone
    heading_sigma_deg: float | None = None
    #: the best alignment found, merged or not (where a contribution left out would have gone)
    best_transform: Transform | None = None

    @property
    def merged(self) -> bool:
        return self.transform is not None


@dataclass(frozen=True)
class MapMerge:
    """The merged map (None if nothing was merged and there was no base), each contribution's outcome
    (input order) and the merge order (indices of the merged contributions)."""

    merged: TransitionMap | None
    outcomes: list[Joined]
    order: list[int]


def _extent_m(xy: np.ndarray) -> float:
    return float(np.max(np.hypot(xy[:, 0], xy[:, 1]))) if len(xy) else 0.0


def _map_extent_m(tmap: TransitionMap) -> float:
    x, y = hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    return _extent_m(np.stack([x, y], 1))


#: scores of at least this many contributions joined by alignment before one set its limit
MIN_SCORES_FOR_MEDIAN = 3


def score_limit_bits(params: MergeParams, merged_scores: Sequence[float] = ()) -> float:
    """The largest score (eq. 35/37 per shared hexagon over sqrt(contributions merged)) that joins: the
    fixed limit, or ``max_shared_bits_over_median`` times the median score of the contributions joined
    by alignment before (from three on), whichever is larger."""
    limit = float(params.max_shared_relative_entropy_bits)
    if len(merged_scores) >= MIN_SCORES_FOR_MEDIAN:
        limit = max(limit, params.max_shared_bits_over_median * float(np.median(merged_scores)))
    return limit


def align_to(
    c: Contribution,
    merged: TransitionMap,
    n_merged: int,
    params: MergeParams,
    cancelled: CancelCheck = None,
    merged_scores: Sequence[float] = (),
) -> Joined:
    """Align one contribution to the merge of ``n_merged`` contributions and judge its overlap: a walk's
    path by :func:`alignment.align_path`, a map alone by :func:`alignment.align_maps` (eq. 35/37);
    ``merged_scores`` are the scores of those that joined by alignment (:func:`score_limit_bits`)."""
    own = c.path_xy_m[:, :2] if c.path_xy_m is not None else None
    extent = _extent_m(own) if own is not None else _map_extent_m(c.map)
    shift = params.max_shift_m or min(500.0, extent + _map_extent_m(merged) + 2.0)
    if own is not None:
        res = alignment.align_path(
            own,
            merged,
            rotation_step_deg=params.path_rotation_step_deg,
            max_shift_m=shift,
            coarse_sub_cells=params.path_coarse_sub_cells,
            cancelled=cancelled,
        )
        t = Transform(res.rotation_rad, res.tx_m, res.ty_m)
        moved = TransitionMap.from_path(t.apply_points(own), merged.hex_radius_m, merged.alpha)
        score = float(res.score)
        profile = replace(_TURBO, rotation_step_deg=params.path_rotation_step_deg)
        heading_sigma_deg = own_heading_sigma_deg(res, res.rotation_rad, score, profile)
    else:
        found = alignment.align_maps(
            c.map,
            merged,
            rotation_step_deg=params.rotation_step_deg,
            max_shift_m=shift,
            sub_cells=params.map_sub_cells,
            cancelled=cancelled,
        )
        t = Transform(found.rotation_rad, found.tx_m, found.ty_m)
        moved = t.apply_map(c.map)
        score = float(found.score)
        heading_sigma_deg = None
    shared = int(np.isin(moved.keys, merged.keys).sum())
    per_hex = score / max(shared, 1) / math.sqrt(max(n_merged, 1))
    limit = score_limit_bits(params, merged_scores)
    if shared < params.min_shared_hexes or per_hex > limit:
        reason = (
            f"shares no area with the merged map: best alignment overlap {shared} hexagons, relative map "
            f"entropy {per_hex:.2f} bits per shared hexagon and sqrt(contributions merged) (merged from "
            f"{params.min_shared_hexes} hexagons and up to {limit:.2f} bits)"
        )
        return Joined(None, shared, per_hex, reason, heading_sigma_deg, t)
    return Joined(t, shared, per_hex, heading_sigma_deg=heading_sigma_deg, best_transform=t)


def entropy_order(maps: Sequence[TransitionMap]) -> list[int]:
    """Indices of the maps by map entropy (eq. 26) over their common hexagon set (5.1.2), lowest first."""
    padded = tm.common_hexes(list(maps))
    h = [float(entropy.map_entropy(m)) for m in padded]
    return sorted(range(len(maps)), key=lambda i: (h[i], i))


def merge_maps(
    contributions: Sequence[Contribution],
    params: MergeParams | None = None,
    base: TransitionMap | None = None,
    base_contributions: int = 1,
    cancelled: CancelCheck = None,
    base_scores: Sequence[float] = (),
) -> MapMerge:
    """Merge the contributions into ``base`` (its frame; it counts as ``base_contributions``), or with
    no base into the lowest-entropy map's frame (if that one is left alone, the next one founds it, as
    Turbo's round 0). In entropy order each is aligned to the merge so far; those left out are tried
    again once others have joined. Empty maps are left out. Different hexagon radii: MapMismatchError.
    ``base_scores``: the scores of the base's contributions that joined it by alignment."""
    params = params or MergeParams()
    tm.check_compatible([c.map for c in contributions] + ([base] if base is not None else []))
    n = len(contributions)
    empty = Joined(None, reason="the map has no hexagons")
    usable = [i for i, c in enumerate(contributions) if c.map.n_hexes > 0]
    order = [usable[k] for k in entropy_order([contributions[i].map for i in usable])] if usable else []
    if base is not None:
        got = _merge_from(
            base, base_contributions, None, order, contributions, params, cancelled, base_scores
        )
    else:
        got = MapMerge(None, [empty] * n, [])
        for founder in order:
            attempt = _merge_from(
                contributions[founder].map, 1, founder, order, contributions, params, cancelled
            )
            if not got.order or len(attempt.order) > 1:
                got = attempt
            if len(attempt.order) > 1 or n < 3:
                break
    outcomes = [got.outcomes[i] if i in usable else empty for i in range(n)]
    return MapMerge(got.merged, outcomes, got.order)


def _merge_from(
    start: TransitionMap,
    n_start: int,
    founder: int | None,
    order: list[int],
    contributions: Sequence[Contribution],
    params: MergeParams,
    cancelled: CancelCheck,
    base_scores: Sequence[float] = (),
) -> MapMerge:
    outcomes: list[Joined] = [Joined(None)] * len(contributions)
    merged, joined, scores = start, [], list(base_scores)
    if founder is not None:
        outcomes[founder] = Joined(Transform(), int(start.n_hexes))
        joined.append(founder)
    pending = [i for i in order if i != founder]
    while pending:
        left = []
        for i in pending:
            check(cancelled)
            n_merged = n_start + len(joined) - (founder is not None)
            got = align_to(contributions[i], merged, n_merged, params, cancelled, scores)
            outcomes[i] = got
            if got.transform is None:
                left.append(i)
                continue
            merged = tm.sum_maps([merged, got.transform.apply_map(contributions[i].map)])
            joined.append(i)
            if got.per_shared_hex_bits is not None:
                scores.append(got.per_shared_hex_bits)
        if len(left) == len(pending):
            break
        pending = left
    return MapMerge(merged, outcomes, joined)


def reframe(contributions: Sequence[Contribution], merged: MapMerge, anchor: int) -> MapMerge:
    """The merge moved into merged contribution ``anchor``'s frame (a rebuild keeps the site frame,
    the first contribution's): each transform becomes T_anchor^-1 after T_i, and each map is moved once,
    by it, and summed (no map is moved twice: moving re-discretises it, 5.1.1)."""
    t0 = merged.outcomes[anchor].transform
    if t0 is None:
        raise ValueError(f"contribution {anchor} is not in the merge; it cannot anchor its frame")
    back = t0.inverse()
    outcomes = [
        replace(o, transform=Transform() if i == anchor else back.compose(o.transform))
        if o.transform is not None
        else o
        for i, o in enumerate(merged.outcomes)
    ]
    moved = [outcomes[i].transform.apply_map(contributions[i].map) for i in merged.order]  # type: ignore[union-attr]
    return MapMerge(tm.sum_maps(moved), outcomes, merged.order)
