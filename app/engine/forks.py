"""Map forks: a FootSLAM map that holds a second, turned copy of the corridors it walked.

When a particle's heading error grows by tens of degrees before a loop closes, its map gets the
building twice, turned against itself (issue 19 saw a copy turned about 35 deg). The check is made
on the best particle's map, one path: the accumulated map of a spread posterior is a smear that
overlaps itself under any turn. Such a map overlaps
itself under a turn and a shift that a correct map does not allow: the KL grid search of
:func:`app.engine.alignment.align_maps` (eq. 35, relative map entropy) of the map onto itself over
turns away from the identity finds that move, and the share of the moved map's hexagons that land
on the map's own hexagons measures the overlap. A correct map of a building overlaps its turned self
only where corridors cross (measured 4-17 % on simulated office walks and on FootSLAM's maps of
them at 0.2 deg/step); a fork 33-38 % (a path turned by 35 deg halfway), and FootSLAM's maps of walks
at 0.8 deg/step with too few particles 25-42 %.

Turns near 0 (a small turn overlaps any corridor near the pivot), near 60 deg (the hexagonal
lattice maps onto itself, so the search prefers such turns whatever the map) and near 90 deg (the
right angles of buildings) are left out of the search, and so are turns that move the map by less
than :data:`MIN_TURN_DISPLACEMENT_HEXES` hexagon widths at its radius of gyration. Known limit: an
open hall walked all over overlaps its turned self whatever happened (not seen on the simulated
office, whose corridors are 1.5-3 m wide).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.engine import alignment, hexgrid
from app.engine.cancel import CancelCheck
from app.engine.transition_map import TransitionMap

__all__ = ["FORK_OVERLAP_FRAC", "ForkCheck", "check_fork", "fork_rotations_rad"]

#: a map whose turned copy covers at least this share of it holds a fork
FORK_OVERLAP_FRAC = 0.2
#: the turns searched, deg (both senses): away from 0, 60 and 90 deg (see the module docstring)
FORK_TURNS_DEG = (*np.arange(12.0, 53.0, 2.0), *np.arange(68.0, 83.0, 2.0))
#: the largest shift searched, m
FORK_MAX_SHIFT_M = 30.0
#: smaller maps are not checked: a few hexagons overlap any small turn of themselves, and a fork needs
#: a corridor walked twice
MIN_FORK_HEXES = 50
#: a turn must move the map's hexagons at its radius of gyration by this many hexagon widths: a
#: smaller turn keeps a corridor on itself (a 12 m x 6 m loop turned by 15 deg still covers 40 %)
MIN_TURN_DISPLACEMENT_HEXES = 4.0


def area_frac(tmap: TransitionMap) -> float:
    """Share of the map's hexagons with at least four of their six neighbours in the map."""
    own = {(int(q), int(r)) for q, r in tmap.qr}
    full = 0
    for q, r in own:
        if sum((q + dq, r + dr) in own for dq, dr in hexgrid.NEIGHBOUR_OFFSETS) >= 4:
            full += 1
    return full / max(1, len(own))


@dataclass(frozen=True)
class ForkCheck:
    """The map's best overlap with a turned and shifted copy of itself, and whether that is a fork."""

    forked: bool
    overlap_frac: float  # share of the moved map's hexagons on the map's own
    rotation_rad: float
    tx_m: float
    ty_m: float
    checked: bool = True  # False: too small a map for the check

    def warning(self) -> str | None:
        """The user-facing warning, or None."""
        if not self.forked:
            return None
        return (
            f"the map may hold a duplicated corridor: turned by {math.degrees(self.rotation_rad):+.0f} deg "
            f"and shifted by ({self.tx_m:.1f}, {self.ty_m:.1f}) m it covers {100 * self.overlap_frac:.0f} % "
            "of itself (a correct map: under 20 %); the walk's heading drifted before a loop closed: "
            "run with more particles or a larger heading noise"
        )

    def to_json_dict(self) -> dict:
        return {
            "checked": self.checked,
            "forked": self.forked,
            "overlap_frac": self.overlap_frac,
            "rotation_rad": self.rotation_rad,
            "tx_m": self.tx_m,
            "ty_m": self.ty_m,
        }


def fork_rotations_rad() -> np.ndarray:
    turns = np.radians(np.asarray(FORK_TURNS_DEG))
    return np.concatenate((turns, -turns))


def check_fork(
    tmap: TransitionMap, threshold_frac: float = FORK_OVERLAP_FRAC, cancelled: CancelCheck = None
) -> ForkCheck:
    """Search the map's best match with itself over :data:`FORK_TURNS_DEG` (about its centroid; only
    turns that move it by :data:`MIN_TURN_DISPLACEMENT_HEXES` at its radius of gyration) and shifts up
    to :data:`FORK_MAX_SHIFT_M`; a fork when the moved map's hexagons fall on the map's own for at
    least ``threshold_frac`` of them. Maps under :data:`MIN_FORK_HEXES` hexagons are not checked."""
    if tmap.n_hexes < MIN_FORK_HEXES:
        return ForkCheck(False, 0.0, 0.0, 0.0, 0.0, checked=False)
    x, y = hexgrid.hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    pivot = (float(np.mean(x)), float(np.mean(y)))
    res = alignment.align_maps(
        tmap,
        tmap,
        rotations_rad=fork_rotations_rad(),
        max_shift_m=FORK_MAX_SHIFT_M,
        pivot_m=pivot,
        cancelled=cancelled,
    )
    moved = alignment.apply_alignment(tmap, res)
    own = {(int(q), int(r)) for q, r in tmap.qr}
    hits = sum((int(q), int(r)) in own for q, r in moved.qr)
    overlap = hits / max(1, moved.n_hexes)
    return ForkCheck(bool(overlap >= threshold_frac), float(overlap), res.rotation_rad, res.tx_m, res.ty_m)
